"""Recovery in the simulated cell, with the real stages and behaviours (issue #16): the guarded
approach backs off from a contact or closes where it stopped, a protective stop is unlocked and the
arm retreats along the way it came, an object lost in transit is a failed attempt, not a fault."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from behaviours import drop, grasp, recover, unlock, verify
from cell.config import CellConfig, load_config
from cell.execution.run_plan import GRASP_STAGES, ApproachGuard, execute_grasp_plan
from cell.experiment.sim.contact import SimContactPolicy
from cell.grasping.hand import ROBOTIQ_2F85
from cell.perception.pipeline import PerceptionResult
from cell.planning.grasp_motion import GraspPlan, plan_grasp, replan_from_contact
from cell.planning.scene import scene_from_config
from cell.supervisor.context import Context
from cell.supervisor.runner import Runner
from cell.supervisor.stages import RealStages
from cell.supervisor.states import Outcome as O
from cell.supervisor.states import State as S
from cell.types import Grasp, PointCloud
from robots.sim import backend, objects
from robots.types import JointTrajectory, SafetyState


def _cube_cloud(center_z: float = 0.025) -> np.ndarray:
    """What the camera sees of a 50 mm cube at (0.5, 0): points on its faces."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.025, 0.025, (3000, 3))
    ax = rng.integers(0, 3, 3000)
    pts[np.arange(3000), ax] = np.where(rng.uniform(size=3000) < 0.5, -0.025, 0.025)
    return pts + (0.5, 0.0, center_z)


def _top_down(y: float = 0.0) -> Grasp:
    T = np.eye(4)
    T[:3, 0], T[:3, 1] = (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)
    T[:3, 2] = np.cross(T[:3, 0], T[:3, 1])
    T[:3, 3] = (0.5, y, 0.03 + ROBOTIQ_2F85.tcp_offset)
    return Grasp(T, 0.05)


def _world(cfg: CellConfig, raised: bool):  # type: ignore[no-untyped-def]
    """A cube at (0.5, 0); ``raised``: standing on a 40 mm box the camera did not see."""
    cell = backend.make_backend(cfg)
    prims = objects.list_objects("primitives")
    if raised:
        cell.world.add_object(objects.find_object(prims, "box_60x60x40"), (0.5, 0.0, 0.021))
        cell.world.step(120)
    cube = cell.world.add_object(objects.find_object(prims, "cube_50"), (0.5, 0.0, 0.066 if raised else 0.026))
    cell.world.step(240)
    return cell, cube


def _plan(cfg: CellConfig, cell, cloud: np.ndarray, grasp):  # type: ignore[no-untyped-def]
    """The planning scene of ``cloud`` and ``grasp`` planned in it from where the arm stands."""
    scene = scene_from_config(RealStages(cfg, cell, scorer=object()).kin, cfg, cloud)
    plan = plan_grasp(grasp, cell.arm.joint_positions(), scene, cfg)
    assert isinstance(plan, GraspPlan), str(plan)
    return scene, plan


def _guard(cfg: CellConfig, scene) -> ApproachGuard:  # type: ignore[no-untyped-def]
    return ApproachGuard(10.0, 10, 0.1, lambda plan, q: replan_from_contact(plan, q, scene, cfg))


def _all_objects(cell) -> SimContactPolicy:  # type: ignore[no-untyped-def]
    return SimContactPolicy(cell.controls, lambda: [o.body_id for o in cell.world.objects])


@pytest.mark.slow
def test_a_contact_where_the_jaws_miss_the_target_backs_off() -> None:
    """A finger lands on the top of a cube the camera did not see: the approach stops there (no
    protective stop, no tracking error) and retraces its way to the pre-grasp pose."""
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, np.zeros((0, 3)), _top_down(y=0.045))
        ex = execute_grasp_plan(
            plan, cell, cfg, stages=GRASP_STAGES, contact=_all_objects(cell), guard=_guard(cfg, scene)
        )
        assert ex.backed_off and not ex.completed and ex.error is None, ex.reason
        assert ex.contact is not None and ex.contact.force > 10.0 and 0.0 < ex.contact.fraction < 1.0
        assert "close" not in ex.results  # never closed
        start = plan.stage("approach").trajectory.positions[0]
        assert np.abs(cell.arm.joint_positions() - start).max() < 5e-3  # back at the pre-grasp pose
        assert cell.arm.safety_state() is SafetyState.NORMAL
    finally:
        cell.close()


