"""The replayed devices: a recorded mission's sensor streams, served in recorded sim time.

Nothing moves. The clock steps through the recorded tick times; the camera
serves the frame the recorded camera served at that time (decoded from the
bytes it produced), proprioception the batches the recorded reads returned,
the arm its recorded joint states and motion status. The arm's and the
gripper's commands go to the backend, which compares them with the recorded
ones (`backend.py`).
"""

from __future__ import annotations

import bisect
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from pickfsm.recording import codec
from pickfsm.recording.log import Log
from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory

if TYPE_CHECKING:
    from .backend import ReplayBackend


class LogEnded(RuntimeError):
    """The machine asked for time past the end of the log."""


class _Timeline:
    """Recorded messages of one topic, looked up by time."""

    def __init__(self, messages: list[tuple[float, Any]]) -> None:
        self.times = [t for t, _ in messages]
        self.values = [m for _, m in messages]

    def latest(self, t: float) -> Any:
        # Log times are whole nanoseconds; ticks are milliseconds apart.
        i = bisect.bisect_right(self.times, t + 1e-6) - 1
        return self.values[i] if i >= 0 else None


class ReplayClock:
    def __init__(self, backend: ReplayBackend) -> None:
        self._b = backend

    def now(self) -> float:
        return self._b.t


class ReplayCamera:
    def __init__(self, backend: ReplayBackend, log: Log) -> None:
        self._b = backend
        self._calls = _Timeline(log.messages("/camera/calls"))
        self._info = {m["seq"]: m for _, m in log.messages("/camera/frame")}
        images = log.messages("/camera/image")
        depths = log.messages("/camera/depth")
        frames = log.messages("/camera/frame")
        # Messages of one frame share its stamp; pair them by order.
        self._image = {info["seq"]: img for (_, info), (_, img) in zip(frames, images, strict=False)}
        self._number = {info["seq"]: k + 1 for k, (_, info) in enumerate(frames)}  # for problem reports
        by_stamp = {t: d for t, d in depths}
        self._depth = {info["seq"]: by_stamp.get(t) for t, info in frames}
        self._decode = lru_cache(maxsize=8)(self._frame)
        self._pixels = lru_cache(maxsize=8)(codec.decode_pixels)

    def _frame(self, seq: int) -> Frame:
        return codec.decode_frame(self._info[seq], self._image[seq], self._depth.get(seq), pixels=self._pixels)

    def capture(self) -> Frame | None:
        call = self._calls.latest(self._b.t)
        if call is None or call["seq"] is None:
            return None
        seq = call["seq"]
        try:
            return self._decode(seq)
        except (ValueError, KeyError) as exc:  # bytes that passed every check and still do not decode
            self._b.problems.append(self._problem(seq, exc))
            raise

    def _problem(self, seq: int, exc: Exception) -> str:
        if seq not in self._number:
            return f"{self._b.log.path}: /camera/calls: frame {seq} is not in the log"
        return f"{self._b.log.path}: /camera/image, message {self._number[seq]}: {exc}"


class ReplayProprioception:
    """Serves what the recorded reads returned: a read at time t gets every recorded batch read by t and not
    served yet. Reads are matched, not sample stamps: stamps sit within float noise of the tick times, and a
    stamp window (`t <= now + eps`) serves a sample on a tick boundary twice at some sample rates."""

    def __init__(self, backend: ReplayBackend, log: Log) -> None:
        self._b = backend
        reads = log.messages("/proprio")
        self._read_times = [t for t, _ in reads]

        def column(key: str) -> np.ndarray:
            return np.array([np.nan if v is None else v for _, m in reads for v in m[key]], dtype=float)

        self._t = column("t")  # the exact stamps the estimator saw
        self._v = np.column_stack([column("p1_kpa"), column("p2_kpa"), column("x_f_m")]).reshape(-1, 3)
        self._starts = np.concatenate([[0], np.cumsum([len(m["t"]) for _, m in reads])]).astype(int)
        self._next = 0  # the first recorded read not served yet

    def read(self) -> ProprioBatch:
        # Log times are whole nanoseconds; ticks are milliseconds apart. Reads of earlier ticks not served
        # yet come in this one; of this tick's reads, one per call, so two reads a tick replay as recorded.
        now = self._b.t
        upto = max(self._next, bisect.bisect_left(self._read_times, now - 1e-6))
        if upto < bisect.bisect_right(self._read_times, now + 1e-6):
            upto += 1
        lo, hi = self._starts[self._next], self._starts[upto]
        self._next = upto
        v = self._v[lo:hi]
        return ProprioBatch(self._t[lo:hi].copy(), v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy())


class ReplayArm:
    def __init__(self, backend: ReplayBackend, log: Log) -> None:
        self._b = backend
        self._states = _Timeline(log.messages("/arm/joint_state"))
        self._moving = _Timeline(log.messages("/arm/moving"))
        first = next((m for _, m in log.messages("/arm/joint_state")), None)
        self.joint_names = tuple(first["names"]) if first else ()

    def joint_state(self) -> JointState:
        rec = self._states.latest(self._b.t)
        if rec is None:
            raise LogEnded(f"no joint state recorded by t={self._b.t:.3f} s")
        return codec.JOINTS.validate_python(rec)

    def execute(self, trajectory: Trajectory) -> None:
        self._b.command("/arm/command", codec.trajectory(trajectory))

    def is_moving(self) -> bool:
        rec = self._moving.latest(self._b.t)
        return bool(rec["moving"]) if rec is not None else False

    def stop(self) -> None:
        self._b.command("/arm/command", {"kind": "stop"})


class ReplayGripper:
    def __init__(self, backend: ReplayBackend) -> None:
        self._b = backend

    def close(self, force_n: float) -> None:
        self._b.command("/gripper/command", {"kind": "close", "force_n": float(force_n)})

    def open(self) -> None:
        self._b.command("/gripper/command", {"kind": "open"})
