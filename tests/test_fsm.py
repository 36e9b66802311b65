"""The FSM with fake (scripted) behaviours: every outcome path, the guards, timeouts, faults."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.config import CellConfig
from cell.supervisor.context import Context
from cell.supervisor.runner import Runner
from cell.supervisor.states import TABLE, FsmError, Outcome, State, check_table, format_table, to_dot
from robots.clocks import ManualClock
from robots.errors import DeviceTimeoutError, SafetyStopError
from robots.hal import Arm, CellHardware, DepthCamera, Gripper
from robots.types import (
    ArmSpecs,
    CameraFrame,
    CameraIntrinsics,
    CameraSpecs,
    ExecutionResult,
    GripperResult,
    GripperSpecs,
    JointTrajectory,
    SafetyState,
)

S, O = State, Outcome


class StillArm(Arm):
    """An arm that never moves; counts stop() calls (the thing a fault must do)."""

    def __init__(self) -> None:
        z = np.zeros(6)
        self.specs = ArmSpecs(tuple(f"j{i}" for i in range(6)), z - 6, z + 6, z + 3, z + 5, 125.0)
        self.stops = 0

    def joint_positions(self):
        return np.zeros(6)

    def joint_velocities(self):
        return np.zeros(6)

    def tcp_pose(self):
        return np.eye(4)

    def execute(self, trajectory: JointTrajectory) -> ExecutionResult:
        return ExecutionResult(True, 0.0, trajectory.positions[-1], trajectory.duration)

    def stop(self) -> None:
        self.stops += 1

    def safety_state(self) -> SafetyState:
        return SafetyState.NORMAL


class StillGripper(Gripper):
    specs = GripperSpecs(min_width=0.0, max_width=0.085, max_force=235.0, max_speed=0.15)

    def open(self, width=None, speed=None):
        return GripperResult(0.085, False)

    def close(self, speed=None, force=None):
        return GripperResult(0.0, False)

    def width(self) -> float:
        return 0.085


class BlankCamera(DepthCamera):
    specs = CameraSpecs("main", CameraIntrinsics(8, 6, 5.0, 5.0, 4.0, 3.0), 0.1, 3.0)

    def capture(self) -> CameraFrame:
        return CameraFrame(
            np.zeros((6, 8, 3), np.uint8), np.ones((6, 8), np.float32), self.specs.intrinsics, np.eye(4), 0.0
        )


def make_ctx(**sup: object) -> Context:
    cfg = CellConfig()
    for k, v in sup.items():
        setattr(cfg.supervisor, k, v)
    hw = CellHardware(StillArm(), StillGripper(), BlankCamera(), ManualClock())
    return Context(hw=hw, config=cfg, stages=None, rng=np.random.default_rng(0))


class Script:
    """Behaviours that return outcomes from per-state queues (the last one repeats) and may spend
    clock time or raise."""

    def __init__(self, **queues: list) -> None:
        self.queues = {S[k.upper()]: list(v) for k, v in queues.items()}
        self.calls: list[State] = []

    def behaviours(self):
        def make(state: State):
            def run(ctx: Context):
                self.calls.append(state)
                q = self.queues.get(state, [O.OK])
                item = q.pop(0) if len(q) > 1 else q[0]
                if isinstance(item, BaseException):
                    raise item
                if isinstance(item, tuple):  # (outcome, clock seconds to spend)
                    ctx.hw.clock.sleep(item[1])
                    item = item[0]
                ctx.reason = f"scripted {item.value}"
                return item

            return run

        return {s: make(s) for s in State if not s.terminal}


def path(result) -> list[tuple[str, str, str]]:
    return [(t.source, t.outcome, t.target) for t in result.transitions]


def test_table_is_consistent_and_dot_names_every_edge():
    check_table()
    dot = to_dot()
    for s, row in TABLE.items():
        for o, n in row.items():
            assert f'{s.value} -> {n.value} [label="{o.value}"]' in dot


def _broken(edit) -> dict:
    bad = {s: dict(r) for s, r in TABLE.items()}
    edit(bad)
    return bad


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.pop(S.UNLOCK), r"states without a row: \[<State.UNLOCK"),
        (lambda t: t[S.DONE].update({O.OK: S.PERCEIVE}), "terminal state DONE has exits"),
        (lambda t: t[S.GRASP].update({O.FAULT: S.RECOVER}), "state GRASP does not map FAULT to FAULT"),
        (lambda t: t[S.VERIFY].pop(O.TIMEOUT), "state VERIFY has no TIMEOUT exit"),
        (lambda t: t[S.DROP].update({O.PROTECTIVE_STOP: S.RECOVER}), "DROP: a protective stop must lead to UNLOCK"),
        (lambda t: t[S.GRASP].update({O.PROTECTIVE_STOP: S.FAULT}), "GRASP: a protective stop must lead to UNLOCK"),
        (lambda t: [r.pop(O.PROTECTIVE_STOP, None) for r in t.values()], r"from PERCEIVE: \['UNLOCK'\]"),
    ],
)
def test_check_table_names_each_broken_rule(edit, message):
    with pytest.raises(FsmError, match=message):
        check_table(_broken(edit))


def test_printed_table_and_graph():
    rows = format_table().splitlines()
    assert rows[0].split() == ["state", "outcome", "next"] and set(rows[1]) == {"-", " "}
    edges = [(s.value, o.value, n.value) for s, r in TABLE.items() for o, n in r.items()]
    assert [tuple(r.split()) for r in rows[2:]] == edges
    widths = [len(c) for c in rows[1].split("  ")]
    assert rows[1] == "  ".join("-" * w for w in widths) and widths[2] == len("next") + 4  # next's column: 8
    dot = to_dot()
    # a file Graphviz reads: the header as written, one statement per line
    assert dot.splitlines()[:3] == [
        "digraph cell_fsm {", "  rankdir=LR;", '  node [shape=box, style=rounded, fontname="Helvetica"];'
    ]  # fmt: skip
    assert all(line.endswith((";", "{", "}")) for line in dot.splitlines())
    assert dot.startswith("digraph cell_fsm {") and dot.endswith("}")
    assert "start -> PERCEIVE;" in dot
    assert "FAULT [shape=doublecircle];" in dot and "DONE [shape=doublecircle];" in dot
    assert "GRASP [shape=doublecircle]" not in dot


def test_check_table_rejects_a_dead_end():
    bad = {s: dict(r) for s, r in TABLE.items()}
    del bad[S.RECOVER][O.FAULT]
    with pytest.raises(FsmError, match="RECOVER"):
        check_table(bad)


def test_success_then_area_clear():
    script = Script(perceive=[O.OK, O.AREA_CLEAR], verify=[O.HOLDING])
    ctx = make_ctx()
    res = Runner(script.behaviours()).run_round(ctx)
    assert path(res) == [
        ("PERCEIVE", "ok", "SAMPLE"),
        ("SAMPLE", "ok", "SCORE"),
        ("SCORE", "ok", "PLAN"),
        ("PLAN", "ok", "GRASP"),
        ("GRASP", "ok", "VERIFY"),
        ("VERIFY", "holding", "DROP"),
        ("DROP", "ok", "PERCEIVE"),
        ("PERCEIVE", "area_clear", "DONE"),
    ]
    assert res.end_state is S.DONE and res.end_reason.startswith("area_clear")
    assert len(res.attempts) == 1
    rec = res.attempts[0]
    assert rec.attempt_index == 1 and rec.verify_success is True and rec.verify_outcome == "holding"
    assert [t["source"] for t in rec.transitions] == ["PERCEIVE", "SAMPLE", "SCORE", "PLAN", "GRASP", "VERIFY", "DROP"]
    assert all(t["reason"] for t in rec.transitions)
    assert "decision_wall_s" in rec.timings and "grasp_sim_s" in rec.timings


def test_plan_failure_tries_next_candidate_then_exhausts():
    script = Script(plan=[O.PLAN_FAILED, O.PLAN_FAILED, O.OK], verify=[O.HOLDING], perceive=[O.OK, O.OK, O.AREA_CLEAR])
    # second cycle: every plan fails until the candidates run out
    script.queues[S.PLAN] = [O.PLAN_FAILED, O.PLAN_FAILED, O.OK, O.PLAN_FAILED, O.CANDIDATES_EXHAUSTED]
    res = Runner(script.behaviours()).run_round(make_ctx())
    p = path(res)
    assert p[3:6] == [("PLAN", "plan_failed", "PLAN")] * 2 + [("PLAN", "ok", "GRASP")]
    assert p[-2:] == [("PLAN", "plan_failed", "PLAN"), ("PLAN", "candidates_exhausted", "DONE")]
    assert len(res.attempts) == 1  # planning failures are not grasp attempts
    assert res.end_state is S.DONE


def test_verify_failure_reperceives_and_two_failures_end_the_round():
    script = Script(verify=[O.MISSED])
    ctx = make_ctx(max_consecutive_failures=2)
    res = Runner(script.behaviours()).run_round(ctx)
    p = path(res)
    assert ("VERIFY", "missed", "RECOVER") in p and ("RECOVER", "ok", "PERCEIVE") in p
    assert p[-1] == ("PERCEIVE", "max_consecutive_failures", "DONE")
    assert len(res.attempts) == 2 and all(r.verify_success is False for r in res.attempts)
    assert ctx.consecutive_failures == 2


def test_success_resets_consecutive_failures():
    script = Script(verify=[O.MISSED, O.HOLDING, O.MISSED, O.MISSED])
    res = Runner(script.behaviours()).run_round(make_ctx(max_consecutive_failures=2))
    assert [r.verify_success for r in res.attempts] == [False, True, False, False]
    assert res.end_reason.startswith("max_consecutive_failures")


@pytest.mark.parametrize("released", [False, True])
def test_a_delivery_that_failed_after_the_release_is_not_a_failed_attempt(released: bool) -> None:
    """DROP stopped (the move home blocked) after it had let go over the bin: the object was
    delivered, so it is not a failure in a row; before, every DROP failure counted, and with the
    miss that followed ended the round with objects left."""
    script = Script(
        verify=[O.HOLDING, O.MISSED, O.HOLDING],
        drop=[O.EXECUTION_FAILED, O.OK],
        perceive=[O.OK, O.OK, O.OK, O.AREA_CLEAR],
    )
    behaviours = script.behaviours()
    drop = behaviours[S.DROP]

    def drop_after_release(ctx: Context) -> O:
        ctx.released_over_bin = released
        return drop(ctx)

    behaviours[S.DROP] = drop_after_release
    res = Runner(behaviours).run_round(make_ctx(max_consecutive_failures=2))
    assert res.attempts[0].extra["drop_outcome"] == "execution_failed"
    if released:
        assert len(res.attempts) == 3 and res.end_reason.startswith("area_clear"), res.end_reason
    else:
        assert len(res.attempts) == 2 and res.end_reason.startswith("max_consecutive_failures"), res.end_reason


def test_max_attempts_ends_the_round():
    script = Script(verify=[O.HOLDING])
    res = Runner(script.behaviours()).run_round(make_ctx(max_attempts=3))
    assert len(res.attempts) == 3 and path(res)[-1] == ("PERCEIVE", "max_attempts", "DONE")


def test_no_candidate_ends_the_round():
    res = Runner(Script(sample=[O.NO_CANDIDATE]).behaviours()).run_round(make_ctx())
    assert path(res)[-1] == ("SAMPLE", "no_candidate", "DONE") and res.attempts == []


def test_fault_stops_the_arm_and_ends_the_round():
    flushed = []

    class Log:
        def state(self, ctx, name):
            pass

        def flush(self):
            flushed.append(True)

    script = Script(grasp=[SafetyStopError("emergency stop pressed", kind="emergency")])
    ctx = make_ctx()
    ctx.log = Log()  # type: ignore[assignment]
    res = Runner(script.behaviours()).run_round(ctx)
    last = res.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("GRASP", "fault", "FAULT")
    assert "emergency stop pressed" in last.reason and "arm stopped" in last.reason
    assert ctx.hw.arm.stops == 1 and flushed
    assert res.end_state is S.FAULT
    assert len(res.attempts) == 1 and res.attempts[0].verify_success is False
    assert res.attempts[0].verify_outcome == "fault in GRASP"


def test_crashing_stage_is_a_fault_with_traceback():
    script = Script(score=[ZeroDivisionError("bad scorer")])
    ctx = make_ctx()
    res = Runner(script.behaviours()).run_round(ctx)
    assert res.end_state is S.FAULT and "ZeroDivisionError: bad scorer" in res.end_reason
    assert ctx.hw.arm.stops == 1
    assert "Traceback" in res.transitions[-1].error and "ZeroDivisionError" in res.transitions[-1].error


def test_a_state_over_its_budget_keeps_its_outcome_and_the_overrun_is_reported():
    """PLAN spends 45 s of clock time (budget 30 s) and GRASP 50 s (40 s): both keep what they did
    (before, the runner relabelled a finished state TIMEOUT: a delivery made with the speed slider
    lowered was a failed one, a finished recovery a FAULT), and the overruns are in the reasons and
    the attempt's row."""
    script = Script(plan=[(O.OK, 45.0)], grasp=[(O.OK, 50.0)], perceive=[O.OK, O.AREA_CLEAR], verify=[O.HOLDING])
    ctx = make_ctx()
    res = Runner(script.behaviours()).run_round(ctx)
    tr = res.transitions[3]
    assert (tr.source, tr.outcome, tr.target) == ("PLAN", "ok", "GRASP")
    assert "over its budget: 45.00 s > 30.00 s" in tr.reason and tr.state_clock_s == pytest.approx(45.0)
    assert ("GRASP", "ok", "VERIFY") in path(res) and res.end_state is S.DONE
    assert [r.verify_success for r in res.attempts] == [True]
    assert [o["state"] for o in res.attempts[0].extra["overruns"]] == ["PLAN", "GRASP"]
    assert ctx.hw.clock.now() == pytest.approx(95.0)


