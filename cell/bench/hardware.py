"""`cell bench hardware`: the UR driver's pre-motion checks and its servoJ loop, without a robot.

- prepare: check_trajectory + resampling at the control rate + stream checks (joint limits,
  velocity between targets, TCP/flange workspace box via the DH kinematics), per trajectory;
- loop: ``URArm.execute`` streaming to the fake RTDE controller of ``tests/fakes/rtde.py``
  (present in a source checkout), which paces like ur-rtde (``initPeriod``/``waitPeriod``);
  the period statistics show whether this machine holds the control rate from Python.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

from robots.settings.devices import RobotConfig
from robots.settings.hardware import URConfig
from robots.types import JointTrajectory
from robots.ur.checks import prepare_stream, ur_specs

HOME = np.array([0.0, -1.7, 1.7, -1.57, -1.57, 0.0])
FAKE = Path(__file__).resolve().parents[2] / "tests" / "fakes" / "rtde.py"


def _move(duration: float, n: int = 200) -> JointTrajectory:
    dq = np.array([0.5, 0.3, -0.3, 0.2, 0.3, 0.5])
    t = np.linspace(0.0, duration, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    sd = 0.5 * np.pi / duration * np.sin(np.pi * t / duration)
    return JointTrajectory(t, HOME + s[:, None] * dq, sd[:, None] * dq)


def run(repeats: int = 5) -> str:
    lines = [
        f"UR driver, pre-motion checks (median of {repeats})",
        f"{'rate Hz':>8} {'traj s':>7} {'targets':>8} {'ms':>8}",
    ]
    robot = RobotConfig()
    for rate in (125.0, 500.0):
        cfg = URConfig(control_rate_hz=rate)
        specs = ur_specs(cfg, robot)
        for dur in (1.0, 5.0, 10.0):
            traj = _move(dur)
            ts = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                stream = prepare_stream(traj, HOME, cfg, specs)
                ts.append(time.perf_counter() - t0)
            lines.append(f"{rate:8.0f} {dur:7.1f} {len(stream):8d} {1e3 * float(np.median(ts)):8.2f}")
    if not FAKE.is_file():
        lines.append(f"(servo loop not measured: {FAKE} is not here; run from a source checkout)")
        return "\n".join(lines)
    spec = importlib.util.spec_from_file_location("_bench_fake_rtde", FAKE)
    assert spec is not None and spec.loader is not None
    fake = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = fake  # dataclasses resolve their module by name
    spec.loader.exec_module(fake)
    from robots.ur import URArm

    lines += ["", "servoJ loop against the fake controller (2 s trajectory)",
              f"{'rate Hz':>8} {'period ms: median':>18} {'p99':>7} {'max':>7} {'wall/traj':>10}"]  # fmt: skip
    for rate in (125.0, 500.0):
        ctl = fake.FakeController(q=HOME.copy())
        arm = URArm(URConfig(host="bench", control_rate_hz=rate), robot, rtde_factory=fake.fake_rtde_factory(ctl))
        try:
            arm.execute(_move(2.0))
        finally:
            arm.disconnect()
        t = np.array([c.t for c in ctl.named("servoJ")])
        d = np.diff(t) * 1e3
        lines.append(
            f"{rate:8.0f} {np.median(d):18.3f} {np.percentile(d, 99):7.3f} {d.max():7.3f} {(t[-1] - t[0]) / 2.0:10.3f}"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(run())
