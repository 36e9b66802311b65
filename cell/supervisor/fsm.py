"""The supervisor's finite-state machine: a declared table state -> outcome -> next state, and the
runner that executes one clutter-removal round with it.

Every state is one behaviour (``behaviours/<state>.py``, entry point ``run(ctx) -> Outcome``). The
runner owns what is common to all states: the per-state timeout measured on the HAL ``Clock``
(sim time in simulation), mapping HAL errors to TIMEOUT / FAULT, the termination guards of the
VGN/GIGA protocol (checked on entry to PERCEIVE), attempt bookkeeping and recording every
transition with its reason.
"""

from __future__ import annotations

import enum
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from cell.types import AttemptRecord
from robots.errors import DeviceTimeoutError, HardwareError

if TYPE_CHECKING:
    from cell.supervisor.context import Context


class State(enum.StrEnum):
    PERCEIVE = "PERCEIVE"
    SAMPLE = "SAMPLE"
    SCORE = "SCORE"
    PLAN = "PLAN"
    GRASP = "GRASP"
    VERIFY = "VERIFY"
    DROP = "DROP"
    RECOVER = "RECOVER"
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
    S.GRASP: {O.OK: S.VERIFY, O.EXECUTION_FAILED: S.RECOVER, O.TIMEOUT: S.RECOVER, O.FAULT: S.FAULT},
    S.VERIFY: {O.HOLDING: S.DROP, O.MISSED: S.RECOVER, O.TIMEOUT: S.RECOVER, O.FAULT: S.FAULT},
    S.DROP: {
        O.OK: S.PERCEIVE,
        O.OBJECT_LOST: S.FAULT,
        O.EXECUTION_FAILED: S.RECOVER,
        O.TIMEOUT: S.RECOVER,
        O.FAULT: S.FAULT,
    },
    S.RECOVER: {O.OK: S.PERCEIVE, O.GIVE_UP: S.FAULT, O.TIMEOUT: S.FAULT, O.FAULT: S.FAULT},
    S.FAULT: {},
    S.DONE: {},
}

# Outcomes that close an attempt as a failed grasp (a GRASP was started and did not end holding).
FAILED_GRASP_OUTCOMES = {
    (S.GRASP, O.EXECUTION_FAILED),
    (S.GRASP, O.TIMEOUT),
    (S.VERIFY, O.MISSED),
    (S.VERIFY, O.TIMEOUT),
}

START = S.PERCEIVE

Behaviour = Callable[["Context"], Outcome]


class FsmError(RuntimeError):
    """The machine itself is wrong: a behaviour returned an outcome its state does not declare."""


@dataclass(frozen=True)
class Transition:
    round_index: int
    attempt_index: int  # attempts started so far in this round (the current one once GRASP began)
    step: int
    source: str
    outcome: str
    target: str
    reason: str
    clock_time: float  # backend clock at the end of the source state
    state_clock_s: float  # clock time spent in the source state
    state_wall_s: float
    error: str | None = None  # traceback when a stage crashed (the outcome is then FAULT)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class Observer(Protocol):
    """Who wants to hear about the run (run folder, Rerun log, progress bar)."""

    def on_transition(self, ctx: Context, transition: Transition) -> None: ...

    def on_attempt(self, ctx: Context, record: AttemptRecord) -> None: ...


@dataclass
class RoundResult:
    round_index: int
    end_state: State
    end_reason: str
    attempts: list[AttemptRecord] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)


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


def _timeout_for(ctx: Context, state: State) -> float:
    return float(getattr(ctx.config.supervisor.timeouts, state.value.lower()))


def _guard(ctx: Context) -> tuple[Outcome, str] | None:
    """Termination guards of the clutter-removal protocol, checked on entry to PERCEIVE."""
    sup = ctx.config.supervisor
    if ctx.consecutive_failures >= sup.max_consecutive_failures:
        return O.MAX_FAILURES, f"{ctx.consecutive_failures} consecutive failed grasps"
    if ctx.attempts >= sup.max_attempts:
        return O.MAX_ATTEMPTS, f"{ctx.attempts} attempts (max {sup.max_attempts})"
    if ctx.perceive_failures >= sup.max_perceive_failures:
        return O.MAX_PERCEPTION_FAILURES, f"{ctx.perceive_failures} perception failures in a row"
    return None


def safe_stop(ctx: Context, reason: str) -> str:
    """Stop the arm and flush the log; never raises (a fault must end cleanly). Returns notes."""
    notes = []
    try:
        ctx.hw.arm.stop()
        notes.append("arm stopped")
    except Exception as exc:  # the arm may be the thing that failed
        notes.append(f"arm.stop() failed: {type(exc).__name__}: {exc}")
    try:
        ctx.log.flush()
        notes.append("log flushed")
    except Exception as exc:
        notes.append(f"log flush failed: {exc}")
    return f"{reason} ({', '.join(notes)})"