def test_device_timeout_in_grasp_counts_as_failed_attempt():
    script = Script(
        grasp=[DeviceTimeoutError("gripper did not answer"), O.OK],
        verify=[O.HOLDING],
        perceive=[O.OK, O.OK, O.AREA_CLEAR],
    )
    res = Runner(script.behaviours()).run_round(make_ctx())
    assert [r.verify_success for r in res.attempts] == [False, True]
    assert res.attempts[0].verify_outcome == "timeout"


def test_timeout_in_recover_is_a_fault():
    script = Script(verify=[O.MISSED], recover=[DeviceTimeoutError("the arm did not answer")])
    ctx = make_ctx()
    res = Runner(script.behaviours()).run_round(ctx)
    assert path(res)[-1] == ("RECOVER", "timeout", "FAULT") and ctx.hw.arm.stops == 1


def test_a_slow_recovery_that_finished_is_not_a_fault():
    script = Script(verify=[O.MISSED], recover=[(O.OK, 31.0)], perceive=[O.OK, O.AREA_CLEAR])
    res = Runner(script.behaviours()).run_round(make_ctx())
    assert ("RECOVER", "ok", "PERCEIVE") in path(res) and res.end_state is S.DONE


def test_repeated_perception_failure_ends_the_round():
    script = Script(perceive=[O.PERCEPTION_FAILED])
    res = Runner(script.behaviours()).run_round(make_ctx(max_perceive_failures=2))
    assert path(res)[-1] == ("PERCEIVE", "max_perception_failures", "DONE")
    assert [t.source for t in res.transitions].count("RECOVER") == 2


