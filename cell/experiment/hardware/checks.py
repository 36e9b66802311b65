"""What a hardware run checks before the first motion, each problem naming its config field.

The cell's geometry has one description (``[robot]``, ``[world]``: the planner plans against it)
and the arm's limits are ``[hardware.ur]``'s. On a real cell the simulator's defaults describe the
wrong cell, so a hardware run needs the home pose, the bin, the workspace box and the speed
scaling set in its config, and then checks that they fit together: home inside the joint limits
and the box, the drop pose above the bin inside the box and reachable, the work area inside the
box, the state timeouts long enough at that speed, and the controller ready (no stop, the speed
slider not at 0).
"""

from __future__ import annotations

import numpy as np

from cell.config import CellConfig
from cell.config.supervisor import StateTimeouts
from cell.errors import UserError
from cell.grasping.hand import ROBOTIQ_2F85, HandGeometry
from cell.planning.grasp_motion import drop_pose_candidates
from cell.planning.kinematics import Kinematics, kinematics_from_config
from cell.supervisor.stages import RealStages
from robots.hal import CellHardware
from robots.hardware_backend import NoCamera
from robots.types import SafetyState
from robots.ur.arm import world_T_base
from robots.ur.kinematics import flange_poses, tcp_poses

# fields a hardware run must have set (in the config file or with --set): their defaults are the simulated cell's
REQUIRED = (
    ("robot", "home"),
    ("world", "bin_center"),
    ("hardware.ur", "workspace_min"),
    ("hardware.ur", "workspace_max"),
    ("hardware.ur", "speed_scaling"),
)
MOTION_STATES = ("grasp", "drop", "recover")  # their time grows as the speed drops
WORK_AREA_CHECK_HEIGHT = 0.05  # m above the table: the TCP must be able to be there over the whole work area


def _section(config: CellConfig, path: str) -> object:
    node: object = config
    for part in path.split("."):
        node = getattr(node, part)
    return node


def missing_fields(config: CellConfig) -> list[str]:
    """The fields a hardware run needs measured that still hold the simulated cell's value. By value,
    not by whether the file sets them: a config written by `cell config` or copied from a run
    folder sets every field, and passed this check with the simulated home, bin, box and full speed."""
    default, confirmed = CellConfig(), set(config.hardware.confirmed_defaults)
    names = {f"{path}.{name}" for path, name in REQUIRED}
    out = [f"hardware.confirmed_defaults: {c!r} is not one of {sorted(names)}" for c in sorted(confirmed - names)]
    for path, name in REQUIRED:
        value = getattr(_section(config, path), name)
        if value == getattr(_section(default, path), name) and f"{path}.{name}" not in confirmed:
            out.append(
                f"{path}.{name} = {value} is the simulated cell's default: measure yours and set it (if it is"
                f" also yours, list '{path}.{name}' in hardware.confirmed_defaults)"
            )
    return out


def _in_box(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(p >= lo) and np.all(p <= hi))


