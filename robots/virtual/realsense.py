"""The part of pyrealsense2's API that ``robots.realsense.RealSenseCamera`` uses, serving the virtual
cell's simulated camera: colour (rgb8) and depth (z16 at 1 mm per unit, already aligned to colour,
as ``rs.align`` gives it), the colour stream's intrinsics and the device's depth scale. The frames
then go through the RealSense driver's own path (``robots.realsense.frames``: depth units to
metres, range limits, the camera pose from ``hardware.realsense``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from robots.virtual.shared import SharedWorld

DEPTH_SCALE = 0.001  # m per z16 unit (the D400 default)


class stream:  # noqa: N801 - the names of pyrealsense2's enums
    depth = "depth"
    color = "color"


class timestamp_domain:  # noqa: N801
    hardware_clock, system_time, global_time = 0, 1, 2


class format:  # noqa: N801,A001
    z16 = "z16"
    rgb8 = "rgb8"


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float


class _Config:
    def __init__(self) -> None:
        self.streams: dict[str, tuple[int, int, str, int]] = {}
        self.serial: str | None = None

    def enable_device(self, serial: str) -> None:
        self.serial = serial

    def enable_stream(self, which: str, width: int, height: int, fmt: str, fps: int) -> None:
        self.streams[which] = (width, height, fmt, fps)


class _Frame:
    def __init__(self, data: NDArray[Any], number: int = 0, timestamp_ms: float = 0.0) -> None:
        self._data, self._number, self._timestamp_ms = data, number, timestamp_ms

    def get_data(self) -> NDArray[Any]:
        return self._data

    def get_frame_number(self) -> int:
        return self._number

    def get_timestamp(self) -> float:  # ms, as librealsense gives it
        return self._timestamp_ms

    def get_frame_timestamp_domain(self) -> int:
        return timestamp_domain.hardware_clock  # simulated time: not the host's clock

    def __bool__(self) -> bool:
        return True


class _FrameSet:
    def __init__(self, depth: _Frame, colour: _Frame) -> None:
        self._depth, self._colour = depth, colour

    def get_depth_frame(self) -> _Frame:
        return self._depth

    def get_color_frame(self) -> _Frame:
        return self._colour


class _Profile:
    def __init__(self, intrinsics: Intrinsics) -> None:
        self._intrinsics = intrinsics

    def get_device(self) -> _Profile:
        return self

    def first_depth_sensor(self) -> _Profile:
        return self

    def get_depth_scale(self) -> float:
        return DEPTH_SCALE

    def get_stream(self, which: str) -> _Profile:
        return self

    def as_video_stream_profile(self) -> _Profile:
        return self

    def get_intrinsics(self) -> Intrinsics:
        return self._intrinsics


class _Pipeline:
    def __init__(self, cell: SharedWorld) -> None:
        self.cell = cell
        self.running = False
        self.frames = 0  # frame numbers count up from 1 over the pipeline's life, as the device's do

    def start(self, cfg: _Config) -> _Profile:
        K = self.cell.camera.intrinsics
        for which, (w, h, _, _) in cfg.streams.items():
            if (w, h) != (K.width, K.height):
                # what librealsense says when a request cannot be met
                raise RuntimeError(
                    f"Couldn't resolve requests: {which} {w}x{h} (the virtual camera renders {K.width}x{K.height}; "
                    "set hardware.realsense.width/height to camera.width/height)"
                )
        self.running = True
        return _Profile(Intrinsics(K.width, K.height, K.fx, K.fy, K.cx, K.cy))

    def wait_for_frames(self, timeout_ms: int = 5000) -> _FrameSet:
        if not self.running:
            raise RuntimeError("wait_for_frames cannot be called before start()")
        with self.cell.lock:
            self.cell.before_frame()
            frame = self.cell.camera.capture()
        depth = np.asarray(frame.depth, dtype=np.float64)
        z16 = np.clip(np.round(np.nan_to_num(depth, nan=0.0) / DEPTH_SCALE), 0, 65535).astype(np.uint16)
        self.frames += 1
        ms = 1000.0 * float(frame.timestamp)
        return _FrameSet(_Frame(z16, self.frames, ms), _Frame(np.asarray(frame.rgb, dtype=np.uint8), self.frames, ms))

    def poll_for_frames(self) -> _FrameSet | None:
        """Nothing is ever undelivered: the virtual camera renders when asked."""
        if not self.running:
            raise RuntimeError("poll_for_frames cannot be called before start()")
        return None

    def stop(self) -> None:
        if not self.running:
            raise RuntimeError("stop() cannot be called before start()")
        self.running = False


class _Align:
    def __init__(self, to: str) -> None:
        self.to = to

    def process(self, frames: _FrameSet) -> _FrameSet:
        return frames  # the simulator renders depth from the colour camera's viewpoint


class VirtualRealSense:
    """Stands in for the ``pyrealsense2`` module."""

    stream = stream
    format = format
    timestamp_domain = timestamp_domain

    def __init__(self, cell: SharedWorld) -> None:
        self.cell = cell

    def pipeline(self) -> _Pipeline:
        return _Pipeline(self.cell)

    def config(self) -> _Config:
        return _Config()

    def align(self, to: str) -> _Align:
        return _Align(to)
