"""The fake backend: the protocols of pickfsm.protocols over a FakeWorld."""

from __future__ import annotations

from typing import Any

import numpy as np

from pickfsm.backends.simdevices import SimBackend, SimCamera
from pickfsm.types import Frame

from .world import FakeOracle, FakeWorld


class FakeCamera(SimCamera[FakeWorld]):
    """A downward pinhole camera on the tool. Frames carry no picture worth looking at:
    the fake detector and tracker read the world; the frame's K and pose are real."""

    def __init__(self, world: FakeWorld, K: np.ndarray, size: tuple[int, int], rate_hz: float) -> None:
        super().__init__(world, rate_hz)
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = size
        # The fake's pixels carry nothing: one read-only black image serves every frame.
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)
        self._rgb.flags.writeable = False

    def _frame(self, seq: int) -> Frame:
        w = self._w
        return Frame(self._rgb, None, self.K, w.camera_pose(), w.t, seq)


class FakeBackend(SimBackend[FakeWorld]):
    """Bundles the fake devices; `step(dt)` advances the world in sim time."""

    name = "fake"

    def __init__(self, world: FakeWorld, K: np.ndarray, size: tuple[int, int], rate_hz: float) -> None:
        super().__init__(world, FakeCamera(world, K, size, rate_hz))
        self.closed = False

    def close(self) -> None:
        self.closed = True

    def oracle(self) -> FakeOracle:
        return FakeOracle(self.world)

    def evaluation(self) -> dict[str, Any]:
        """Ground-truth outcome for summaries (evaluation only, never read by the controller)."""
        oracle = self.oracle()
        return {"correct_bin": oracle.correct_bin(), "in_bin_by_category": oracle.in_bin_by_category()}
