"""Turning what the machine saw and did into JSON messages, and back, exactly; comparing commands.

Floats go through `repr` (JSON round-trips them bit for bit); NaN proprio
samples are `null`. Images travel as the bytes the camera produced when it
says which (`camera.last_encoded`: JPEG colour, z16 PNG depth), otherwise as
lossless PNG; depth without a stream encoding is stored as raw float32. So a
replayed frame is the frame the controller got. A replayed command is compared
with the recorded one within a tolerance per quantity (`TOLERANCES`: the last
bits of a planner's output differ between CPUs), or bit for bit on request.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from pydantic import TypeAdapter

from pickfsm.depthpng import decode_depth_png
from pickfsm.types import Candidate, ContactReading, Detection, Frame, JointState, TrackResult, Trajectory

DETECTIONS: TypeAdapter[list[Detection]] = TypeAdapter(list[Detection])
CANDIDATES: TypeAdapter[list[Candidate]] = TypeAdapter(list[Candidate])
TRACK: TypeAdapter[TrackResult] = TypeAdapter(TrackResult)
CONTACT: TypeAdapter[ContactReading] = TypeAdapter(ContactReading)
JOINTS: TypeAdapter[JointState] = TypeAdapter(JointState)


def ns(t: float) -> int:
    return int(round(t * 1e9))


def stamp(t: float) -> dict[str, int]:
    n = ns(t)
    return {"sec": n // 1_000_000_000, "nsec": n % 1_000_000_000}


def dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=True).encode()


def loads(data: bytes) -> Any:
    return json.loads(data)


def b64(data: bytes) -> str:
    return base64.b64encode(data).decode()


def unb64(text: str) -> bytes:
    return base64.b64decode(text)


# ----------------------------------------------------------------------- frames


class PngCache:
    """Lossless PNG of the last image buffer seen: cameras that reuse a buffer encode once."""

    def __init__(self) -> None:
        self._buffer: Any = None
        self._bytes = b""

    def encode(self, rgb: np.ndarray) -> bytes:
        if rgb is not self._buffer or rgb.flags.writeable:
            ok, buf = cv2.imencode(".png", cv2.cvtColor(np.asarray(rgb), cv2.COLOR_RGB2BGR))
            self._buffer, self._bytes = rgb, buf.tobytes()
        return self._bytes


def encode_frame(frame: Frame, encoded: Any, png: PngCache | None = None) -> dict[str, Any]:
    """The messages for one frame: colour, depth, calibration, transforms and frame info."""
    t = frame.stamp
    if encoded is not None:
        rgb_format, rgb_bytes = encoded.rgb_format, encoded.rgb_bytes
        depth_png, unit = encoded.depth_png, encoded.depth_unit_m
    else:
        rgb_bytes = (png or PngCache()).encode(frame.rgb)
        rgb_format, depth_png, unit = "png", None, None
    info: dict[str, Any] = {
        "seq": frame.seq,
        "stamp": t,
        "width": frame.width,
        "height": frame.height,
        "K": np.asarray(frame.K).tolist(),
        "T_base_cam": np.asarray(frame.T_base_cam).tolist(),
        "T_base_tool": None if frame.T_base_tool is None else np.asarray(frame.T_base_tool).tolist(),
        "gripper_opening_m": frame.gripper_opening_m,
        "depth": None if frame.depth is None else ("png16" if depth_png is not None else "f32"),
        "depth_unit_m": unit,
    }
    if frame.depth is not None and depth_png is None:
        info["depth_f32"] = b64(np.ascontiguousarray(frame.depth, dtype=np.float32).tobytes())
    out = {
        "/camera/frame": info,
        "/camera/image": {"timestamp": stamp(t), "frame_id": "camera", "format": rgb_format, "data": b64(rgb_bytes)},
        "/camera/calibration": calibration(frame),
        "/tf": transforms(frame),
    }
    if depth_png is not None:
        out["/camera/depth"] = {"timestamp": stamp(t), "frame_id": "camera", "format": "png", "data": b64(depth_png)}
    return out


def decode_pixels(data: str) -> np.ndarray:
    """RGB pixels of a base64 colour image (read-only: cached decodes are shared)."""
    bgr = cv2.imdecode(np.frombuffer(unb64(data), np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("the colour image does not decode")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    rgb.flags.writeable = False
    return rgb


def decode_frame(
    info: dict[str, Any], image: dict[str, Any], depth: dict[str, Any] | None, pixels: Any = decode_pixels
) -> Frame:
    try:
        rgb = pixels(image["data"])
    except ValueError as exc:
        raise ValueError(f"frame {info['seq']}: {exc}") from None
    d = None
    if info["depth"] == "png16":
        if depth is None:
            raise ValueError(f"frame {info['seq']}: its depth image is missing from the log")
        try:
            d = decode_depth_png(unb64(depth["data"]), info["depth_unit_m"])
        except ValueError:
            raise ValueError(f"frame {info['seq']}: its depth image does not decode") from None
    elif info["depth"] == "f32":
        d = np.frombuffer(unb64(info["depth_f32"]), np.float32).reshape(info["height"], info["width"]).copy()
    tool = info["T_base_tool"]
    return Frame(
        rgb,
        d,
        np.array(info["K"]),
        np.array(info["T_base_cam"]),
        info["stamp"],
        info["seq"],
        T_base_tool=None if tool is None else np.array(tool),
        gripper_opening_m=info["gripper_opening_m"],
    )


def calibration(frame: Frame) -> dict[str, Any]:
    K = np.asarray(frame.K)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {
        "timestamp": stamp(frame.stamp),
        "frame_id": "camera",
        "width": frame.width,
        "height": frame.height,
        "distortion_model": "plumb_bob",
        "D": [0.0] * 5,
        "K": K.reshape(-1).tolist(),
        "R": np.eye(3).reshape(-1).tolist(),
        "P": P.reshape(-1).tolist(),
    }


def _transform(t: float, parent: str, child: str, T: np.ndarray) -> dict[str, Any]:
    R = T[:3, :3]
    q = _quaternion(R)
    return {
        "timestamp": stamp(t),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": dict(zip("xyz", T[:3, 3].tolist(), strict=False)),
        "rotation": dict(zip("xyzw", q, strict=False)),
    }


def transforms(frame: Frame) -> dict[str, Any]:
    out = [_transform(frame.stamp, "base", "camera", np.asarray(frame.T_base_cam))]
    if frame.T_base_tool is not None:
        out.append(_transform(frame.stamp, "base", "tool", np.asarray(frame.T_base_tool)))
    return {"transforms": out}


def _quaternion(R: np.ndarray) -> list[float]:
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    return [x, y, z, w]


# ----------------------------------------------------------------------- commands


def trajectory(traj: Trajectory) -> dict[str, Any]:
    return {
        "kind": "execute",
        "label": traj.label,
        "joint_names": list(traj.joint_names),
        "t": np.asarray(traj.t).tolist(),
        "q": np.asarray(traj.q).tolist(),
        "qd": np.asarray(traj.qd).tolist(),
    }


# Absolute tolerances of a command's numbers, per quantity: (tolerance, unit). The replay re-runs the
# planners, and their last bits depend on the CPU and the numeric libraries (two x86 CPUs put a joint
# ~1e-16 rad apart; an iterative solver can grow that towards 1e-9). Each tolerance is ~1000x above that
# noise and ~1000x below the smallest change that alters what the cell does (1 mrad, 1 ms, 1 mN).
TOLERANCES: dict[str, tuple[float, str]] = {
    "t": (1e-6, "s"),  # trajectory sample times
    "q": (1e-6, "rad"),  # joint positions (m for a prismatic joint)
    "qd": (1e-5, "rad/s"),  # joint velocities: derivatives, a little noisier than positions
    "force_n": (1e-6, "N"),  # commanded gripper force
}


@dataclass(frozen=True)
class Deviation:
    """The largest difference in one numeric field of a command, and where it is."""

    field: str
    where: str  # "sample 57, joint z"; "" for a scalar
    expected: float
    got: float

    @property
    def size(self) -> float:
        if math.isnan(self.got) or math.isnan(self.expected):  # both NaN never gets here: they agree
            return math.inf
        return abs(self.got - self.expected)

    @property
    def tolerance(self) -> float:
        return TOLERANCES[self.field][0]

    @property
    def ratio(self) -> float:
        """The size in tolerances: what compares deviations of different quantities."""
        return self.size / self.tolerance

    def __str__(self) -> str:
        tol, unit = TOLERANCES[self.field]
        at = f" ({self.where})" if self.where else ""
        return (
            f"{self.field}{at} differs by {self.size:.1e} {unit} (expected {self.expected!r}, got {self.got!r}; "
            f"tolerance {tol:g} {unit})"
        )


def compare_command(
    expected: dict[str, Any], got: dict[str, Any], *, exact: bool = False
) -> tuple[str | None, Deviation | None]:
    """(what differs, or None when they agree; the largest numeric deviation, within tolerance or not).

    Numbers in `TOLERANCES` agree within their tolerance (`exact`: bit for bit, NaN equal to NaN); every
    other value (kind, label, joint names, shapes) must be equal."""
    problem: str | None = None
    largest: Deviation | None = None
    names = expected.get("joint_names") or []
    for key in sorted(set(expected) | set(got)):
        a, b = expected.get(key), got.get(key)
        if key not in TOLERANCES or a is None or b is None:
            if a != b and problem is None:
                problem = f"{key}: expected {a!r}, got {b!r}"
            continue
        A, B = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if A.shape != B.shape:
            problem = problem or f"{key}: shape {B.shape}, expected {A.shape}"
            continue
        dev = _largest_difference(key, A, B, names)
        if dev is None:
            continue
        if largest is None or dev.ratio > largest.ratio:
            largest = dev
        if problem is None and (dev.size != 0.0 if exact else not dev.ratio <= 1.0):
            problem = str(dev)
    return problem, largest


def _largest_difference(key: str, A: np.ndarray, B: np.ndarray, names: list[str]) -> Deviation | None:
    a, b = A.reshape(-1), B.reshape(-1)
    if a.size == 0:
        return None
    diff = np.abs(a - b)
    diff[np.isnan(a) & np.isnan(b)] = 0.0  # a NaN recorded and replayed is the same NaN
    diff[np.isnan(diff)] = np.inf
    k = int(np.argmax(diff))
    if diff[k] == 0.0:
        return None
    i = np.unravel_index(k, A.shape)  # () for a scalar, (sample,) or (sample, joint)
    where = [f"sample {i[0]}"] if A.ndim >= 1 else []
    if A.ndim == 2:
        where.append(f"joint {names[i[1]]}" if i[1] < len(names) else f"joint {i[1]}")
    return Deviation(key, ", ".join(where), float(a[k]), float(b[k]))


def same_command(expected: dict[str, Any], got: dict[str, Any], *, exact: bool = False) -> bool:
    """Commands agree when every recorded value does: numbers within `TOLERANCES` (bit for bit with `exact`)."""
    return compare_command(expected, got, exact=exact)[0] is None


def describe_command(cmd: dict[str, Any] | None) -> str:
    if cmd is None:
        return "nothing"
    if cmd.get("kind") == "execute":
        q = cmd["q"]
        return (
            f"execute {cmd['label'] or 'trajectory'} ({len(q)} samples, {cmd['t'][-1]:.3f} s, "
            f"to {np.round(q[-1], 4).tolist()})"
        )
    if cmd.get("kind") == "close":
        return f"close with {cmd['force_n']} N"
    return str(cmd.get("kind"))
