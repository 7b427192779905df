"""Turning what the machine saw and did into JSON messages, and back, exactly.

Floats go through `repr` (JSON round-trips them bit for bit); NaN proprio
samples are `null`. Images travel as the bytes the camera produced when it
says which (`camera.last_encoded`: JPEG colour, z16 PNG depth), otherwise as
lossless PNG; depth without a stream encoding is stored as raw float32. So a
replayed frame is the frame the controller got.
"""

from __future__ import annotations

import base64
import json
import math
from typing import Any

import cv2
import numpy as np
from pydantic import TypeAdapter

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
        z16 = cv2.imdecode(np.frombuffer(unb64(depth["data"]), np.uint8), cv2.IMREAD_UNCHANGED)
        d = z16.astype(np.float32) * np.float32(info["depth_unit_m"])
        d[z16 == 0] = np.nan
    elif info["depth"] == "f32":
        d = np.frombuffer(unb64(info["depth_f32"]), np.float32).reshape(info["height"], info["width"]).copy()
    tool = info["T_base_tool"]
    return Frame(rgb, d, np.array(info["K"]), np.array(info["T_base_cam"]), info["stamp"], info["seq"],
                 T_base_tool=None if tool is None else np.array(tool),
                 gripper_opening_m=info["gripper_opening_m"])  # fmt: skip


def calibration(frame: Frame) -> dict[str, Any]:
    K = np.asarray(frame.K)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {
        "timestamp": stamp(frame.stamp), "frame_id": "camera", "width": frame.width, "height": frame.height,
        "distortion_model": "plumb_bob", "D": [0.0] * 5, "K": K.reshape(-1).tolist(),
        "R": np.eye(3).reshape(-1).tolist(), "P": P.reshape(-1).tolist(),
    }  # fmt: skip


def _transform(t: float, parent: str, child: str, T: np.ndarray) -> dict[str, Any]:
    R = T[:3, :3]
    q = _quaternion(R)
    return {
        "timestamp": stamp(t), "parent_frame_id": parent, "child_frame_id": child,
        "translation": dict(zip("xyz", T[:3, 3].tolist())), "rotation": dict(zip("xyzw", q)),
    }  # fmt: skip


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
        "kind": "execute", "label": traj.label, "joint_names": list(traj.joint_names),
        "t": np.asarray(traj.t).tolist(), "q": np.asarray(traj.q).tolist(), "qd": np.asarray(traj.qd).tolist(),
    }  # fmt: skip


def same_command(expected: dict[str, Any], got: dict[str, Any]) -> bool:
    """Commands are equal when every recorded value is equal (trajectories sample by sample)."""
    return expected == got


def describe_command(cmd: dict[str, Any] | None) -> str:
    if cmd is None:
        return "nothing"
    if cmd.get("kind") == "execute":
        q = cmd["q"]
        return (f"execute {cmd['label'] or 'trajectory'} ({len(q)} samples, {cmd['t'][-1]:.3f} s, "
                f"to {np.round(q[-1], 4).tolist()})")  # fmt: skip
    if cmd.get("kind") == "close":
        return f"close with {cmd['force_n']} N"
    return str(cmd.get("kind"))