def test_undeclared_outcome_is_a_machine_error():
    with pytest.raises(FsmError, match="undeclared outcome 'holding'"):
        Runner(Script(sample=[O.HOLDING]).behaviours()).run_round(make_ctx())


def test_missing_behaviour_is_refused():
    b = Script().behaviours()
    del b[S.DROP]
    with pytest.raises(FsmError, match="DROP"):
        Runner(b)


def test_step_limit_turns_a_loop_into_a_fault():
    script = Script(plan=[O.PLAN_FAILED])  # a plan stage that never runs out of candidates
    res = Runner(script.behaviours(), max_steps=50).run_round(make_ctx())
    assert res.end_state is S.FAULT and "step limit 50" in res.end_reason


def test_observers_see_every_transition_and_attempt():
    seen: dict[str, list] = {"t": [], "a": []}

    class Obs:
        def on_transition(self, ctx, t):
            seen["t"].append(t)

        def on_attempt(self, ctx, rec):
            seen["a"].append(rec)

    script = Script(verify=[O.HOLDING, O.MISSED, O.MISSED])
    res = Runner(script.behaviours(), observers=[Obs()]).run_round(make_ctx())
    assert seen["t"] == res.transitions and seen["a"] == res.attempts and len(seen["a"]) == 3


def _pose(x: float, approach: tuple[float, float, float] = (0.0, 0.0, -1.0)) -> np.ndarray:
    a = np.asarray(approach, dtype=float)
    y = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = a, y, np.cross(a, y), (x, 0.0, 0.1)
    return T