@pytest.mark.slow
def test_a_contact_where_the_jaws_straddle_the_target_closes_there() -> None:
    """The cube stands 40 mm higher than the camera saw: the palm touches its top before the planned
    depth, the perceived cube points lie between the jaws there, so the grasp closes there, the rest
    re-planned from where it stopped, and it holds."""
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=True)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        ex = execute_grasp_plan(
            plan, cell, cfg, stages=GRASP_STAGES, contact=_all_objects(cell), guard=_guard(cfg, scene)
        )
        assert ex.completed and ex.closed_early is not None and 0.0 < ex.closed_early < 0.05, ex.reason
        assert ex.plan is not plan and ex.plan.stage("lift").trajectory is not plan.stage("lift").trajectory
        assert ex.verify is not None and ex.verify.holding, ex.reason
        assert cell.world.aabb(cube.body_id)[0][2] > 0.1  # lifted
    finally:
        cell.close()


def _scripted_round(cfg: CellConfig, cell, plan: GraspPlan, scene_points: np.ndarray, extra=None):  # type: ignore[no-untyped-def]
    """One round with the real GRASP, VERIFY, DROP, RECOVER and UNLOCK on the simulated cell; the
    decision states scripted to choose ``plan`` once, then see the area clear."""
    stages = RealStages(cfg, cell, scorer=object(), contact=_all_objects(cell))
    seen = {"n": 0}

    def perceive(ctx: Context) -> O:
        seen["n"] += 1
        cloud = PointCloud(scene_points)
        ctx.perception = PerceptionResult(True, None, cloud, None, cloud)
        return O.OK if seen["n"] == 1 else O.AREA_CLEAR

    def choose(ctx: Context) -> O:
        ctx.chosen, ctx.plan = plan.grasp, plan
        return O.OK

    behaviours = {
        S.PERCEIVE: perceive,
        S.SAMPLE: lambda ctx: O.OK,
        S.SCORE: lambda ctx: O.OK,
        S.PLAN: choose,
        S.GRASP: grasp.run,
        S.VERIFY: verify.run,
        S.DROP: drop.run,
        S.RECOVER: recover.run,
        S.UNLOCK: unlock.run,
    }
    behaviours.update(extra or {})
    ctx = Context(hw=cell, config=cfg, stages=stages, rng=np.random.default_rng(0))
    return Runner(behaviours).run_round(ctx), ctx


@pytest.mark.slow
@pytest.mark.parametrize("preshape", [0.0, 0.01])
def test_a_protective_stop_in_the_pile_is_unlocked_and_the_arm_retreats_the_way_it_came(preshape: float) -> None:
    """Unguarded (the guard switched off), the palm presses on the raised cube: the simulated arm
    stops protectively; UNLOCK releases it and RECOVER goes home by retracing the approach (the
    start is in the observed cloud, where no path can be planned); the round ends normally. With a
    pre-shape the jaws stand between closed and open, yet nothing was closed on: before, RECOVER
    took that for an object and carried empty jaws from the contact pose to the bin, knocking the
    cube off its box."""
    cfg = load_config(overrides=["planning.approach_guard_force=0", f"planning.preshape_clearance={preshape}"])
    cell, cube = _world(cfg, raised=True)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        assert (plan.opening is not None) == (preshape > 0)
        before = np.asarray(cell.world.aabb(cube.body_id)[0])
        res, ctx = _scripted_round(cfg, cell, plan, _cube_cloud())
        path = [(t.source, t.outcome, t.target) for t in res.transitions]
        assert ("GRASP", "protective_stop", "UNLOCK") in path, path
        assert ("UNLOCK", "ok", "RECOVER") in path and ("RECOVER", "ok", "PERCEIVE") in path
        assert res.end_state is S.DONE, res.end_reason
        assert cell.arm.safety_state() is SafetyState.NORMAL
        assert np.abs(cell.arm.joint_positions() - np.asarray(cfg.robot.home)).max() < 1e-2
        assert res.attempts[0].verify_success is False and res.attempts[0].verify_outcome == "protective_stop"
        assert "recover_held" not in res.attempts[0].extra  # nothing was taken for held
        assert np.abs(np.asarray(cell.world.aabb(cube.body_id)[0]) - before).max() < 0.01  # left where it stood
    finally:
        cell.close()


