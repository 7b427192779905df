"""Recording a mission to MCAP: everything the machine saw and did.

`McapRecorder.attach(run)` wraps the backend's devices and the components of
a MissionRun (instance attributes only: states and backends are unchanged),
so every sensor reading, every command and every estimator output is written
as it happens, stamped with sim time; transitions come from a machine
listener. The file is chunked and compressed (zstd), with CRCs on every chunk
and on the whole data section; `close()` finalises it, and MissionRun/CLI call
it on every exit path (exceptions and Ctrl-C included). A file cut off
mid-write is still readable up to its last complete chunk
(`pickfsm.recording.log.read_log`). The metadata says what produced the log,
including the CPU, platform, Python and numeric libraries (`environment()`),
since the last bits of a replay's numbers depend on them.

Recording never stops the mission by raising: the constructor raises OSError
when the file cannot be created, but from then on a failed write (a full disk,
EIO, a message that does not encode) stops the recording, keeps the reason in
`error` and calls `on_error(reason)` once, so the caller can stop the mission
safely. What was written up to there reads as a truncated log.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from pickfsm import __version__
from pickfsm.engine import TransitionRecord
from pickfsm.recording import codec
from pickfsm.recording.schemas import FORMAT, TOPICS, VERSION, schema_bytes
from pickfsm.safeio import describe_os_error

# Distributions whose version can change a replay's last bits (looked up, never imported).
NUMERIC_LIBRARIES = (
    "numpy",
    "opencv-python",
    "opencv-python-headless",
    "opencv-contrib-python",
    "opencv-contrib-python-headless",
    "pin",
    "placo",
    "pybullet",
    "torch",
    "ruckig",
)


def environment() -> dict[str, str]:
    """The CPU, platform, Python and numeric libraries' versions of this machine, as log metadata."""
    env = {"cpu": cpu_model(), "platform": platform.platform(), "python": platform.python_version()}
    for dist in NUMERIC_LIBRARIES:
        try:
            env[f"lib.{dist}"] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return env


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass  # not Linux: ask the platform module
    return platform.processor() or platform.machine() or "unknown"


