"""The eye-in-hand RGB-D camera: pinhole rendering from K and T_base_cam, and a D435-like depth model.

pybullet renders with OpenGL conventions (camera looking down −z, y up, image
row 0 at the top); the camera frame here is the optical (OpenCV) one: z
forward, x right, y down. The projection matrix is built from the intrinsics
so that pixel (u, v) = K·p/z exactly, and the depth buffer is linearised to
metres along the optical axis.

Depth noise (`DepthNoise`): Gaussian error growing with the square of the
distance, as stereo depth does; no depth outside the working range, on
surfaces seen at grazing angles, beside depth edges (the stereo matcher's
occlusion band), and on a fraction of the metal surfaces (specular highlights
defeat the matcher), in blobs rather than single pixels. Invalid depth is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pickfsm.depthpng import encode_z16_png

from .quiet import pb
from .scenario import DepthNoise

NEAR_M = 0.02
FAR_M = 4.0
# OpenCV optical frame -> OpenGL camera frame.
CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


# pybullet's TinyRenderer draws the image one row low against the projection it is given (a
# sphere's mask centroid lands at v + 1 of its projection by K; u is exact): the projection is
# shifted back a row so the rendered image follows K in OpenCV's convention (pixel centres at
# integers), which the perception's back-projection assumes (tests/test_pybullet_camera.py).
TINY_RENDERER_ROW_SHIFT_PX = 1.0


def projection_matrix(
    K: np.ndarray, width: int, height: int, near: float = NEAR_M, far: float = FAR_M, row_shift_px: float = 0.0
) -> list[float]:
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2] + row_shift_px
    P = np.array(
        [
            [2 * fx / width, 0.0, 1 - 2 * cx / width, 0.0],
            [0.0, 2 * fy / height, 2 * cy / height - 1, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return P.T.reshape(-1).tolist()  # column-major for OpenGL


def view_matrix(T_base_cam: np.ndarray) -> list[float]:
    T_gl_base = np.linalg.inv(T_base_cam @ CV_TO_GL)
    return T_gl_base.T.reshape(-1).tolist()


def linear_depth(buffer: np.ndarray, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    return (far * near / (far - (far - near) * buffer)).astype(np.float32)


@dataclass(frozen=True)
class Light:
    """The renderer's light for one render (pybullet's getCameraImage parameters; these defaults are
    its own). A render given a light leaves it in the client's renderer: later renders without one
    keep it, so a client that is ever lit should be given a light on every render."""

    direction: tuple[float, float, float] = (0.3, -0.4, 1.0)
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05


class RenderedView:
    """One render: colour, true depth, segmentation (the last two for the noise model and the oracle)."""

    def __init__(self, rgb: np.ndarray, depth_true: np.ndarray, seg: np.ndarray) -> None:
        self.rgb = rgb
        self.depth_true = depth_true
        self.seg = seg


def render(
    client: int,
    K: np.ndarray,
    size: tuple[int, int],
    T_base_cam: np.ndarray,
    renderer: int,
    shadows: bool,
    light: Light | None = None,
) -> RenderedView:
    """Colour, true depth and segmentation from the camera at T_base_cam; without `light`, the
    renderer's default light from the cell's direction (what every frame of the cell uses)."""
    w, h = size
    lit: dict[str, object] = {"lightDirection": [0.3, -0.4, 1.0]}
    if light is not None:
        lit = {
            "lightDirection": list(light.direction),
            "lightColor": list(light.colour),
            "lightAmbientCoeff": light.ambient,
            "lightDiffuseCoeff": light.diffuse,
            "lightSpecularCoeff": light.specular,
        }
    _, _, rgba, depth, seg = pb.getCameraImage(
        w,
        h,
        view_matrix(T_base_cam),
        projection_matrix(K, w, h, row_shift_px=TINY_RENDERER_ROW_SHIFT_PX if renderer == pb.ER_TINY_RENDERER else 0.0),
        renderer=renderer,
        flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        shadow=int(shadows),
        physicsClientId=client,
        **lit,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
    depth = linear_depth(np.asarray(depth, dtype=np.float32).reshape(h, w))
    return RenderedView(np.ascontiguousarray(rgba[:, :, :3]), depth, np.asarray(seg).reshape(h, w))


def noisy_depth(
    depth: np.ndarray,
    K: np.ndarray,
    metal: np.ndarray,
    model: DepthNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """The depth a stereo camera would report for the true depth `depth` (metres)."""
    h, w = depth.shape
    z = depth.astype(np.float32)
    out = z + rng.standard_normal(z.shape, dtype=np.float32) * np.float32(model.k_per_m) * z * z
    invalid = (z < model.min_range_m) | (z > model.max_range_m)
    # Surface normals from the true depth: grazing surfaces return nothing.
    # With g = ∇z scaled to metres per metre, cos(incidence) = 1/sqrt(1 + |g|²) < cos(θ_max).
    gx = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=1) * np.float32(0.5 * K[0, 0]) / np.maximum(z, 1e-6)
    gy = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=1) * np.float32(0.5 * K[1, 1]) / np.maximum(z, 1e-6)
    limit = 1.0 / np.cos(np.radians(model.grazing_deg)) ** 2 - 1.0
    invalid |= gx * gx + gy * gy > limit
    # Depth edges: the band next to a jump is occluded for one of the two imagers.
    jump = np.zeros((h, w), dtype=np.uint8)
    jump[:, 1:] |= np.abs(np.diff(z, axis=1)) > model.edge_jump_m
    jump[1:, :] |= np.abs(np.diff(z, axis=0)) > model.edge_jump_m
    invalid |= cv2.dilate(jump, np.ones((2, 2), np.uint8)).astype(bool)
    # Specular metal: correlated holes (coarse random field, upsampled).
    if model.specular_dropout > 0 and metal.any():
        coarse = rng.random((h // 6 + 1, w // 6 + 1), dtype=np.float32)
        field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_NEAREST)
        invalid |= metal & (field < model.specular_dropout)
    out[invalid] = np.nan
    return out


def noisy_rgb(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma <= 0:
        return rgb
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(rgb.astype(np.float32) + noise, 0, 255).astype(np.uint8)


class EncodedFrame:
    """What the camera put on the wire for one frame: JPEG colour and z16 depth (PNG).

    A real D435 streams 16-bit depth in `depth_unit_m` steps and the colour image
    compressed; the frame the controller gets is decoded from exactly these bytes,
    so a recording of them replays bit for bit. The depth PNG is lossless: the
    controller's depth is the z16 steps themselves, and the PNG is made only when a
    recorder asks for it."""

    __slots__ = ("rgb_format", "rgb_bytes", "z16", "depth_unit_m", "_depth_png")

    def __init__(self, rgb_format: str, rgb_bytes: bytes, z16: np.ndarray, depth_unit_m: float) -> None:
        self.rgb_format = rgb_format
        self.rgb_bytes = rgb_bytes
        self.z16 = z16
        self.depth_unit_m = depth_unit_m
        self._depth_png: bytes | None = None

    @property
    def depth_png(self) -> bytes:
        if self._depth_png is None:
            self._depth_png = encode_z16_png(self.z16)
        return self._depth_png


def encode_rgb(rgb: np.ndarray, jpeg_quality: int | None) -> tuple[str, bytes]:
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if jpeg_quality is None:
        ok, buf = cv2.imencode(".png", bgr)
        return "png", buf.tobytes()
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    return "jpeg", buf.tobytes()


def decode_rgb(data: bytes) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("cannot decode the colour image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
