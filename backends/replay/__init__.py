"""The replayed-logs backend: a recorded mission's sensor streams, served in recorded sim time.

Nothing moves. The clock steps through the recorded tick times; the camera
serves the frame the recorded camera served at that time (decoded from the
bytes it produced), proprioception the samples stamped since the last read,
the arm its recorded joint states and motion status. Commands sent to the arm
and the gripper are compared with the recorded ones, in order: the first one
that differs (or comes at another time) is the divergence. Components that
cannot run on recorded data (the fake backend's, which read its world) are
replaced by `ReplayedComponent`, which serves their recorded outputs.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from pickfsm.recording import codec
from pickfsm.recording.log import Log
from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory


class LogEnded(RuntimeError):
    """The machine asked for time past the end of the log."""


@dataclass(frozen=True)
class Divergence:
    t: float
    state: str
    what: str
    expected: str
    got: str

    def __str__(self) -> str:
        return f"t={self.t:.3f} s in {self.state}: {self.what}: expected {self.expected}, got {self.got}"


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
        self._image = {info["seq"]: img for (_, info), (_, img) in zip(frames, images)}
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
        return self._decode(call["seq"])


class ReplayProprioception:
    def __init__(self, backend: ReplayBackend, log: Log) -> None:
        self._b = backend
        msgs = [m for _, m in log.messages("/proprio") if m["t"]]

        def column(key: str) -> np.ndarray:
            values = [v for m in msgs for v in m[key]]
            return np.array([np.nan if v is None else v for v in values], dtype=float)

        self._t = column("t")  # the exact stamps the estimator saw
        self._v = np.column_stack([column("p1_kpa"), column("p2_kpa"), column("x_f_m")]).reshape(-1, 3)
        self._last = -np.inf

    def read(self) -> ProprioBatch:
        now = self._b.t
        lo = int(np.searchsorted(self._t, self._last, side="right"))
        hi = int(np.searchsorted(self._t, now + 1e-12, side="right"))
        self._last = now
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


class ReplayBackend:
    name = "replay"

    def __init__(self, log: Log) -> None:
        self.log = log
        self._ticks = [m["t"] for _, m in log.messages("/clock")]
        if not self._ticks:
            raise ValueError(f"{log.path}: the log has no clock: nothing to replay")
        self._tick = 0
        self.t = self._ticks[0]
        self.clock = ReplayClock(self)
        self.camera = ReplayCamera(self, log)
        self.proprio = ReplayProprioception(self, log)
        self.arm = ReplayArm(self, log)
        self.gripper = ReplayGripper(self)
        self._expected = {topic: list(log.messages(topic)) for topic in ("/arm/command", "/gripper/command")}
        self._next = {topic: 0 for topic in self._expected}
        self.commands_checked = 0
        self.divergence: Divergence | None = None
        self.state_of: Any = lambda: "?"

    def step(self, dt: float) -> None:
        self._tick += 1
        if self._tick >= len(self._ticks):
            raise LogEnded(f"the log ends at t={self._ticks[-1]:.3f} s")
        self.t = self._ticks[self._tick]

    def command(self, topic: str, got: dict[str, Any]) -> None:
        """Compare a command with the next recorded one on its topic."""
        self.commands_checked += 1
        i = self._next[topic]
        expected = self._expected[topic]
        self._next[topic] = i + 1
        if i >= len(expected):
            self._diverged("extra command", None, got)
            return
        t_rec, rec = expected[i]
        if abs(t_rec - self.t) > 1e-6:
            self._diverged(f"command at another time (recorded at t={t_rec:.3f} s)", rec, got)
        elif not codec.same_command(rec, got):
            self._diverged("different command", rec, got)

    def _diverged(self, what: str, expected: Any, got: Any) -> None:
        if self.divergence is None:
            self.divergence = Divergence(self.t, self.state_of(), what, codec.describe_command(expected),
                                         codec.describe_command(got))  # fmt: skip

    def missing_commands(self) -> list[str]:
        """Recorded commands the replay never sent."""
        out = []
        for topic, msgs in self._expected.items():
            for t, cmd in msgs[self._next[topic]:]:
                out.append(f"t={t:.3f} s {topic}: {codec.describe_command(cmd)}")
        return out

    def object_count(self) -> int | None:
        summary = self.log.messages("/pickfsm/summary")
        return summary[-1][1].get("objects") if summary else None

    def close(self) -> None:
        return None


class ReplayedComponent:
    """A component whose recorded outputs are served in order (it cannot run on the log)."""

    def __init__(self, slot: str, log: Log, reason: str) -> None:
        self.slot = slot
        self.reason = reason
        topic = {"detector": "/estimates/detector", "pose": "/estimates/pose", "tracker": "/estimates/tracker"}.get(slot)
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


