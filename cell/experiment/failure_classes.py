"""Why an attempt failed, from the simulator's truth at each stage of it (docs/failures.md).

``cell.experiment.sim.probe`` watches an attempt in the simulator and fills an ``AttemptEvidence``;
``classify`` names the first thing that went wrong, in the order an attempt runs (approach, close,
lift, transit). Nothing here reads the simulator: the classes are computed from the evidence only,
so that the same rules apply to any source of it. The supervisor never sees any of this.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

# name -> one-line definition (the long form is docs/failures.md)
CLASSES: dict[str, str] = {
    "palm_or_wrist_contact": "the palm, the gripper body or the wrist pressed on the target before or during the close",
    "neighbour_collision": "the hand pressed on an object other than the target before the close",
    "knocked_before_close": "the target moved (pushed by the fingers) before the jaws began to close",
    "protective_stop": "the arm stopped itself on a contact not explained above (table, bin, an unseen part)",
    "approach_blocked": "the approach stopped before the close (a guarded contact, the arm held off its plan)",
    "closed_on_nothing": "the jaws closed with the target never between them",
    "wider_than_opening": "the jaws closed on the target but stayed within a few mm of the full stroke",
    "squeezed_out_in_close": "the target was between the jaws when they began to close, but not held when closed",
    "slipped_in_lift": "the fingers held the target after the close and lost it during the lift",
    "lifted_but_touching_table": "held and risen at VERIFY, but not clear of the table",
    "let_go_after_verify": "held at VERIFY, but VERIFY judged it not held and the recovery let it go",
    "dropped_in_transit": "held at VERIFY, lost on the way to the bin",
    "missed_the_bin": "held to the release over the bin, but it came to rest outside the bin",
    "other": "none of the above (the evidence is in the row)",
}

FAILURE_KEY = "failure"  # the row's ``extra`` field that holds the class and its evidence


@dataclass
class Thresholds:
    """What counts as an event: forces in N, distances in m, angles in degrees."""

    force: float = 2.0  # a contact at least this strong is a press, not a graze
    moved: float = 0.015  # the target moved this far before the close
    turned: float = 12.0  # or turned this much
    open_margin: float = 0.005  # a close that ends within this of the stroke did not close on it
    slid: float = 0.03  # a held target whose grip point moved this far on it slid in the grip
    lifted: float = 0.02  # a target whose centre rose this much was lifted


@dataclass
class AttemptEvidence:
    """What the probe saw of one attempt (None: the attempt never got that far)."""

    target: str | None = None
    stroke: float = 0.085  # m, the gripper's full opening
    # before the close (PLAN until the close command; forces are the largest seen)
    palm_force: float = 0.0
    palm_t: float | None = None  # s since the approach began, first press
    neighbour_force: float = 0.0
    neighbour: str | None = None
    neighbour_t: float | None = None
    moved_before_close: float = 0.0  # m the target's origin moved from the attempt's start to the close
    turned_before_close: float = 0.0  # degrees
    moved_t: float | None = None
    # the close
    closed: bool = False  # a close command ran
    between_jaws: bool | None = None  # the target was between the pads when the close began
    width_after_close: float | None = None
    finger_contact_after_close: bool | None = None
    grip_force: float | None = None  # N, normal force of the finger links on the target
    # the lift (from the close until VERIFY's hold ended; or until GRASP stopped)
    lost_in_lift_at: float | None = None  # m the TCP had risen when the fingers lost the target for good
    tcp_risen: float | None = None  # m the hand rose from the close
    slid_in_grip: float | None = None  # m the grip point moved on the target from the close (its frame)
    target_risen: float | None = None  # m the target's centre rose from the attempt's start
    held_after_lift: bool | None = None  # the finger links press on the target
    touching_table_after_lift: bool | None = None
    clearance_after_lift: float | None = None  # m between the target's bottom and the table top
    # the transit (VERIFY until the release)
    verify_holding: bool | None = None  # VERIFY's own outcome (robot-side signals): holding
    lost_in_transit: bool | None = None
    held_at_release: bool | None = None  # the finger links pressed on the target when the gripper opened
    # what the supervisor saw (its own outcomes, not the simulator's)
    grasp_outcome: str | None = None
    stop_reason: str | None = None

    def as_row(self) -> dict[str, Any]:
        """Evidence fields for the row, rounded (m to 0.1 mm, N to 0.1 N), Nones left out."""
        out = {}
        for k, v in asdict(self).items():
            if v is None or k == "stroke":
                continue
            out[k] = round(v, 4) if isinstance(v, float) else v
        return out


def _first_before_close(ev: AttemptEvidence, th: Thresholds) -> str | None:
    """The earliest of the approach's events, in time (ties by the order of ``CLASSES``)."""
    events = []
    if ev.palm_force >= th.force and ev.palm_t is not None:
        events.append((ev.palm_t, 0, "palm_or_wrist_contact"))
    if ev.neighbour_force >= th.force and ev.neighbour_t is not None:
        events.append((ev.neighbour_t, 1, "neighbour_collision"))
    if (ev.moved_before_close >= th.moved or ev.turned_before_close >= th.turned) and ev.moved_t is not None:
        events.append((ev.moved_t, 2, "knocked_before_close"))
    return min(events)[2] if events else None


def classify(ev: AttemptEvidence, success: bool, delivered: bool, th: Thresholds | None = None) -> str | None:
    """The failure class of an attempt, or None when it succeeded (held at VERIFY and delivered).
    ``success``: the ground-truth label at VERIFY; ``delivered``: its object reached the bin (a
    success not delivered is a failure too: of the declutter rate, not of GSR)."""
    th = th or Thresholds()
    if success:
        if delivered:
            return None
        if ev.verify_holding is False:
            return "let_go_after_verify"
        if ev.lost_in_transit:
            return "dropped_in_transit"
        return "missed_the_bin" if ev.held_at_release else "other"
    early = _first_before_close(ev, th)
    if early is not None:
        return early
    if ev.grasp_outcome == "protective_stop":
        return "protective_stop"
    if not ev.closed:
        return "approach_blocked" if ev.grasp_outcome in ("contact", "execution_failed") else "other"
    if not ev.finger_contact_after_close:
        return "closed_on_nothing" if not ev.between_jaws else "squeezed_out_in_close"
    if ev.width_after_close is not None and ev.width_after_close >= ev.stroke - th.open_margin:
        return "wider_than_opening"
    if not ev.held_after_lift:
        return "slipped_in_lift"
    risen = ev.target_risen if ev.target_risen is not None else 0.0
    if ev.touching_table_after_lift and risen >= th.lifted:
        return "lifted_but_touching_table"
    if ev.slid_in_grip is not None and ev.slid_in_grip >= th.slid:
        return "slipped_in_lift"  # held, but the fingers slid along it (turning in the grip is not sliding)
    return "other"


def failure_row(ev: AttemptEvidence, success: bool, delivered: bool) -> dict[str, Any] | None:
    """What a row's ``extra["failure"]`` holds: the class and the evidence, or None."""
    cls = classify(ev, success, delivered)
    return None if cls is None else {"class": cls, **ev.as_row()}


def check_failure(value: Any) -> str | None:
    """Why a row's ``extra["failure"]`` is malformed, or None (run folder validation)."""
    if not isinstance(value, dict):
        return f"'{FAILURE_KEY}' must be an object, not {type(value).__name__}"
    cls = value.get("class")
    if cls not in CLASSES:
        return f"'{FAILURE_KEY}.class' is {cls!r}, not one of {sorted(CLASSES)}"
    return None