class FixedScores:
    def score(self, candidates, cloud):
        return np.array([0.9, 0.8, 0.5])


@pytest.mark.parametrize("avoid", [True, False])
def test_a_failed_grasp_is_not_simply_repeated(avoid: bool):
    """After a miss the scene looks the same, so the same best grasp would win again; with
    avoid_failed_grasps SCORE ranks grasps like it (here: 1 cm away, same approach) last."""
    from behaviours import score
    from cell.types import Grasp

    chosen: list[int] = []
    script = Script(verify=[O.MISSED, O.HOLDING])
    beh = script.behaviours()

    def sample(ctx):
        ctx.candidates = [Grasp(_pose(0.50), 0.05), Grasp(_pose(0.51), 0.05), Grasp(_pose(0.60), 0.05)]
        return O.OK

    def plan(ctx):
        ctx.chosen_index = ctx.order[ctx.cursor]
        ctx.chosen = ctx.candidates[ctx.chosen_index]
        chosen.append(ctx.chosen_index)
        return O.OK

    beh.update({S.SAMPLE: sample, S.SCORE: score.run, S.PLAN: plan})
    ctx = make_ctx(avoid_failed_grasps=avoid, max_attempts=2)
    ctx.stages = FixedScores()
    res = Runner(beh).run_round(ctx)
    assert [r.verify_success for r in res.attempts] == [False, True]
    assert chosen == ([0, 2] if avoid else [0, 0])
    assert len(ctx.failed_grasps) == 1
    if avoid:
        assert res.attempts[1].extra["demoted_like_failed"] == 2


