"""Reading a pickfsm log back, checked: CRCs, record framing, every message against its schema; `inspect`.

What is checked, and what happens (the policy `inspect` and `replay` document):

- Every chunk's payload is checked against its CRC (and must decompress to its stated size). A chunk that
  fails is skipped and reported with what it held (its time range, and how many messages on which topics
  from the message indexes that follow it); the chunks after it are still read.
- Bytes that do not frame as records (a corrupt record length or opcode) are skipped up to the next chunk
  that passes its CRC, and reported.
- The data section's CRC, the mission attachment's CRC and the summary section's CRC are checked where the
  writer wrote them (logs before the recorder enabled the data-section CRC have none: 0).
- A message that is not JSON, or does not match its topic's schema (`recording.schemas.check_message`), is
  dropped and reported as `FILE: TOPIC, message N: what is wrong` (N counts the topic's messages read).

Every problem is one line in `Log.problems`. A file cut off mid-write (it ends before its data section
does) is `truncated`, not a problem: it is read up to its last complete chunk. Only a file that cannot be
a pickfsm log at all raises LogError: not a regular file, no MCAP magic, no pickfsm metadata, no mission
config, another format version. Reading never raises anything else, whatever the bytes.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata

from pickfsm.recording.schemas import FORMAT, VERSION, check_message
from pickfsm.safeio import FileProblem, read_input

MAGIC = b"\x89MCAP0\r\n"
MAX_LOG_BYTES = 4 * 2**30  # read whole: the messages are all decoded into memory anyway
ENVIRONMENT_KEYS = ("cpu", "platform", "python")  # and every "lib.<distribution>" key

# Records a data section may hold (anything else there means the framing is lost).
_DATA_RECORDS = {
    Opcode.HEADER,
    Opcode.SCHEMA,
    Opcode.CHANNEL,
    Opcode.MESSAGE,
    Opcode.CHUNK,
    Opcode.MESSAGE_INDEX,
    Opcode.ATTACHMENT,
    Opcode.METADATA,
    Opcode.DATA_END,
}
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, CRC
_DATA_END_RECORD = struct.pack("<BQ", Opcode.DATA_END, 4)
_MAX_CHUNK_BYTES = 2**31  # a chunk claiming to decompress to more than this is corrupt
_BAD_HEADER = "its header is corrupt"
_MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_PARSERS: dict[int, Any] = {
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
    Opcode.ATTACHMENT: Attachment,
    Opcode.MESSAGE: Message,
}


class LogError(ValueError):
    """The file is not a pickfsm log this version can read; `problems` says why, one line each."""

    def __init__(self, problems: list[str] | str) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("; ".join(self.problems))


@dataclass
class Log:
    path: Path
    metadata: dict[str, str]
    config: dict[str, Any]
    topics: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    truncated: bool = False
    truncation: str = ""
    problems: list[str] = field(default_factory=list)  # corrupt chunks, malformed messages: one line each

    def messages(self, topic: str) -> list[tuple[float, Any]]:
        return self.topics.get(topic, [])

    @property
    def duration_s(self) -> float:
        ends = [m[-1][0] for m in self.topics.values() if m]
        return max(ends) if ends else 0.0

    @property
    def environment(self) -> dict[str, str]:
        """The CPU, platform, Python and numeric libraries' versions that recorded the log (empty if unsaid)."""
        return {k: v for k, v in self.metadata.items() if k in ENVIRONMENT_KEYS or k.startswith("lib.")}


def read_log(path: str | Path, *, topics: set[str] | None = None) -> Log:
    """All messages of the log (or of `topics`), decoded and checked, in order; see the module docstring."""
    path = Path(path)
    try:
        data = read_input(path, max_bytes=MAX_LOG_BYTES)
    except FileProblem as exc:
        raise LogError(str(exc)) from None
    if not data:
        raise LogError(f"{path}: an empty file, not an MCAP log")
    if not data.startswith(MAGIC):
        raise LogError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    scan = _Scan(data, path)
    scan.run()
    messages, bad = _decode(scan, path, topics)
    problems = scan.problems + bad
    metadata = _pickfsm_metadata(scan, path, problems)
    config = _mission_config(scan, path, problems)
    return Log(path, metadata, config, messages, scan.truncated, scan.truncation, problems)


