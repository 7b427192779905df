"""Components that cannot run on recorded data (the fake backend's, which read its world), replayed."""

from __future__ import annotations

from typing import Any

import numpy as np

from pickfsm.recording import codec
from pickfsm.recording.log import Log
from pickfsm.types import Frame

from .devices import LogEnded


class ReplayedComponent:
    """A component whose recorded outputs are served in order (it cannot run on the log)."""

    def __init__(self, slot: str, log: Log, reason: str) -> None:
        self.slot = slot
        self.reason = reason
        topic = {"detector": "/estimates/detector", "pose": "/estimates/pose", "tracker": "/estimates/tracker"}.get(
            slot
        )
        if topic is None:
            raise ValueError(f"components.{slot}: cannot be replayed from the log ({reason})")
        self._calls = [m for _, m in log.messages(topic)]
        self._i = 0

    def _next(self, what: str) -> Any:
        if self._i >= len(self._calls):
            raise LogEnded(f"the log holds no more {self.slot} outputs ({what})")
        rec = self._calls[self._i]
        self._i += 1
        return rec

    def detect(self, frame: Frame) -> list[Any]:
        return codec.DETECTIONS.validate_python(self._next("detect")["detections"])

    def estimate(self, frame: Frame, detections: Any) -> list[Any]:
        return codec.CANDIDATES.validate_python(self._next("estimate")["candidates"])

    def init(self, rgb: np.ndarray, box: Any) -> None:
        self._next("init")

    def update(self, rgb: np.ndarray) -> Any:
        return codec.TRACK.validate_python(self._next("update")["result"])
