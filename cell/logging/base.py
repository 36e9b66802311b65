"""What the supervisor tells an episode log. ``NullLog`` ignores everything (tests, --no-log);
``cell.logging.rerun_log.RerunLog`` writes a Rerun recording."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from cell.types import SceneMesh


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

    # What an experiment tells about a simulated scene, logged under ``sim/`` (the supervisor never
    # calls these; on hardware nobody does).
    def sim_objects(self, ctx: Any, meshes: Sequence[SceneMesh]) -> None:
        """A new scene's objects (meshes in their body frames)."""

    def sim_fixtures(self, meshes: Sequence[SceneMesh], poses: Sequence[Any]) -> None: ...

    def sim_poses(self, ctx: Any, poses: dict[str, Any]) -> None: ...

    def sim_removed(self, ctx: Any, names: Sequence[str]) -> None: ...

    def sim_label(self, ctx: Any, attempt: int, held: bool, obj: str | None, verify: str | None) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...

    def size_bytes(self) -> int:
        return 0


class NullLog(EpisodeLog):
    pass