def test_like_failed_needs_both_nearby_and_a_similar_approach():
    from behaviours.score import like_failed

    failed = [_pose(0.5)]
    poses = [_pose(0.5), _pose(0.515), _pose(0.53), _pose(0.5, (1.0, 0.0, 0.0)), _pose(0.5, (0.0, 0.3, -0.95))]
    got = like_failed(poses, failed, radius=0.02, angle=np.deg2rad(30))
    assert got.tolist() == [True, True, False, False, True]


def _choosing(script: Script) -> dict:
    """The script's behaviours, PLAN choosing a grasp (what SCORE demotes after a failure)."""
    from cell.types import Grasp

    b = script.behaviours()
    plan = b[S.PLAN]

    def choose(ctx: Context) -> Outcome:
        ctx.chosen = Grasp(np.eye(4), 0.05)
        return plan(ctx)

    b[S.PLAN] = choose
    return b


def test_a_protective_stop_is_unlocked_and_the_round_goes_on():
    # GRASP stops protectively once; UNLOCK (the real behaviour's job, scripted here) and RECOVER
    script = Script(grasp=[SafetyStopError("pressed on the table with 41 N"), O.OK], verify=[O.HOLDING])
    ctx = make_ctx(max_attempts=2)
    res = Runner(_choosing(script)).run_round(ctx)
    path = [(t.source, t.outcome, t.target) for t in res.transitions]
    assert ("GRASP", "protective_stop", "UNLOCK") in path
    assert path[path.index(("GRASP", "protective_stop", "UNLOCK")) + 1] == ("UNLOCK", "ok", "RECOVER")
    assert res.end_state is S.DONE  # not a fault: the second attempt was made
    assert [a.verify_success for a in res.attempts] == [False, True]
    assert res.attempts[0].verify_outcome == "protective_stop"
    assert len(ctx.failed_grasps) == 1  # ranked like a failed grasp


