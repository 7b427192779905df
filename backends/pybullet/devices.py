"""The pybullet backend: the protocols of pickfsm.protocols over a PybulletWorld."""

from __future__ import annotations

import numpy as np

from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory

from .camera import EncodedFrame, decode_depth, decode_rgb, encode_depth, encode_rgb, noisy_depth, noisy_rgb
from .oracle import PybulletOracle
from .world import PybulletWorld


class SimClock:
    def __init__(self, world: PybulletWorld) -> None:
        self._w = world

    def now(self) -> float:
        return self._w.t


class SimCamera:
    """Renders on demand, at most at `rate_hz`; between renders it serves the last frame."""

    def __init__(self, world: PybulletWorld, rate_hz: float, rng: np.random.Generator) -> None:
        self._w = world
        self._period = 1.0 / rate_hz
        self._rng = rng
        self._last: Frame | None = None
        self._seq = 0
        self.renders = 0
        self.last_encoded: EncodedFrame | None = None

    def capture(self) -> Frame | None:
        w = self._w
        w.raise_if_due("camera")
        if w.in_camera_dropout():
            return None
        if self._last is not None and w.t - self._last.stamp < self._period - 1e-9:
            return self._last
        view = w.render()
        self.renders += 1
        metal = np.isin(view.seg & ((1 << 24) - 1), [o.body for o in w.objects if o.kind == "bolt"])
        depth = noisy_depth(view.depth_true, w.K, metal, w.params.depth_noise, self._rng)
        rgb = noisy_rgb(view.rgb, w.params.rgb_noise, self._rng)
        # The stream: compressed colour, z16 depth; the controller gets what decodes from it.
        p = w.params
        fmt, rgb_bytes = encode_rgb(rgb, p.jpeg_quality)
        depth_png = encode_depth(depth, p.depth_unit_m)
        self.last_encoded = EncodedFrame(fmt, rgb_bytes, depth_png, p.depth_unit_m)
        rgb, depth = decode_rgb(rgb_bytes), decode_depth(depth_png, p.depth_unit_m)
        self._seq += 1
        # The pose a real system would report: arm kinematics times the (calibrated) mount.
        self._last = Frame(
            rgb,
            depth,
            w.K.copy(),
            w.camera_pose(),
            w.t,
            self._seq,
            T_base_tool=w.tool_pose(),
            gripper_opening_m=w.finger_state()[0],
        )
        return self._last


class SimProprioception:
    def __init__(self, world: PybulletWorld) -> None:
        self._w = world

    def read(self) -> ProprioBatch:
        self._w.raise_if_due("proprio")
        s = self._w.take_samples()
        return ProprioBatch(s[:, 0], s[:, 1], s[:, 2], s[:, 3])


class SimArm:
    def __init__(self, world: PybulletWorld) -> None:
        self._w = world
        self.joint_names = world.joint_names

    def joint_state(self) -> JointState:
        q, dq = self._w.arm_state()
        return JointState(self.joint_names, q, dq, self._w.t, self._w.arm_fault)

    def execute(self, trajectory: Trajectory) -> None:
        self._w.raise_if_due("arm")
        if tuple(trajectory.joint_names) != self.joint_names:
            raise ValueError(f"trajectory for joints {trajectory.joint_names}, this arm has {self.joint_names}")
        if not np.all(np.isfinite(trajectory.q)) or not np.all(np.isfinite(trajectory.qd)):
            raise ValueError("trajectory holds non-finite values")
        self._w.execute(trajectory)

    def is_moving(self) -> bool:
        return self._w.is_moving()

    def stop(self) -> None:
        self._w.stop()


class SimGripper:
    def __init__(self, world: PybulletWorld) -> None:
        self._w = world

    def close(self, force_n: float) -> None:
        self._w.raise_if_due("gripper")
        if not np.isfinite(force_n) or force_n <= 0:
            raise ValueError(f"grasp force must be a positive number, got {force_n}")
        self._w.close_gripper(force_n)

    def open(self) -> None:
        self._w.raise_if_due("gripper")
        self._w.open_gripper()


class PybulletBackend:
    name = "pybullet"

    def __init__(self, world: PybulletWorld, camera_rate_hz: float, rng: np.random.Generator) -> None:
        self.world = world
        self.clock = SimClock(world)
        self.camera = SimCamera(world, camera_rate_hz, rng)
        self.proprio = SimProprioception(world)
        self.arm = SimArm(world)
        self.gripper = SimGripper(world)
        self._final: dict[str, int] | None = None

    def step(self, dt: float) -> None:
        self.world.advance(dt)

    def close(self) -> None:
        if self._final is None:
            self._final = {"correct_bin": self.oracle().correct_bin()}
        self.world.close()

    def oracle(self) -> PybulletOracle:
        return PybulletOracle(self.world)

    def object_count(self) -> int:
        return len(self.world.objects)

    def evaluation(self) -> dict[str, int]:
        """Ground-truth outcome for summaries (evaluation only); kept from before close()."""
        return self._final if self._final is not None else {"correct_bin": self.oracle().correct_bin()}
