"""The data that crosses module boundaries: sensor readings, estimates, plans.

Small frozen dataclasses; arrays are numpy. Units are SI (m, s, N, rad),
pressures in kPa. `T_a_b` is the 4x4 pose of frame b in frame a
(`p_a = T_a_b @ p_b`). Images are HxWx3 uint8 RGB; depth is HxW float32 metres
with NaN where invalid. Array fields carry pydantic (de)serialisers so these
types can live in a machine's context and be snapshotted as JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
from pydantic import PlainSerializer, PlainValidator, WithJsonSchema


def _to_float_array(value: Any) -> np.ndarray:
    return np.asarray(value, dtype=np.float64)


def _to_list(value: np.ndarray) -> Any:
    return np.asarray(value).tolist()


# A float64 array that (de)serialises as nested JSON lists.
FloatArray = Annotated[
    np.ndarray,
    PlainValidator(_to_float_array),
    PlainSerializer(_to_list),
    WithJsonSchema({"type": "array"}),
]
# Images are never snapshotted (they travel in transient keys only).
ImageArray = Annotated[np.ndarray, PlainValidator(np.asarray), PlainSerializer(lambda _: None)]

Box = tuple[float, float, float, float]  # x, y, w, h in pixels (top-left origin)


def box_center(box: Box) -> np.ndarray:
    x, y, w, h = box
    return np.array([x + w / 2.0, y + h / 2.0])


# ----------------------------------------------------------------------- sensors


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the conventional name
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Frame:
    """One camera capture: RGB, optional depth, intrinsics and the robot state at capture.

    T_base_cam comes from the arm's kinematics and the (calibrated) camera mount;
    T_base_tool and the gripper opening (x_f) let perception tell the robot's
    own fingers from the scene (a self filter). Both are robot readings a real
    cell stamps on its frames, not knowledge of the scene.
    """

    rgb: ImageArray
    depth: ImageArray | None
    K: FloatArray
    T_base_cam: FloatArray
    stamp: float
    seq: int = 0
    T_base_tool: FloatArray | None = None
    gripper_opening_m: float | None = None

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    def project(self, p_base: np.ndarray) -> np.ndarray | None:
        """Pixel (u, v) of a base-frame point, or None when it is behind the camera."""
        T_cam_base = np.linalg.inv(self.T_base_cam)
        p = T_cam_base[:3, :3] @ np.asarray(p_base, dtype=float) + T_cam_base[:3, 3]
        if p[2] <= 1e-6:
            return None
        uvw = self.K @ p
        return uvw[:2] / uvw[2]


@dataclass(frozen=True)
class ProprioBatch:
    """Proprioceptive samples of the soft gripper since the last read (1 kHz nominal).

    p1_kpa/p2_kpa: active and passive bellows pressures; x_f_m: finger position
    (0 = fully closed). NaN marks a sample the sensor failed to give.
    """

    stamp: FloatArray
    p1_kpa: FloatArray
    p2_kpa: FloatArray
    x_f_m: FloatArray

    def __len__(self) -> int:
        return int(self.stamp.shape[0])

    @staticmethod
    def empty() -> ProprioBatch:
        z = np.zeros(0)
        return ProprioBatch(z, z, z, z)


@dataclass(frozen=True)
class JointState:
    names: tuple[str, ...]
    q: FloatArray
    dq: FloatArray
    stamp: float
    fault: str | None = None  # set by the arm driver when it refuses to move


# ----------------------------------------------------------------------- perception


@dataclass(frozen=True)
class Detection:
    """One object found in an image by a detector."""

    label: str
    score: float
    box: Box
    class_id: int = -1

    @property
    def center(self) -> np.ndarray:
        return box_center(self.box)


@dataclass(frozen=True)
class Candidate:
    """A graspable object: detection plus its recovered 3D grasp pose (seed 001 §3.2)."""

    id: int
    detection: Detection
    position_base: FloatArray  # grasp point p_i^g on the object (base frame, m)
    psi_rad: float  # in-plane angle of the object's major axis about the vertical
    # The tool pose that grasps it, G_i = (p, R); p may sit above the grasp point
    # when the fingertips would otherwise strike the table.
    T_base_grasp: FloatArray
    category: str
    upright: bool = False
    size_m: tuple[float, float] = (0.0, 0.0)  # estimated length, diameter

    @property
    def score(self) -> float:
        return self.detection.score

    def axis_point(self, offset_m: float) -> FloatArray:
        """The point `offset_m` from the grasp point along the object's axis (seed 001 §3.2.2: the
        second point of a two-point grasp of a lying bolt); an upright one's axis is vertical."""
        if self.upright:
            return self.position_base + np.array([0.0, 0.0, offset_m])
        return self.position_base + offset_m * np.array([np.cos(self.psi_rad), np.sin(self.psi_rad), 0.0])