def test_an_emergency_stop_in_any_state_is_a_fault():
    for state in ("grasp", "drop", "recover"):
        kw = {state: [SafetyStopError("e-stop", kind="emergency")]}
        if state == "recover":
            kw["verify"] = [O.MISSED]
        if state == "drop":
            kw["verify"] = [O.HOLDING]
        res = Runner(Script(**kw).behaviours()).run_round(make_ctx())
        last = res.transitions[-1]
        assert (last.outcome, last.target) == ("fault", "FAULT"), state


def test_unlocks_are_limited_per_round():
    from behaviours import unlock

    class StoppedArm(StillArm):
        def __init__(self) -> None:
            super().__init__()
            self.specs = dataclasses.replace(self.specs, unlock_wait_s=5.0)
            self.unlocks = 0

        def unlock_protective_stop(self) -> None:
            self.unlocks += 1

    script = Script(grasp=[SafetyStopError("stop")])  # every grasp ends in a protective stop
    b = script.behaviours()
    b[S.UNLOCK] = unlock.run
    ctx = make_ctx(max_unlocks=2, max_attempts=10, max_consecutive_failures=10)
    ctx.hw.arm = StoppedArm()
    t0 = ctx.hw.clock.now()
    res = Runner(b).run_round(ctx)
    assert ctx.hw.arm.unlocks == 2 and ctx.hw.clock.now() - t0 >= 10.0  # waited 5 s before each
    last = res.transitions[-1]
    assert (last.source, last.outcome, last.target) == ("UNLOCK", "give_up", "FAULT")
    assert "max 2" in last.reason


def test_an_arm_that_cannot_unlock_gives_up():
    from behaviours import unlock

    script = Script(grasp=[SafetyStopError("stop")])
    b = script.behaviours()
    b[S.UNLOCK] = unlock.run
    res = Runner(b).run_round(make_ctx())
    last = res.transitions[-1]
    assert (last.source, last.target) == ("UNLOCK", "FAULT") and "cannot unlock" in last.reason


def test_a_contact_backs_off_and_counts_as_a_failed_grasp():
    script = Script(grasp=[O.CONTACT, O.OK], verify=[O.HOLDING])
    ctx = make_ctx(max_attempts=2)
    res = Runner(_choosing(script)).run_round(ctx)
    path = [(t.source, t.outcome, t.target) for t in res.transitions]
    assert ("GRASP", "contact", "RECOVER") in path and res.end_state is S.DONE
    assert [a.verify_success for a in res.attempts] == [False, True] and len(ctx.failed_grasps) == 1


def test_an_object_lost_in_transit_is_a_failed_attempt_not_a_fault():
    script = Script(verify=[O.HOLDING], drop=[O.OBJECT_LOST])
    ctx = make_ctx(max_attempts=3, max_consecutive_failures=2)
    res = Runner(script.behaviours()).run_round(ctx)
    path = [(t.source, t.outcome, t.target) for t in res.transitions]
    assert ("DROP", "object_lost", "RECOVER") in path
    assert res.end_state is S.DONE and len(res.attempts) == 3  # the round went on until its attempt limit
    assert all(a.extra["drop_outcome"] == "object_lost" for a in res.attempts)
    assert all(a.verify_success for a in res.attempts)  # VERIFY's verdict stays what VERIFY said


