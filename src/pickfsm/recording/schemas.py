"""Message schemas of a pickfsm log: Foxglove's well-known ones where they fit, our own otherwise.

All channels are JSON encoded with a JSON Schema, so Foxglove opens a log
with no plug-in: images (`foxglove.CompressedImage`), the camera model
(`foxglove.CameraCalibration`), poses (`foxglove.FrameTransforms`), and plots
of any field of the pickfsm messages.
"""

from __future__ import annotations

import json
from typing import Any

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
