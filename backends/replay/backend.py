"""The replayed-logs backend: the devices over one recorded log, and the check of the commands sent to them.

Commands sent to the arm and the gripper are compared with the recorded ones,
in order, within the tolerances of `codec.TOLERANCES` (bit for bit with
`exact=True`): the first one that differs (or comes at another time) is the
divergence, and the largest difference found is kept either way.

A truncated log's last recorded tick may have lost some of its messages (the
cut falls anywhere in write order), so the replay stops before it: `end_t` is
the last complete tick, and commands recorded after it are not expected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pickfsm.recording import codec
from pickfsm.recording.log import Log

from .components import ReplayedComponent
from .devices import LogEnded, ReplayArm, ReplayCamera, ReplayClock, ReplayGripper, ReplayProprioception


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

    def replayed_component(self, slot: str, reason: str) -> ReplayedComponent:
        """What stands in for a component that cannot run on the log: its recorded outputs."""
        return ReplayedComponent(slot, self.log, reason)
