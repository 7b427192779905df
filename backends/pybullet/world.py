"""The simulated cell in pybullet: a Panda arm with the soft gripper, a table, bins, bolts and parts.

Headless (DIRECT) by default. Physics runs at `physics_hz` (1 kHz): each
step follows the arm's trajectory with position/velocity control, advances
the gripper's valve and bellows, applies the finger forces, steps the engine
and records one proprioceptive sample. The camera renders only when asked
for a frame and a new one is due at its rate. Failures are applied as
physics (pushes, impulses, friction), timed by what the world itself sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet_data

from pickfsm.backends.failures import (
    ArmFault,
    Displace,
    Disturbance,
    Drop,
    Handler,
    PopOut,
    ScriptedWorld,
    SqueezeOut,
)
from pickfsm.config import CellConfig
from pickfsm.types import BinSpec, Trajectory

from .bolts import CATEGORIES, BoltCategory, grasp_point_local, resting_height, visual_mesh
from .camera import RenderedView, render
from .gripper import BellowsActuator, RigidFingers, mismatched
from .quiet import pb
from .scenario import TABLE_X_M, TABLE_Y_M, PartSpec, PybulletBackendParams, PybulletScenario
from .table_render import TableRenderer, probe_table

DEFAULT_URDF = str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf")
DEFAULT_FLANGE = "panda_link8"
DEFAULT_TOOL = "panda_grasptarget"
METAL_RGBA = (0.63, 0.64, 0.67, 1.0)
TABLE_RGBA = (0.36, 0.37, 0.40, 1.0)
BIN_COLOURS = [
    (0.85, 0.35, 0.25, 1),
    (0.25, 0.55, 0.85, 1),
    (0.3, 0.7, 0.35, 1),
    (0.85, 0.7, 0.2, 1),
    (0.6, 0.35, 0.75, 1),
    (0.45, 0.45, 0.45, 1),
]


def pose_matrix(pos: Any, quat: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


@dataclass
class SimObject:
    body: int
    category: str
    kind: str  # bolt | cuboid | cylinder | soft
    bolt: BoltCategory | None
    upright: bool
    size_m: tuple[float, float, float]


def camera_view_problem(T_base_cam: np.ndarray, max_range_m: float) -> str | None:
    """Why the camera at the survey pose cannot see the work area on the table (None: it can)."""
    axis, origin = T_base_cam[:3, 2], T_base_cam[:3, 3]
    if axis[2] > -0.2:  # less than ~12° below the horizon: it never sees the work area
        return (
            f"camera: at the survey pose (robot.camera_q) the camera looks along {np.round(axis, 2).tolist()} "
            "and does not see the table; check camera.T_flange_cam and robot.camera_q"
        )
    reach = -origin[2] / axis[2]
    hit = origin + reach * axis
    if reach > max_range_m or np.hypot(hit[0], hit[1]) > 1.2:
        return (
            f"camera: at the survey pose it looks at the table at {np.round(hit[:2], 2).tolist()}, "
            f"{reach:.2f} m away, outside the work area; check camera.T_flange_cam and robot.camera_q"
        )
    return None


class PybulletWorld(ScriptedWorld):
    def __init__(
        self,
        params: PybulletBackendParams,
        scenario: PybulletScenario,
        cell: CellConfig,
        bins: tuple[BinSpec, ...],
        rng: np.random.Generator,
        cell_dir: Path,
    ) -> None:
        super().__init__(scenario.failures)
        self.params = params
        self.rng = rng
        self.bins = bins
        self._handlers: dict[type, Handler] = {
            Displace: self._on_displace,
            PopOut: self._on_pop_out,
            Drop: self._on_drop,
            Disturbance: self._on_disturbance,
            ArmFault: self._on_arm_fault,
        }
        self.h = 1.0 / params.physics_hz
        self.t = 0.0
        self.cid = pb.connect(pb.GUI if params.gui else pb.DIRECT)
        self._fk = pb.connect(pb.DIRECT)  # a kinematic copy of the arm, for FK of planned motions
        try:
            self._build(cell, cell_dir, scenario)
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ construction

    def _build(self, cell: CellConfig, cell_dir: Path, scenario: PybulletScenario) -> None:
        self._setup_engine()
        self._add_table()
        q0 = self._load_robot(cell, cell_dir)
        self.q_hold = q0.copy()
        self.traj: Trajectory | None = None
        self.traj_t0 = 0.0
        self._arm_dirty = True
        # Camera mount (the true one; the frames report the nominal, they are equal here).
        self.T_flange_cam = np.array(cell.camera.T_flange_cam, dtype=float)
        cam = cell.camera
        self.K = cam.K
        self.size = (cam.width, cam.height)
        self.table_renderer = (
            TableRenderer(self.cid, self.K, self.size, self._renderer, self.plain_table) if self.plain_table else None
        )
        self._check_camera_view()
        self._build_gripper(cell, scenario)
        self._build_bins()
        self._add_objects(scenario)
        self.held: SimObject | None = None
        self._pushes: list[tuple[float, float, int, np.ndarray]] = []  # (t0, t1, body, force)
        self._constraints: list[tuple[float, float, int, np.ndarray, np.ndarray]] = []
        self._slippery: list[tuple[int, int, float]] = []
        self._contact_t = -1.0
        self.settle(self.params.settle_s)
        self.t = 0.0
        self.last_view: RenderedView | None = None
        self.last_view_pose: np.ndarray | None = None

    def _setup_engine(self) -> None:
        c = self.cid
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(self.h, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=self.params.solver_iterations, physicsClientId=c)
        self._renderer = pb.ER_TINY_RENDERER
        if self.params.renderer == "egl":
            import importlib.abc
            import pkgutil

            # The plugin is an extension module: its loader (an ExtensionFileLoader) knows its file.
            egl = pkgutil.get_loader("eglRenderer")
            if (
                not isinstance(egl, importlib.abc.ExecutionLoader)
                or pb.loadPlugin(egl.get_filename("eglRenderer"), "_eglRendererPlugin", physicsClientId=c) < 0
            ):
                raise ValueError("backend.renderer: the EGL renderer plugin could not be loaded; use 'tiny'")
            self._renderer = pb.ER_BULLET_HARDWARE_OPENGL

    def _add_table(self) -> None:
        """Its top at z = 0."""
        c = self.cid
        table = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.6, 0.75, 0.02], physicsClientId=c)
        table_vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[0.6, 0.75, 0.02], rgbaColor=TABLE_RGBA, physicsClientId=c
        )
        self.table = pb.createMultiBody(0, table, table_vis, [0.35, 0.0, -0.02], physicsClientId=c)
        pb.changeDynamics(self.table, -1, lateralFriction=0.6, physicsClientId=c)
        # Drawn by arithmetic where the renderer's own light shows it plain (nothing else exists yet).
        p = self.params
        plain = self._renderer == pb.ER_TINY_RENDERER and not (p.gui or p.shadows)
        self.plain_table = (
            probe_table(c, self.table, TABLE_RGBA, 0.0, TABLE_X_M, TABLE_Y_M, self._renderer) if plain else None
        )

    def _load_robot(self, cell: CellConfig, cell_dir: Path) -> np.ndarray:
        """The arm and its gripper (and their kinematic copy), at the survey pose; returns that pose."""
        c = self.cid
        urdf = cell.robot.urdf
        path = DEFAULT_URDF if urdf is None else str(Path(urdf) if Path(urdf).is_absolute() else cell_dir / urdf)
        if not Path(path).is_file():
            raise ValueError(f"cell.robot.urdf: no such URDF file: {path}")
        self.urdf = path
        try:
            self.robot = pb.loadURDF(path, useFixedBase=True, physicsClientId=c)
            self._fk_robot = pb.loadURDF(path, useFixedBase=True, physicsClientId=self._fk)
        except pb.error as exc:
            raise ValueError(f"cell.robot.urdf: pybullet cannot load {path}: {exc}") from None
        self._index_joints(cell)
        q0 = np.array(cell.robot.camera_q) if cell.robot.camera_q else None
        if q0 is None or len(q0) != len(self.arm_joints):
            raise ValueError(
                f"cell.robot.camera_q: give the survey pose as {len(self.arm_joints)} joint values "
                f"({', '.join(self.joint_names)})"
            )
        for j, v in zip(self.arm_joints, q0, strict=False):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=c)
        self._rig_fingers(cell)
        return q0

    def _rig_fingers(self, cell: CellConfig) -> None:
        c = self.cid
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, cell.gripper.x_open_m, physicsClientId=c)
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, force=0, physicsClientId=c)
            pb.changeDynamics(
                self.robot, j, lateralFriction=self.params.finger_friction, spinningFriction=0.01, physicsClientId=c
            )
        # Opening axis of each finger joint, in its link frame (the oracle projects contact forces on it).
        self._finger_axes = [
            np.array(pb.getJointInfo(self.robot, j, physicsClientId=c)[13], dtype=float) for j in self.finger_joints
        ]
        # The gripper's linkage drives both fingers together (one coordinate θ).
        j1, j2 = self.finger_joints
        self.finger_gear = pb.createConstraint(
            self.robot, j1, self.robot, j2, pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=c
        )
        pb.changeConstraint(self.finger_gear, gearRatio=-1, erp=0.1, maxForce=50, physicsClientId=c)

    def _build_gripper(self, cell: CellConfig, scenario: PybulletScenario) -> None:
        """The bellows actuator with the gripper's true (mismatched) parameters, and its sample buffers."""
        p = self.params
        signs = tuple(float(s) for s in self.rng.choice([-1.0, 1.0], size=3))
        self.gripper_model = mismatched(cell.gripper, scenario.gripper_mismatch, signs)  # type: ignore[arg-type]
        self.actuator: BellowsActuator | RigidFingers
        self._finger_command: tuple[float, float] | None = None  # the rigid fingers' last (target, limit)
        if p.gripper == "rigid":
            self.actuator = RigidFingers(p.rigid_speed_m_s, p.rigid_open_force_n, self.gripper_model.x_open_m)
        else:
            self.actuator = BellowsActuator(
                self.gripper_model,
                fill_rate_kpa_s=p.pressure_rate_kpa_s,
                exhaust_rate_kpa_s=p.exhaust_rate_kpa_s,
                time_constant_s=p.pneumatic_time_constant_s,
                bellows_length_m=p.bellows_length_m,
            )
        self._samples: list[tuple[float, float, float, float]] = []
        self._truth: list[tuple[float, float]] = []  # (t, true fingertip force) while the gripper acts
        self._truth_open_until = -1.0

    def _add_objects(self, scenario: PybulletScenario) -> None:
        self.objects: list[SimObject] = []
        for b in scenario.bolts:
            self._add_bolt(CATEGORIES[b.category], b.position_m, b.yaw_rad, b.upright)
        if scenario.random_bolts is not None:
            self._add_random_bolts(scenario.random_bolts)
        for part in scenario.parts:
            self.objects.append(self._add_part(part))
        # Clutter is in the physics but not among the objects to sort (nor the oracle's).
        self.clutter = [self._add_part(part) for part in scenario.clutter]

    def _check_camera_view(self) -> None:
        problem = camera_view_problem(self.camera_pose(), self.params.depth_noise.max_range_m)
        if problem:
            raise ValueError(problem)

    def _index_joints(self, cell: CellConfig) -> None:
        c = self.cid
        names, arm, fingers, links = [], [], [], {}
        for j in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=c)
            name, jtype, link = info[1].decode(), info[2], info[12].decode()
            links[link] = j
            if jtype == pb.JOINT_PRISMATIC and "finger" in name:
                fingers.append(j)
            elif jtype in (pb.JOINT_REVOLUTE, pb.JOINT_PRISMATIC):
                arm.append(j)
                names.append(name)
        if len(fingers) != 2:
            raise ValueError(f"cell.robot.urdf: expected two prismatic finger joints, found {len(fingers)}")
        flange = DEFAULT_FLANGE
        tool = cell.robot.tool_frame or DEFAULT_TOOL
        for what, link in (("flange", flange), ("tool_frame", tool)):
            if link not in links:
                raise ValueError(f"cell.robot.{what}: no link {link!r} in the URDF (links: {', '.join(links)})")
        self.arm_joints, self.joint_names, self.finger_joints = arm, tuple(names), fingers
        self.flange_link, self.tool_link = links[flange], links[tool]
        self.max_forces = [pb.getJointInfo(self.robot, j, physicsClientId=c)[10] or 87.0 for j in arm]

    def _build_bins(self) -> None:
        c = self.cid
        self.bin_bodies = []
        for i, b in enumerate(self.bins):
            sx, sy, sz = b.size_m
            t = b.wall_m
            colour = BIN_COLOURS[i % len(BIN_COLOURS)]
            # A floor and four walls, inside the outer size.
            wx, wy = sx / 2 - t / 2, sy / 2 - t / 2
            parts = [
                ((0, 0, t / 2), (sx / 2, sy / 2, t / 2)),
                ((wx, 0, sz / 2), (t / 2, sy / 2, sz / 2)),
                ((-wx, 0, sz / 2), (t / 2, sy / 2, sz / 2)),
                ((0, wy, sz / 2), (sx / 2, t / 2, sz / 2)),
                ((0, -wy, sz / 2), (sx / 2, t / 2, sz / 2)),
            ]
            col = pb.createCollisionShapeArray(
                [pb.GEOM_BOX] * 5,
                halfExtents=[e for _, e in parts],
                collisionFramePositions=[o for o, _ in parts],
                physicsClientId=c,
            )
            vis = pb.createVisualShapeArray(
                [pb.GEOM_BOX] * 5,
                halfExtents=[e for _, e in parts],
                visualFramePositions=[o for o, _ in parts],
                rgbaColors=[colour] * 5,
                physicsClientId=c,
            )
            pos = [float(b.position_base[0]), float(b.position_base[1]), float(b.position_base[2])]
            self.bin_bodies.append(pb.createMultiBody(0, col, vis, pos, physicsClientId=c))

    def _add_bolt(self, cat: BoltCategory, xy: tuple[float, float], yaw: float, upright: bool) -> SimObject:
        c = self.cid
        verts, idx = visual_mesh(cat)
        vis = pb.createVisualShape(
            pb.GEOM_MESH,
            vertices=verts.tolist(),
            indices=idx,
            rgbaColor=METAL_RGBA,
            specularColor=[0.9, 0.9, 0.9],
            physicsClientId=c,
        )
        hexagon = [
            [cat.head_ac_m / 2 * math.cos(a), cat.head_ac_m / 2 * math.sin(a), z]
            for a in np.pi / 6 + np.arange(6) * np.pi / 3
            for z in (-cat.head_height_m, 0.0)
        ]
        head = pb.createCollisionShape(pb.GEOM_MESH, vertices=hexagon, physicsClientId=c)
        shank = pb.createCollisionShape(
            pb.GEOM_CYLINDER, radius=cat.diameter_m / 2, height=cat.length_m, physicsClientId=c
        )
        head_mass = cat.mass_kg * 0.35
        if upright:
            orn = pb.getQuaternionFromEuler([0, 0, yaw])
        else:
            orn = pb.getQuaternionFromEuler([0, math.pi / 2, yaw])
        # Horizontal: rotate so the axis lies along yaw (Rz(yaw)·Ry(π/2)).
        if not upright:
            orn = pb.multiplyTransforms(
                [0, 0, 0],
                pb.getQuaternionFromEuler([0, 0, yaw]),
                [0, 0, 0],
                pb.getQuaternionFromEuler([0, math.pi / 2, 0]),
            )[1]
        z = resting_height(cat, upright) + 0.002
        body = pb.createMultiBody(
            baseMass=head_mass,
            baseCollisionShapeIndex=head,
            baseVisualShapeIndex=vis,
            basePosition=[xy[0], xy[1], z],
            baseOrientation=orn,
            baseInertialFramePosition=[0, 0, -cat.head_height_m / 2],
            linkMasses=[cat.mass_kg - head_mass],
            linkCollisionShapeIndices=[shank],
            linkVisualShapeIndices=[-1],
            linkPositions=[[0, 0, cat.length_m / 2]],
            linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_FIXED],
            linkJointAxis=[[0, 0, 1]],
            physicsClientId=c,
        )
        for link in (-1, 0):
            pb.changeDynamics(
                body, link, lateralFriction=0.7, rollingFriction=0.0005, spinningFriction=0.001, physicsClientId=c
            )
        obj = SimObject(body, cat.name, "bolt", cat, upright, (cat.total_length_m, cat.diameter_m, cat.diameter_m))
        self.objects.append(obj)
        return obj

    def _add_random_bolts(self, spec: Any) -> None:
        (x0, x1), (y0, y1) = spec.region_m
        placed: list[np.ndarray] = []
        for _ in range(spec.count):
            for _attempt in range(2000):
                xy = np.array([self.rng.uniform(x0, x1), self.rng.uniform(y0, y1)])
                if all(np.linalg.norm(xy - o) >= spec.min_spacing_m for o in placed):
                    break
            else:
                raise ValueError(
                    f"scenario.random_bolts: cannot place {spec.count} bolts {spec.min_spacing_m} m apart "
                    f"in region {spec.region_m}"
                )
            placed.append(xy)
            cat = CATEGORIES[spec.categories[int(self.rng.integers(len(spec.categories)))]]
            upright = {"upright": True, "horizontal": False}.get(spec.placement, bool(self.rng.random() < 0.5))
            self._add_bolt(cat, (float(xy[0]), float(xy[1])), float(self.rng.uniform(-np.pi, np.pi)), upright)

    def _add_part(self, part: PartSpec) -> SimObject:
        c = self.cid
        sx, sy, sz = part.size_m
        colour = {"cuboid": (0.75, 0.45, 0.2, 1), "cylinder": (0.2, 0.5, 0.7, 1), "soft": (0.9, 0.8, 0.3, 1)}[
            part.shape
        ]
        if part.shape == "cylinder":
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=sx / 2, height=sz, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=sx / 2, length=sz, rgbaColor=colour, physicsClientId=c)
        else:
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=c)
            vis = pb.createVisualShape(
                pb.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], rgbaColor=colour, physicsClientId=c
            )
        body = pb.createMultiBody(
            part.mass_kg,
            col,
            vis,
            [part.position_m[0], part.position_m[1], sz / 2 + 0.001],
            pb.getQuaternionFromEuler([0, 0, part.yaw_rad]),
            physicsClientId=c,
        )
        dyn: dict[str, Any] = {"lateralFriction": part.friction}
        if part.shape == "soft":
            dyn.update(contactStiffness=part.stiffness_n_per_m, contactDamping=part.damping_n_s_per_m)
        pb.changeDynamics(body, -1, physicsClientId=c, **dyn)
        return SimObject(body, part.category, part.shape, None, False, part.size_m)

    def settle(self, seconds: float) -> None:
        for _ in range(int(seconds / self.h)):
            self._physics_step(record=False)

    # ------------------------------------------------------------------ queries

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]:
        states = pb.getJointStates(self.robot, self.arm_joints, physicsClientId=self.cid)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def link_pose(self, link: int) -> np.ndarray:
        ls = pb.getLinkState(self.robot, link, computeForwardKinematics=True, physicsClientId=self.cid)
        return pose_matrix(ls[4], ls[5])

    def tool_pose(self) -> np.ndarray:
        return self.link_pose(self.tool_link)

    def camera_pose(self) -> np.ndarray:
        return self.link_pose(self.flange_link) @ self.T_flange_cam

    def tool_pose_at(self, q: np.ndarray) -> np.ndarray:
        """FK of a configuration (on the kinematic copy, not the simulated arm)."""
        for j, v in zip(self.arm_joints, q, strict=False):
            pb.resetJointState(self._fk_robot, j, float(v), physicsClientId=self._fk)
        ls = pb.getLinkState(self._fk_robot, self.tool_link, computeForwardKinematics=True, physicsClientId=self._fk)
        return pose_matrix(ls[4], ls[5])

    def object_pose(self, obj: SimObject) -> np.ndarray:
        """T_base_object of the object's own frame (pybullet reports its centre of mass)."""
        pos, orn = pb.getBasePositionAndOrientation(obj.body, physicsClientId=self.cid)
        info = pb.getDynamicsInfo(obj.body, -1, physicsClientId=self.cid)
        return pose_matrix(pos, orn) @ np.linalg.inv(pose_matrix(info[3], info[4]))

    def grasp_point(self, obj: SimObject) -> np.ndarray:
        T = self.object_pose(obj)
        if obj.bolt is not None:
            return (T @ np.append(grasp_point_local(obj.bolt), 1.0))[:3]
        return T[:3, 3]

    def finger_state(self) -> tuple[float, float]:
        states = pb.getJointStates(self.robot, self.finger_joints, physicsClientId=self.cid)
        return (states[0][0] + states[1][0]) / 2.0, (states[0][1] + states[1][1]) / 2.0

    def finger_contact_force(self, obj: SimObject | None = None) -> float:
        """The truth: mean over the two fingers of the contact force objects push them open with.

        Each contact's whole force on the finger (normal plus both friction
        components) is projected on the finger's opening axis: that is the
        generalised force on the finger coordinate, what eq. 9 estimates and a
        load cell along the closing axis would read. The normal force alone is
        not it: a part that tilts in the grip leans on the pads' edges, and
        friction there carries some of the grip.
        """
        forces = []
        for j, axis_local in zip(self.finger_joints, self._finger_axes, strict=False):
            orn = pb.getLinkState(self.robot, j, physicsClientId=self.cid)[5]
            axis = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3) @ axis_local
            total = np.zeros(3)
            for pt in pb.getContactPoints(bodyA=self.robot, linkIndexA=j, physicsClientId=self.cid):
                if pt[2] == self.table or (obj is not None and pt[2] != obj.body):
                    continue
                # Force on the finger (body A): contactNormalOnB points from B to A.
                total += pt[9] * np.asarray(pt[7]) + pt[10] * np.asarray(pt[11]) + pt[12] * np.asarray(pt[13])
            forces.append(float(total @ axis))
        return float(np.mean(forces))

    def pinched(self) -> SimObject | None:
        """The object both fingers touch, if any."""
        touched = []
        for j in self.finger_joints:
            pts = pb.getContactPoints(bodyA=self.robot, linkIndexA=j, physicsClientId=self.cid)
            touched.append({pt[2] for pt in pts})
        common = touched[0] & touched[1]
        for obj in self.objects:
            if obj.body in common:
                return obj
        return None

    def nearest_object(self, xy: np.ndarray, radius: float) -> SimObject | None:
        best, best_d = None, radius
        for obj in self.objects:
            if self.bin_of(obj) is not None:
                continue
            d = float(np.linalg.norm(self.grasp_point(obj)[:2] - xy))
            if d < best_d:
                best, best_d = obj, d
        return best

    def bin_of(self, obj: SimObject) -> BinSpec | None:
        p = self.object_pose(obj)[:3, 3]
        for b in self.bins:
            sx, sy, sz = b.size_m
            d = p - b.position_base
            if abs(d[0]) <= sx / 2 and abs(d[1]) <= sy / 2 and -0.01 <= d[2] <= sz + 0.02:
                return b
        return None

    # ------------------------------------------------------------------ commands

    def execute(self, traj: Trajectory) -> None:
        if self.arm_fault is not None:
            return
        self.traj, self.traj_t0 = traj, self.t
        self._arm_dirty = True
        if self.held is not None:
            self.watch.transport(self.t, self.held.category)
            return
        target = None
        if not self.actuator.closing:
            end = self.tool_pose_at(traj.q[-1])[:3, 3]
            start = self.tool_pose()[:3, 3]
            target = self.nearest_object(end[:2], 0.03) if end[2] <= start[2] + 1e-4 else None
        self.watch.approach(target, self.t, target.category if target is not None else None)

    def stop(self) -> None:
        q, _ = self.arm_state()
        self.traj = None
        self.q_hold = q
        self._arm_dirty = True

    def is_moving(self) -> bool:
        return self.traj is not None

    def close_gripper(self, force_n: float) -> None:
        if not self.actuator.closing:
            between = self.nearest_object(self.tool_pose()[:2, 3], 0.04)
            self.watch.grasp(between.category if between is not None else None)
            self._contact_t = -1.0
            while (f := self.script.fire_first(SqueezeOut, "grasp")) is not None:
                self._squeeze_out(f)
        self.actuator.close(force_n)

    def open_gripper(self) -> None:
        self.actuator.open()
        self.watch.released()
        self._restore_friction()
        self._truth_open_until = self.t + 0.5  # the force falling to zero is part of the record

    def _restore_friction(self) -> None:
        """A squeezed-out part is only slippery for the grasp that fails on it."""
        for body, link, friction in self._slippery:
            pb.changeDynamics(body, link, lateralFriction=friction, physicsClientId=self.cid)
        self._slippery.clear()

    def _squeeze_out(self, f: SqueezeOut) -> None:
        """Inaccurate positioning: the closing fingers meet the part off-centre and it is
        squeezed out of the gap, along the pads (the tool's x axis; the fingers close along
        y), so they close on nothing (seed 000 Fig. 10C). The squeeze is a quick slide of
        the part on the table, far enough to clear the pads."""
        obj = self.nearest_object(self.tool_pose()[:2, 3], 0.04)
        if obj is None:
            return
        along = self.tool_pose()[:3, 0]
        distance = max(float(np.linalg.norm(f.offset_m)), obj.size_m[0] / 2 + 0.022)
        self._slide(obj, along * distance, duration=0.15)

    def _make_slippery(self, obj: SimObject) -> None:
        for link in (-1, 0) if obj.bolt is not None else (-1,):
            before = pb.getDynamicsInfo(obj.body, link, physicsClientId=self.cid)[1]
            self._slippery.append((obj.body, link, before))
            pb.changeDynamics(obj.body, link, lateralFriction=0.02, physicsClientId=self.cid)

    # ------------------------------------------------------------------ time

    def advance(self, dt: float) -> None:
        n = max(1, int(round(dt / self.h)))
        self._apply_failures()
        for _ in range(n):
            self._physics_step(record=True)

    def _physics_step(self, record: bool) -> None:
        c = self.cid
        t = self.t + self.h
        if self.traj is not None:
            q, qd = self.traj.sample(t - self.traj_t0)
            if t - self.traj_t0 >= self.traj.duration:
                self.q_hold, self.traj = self.traj.q[-1].copy(), None
                qd = np.zeros_like(qd)
            self._command_arm(q, qd)
        elif self._arm_dirty:
            self._command_arm(self.q_hold, np.zeros(len(self.arm_joints)))
            self._arm_dirty = False
        x_f, v_f = self.finger_state()
        self._drive_fingers(x_f, v_f)
        for t0, t1, body, f in self._pushes:
            if t0 <= t < t1:
                at = pb.getBasePositionAndOrientation(body, physicsClientId=c)[0]
                pb.applyExternalForce(body, -1, f.tolist(), at, pb.WORLD_FRAME, physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
        self.t = t
        if record:
            self._samples.append((t, self.actuator.p1, self.actuator.p2, x_f))
            if self.params.true_force_log and (self.actuator.closing or self._truth_open_until > t):
                self._truth.append((t, self.finger_contact_force()))

    def _drive_fingers(self, x_f: float, v_f: float) -> None:
        c, fingers = self.cid, self.finger_joints
        if isinstance(self.actuator, RigidFingers):
            command = self.actuator.target()
            if command == self._finger_command:
                return  # pybullet's motors keep their last command: set it only when it changes
            self._finger_command = command
            target, limit = command
            for j in fingers:
                pb.setJointMotorControl2(
                    self.robot,
                    j,
                    pb.POSITION_CONTROL,
                    targetPosition=target,
                    force=limit,
                    maxVelocity=self.actuator.speed_m_s,
                    physicsClientId=c,
                )
            return
        force = self.actuator.step(self.h, x_f)
        b = self.params.finger_damping_n_s_per_m
        pb.setJointMotorControlArray(
            self.robot, fingers, pb.TORQUE_CONTROL, forces=[-force - b * v_f] * 2, physicsClientId=c
        )

    def _command_arm(self, q: np.ndarray, qd: np.ndarray) -> None:
        pb.setJointMotorControlArray(
            self.robot,
            self.arm_joints,
            pb.POSITION_CONTROL,
            targetPositions=q.tolist(),
            targetVelocities=qd.tolist(),
            forces=self.max_forces,
            positionGains=[self.params.arm_position_gain] * len(q),
            velocityGains=[self.params.arm_velocity_gain] * len(q),
            physicsClientId=self.cid,
        )

    def _apply_failures(self) -> None:
        # Who is held right now (both fingers touch it while closing).
        pinched = self.pinched() if self.actuator.closing else None
        if pinched is not None and self.held is None:
            self._contact_t = self.t
        self.held = pinched
        self._pushes = [p for p in self._pushes if p[1] > self.t]
        self.script.apply(self._handlers)
        self._move_slides()

    def _move_slides(self) -> None:
        """Each sliding object a step further along its path; at its end it is let go."""
        t = self.t
        for t0, t1, cons, start, offset in list(self._constraints):
            a = min(1.0, (t - t0) / (t1 - t0))
            pb.changeConstraint(cons, (start + a * offset).tolist(), maxForce=50, physicsClientId=self.cid)
            if a >= 1.0:
                pb.removeConstraint(cons, physicsClientId=self.cid)
                self._constraints.remove((t0, t1, cons, start, offset))

    # ------------------------------------------------------------------ failures, a handler per kind

    def _on_displace(self, f: Displace) -> bool:
        w = self.watch
        if not (w.in_approach(f) and self.t - w.approach_t0 >= f.after_s and self.held is None):
            return False
        self._slide(w.approach_obj, np.array([f.offset_m[0], f.offset_m[1], 0.0]))
        return True

    def _on_pop_out(self, f: PopOut) -> bool:
        obj = self.held
        if not (
            self.watch.is_attempt("grasp", f)
            and obj is not None
            and self._contact_t >= 0
            and self.t - self._contact_t >= f.after_s
        ):
            return False
        # An unstable pinch lets go (seed 000 Fig. 10B): the contact turns
        # slippery (the part rolls onto an edge) and it shoots out along the pads.
        self._make_slippery(obj)
        along = self.tool_pose()[:3, 0]
        distance = max(float(np.linalg.norm(f.offset_m)), obj.size_m[0] / 2 + 0.022)
        self._slide(obj, along * distance, duration=max(f.over_s, 0.08))
        return True

    def _on_drop(self, f: Drop) -> bool:
        w, t = self.watch, self.t
        if not (w.in_transport(f) and self.held is not None and t - w.transport_t0 >= f.after_s):
            return False
        mass = pb.getDynamicsInfo(self.held.body, -1, physicsClientId=self.cid)[0]
        self._pushes.append((t, t + 0.06, self.held.body, np.array([0.0, 0.0, -400.0 * max(mass, 0.02)])))
        return True

    def _on_disturbance(self, f: Disturbance) -> bool:
        if self.t < f.at_s:
            return False
        obj = self.held or self.nearest_object(self.tool_pose()[:2, 3], 0.2)
        if obj is not None:
            self._pushes.append((self.t, self.t + f.duration_s, obj.body, np.array(f.force_n)))
        return True

    def _slide(self, obj: SimObject | None, offset: np.ndarray, duration: float = 0.3) -> None:
        """Push an object along the table by `offset` (a hand, a finger or a part bumping it)."""
        if obj is None:
            return
        pos, orn = pb.getBasePositionAndOrientation(obj.body, physicsClientId=self.cid)
        cons = pb.createConstraint(
            obj.body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, [0, 0, 0, 1], orn, physicsClientId=self.cid
        )
        self._constraints.append((self.t, self.t + duration, cons, np.array(pos), offset))

    # ------------------------------------------------------------------ sensors

    def take_samples(self) -> np.ndarray:
        """Proprioceptive samples since the last call, with sensor noise and dropouts."""
        if not self._samples:
            return np.zeros((0, 4))
        s = np.array(self._samples, dtype=float)
        self._samples.clear()
        p = self.params
        noise = self.rng.normal(0.0, 1.0, (len(s), 3))
        s[:, 1] += p.pressure_noise_kpa * noise[:, 0]
        s[:, 2] += p.pressure_noise_kpa * noise[:, 1]
        s[:, 3] = np.maximum(0.0, s[:, 3] + p.position_noise_m * noise[:, 2])
        self.script.blank_proprio(s)
        return s

    def render(self) -> RenderedView:
        T = self.camera_pose()
        fast = self.table_renderer
        if fast is not None and fast.sees_only_top(T):
            view = fast.render(T)
        else:
            view = render(self.cid, self.K, self.size, T, self._renderer, self.params.shadows)
        self.last_view, self.last_view_pose = view, T
        return view

    def close(self) -> None:
        for client in (getattr(self, "cid", -1), getattr(self, "_fk", -1)):
            try:
                if client >= 0 and pb.isConnected(client):
                    pb.disconnect(client)
            except pb.error:
                pass
