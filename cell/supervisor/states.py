"""The supervisor's machine as data: states, outcomes and the declared table state -> outcome ->
next state (``cell fsm`` prints it), with the checks every table must pass."""

from __future__ import annotations

import enum
from collections.abc import Mapping


class State(enum.StrEnum):
    PERCEIVE = "PERCEIVE"
    SAMPLE = "SAMPLE"
    SCORE = "SCORE"
    PLAN = "PLAN"
    GRASP = "GRASP"
    VERIFY = "VERIFY"
    DROP = "DROP"
    RECOVER = "RECOVER"
    UNLOCK = "UNLOCK"
    FAULT = "FAULT"
    DONE = "DONE"

    @property
    def terminal(self) -> bool:
        return self in (State.FAULT, State.DONE)


class Outcome(enum.StrEnum):
    OK = "ok"
    # PERCEIVE
    AREA_CLEAR = "area_clear"
    PERCEPTION_FAILED = "perception_failed"
    STALE_FRAME = "stale_frame"  # the camera gave only frames of an earlier scene (or unstamped ones)
    # guards evaluated by the runner on entry to PERCEIVE
    MAX_ATTEMPTS = "max_attempts"
    MAX_FAILURES = "max_consecutive_failures"
    MAX_PERCEPTION_FAILURES = "max_perception_failures"
    # SAMPLE / SCORE
    NO_CANDIDATE = "no_candidate"
    # PLAN
    PLAN_FAILED = "plan_failed"  # this candidate is infeasible; the next one is tried
    CANDIDATES_EXHAUSTED = "candidates_exhausted"
    # GRASP
    EXECUTION_FAILED = "execution_failed"
    CONTACT = "contact"  # the guarded approach felt something where the jaws did not straddle the target
    PROTECTIVE_STOP = "protective_stop"  # (GRASP, DROP, RECOVER) the arm stopped itself: unlock, retreat
    # VERIFY
    HOLDING = "holding"
    MISSED = "missed"
    # DROP
    OBJECT_LOST = "object_lost"
    # RECOVER
    GIVE_UP = "give_up"
    # any state (set by the runner)
    TIMEOUT = "timeout"
    FAULT = "fault"


S, O = State, Outcome

# The machine. Every (state, outcome) a behaviour may return must be here; anything else is a bug.
TABLE: dict[State, dict[Outcome, State]] = {
    S.PERCEIVE: {
        O.OK: S.SAMPLE,
        O.AREA_CLEAR: S.DONE,
        O.PERCEPTION_FAILED: S.RECOVER,
        O.STALE_FRAME: S.FAULT,  # a camera that cannot show the scene as it is now: no motion on it
        O.MAX_ATTEMPTS: S.DONE,
        O.MAX_FAILURES: S.DONE,
        O.MAX_PERCEPTION_FAILURES: S.DONE,
        O.TIMEOUT: S.RECOVER,
        O.FAULT: S.FAULT,
    },
    S.SAMPLE: {O.OK: S.SCORE, O.NO_CANDIDATE: S.DONE, O.TIMEOUT: S.RECOVER, O.FAULT: S.FAULT},
    S.SCORE: {O.OK: S.PLAN, O.NO_CANDIDATE: S.DONE, O.TIMEOUT: S.RECOVER, O.FAULT: S.FAULT},
    S.PLAN: {
        O.OK: S.GRASP,
        O.PLAN_FAILED: S.PLAN,
        O.CANDIDATES_EXHAUSTED: S.DONE,
        O.TIMEOUT: S.RECOVER,
        O.FAULT: S.FAULT,
    },
    S.GRASP: {
        O.OK: S.VERIFY,
        O.EXECUTION_FAILED: S.RECOVER,
        O.CONTACT: S.RECOVER,
        O.PROTECTIVE_STOP: S.UNLOCK,
        O.TIMEOUT: S.RECOVER,
        O.FAULT: S.FAULT,
    },
    S.VERIFY: {O.HOLDING: S.DROP, O.MISSED: S.RECOVER, O.TIMEOUT: S.RECOVER, O.FAULT: S.FAULT},
    S.DROP: {
        O.OK: S.PERCEIVE,
        O.OBJECT_LOST: S.RECOVER,  # a failed attempt, not a fault: home, then look where it fell
        O.EXECUTION_FAILED: S.RECOVER,
        O.PROTECTIVE_STOP: S.UNLOCK,
        O.TIMEOUT: S.RECOVER,
        O.FAULT: S.FAULT,
    },
    S.RECOVER: {
        O.OK: S.PERCEIVE,
        O.GIVE_UP: S.FAULT,
        O.PROTECTIVE_STOP: S.UNLOCK,
        O.TIMEOUT: S.FAULT,
        O.FAULT: S.FAULT,
    },
    # after a protective stop: wait what the controller requires, unlock, then retreat (RECOVER);
    # an emergency stop, a lost connection or too many unlocks in a round end in FAULT
    S.UNLOCK: {O.OK: S.RECOVER, O.GIVE_UP: S.FAULT, O.TIMEOUT: S.FAULT, O.FAULT: S.FAULT},
    S.FAULT: {},
    S.DONE: {},
}

