"""The arm's kinematic and collision model, from its URDF, with Pinocchio.

Joints that are not planned (the Panda's fingers) are locked at fixed values
in a reduced model, so configurations are vectors over the planned joints
only. Besides Pinocchio's FK and Jacobians, `placements` evaluates the pose of
every collision body for a whole batch of configurations at once in numpy: a
planner checks clearance at hundreds of configurations per plan, and one
vectorised pass over the chain costs about what a dozen Python-level
Pinocchio calls do.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

# The Panda's "ready" configuration (franka_ros): elbow up, tool pointing down.
PANDA_READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_FINGERS_OPEN = {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}


def default_urdf() -> Path:
    """The Franka Panda shipped with pybullet_data."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


# Joint models the batch FK understands: the motion axis, and whether it turns or slides.
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_axis(joint: pin.JointModel) -> tuple[np.ndarray, bool]:
    name = joint.shortname()
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return np.array(_AXES[name[-1]]), True
    if name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return np.array(_AXES[name[-1]]), False
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(joint.extract().axis, dtype=float), True
    if name == "JointModelPrismaticUnaligned":
        return np.asarray(joint.extract().axis, dtype=float), False
    raise ValueError(f"joint model {name} cannot be planned (revolute or prismatic joints only)")


@dataclass(frozen=True)
class CollisionBody:
    """One collision geometry of the arm: its convex hull, where it sits, a bounding sphere."""

    name: str
    link: str
    joint: int  # index of the supporting joint in the reduced model (0: fixed to the base)
    placement: np.ndarray  # 4x4 pose in the supporting joint's frame
    shape: coal.ConvexBase  # for exact distances (GJK)
    vertices: np.ndarray  # (V, 3) in the body frame: exact distance to a plane
    sphere_center: np.ndarray  # (3,) in the body frame
    sphere_radius: float