class Runner:
    """Runs rounds of the machine with injected behaviours (real ones or test fakes)."""

    def __init__(
        self,
        behaviours: Mapping[State, Behaviour],
        table: Mapping[State, Mapping[Outcome, State]] = TABLE,
        observers: Iterable[Observer] = (),
        max_steps: int = 1000,
    ) -> None:
        check_table(table)
        missing = [s.value for s in State if not s.terminal and s not in behaviours]
        if missing:
            raise FsmError(f"no behaviour for states {missing}")
        self.behaviours = dict(behaviours)
        self.table = table
        self.observers = list(observers)
        self.max_steps = max_steps

    # --- attempt bookkeeping -------------------------------------------------------------------
    def _open_cycle(self, ctx: Context) -> None:
        ctx.begin_cycle()

    def _close_cycle(self, ctx: Context, result: RoundResult) -> None:
        rec = ctx.record
        if rec is None:
            return
        ctx.record = None
        if not rec.extra.get("grasp_started"):
            return  # a cycle that never reached GRASP is not an attempt (its transitions are logged)
        rec.timings.update(ctx.cycle_timings())
        result.attempts.append(rec)
        for ob in self.observers:
            ob.on_attempt(ctx, rec)

    # --- one state -----------------------------------------------------------------------------
    def _step(self, ctx: Context, state: State) -> tuple[Outcome, str, float, float, str | None]:
        clock = ctx.hw.clock
        t0, w0 = clock.now(), time.perf_counter()
        timeout = _timeout_for(ctx, state)
        ctx.deadline = t0 + timeout
        ctx.reason = ""
        error = None
        try:
            outcome = self.behaviours[state](ctx)
            reason = ctx.reason
        except DeviceTimeoutError as exc:
            outcome, reason = O.TIMEOUT, f"device timeout: {exc}"
        except HardwareError as exc:
            outcome, reason = O.FAULT, f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # a stage crashed: end the round safely, keep the traceback
            outcome, reason = O.FAULT, f"error in {state.value}: {type(exc).__name__}: {exc}"
            error = traceback.format_exc(limit=12)
        dt_clock, dt_wall = clock.now() - t0, time.perf_counter() - w0
        ctx.deadline = None
        if not isinstance(outcome, Outcome):
            raise FsmError(f"behaviour for {state.value} returned {outcome!r}, not an Outcome")
        if outcome is not O.FAULT and dt_clock > timeout:
            reason = f"{state.value} took {dt_clock:.2f} s > {timeout:.2f} s on the clock" + (
                f" (it said: {outcome.value}{': ' + reason if reason else ''})"
            )
            outcome = O.TIMEOUT
        ctx.add_stage_time(state, dt_clock, dt_wall)
        return outcome, reason, dt_clock, dt_wall, error

    def run_round(self, ctx: Context) -> RoundResult:
        result = RoundResult(ctx.round_index, S.DONE, "")
        state = START
        ctx.reset_round_counters()
        steps = 0
        while not state.terminal:
            if state is START:
                self._close_cycle(ctx, result)
                self._open_cycle(ctx)
            ctx.state = state
            ctx.log.state(ctx, state.value)
            guard = _guard(ctx) if state is START else None
            error = None
            if guard is not None:
                outcome, reason = guard
                dt_clock = dt_wall = 0.0
            else:
                if state is S.GRASP:
                    ctx.attempts += 1
                    ctx.record.attempt_index = ctx.attempts
                    ctx.record.extra["grasp_started"] = True
                outcome, reason, dt_clock, dt_wall, error = self._step(ctx, state)
            row = self.table[state]
            if outcome not in row:
                raise FsmError(f"state {state.value} returned undeclared outcome {outcome.value!r}")
            steps += 1
            target = row[outcome]
            if steps >= self.max_steps and not target.terminal:
                target, reason = S.FAULT, f"step limit {self.max_steps} reached ({reason})"
            self._account(ctx, state, outcome, target)
            if target is S.FAULT:
                reason = safe_stop(ctx, reason or outcome.value)
            tr = Transition(
                round_index=ctx.round_index,
                attempt_index=ctx.attempts,
                step=steps,
                source=state.value,
                outcome=outcome.value,
                target=target.value,
                reason=reason,
                clock_time=ctx.hw.clock.now(),
                state_clock_s=dt_clock,
                state_wall_s=dt_wall,
                error=error,
            )
            result.transitions.append(tr)
            if ctx.record is not None:
                ctx.record.transitions.append(tr.as_dict())
            for ob in self.observers:
                ob.on_transition(ctx, tr)
            if target.terminal:
                result.end_state, result.end_reason = target, f"{outcome.value}: {reason}" if reason else outcome.value
            state = target
        ctx.state = state
        ctx.log.state(ctx, state.value)
        self._close_cycle(ctx, result)
        return result

    @staticmethod
    def _account(ctx: Context, state: State, outcome: Outcome, target: State) -> None:
        """Counters behind the termination guards and the attempt's verify outcome."""
        rec = ctx.record
        if state is S.PERCEIVE:
            if outcome is O.OK:
                ctx.perceive_failures = 0
            elif outcome in (O.PERCEPTION_FAILED, O.TIMEOUT):
                ctx.perceive_failures += 1
        if state is S.RECOVER:
            ctx.recover_count += 1
        if rec is None or not rec.extra.get("grasp_started"):
            return
        if (state, outcome) in FAILED_GRASP_OUTCOMES:
            ctx.consecutive_failures += 1
            rec.verify_outcome = rec.verify_outcome or outcome.value
            rec.extra["success"] = False
            if ctx.chosen is not None:  # SCORE ranks grasps like this one last for the rest of the round
                ctx.failed_grasps.append(np.asarray(ctx.chosen.T_world_grasp, dtype=float).copy())
        elif state is S.VERIFY and outcome is O.HOLDING:
            ctx.consecutive_failures = 0
            ctx.successes += 1
            rec.verify_outcome = outcome.value
            rec.extra["success"] = True
        elif target is S.FAULT and "success" not in rec.extra:
            ctx.consecutive_failures += 1
            rec.verify_outcome = rec.verify_outcome or f"fault in {state.value}"
            rec.extra["success"] = False
        elif state is S.DROP and outcome is not O.OK:
            rec.extra["drop_outcome"] = outcome.value


def default_behaviours() -> dict[State, Behaviour]:
    """The real behaviours: ``behaviours.<state>.run`` for every non-terminal state."""
    import importlib

    return {s: importlib.import_module(f"behaviours.{s.value.lower()}").run for s in State if not s.terminal}