def _pickfsm_metadata(scan: _Scan, path: Path, problems: list[str]) -> dict[str, str]:
    metadata = scan.metadata.get("pickfsm")
    if metadata is None:
        raise LogError(
            [
                *problems,
                f"{path}: an MCAP file but not a pickfsm log (no 'pickfsm' metadata)"
                + (f"; it is also truncated ({scan.truncation})" if scan.truncated else ""),
            ]
        )
    if metadata.get("format") != FORMAT:
        raise LogError([*problems, f"{path}: not a pickfsm log (format {metadata.get('format')!r})"])
    if metadata.get("version") != VERSION:
        written = f"written by pickfsm {metadata.get('pickfsm', '?')}"
        raise LogError(
            [
                *problems,
                f"{path}: log format version {metadata.get('version')!r}, {written}; "
                f"this pickfsm reads version {VERSION}",
            ]
        )
    if not metadata.get("seed", "0").lstrip("-").isdigit():
        problems.append(f"{path}: metadata: seed {metadata['seed']!r} is not an integer")
    return metadata


def _mission_config(scan: _Scan, path: Path, problems: list[str]) -> dict[str, Any]:
    raw = scan.attachments.get("mission.json")
    if raw is None:
        raise LogError([*problems, f"{path}: the log has no mission config (attachment mission.json)"])
    try:
        config = json.loads(raw)
    except (ValueError, RecursionError):
        config = None
    if not isinstance(config, dict):
        raise LogError([*problems, f"{path}: the mission config (attachment mission.json) is not a JSON object"])
    return config


def _decode(scan: _Scan, path: Path, wanted: set[str] | None) -> tuple[dict[str, list[tuple[float, Any]]], list[str]]:
    """The messages by topic, JSON-decoded and checked, and one problem line per malformed one."""
    names = {**scan.summary_channels, **scan.channels}
    out: dict[str, list[tuple[float, Any]]] = defaultdict(list)
    problems: list[str] = []
    numbers: Counter[str] = Counter()
    orphans: Counter[int] = Counter()
    for channel_id, log_time, raw in scan.messages:
        topic = names.get(channel_id)
        if topic is None:
            orphans[channel_id] += 1
            continue
        numbers[topic] += 1
        if wanted is not None and topic not in wanted:
            continue
        try:
            message = json.loads(raw)
        except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
            problems.append(f"{path}: {topic}, message {numbers[topic]}: not JSON ({type(exc).__name__})")
            continue
        why = check_message(topic, message)
        if why is not None:
            problems.append(f"{path}: {topic}, message {numbers[topic]}: {why}")
            continue
        out[topic].append((log_time / 1e9, message))
    for channel_id, n in orphans.items():
        problems.append(f"{path}: {n} messages on channel {channel_id}, whose definition was lost: dropped")
    return dict(out), problems


# ----------------------------------------------------------------------- the MCAP records, checked


class _ExactStream(ReadDataStream):
    """A record stream that fails on a short read (mcap's returns what is left, which hides a corrupt size)."""

    def read(self, length: int) -> bytes:
        if length < 0:
            raise EndOfFile()
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def _parse(cls: Any, body: bytes, *args: Any) -> Any:
    """The record of type `cls` that fills `body` exactly, or None: pickfsm's writer pads no record, so a
    record whose fields do not fill its length is corrupt (a flipped length or string size)."""
    stream = _ExactStream(io.BytesIO(body))
    try:
        record = cls.read(stream, *args)
    except Exception:  # noqa: BLE001 - untrusted bytes: any failure to parse is a corrupt record
        return None
    return record if stream.count == len(body) else None


@dataclass
class _LostChunk:
    """A chunk that could not be read, and what the message indexes after it say it held."""

    number: int
    start: int
    end: int
    why: str
    t0: int | None = None
    t1: int | None = None
    counts: Counter[int] = field(default_factory=Counter)

    def count(self, index: MessageIndex) -> None:
        self.counts[index.channel_id] += len(index.records)
        times = [t for t, _ in index.records]
        if times:
            self.t0 = min(times) if self.t0 is None else min(self.t0, *times)
            self.t1 = max(times) if self.t1 is None else max(self.t1, *times)