def _rotation_batch(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) about a unit axis by angles (N,) (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _se3(M: pin.SE3) -> np.ndarray:
    return np.asarray(M.homogeneous, dtype=float).copy()


def _load_urdf(path: Path) -> pin.Model:
    if not path.is_file():
        raise ValueError(f"arm URDF {str(path)!r} does not exist")
    try:
        return pin.buildModelFromUrdf(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ValueError(f"cannot load the arm URDF {str(path)!r}: {exc}") from None


def _check_description(
    full: pin.Model,
    path: Path,
    joint_names: Sequence[str],
    locked_joints: Mapping[str, float],
    frames: Sequence[str],
) -> None:
    """Every joint and frame the planner is told about exists in the robot description."""
    movable = [full.names[i] for i in range(1, full.njoints) if full.joints[i].nq > 0]
    unknown = [n for n in joint_names if n not in movable]
    if unknown:
        raise ValueError(f"unknown joint(s) {unknown} in {path.name}; joints: {movable}")
    bad_lock = [n for n in locked_joints if n not in movable]
    if bad_lock:
        raise ValueError(f"cannot lock unknown joint(s) {bad_lock}; joints: {movable}")
    for frame in frames:
        if not full.existFrame(frame):
            names = sorted({f.name for f in full.frames})
            raise ValueError(f"unknown frame {frame!r} in {path.name}; frames: {names}")


def _collision_body(model: pin.Model, g: pin.GeometryObject) -> CollisionBody:
    """A collision body with its convex hull and bounding sphere."""
    shape = g.geometry
    if isinstance(shape, coal.BVHModelBase):
        verts = np.array(shape.vertices(), dtype=float)
        shape.buildConvexRepresentation(False)
        convex = shape.convex
    elif isinstance(shape, coal.ConvexBase):
        verts, convex = np.array(shape.points(), dtype=float), shape
    else:  # a primitive in the URDF: use its own bounding box corners as the hull
        shape.computeLocalAABB()
        lo, hi = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
        verts = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        convex = shape
    center = 0.5 * (verts.min(axis=0) + verts.max(axis=0))
    radius = float(np.linalg.norm(verts - center, axis=1).max())
    link = model.frames[g.parentFrame].name
    return CollisionBody(g.name, link, int(g.parentJoint), _se3(g.placement), convex, verts, center, radius)


class ArmModel:
    """FK, Jacobians, joint limits and collision bodies of an arm (reduced Pinocchio model)."""

    def __init__(
        self,
        urdf: str | os.PathLike[str] | None = None,
        *,
        joint_names: Sequence[str] = PANDA_JOINTS,
        tool_frame: str = "panda_grasptarget",
        flange_frame: str = "panda_link8",
        locked_joints: Mapping[str, float] = PANDA_FINGERS_OPEN,
        package_dirs: Sequence[str | os.PathLike[str]] = (),
    ) -> None:
        path = Path(urdf) if urdf is not None else default_urdf()
        self.urdf = path
        full = _load_urdf(path)
        _check_description(full, path, joint_names, locked_joints, (tool_frame, flange_frame))
        model, geom = self._reduce(full, path, joint_names, locked_joints, package_dirs)
        self.model = model
        self.data = model.createData()
        self.geom_model = geom
        self.joint_names = tuple(joint_names)
        self.dof = model.nq
        self.tool_frame, self.flange_frame = tool_frame, flange_frame
        self.tool_id = model.getFrameId(tool_frame)
        self.flange_id = model.getFrameId(flange_frame)
        self.lower = np.array(model.lowerPositionLimit, dtype=float)
        self.upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        self._describe_chain()
        self.bodies: tuple[CollisionBody, ...] = tuple(_collision_body(model, g) for g in geom.geometryObjects)

    def _reduce(
        self,
        full: pin.Model,
        path: Path,
        joint_names: Sequence[str],
        locked_joints: Mapping[str, float],
        package_dirs: Sequence[str | os.PathLike[str]],
    ) -> tuple[pin.Model, pin.GeometryModel]:
        """The model of the planned joints: every other joint locked (named ones at their value,
        others at 0 in their limits), with its collision geometry."""
        q_ref = pin.neutral(full)
        to_lock = []
        for i in range(1, full.njoints):
            name = full.names[i]
            if name in joint_names or full.joints[i].nq == 0:
                continue
            j = full.joints[i]
            lo, hi = full.lowerPositionLimit[j.idx_q], full.upperPositionLimit[j.idx_q]
            q_ref[j.idx_q] = np.clip(locked_joints.get(name, 0.0), lo, hi)
            to_lock.append(i)
        self.locked_values = {full.names[i]: float(q_ref[full.joints[i].idx_q]) for i in to_lock}
        dirs = [str(path.parent), *(str(d) for d in package_dirs)]
        geom = pin.buildGeomFromUrdf(full, str(path), pin.GeometryType.COLLISION, package_dirs=dirs)
        model, geom = pin.buildReducedModel(full, geom, to_lock, q_ref)
        order = [model.names[i] for i in range(1, model.njoints)]
        if tuple(order) != tuple(joint_names):
            raise ValueError(f"joint_names must follow the chain order {order}, got {list(joint_names)}")
        return model, geom

    def _describe_chain(self) -> None:
        """The chain as plain arrays, for the batch FK."""
        model = self.model
        self._parents = [int(model.parents[i]) for i in range(model.njoints)]
        self._joint_M = [_se3(model.jointPlacements[i]) for i in range(model.njoints)]
        # Joint 0 is the universe: it has no axis and no coordinate.
        self._axes: list[tuple[np.ndarray, bool] | None] = [None]
        self._axes += [_joint_axis(model.joints[i]) for i in range(1, model.njoints)]
        self._q_index: list[int | None] = [None] + [model.joints[i].idx_q for i in range(1, model.njoints)]
        tool = model.frames[self.tool_id]
        self._tool_joint, self._tool_M = int(tool.parentJoint), _se3(tool.placement)

    # ------------------------------------------------------------------ single configuration

    def _fk(self, q: np.ndarray) -> None:
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))

    def forward(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """T_base_frame (4x4) at q; the tool frame unless named."""
        fid = self.tool_id if frame is None else self.model.getFrameId(frame)
        self._fk(q)
        return _se3(pin.updateFramePlacement(self.model, self.data, fid))

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """6 x dof frame Jacobian (linear; angular), base-aligned axes at the frame origin."""
        fid = self.tool_id if frame is None else self.model.getFrameId(frame)
        q = np.asarray(q, dtype=float)
        return np.array(pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL_WORLD_ALIGNED))

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def limit_violations(self, q: np.ndarray, tol: float = 1e-9) -> list[str]:
        """Readable names of the joints outside their limits at q."""
        out = []
        for name, v, lo, hi in zip(self.joint_names, q, self.lower, self.upper, strict=True):
            if v < lo - tol or v > hi + tol:
                out.append(f"{name} = {v:.3f} outside [{lo:.3f}, {hi:.3f}]")
        return out

    # ------------------------------------------------------------------ batches

    def joint_placements(self, Q: np.ndarray) -> list[np.ndarray]:
        """Poses (N, 4, 4) of every joint frame of the reduced model for configurations Q (N, dof)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = Q.shape[0]
        out = [np.broadcast_to(np.eye(4), (n, 4, 4))]
        for i in range(1, len(self._parents)):
            joint_axis, q_index = self._axes[i], self._q_index[i]
            assert joint_axis is not None and q_index is not None  # only joint 0, the universe, has neither
            axis, revolute = joint_axis
            qi = Q[:, q_index]
            motion = np.tile(np.eye(4), (n, 1, 1))
            if revolute:
                motion[:, :3, :3] = _rotation_batch(axis, qi)
            else:
                motion[:, :3, 3] = qi[:, None] * axis
            out.append(out[self._parents[i]] @ (self._joint_M[i] @ motion))
        return out

    def tool_poses(self, Q: np.ndarray) -> np.ndarray:
        """T_base_tool (N, 4, 4) for configurations Q (N, dof)."""
        return self.joint_placements(Q)[self._tool_joint] @ self._tool_M

    def body_poses(self, Q: np.ndarray) -> np.ndarray:
        """Poses (N, B, 4, 4) of every collision body for configurations Q (N, dof)."""
        joints = self.joint_placements(Q)
        return np.stack([joints[b.joint] @ b.placement for b in self.bodies], axis=1)