# Outcomes that close an attempt as a failed grasp (a GRASP was started and did not end holding);
# SCORE ranks candidates like it last for the rest of the round.
FAILED_GRASP_OUTCOMES = {
    (S.GRASP, O.EXECUTION_FAILED),
    (S.GRASP, O.CONTACT),
    (S.GRASP, O.PROTECTIVE_STOP),
    (S.GRASP, O.TIMEOUT),
    (S.VERIFY, O.MISSED),
    (S.VERIFY, O.TIMEOUT),
}
# Outcomes of DROP after which nothing reached the bin: a failed attempt (the grasp itself held)
FAILED_DELIVERY_OUTCOMES = {
    (S.DROP, O.OBJECT_LOST),
    (S.DROP, O.EXECUTION_FAILED),
    (S.DROP, O.PROTECTIVE_STOP),
    (S.DROP, O.TIMEOUT),
}
# Events after which the round goes on (``cell report --ends`` counts them from the rows; keep
# cell.experiment.metrics.RECOVERED_EVENTS equal)
RECOVERED = (O.CONTACT, O.PROTECTIVE_STOP, O.OBJECT_LOST)

START = S.PERCEIVE


class FsmError(RuntimeError):
    """The machine itself is wrong: a behaviour returned an outcome its state does not declare."""


def check_table(table: Mapping[State, Mapping[Outcome, State]] = TABLE) -> None:
    """Every state has a row, terminal states have no exits, every non-terminal state is reachable
    from START and can reach a terminal state, and every state can fail safely."""
    missing = [s for s in State if s not in table]
    if missing:
        raise FsmError(f"states without a row: {missing}")
    for s, row in table.items():
        if s.terminal and row:
            raise FsmError(f"terminal state {s.value} has exits")
        if not s.terminal and row.get(O.FAULT) is not S.FAULT:
            raise FsmError(f"state {s.value} does not map FAULT to FAULT")
        if not s.terminal and O.TIMEOUT not in row:
            raise FsmError(f"state {s.value} has no TIMEOUT exit")
        if O.PROTECTIVE_STOP in row and row[O.PROTECTIVE_STOP] is not S.UNLOCK:
            raise FsmError(f"state {s.value}: a protective stop must lead to {S.UNLOCK.value}")
    seen, todo = {START}, [START]
    while todo:
        for nxt in table[todo.pop()].values():
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    unreachable = [s.value for s in State if s not in seen]
    if unreachable:
        raise FsmError(f"states unreachable from {START.value}: {unreachable}")


def table_rows(table: Mapping[State, Mapping[Outcome, State]] = TABLE) -> list[tuple[str, str, str]]:
    return [(s.value, o.value, n.value) for s, row in table.items() for o, n in row.items()]


def format_table(table: Mapping[State, Mapping[Outcome, State]] = TABLE) -> str:
    rows = table_rows(table)
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"{'state':{w0}s}  {'outcome':{w1}s}  next", f"{'-' * w0}  {'-' * w1}  {'-' * 8}"]
    lines += [f"{a:{w0}s}  {b:{w1}s}  {c}" for a, b, c in rows]
    return "\n".join(lines)


def to_dot(table: Mapping[State, Mapping[Outcome, State]] = TABLE) -> str:
    lines = ["digraph cell_fsm {", "  rankdir=LR;", '  node [shape=box, style=rounded, fontname="Helvetica"];']
    lines.append(f"  start [shape=point]; start -> {START.value};")
    for s in State:
        if s.terminal:
            lines.append(f"  {s.value} [shape=doublecircle];")
    for a, b, c in table_rows(table):
        lines.append(f'  {a} -> {c} [label="{b}"];')
    lines.append("}")
    return "\n".join(lines)