@pytest.mark.slow
def test_an_object_dropped_in_transit_is_a_failed_attempt_and_the_round_goes_on() -> None:
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())

        def slips(ctx: Context) -> O:  # the cube slips out of the hand as the transit begins
            p.resetBasePositionAndOrientation(
                cube.body_id, (0.5, 0.25, 0.03), (0, 0, 0, 1), physicsClientId=cell.world.client
            )
            return drop.run(ctx)

        res, _ = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: slips})
        path = [(t.source, t.outcome, t.target) for t in res.transitions]
        assert ("VERIFY", "holding", "DROP") in path and ("DROP", "object_lost", "RECOVER") in path, path
        assert res.end_state is S.DONE  # perceived again (scripted: clear), not a fault
        assert res.attempts[0].extra["drop_outcome"] == "object_lost"
        assert cell.arm.safety_state() is SafetyState.NORMAL
    finally:
        cell.close()


@pytest.mark.slow
def test_a_jaw_width_that_is_not_a_number_on_the_way_to_the_bin_is_a_fault() -> None:
    """Before: DROP's 'object lost' test (width <= closed) let NaN through as 'still held', and the
    jaws opened over the bin on a reading that says nothing. Now the round ends in FAULT there,
    the arm stopped and the jaws not opened."""
    cfg = CellConfig()
    cell, _ = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        opened: list[object] = []

        def broken_sensor(ctx: Context) -> O:
            real_open = cell.gripper.open
            cell.gripper.width = lambda: float("nan")  # type: ignore[method-assign]
            cell.gripper.open = lambda *a, **k: (opened.append(a), real_open(*a, **k))[1]  # type: ignore[method-assign]
            return drop.run(ctx)

        res, _ = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: broken_sensor})
        last = res.transitions[-1]
        assert (last.source, last.outcome, last.target) == ("DROP", "fault", "FAULT"), res.transitions
        assert "SensorError" in last.reason and "jaw width" in last.reason and "arm stopped" in last.reason
        assert not opened  # nothing let go on a reading that says nothing
    finally:
        cell.close()


@pytest.mark.slow
def test_the_supervisors_grasp_is_guarded_closes_early_and_delivers() -> None:
    """The real GRASP through RealStages (not a guard built by the test): the cube stands higher
    than planned, the approach stops at the contact and closes there, DROP goes on with the lift and
    transit re-planned from there, and the cube is delivered."""
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=True)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        dropped_with: list[GraspPlan] = []

        def drop_seen(ctx: Context) -> O:
            dropped_with.append(ctx.plan)
            return drop.run(ctx)

        res, _ = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: drop_seen})
        path = [(t.source, t.outcome, t.target) for t in res.transitions]
        assert ("GRASP", "ok", "VERIFY") in path and ("DROP", "ok", "PERCEIVE") in path, path
        contact = res.attempts[0].extra["approach_contact"]
        assert contact["closed_early_m"] is not None and 0.0 < contact["closed_early_m"] < 0.05, contact
        # DROP went on with the re-planned rest: its transit starts where the re-planned lift ended
        (used,) = dropped_with
        assert used is not plan
        assert res.attempts[0].extra["drop"] == {**used.drop, "replanned": True}  # the row: the drop that ran
        lift_end = used.stage("lift").trajectory.positions[-1]
        assert np.allclose(used.stage("transit").trajectory.positions[0], lift_end)
        assert res.attempts[0].verify_success is True
        assert cell.arm.safety_state() is SafetyState.NORMAL
    finally:
        cell.close()


@pytest.mark.slow
def test_the_supervisors_grasp_backs_off_a_contact_beside_the_target() -> None:
    cfg = CellConfig()
    cell, _ = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, np.zeros((0, 3)), _top_down(y=0.045))
        res, _ = _scripted_round(cfg, cell, plan, np.zeros((0, 3)))
        path = [(t.source, t.outcome, t.target) for t in res.transitions]
        assert ("GRASP", "contact", "RECOVER") in path, path
        assert res.attempts[0].extra["approach_contact"]["backed_off"] is True
        assert cell.arm.safety_state() is SafetyState.NORMAL
    finally:
        cell.close()


def _held_then_failed_drop(ctx: Context) -> O:
    ctx.reason = "scripted: the move to the bin did not start"  # the arm at the lift's end, holding
    return O.EXECUTION_FAILED


