"""Message schemas of a pickfsm log: Foxglove's well-known ones where they fit, our own otherwise;
and the checks a message read back must pass (`check_message`).

All channels are JSON encoded with a JSON Schema, so Foxglove opens a log
with no plug-in: images (`foxglove.CompressedImage`), the camera model
(`foxglove.CameraCalibration`), poses (`foxglove.FrameTransforms`), and plots
of any field of the pickfsm messages.
"""

from __future__ import annotations

import binascii
import json
from typing import Annotated, Any, Literal

from annotated_types import Gt, Len
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, ValidationError, field_validator, model_validator

FORMAT = "pickfsm-log"
VERSION = "1"

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}

FOXGLOVE: dict[str, dict[str, Any]] = {
    "foxglove.CompressedImage": {
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "data": {"type": "string", "contentEncoding": "base64"},
            "format": {"type": "string"},
        },
    },
    "foxglove.CameraCalibration": {
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "width": {"type": "integer"},
            "height": {"type": "integer"},
            "distortion_model": {"type": "string"},
            "D": {"type": "array", "items": {"type": "number"}},
            "K": {"type": "array", "items": {"type": "number"}},
            "R": {"type": "array", "items": {"type": "number"}},
            "P": {"type": "array", "items": {"type": "number"}},
        },
    },
    "foxglove.FrameTransforms": {
        "type": "object",
        "properties": {
            "transforms": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "parent_frame_id": {"type": "string"},
                        "child_frame_id": {"type": "string"},
                        "translation": _VEC3,
                        "rotation": _QUAT,
                    },
                },
            }
        },
    },
}


def pickfsm_schema(name: str) -> dict[str, Any]:
    """Our own messages are plain JSON objects; the schema names them for tools."""
    return {"type": "object", "title": name}


# topic -> schema name
TOPICS: dict[str, str] = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/depth": "foxglove.CompressedImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransforms",
    "/camera/frame": "pickfsm.FrameInfo",
    "/camera/calls": "pickfsm.CameraCall",
    "/proprio": "pickfsm.ProprioSample",
    "/clock": "pickfsm.Clock",
    "/arm/joint_state": "pickfsm.JointState",
    "/arm/moving": "pickfsm.ArmMoving",
    "/arm/command": "pickfsm.ArmCommand",
    "/gripper/command": "pickfsm.GripperCommand",
    "/estimates/detector": "pickfsm.Detections",
    "/estimates/pose": "pickfsm.Candidates",
    "/estimates/tracker": "pickfsm.TrackerCall",
    "/estimates/contact": "pickfsm.ContactReading",
    "/estimates/fusion": "pickfsm.FailureProbability",
    "/pickfsm/transition": "pickfsm.Transition",
    "/pickfsm/summary": "pickfsm.Summary",
}


def schema_bytes(name: str) -> bytes:
    return json.dumps(FOXGLOVE.get(name) or pickfsm_schema(name)).encode()


# ----------------------------------------------------------------------- checking messages read back
#
# What the replay and `inspect` rely on, per topic, checked when a log is read: a message that does not
# match is reported (`FILE: TOPIC, message N: what is wrong`) and dropped, so nothing downstream meets a
# missing key or a string where a number should be. Types are strict (no "1.5" for 1.5: a log written
# by pickfsm never has one); unknown keys are allowed, so a newer writer's extra fields still read.


class _Message(BaseModel):
    model_config = ConfigDict(extra="allow", strict=True, populate_by_name=True)


Vector = list[float]
Matrix = list[list[float]]
Box = Annotated[list[float], Len(4, 4)]


def _shape(name: str, rows: list[Any] | None, n: int, m: int | None = None) -> None:
    if rows is None:
        return
    if len(rows) != n or (m is not None and any(len(r) != m for r in rows)):
        raise ValueError(f"{name} is not {n}x{m}" if m is not None else f"{name} does not have {n} values")


class _Stamp(_Message):
    sec: int
    nsec: int


class Clock(_Message):
    t: FiniteFloat


class CameraCall(_Message):
    seq: int | None


