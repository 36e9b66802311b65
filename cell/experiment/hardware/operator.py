"""The rounds of a hardware run: the operator sets each round's scene; the arm goes home first.

There is no simulator to build a scene from a seed, and no ground truth: an ``Operator`` says when
the scene is set and how many objects were placed (a prompt on the terminal, ``--yes`` for scripted
runs, or the virtual cell's stand-in, ``cell.experiment.sim.virtual``). With ``scene.reset = none``
the scene is set once and the later rounds go on with what is left.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Protocol

import numpy as np

from cell.config import CellConfig
from cell.errors import UserError
from cell.execution.contact import NoContactPolicy
from cell.execution.retreat import AT_HOME, retreat_home
from cell.execution.verify import classify_width
from cell.planning.scene import scene_from_config
from cell.supervisor.stages import RealStages
from robots.errors import HardwareError
from robots.hal import CellHardware


class Operator(Protocol):
    def scene_set(self, round_index: int, seed: int, objects: int) -> int:
        """Wait until the round's scene is set; return the number of objects placed."""

    def say(self, text: str) -> None: ...


class TerminalOperator:
    """Asks on the terminal; ``yes``: asks nothing and takes ``objects`` as placed (scripted runs)."""

    def __init__(
        self,
        *,
        yes: bool = False,
        ask: Callable[[str], str] = input,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.yes, self.ask = yes, ask
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))

    def say(self, text: str) -> None:
        self._say(text)

    def scene_set(self, round_index: int, seed: int, objects: int) -> int:
        if self.yes:
            self.say(f"round {round_index}: scene taken as set with {objects} objects (--yes)")
            return objects
        question = (
            f"round {round_index}: place the objects in the work area, keep the bin empty enough and the arm's "
            f"way clear; then enter how many objects you placed [{objects}]: "
        )
        for _ in range(5):
            try:
                answer = self.ask(question).strip()
            except EOFError:
                raise UserError("no answer at the prompt (standard input is closed): use --yes for scripts") from None
            if not answer:
                return objects
            if answer.isdigit() and 0 <= int(answer) <= 30:
                return int(answer)
            self.say(f"{answer!r} is not a count of objects (0-30)")
        raise UserError("no valid object count entered at the prompt")

    def mount_board(self, image: object, size: tuple[float, float], T_tcp_board: object) -> None:
        """``cell calibrate``: the operator clamps the printed board in the fingers."""
        w, h = size
        text = (
            f"clamp the ChArUco board ({w * 1000:.0f} x {h * 1000:.0f} mm, printed flat) in the gripper, its "
            "printed face across the fingers' closing direction and its top edge at the fingertips; the arm then "
            "moves through the calibration poses"
        )
        if self.yes:
            self.say(text + " (--yes: taken as done)")
            return
        try:
            self.ask(text + " [Enter when done] ")
        except EOFError:
            raise UserError("no answer at the prompt (standard input is closed): use --yes for scripts") from None


class OperatorScene:
    """A ``SceneProvider`` for a real cell: the arm goes home (planned and checked, against the
    table and the bin), the gripper opens, then the operator sets the scene."""

    oracle = None  # no ground truth on hardware: VERIFY labels the attempts

    def __init__(self, hw: CellHardware, config: CellConfig, stages: RealStages, operator: Operator) -> None:
        self.hw, self.config, self.stages, self.operator = hw, config, stages, operator
        self.rounds_started = 0

    def reset(self, seed: int) -> int:
        r = seed - self.config.scene.seed
        first = self.rounds_started == 0
        self.rounds_started += 1
        self.go_home()
        if self.config.scene.reset == "none" and not first:
            self.operator.say(f"round {r}: going on with what is left in the work area (scene.reset = none)")
            return 0
        return self.operator.scene_set(r, seed, self.config.scene.objects)

    def go_home(self) -> None:
        hw = self.hw
        self._refuse_if_held()
        hw.gripper.open()
        home = np.asarray(self.config.robot.home, dtype=float)
        if float(np.max(np.abs(hw.arm.joint_positions() - home))) < AT_HOME:
            return
        self.operator.say("the arm moves home (planned against the table and the bin only)")
        scene = scene_from_config(self.stages.kin, self.config, None)
        r = retreat_home(hw.arm, scene, home, self.config, contact=NoContactPolicy())
        if not r.result.completed:
            hw.arm.stop()
            raise HardwareError(f"the arm could not go home before the round: {r.result.stop_reason}")

    def _refuse_if_held(self) -> None:
        """Jaws between closed and open may hold something (a run stopped in the carry to the bin,
        a calibration board): opening them where the arm stands drops it there. The jaw width is
        all a gripper says before a close, so an object as wide as the stroke reads as open."""
        g = self.hw.gripper
        width = float(g.width())
        why = classify_width(width, g.specs.min_width, g.specs.max_width, self.config.planning)
        if why is None or not math.isfinite(width):
            shown = f"{width * 1000:.1f} mm" if math.isfinite(width) else f"{width} (not a reading)"
            raise UserError(
                f"the gripper's jaws are at {shown}, between closed and open: something may be held, "
                "and the round would open them where the arm stands; take it out of the jaws (or open them "
                "where it may fall, on the teach pendant), then start the run again"
            )


def stop_after(config: CellConfig) -> Callable[[dict[str, object]], str | None]:
    """When a hardware run ends early: a round that ended in FAULT (a stop, a lost link, a stalled
    loop, an object lost: the operator must look), or with ``scene.reset = none`` a clear area."""

    def why(row: dict[str, object]) -> str | None:
        if row.get("end_state") == "FAULT":
            return f"round {row.get('round_index')} ended in FAULT: {row.get('end_reason')}"
        if config.scene.reset == "none" and str(row.get("end_reason", "")).startswith("area_clear"):
            return "the work area is clear"
        return None

    return why
