"""Kinematic model of the UR5 + Robotiq 2F-85 (pinocchio): TCP forward kinematics and IK.

The model comes from the composed URDF (``robots.description.ur5_2f85_urdf()``, TCP link
``tcp``) when it exists, else from example-robot-data's UR5 with a fixed tool0 -> TCP offset.
Gripper joints are locked (the arm is planned with open fingers, the conservative shape).

IK: ur-analytic-ik's up to 8 closed-form solutions, mapped into the URDF frames (its base is the
DH base, a half turn about z from ROS ``base_link``; its tool is tool0) by transforms measured
once from pinocchio FK, then verified (and if needed refined) with pinocchio; damped least squares
from several seeds is the fallback. Results are limit-filtered and sorted nearest to the seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from robots import description
from robots.description import ARM_JOINTS
from robots.types import FloatArray

# Fallback TCP (no composed URDF): the 2F-85 pad centre sits 0.1303 m out of tool0 (the airo-models
# finger chain at open, as robots.description measures it). TCP axes: x = approach = tool0 z, y = closing = tool0 x.
FALLBACK_TOOL0_TCP_DISTANCE = 0.1303
R_TOOL0_TCP_FALLBACK = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


class KinematicsError(ValueError):
    """The kinematic model cannot be built (missing URDF, frame or joint)."""


def _erd_share_dir() -> Path:
    import site

    for sp in [*site.getsitepackages(), site.getusersitepackages()]:
        p = Path(sp) / "cmeel.prefix" / "share"
        if (p / "example-robot-data").is_dir():
            return p
    raise KinematicsError("example-robot-data is not installed (no cmeel.prefix/share/example-robot-data)")


def default_model_source(model: str = "ur5") -> tuple[Path, list[str], str, bool]:
    """(urdf, package_dirs, tcp_frame, composed): the composed arm + 2F-85 of ``robots.description``."""
    urdf = Path(description.arm_2f85_urdf(model))
    return urdf, [str(d) for d in description.ur5_package_dirs()], description.TCP_LINK, True


def base_pose_from_config(robot_cfg: object) -> FloatArray:
    """T_world_base of the robot: position (plus pedestal height) and yaw about z."""
    x, y, z = (float(v) for v in robot_cfg.base_position)  # type: ignore[attr-defined]
    yaw = float(robot_cfg.base_yaw)  # type: ignore[attr-defined]
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x, y, z + float(robot_cfg.pedestal_height)]  # type: ignore[attr-defined]
    return T


def pose_error(T_a: FloatArray, T_b: FloatArray) -> tuple[float, float]:
    """(position error m, rotation angle rad) between two poses."""
    dp = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    R = T_a[:3, :3].T @ T_b[:3, :3]
    ang = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return dp, ang


@dataclass(frozen=True)
class IKOptions:
    position_tolerance: float = 1e-4
    rotation_tolerance: float = 1e-3
    dls_seeds: int = 4
    dls_iterations: int = 100


class Kinematics:
    """FK/IK of the arm's TCP in the world frame (robot base placed by ``T_world_base``)."""

    def __init__(
        self,
        urdf: Path | None = None,
        package_dirs: list[str] | None = None,
        tcp_frame: str | None = None,
        T_world_base: FloatArray | None = None,
        T_frame_tcp: FloatArray | None = None,
        options: IKOptions | None = None,
        model: str = "ur5",
    ) -> None:
        self.arm_model = model  # the analytic IK's arm (ur-analytic-ik), and the composed URDF's
        src_urdf, src_dirs, src_tcp, composed = default_model_source(model)
        self.urdf = Path(urdf) if urdf is not None else src_urdf
        self.package_dirs = package_dirs if package_dirs is not None else src_dirs
        self.composed = composed if urdf is None else tcp_frame not in (None, "tool0")
        self.tcp_frame = tcp_frame or src_tcp
        if not self.urdf.is_file():
            raise KinematicsError(f"robot URDF {self.urdf} does not exist")
        self.options = options or IKOptions()
        self.T_world_base = np.eye(4) if T_world_base is None else np.asarray(T_world_base, float)
        self._T_base_world = np.linalg.inv(self.T_world_base)

        full = pin.buildModelFromUrdf(str(self.urdf))
        missing = [j for j in ARM_JOINTS if not full.existJointName(j)]
        if missing:
            raise KinematicsError(f"URDF {self.urdf} lacks arm joints {missing}")
        lock = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
        self.full_model = full
        self.locked_joint_ids = lock
        ref = pin.neutral(full)
        self.model = pin.buildReducedModel(full, lock, ref) if lock else full
        self.data = self.model.createData()
        if self.model.nq != 6:
            raise KinematicsError(f"reduced model has {self.model.nq} DOF, expected 6 (joints {self.model.names})")
        self.joint_names = tuple(self.model.names[1:])
        if self.joint_names != ARM_JOINTS:
            raise KinematicsError(f"unexpected joint order {self.joint_names}")
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(self.model.velocityLimit, dtype=float)

        if not self.model.existFrame(self.tcp_frame):
            raise KinematicsError(f"URDF {self.urdf} has no frame {self.tcp_frame!r}")
        fid = self.model.getFrameId(self.tcp_frame)
        if self.tcp_frame == "tool0" and T_frame_tcp is None and not self.composed:
            # example-robot-data UR5: add the TCP as a fixed offset of tool0
            T_frame_tcp = np.eye(4)
            T_frame_tcp[:3, :3] = R_TOOL0_TCP_FALLBACK
            T_frame_tcp[:3, 3] = [0.0, 0.0, FALLBACK_TOOL0_TCP_DISTANCE]
        if T_frame_tcp is not None:
            frame = self.model.frames[fid]
            placement = frame.placement * pin.SE3(np.asarray(T_frame_tcp, float))
            fid = self.model.addFrame(pin.Frame("cell_tcp", frame.parentJoint, placement, pin.FrameType.OP_FRAME))
            self.data = self.model.createData()
        self.tcp_id = fid
        self._init_analytic()

    # ------------------------------------------------------------------ forward kinematics
    def fk(self, q: FloatArray) -> FloatArray:
        """4x4 world pose of the TCP."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.T_world_base @ pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous

    def frame_pose(self, q: FloatArray, frame: str) -> FloatArray:
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        fid = self.model.getFrameId(frame)
        return self.T_world_base @ pin.updateFramePlacement(self.model, self.data, fid).homogeneous

    def within_limits(self, q: FloatArray, tol: float = 1e-9) -> bool:
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # ------------------------------------------------------------------ analytic IK mapping
    def _init_analytic(self) -> None:
        """Measure T_root_dhbase and T_tool_tcp so that FK = A @ uik_fk(q) @ B; check they are constant."""
        self._analytic = None
        try:
            import ur_analytic_ik as uik
        except ImportError:
            return
        if not self.model.existFrame("tool0"):
            return
        robot = getattr(uik, self.arm_model, None)
        if robot is None:
            return
        tool0 = self.model.getFrameId("tool0")
        rng = np.random.default_rng(12345)
        A = B = None
        for k in range(4):
            q = rng.uniform(-2.5, 2.5, 6) if k else np.zeros(6)
            pin.forwardKinematics(self.model, self.data, q)
            T_root_tool0 = pin.updateFramePlacement(self.model, self.data, tool0).homogeneous
            T_root_tcp = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
            T_dh = np.asarray(robot.forward_kinematics(*q))
            A_k = T_root_tool0 @ np.linalg.inv(T_dh)
            B_k = np.linalg.inv(T_root_tool0) @ T_root_tcp
            if A is None:
                A, B = A_k, B_k
            elif not (np.allclose(A, A_k, atol=1e-6) and np.allclose(B, B_k, atol=1e-6)):
                return  # the URDF is not this DH arm: use the numeric IK only
        self._analytic = (robot, np.linalg.inv(A), np.linalg.inv(B))

    # ------------------------------------------------------------------ inverse kinematics
    def _wrap_near(self, q: FloatArray, seed: FloatArray) -> FloatArray | None:
        """Shift each joint by multiples of 2 pi towards the seed, staying inside the limits."""
        k = np.round((seed - q) / (2 * np.pi))
        cands = q[None, :] + 2 * np.pi * (k[None, :] + np.array([[0.0], [-1.0], [1.0]]))  # 3 x 6
        ok = (cands >= self.lower - 1e-9) & (cands <= self.upper + 1e-9)
        if not np.all(ok.any(axis=0)):
            return None
        dist = np.where(ok, np.abs(cands - seed), np.inf)
        return cands[np.argmin(dist, axis=0), np.arange(len(q))]

    def _wrap_near_batch(self, Q: FloatArray, seed: FloatArray) -> FloatArray:
        """``_wrap_near`` for K solutions at once (rows that cannot be wrapped are dropped)."""
        Q = Q[np.all(np.isfinite(Q), axis=1)]
        k = np.round((seed - Q) / (2 * np.pi))  # K x 6
        cands = Q[None] + 2 * np.pi * (k[None] + np.array([0.0, -1.0, 1.0])[:, None, None])  # 3 x K x 6
        ok = (cands >= self.lower - 1e-9) & (cands <= self.upper + 1e-9)
        dist = np.where(ok, np.abs(cands - seed), np.inf)
        best = np.argmin(dist, axis=0)  # K x 6
        out = np.take_along_axis(cands, best[None], axis=0)[0]
        return out[np.all(ok.any(axis=0), axis=1)]

    def _dls(self, T_base_tcp: FloatArray, q0: FloatArray, iterations: int) -> FloatArray | None:
        target = pin.SE3(T_base_tcp)
        q = q0.copy()
        damp = 1e-6
        for _ in range(iterations):
            pin.forwardKinematics(self.model, self.data, q)
            cur = pin.updateFramePlacement(self.model, self.data, self.tcp_id)
            err = pin.log6(cur.actInv(target)).vector
            if np.linalg.norm(err[:3]) < self.options.position_tolerance * 0.1 and np.linalg.norm(err[3:]) < (
                self.options.rotation_tolerance * 0.1
            ):
                return q
            J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.LOCAL)
            Jlog = pin.Jlog6(cur.actInv(target))
            J = -Jlog @ J
            dq = -J.T @ np.linalg.solve(J @ J.T + damp * np.eye(6), err)
            step = np.linalg.norm(dq)
            if step > 0.5:
                dq *= 0.5 / step
            q = pin.integrate(self.model, q, dq)
        return q

    def _accept(self, q: FloatArray, T_base_tcp: FloatArray) -> bool:
        pin.forwardKinematics(self.model, self.data, q)
        T = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        dp, da = pose_error(T, T_base_tcp)
        return dp <= self.options.position_tolerance and da <= self.options.rotation_tolerance

    def ik(
        self, T_world_tcp: FloatArray, q_seed: FloatArray, *, max_solutions: int | None = None, numeric: bool = True
    ) -> list[FloatArray]:
        """All joint solutions found for a world TCP pose, inside the limits, nearest to q_seed first."""
        q_seed = np.asarray(q_seed, float)
        T_base_tcp = self._T_base_world @ np.asarray(T_world_tcp, float)
        sols: list[FloatArray] = []

        def add(q: FloatArray | None, wrapped: bool = False) -> None:
            if q is None or not np.all(np.isfinite(q)):
                return
            if not wrapped:
                q = self._wrap_near(q, q_seed)
                if q is None:
                    return
            if not self._accept(q, T_base_tcp):
                q = self._dls(T_base_tcp, q, 10)  # polish the analytic answer on the URDF model
                if q is None or not self.within_limits(q) or not self._accept(q, T_base_tcp):
                    return
            if all(np.max(np.abs(q - s)) > 1e-3 for s in sols):
                sols.append(q)

        if self._analytic is not None:
            robot, A_inv, B_inv = self._analytic
            # wrap towards the seed and sort first, then verify nearest-first: a caller that wants
            # one solution pays for one pinocchio check, not eight
            raw = [np.asarray(q, float) for q in robot.inverse_kinematics(A_inv @ T_base_tcp @ B_inv)]
            cands = list(self._wrap_near_batch(np.array(raw).reshape(-1, 6), q_seed))
            cands.sort(key=lambda q: float(np.linalg.norm(q - q_seed)))
            for q in cands:
                add(q, wrapped=True)
                if max_solutions and len(sols) >= max_solutions:
                    break
        if numeric and not sols:
            rng = np.random.default_rng(0)
            seeds = [q_seed] + [
                rng.uniform(np.maximum(self.lower, -np.pi), np.minimum(self.upper, np.pi))
                for _ in range(self.options.dls_seeds)
            ]
            for s in seeds:
                add(self._dls(T_base_tcp, s, self.options.dls_iterations))
        sols.sort(key=lambda q: float(np.linalg.norm(q - q_seed)))
        return sols[:max_solutions] if max_solutions else sols

    def ik_nearest(self, T_world_tcp: FloatArray, q_seed: FloatArray) -> FloatArray | None:
        sols = self.ik(T_world_tcp, q_seed, max_solutions=1)
        return sols[0] if sols else None

    def reachable_hint(self, T_world_tcp: FloatArray) -> str:
        """A short reason why a pose has no IK (distance from the shoulder vs the arm's reach)."""
        p = (self._T_base_world @ np.asarray(T_world_tcp, float))[:3, 3]
        r = float(np.linalg.norm(p - np.array([0.0, 0.0, 0.089159])))
        return f"TCP {r:.3f} m from the shoulder (UR5 reach about 0.85 m plus the tool)"


def kinematics_from_config(cfg: object) -> Kinematics:
    """Kinematics placed by ``cfg.robot`` with IK options from ``cfg.planning``."""
    pcfg = cfg.planning  # type: ignore[attr-defined]
    opts = IKOptions(
        position_tolerance=pcfg.ik_position_tolerance,
        rotation_tolerance=pcfg.ik_rotation_tolerance,
        dls_seeds=pcfg.ik_dls_seeds,
        dls_iterations=pcfg.ik_dls_iterations,
    )
    robot = cfg.robot  # type: ignore[attr-defined]
    return Kinematics(T_world_base=base_pose_from_config(robot), options=opts, model=robot.model)
