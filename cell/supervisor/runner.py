"""The runner that executes one clutter-removal round with the declared table
(``cell.supervisor.states``).

Every state is one behaviour (``behaviours/<state>.py``, entry point ``run(ctx) -> Outcome``). The
runner owns what is common to all states: the per-state timeout measured on the HAL ``Clock``
(sim time in simulation), mapping HAL errors to TIMEOUT / FAULT, the termination guards of the
VGN/GIGA protocol (checked on entry to PERCEIVE), attempt bookkeeping and recording every
transition with its reason.
"""

from __future__ import annotations

import logging
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from cell.stop_request import raise_if_requested
from cell.supervisor.states import (
    FAILED_DELIVERY_OUTCOMES,
    FAILED_GRASP_OUTCOMES,
    START,
    TABLE,
    FsmError,
    O,
    Outcome,
    S,
    State,
    check_table,
)
from cell.types import AttemptRecord
from robots.errors import DeviceTimeoutError, HardwareError, SafetyStopError

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from cell.supervisor.context import Context

Behaviour = Callable[["Context"], Outcome]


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
        if not ctx.grasp_started:
            return  # a cycle that never reached GRASP is not an attempt (its transitions are logged)
        if rec.verify_success and "drop_outcome" in rec.extra and not ctx.released_over_bin:
            ctx.consecutive_failures += 1  # held at VERIFY, but nothing reached the bin
        rec.timings.update(ctx.cycle_timings())
        result.attempts.append(rec)
        for ob in self.observers:
            ob.on_attempt(ctx, rec)

    # --- one state -----------------------------------------------------------------------------
    def _step(self, ctx: Context, state: State) -> tuple[Outcome, str, float, float, str | None]:
        clock = ctx.hw.clock
        t0, w0 = clock.now(), time.perf_counter()
        timeout = _timeout_for(ctx, state)
        ctx.deadline, ctx.state_started = t0 + timeout, t0
        ctx.reason = ""
        error = None
        try:
            outcome = self.behaviours[state](ctx)
            reason = ctx.reason
        except DeviceTimeoutError as exc:
            outcome, reason = O.TIMEOUT, f"device timeout: {exc}"
        except SafetyStopError as exc:  # protective: recoverable where the table says so; emergency: FAULT
            recoverable = exc.kind == "protective" and O.PROTECTIVE_STOP in self.table[state]
            outcome = O.PROTECTIVE_STOP if recoverable else O.FAULT
            reason = f"{type(exc).__name__}: {exc}"
        except HardwareError as exc:
            outcome, reason = O.FAULT, f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # a stage crashed: end the round safely, keep the traceback
            outcome, reason = O.FAULT, f"error in {state.value}: {type(exc).__name__}: {exc}"
            error = traceback.format_exc(limit=12)
        dt_clock, dt_wall = clock.now() - t0, time.perf_counter() - w0
        ctx.deadline = ctx.state_started = None
        if not isinstance(outcome, Outcome):
            raise FsmError(f"behaviour for {state.value} returned {outcome!r}, not an Outcome")
        if dt_clock > timeout:
            # A budget, not a deadline: nothing here can interrupt a state mid-motion (the devices'
            # own timeouts stop what hangs), and relabelling what finished turned a delivery made
            # at a lowered speed slider into a failed one and a finished recovery into a FAULT.
            over = f"over its budget: {dt_clock:.2f} s > {timeout:.2f} s on the clock"
            reason = f"{reason} ({over})" if reason else over
            log.warning("%s %s", state.value, over)
            if ctx.record is not None:
                ctx.record.extra.setdefault("overruns", []).append(
                    {"state": state.value, "took_s": round(dt_clock, 3), "budget_s": timeout}
                )
        ctx.add_stage_time(state, dt_clock, dt_wall)
        return outcome, reason, dt_clock, dt_wall, error

    def run_round(self, ctx: Context) -> RoundResult:
        result = RoundResult(ctx.round_index, S.DONE, "")
        state = START
        ctx.reset_round_counters()
        steps = 0
        while not state.terminal:
            if state is START:
                self._close_cycle(ctx, result)  # a finished attempt's row is in before a stop
                raise_if_requested()
                self._open_cycle(ctx)
            else:
                raise_if_requested()  # a stop signal whose exception was dropped: no further state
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
                    ctx.grasp_started = True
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
        if state is S.UNLOCK:
            ctx.unlock_count += 1
        if rec is None or not ctx.grasp_started:
            return
        if (state, outcome) in FAILED_GRASP_OUTCOMES:
            ctx.consecutive_failures += 1
            rec.verify_outcome = rec.verify_outcome or outcome.value
            rec.verify_success = False
            if ctx.chosen is not None:  # SCORE ranks grasps like this one last for the rest of the round
                ctx.failed_grasps.append(np.asarray(ctx.chosen.T_world_grasp, dtype=float).copy())
        elif state is S.VERIFY and outcome is O.HOLDING:
            ctx.consecutive_failures = 0
            ctx.successes += 1
            rec.verify_outcome = outcome.value
            rec.verify_success = True
        elif target is S.FAULT and rec.verify_success is None:
            ctx.consecutive_failures += 1
            rec.verify_outcome = rec.verify_outcome or f"fault in {state.value}"
            rec.verify_success = False
        elif (state, outcome) in FAILED_DELIVERY_OUTCOMES:
            rec.extra["drop_outcome"] = outcome.value  # a failure unless it reached the bin (_close_cycle)
        elif state is S.DROP and outcome is not O.OK:
            rec.extra["drop_outcome"] = outcome.value


def default_behaviours() -> dict[State, Behaviour]:
    """The real behaviours: ``behaviours.<state>.run`` for every non-terminal state."""
    import importlib

    return {s: importlib.import_module(f"behaviours.{s.value.lower()}").run for s in State if not s.terminal}
