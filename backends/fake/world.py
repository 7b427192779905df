"""The fake cell's world: a Cartesian gantry, a pinhole camera, a soft gripper, objects, bins.

A scripted world for unit tests and examples, fast enough for thousands of
ticks a second. The arm is a gantry whose joints are the tool position and
yaw (q = x, y, z, yaw), so kinematics are exact and trivial. The gripper is
the linearised model of `pickfsm.proprioception.gripper_model` with the
*true* parameters (the controller's nominal ones differ by the scenario's
mismatch); it is simulated sample by sample at the proprioception rate and
publishes P1, P2 and x_f with noise. What goes wrong is scripted in the
scenario (see `scenario.py`) and applied physically: objects move, fingers
meet nothing, forces fall. The world is the only place that knows the truth;
`FakeOracle` exposes it to tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pickfsm.backends.failures import ArmFault, Displace, Drop, Handler, PopOut, ScriptedWorld, SqueezeOut
from pickfsm.proprioception.gripper_model import GripperModel
from pickfsm.types import BinSpec, Trajectory

from .scenario import FakeBackendParams, FakeObject, FakeScenario

GANTRY_JOINTS = ("x", "y", "z", "yaw")


def tool_pose(q: np.ndarray) -> np.ndarray:
    """T_base_tool of the gantry: tool at (x, y, z), pointing down, turned by yaw."""
    x, y, z, yaw = (float(v) for v in q)
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    # Rz(yaw) @ Rx(pi): tool z points down.
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = (x, y, z)
    return T


@dataclass
class WorldObject:
    id: int
    spec: FakeObject
    xy: np.ndarray
    state: str = "table"  # table | held | bin:<name>
    yaw: float = 0.0

    @property
    def half_width(self) -> float:
        return self.spec.size_m[1] / 2.0

    @property
    def height(self) -> float:
        return self.spec.size_m[2]

    def centre(self, tool_z: float | None = None) -> np.ndarray:
        z = self.height / 2.0 if tool_z is None else tool_z
        return np.array([self.xy[0], self.xy[1], z])

    def corners(self, tool_z: float | None = None) -> np.ndarray:
        """The 8 corners of its oriented box (base frame)."""
        length, width, height = self.spec.size_m
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        base_z = 0.0 if tool_z is None else tool_z - height / 2.0
        pts = []
        for dx in (-length / 2, length / 2):
            for dy in (-width / 2, width / 2):
                for z in (base_z, base_z + height):
                    pts.append((self.xy[0] + c * dx - s * dy, self.xy[1] + s * dx + c * dy, z))
        return np.array(pts)


# Gripper modes
OPEN, CLOSING, HOLDING, CLOSED, OPENING = "open", "closing", "holding", "closed", "opening"


@dataclass
class GripperSim:
    model: GripperModel  # the true parameters
    mode: str = OPEN
    theta: float = 0.0
    theta_dot: float = 0.0
    theta_ddot: float = 0.0
    theta_dot_lagged: float = 0.0
    force: float = 0.0  # true fingertip force on the object
    residual: float = 0.0  # force decaying after the object left the fingers
    f_cmd: float = 0.0
    obj: WorldObject | None = None  # the object between the fingers
    x_contact: float = 0.0
    t_contact: float = -1.0
    # A gradual slide-out: (start time, duration, xy at start, xy offset, force at start).
    slide: tuple[float, float, np.ndarray, np.ndarray, float] | None = None

    @property
    def theta_max(self) -> float:
        return self.model.x_open_m / self.model.r_x_m_per_rad

    @property
    def x_f(self) -> float:
        return max(0.0, self.model.x_open_m - self.model.r_x_m_per_rad * self.theta)


class FakeWorld(ScriptedWorld):
    joint_names = GANTRY_JOINTS

    def __init__(
        self,
        scenario: FakeScenario,
        params: FakeBackendParams,
        nominal_gripper: GripperModel,
        bins: list[BinSpec],
        T_tool_cam: np.ndarray,
        start_q: np.ndarray,
        rng: np.random.Generator,
    ) -> None:
        super().__init__(scenario.failures)
        self.params = params
        self.rng = rng
        self.t = 0.0
        self.objects = [
            WorldObject(i, o, np.array(o.position_m, dtype=float), yaw=o.yaw_rad)
            for i, o in enumerate(scenario.objects)
        ]
        self.bins = bins
        self.T_tool_cam = np.asarray(T_tool_cam, dtype=float)
        mismatch = scenario.gripper_mismatch
        signs = rng.choice([-1.0, 1.0], size=3)
        self.gripper = GripperSim(
            nominal_gripper.scaled(
                {
                    "area_m2": 1 + signs[0] * mismatch,
                    "k_a_n_per_m": 1 + signs[1] * mismatch,
                    "r_x_m_per_rad": 1 + signs[2] * mismatch,
                }
            )
        )
        self.detection_noise_px = scenario.detection_noise_px
        # Arm
        self.q = np.asarray(start_q, dtype=float).copy()
        self.qd = np.zeros(4)
        self.traj: Trajectory | None = None
        self.traj_t0 = 0.0
        self._handlers: dict[type, Handler] = {
            Displace: self._on_displace,
            PopOut: self._on_pop_out,
            Drop: self._on_drop,
            ArmFault: self._on_arm_fault,
        }
        # Proprioception buffer (samples since the last read)
        self._samples: list[np.ndarray] = []
        self._truth: list[np.ndarray] = []
        self._sample_period = 1.0 / params.proprio_rate_hz
        self._next_sample_t = 0.0
        self._slip_at = -1.0

    # ------------------------------------------------------------------ queries

    def tool_pose(self) -> np.ndarray:
        return tool_pose(self.q)

    def camera_pose(self) -> np.ndarray:
        return self.tool_pose() @ self.T_tool_cam

    def on_table(self) -> list[WorldObject]:
        return [o for o in self.objects if o.state == "table"]

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.qd.copy()

    # ------------------------------------------------------------------ commands

    def execute(self, traj: Trajectory) -> None:
        if self.arm_fault is not None:
            return
        self.traj = traj
        self.traj_t0 = self.t
        end_xy = traj.q[-1][:2]
        g = self.gripper
        holding = g.mode == HOLDING and g.obj is not None
        if holding:
            if self.watch.transport(self.t, g.obj.spec.category) and g.f_cmd < g.obj.spec.hold_force_n:  # type: ignore[union-attr]
                # Too weak a grip for this object: it slips as soon as it is lifted.
                self._slip_at = self.t + 0.05
            return
        target = None
        if g.mode in (OPEN, OPENING) and traj.q[-1][2] < traj.q[0][2] + 1e-6:
            near = [o for o in self.on_table() if np.linalg.norm(o.xy - end_xy) < 0.03]
            if near:
                target = min(near, key=lambda o: float(np.linalg.norm(o.xy - end_xy)))
        self.watch.approach(target, self.t, target.spec.category if target is not None else None)

    def stop(self) -> None:
        if self.traj is not None:
            self.traj = None
        self.qd = np.zeros(4)

    def is_moving(self) -> bool:
        return self.traj is not None

    def close_gripper(self, force_n: float) -> None:
        g = self.gripper
        g.f_cmd = float(force_n)
        if g.mode == HOLDING:
            return
        g.mode = CLOSING
        g.obj = self._object_between_fingers()
        self.watch.grasp(g.obj.spec.category if g.obj is not None else None)

    def open_gripper(self) -> None:
        g = self.gripper
        if g.mode == HOLDING and g.obj is not None:
            self._release(g.obj)
        g.obj = None
        g.slide = None
        g.force = 0.0
        g.mode = OPENING
        self.watch.released()

    def _object_between_fingers(self) -> WorldObject | None:
        tool = self.q[:3]
        best = None
        for o in self.on_table():
            d = float(np.linalg.norm(o.xy - tool[:2]))
            if d < 0.015 and 0.2 * o.height <= tool[2] <= o.height + 0.01:
                if best is None or d < float(np.linalg.norm(best.xy - tool[:2])):
                    best = o
        return best

    def _release(self, obj: WorldObject) -> None:
        tool_xy = self.q[:2]
        for b in self.bins:
            if np.all(np.abs(tool_xy - b.position_base[:2]) <= np.array(b.size_m[:2]) / 2):
                obj.state = f"bin:{b.name}"
                obj.xy = tool_xy.copy()
                return
        obj.state = "table"
        obj.xy = tool_xy.copy()

    def _lose_object(self, reason: str) -> None:
        """The held or pinched object leaves the fingers; they keep closing."""
        g = self.gripper
        if g.obj is None:
            return
        obj = g.obj
        obj.state = "table"
        if reason != "pop":
            obj.xy = self.q[:2].copy()
        g.residual = g.force
        g.force = 0.0
        g.obj = None
        g.slide = None
        g.mode = CLOSING
        self.watch.released()

    # ------------------------------------------------------------------ time

    def advance(self, dt: float) -> None:
        t_end = self.t + dt
        self._apply_failures()
        self._move_arm(t_end)
        n = int(math.floor((t_end - self._next_sample_t) / self._sample_period + 1e-9)) + 1
        if n > 0:
            times = self._next_sample_t + self._sample_period * np.arange(n)
            if self._steady():
                # Nothing moves and no force changes: one sample stands for all.
                clean = np.tile(self._gripper_sample(float(times[0])), (n, 1))
            else:
                clean = np.array([self._gripper_sample(float(t)) for t in times])
            self._publish(times, clean)
            self._next_sample_t = float(times[-1]) + self._sample_period
        self.t = t_end

    def _steady(self) -> bool:
        g = self.gripper
        if g.theta_dot_lagged != 0.0 or g.residual != 0.0:
            return False
        if g.mode in (OPEN, CLOSED):
            return True
        return (
            g.mode == HOLDING and g.slide is None and g.obj is not None and not g.obj.spec.soft and g.force == g.f_cmd
        )

    def _move_arm(self, t: float) -> None:
        if self.traj is None:
            return
        q, qd = self.traj.sample(t - self.traj_t0)
        self.q, self.qd = q, qd
        if t - self.traj_t0 >= self.traj.duration:
            self.traj = None
            self.qd = np.zeros(4)
        g = self.gripper
        if g.mode == HOLDING and g.obj is not None and g.obj.state == "held":
            g.obj.xy = self.q[:2].copy()

    def _apply_failures(self) -> None:
        self.script.apply(self._handlers)
        if self._slip_at >= 0 and self.t >= self._slip_at:
            self._slip_at = -1.0
            self._lose_object("slip")

    # ------------------------------------------------------------------ failures, a handler per kind

    def _on_displace(self, f: Displace) -> bool:
        s = self.watch
        if not s.in_approach(f) or self.t - s.approach_t0 < f.after_s or s.approach_obj.state != "table":
            return False
        s.approach_obj.xy = s.approach_obj.xy + np.array(f.offset_m)
        return True

    def _on_pop_out(self, f: PopOut) -> bool:
        g = self.gripper
        if not (
            self.watch.is_attempt("grasp", f)
            and g.mode == HOLDING
            and g.obj is not None
            and g.t_contact >= 0
            and self.t - g.t_contact >= f.after_s
        ):
            return False
        if f.over_s > 0:
            g.slide = (self.t, f.over_s, g.obj.xy.copy(), np.array(f.offset_m), g.force)
        else:
            obj = g.obj
            self._lose_object("pop")
            obj.xy = obj.xy + np.array(f.offset_m)
        return True

    def _on_drop(self, f: Drop) -> bool:
        s = self.watch
        if not (s.in_transport(f) and self.gripper.obj is not None and self.t - s.transport_t0 >= f.after_s):
            return False
        self._lose_object("drop")
        return True

    # ------------------------------------------------------------------ the gripper, sample by sample

    def _gripper_sample(self, t: float) -> tuple[float, float, float, float]:
        """Advance the gripper by one sample period; the noise-free (P1, P2, x_f, F_true)."""
        g = self.gripper
        if g.mode == CLOSING:
            self._close_step(t)
        elif g.mode == HOLDING:
            self._hold_step(t)
        elif g.mode == OPENING:
            self._open_step()
        else:
            g.theta_dot = 0.0
            g.residual *= math.exp(-self._sample_period / 0.002)
        self._lag_step()
        return self._clean_sample()

    def _close_step(self, t: float) -> None:
        """The fingers close freely until they meet the object between them (or each other)."""
        g = self.gripper
        m = g.model
        h = self._sample_period
        w = self.params.closing_speed_rad_s
        g.theta_dot += (w - g.theta_dot) * min(1.0, h / 0.02)
        g.theta += g.theta_dot * h
        obj = g.obj
        if obj is not None and g.x_f <= obj.half_width:
            squeeze = self.script.fire_first(SqueezeOut, "grasp")
            if squeeze is not None:
                obj.xy = obj.xy + np.array(squeeze.offset_m)
                g.obj = None
            else:
                g.mode = HOLDING
                g.theta = (m.x_open_m - obj.half_width) / m.r_x_m_per_rad
                g.theta_dot = 0.0
                g.x_contact = obj.half_width
                g.t_contact = t
                obj.state = "held"
        if g.mode == CLOSING and g.x_f <= 0.0:
            g.theta, g.theta_dot, g.mode = g.theta_max, 0.0, CLOSED
        g.residual *= math.exp(-h / 0.002)

    def _hold_step(self, t: float) -> None:
        g = self.gripper
        obj = g.obj
        assert obj is not None
        if obj.spec.soft:
            self._compress_soft(obj)
        elif g.slide is not None:
            t0, over, xy0, offset, f0 = g.slide
            frac = min(1.0, (t - t0) / over)
            g.force = f0 * (1.0 - frac)
            obj.xy = xy0 + frac * offset
            if frac >= 1.0:
                g.slide = None
                self._lose_object("pop")
        else:
            tau = self.params.force_time_constant_s
            g.force += (g.f_cmd - g.force) * min(1.0, self._sample_period / tau)
            g.theta_dot = 0.0

    def _compress_soft(self, obj: WorldObject) -> None:
        """A soft object yields: the fingers keep moving while the force builds.
        It compresses up to 40 % of its width, then it is solid."""
        g = self.gripper
        m = g.model
        h = self._sample_period
        w = self.params.closing_speed_rad_s
        k = obj.spec.stiffness_n_per_m
        x_solid = 0.6 * g.x_contact
        target_x = max(x_solid, g.x_contact - g.f_cmd / k)
        x = g.x_f
        if x > target_x:
            x = max(target_x, x - m.r_x_m_per_rad * w * 0.3 * h)
            g.theta = (m.x_open_m - x) / m.r_x_m_per_rad
            g.theta_dot = w * 0.3
            g.force = k * (g.x_contact - x)
        else:
            g.theta_dot = 0.0
            solid = k * (g.x_contact - x_solid)
            target_f = g.f_cmd if x <= x_solid + 1e-9 else solid
            g.force += (target_f - g.force) * min(1.0, h / self.params.force_time_constant_s)

    def _open_step(self) -> None:
        g = self.gripper
        w = self.params.closing_speed_rad_s
        g.theta_dot = -w
        g.theta = max(0.0, g.theta - w * self._sample_period)
        g.force = 0.0
        g.residual = 0.0
        if g.theta <= 0.0:
            g.theta, g.theta_dot, g.mode = 0.0, 0.0, OPEN

    def _lag_step(self) -> None:
        """The bellows pressure cannot jump: the actuator's dynamic load reaches the
        sensors through a first-order lag (pneumatic time constant)."""
        g = self.gripper
        h = self._sample_period
        lag = min(1.0, h / self.params.pneumatic_time_constant_s)
        prev_f = g.theta_dot_lagged
        g.theta_dot_lagged += (g.theta_dot - g.theta_dot_lagged) * lag
        g.theta_ddot = (g.theta_dot_lagged - prev_f) / h
        # Decays that have run their course end exactly (so the steady state is recognised).
        if abs(g.theta_dot_lagged - g.theta_dot) < 1e-9:
            g.theta_dot_lagged = g.theta_dot
        if g.residual < 1e-9:
            g.residual = 0.0
        if g.mode == HOLDING and abs(g.force - g.f_cmd) < 1e-6 and g.slide is None:
            g.force = g.f_cmd if g.obj is not None and not g.obj.spec.soft else g.force

    def _clean_sample(self) -> tuple[float, float, float, float]:
        g = self.gripper
        m = g.model
        f_true = g.force + g.residual
        x_f = g.x_f
        # The actuator also accelerates and drags the link: seen as force by a static model.
        dyn_torque = m.inertia_kg_m2 * g.theta_ddot + self.params.damping_n_m_s * g.theta_dot_lagged
        # The static balance of gripper_model, inlined (this runs at 1 kHz).
        y = m.r_y_m_per_rad * (m.x_open_m - x_f) / m.r_x_m_per_rad
        f_a = m.k_a_n_per_m * y + f_true * m.r_x_m_per_rad / m.r_y_m_per_rad + dyn_torque / m.r_y_m_per_rad
        return (m.p2_kpa + f_a / (m.area_m2 * 1e3), m.p2_kpa, x_f, f_true)

    def _publish(self, times: np.ndarray, clean: np.ndarray) -> None:
        """Add sensor noise to a block of samples and queue them for reading."""
        p = self.params
        noise = self.rng.normal(0.0, 1.0, (len(times), 3))
        out = np.empty((len(times), 4))
        out[:, 0] = times
        out[:, 1] = clean[:, 0] + p.pressure_noise_kpa * noise[:, 0]
        out[:, 2] = clean[:, 1] + p.pressure_noise_kpa * noise[:, 1]
        out[:, 3] = np.maximum(0.0, clean[:, 2] + p.position_noise_m * noise[:, 2])
        self._samples.append(out)
        self._truth.append(np.column_stack([times, clean[:, 3]]))

    def take_samples(self) -> np.ndarray:
        """The samples published since the last call, with their dropouts."""
        if not self._samples:
            return np.zeros((0, 4))
        out = np.concatenate(self._samples) if len(self._samples) > 1 else self._samples[0]
        self._samples.clear()
        self.script.blank_proprio(out)
        return out

    def true_force_log(self) -> np.ndarray:
        """(t, true fingertip force) of every published sample (oracle only)."""
        return np.concatenate(self._truth) if self._truth else np.zeros((0, 2))


@dataclass(frozen=True)
class ObjectTruth:
    id: int
    category: str
    state: str
    xy: tuple[float, float]


class FakeOracle:
    """Ground truth of the fake world, for tests and evaluators only."""

    def __init__(self, world: FakeWorld) -> None:
        self._w = world

    def objects(self) -> list[ObjectTruth]:
        return [ObjectTruth(o.id, o.spec.category, o.state, (float(o.xy[0]), float(o.xy[1]))) for o in self._w.objects]

    def correct_bin(self) -> int:
        """Objects that lie in a bin that takes their category."""
        return sum(self.in_bin_by_category().values())

    def in_bin_by_category(self) -> dict[str, int]:
        """Per category, the objects lying in a bin that takes it."""
        out: dict[str, int] = {}
        for o in self._w.objects:
            if o.state.startswith("bin:"):
                name = o.state[4:]
                b = next(b for b in self._w.bins if b.name == name)
                if o.spec.category in b.categories:
                    out[o.spec.category] = out.get(o.spec.category, 0) + 1
        return out

    def contact_force(self) -> float:
        g = self._w.gripper
        return g.force + g.residual

    def true_force_log(self) -> np.ndarray:
        return self._w.true_force_log()
