"""NaN and inf can never switch a safety check off (issue #19, finding 1).

Two layers: the config refuses a non-finite value in every float field and a limit beyond its
sane bound, naming the field; and the pre-motion checks themselves are written so that a
non-finite limit or measurement fails them (a specs object built around the config still cannot
let motion through)."""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Iterator

import numpy as np
import pytest
from fakes.rtde import FakeController, fake_rtde_factory
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from cell.config import CellConfig, ConfigError, load_config
from robots.errors import InvalidTrajectoryError
from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.trajectory_check import check_trajectory
from robots.types import ArmSpecs, JointTrajectory
from robots.ur import URArm
from robots.ur.checks import ur_specs
from robots.ur.streaming import check_stream, resample

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])
NON_FINITE = (math.nan, math.inf, -math.inf)


def _bare(a: object) -> object:
    return typing.get_args(a)[0] if typing.get_origin(a) is typing.Annotated else a


def _float_paths(model: type[BaseModel], prefix: str = "") -> Iterator[tuple[str, int | None, int]]:
    """(dotted field path, index in a tuple or None, tuple length) of every float in the config."""
    for name, info in model.model_fields.items():
        path = f"{prefix}{name}"
        ann = info.annotation
        args = [a for a in typing.get_args(ann) if a is not type(None)] if isinstance(ann, types.UnionType) else [ann]
        for a in map(_bare, args):
            if isinstance(a, type) and issubclass(a, BaseModel):
                yield from _float_paths(a, path + ".")
            elif a is float:
                yield path, None, 0
            elif typing.get_origin(a) is tuple and typing.get_args(a):
                items = [_bare(x) for x in typing.get_args(a)]
                if all(x is float for x in items):
                    for i in range(len(items)):
                        yield path, i, len(items)


FLOAT_FIELDS = sorted(set(_float_paths(CellConfig)))


def _default(path: str) -> object:
    node: object = CellConfig()
    for part in path.split("."):
        node = getattr(node, part)
    return node


def _literal(v: float) -> str:
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def _override(path: str, index: int | None, n: int, value: str) -> str:
    if index is None:
        return f"{path}={value}"
    base = _default(path)
    items = list(base) if base is not None else [0.0] * n  # type: ignore[call-overload]
    items[index] = value  # type: ignore[call-overload]
    return f"{path}=[{', '.join(str(x) for x in items)}]"


def test_the_config_has_float_fields_to_check() -> None:
    paths = {p for p, _, _ in FLOAT_FIELDS}
    wanted = (
        "hardware.ur.velocity_limits",
        "hardware.ur.workspace_min",
        "hardware.ur.max_tracking_error",
        "hardware.ur.start_tolerance",
        "robot.acceleration_limits",
        "robot.base_yaw",
        "sim.settle_time",
    )
    assert set(wanted) <= paths
    assert len(FLOAT_FIELDS) > 100


@pytest.mark.parametrize(
    "path,index,n", FLOAT_FIELDS, ids=[f"{p}[{i}]" if i is not None else p for p, i, _ in FLOAT_FIELDS]
)
def test_every_float_field_refuses_non_finite_values(path: str, index: int | None, n: int) -> None:
    for v in NON_FINITE:
        with pytest.raises(ConfigError) as err:
            load_config(overrides=[_override(path, index, n, _literal(v))])
        loc = path if index is None else f"{path}.{index}"
        assert loc in str(err.value), str(err.value)


@pytest.mark.parametrize(
    "override",
    [
        "hardware.ur.velocity_limits=[1e9, 1.0, 1.0, 1.0, 1.0, 1.0]",
        "hardware.ur.lower_limits=[-1e9, -6.0, -3.0, -6.0, -6.0, -6.0]",
        "hardware.ur.upper_limits=[1e9, 6.0, 3.0, 6.0, 6.0, 6.0]",
        "hardware.ur.workspace_min=[-1e9, -0.85, 0.02]",
        "hardware.ur.workspace_max=[0.85, 0.85, 1e9]",
        "hardware.ur.max_tracking_error=1e9",
        "hardware.ur.start_tolerance=1e9",
        "robot.acceleration_limits=[1e9, 5.0, 5.0, 8.0, 8.0, 8.0]",
        "sim.contact_force_limit=1e9",
        "sim.settle_time=1e9",
        "supervisor.rounds=1000000000",
        "scene.seed=-5",
    ],
)
def test_limits_have_sane_bounds(override: str) -> None:
    field = override.split("=")[0]
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_config(overrides=[override])


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(FLOAT_FIELDS),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(NON_FINITE)),
)
def test_any_value_in_any_float_field_is_finite_or_refused(field: tuple[str, int | None, int], value: float) -> None:
    path, index, n = field
    lit = _literal(value) if not math.isfinite(value) else repr(value)
    try:
        cfg = load_config(overrides=[_override(path, index, n, lit)])
    except ConfigError as exc:
        section, _, name = path.rpartition(".")
        assert section in str(exc) and name in str(exc), str(exc)
        return
    got = _default_in(cfg, path)
    got = got if index is None else got[index]  # type: ignore[index]
    assert got is None or math.isfinite(got)


def _default_in(cfg: CellConfig, path: str) -> object:
    node: object = cfg
    for part in path.split("."):
        node = getattr(node, part)
    return node