def geometry_problems(config: CellConfig, kin: Kinematics) -> list[str]:
    ur, out = config.hardware.ur, []
    lo, hi = np.asarray(ur.workspace_min, float), np.asarray(ur.workspace_max, float)
    box = f"the workspace box hardware.ur.workspace_min/max {tuple(lo)} .. {tuple(hi)} (robot base frame)"
    home = np.asarray(config.robot.home, float)
    lower, upper = np.asarray(ur.lower_limits), np.asarray(ur.upper_limits)
    for j in np.flatnonzero((home < lower) | (home > upper)):
        out.append(f"robot.home[{j}] = {home[j]:.4f} rad is outside hardware.ur limits [{lower[j]}, {upper[j]}]")
    for what, T in (("TCP", tcp_poses(home, ur.model, ur.tcp_offset)), ("flange", flange_poses(home, ur.model))):
        if not _in_box(T[:3, 3], lo, hi):
            out.append(f"robot.home: the {what} at {tuple(np.round(T[:3, 3], 3))} m leaves {box}")
    base_T_world = np.linalg.inv(world_T_base(config.robot))
    pl = config.planning
    # the drop goes as high as drop_height and as low as min_drop_height: both ends must be safe
    heights = {"drop_height": pl.drop_height}
    if pl.min_drop_height < pl.drop_height:
        heights["min_drop_height"] = pl.min_drop_height
    # centring the held object moves the TCP up to drop_max_offset from the bin's centre in x and y
    d = pl.drop_max_offset if pl.drop_centre == "object" else 0.0
    offsets = [(0.0, 0.0)] + ([(sx * d, sy * d) for sx in (-1, 1) for sy in (-1, 1)] if d > 0 else [])
    for field, height in heights.items():
        drops = drop_pose_candidates(config, height=height)
        outside = None
        for dx, dy in offsets:
            p_drop = (base_T_world @ (drops[0][:, 3] + np.array([dx, dy, 0.0, 0.0])))[:3]
            if not _in_box(p_drop, lo, hi):
                outside = "" if dx == dy == 0.0 else f" moved ({dx:+.3f}, {dy:+.3f}) m (planning.drop_max_offset)"
                break
        if outside is not None:
            out.append(
                f"world.bin_center: the drop pose {height} m above the bin (planning.{field}){outside} "
                f"is at {tuple(np.round(p_drop, 3))} m, outside {box}"
            )
        elif not any(kin.ik_nearest(T, home) is not None for T in drops):
            out.append(
                f"world.bin_center: no IK for the drop pose {height} m above the bin at {config.world.bin_center} "
                f"(planning.{field})"
            )
    cx, cy = config.world.work_area_center
    h, z = config.world.work_area_size / 2, config.world.table_top_z + WORK_AREA_CHECK_HEIGHT
    for dx, dy in ((-h, -h), (-h, h), (h, -h), (h, h)):
        p = (base_T_world @ np.array([cx + dx, cy + dy, z, 1.0]))[:3]
        if not _in_box(p, lo, hi):
            out.append(
                f"world.work_area_center/size: the corner ({cx + dx:.3f}, {cy + dy:.3f}) m, "
                f"{WORK_AREA_CHECK_HEIGHT} m above the table, is outside {box}"
            )
            break
    return out + crop_problems(config)


def crop_problems(config: CellConfig) -> list[str]:
    """A crop set in [perception] must hold the work area from the table top up (an unset one
    follows [world]): a crop beside it left the cloud empty, and rounds ended "area clear"."""
    p = config.perception
    if p.crop_source != "set":
        return []
    lo, hi = np.asarray(p.crop_min, float), np.asarray(p.crop_max, float)
    (cx, cy), h, z = config.world.work_area_center, config.world.work_area_size / 2, config.world.table_top_z
    box = f"perception.crop_min/max {tuple(lo.tolist())} .. {tuple(hi.tolist())} (world)"
    if not (lo[0] <= cx - h and cx + h <= hi[0] and lo[1] <= cy - h and cy + h <= hi[1]):
        area = f"({cx - h:.3f}..{cx + h:.3f}, {cy - h:.3f}..{cy + h:.3f}) m"
        return [f"world.work_area_center/size: the work area {area} is not inside {box}"]
    if not (lo[2] <= z and z + 0.10 <= hi[2]):
        return [f"world.table_top_z = {z} m: {box} must reach from below the table top to at least 10 cm above it"]
    return []


def timeout_problems(config: CellConfig, speed: float) -> list[str]:
    """A motion state's timeout must cover its motions at ``speed`` (speed scaling x slider)."""
    t, default = config.supervisor.timeouts, StateTimeouts()
    out = []
    for name in MOTION_STATES:
        need = getattr(default, name) / speed
        have = getattr(t, name)
        if have < need - 1e-9:
            out.append(
                f"supervisor.timeouts.{name} = {have:g} s is too short at {100 * speed:.0f}% speed "
                f"(motions take {1 / speed:.1f}x longer): set it to at least {need:g}"
            )
    return out


SIMULATED = ("robots.sim.", "robots.shadow_backend:")  # the project's own simulated backends


def drives_hardware(config: CellConfig) -> bool:
    """Whether the config's backend may move a real arm: every backend but the project's simulated
    ones (a lab's own, unknown to this project, is treated as hardware)."""
    from robots.registry import installed_backends

    target = next((b.target for b in installed_backends() if b.name == config.backend), "")
    return not target.startswith(SIMULATED)


def check_config_before_connecting(config: CellConfig) -> None:
    """``check_config`` for a backend that drives hardware, before it connects (a refused config
    must not have activated the gripper, whose fingers then travel their stroke)."""
    if drives_hardware(config):
        check_config(config, kinematics_from_config(config))


