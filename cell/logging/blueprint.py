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

import numpy as np

from cell.logging import entities as E

# the default work area seen from the front, above and to the side of the robot (world frame, z up)
EYE_POSITION = (1.35, -0.75, 0.85)
EYE_TARGET = (0.5, 0.0, 0.05)
DEFAULT_AREA = 0.30  # m, the side of the work area the eye above was chosen for

Eye = tuple[tuple[float, float, float], tuple[float, float, float]]  # (position, look target)


def scene_eye(
    work_area_center: tuple[float, float],
    work_area_size: float,
    table_top_z: float,
    base_xy: tuple[float, float] = (0.0, 0.0),
) -> Eye:
    """The 3D view's eye for a cell: the default eye's place relative to the work area, turned
    with the robot's base -> work area direction and moved back with the area's size, so that a
    cell whose work area lies elsewhere opens looking at its own objects."""
    tx, ty = work_area_center
    dx, dy = tx - base_xy[0], ty - base_xy[1]
    n = float(np.hypot(dx, dy))
    ux, uy = (dx / n, dy / n) if n > 1e-6 else (1.0, 0.0)  # a base under the area: the default heading
    px, py = -uy, ux  # to the robot's left, seen from the base
    ex, ey, ez = (EYE_POSITION[i] - EYE_TARGET[i] for i in range(3))  # the default offset, in the default heading
    s = max(1.0, work_area_size / DEFAULT_AREA)
    target = (float(tx), float(ty), float(table_top_z + EYE_TARGET[2]))
    position = (
        float(tx + s * (ex * ux + ey * px)),
        float(ty + s * (ex * uy + ey * py)),
        float(target[2] + s * ez),
    )
    return position, target


RATE_METRICS = ("verify_success", "chosen_score", "gsr_round_verify", "round_gsr", "round_dr")
TIME_METRICS = ("decision_wall_s", "attempt_sim_s", "attempt_wall_s")


def _scene_view(robot_root: str | None, name: str = "Scene", eye: Eye | None = None) -> Any:
    import rerun.blueprint as rrb

    position, target = eye or (EYE_POSITION, EYE_TARGET)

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
        eye_controls=rrb.EyeControls3D(position=position, look_target=target, eye_up=(0.0, 0.0, 1.0)),
    )


def _series(name: str, metrics: tuple[str, ...], extra: tuple[str, ...] = ()) -> Any:
    import rerun.blueprint as rrb

    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ /{E.METRICS}/{m}" for m in metrics] + list(extra))


def run_blueprint(robot_root: str | None = None, follow: bool = False, eye: Eye | None = None) -> Any:
    """The layout of a run's recording. ``robot_root``: the entity path the URDF was logged at
    (its collision geometry is hidden). ``follow``: the time cursor follows the newest data (the
    viewer then opens a file at its end) instead of starting paused at its beginning. ``eye``: the
    3D view's (position, target) (``scene_eye``; the default work area's without one)."""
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
                _scene_view(robot_root, eye=eye), rrb.Vertical(images, logs, row_shares=[2, 3]), column_shares=[3, 2]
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