# What each outcome must lead to, written out here and not read from TABLE: a change to the
# machine has to change this spec too (scripts/mutation.py --fsm-table checks that it would).
_RECOVERS = (S.PERCEIVE, S.SAMPLE, S.SCORE, S.PLAN, S.GRASP, S.VERIFY, S.DROP)
SPEC: dict[tuple[State, Outcome], State] = {
    **{(s, O.FAULT): S.FAULT for s in State if not s.terminal},
    **{(s, O.TIMEOUT): S.RECOVER for s in _RECOVERS},  # retreat home and look again
    (S.RECOVER, O.TIMEOUT): S.FAULT,  # a recovery that cannot finish is a fault
    (S.UNLOCK, O.TIMEOUT): S.FAULT,
    (S.PERCEIVE, O.OK): S.SAMPLE,
    (S.PERCEIVE, O.AREA_CLEAR): S.DONE,
    (S.PERCEIVE, O.PERCEPTION_FAILED): S.RECOVER,
    (S.PERCEIVE, O.STALE_FRAME): S.FAULT,  # the camera shows only an older scene: nothing moves on it
    (S.PERCEIVE, O.MAX_ATTEMPTS): S.DONE,
    (S.PERCEIVE, O.MAX_FAILURES): S.DONE,
    (S.PERCEIVE, O.MAX_PERCEPTION_FAILURES): S.DONE,
    (S.SAMPLE, O.OK): S.SCORE,
    (S.SAMPLE, O.NO_CANDIDATE): S.DONE,
    (S.SCORE, O.OK): S.PLAN,
    (S.SCORE, O.NO_CANDIDATE): S.DONE,
    (S.PLAN, O.OK): S.GRASP,
    (S.PLAN, O.PLAN_FAILED): S.PLAN,  # the next candidate
    (S.PLAN, O.CANDIDATES_EXHAUSTED): S.DONE,
    (S.GRASP, O.OK): S.VERIFY,
    (S.GRASP, O.EXECUTION_FAILED): S.RECOVER,
    (S.GRASP, O.CONTACT): S.RECOVER,
    (S.GRASP, O.PROTECTIVE_STOP): S.UNLOCK,
    (S.VERIFY, O.HOLDING): S.DROP,
    (S.VERIFY, O.MISSED): S.RECOVER,
    (S.DROP, O.OK): S.PERCEIVE,
    (S.DROP, O.OBJECT_LOST): S.RECOVER,
    (S.DROP, O.EXECUTION_FAILED): S.RECOVER,
    (S.DROP, O.PROTECTIVE_STOP): S.UNLOCK,
    (S.RECOVER, O.OK): S.PERCEIVE,
    (S.RECOVER, O.GIVE_UP): S.FAULT,
    (S.RECOVER, O.PROTECTIVE_STOP): S.UNLOCK,
    (S.UNLOCK, O.OK): S.RECOVER,
    (S.UNLOCK, O.GIVE_UP): S.FAULT,
}
# how a scripted round reaches each state before the outcome under test
_ROUTE = {
    S.PERCEIVE: [],
    S.SAMPLE: [(S.PERCEIVE, O.OK)],
    S.SCORE: [(S.PERCEIVE, O.OK), (S.SAMPLE, O.OK)],
    S.PLAN: [(S.PERCEIVE, O.OK), (S.SAMPLE, O.OK), (S.SCORE, O.OK)],
    S.GRASP: [(S.PERCEIVE, O.OK), (S.SAMPLE, O.OK), (S.SCORE, O.OK), (S.PLAN, O.OK)],
    S.VERIFY: [(S.PERCEIVE, O.OK), (S.SAMPLE, O.OK), (S.SCORE, O.OK), (S.PLAN, O.OK), (S.GRASP, O.OK)],
    S.RECOVER: [(S.PERCEIVE, O.PERCEPTION_FAILED)],
}
_ROUTE[S.DROP] = [*_ROUTE[S.VERIFY], (S.VERIFY, O.HOLDING)]
_ROUTE[S.UNLOCK] = [*_ROUTE[S.GRASP], (S.GRASP, O.PROTECTIVE_STOP)]


def test_the_spec_covers_the_table():
    assert set(SPEC) == {(s, o) for s, row in TABLE.items() for o in row}


@pytest.mark.parametrize("edge", sorted(SPEC, key=lambda e: (e[0], e[1])), ids=lambda e: f"{e[0]}-{e[1]}")
def test_each_outcome_leads_where_the_spec_says(edge):
    """A scripted round goes to the state, returns the outcome, and then faults wherever it is."""
    state, outcome = edge
    queues: dict[str, list] = {s.value.lower(): [] for s in State if not s.terminal}
    for s, o in [*_ROUTE[state], (state, outcome)]:
        queues.setdefault(s.value.lower(), []).append(o)
    for q in queues.values():
        q.append(O.FAULT)  # whatever comes next ends the round
    res = Runner(Script(**queues).behaviours()).run_round(make_ctx())
    steps = path(res)
    assert steps[: len(_ROUTE[state])] == [(s.value, o.value, SPEC[(s, o)].value) for s, o in _ROUTE[state]]
    assert steps[len(_ROUTE[state])] == (state.value, outcome.value, SPEC[edge].value)