UR_BACKENDS = ("ur_robotiq", "ur_robotiq_shadow")  # the backends that drive the arm as hardware.ur says


def arm_model_problems(config: CellConfig) -> list[str]:
    """The UR driver's arm (``hardware.ur.model``: its DH model, the workspace checks') must be the
    one the planner plans (``robot.model``)."""
    ur, planned = config.hardware.ur.model, config.robot.model
    if config.backend in UR_BACKENDS and ur != planned:
        return [
            f"hardware.ur.model = {ur!r} but robot.model = {planned!r}: the planner would plan a {planned.upper()} "
            "for this arm (set both to the arm you have)"
        ]
    return []


def ur_limit_problems(config: CellConfig, kin: Kinematics) -> list[str]:
    """A UR driver's joint speeds above the planner model's (a datasheet's 6.28 rad/s on the wrist
    against the model's 3.2): known from the config, so refused before connecting, naming the field
    (after connecting, the specs check blamed the backend's scaling)."""
    if config.backend not in UR_BACKENDS:
        return []
    have, model = np.asarray(config.hardware.ur.velocity_limits, float), np.asarray(kin.velocity_limits, float)
    return [
        f"hardware.ur.velocity_limits[{j}] = {have[j]:g} rad/s is above the planner model's {model[j]:.2f} rad/s"
        f" for a {kin.arm_model.upper()} (every motion is timed against the model's): set at most {model[j]:.2f}"
        for j in np.flatnonzero(~(have <= model * 1.001))
    ]


def check_config(config: CellConfig, kin: Kinematics) -> None:
    """Before anything connects or moves; raises UserError listing every problem."""
    problems = missing_fields(config)
    if config.hardware.camera == "none":
        problems.append("hardware.camera = 'none': a hardware run perceives the scene; set 'realsense'")
    problems += arm_model_problems(config)
    problems += ur_limit_problems(config, kin)
    problems += geometry_problems(config, kin)
    problems += timeout_problems(config, config.hardware.ur.speed_scaling)
    if problems:
        raise UserError("this config cannot run on the cell:\n  " + "\n  ".join(problems))


def check_cell(hw: CellHardware, config: CellConfig) -> float:
    """After connecting, before the first motion: the arm is not stopped and its speed slider lets
    it move at a speed the timeouts cover. Returns the speed fraction read."""
    state = hw.arm.safety_state()
    if state is not SafetyState.NORMAL:
        raise UserError(f"the arm is in {state.value}: clear it on the teach pendant, then start again")
    slider = hw.arm.speed_fraction()
    if not slider > 0.0:
        raise UserError("the arm's speed slider (x speed scaling) reads 0%: nothing would move; raise it")
    problems = timeout_problems(config, config.hardware.ur.speed_scaling * slider)
    if problems:
        raise UserError(f"with the speed slider at {100 * slider:.0f}%:\n  " + "\n  ".join(problems))
    kin = kinematics_from_config(config)
    problems = model_problems(hw, kin) + speed_problems(hw, kin, config)
    if problems:
        raise UserError("the planner's model and limits are not this cell's:\n  " + "\n  ".join(problems))
    return slider


MODEL_POSITION_TOLERANCE = 0.003  # m: the planner's TCP against the arm's own at the same joints
MODEL_ANGLE_TOLERANCE_DEG = 1.0