class McapRecorder:
    def __init__(
        self, path: str | Path, *, chunk_size: int = 512 * 1024, on_error: Callable[[str], None] | None = None
    ) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        self._on_error = on_error
        self.error: str | None = None  # why the recording stopped early, if it did
        self._writer.start(profile="", library=f"pickfsm {__version__}")
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._clock: Callable[[], float] = lambda: 0.0
        self._last_seq: int | None = None
        self._camera: Any = None
        self._png = codec.PngCache()
        self._closed = False
        self.messages = 0
        self.bytes_in = 0
        self.seconds = 0.0  # wall time spent recording

    # ------------------------------------------------------------------ writing

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            name = TOPICS[topic]
            sid = self._schemas.get(name)
            if sid is None:
                sid = self._writer.register_schema(name=name, encoding="jsonschema", data=schema_bytes(name))
                self._schemas[name] = sid
            cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = cid
        return cid

    def write(self, topic: str, t: float, message: Any) -> None:
        def add() -> None:
            data = codec.dumps(message)
            n = codec.ns(t)
            self._writer.add_message(self._channel(topic), log_time=n, data=data, publish_time=n)
            self.messages += 1
            self.bytes_in += len(data)

        self._safely(f"a {topic} message", add)

    def _safely(self, what: str, write: Callable[[], None]) -> None:
        """Run one write; on any failure stop recording (never raise into the mission) and say why."""
        if self._closed or self.error is not None:
            return
        try:
            write()
        except OSError as exc:
            self._fail(f"{describe_os_error(exc)} after {self._size_mb():.1f} MB")
        except Exception as exc:  # noqa: BLE001 - a recorder bug must not crash the cell: it is reported
            self._fail(f"cannot record {what}: {type(exc).__name__}: {exc}")

    def _fail(self, reason: str) -> None:
        if self.error is None:
            self.error = reason
            if self._on_error is not None:
                self._on_error(reason)

    def _size_mb(self) -> float:
        try:
            return os.fstat(self._file.fileno()).st_size / 1e6
        except (OSError, ValueError, AttributeError):  # closed, or not a real file
            return 0.0

    def header(self, run: Any) -> None:
        """The mission config (attachment), what produced the log (metadata), the start time."""
        cfg = run.config.model_dump(mode="json")
        metadata = {
            "format": FORMAT,
            "version": VERSION,
            "pickfsm": __version__,
            "mission": run.config.name,
            "backend": run.loaded.backend.info.name,
            "seed": str(run.seed),
            "path": str(run.loaded.path or ""),
            **environment(),
        }
        self._safely("the metadata", lambda: self._writer.add_metadata("pickfsm", metadata))
        self._safely(
            "the mission config",
            lambda: self._writer.add_attachment(
                create_time=time.time_ns(),
                log_time=0,
                name="mission.json",
                media_type="application/json",
                data=json.dumps(cfg).encode(),
            ),
        )

    # ------------------------------------------------------------------ wiring

    def attach(self, run: Any) -> None:
        """Record `run` (a MissionRun): devices, components, transitions and the clock."""
        backend, s = run.backend, run.services
        self._clock = backend.clock.now
        self._camera = s.camera
        self.header(run)
        self.write("/clock", self._clock(), {"t": self._clock()})
        self._wrap_devices(s)
        self._wrap_perception(s)
        self._wrap_proprioception(s)
        self._wrap(backend, "step", lambda r, dt: self.write("/clock", self._clock(), {"t": self._clock()}))
        run.machine.add_listener(self._on_transition)

    def _at_now(self, topic: str) -> Callable[[dict[str, Any]], None]:
        """Writes a message on `topic`, stamped with the clock's time when it is written."""
        return lambda message: self.write(topic, self._clock(), message)

    def _wrap_devices(self, s: Any) -> None:
        """The camera, proprioception, arm and gripper: what they return and what they are told."""
        wrap, arm, gripper = self._wrap, self._at_now("/arm/command"), self._at_now("/gripper/command")
        wrap(s.camera, "capture", self._on_capture)
        wrap(s.proprio, "read", self._on_proprio)
        joints, moving = self._at_now("/arm/joint_state"), self._at_now("/arm/moving")
        wrap(s.arm, "joint_state", lambda r, *a: joints(codec.JOINTS.dump_python(r, mode="json")))
        wrap(s.arm, "is_moving", lambda r, *a: moving({"moving": bool(r)}))
        wrap(s.arm, "execute", lambda r, traj: arm(codec.trajectory(traj)))
        wrap(s.arm, "stop", lambda r: arm({"kind": "stop"}))
        wrap(s.gripper, "close", lambda r, f: gripper({"kind": "close", "force_n": float(f)}))
        wrap(s.gripper, "open", lambda r: gripper({"kind": "open"}))

    def _wrap_perception(self, s: Any) -> None:
        """The detector, the pose estimator and the tracker: what each concluded."""
        wrap, tracker = self._wrap, self._at_now("/estimates/tracker")
        detector, pose = self._at_now("/estimates/detector"), self._at_now("/estimates/pose")
        wrap(
            s.detector,
            "detect",
            lambda r, frame: detector({"seq": frame.seq, "detections": codec.DETECTIONS.dump_python(r, mode="json")}),
        )
        wrap(
            s.pose,
            "estimate",
            lambda r, frame, dets: pose({"seq": frame.seq, "candidates": codec.CANDIDATES.dump_python(r, mode="json")}),
        )
        wrap(s.tracker, "init", lambda r, rgb, box: tracker({"call": "init", "box": list(box)}))
        wrap(
            s.tracker,
            "update",
            lambda r, rgb: tracker({"call": "update", "result": codec.TRACK.dump_python(r, mode="json")}),
        )

    def _wrap_proprioception(self, s: Any) -> None:
        """The contact estimator and the failure fusion: their readings and μ*."""
        wrap, contact, fusion = self._wrap, self._at_now("/estimates/contact"), self._at_now("/estimates/fusion")
        wrap(s.contact, "update", lambda r, batch: contact(codec.CONTACT.dump_python(r, mode="json")))
        wrap(s.contact, "reset", lambda r: contact({"reset": True}))

        def on_fusion(r: float, f_g: float, f_max: float, d: float, wh: tuple[float, float]) -> None:
            displacement = d if math_finite(d) else None
            fusion({"mu_star": r, "f_g_n": f_g, "f_max_n": f_max, "displacement_px": displacement, "box_wh": list(wh)})

        wrap(s.fusion, "probability", on_fusion)

    def _wrap(self, obj: Any, name: str, after: Callable[..., None]) -> None:
        inner = getattr(obj, name)
        recorder = self

        def recorded(*args: Any) -> Any:
            result = inner(*args)
            t0 = time.perf_counter()
            recorder._safely(f"{name}()", lambda: after(result, *args))
            recorder.seconds += time.perf_counter() - t0
            return result

        setattr(obj, name, recorded)

    def _on_capture(self, frame: Any) -> None:
        t = self._clock()
        if frame is None:
            self.write("/camera/calls", t, {"seq": None})
            return
        self.write("/camera/calls", t, {"seq": frame.seq})
        if frame.seq != self._last_seq:
            self._last_seq = frame.seq
            encoded = getattr(self._camera, "last_encoded", None)
            for topic, message in codec.encode_frame(frame, encoded, self._png).items():
                self.write(topic, frame.stamp, message)

    def _on_proprio(self, batch: Any) -> None:
        """Every sample, one message per read, empty reads too (a 1 kHz stream in 100 Hz
        messages); NaN -> null."""
        self.write(
            "/proprio",
            self._clock(),
            {
                "t": [_num(v) for v in batch.stamp.tolist()],
                "p1_kpa": [_num(v) for v in batch.p1_kpa.tolist()],
                "p2_kpa": [_num(v) for v in batch.p2_kpa.tolist()],
                "x_f_m": [_num(v) for v in batch.x_f_m.tolist()],
            },
        )

    def _on_transition(self, rec: TransitionRecord) -> None:
        self.write("/pickfsm/transition", rec.t, rec.to_json())

    # ------------------------------------------------------------------ the end

    def close(self, summary: dict[str, Any] | None = None) -> None:
        """Write the summary and finalise the file; never raises (a failure is kept in `error`)."""
        if self._closed:
            return
        if summary is not None:
            self._safely("the summary", lambda: self.write("/pickfsm/summary", self._clock(), summary))
        if self.error is None:  # after a failed write the writer's state is unknown: leave the file cut
            self._safely("the end of the log", self._writer.finish)
        self._closed = True
        try:
            self._file.close()
        except OSError as exc:  # the last buffered bytes did not reach the disk either
            self._fail(f"{describe_os_error(exc)} after {self._size_mb():.1f} MB")


def math_finite(value: float) -> bool:
    return bool(np.isfinite(value))


def _num(value: float) -> float | None:
    return None if value != value else value  # NaN -> null
