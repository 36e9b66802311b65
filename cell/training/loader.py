"""Training batches prepared off the hot path: a background thread gathers, subsamples and
shifts the crops of the next batches while the current step runs.

The batches are exactly those the inline loop made (one thread draws from the epoch's
generator in batch order, so the same seed gives the same rows, points and offsets); the queue
is short, so memory stays at a few batches.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch

from cell.training.data import point_indices, random_offsets, to_input

_DONE = object()


def make_batch(
    train_set: Any, idx: np.ndarray, points: int, augment: bool, max_offset: float, model: str, rng: np.random.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """(network input, labels) of training rows ``idx``: ``points`` random points of each crop
    (a fresh subset per batch), the paper's random offset when ``augment``."""
    crops = train_set.crops[idx]
    crops = crops[:, point_indices(crops.shape[1], points, rng)]
    if augment:
        crops = random_offsets(crops, rng, max_offset=max_offset)
    return to_input(crops, model), torch.from_numpy(train_set.labels[idx])


class BatchLoader:
    """Iterate over the batches of one epoch (``order`` cut into full batches), ``ahead`` of them
    prepared in a background thread. ``ahead = 0`` prepares each batch in the caller's thread."""

    def __init__(
        self,
        train_set: Any,
        order: np.ndarray,
        batch_size: int,
        rng: np.random.Generator,
        *,
        points: int,
        augment: bool,
        max_offset: float,
        model: str,
        ahead: int = 2,
    ) -> None:
        self.batches = [order[b * batch_size : (b + 1) * batch_size] for b in range(len(order) // batch_size)]
        self._make = lambda idx: make_batch(train_set, idx, points, augment, max_offset, model, rng)
        self.ahead = ahead

    def __len__(self) -> int:
        return len(self.batches)

    def __iter__(self) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        if self.ahead <= 0:
            for idx in self.batches:
                yield self._make(idx)
            return
        q: queue.Queue = queue.Queue(maxsize=self.ahead)
        stop = threading.Event()

        def work() -> None:
            try:
                for idx in self.batches:
                    if stop.is_set():
                        return
                    q.put(self._make(idx))
                q.put(_DONE)
            except BaseException as exc:  # handed to the consumer, raised there
                q.put(exc)

        t = threading.Thread(target=work, name="batch-loader", daemon=True)
        t.start()
        try:
            while True:
                item = q.get()
                if item is _DONE:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            while t.is_alive():  # unblock a producer waiting on a full queue
                try:
                    q.get_nowait()
                except queue.Empty:
                    t.join(timeout=0.05)
