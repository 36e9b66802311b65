"""Cameras that misbehave the way a lab's camera backend can: one that hands back a frame it
buffered earlier (taken before the last motion), one whose stamps are not times on the cell's clock."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from robots.hal import DepthCamera
from robots.types import CameraFrame


class BufferedCamera(DepthCamera):
    """Wraps a real camera. Its first capture is kept, and handed back (with its old stamp) for the
    next ``stale`` captures before it renders anew: a driver returning the newest frame in its
    buffer, which after a motion is one from before it."""

    def __init__(self, camera: DepthCamera, stale: int) -> None:
        self.camera, self.stale, self.specs = camera, stale, camera.specs
        self.kept: CameraFrame | None = None
        self.captures = 0

    def capture(self) -> CameraFrame:
        self.captures += 1
        if self.kept is None:
            self.kept = self.camera.capture()
            return self.kept
        if self.stale > 0:
            self.stale -= 1
            return self.kept
        return self.camera.capture()


class MisStampedCamera(DepthCamera):
    """Wraps a real camera; every frame carries ``stamp(now)`` instead of its exposure time."""

    def __init__(self, camera: DepthCamera, stamp: Callable[[float], float]) -> None:
        self.camera, self.stamp, self.specs = camera, stamp, camera.specs
        self.captures = 0

    def capture(self) -> CameraFrame:
        self.captures += 1
        frame = self.camera.capture()
        return dataclasses.replace(frame, timestamp=self.stamp(frame.timestamp))
