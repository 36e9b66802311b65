"""What the supervisor tells an episode log. ``NullLog`` ignores everything (tests, --no-log);
``cell.logging.rerun_log.RerunLog`` writes a Rerun recording."""

from __future__ import annotations

from typing import Any


class EpisodeLog:
    """Every method is optional for a sink: the base class does nothing."""

    def state(self, ctx: Any, name: str) -> None:
        """The FSM entered state ``name``."""

    def transition(self, ctx: Any, transition: Any) -> None: ...

    def frame(self, ctx: Any, frame: Any) -> None: ...

    def cloud(self, ctx: Any, cloud: Any) -> None: ...

    def candidates(self, ctx: Any, grasps: list[Any], scores: Any) -> None: ...

    def chosen(self, ctx: Any, grasp: Any) -> None: ...

    def planned_path(self, ctx: Any, trajectory: Any, name: str = "plan") -> None: ...

    def executed(self, ctx: Any, trajectory: Any, name: str = "executed") -> None: ...

    def joint_state(self, ctx: Any, q: Any, gripper_width: float | None = None) -> None: ...

    def attempt(self, ctx: Any, record: Any) -> None: ...

    def round_end(self, ctx: Any, round_row: dict[str, Any]) -> None: ...

    def scalars(self, ctx: Any, values: dict[str, float]) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...

    def size_bytes(self) -> int:
        return 0


class NullLog(EpisodeLog):
    pass
