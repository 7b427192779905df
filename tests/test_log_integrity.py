"""Damaged logs and full disks: CRCs, malformed messages, odd files; never a traceback (recording/log.py,
recording/recorder.py, `pickfsm inspect` and `pickfsm replay`)."""

from __future__ import annotations

import errno
import json
import os
import re
import struct
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import Writer

from pickfsm.cli import main
from pickfsm.config import mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.recording import recorder as recorder_module
from pickfsm.recording.log import LogError, read_log
from pickfsm.recording.recorder import McapRecorder

from conftest import M6, ROOT, fake_mission

SHORT = fake_mission([M6], limits={"max_sim_time_s": 3, "tick_s": 0.01})  # to the descent, ~0.2 s to record
FEW = {"/pickfsm/transition"}  # what the CRC checks need no decoding of: they run on every chunk all the same


def record(registry, path, data=SHORT, **recorder_args):  # type: ignore[no-untyped-def]
    run = MissionRun(mission_from_data(data, registry, path=ROOT / "tests" / "m.yaml"), seed=0)
    recorder = McapRecorder(path, **recorder_args)
    recorder.attach(run)
    run.closing.append(recorder.close)
    return recorder, run.run()


def rewrite_log(
    src: Path,
    dst: Path,
    edit=lambda topic, n, message: message,  # type: ignore[no-untyped-def]
    metadata=None,
):
    """Copy a log record by record; each message goes through `edit(topic, n, message)` (n counts from 1),
    which returns a JSON value, or bytes to write as they are; `metadata(dict)` edits the pickfsm metadata."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        writer = Writer(out, chunk_size=64 * 1024, enable_data_crcs=True)
        writer.start()
        schemas: dict[int, int] = {}
        channels: dict[int, tuple[int, str]] = {}
        numbers: Counter[str] = Counter()
        for rec in StreamReader(f).records:
            if isinstance(rec, Schema) and rec.id not in schemas:
                schemas[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channels:
                channels[rec.id] = (
                    writer.register_channel(rec.topic, rec.message_encoding, schemas[rec.schema_id]),
                    rec.topic,
                )
            elif isinstance(rec, Message):
                cid, topic = channels[rec.channel_id]
                numbers[topic] += 1
                new = edit(topic, numbers[topic], json.loads(rec.data))
                data = new if isinstance(new, bytes) else json.dumps(new).encode()
                writer.add_message(cid, log_time=rec.log_time, data=data, publish_time=rec.publish_time)
            elif isinstance(rec, Metadata):
                meta = dict(rec.metadata)
                writer.add_metadata(rec.name, metadata(meta) if metadata and rec.name == "pickfsm" else meta)
            elif isinstance(rec, Attachment):
                writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
        writer.finish()
    return dst


def invoke(*args: Any):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_no_traceback(result) -> None:  # type: ignore[no-untyped-def]
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)


@pytest.fixture(scope="module")
def small_chunks(registry, tmp_path_factory):  # type: ignore[no-untyped-def]
    """A short log in many small chunks, and what each chunk holds."""
    path = tmp_path_factory.mktemp("logs") / "small_chunks.mcap"
    recorder, _ = record(registry, path, chunk_size=24 * 1024)
    assert recorder.error is None
    return path, chunk_table(path)


def chunk_table(path: Path) -> list[tuple[int, int, int]]:
    """(start, end, messages) of every chunk, in file order (read with mcap's own reader)."""
    data = path.read_bytes()
    out = []
    pos = 8
    while True:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x0F:  # data end
            return out
        if opcode == 0x06:
            chunk = Chunk.read(_stream(data[pos + 9 : pos + 9 + length]))
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((pos, pos + 9 + length, n))
        pos += 9 + length


def _stream(body: bytes):  # type: ignore[no-untyped-def]
    import io

    from mcap.data_stream import ReadDataStream

    return ReadDataStream(io.BytesIO(body))


def message_count(log) -> int:  # type: ignore[no-untyped-def]
    return sum(len(m) for m in log.topics.values())


def flipped(data: bytes, offset: int, path: Path) -> Path:
    b = bytearray(data)
    b[offset] ^= 1 << (offset * 7 % 8)
    path.write_bytes(bytes(b))
    return path


# ----------------------------------------------------------------------- CRCs and bit flips


def test_the_recorder_writes_chunk_and_data_section_crcs(small_chunks):
    path, chunks = small_chunks
    assert len(chunks) >= 6
    log = read_log(path)
    assert not log.problems and not log.truncated
    assert message_count(log) == sum(n for _, _, n in chunks)


def test_a_bit_flipped_anywhere_is_detected_and_never_raises_anything_else(small_chunks, tmp_path):
    path, chunks = small_chunks
    data = path.read_bytes()
    # Evenly spread offsets, plus the first bytes of every record kind (opcode, length, first field).
    offsets = set(range(0, len(data), len(data) // 40)) | {0, 7, len(data) - 1, len(data) - 8, len(data) - 20}
    for start, _, _ in chunks[:2]:
        offsets |= {start, start + 1, start + 8, start + 9, start + 30, start + 40}
    for offset in sorted(offsets):
        try:
            log = read_log(flipped(data, offset, tmp_path / "flipped.mcap"), topics=FEW)
        except LogError as exc:  # the magic, the metadata or the mission config: nothing to read
            assert exc.problems
            continue
        assert log.problems, f"a flip at byte {offset} went unnoticed"


def test_a_flipped_bit_inside_a_chunk_loses_that_chunk_only(small_chunks, tmp_path):
    path, chunks = small_chunks
    data = path.read_bytes()
    total = sum(n for _, _, n in chunks)
    for k in (0, 1, len(chunks) // 2, len(chunks) - 1):
        start, end, n = chunks[k]
        for offset in (start + 60, (start + end) // 2, end - 1):  # inside the compressed payload
            log = read_log(flipped(data, offset, tmp_path / "flipped.mcap"))
            assert len(log.problems) == 1, log.problems
            if "data section's CRC does not match" in log.problems[0]:
                # The flip hit a bit of the compressed frame that does not change what it decompresses to.
                assert message_count(log) == total
                continue
            assert re.search(
                rf": chunk {k + 1} \(bytes {start}-{end}, t=\d+\.\d+-\d+\.\d+ s\): .*; skipped, "
                rf"{n} messages lost \(/",
                log.problems[0],
            ), log.problems[0]
            # Every other chunk is still read, those after it included.
            assert message_count(log) == total - n


def test_a_corrupt_chunk_length_skips_to_the_next_sound_chunk(small_chunks, tmp_path):
    path, chunks = small_chunks
    data = bytearray(path.read_bytes())
    start, end, n = chunks[2]
    data[start + 1 : start + 9] = struct.pack("<Q", 2**40)  # runs far past the end of the file
    log = read_log(_write(tmp_path / "x.mcap", data))
    assert any(f"bytes {start}-" in p and "do not read as MCAP records" in p for p in log.problems), log.problems
    after = sum(m for s, _, m in chunks if s > start)
    assert message_count(log) >= after > 0


def _write(path: Path, data: bytes | bytearray) -> Path:
    path.write_bytes(bytes(data))
    return path


def test_a_log_cut_anywhere_reads_a_prefix_or_says_why_not(small_chunks, tmp_path):
    path, _ = small_chunks
    data = path.read_bytes()
    full = read_log(path)
    for cut in [*range(0, len(data), len(data) // 25), len(data) - 30, len(data) - 1]:  # the last two: the footer
        try:
            log = read_log(_write(tmp_path / "cut.mcap", data[:cut]), topics=FEW)
        except LogError as exc:
            assert cut < 4096, (cut, exc.problems)  # only before the metadata and the config are written
            continue
        assert log.truncated and not log.problems, (cut, log.problems)
        messages = log.messages("/pickfsm/transition")
        assert messages == full.messages("/pickfsm/transition")[: len(messages)]


def test_garbage_after_the_magic_is_a_clear_error(tmp_path):
    import random

    rng = random.Random(13)
    for i in range(20):
        body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 3000)))
        path = _write(tmp_path / f"g{i}.mcap", b"\x89MCAP0\r\n" + body)
        with pytest.raises(LogError):
            read_log(path)


# ----------------------------------------------------------------------- malformed messages


def _malformed(topic: str, n: int, message: Any) -> Any:
    if topic == "/pickfsm/transition" and n == 3:
        return {k: v for k, v in message.items() if k != "event"}
    if topic == "/pickfsm/transition" and n == 4:
        return list(message.values())
    if topic == "/pickfsm/summary":
        return [message]
    if topic == "/proprio" and n == 10:
        return dict(message, x_f_m=message["x_f_m"][:-1])
    if topic == "/clock" and n == 5:
        return b'{"t": 0.05'
    if topic == "/arm/joint_state" and n == 7:
        return dict(message, q="abc")
    if topic == "/arm/command" and n == 1:
        return dict(message, qd=[row[:-1] for row in message["qd"]])
    if topic == "/camera/frame" and n == 2:
        return dict(message, K=[[1.0, 0.0], [0.0, 1.0]])
    return message


MALFORMED = [
    r"/pickfsm/transition, message 3: event: missing",
    r"/pickfsm/transition, message 4: a JSON array, not an object",
    r"/pickfsm/summary, message 1: a JSON array, not an object",
    r"/proprio, message 10: column x_f_m has \d+ samples, t has \d+",
    r"/clock, message 5: not JSON \(JSONDecodeError\)",
    r"/arm/joint_state, message 7: q: Input should be a valid list",
    r"/arm/command, message 1: qd is not \d+x4",
    r"/camera/frame, message 2: K is not 3x3",
]


@pytest.fixture(scope="module")
def malformed(small_chunks, tmp_path_factory):  # type: ignore[no-untyped-def]
    path, _ = small_chunks
    return rewrite_log(path, tmp_path_factory.mktemp("bad") / "malformed.mcap", _malformed)


def test_every_malformed_message_is_reported_and_dropped(small_chunks, malformed):
    full = read_log(small_chunks[0])
    log = read_log(malformed)
    assert len(log.problems) == len(MALFORMED), log.problems
    for pattern, line in zip(MALFORMED, sorted(log.problems, key=lambda p: _order(p)), strict=False):
        assert re.fullmatch(re.escape(f"{malformed}: ") + pattern, line), line
    assert len(log.messages("/pickfsm/transition")) == len(full.messages("/pickfsm/transition")) - 2
    assert log.messages("/pickfsm/summary") == []


def _order(problem: str) -> int:
    return next(i for i, p in enumerate(MALFORMED) if re.search(p, problem))


def test_inspect_shows_what_it_read_then_the_problems_and_exits_2(malformed):
    result = invoke("inspect", malformed)
    assert_no_traceback(result)
    assert result.exit_code == 2
    assert "mission 'test'" in result.stdout and "DAMAGED: 8 problems" in result.stdout
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == len(MALFORMED)
    assert all(any(re.search(p, e) for e in errors) for p in MALFORMED)


def test_replay_refuses_a_damaged_log_with_the_list_of_problems(malformed):
    result = invoke("replay", malformed)
    assert_no_traceback(result)
    assert result.exit_code == 2
    assert all(re.search(p, result.stderr) for p in MALFORMED)
    assert "not replayed: the log is damaged (8 problems)" in result.stderr
    assert invoke("replay", malformed, "--proprio-only").exit_code == 2


def test_an_image_that_does_not_decode_is_found_by_replay_and_refused(small_chunks, tmp_path):
    import base64

    def bad_image(topic: str, n: int, message: Any) -> Any:
        if topic == "/camera/image" and n == 3:
            return dict(message, data=base64.b64encode(b"not an image").decode())
        return message

    path = rewrite_log(small_chunks[0], tmp_path / "image.mcap", bad_image)
    assert read_log(path).problems == []  # well-formed: base64 of something
    result = invoke("replay", path)
    assert_no_traceback(result)
    assert result.exit_code == 2
    assert re.search(
        r"error: .*image\.mcap: /camera/image, message 3: frame \d+: the colour image does not decode", result.stderr
    ), result.stderr


def test_inspect_and_replay_of_a_log_with_a_corrupt_chunk_exit_2(small_chunks, tmp_path):
    path, chunks = small_chunks
    start, end, n = chunks[1]
    bad = flipped(path.read_bytes(), (start + end) // 2, tmp_path / "bad.mcap")
    inspected = invoke("inspect", bad)
    assert_no_traceback(inspected)
    assert inspected.exit_code == 2 and "final state:" in inspected.stdout
    assert re.search(
        rf"error: .*chunk 2 \(bytes {start}-{end}, t=\d+\.\d+-\d+\.\d+ s\): .*{n} messages lost", inspected.stderr
    )
    replayed = invoke("replay", bad)
    assert_no_traceback(replayed)
    assert replayed.exit_code == 2 and "chunk 2" in replayed.stderr and "DIVERGED" not in replayed.output


# ----------------------------------------------------------------------- files that are not logs


def _no_config(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("pickfsm", {"format": "pickfsm-log", "version": "1", "pickfsm": "0.1.0"})
        w.finish()
    return path


def _config_not_an_object(path: Path) -> Path:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("pickfsm", {"format": "pickfsm-log", "version": "1", "pickfsm": "0.1.0"})
        w.add_attachment(0, 0, "mission.json", "application/json", b"[1, 2]")
        w.finish()
    return path


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


ODD_FILES = {
    "empty": (lambda p: _write(p, b""), "an empty file"),
    "folder": (lambda p: (p.mkdir(), p)[1], "folder|directory"),
    "fifo": (_fifo, "a FIFO"),
    "absent": (lambda p: p, "no such file"),
    "no config": (_no_config, "no mission config"),
    "config not an object": (_config_not_an_object, "is not a JSON object"),
}


@pytest.mark.parametrize("kind", sorted(ODD_FILES))
@pytest.mark.parametrize("command", ["inspect", "replay"])
def test_odd_files_are_one_clear_line_and_exit_2(tmp_path, kind, command):
    make, expected = ODD_FILES[kind]
    path = make(tmp_path / "odd.mcap")
    result = invoke(command, path)  # a FIFO must not block: it is refused before it is opened
    assert_no_traceback(result)
    assert result.exit_code == 2
    assert re.search(expected, result.stderr), result.stderr


def test_a_metadata_seed_that_is_not_a_number_is_a_problem(small_chunks, tmp_path):
    bad = rewrite_log(small_chunks[0], tmp_path / "seed.mcap", metadata=lambda m: dict(m, seed="zero"))
    assert read_log(bad).problems == [f"{bad}: metadata: seed 'zero' is not an integer"]


# ----------------------------------------------------------------------- the recorder on a full disk


class FillingFile:
    """A real file on a disk that fills up after `room` bytes: writes past it fail with ENOSPC."""

    def __init__(self, path: Path, room: int) -> None:
        self._f = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._room = room

    def write(self, data: bytes) -> int:
        if self._f.tell() + len(data) > self._room:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def disk_for(monkeypatch, path: Path, make) -> None:  # type: ignore[no-untyped-def]
    """The recorder opens `path` with `make(path)`; every other file as usual."""
    real_open = open

    def fake_open(p, mode="r", *args, **kwargs):  # type: ignore[no-untyped-def]
        return make(Path(p)) if Path(p) == path else real_open(p, mode, *args, **kwargs)

    monkeypatch.setattr(recorder_module, "open", fake_open, raising=False)


def test_a_disk_that_fills_up_mid_run_stops_the_recording_not_the_mission(registry, tmp_path, monkeypatch):
    path = tmp_path / "full.mcap"
    disk_for(monkeypatch, path, lambda p: FillingFile(p, 150_000))
    reasons: list[str] = []
    recorder, summary = record(registry, path, chunk_size=24 * 1024, on_error=reasons.append)
    assert summary["final_state"] == "Aborted" and summary["sim_time_s"] >= 3  # to its watchdog: the CLI stops it
    assert recorder.error is not None and reasons == [recorder.error]  # told once
    assert re.fullmatch(r"no space left on the device after 0\.1 MB", recorder.error), recorder.error
    log = read_log(path)  # what reached the disk reads as a truncated log
    assert log.truncated and not log.problems and log.messages("/pickfsm/transition")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full here")
def test_recording_to_dev_full_reports_instead_of_raising(registry):
    reasons: list[str] = []
    recorder, summary = record(registry, "/dev/full", on_error=reasons.append)
    assert summary["final_state"] == "Aborted"  # the watchdog of the short mission, not a recorder error
    assert reasons == [recorder.error] and recorder.error.startswith("no space left on the device after ")


def test_close_never_raises_when_the_last_bytes_cannot_be_written(tmp_path, monkeypatch):
    class FailingClose(FillingFile):
        def close(self) -> None:
            self._f.close()
            raise OSError(errno.EIO, os.strerror(errno.EIO))

    disk_for(monkeypatch, tmp_path / "eio.mcap", lambda p: FailingClose(p, 10**9))
    recorder = McapRecorder(tmp_path / "eio.mcap")
    recorder.write("/clock", 0.0, {"t": 0.0})
    recorder.close()
    assert recorder.error is not None and recorder.error.startswith("Input/output error after")


def test_a_message_that_does_not_encode_stops_the_recording_with_a_reason(tmp_path):
    reasons: list[str] = []
    recorder = McapRecorder(tmp_path / "bad.mcap", on_error=reasons.append)
    recorder.write("/clock", 0.0, {"t": object()})
    recorder.write("/clock", 0.01, {"t": 0.01})  # nothing more is written after a failure
    recorder.close()
    assert reasons == ["cannot record a /clock message: TypeError: Object of type object is not JSON serializable"]
    assert recorder.messages == 0
