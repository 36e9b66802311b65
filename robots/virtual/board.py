"""A printed target (a ChArUco board) mounted on the virtual cell's gripper: a thin textured plate,
visual only, carried rigidly by the simulated TCP (placed there before every camera frame), as an
operator would clamp a board in the fingers for a hand-eye calibration."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from robots.types import FloatArray, pos_quat_from_pose

if TYPE_CHECKING:
    from robots.virtual.shared import SharedWorld


def _obj(width: float, height: float) -> str:
    """A two-sided quad in the board's frame: x along the image's columns, y along its rows, the
    printed face seen from -z (OpenCV's board frame); texture v runs up the image."""
    lines = [
        f"v 0 0 0\nv {width} 0 0\nv {width} {height} 0\nv 0 {height} 0",
        "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0",
        "vn 0 0 -1\nvn 0 0 1",
        "f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1",
        "f 1/1/2 2/2/2 3/3/2\nf 1/1/2 3/3/2 4/4/2",
    ]
    return "\n".join(lines) + "\n"


class MountedBoard:
    def __init__(self, cell: SharedWorld, image: NDArray[np.uint8], size: tuple[float, float], T_tcp_board: FloatArray):
        """``image``: the printed board (grey or RGB); ``size``: its width and height (m);
        ``T_tcp_board``: where its frame sits on the TCP."""
        self.cell, self.T_tcp_board = cell, np.asarray(T_tcp_board, dtype=float)
        self._dir = Path(tempfile.mkdtemp(prefix="cell-board-"))
        from PIL import Image

        Image.fromarray(np.asarray(image, dtype=np.uint8)).convert("RGB").save(self._dir / "board.png")
        (self._dir / "board.obj").write_text(_obj(*size))
        c = cell.world.client
        with cell.lock:
            vis = p.createVisualShape(p.GEOM_MESH, fileName=str(self._dir / "board.obj"), physicsClientId=c)
            self.body = p.createMultiBody(0.0, -1, vis, basePosition=[0, 0, -5], physicsClientId=c)
            tex = p.loadTexture(str(self._dir / "board.png"), physicsClientId=c)
            p.changeVisualShape(self.body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        self.place()

    def place(self) -> None:
        """Put the board where the simulated TCP carries it now."""
        w = self.cell.world
        pos, quat = pos_quat_from_pose(w.link_pose("tcp") @ self.T_tcp_board)
        p.resetBasePositionAndOrientation(self.body, pos.tolist(), quat.tolist(), physicsClientId=w.client)

    def close(self) -> None:
        shutil.rmtree(self._dir, ignore_errors=True)
