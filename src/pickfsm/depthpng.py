"""The depth stream as a real RGB-D camera gives it: z16, a 16-bit PNG of depth in `unit_m` steps,
0 where there is no depth. One codec for the simulated camera, the recorded logs and the datasets."""

from __future__ import annotations

import cv2
import numpy as np


def depth_to_z16(depth: np.ndarray, unit_m: float) -> np.ndarray:
    """Metres (NaN or inf: no depth) to z16 steps; valid depth is at least one step."""
    return np.where(np.isfinite(depth), np.clip(np.round(depth / unit_m), 1, 65535), 0).astype(np.uint16)


def z16_to_depth(z16: np.ndarray, unit_m: float) -> np.ndarray:
    """z16 steps to metres (float32, NaN where 0)."""
    depth = z16.astype(np.float32) * np.float32(unit_m)
    depth[z16 == 0] = np.nan
    return depth


def encode_z16_png(z16: np.ndarray) -> bytes:
    _, buf = cv2.imencode(".png", z16)
    return buf.tobytes()


def encode_depth_png(depth: np.ndarray, unit_m: float) -> bytes:
    """Metres (NaN or inf: no depth) to a z16 PNG; valid depth is at least one step."""
    return encode_z16_png(depth_to_z16(depth, unit_m))


def decode_depth_png(data: bytes, unit_m: float) -> np.ndarray:
    """A z16 PNG to metres (float32, NaN where it is 0); ValueError for anything else."""
    z16 = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if z16 is None or z16.dtype != np.uint16:
        raise ValueError("cannot decode the depth image (expected a 16-bit PNG)")
    return z16_to_depth(z16, unit_m)