class FrameInfo(_Message):
    seq: int
    stamp: FiniteFloat
    width: Annotated[int, Gt(0)]
    height: Annotated[int, Gt(0)]
    K: Matrix
    T_base_cam: Matrix
    T_base_tool: Matrix | None = None
    gripper_opening_m: float | None = None
    depth: Literal["png16", "f32"] | None = None
    depth_unit_m: float | None = None
    depth_f32: str | None = None

    @model_validator(mode="after")
    def _consistent(self) -> FrameInfo:
        _shape("K", self.K, 3, 3)
        _shape("T_base_cam", self.T_base_cam, 4, 4)
        _shape("T_base_tool", self.T_base_tool, 4, 4)
        if self.depth == "png16" and self.depth_unit_m is None:
            raise ValueError("depth 'png16' without depth_unit_m")
        if self.depth == "f32" and self.depth_f32 is None:
            raise ValueError("depth 'f32' without depth_f32")
        return self


class CompressedImage(_Message):
    timestamp: _Stamp
    frame_id: str
    format: str
    data: str

    @field_validator("data")
    @classmethod
    def _base64(cls, value: str) -> str:
        try:
            binascii.a2b_base64(value, strict_mode=True)
        except binascii.Error as exc:
            raise ValueError(f"not base64 ({exc})") from None
        return value


class CameraCalibration(_Message):
    timestamp: _Stamp
    frame_id: str
    width: int
    height: int
    distortion_model: str
    D: Vector
    K: Annotated[Vector, Len(9, 9)]
    R: Annotated[Vector, Len(9, 9)]
    P: Annotated[Vector, Len(12, 12)]


class _Vec3(_Message):
    x: float
    y: float
    z: float


class _Quat(_Vec3):
    w: float


class _Transform(_Message):
    timestamp: _Stamp
    parent_frame_id: str
    child_frame_id: str
    translation: _Vec3
    rotation: _Quat


class FrameTransforms(_Message):
    transforms: list[_Transform]


class Proprio(_Message):
    """One read's samples, column by column (null: a sample the sensor failed to give)."""

    t: list[float | None]
    p1_kpa: list[float | None]
    p2_kpa: list[float | None]
    x_f_m: list[float | None]

    @model_validator(mode="after")
    def _columns(self) -> Proprio:
        for name in ("p1_kpa", "p2_kpa", "x_f_m"):
            if len(getattr(self, name)) != len(self.t):
                raise ValueError(f"column {name} has {len(getattr(self, name))} samples, t has {len(self.t)}")
        return self


class JointStateMessage(_Message):
    names: list[str]
    q: Vector
    dq: Vector
    stamp: float
    fault: str | None = None

    @model_validator(mode="after")
    def _lengths(self) -> JointStateMessage:
        if not len(self.q) == len(self.dq) == len(self.names):
            raise ValueError(f"{len(self.names)} names, {len(self.q)} positions, {len(self.dq)} velocities")
        return self


class ArmMoving(_Message):
    moving: bool


class ArmCommand(_Message):
    kind: Literal["execute", "stop"]
    label: str | None = None
    joint_names: list[str] | None = None
    t: Vector | None = None
    q: Matrix | None = None
    qd: Matrix | None = None

    @model_validator(mode="after")
    def _trajectory(self) -> ArmCommand:
        if self.kind != "execute":
            return self
        if self.label is None or self.joint_names is None or self.t is None or self.q is None or self.qd is None:
            raise ValueError("an execute command needs label, joint_names, t, q and qd")
        if not self.t:
            raise ValueError("an execute command with no samples")
        _shape("q", self.q, len(self.t), len(self.joint_names))
        _shape("qd", self.qd, len(self.t), len(self.joint_names))
        return self


class GripperCommand(_Message):
    kind: Literal["close", "open"]
    force_n: float | None = None

    @model_validator(mode="after")
    def _force(self) -> GripperCommand:
        if self.kind == "close" and self.force_n is None:
            raise ValueError("a close command without force_n")
        return self


class _Detection(_Message):
    label: str
    score: float
    box: Box
    class_id: int = -1


class Detections(_Message):
    seq: int
    detections: list[_Detection]


