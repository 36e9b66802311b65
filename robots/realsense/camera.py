"""``robots.hal.DepthCamera`` for an Intel RealSense (D400 series) through pyrealsense2.

Depth and colour streams at the configured size, depth aligned to the colour camera
(``rs.align``) so one pinhole model (the colour intrinsics) covers both images, as in the
simulator's frames; depth converted to metres with the device's depth scale.
"""

from __future__ import annotations

import contextlib
import time
from types import ModuleType
from typing import Any

import numpy as np

from robots.errors import DeviceTimeoutError, NotConnectedError, SensorError
from robots.hal import Clock, DepthCamera
from robots.realsense.frames import camera_pose, depth_to_metres, intrinsics_of
from robots.settings.hardware import RealSenseConfig
from robots.types import CameraFrame, CameraSpecs
from robots.ur.rtde_loader import MissingDriverError


def import_realsense() -> ModuleType:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise MissingDriverError(
            f"the RealSense camera needs pyrealsense2 ({exc}); install it with: pip install 'cell[realsense]'"
        ) from None
    return rs


class RealSenseCamera(DepthCamera):
    def __init__(
        self, cfg: RealSenseConfig, clock: Clock, *, name: str = "main", sdk: Any = None, base: Any = None
    ) -> None:
        """``sdk``: what stands in for the pyrealsense2 module (the virtual cell's); None imports it.
        ``base``: the robot base's world position (the camera pose's plausibility check)."""
        self.cfg, self.clock, self.name = cfg, clock, name
        self.T_world_camera = camera_pose(cfg, base)  # fail on a bad pose before opening the device
        self._rs = sdk if sdk is not None else import_realsense()
        rs = self._rs
        self._pipeline: Any = rs.pipeline()
        rs_cfg = rs.config()
        if cfg.serial:
            rs_cfg.enable_device(cfg.serial)
        rs_cfg.enable_stream(rs.stream.depth, cfg.width, cfg.height, rs.format.z16, cfg.fps)
        rs_cfg.enable_stream(rs.stream.color, cfg.width, cfg.height, rs.format.rgb8, cfg.fps)
        try:
            profile = self._pipeline.start(rs_cfg)
        except RuntimeError as exc:
            which = f"serial {cfg.serial}" if cfg.serial else "any serial"
            raise NotConnectedError(
                f"cannot start the RealSense ({which}, {cfg.width}x{cfg.height}@{cfg.fps}): {exc}"
            ) from None
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        self._last_frame: int | None = None  # the device's frame number of the last capture
        self._align = rs.align(rs.stream.color)
        colour = profile.get_stream(rs.stream.color).as_video_stream_profile()
        self.specs = CameraSpecs(
            name=name,
            intrinsics=intrinsics_of(colour.get_intrinsics()),
            min_depth=cfg.min_depth,
            max_depth=cfg.max_depth,
        )
        for _ in range(cfg.warmup_frames):  # let auto exposure settle
            self._wait()

    def _wait(self) -> Any:
        try:
            return self._pipeline.wait_for_frames(int(self.cfg.frame_timeout_s * 1000))
        except RuntimeError as exc:
            raise DeviceTimeoutError(
                f"RealSense {self.name}: no frame within {self.cfg.frame_timeout_s} s ({exc})"
            ) from None

    def _host_stamped(self, frame: Any) -> bool:
        """Whether the frame's timestamp is on the host's clock (ms since the epoch): librealsense's
        global time (the device clock mapped to the host's) and system time (when it arrived)."""
        d = self._rs.timestamp_domain
        return frame.get_frame_timestamp_domain() in (d.global_time, d.system_time)

    def _after_request(self) -> tuple[Any, float | None]:
        """A frame set exposed after this call, and its age in s where its stamp says (None on the
        device's own clock). The pipeline keeps the latest undelivered set, which a capture after
        a motion would get at once, showing the arm or the scene as it was; it is dropped first.
        On the host's clock a set stamped before the request is dropped too."""
        requested, deadline = time.time(), time.monotonic() + self.cfg.frame_timeout_s
        with contextlib.suppress(RuntimeError):  # nothing undelivered: nothing to drop
            self._pipeline.poll_for_frames()
        while True:
            frames = self._wait()
            depth = frames.get_depth_frame()
            if not depth or not self._host_stamped(depth):
                return frames, None
            exposed = float(depth.get_timestamp()) / 1000.0
            if exposed >= requested:
                return frames, max(0.0, time.time() - exposed)
            if time.monotonic() > deadline:
                raise DeviceTimeoutError(
                    f"RealSense {self.name}: no frame exposed after the request within {self.cfg.frame_timeout_s} s "
                    f"(the last was stamped {requested - exposed:.3f} s before it: the camera's clock behind"
                    " the host's?)"
                )

    def capture(self) -> CameraFrame:
        raw_frames, age = self._after_request()
        frames = self._align.process(raw_frames)
        depth, colour = frames.get_depth_frame(), frames.get_color_frame()
        if not depth or not colour:
            raise DeviceTimeoutError(f"RealSense {self.name}: incomplete frame set (depth or colour missing)")
        number = int(depth.get_frame_number())
        # the same number again is the same frame: the scene it shows is not now. A lower one is a
        # restarted counter (the D400 firmware resets it now and then): a new baseline, not stale
        if number == self._last_frame:
            raise SensorError(f"RealSense {self.name}: stale frame (frame number {number} again)")
        self._last_frame = number
        raw = np.asanyarray(depth.get_data())
        rgb = np.ascontiguousarray(np.asanyarray(colour.get_data()), dtype=np.uint8)
        metres = depth_to_metres(raw, self.depth_scale, self.cfg.min_depth, self.cfg.max_depth)
        if not (metres > 0.0).any():  # a covered lens, a dead projector: no view of the table at all
            raise SensorError(
                f"RealSense {self.name}: no depth pixel within [{self.cfg.min_depth}, {self.cfg.max_depth}] m "
                f"in frame {number}"
            )
        return CameraFrame(
            rgb=rgb,
            depth=metres,
            intrinsics=self.specs.intrinsics,
            T_world_camera=self.T_world_camera.copy(),
            timestamp=self.clock.now() - (age or 0.0),  # when it was exposed, where the stamp says
            camera_name=self.name,
        )

    def close(self) -> None:
        with contextlib.suppress(RuntimeError):  # already stopped
            self._pipeline.stop()