class _Scan:
    """One pass over the file's records: channels, messages, metadata, attachments, and every problem."""

    def __init__(self, data: bytes, path: Path) -> None:
        self.data = data
        self.path = path
        self.channels: dict[int, str] = {}
        self.summary_channels: dict[int, str] = {}  # from the summary, for channels defined in a lost chunk
        self.messages: list[tuple[int, int, bytes]] = []  # channel id, log time (ns), JSON bytes
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, bytes] = {}
        self.problems: list[str] = []
        self.lost: list[_LostChunk] = []
        self.truncated = False
        self.truncation = ""
        self._chunks = 0
        self._counting: _LostChunk | None = None  # the lost chunk the next message indexes describe

    def run(self) -> None:
        pos = len(MAGIC)
        while pos >= 0:
            if pos >= len(self.data):
                self._ended_early(pos)
                break
            framed = self._frame(pos)
            if framed is None:
                pos = self._skip_unframed(pos)
                continue
            opcode, end = framed
            if opcode == Opcode.DATA_END:
                if self._data_end(pos, end):
                    break
                why: str | None = "corrupt"  # not a data-end record after all (a flipped opcode)
            else:
                why = self._record(opcode, pos, end)
            if why is None:
                pos = end
            elif end == len(self.data) or self._frame(end) is not None:  # its length holds: skip just it
                self._corrupt_record(opcode, pos, end, why)
                pos = end
            else:  # its length is what is corrupt
                pos = self._skip_unframed(pos)
        self._report_lost()

    # ---------------------------------------------------------------- framing

    def _frame(self, pos: int) -> tuple[int, int] | None:
        """(opcode, end) of the record at `pos` if it frames as a data-section record, else None."""
        if pos + 9 > len(self.data):
            return None
        opcode, length = struct.unpack_from("<BQ", self.data, pos)
        end = pos + 9 + length
        if opcode not in _DATA_RECORDS or end > len(self.data):
            return None
        return opcode, end

    def _skip_unframed(self, pos: int) -> int:
        """The next readable record after bytes that do not frame (-1: none; the scan ends)."""
        nxt = self._next_sound_record(pos + 1)
        if nxt is None:
            if not self._has_end():  # no end of file written: it was cut off mid-record
                self._cut(pos)
            else:
                self.problems.append(
                    f"{self.path}: bytes {pos}-{len(self.data)}: do not read as MCAP records "
                    f"(corrupt); skipped{self._chunk_at(pos)}"
                )
            return -1
        self.problems.append(
            f"{self.path}: bytes {pos}-{nxt}: do not read as MCAP records (corrupt); skipped{self._chunk_at(pos)}"
        )
        self._counting = None
        return nxt

    def _next_sound_record(self, start: int) -> int | None:
        """The offset of the next chunk that passes its CRC, or of the data-end record, from `start`."""
        data = self.data
        data_end = data.find(_DATA_END_RECORD, start)
        limit = data_end if data_end >= 0 else len(data)
        p = data.find(Opcode.CHUNK, start, limit)
        while p >= 0:
            framed = self._frame(p)
            if framed is not None and self._chunk_payload(p, framed[1])[0] is not None:
                return p
            p = data.find(Opcode.CHUNK, p + 1, limit)
        return data_end if data_end >= 0 else None

    def _chunk_at(self, pos: int) -> str:
        """What a corrupt region starting at `pos` held, when it starts with a chunk whose header reads."""
        if self.data[pos] != Opcode.CHUNK or pos + 9 + 16 > len(self.data):
            return ""
        t0, t1 = struct.unpack_from("<QQ", self.data, pos + 9)
        return f": a chunk of messages from t={t0 / 1e9:.3f} to {t1 / 1e9:.3f} s, lost" if t0 <= t1 else ""

    def _ended_early(self, pos: int) -> None:
        if not self._has_end():
            self._cut(pos)
        else:
            self.problems.append(f"{self.path}: the data section has no end record (corrupt)")

    def _has_end(self) -> bool:
        return self._footer() is not None or self._footer_damaged()

    def _footer_damaged(self) -> bool:
        """Whether the end of the file is a damaged footer rather than a cut: a cut file does not end in the
        MCAP magic, and does not have a footer record's opcode and length right before its last 8 bytes."""
        at = len(self.data) - len(MAGIC) - _FOOTER_SIZE
        in_place = at >= 0 and self.data[at : at + 9] == struct.pack("<BQ", Opcode.FOOTER, _FOOTER_SIZE - 9)
        return self.data.endswith(MAGIC) or in_place

    def _cut(self, pos: int) -> None:
        self.truncated = True
        rest = len(self.data) - pos
        self.truncation = f"cut off at byte {pos} of {len(self.data)}: the file ends inside its data section" + (
            f" ({rest} bytes of an incomplete record)" if rest > 0 else ""
        )

    # ---------------------------------------------------------------- records

    def _record(self, opcode: int, pos: int, end: int) -> str | None:
        """Take in one framed record; what is wrong with it if it does not parse, else None."""
        body = self.data[pos + 9 : end]
        if opcode == Opcode.CHUNK:
            return self._chunk(pos, end)
        if opcode == Opcode.MESSAGE_INDEX:
            index = _parse(MessageIndex, body)
            if index is None:
                return "corrupt"
            if self._counting is not None:
                self._counting.count(index)
            return None
        self._counting = None
        parser = _PARSERS.get(opcode)
        if parser is None:  # the header, schemas: nothing the reader needs
            return None
        record = _parse(parser, body, len(body)) if parser is Message else _parse(parser, body)
        if record is None:
            return "corrupt"
        self._take(record, body)
        return None

    def _corrupt_record(self, opcode: int, pos: int, end: int, why: str) -> None:
        if opcode == Opcode.CHUNK:
            self._lose_chunk(pos, end, why)
        else:
            self.problems.append(
                f"{self.path}: a corrupt {Opcode(opcode).name.lower()} record at bytes {pos}-{end}: skipped"
            )

    def _take(self, record: Any, body: bytes) -> None:
        if isinstance(record, Channel):
            self.channels[record.id] = record.topic
        elif isinstance(record, Message):
            self.messages.append((record.channel_id, record.log_time, record.data))
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            (crc,) = struct.unpack_from("<I", body, len(body) - 4)
            if crc and crc != zlib.crc32(body[:-4]):
                self.problems.append(f"{self.path}: the attachment {record.name!r} is corrupt (CRC mismatch): ignored")
            else:
                self.attachments[record.name] = record.data

    def _chunk(self, pos: int, end: int) -> str | None:
        self._chunks += 1
        payload, why = self._chunk_payload(pos, end)
        if payload is None:
            if why == _BAD_HEADER:  # the record's length may be what is wrong: the caller decides
                return why
            self._lose_chunk(pos, end, why)
            return None
        self._counting = None
        self._inner_records(pos, payload)
        return None

    def _lose_chunk(self, pos: int, end: int, why: str) -> None:
        lost = _LostChunk(self._chunks, pos, end, why)
        header = _parse(Chunk, self.data[pos + 9 : end])
        if header is not None:
            lost.t0, lost.t1 = header.message_start_time, header.message_end_time
        self.lost.append(lost)
        self._counting = lost  # the message indexes after it say what it held

    def _chunk_payload(self, pos: int, end: int) -> tuple[bytes | None, str]:
        """The decompressed records of the chunk at `pos` if it passes its CRC, else (None, why not)."""
        chunk = _parse(Chunk, self.data[pos + 9 : end])
        if chunk is None:
            return None, _BAD_HEADER
        if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
            return None, f"its header claims {chunk.uncompressed_size} bytes uncompressed"
        try:
            payload = _decompress(chunk)
        except Exception as exc:  # noqa: BLE001 - corrupt compressed bytes fail in many ways
            return None, f"it does not decompress ({type(exc).__name__})"
        if len(payload) != chunk.uncompressed_size:
            return None, f"it decompresses to {len(payload)} bytes, its header says {chunk.uncompressed_size}"
        if chunk.uncompressed_crc and zlib.crc32(payload) != chunk.uncompressed_crc:
            return None, "CRC mismatch"
        return payload, ""

    def _inner_records(self, pos: int, payload: bytes) -> None:
        """The channels and messages of a sound chunk (its CRC passed: a failure here is the writer's)."""
        at = 0
        while at < len(payload):
            opcode, length = struct.unpack_from("<BQ", payload, at) if at + 9 <= len(payload) else (0, 0)
            body_at, at = at + 9, at + 9 + length
            if opcode == 0 or at > len(payload) or (opcode == Opcode.MESSAGE and length < _MESSAGE_HEADER.size):
                self.problems.append(f"{self.path}: chunk {self._chunks} (byte {pos}): a cut record inside it")
                return
            if opcode == Opcode.MESSAGE:  # the bulk of a log: parsed here, not record by record
                channel_id, _, log_time, _ = _MESSAGE_HEADER.unpack_from(payload, body_at)
                self.messages.append((channel_id, log_time, payload[body_at + _MESSAGE_HEADER.size : at]))
            elif opcode == Opcode.CHANNEL:
                channel = _parse(Channel, payload[body_at:at])
                if channel is not None:
                    self.channels[channel.id] = channel.topic

    # ---------------------------------------------------------------- the end

    def _data_end(self, pos: int, end: int) -> bool:
        """Check the data section's CRC and what follows; False if this is no data-end record."""
        record = _parse(DataEnd, self.data[pos + 9 : end])
        if record is None:
            return False
        crc = record.data_section_crc
        # A corrupt chunk already explains a data-section mismatch: say the new thing only.
        if crc and crc != zlib.crc32(self.data[:pos]) and not self.problems and not self.lost:
            self.problems.append(
                f"{self.path}: the data section's CRC does not match: a corrupt byte no chunk CRC "
                "covers (a record header, a message index, the metadata, or compressed bytes that "
                "still decompress the same)"
            )
        self._summary(end)
        return True

    def _footer(self) -> Footer | None:
        at = len(self.data) - len(MAGIC) - _FOOTER_SIZE
        if at < len(MAGIC) or not self.data.endswith(MAGIC) or self.data[at] != Opcode.FOOTER:
            return None
        return _parse(Footer, self.data[at + 9 : at + _FOOTER_SIZE])

    def _summary(self, data_end: int) -> None:
        """Check the summary section and the footer; keep the summary's channels (for lost chunks)."""
        footer = self._footer()
        footer_at = len(self.data) - len(MAGIC) - _FOOTER_SIZE
        if footer is None and self._footer_damaged():
            self.problems.append(f"{self.path}: the footer at the end of the file is corrupt")
            return
        if footer is None:  # all the messages were read: what is missing is the index
            self.truncated = True
            self.truncation = f"cut off at byte {len(self.data)}, in its summary section (the index at the end)"
            return
        start = footer.summary_start or footer_at
        if not data_end <= start <= footer_at:
            self.problems.append(f"{self.path}: the footer is corrupt (its summary start {start} is out of place)")
            return
        if footer.summary_crc and footer.summary_crc != zlib.crc32(self.data[start : footer_at + 25]):
            self.problems.append(f"{self.path}: the summary section (the index at the end) is corrupt (CRC mismatch)")
            return
        at = start
        while at + 9 <= footer_at:
            opcode, length = struct.unpack_from("<BQ", self.data, at)
            if opcode == Opcode.CHANNEL:
                channel = _parse(Channel, self.data[at + 9 : at + 9 + length])
                if channel is not None:
                    self.summary_channels[channel.id] = channel.topic
            at += 9 + length

    def _report_lost(self) -> None:
        names = {**self.summary_channels, **self.channels}
        for lost in self.lost:
            span = "" if lost.t0 is None or lost.t1 is None else f", t={lost.t0 / 1e9:.3f}-{lost.t1 / 1e9:.3f} s"
            if lost.counts:
                total = sum(lost.counts.values())
                held = ", ".join(f"{names.get(c, f'channel {c}')} {n}" for c, n in sorted(lost.counts.items()))
                what = f"{total} messages lost ({held})"
            else:
                what = "its messages are lost (how many is not known)"
            self.problems.append(
                f"{self.path}: chunk {lost.number} (bytes {lost.start}-{lost.end}{span}): {lost.why}; skipped, {what}"
            )


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        return chunk.data
    if chunk.compression != "zstd":
        raise ValueError(f"unsupported compression {chunk.compression!r}")
    # Read at most one byte more than the header promises: a corrupt frame cannot make us allocate more.
    with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data)) as reader:
        return reader.read(chunk.uncompressed_size + 1)


