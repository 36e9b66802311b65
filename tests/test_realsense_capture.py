"""A capture shows the scene after the request: the RealSense driver against a stand-in for
pyrealsense2 whose pipeline, like librealsense's, keeps the latest undelivered frame set (taken
while the arm was still moving, say) and hands it out at once."""

from __future__ import annotations

import time

import numpy as np
import pytest

from robots.clocks import WallClock
from robots.errors import DeviceTimeoutError
from robots.realsense import RealSenseCamera
from robots.settings.hardware import RealSenseConfig
from robots.virtual import realsense as V

W, H = 64, 48


class QueuedPipeline:
    """pyrealsense2.pipeline's names. ``wait_for_frames`` returns the undelivered set if there is
    one, else a new one; ``poll_for_frames`` takes the undelivered set. Frames are stamped in
    ``domain`` at ``time.time() + offset_s`` (ms), numbered from 1."""

    def __init__(self, domain: int, offset_s: float = 0.0) -> None:
        self.domain, self.offset_s = domain, offset_s
        self.number, self.undelivered, self.depth_m = 0, None, 0.5

    def _new(self, stamp_s: float, depth_m: float) -> V._FrameSet:
        self.number += 1
        z16 = np.full((H, W), round(depth_m / V.DEPTH_SCALE), np.uint16)
        frame = _Frame(z16, self.number, 1000.0 * stamp_s, self.domain)
        return V._FrameSet(frame, _Frame(np.zeros((H, W, 3), np.uint8), self.number, 1000.0 * stamp_s, self.domain))

    def start(self, cfg: V._Config) -> V._Profile:
        return V._Profile(V.Intrinsics(W, H, 50.0, 50.0, W / 2, H / 2))

    def queue_old(self, age_s: float, depth_m: float) -> None:
        self.undelivered = self._new(time.time() - age_s, depth_m)

    def wait_for_frames(self, timeout_ms: int = 5000) -> V._FrameSet:
        if self.undelivered is not None:
            out, self.undelivered = self.undelivered, None
            return out
        time.sleep(0.002)  # the next exposure
        return self._new(time.time() + self.offset_s, self.depth_m)

    def poll_for_frames(self) -> V._FrameSet | None:
        out, self.undelivered = self.undelivered, None
        return out

    def stop(self) -> None:
        pass


class _Frame(V._Frame):
    def __init__(self, data: np.ndarray, number: int, stamp_ms: float, domain: int) -> None:
        super().__init__(data, number, stamp_ms)
        self._domain = domain

    def get_frame_timestamp_domain(self) -> int:
        return self._domain


class SDK(V.VirtualRealSense):
    def __init__(self, pipeline: QueuedPipeline) -> None:
        self._p = pipeline

    def pipeline(self) -> QueuedPipeline:  # type: ignore[override]
        return self._p


def _camera(pipeline: QueuedPipeline, **kw: object) -> RealSenseCamera:
    cfg = RealSenseConfig(
        position=(0.5, 0.0, 1.0), quat_xyzw=(1.0, 0.0, 0.0, 0.0), width=W, height=H, warmup_frames=0, **kw
    )
    return RealSenseCamera(cfg, WallClock(), sdk=SDK(pipeline))


@pytest.mark.parametrize("domain", [V.timestamp_domain.global_time, V.timestamp_domain.hardware_clock])
def test_the_frame_set_left_from_before_the_request_is_not_the_capture(domain: int) -> None:
    """Before: the capture got the set taken 0.5 s earlier (depth 0.3 m: the arm in view)."""
    pipeline = QueuedPipeline(domain)
    cam = _camera(pipeline)
    pipeline.queue_old(0.5, depth_m=0.3)
    frame = cam.capture()
    assert np.nanmax(frame.depth) == pytest.approx(0.5, abs=1e-3)
    assert pipeline.number == 2


def test_on_the_hosts_clock_a_frame_exposed_before_the_request_is_dropped() -> None:
    """A set the queue drop missed (delivered between the drop and the wait) is still refused when its
    stamp says it predates the request; the frame's timestamp is its exposure, not its arrival."""
    pipeline = QueuedPipeline(V.timestamp_domain.global_time)
    cam = _camera(pipeline)
    real_poll = pipeline.poll_for_frames
    pipeline.poll_for_frames = lambda: None  # type: ignore[method-assign]
    pipeline.queue_old(0.5, depth_m=0.3)
    before = time.monotonic()
    frame = cam.capture()
    assert np.nanmax(frame.depth) == pytest.approx(0.5, abs=1e-3)
    assert before - 0.05 <= frame.timestamp <= time.monotonic()
    pipeline.poll_for_frames = real_poll  # type: ignore[method-assign]


def test_a_camera_whose_frames_all_predate_the_request_times_out_named() -> None:
    pipeline = QueuedPipeline(V.timestamp_domain.system_time, offset_s=-3.0)  # stamps 3 s behind the host
    cam = _camera(pipeline, frame_timeout_s=0.1)
    with pytest.raises(
        DeviceTimeoutError, match=r"no frame exposed after the request within 0.1 s .*[23]\.\d+ s before"
    ):
        cam.capture()
