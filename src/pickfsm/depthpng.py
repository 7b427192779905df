"""The depth stream as a real RGB-D camera gives it: z16, a 16-bit PNG of depth in `unit_m` steps,
0 where there is no depth. One codec for the simulated camera, the recorded logs and the datasets."""

from __future__ import annotations

import cv2
import numpy as np


def encode_depth_png(depth: np.ndarray, unit_m: float) -> bytes:
    """Metres (NaN or inf: no depth) to a z16 PNG; valid depth is at least one step."""
    z16 = np.where(np.isfinite(depth), np.clip(np.round(depth / unit_m), 1, 65535), 0).astype(np.uint16)
    _, buf = cv2.imencode(".png", z16)
    return buf.tobytes()


def decode_depth_png(data: bytes, unit_m: float) -> np.ndarray:
    """A z16 PNG to metres (float32, NaN where it is 0); ValueError for anything else."""
    z16 = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if z16 is None or z16.dtype != np.uint16:
        raise ValueError("cannot decode the depth image (expected a 16-bit PNG)")
    depth = z16.astype(np.float32) * np.float32(unit_m)
    depth[z16 == 0] = np.nan
    return depth