# ----------------------------------------------------------------------- inspect


def inspect_log(path: str | Path, failure_phase: Mapping[str, int]) -> dict[str, Any]:
    """Channels, rates, duration, transitions, failures, the recording machine and the problems of a log.

    `failure_phase` maps the chart's failure events to their detection phase
    (`pickfsm.states.FAILURE_PHASE` for the mission chart): the log knows no chart."""
    log = read_log(path)
    channels = {}
    for topic, msgs in sorted(log.topics.items()):
        span = msgs[-1][0] - msgs[0][0] if len(msgs) > 1 else 0.0
        channels[topic] = {"messages": len(msgs), "rate_hz": round(len(msgs) / span, 2) if span > 0 else None}
    transitions = [m for _, m in log.messages("/pickfsm/transition")]
    failures = [
        {
            "t": tr["t"],
            "phase": failure_phase[tr["event"]],
            "event": tr["event"],
            "state": tr["from"],
            "reason": tr["reason"],
        }
        for tr in transitions
        if tr["event"] in failure_phase
    ]
    summary = log.messages("/pickfsm/summary")
    return {
        "path": str(log.path),
        "mission": log.metadata.get("mission"),
        "backend": log.metadata.get("backend"),
        "seed": log.metadata.get("seed"),
        "pickfsm": log.metadata.get("pickfsm"),
        "environment": log.environment,
        "duration_s": round(log.duration_s, 3),
        "truncated": log.truncated,
        "truncation": log.truncation,
        "channels": channels,
        "transitions": transitions,
        "failures": failures,
        "final_state": summary[-1][1].get("final_state") if summary else None,
        "problems": log.problems,
    }