class _Candidate(_Message):
    id: int
    detection: _Detection
    position_base: Annotated[Vector, Len(3, 3)]
    psi_rad: float
    T_base_grasp: Matrix
    category: str
    upright: bool = False
    size_m: Annotated[Vector, Len(2, 2)] = [0.0, 0.0]

    @model_validator(mode="after")
    def _pose(self) -> _Candidate:
        _shape("T_base_grasp", self.T_base_grasp, 4, 4)
        return self


class Candidates(_Message):
    seq: int
    candidates: list[_Candidate]


class _TrackResult(_Message):
    box: Box | None
    psr: float
    occluded: bool = False
    lost: bool = False


class TrackerCall(_Message):
    call: Literal["init", "update"]
    box: Box | None = None
    result: _TrackResult | None = None

    @model_validator(mode="after")
    def _payload(self) -> TrackerCall:
        if self.call == "init" and self.box is None:
            raise ValueError("an init call without box")
        if self.call == "update" and self.result is None:
            raise ValueError("an update call without result")
        return self


class ContactMessage(_Message):
    """A contact reading, or `{"reset": true}` when the estimator was reset."""

    reset: bool | None = None
    stamp: float | None = None
    f_g_n: float | None = None
    f_g_max_n: float | None = None
    contact: bool | None = None
    contact_lost: bool | None = None
    delta_min_n: float | None = None
    x_f_m: float | None = None
    valid: bool | None = None
    gap: int = 0

    @model_validator(mode="after")
    def _reading(self) -> ContactMessage:
        needed = ("stamp", "f_g_n", "f_g_max_n", "contact", "contact_lost", "delta_min_n", "x_f_m", "valid")
        missing = [k for k in needed if getattr(self, k) is None]
        if self.reset is None and missing:
            raise ValueError(f"a contact reading without {', '.join(missing)}")
        return self


class FailureProbability(_Message):
    mu_star: float
    f_g_n: float
    f_max_n: float
    displacement_px: float | None
    box_wh: Annotated[Vector, Len(2, 2)]


class Transition(_Message):
    t: FiniteFloat
    from_: str = Field(alias="from")
    to: str
    event: str
    reason: str
    via: str | None = None


class Summary(_Message):
    final_state: str | None
    sim_time_s: float | None = None
    objects: int | None = None


CHECKS: dict[str, type[_Message]] = {
    "/camera/image": CompressedImage,
    "/camera/depth": CompressedImage,
    "/camera/calibration": CameraCalibration,
    "/tf": FrameTransforms,
    "/camera/frame": FrameInfo,
    "/camera/calls": CameraCall,
    "/proprio": Proprio,
    "/clock": Clock,
    "/arm/joint_state": JointStateMessage,
    "/arm/moving": ArmMoving,
    "/arm/command": ArmCommand,
    "/gripper/command": GripperCommand,
    "/estimates/detector": Detections,
    "/estimates/pose": Candidates,
    "/estimates/tracker": TrackerCall,
    "/estimates/contact": ContactMessage,
    "/estimates/fusion": FailureProbability,
    "/pickfsm/transition": Transition,
    "/pickfsm/summary": Summary,
}


def check_message(topic: str, message: Any) -> str | None:
    """What is wrong with a decoded message of `topic` (None: nothing; unknown topics are not checked)."""
    model = CHECKS.get(topic)
    if model is None:
        return None
    if not isinstance(message, dict):
        return f"a JSON {_json_kind(message)}, not an object"
    try:
        model.model_validate(message)
    except ValidationError as exc:
        return "; ".join(_problem(e) for e in exc.errors()[:3]) + (
            f" (and {exc.error_count() - 3} more)" if exc.error_count() > 3 else ""
        )
    return None


def _problem(error: Any) -> str:
    where = ".".join(str(p) for p in error["loc"])
    msg = error["msg"].removeprefix("Value error, ")
    if error["type"] == "missing":
        msg = "missing"
    return f"{where}: {msg}" if where else msg


def _json_kind(value: Any) -> str:
    if isinstance(value, list):
        return "array"
    if isinstance(value, str):
        return "string"
    if isinstance(value, bool):
        return "boolean"
    if value is None:
        return "null"
    return "number"
