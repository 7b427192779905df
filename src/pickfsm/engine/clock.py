"""Clocks. The engine reads time only through one of these (never `time.time()`)."""

from __future__ import annotations


class ManualClock:
    """A clock that moves only when told to: for tests, fakes and simulation."""

    __slots__ = ("_t",)

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"time cannot go backwards (dt={dt})")
        self._t += dt
        return self._t

    def set(self, t: float) -> None:
        if t < self._t:
            raise ValueError(f"time cannot go backwards ({t} < {self._t})")
        self._t = float(t)
