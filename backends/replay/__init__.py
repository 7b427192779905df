"""The replayed-logs backend: a recorded mission's sensor streams, served in recorded sim time.

Nothing moves. The clock steps through the recorded tick times; the camera
serves the frame the recorded camera served at that time (decoded from the
bytes it produced), proprioception the batches the recorded reads returned,
the arm its recorded joint states and motion status. Commands sent to the arm
and the gripper are compared with the recorded ones, in order, within the
tolerances of `codec.TOLERANCES` (bit for bit with `exact=True`): the first one
that differs (or comes at another time) is the divergence, and the largest
difference found is kept either way. Components that cannot run on recorded
data (the fake backend's, which read its world) are replaced by
`ReplayedComponent`, which serves their recorded outputs.

A truncated log's last recorded tick may have lost some of its messages (the
cut falls anywhere in write order), so the replay stops before it: `end_t` is
the last complete tick, and commands recorded after it are not expected.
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
    command: str = ""  # which one: "/arm/command 3"

    def __str__(self) -> str:
        which = f"{self.command}: " if self.command else ""
        return f"t={self.t:.3f} s in {self.state}: {which}{self.what}: expected {self.expected}, got {self.got}"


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


class ReplayBackend:
    name = "replay"

    def __init__(self, log: Log, *, exact: bool = False) -> None:
        self.log = log
        self.exact = exact
        self._ticks = [m["t"] for _, m in log.messages("/clock")]
        if log.truncated:
            self._ticks = self._ticks[:-1]  # its messages may be cut short
        if not self._ticks:
            raise ValueError(f"{log.path}: the log has no complete tick: nothing to replay")
        self.end_t = self._ticks[-1]
        self.ended = False  # the machine asked for a tick past the log's last one
        self._tick = 0
        self.t = self._ticks[0]
        self.clock = ReplayClock(self)
        self.camera = ReplayCamera(self, log)
        self.proprio = ReplayProprioception(self, log)
        self.arm = ReplayArm(self, log)
        self.gripper = ReplayGripper(self)
        self._expected = {
            topic: [(t, m) for t, m in log.messages(topic) if t <= self.end_t + 1e-6]
            for topic in ("/arm/command", "/gripper/command")
        }
        self._next = {topic: 0 for topic in self._expected}
        self.commands_checked = 0
        self.divergence: Divergence | None = None
        self.largest: tuple[str, codec.Deviation] | None = None  # (which command, its largest difference)
        self.problems: list[str] = []  # recorded data found unusable while serving it
        self.state_of: Any = lambda: "?"

    def step(self, dt: float) -> None:
        self._tick += 1
        if self._tick >= len(self._ticks):
            self.ended = True
            raise LogEnded(f"the log ends at t={self.end_t:.3f} s")
        self.t = self._ticks[self._tick]

    def command(self, topic: str, got: dict[str, Any]) -> None:
        """Compare a command with the next recorded one on its topic."""
        if self.ended and self.log.truncated:
            return  # the safe stop at the end of a cut log: nothing was recorded to compare it with
        self.commands_checked += 1
        i = self._next[topic]
        expected = self._expected[topic]
        self._next[topic] = i + 1
        which = f"{topic} {i + 1}"
        if i >= len(expected):
            self._diverged(which, "extra command", None, got)
            return
        t_rec, rec = expected[i]
        problem, deviation = codec.compare_command(rec, got, exact=self.exact)
        if deviation is not None and (self.largest is None or deviation.ratio > self.largest[1].ratio):
            self.largest = (f"{which} ({codec.describe_command(rec)} at t={t_rec:.3f} s)", deviation)
        if abs(t_rec - self.t) > 1e-6:
            self._diverged(which, f"command at another time (recorded at t={t_rec:.3f} s)", rec, got)
        elif problem is not None:
            self._diverged(which, f"different command: {problem}", rec, got)

    def _diverged(self, which: str, what: str, expected: Any, got: Any) -> None:
        if self.divergence is None:
            self.divergence = Divergence(
                self.t, self.state_of(), what, codec.describe_command(expected), codec.describe_command(got), which
            )

    def missing_commands(self) -> list[str]:
        """Recorded commands the replay never sent."""
        out = []
        for topic, msgs in self._expected.items():
            for t, cmd in msgs[self._next[topic] :]:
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
