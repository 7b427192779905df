"""Reading a pickfsm log back: validation, truncation, a per-topic index, and `inspect`."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from pickfsm.recording import codec
from pickfsm.recording.schemas import FORMAT, VERSION

MAGIC = b"\x89MCAP0\r\n"


class LogError(ValueError):
    """The file is not a pickfsm log this version can read."""


@dataclass
class Log:
    path: Path
    metadata: dict[str, str]
    config: dict[str, Any]
    topics: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    truncated: bool = False
    truncation: str = ""

    def messages(self, topic: str) -> list[tuple[float, Any]]:
        return self.topics.get(topic, [])

    @property
    def duration_s(self) -> float:
        ends = [m[-1][0] for m in self.topics.values() if m]
        return max(ends) if ends else 0.0


def read_log(path: str | Path, *, topics: set[str] | None = None) -> Log:
    """All messages of the log (or of `topics`), decoded, in order. A file cut off
    mid-write is read up to its last complete record and marked `truncated`."""
    path = Path(path)
    try:
        head = path.open("rb").read(len(MAGIC))
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc}") from None
    if head != MAGIC:
        raise LogError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    channels: dict[int, str] = {}
    metadata: dict[str, str] | None = None
    config: dict[str, Any] | None = None
    out: dict[str, list[tuple[float, Any]]] = defaultdict(list)
    truncated, why = False, ""
    with path.open("rb") as f:
        reader = StreamReader(f, record_size_limit=2**31)
        try:
            for rec in reader.records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    if topic is not None and (topics is None or topic in topics):
                        out[topic].append((rec.log_time / 1e9, codec.loads(rec.data)))
                elif isinstance(rec, Metadata) and rec.name == "pickfsm":
                    metadata = dict(rec.metadata)
                elif isinstance(rec, Attachment) and rec.name == "mission.json":
                    config = json.loads(rec.data)
        except Exception as exc:  # noqa: BLE001 - any read error past the header is a cut-off file
            truncated, why = True, f"{type(exc).__name__}: {exc}"
    if metadata is None:
        raise LogError(f"{path}: an MCAP file but not a pickfsm log (no 'pickfsm' metadata)"
                       + (f"; it is also truncated ({why})" if truncated else ""))  # fmt: skip
    if metadata.get("format") != FORMAT:
        raise LogError(f"{path}: not a pickfsm log (format {metadata.get('format')!r})")
    if metadata.get("version") != VERSION:
        raise LogError(
            f"{path}: log format version {metadata.get('version')!r}, written by pickfsm "
            f"{metadata.get('pickfsm', '?')}; this pickfsm reads version {VERSION}"
        )
    if config is None:
        raise LogError(f"{path}: the log has no mission config (attachment mission.json)")
    return Log(path, metadata, config, dict(out), truncated, why)


def inspect_log(path: str | Path) -> dict[str, Any]:
    """Channels, rates, duration, transitions and failures of a log."""
    log = read_log(path)
    channels = {}
    for topic, msgs in sorted(log.topics.items()):
        span = msgs[-1][0] - msgs[0][0] if len(msgs) > 1 else 0.0
        channels[topic] = {"messages": len(msgs), "rate_hz": round(len(msgs) / span, 2) if span > 0 else None}
    transitions = [m for _, m in log.messages("/pickfsm/transition")]
    from pickfsm.states import FAILURE_PHASE

    failures = [
        {"t": tr["t"], "phase": FAILURE_PHASE[tr["event"]], "event": tr["event"], "state": tr["from"],
         "reason": tr["reason"]}
        for tr in transitions if tr["event"] in FAILURE_PHASE
    ]  # fmt: skip
    summary = log.messages("/pickfsm/summary")
    return {
        "path": str(log.path),
        "mission": log.metadata.get("mission"),
        "backend": log.metadata.get("backend"),
        "seed": log.metadata.get("seed"),
        "pickfsm": log.metadata.get("pickfsm"),
        "duration_s": round(log.duration_s, 3),
        "truncated": log.truncated,
        "channels": channels,
        "transitions": transitions,
        "failures": failures,
        "final_state": summary[-1][1].get("final_state") if summary else None,
    }