@pytest.mark.slow
@pytest.mark.parametrize("carry", [True, False])
def test_an_object_held_at_recover_is_carried_to_the_bin_or_put_back(
    carry: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: RECOVER opened the jaws wherever the arm stood and the lifted cube fell. Now it is
    carried to the bin (a transit planned from there) or, with no carry, put back where it was
    taken (the lift retraced) before the jaws open."""
    from cell.execution import held

    if not carry:
        monkeypatch.setattr(held, "plan_carry", lambda *a, **k: "in_collision (scripted)")
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        res, ctx = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: _held_then_failed_drop})
        rec = next(t for t in res.transitions if t.source == "RECOVER")
        assert rec.outcome == "ok" and res.end_state is S.DONE, res.transitions
        where = cell.world.aabb(cube.body_id)
        centre = (np.asarray(where[0]) + np.asarray(where[1])) / 2
        if carry:
            assert "carried to the bin" in rec.reason
            assert np.linalg.norm(centre[:2] - np.asarray(cfg.world.bin_center[:2])) < 0.1, centre
        else:
            assert "put back where it was taken" in rec.reason and "in_collision (scripted)" in rec.reason
            assert np.linalg.norm(centre[:2] - (0.5, 0.0)) < 0.01 and where[0][2] < 0.005, where  # on the table
        assert res.attempts[0].extra["recover_held"] in rec.reason
    finally:
        cell.close()


@pytest.mark.slow
def test_an_object_held_with_nowhere_to_let_it_go_stops_the_arm_holding_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from cell.execution import held

    monkeypatch.setattr(held, "plan_carry", lambda *a, **k: "no_ik (scripted)")
    monkeypatch.setattr(held, "retrace", lambda *a, **k: None)
    cfg = CellConfig()
    cell, cube = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        res, _ = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: _held_then_failed_drop})
        last = res.transitions[-1]
        assert (last.source, last.outcome, last.target) == ("RECOVER", "give_up", "FAULT"), res.transitions
        assert "nowhere checked to let it go" in last.reason and "arm stopped" in last.reason
        assert cell.world.aabb(cube.body_id)[0][2] > 0.05  # still in the hand, up in the air
    finally:
        cell.close()


@pytest.mark.slow
def test_an_object_as_wide_as_the_open_jaws_is_carried_not_let_go() -> None:
    """Before: RECOVER judged 'held' from the jaw width alone, so an object whose width reads as
    open (the foam brick at 82.7 mm of 85, which VERIFY holds by the close's object detection) was
    let go where the arm stood. Here the open end is widened (``verify_open_margin``) so the 50 mm
    cube reads as open: VERIFY holds it on the gripper's detection, and so does RECOVER now."""
    cfg = load_config(overrides=["planning.verify_open_margin=0.04"])
    cell, cube = _world(cfg, raised=False)
    try:
        scene, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        res, ctx = _scripted_round(cfg, cell, plan, _cube_cloud(), {S.DROP: _held_then_failed_drop})
        ver = next(t for t in res.transitions if t.source == "VERIFY")
        assert ver.outcome == "holding", res.transitions  # held by the detection, near the open end
        rec = next(t for t in res.transitions if t.source == "RECOVER")
        assert rec.outcome == "ok" and "carried to the bin" in rec.reason, rec.reason
        where = cell.world.aabb(cube.body_id)
        centre = (np.asarray(where[0]) + np.asarray(where[1])) / 2
        assert np.linalg.norm(centre[:2] - np.asarray(cfg.world.bin_center[:2])) < 0.1, centre
    finally:
        cell.close()


def test_after_the_release_an_open_width_is_not_an_object(monkeypatch: pytest.MonkeyPatch) -> None:
    """The close detected an object, then the release opened the jaws: a RECOVER after that (the
    move home stopped) must not carry 'it' to the bin again."""
    from types import SimpleNamespace

    from cell.supervisor.records import GraspExecution
    from robots.types import GripperResult

    calls: list[str] = []
    specs = SimpleNamespace(min_width=0.0, max_width=0.085)
    gripper = SimpleNamespace(specs=specs, width=lambda: 0.084, open=lambda: calls.append("open"))
    stages = SimpleNamespace(
        put_away_held=lambda ctx: (
            calls.append("put_away") or SimpleNamespace(result=SimpleNamespace(completed=True), how="x")
        ),
        retreat_home=lambda ctx: SimpleNamespace(completed=True),
    )
    for opened, want in ((False, ["put_away", "open"]), (True, ["open"])):
        calls.clear()
        ctx = SimpleNamespace(
            config=CellConfig(), hw=SimpleNamespace(gripper=gripper), stages=stages, recover_count=0, reason="",
            execution=GraspExecution(True, gripper=GripperResult(0.084, True), sequence=["close"]), jaws_opened=opened,
        )  # fmt: skip
        assert recover.run(ctx) is O.OK  # type: ignore[arg-type]
        assert calls == want, (opened, calls)


def test_the_release_marks_the_jaws_opened(monkeypatch: pytest.MonkeyPatch) -> None:
    stages = RealStages(CellConfig(), hw=None, scorer=object())  # type: ignore[arg-type]
    from types import SimpleNamespace

    ran: list[tuple[str, ...]] = []
    for release_ok in (True, False):
        ran.clear()

        def run(ctx, names, ok=release_ok):  # type: ignore[no-untyped-def]
            ran.append(names)
            return SimpleNamespace(completed=ok or names != ("release",))

        monkeypatch.setattr(stages, "_run_stages", run)
        ctx = SimpleNamespace(jaws_opened=False)
        stages.release_and_home(ctx)  # type: ignore[arg-type]
        # a release that did not run leaves the close's detection in force (the object may be held)
        assert ctx.jaws_opened is release_ok and ran == ([("release",), ("home",)] if release_ok else [("release",)])


def test_a_replan_after_contact_the_arm_would_refuse_backs_off_instead(monkeypatch: pytest.MonkeyPatch) -> None:
    """The lift and transit re-planned from a contact were not asked of the arm (PLAN's
    ``check_motion``): one leaving a UR's workspace box was refused mid-attempt, a FAULT."""
    from robots.errors import InvalidTrajectoryError

    cfg = CellConfig()
    cell, _ = _world(cfg, raised=False)
    try:
        _, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        stages = RealStages(cfg, cell, scorer=object())  # type: ignore[arg-type]
        ctx = Context(hw=cell, config=cfg, stages=stages, rng=np.random.default_rng(0))
        cloud = PointCloud(_cube_cloud())
        ctx.perception = PerceptionResult(True, None, cloud, None, cloud)
        guard = stages.approach_guard(ctx)
        assert guard is not None and guard.replan is not None
        q_stop = plan.stage("approach").trajectory.positions[-3]  # stopped just short of the grasp
        assert isinstance(guard.replan(plan, q_stop), GraspPlan)

        def refuse(trajectory: object) -> None:
            raise InvalidTrajectoryError("servo target 9: TCP leaves the workspace box")

        monkeypatch.setattr(cell.arm, "check_motion", refuse)
        why = guard.replan(plan, q_stop)
        assert isinstance(why, str) and why.startswith("arm_refuses") and "workspace box" in why
    finally:
        cell.close()


def test_the_way_back_up_the_lift_is_timed_from_wherever_along_it_the_arm_stopped() -> None:
    """A held object's put-back retraces the lift. An arm stopped a hair past one of the lift's
    samples gave waypoints TOPP-RA could not time from 14 of 21 points along it, and RECOVER gave
    up holding the object ("the arm is not on the way it came", 0.00065 rad from it)."""
    from types import SimpleNamespace

    from cell.execution.retreat import retrace

    cfg = CellConfig()
    cell, _ = _world(cfg, raised=False)
    try:
        _, plan = _plan(cfg, cell, _cube_cloud(), _top_down())
        came = [plan.stage("lift").trajectory, plan.stage("transit").trajectory]
        lift = came[0].positions
        for i in range(0, len(lift), max(1, len(lift) // 20)):
            q = lift[i] + 1e-4
            arm = SimpleNamespace(joint_positions=lambda q=q: q, specs=cell.arm.specs)
            back = retrace(arm, came, cfg.planning.approach_speed_scale)
            assert isinstance(back, JointTrajectory), (i, back)
            assert np.abs(back.positions[0] - q).max() < 1e-9 and np.linalg.norm(back.positions[-1] - lift[0]) < 1e-3
        far = SimpleNamespace(joint_positions=lambda: lift[0] + 0.2, specs=cell.arm.specs)
        assert "not on the way it came" in str(retrace(far, came, cfg.planning.approach_speed_scale))
    finally:
        cell.close()
