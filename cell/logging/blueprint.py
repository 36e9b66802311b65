"""The default layouts (Rerun blueprints) that every recording carries, so that a recording opens
designed rather than in the viewer's automatic tiles.

A run (``run_blueprint``):

    +------------------------------------+--------------------------+
    | Scene (3D): robot visual meshes,   | camera RGB | camera depth |
    | cloud, candidates coloured by      +--------------------------+
    | score, chosen grasp, paths, and    | Attempts | FSM | Table    |  text logs and the round's
    | the simulator's objects and bin    |                          |  attempts as a table
    +------------------------------------+--------------------------+
    | Attempt timeline (FSM state, VERIFY, label) | Rates | Times    |  time series
    +---------------------------------------------+-----------------+

The robot's collision geometry is left out of the 3D view (it would draw over the visual meshes);
the JSON rows that ``cell replay`` reads back (``attempts/row``, ``rounds/row``) are in no view:
their readable forms (``attempts/log``, ``attempts/table``, ``rounds/log``) are.

A detection (``detect_blueprint``, ``cell detect --rerun``): the 3D view and a summary document.
"""

from __future__ import annotations

from typing import Any

from cell.logging import entities as E

# the work area seen from the front, above and to the side of the robot (world frame, z up)
EYE_POSITION = (1.35, -0.75, 0.85)
EYE_TARGET = (0.5, 0.0, 0.05)

RATE_METRICS = ("verify_success", "chosen_score", "gsr_round_verify", "round_gsr", "round_dr")
TIME_METRICS = ("decision_wall_s", "attempt_sim_s", "attempt_wall_s")


def _scene_view(robot_root: str | None, name: str = "Scene") -> Any:
    import rerun.blueprint as rrb

    contents = [
        f"+ /{E.ROBOT}/**",
        f"+ /{E.CAMERA}",
        f"+ /{E.CAMERA_RGB}",
        "+ /perception/**",
        "+ /grasps/**",
        "+ /motion/**",
        f"+ /{E.SIM_OBJECTS}/**",
        f"+ /{E.SIM_BIN}/**",
        f"+ /{E.SIM_TABLE}/**",
    ]
    if robot_root:
        contents.append(f"- /{robot_root}/{E.COLLISION_GEOMETRIES}/**")
    return rrb.Spatial3DView(
        name=name,
        origin="/",
        contents=contents,
        eye_controls=rrb.EyeControls3D(position=EYE_POSITION, look_target=EYE_TARGET, eye_up=(0.0, 0.0, 1.0)),
    )


def _series(name: str, metrics: tuple[str, ...], extra: tuple[str, ...] = ()) -> Any:
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ /{E.METRICS}/{m}" for m in metrics] + list(extra))


def run_blueprint(robot_root: str | None = None, follow: bool = False) -> Any:
    """The layout of a run's recording. ``robot_root``: the entity path the URDF was logged at
    (its collision geometry is hidden). ``follow``: the time cursor follows the newest data (the
    viewer then opens a file at its end) instead of starting paused at its beginning."""
    import rerun as rr
    import rerun.blueprint as rrb

    images = rrb.Horizontal(
        rrb.Spatial2DView(name="Camera RGB", origin=f"/{E.CAMERA_RGB}"),
        rrb.Spatial2DView(name="Camera depth", origin=f"/{E.CAMERA_DEPTH}"),
    )
    logs = rrb.Tabs(
        rrb.TextLogView(
            name="Attempts", origin="/", contents=[f"+ /{E.ATTEMPT_LOG}", f"+ /{E.ROUND_LOG}", f"+ /{E.SIM_TRUTH_LOG}"]
        ),
        rrb.TextLogView(name="FSM", origin="/", contents=[f"+ /{E.STATE_ENTITY}", f"+ /{E.TRANSITION_ENTITY}"]),
        rrb.TextDocumentView(name="Attempts this round", origin=f"/{E.ATTEMPT_TABLE}"),
        active_tab=0,
    )
    everything = rr.TimeRange(start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.infinite())
    timeline = rrb.StateTimelineView(
        name="Attempt timeline",
        origin="/",
        contents=[f"+ /{E.TIMELINE_FSM}", f"+ /{E.TIMELINE_VERIFY}", f"+ /{E.SIM_TRUTH_TIMELINE}"],
        time_view=rrb.TimeAxis(view_range=everything),  # the whole run, not a window around the cursor
    )
    series = rrb.Tabs(
        _series("Success and score", RATE_METRICS, (f"+ /{E.SIM_TRUTH_SCALAR}",)),
        _series("Times (s)", TIME_METRICS),
        active_tab=0,
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                _scene_view(robot_root), rrb.Vertical(images, logs, row_shares=[2, 3]), column_shares=[3, 2]
            ),
            rrb.Horizontal(timeline, series, column_shares=[3, 2]),
            row_shares=[3, 1],
        ),
        rrb.TimePanel(timeline=E.SIM_TIME, state="collapsed", play_state="following" if follow else "paused"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_layout=False,
        auto_views=False,
    )


DETECTION_SUMMARY = "detection/summary"


def detect_blueprint() -> Any:
    """The layout of ``cell detect --rerun``: the cloud and the candidates, and a summary."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            _scene_view(None, name="Detection"),
            rrb.TextDocumentView(name="Summary", origin=f"/{DETECTION_SUMMARY}"),
            column_shares=[3, 1],
        ),
        rrb.TimePanel(state="hidden"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_layout=False,
        auto_views=False,
    )