# --- the checks themselves ---------------------------------------------------------------------
def _specs(**change: object) -> ArmSpecs:
    base = ur_specs(URConfig(), RobotConfig())
    return ArmSpecs(**{**base.__dict__, **change})  # type: ignore[arg-type]


def _move(q0: np.ndarray, dq: np.ndarray, duration: float = 0.5, n: int = 40) -> JointTrajectory:
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    sdd = 0.5 * (np.pi / duration) ** 2 * np.cos(np.pi * t / duration)
    return JointTrajectory(t, q0 + s[:, None] * dq, sd[:, None] * dq, sdd[:, None] * dq)


FAST = _move(HOME, np.array([2.0, 0, 0, 0, 0, 0]), duration=0.2)  # ~15 rad/s peak: over the velocity limits


@pytest.mark.parametrize("field", ["lower_limits", "upper_limits", "velocity_limits", "acceleration_limits"])
@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
def test_a_non_finite_limit_fails_the_trajectory_check(field: str, value: float) -> None:
    slow = _move(HOME, np.full(6, 0.05))
    check_trajectory(slow, _specs(), current=HOME)  # fine with the real limits
    bad = np.array(getattr(_specs(), field), dtype=float)
    bad[0] = value
    with pytest.raises(InvalidTrajectoryError, match="not finite"):
        check_trajectory(slow, _specs(**{field: bad}), current=HOME)


def test_a_non_finite_tracking_bound_fails_the_check() -> None:
    for v in NON_FINITE:
        with pytest.raises(InvalidTrajectoryError, match="max_tracking_error"):
            check_trajectory(_move(HOME, np.full(6, 0.05)), _specs(max_tracking_error=v), current=HOME)


@pytest.mark.parametrize("value", [*NON_FINITE, 1e9])
def test_the_start_check_fails_on_non_finite_joints_or_tolerance(value: float) -> None:
    slow = _move(HOME, np.full(6, 0.05))
    with pytest.raises(InvalidTrajectoryError, match="current|start"):
        check_trajectory(slow, _specs(), current=np.where(np.arange(6) == 2, value, HOME))
    if not math.isfinite(value):
        with pytest.raises(InvalidTrajectoryError, match="start_tolerance"):
            check_trajectory(slow, _specs(), current=HOME, start_tolerance=value)


@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
def test_the_stream_check_fails_on_non_finite_bounds(value: float) -> None:
    s = resample(_move(HOME, np.full(6, 0.05)), 500.0)
    ok = dict(
        joint_names=_specs().joint_names,
        lower=_specs().lower_limits,
        upper=_specs().upper_limits,
        velocity_limits=_specs().velocity_limits,
        acceleration_limits=_specs().acceleration_limits,
        workspace_min=np.array([-0.85, -0.85, 0.02]),
        workspace_max=np.array([0.85, 0.85, 1.0]),
        model="ur5e",
        tcp_offset=0.1503,
    )
    check_stream(s, **ok)  # type: ignore[arg-type]
    for key in ("lower", "upper", "velocity_limits", "acceleration_limits", "workspace_min", "workspace_max"):
        arr = np.array(ok[key], dtype=float)
        arr[0] = value
        with pytest.raises(InvalidTrajectoryError):
            check_stream(s, **{**ok, key: arr})  # type: ignore[arg-type]


def test_nan_velocity_limits_let_no_servo_target_through_the_ur_driver() -> None:
    """The finding: with velocity_limits=[nan, ...] (the config bypassed), 151 servoJ targets at
    10 rad/s went out. Now nothing is sent."""
    robot = FakeController(q=HOME.copy())
    cfg = URConfig.model_construct(**{**URConfig().model_dump(), "velocity_limits": (math.nan,) * 6, "host": "fake"})
    arm = URArm(cfg, RobotConfig(), rtde_factory=fake_rtde_factory(robot))
    try:
        with pytest.raises(InvalidTrajectoryError):
            arm.execute(FAST)
        assert robot.motion_commands() == []
    finally:
        arm.disconnect()


def test_a_tool_pose_below_the_table_fails_with_a_nan_workspace() -> None:
    robot = FakeController(q=HOME.copy())
    cfg = URConfig.model_construct(**{**URConfig().model_dump(), "workspace_min": (-0.85, -0.85, math.nan)})
    arm = URArm(cfg, RobotConfig(), rtde_factory=fake_rtde_factory(robot))
    try:
        with pytest.raises(InvalidTrajectoryError, match="workspace"):
            arm.execute(_move(HOME, np.full(6, 0.05)))
        assert robot.motion_commands() == []
    finally:
        arm.disconnect()


@pytest.mark.parametrize(
    "override",
    [
        "world.table_top_z=-4503599627370497.0",
        "world.work_area_center=[1e17, 0.0]",
        "robot.base_position=[0, 0, 1e300]",
    ],
)
def test_a_world_coordinate_far_beyond_any_cell_is_refused_naming_its_field(override: str) -> None:
    """Hypothesis found it: a table top at -4.5e15 m made the crop's 5 cm and 40 cm margins round
    away, and the error named the perception crop, not the field that was set."""
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=[override])
    field = override.split("=")[0]
    section, _, name = field.rpartition(".")
    assert section in str(exc.value) and name in str(exc.value), str(exc.value)