def model_problems(hw: CellHardware, kin: Kinematics, hand: HandGeometry = ROBOTIQ_2F85) -> list[str]:
    """The planner's arm and hand against the devices': its TCP where the arm says its TCP is, at
    the joints the arm reads now (another arm model, TCP offset or base pose plans every grasp cm
    off: a UR5e planned as a UR5 is 4-8 cm off), and the jaws' stroke the hand model opens to."""
    q = np.asarray(hw.arm.joint_positions(), float)
    out = []
    if q.shape != (kin.model.nq,):
        return [f"the arm reports {q.size} joints; the planner's model ({kin.arm_model.upper()}) has {kin.model.nq}"]
    T_plan, T_arm = kin.fk(q), np.asarray(hw.arm.tcp_pose(), float)
    d = float(np.linalg.norm(T_plan[:3, 3] - T_arm[:3, 3]))
    c = (np.trace(T_plan[:3, :3].T @ T_arm[:3, :3]) - 1.0) / 2.0
    a = float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
    if not (d <= MODEL_POSITION_TOLERANCE and a <= MODEL_ANGLE_TOLERANCE_DEG):
        out.append(
            f"at the joints read now the planner puts the TCP {1000 * d:.1f} mm and {a:.1f} deg from where "
            f"the arm puts it (backend {hw.backend_name!r}, arm model {kin_model_name(hw)!r} with its TCP offset; the "
            f"planner models a {kin.arm_model.upper()} (robot.model) with a 2F-85, placed by robot.base_position / "
            "base_yaw): its grasps would "
            "land that far off"
        )
    stroke = float(hw.gripper.specs.max_width)
    if not (0.9 * hand.max_width <= stroke <= 1.1 * hand.max_width):
        out.append(
            f"the gripper opens {1000 * stroke:.1f} mm; the planner's hand (a Robotiq 2F-85) opens "
            f"{1000 * hand.max_width:.1f} mm: its grasps would not fit this gripper"
        )
    return out


def speed_problems(hw: CellHardware, kin: Kinematics, config: CellConfig) -> list[str]:
    """The arm's specs (what the planner times every motion against) within what the config allows:
    the model's velocity limits x ``robot.velocity_scale`` x ``hardware.ur.speed_scaling``, and
    ``robot.acceleration_limits`` x its square. The UR driver scales its specs so; a lab's own
    backend must too (a review's plug-in moved at full speed with both scalings at 10%)."""
    s = float(config.hardware.ur.speed_scaling)
    v_max = kin.velocity_limits * float(config.robot.velocity_scale) * s
    a_max = np.asarray(config.robot.acceleration_limits, float) * s * s
    out = []
    for what, have, allowed in (
        ("velocity", np.asarray(hw.arm.specs.velocity_limits, float), v_max),
        ("acceleration", np.asarray(hw.arm.specs.acceleration_limits, float), a_max),
    ):
        over = np.flatnonzero(~(have <= allowed * 1.001))  # NaN counts as over
        if over.size:
            j = int(over[0])
            out.append(
                f"the arm's specs allow a joint {what} of {have[j]:.3f} on joint {j}, above the {allowed[j]:.3f} the "
                f"config allows (robot.velocity_scale, hardware.ur.speed_scaling = {s}): a backend must scale its specs"
            )
    return out


def kin_model_name(hw: CellHardware) -> str:
    cfg = getattr(hw.arm, "cfg", None)
    return str(getattr(cfg, "model", "?"))


CAMERA_PLANE_TOLERANCE_DEG = 5.0  # the table seen against [world]'s: a calibration this far off misplaces grasps


def camera_problems(stages: RealStages, config: CellConfig) -> list[str]:
    """One frame before the first round: the table the camera sees must be where [world] says it is
    (its height at the work area's centre within ``perception.plane_height_tolerance``, level within
    5 degrees). A rigid but wrong camera pose (a calibration from another mounting, an inverted
    matrix) passed every check before and put every grasp off by its error."""
    hw = stages.hw
    if isinstance(hw.camera, NoCamera):
        return []
    result = stages.perceive(hw.camera.capture())
    (cx, cy), z_table = config.world.work_area_center, float(config.world.table_top_z)
    where = "hardware.realsense.extrinsics_file (or position / quat_xyzw)"
    if result.plane is None:
        return [f"the camera sees no table in the work area ({result.reason}): check {where} and world.table_top_z"]
    n, d = np.asarray(result.plane.normal, float), float(result.plane.d)
    z = -(d + n[0] * cx + n[1] * cy) / n[2]
    tilt = float(np.degrees(np.arccos(np.clip(abs(n[2]), 0.0, 1.0))))
    tol = float(config.perception.plane_height_tolerance)
    if not (abs(z - z_table) <= tol and tilt <= CAMERA_PLANE_TOLERANCE_DEG):
        return [
            f"the camera sees the table at z = {z:.3f} m, tilted {tilt:.1f} deg, at the work area's centre; "
            f"world.table_top_z = {z_table} m (within {tol} m, {CAMERA_PLANE_TOLERANCE_DEG} deg): the camera pose "
            f"({where}) or the table height is wrong, and every grasp would be off by as much"
        ]
    return []