@dataclass(frozen=True)
class TrackResult:
    """A tracker's answer for one frame. `box` is None when it has no estimate."""

    box: Box | None
    psr: float
    occluded: bool = False
    lost: bool = False


@dataclass(frozen=True)
class ContactReading:
    """What the contact estimator concluded from one batch of samples.

    `f_g_n` is the estimated fingertip force at the last valid sample,
    `f_g_max_n` the largest in the batch. `contact` (eq. 11) holds when any
    valid sample exceeds σ, `contact_lost` (eq. 12) when ΔF_g(kT) < −Δ anywhere
    in the batch. `valid` is False when the batch held no usable sample; then
    no decision may be taken from it. `gap` counts the bad samples skipped.
    """

    stamp: float
    f_g_n: float
    f_g_max_n: float
    contact: bool
    contact_lost: bool
    delta_min_n: float
    x_f_m: float
    valid: bool
    gap: int = 0

    def fingers_closed(self, closed_x_f_m: float) -> bool:
        """The fingers have met (x_f at or below the gripper's closed position): nothing is between
        them. Fingers that meet press on each other, which reads as force too, so this is decided
        before contact is."""
        return self.x_f_m <= closed_x_f_m


# ----------------------------------------------------------------------- motion


@dataclass(frozen=True)
class Trajectory:
    """A sampled joint trajectory: positions, velocities, accelerations at times `t`."""

    joint_names: tuple[str, ...]
    t: FloatArray  # (N,), starts at 0
    q: FloatArray  # (N, dof)
    qd: FloatArray
    qdd: FloatArray
    label: str = ""

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time t (clamped to the ends), linearly interpolated."""
        if t <= 0.0:
            return self.q[0].copy(), self.qd[0].copy()
        if t >= self.t[-1]:
            return self.q[-1].copy(), np.zeros_like(self.q[-1])
        i = int(np.searchsorted(self.t, t, side="right")) - 1
        a = (t - self.t[i]) / (self.t[i + 1] - self.t[i])
        return (1 - a) * self.q[i] + a * self.q[i + 1], (1 - a) * self.qd[i] + a * self.qd[i + 1]


SEGMENTS = ("cam_to_pregrasp", "pregrasp_to_grasp", "grasp_to_lift", "lift_to_bin", "bin_to_release")
KEY_POSES = ("cam", "pre", "grasp", "lift", "bin", "release")


@dataclass(frozen=True)
class PickPlacePlan:
    """The five-segment pick-and-place motion of seed 001 §3.2.3 for one candidate."""

    candidate_id: int
    bin_name: str
    segments: tuple[Trajectory, ...]  # in SEGMENTS order
    key_positions: FloatArray  # (6, 3) Cartesian positions of KEY_POSES (m)

    def segment(self, name: str) -> Trajectory:
        return self.segments[SEGMENTS.index(name)]

    @property
    def duration(self) -> float:
        """T_i: the sum of the five segment durations."""
        return float(sum(s.duration for s in self.segments))

    @property
    def path_length(self) -> float:
        """D_i: the summed straight-line distances between consecutive key poses."""
        return float(np.linalg.norm(np.diff(self.key_positions, axis=0), axis=1).sum())


# ----------------------------------------------------------------------- mission records


@dataclass(frozen=True)
class FailureRecord:
    t: float
    phase: int  # 1: approach, 2: grasp, 3: pick-up/transport
    kind: str
    reason: str
    candidate_id: int = -1


@dataclass(frozen=True)
class PlacedRecord:
    t: float
    candidate_id: int
    category: str
    bin_name: str
    cycle_time_s: float
    attempts: int = 1


@dataclass(frozen=True)
class BinSpec:
    """A sorting bin: a box open at the top standing on the table."""

    name: str
    position_base: FloatArray  # centre of the bin's floor, on the table (m)
    categories: tuple[str, ...] = field(default=())
    size_m: tuple[float, float, float] = (0.16, 0.16, 0.07)  # outer x, y, wall height
    wall_m: float = 0.004
