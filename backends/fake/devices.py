"""The fake backend: the protocols of pickfsm.protocols over a FakeWorld."""

from __future__ import annotations

import numpy as np

from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory

from .world import GANTRY_JOINTS, FakeOracle, FakeWorld


class FakeClock:
    def __init__(self, world: FakeWorld) -> None:
        self._w = world

    def now(self) -> float:
        return self._w.t


class FakeCamera:
    """A downward pinhole camera on the tool. Frames carry no picture worth looking at:
    the fake detector and tracker read the world; the frame's K and pose are real."""

    def __init__(self, world: FakeWorld, K: np.ndarray, size: tuple[int, int], rate_hz: float) -> None:
        self._w = world
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = size
        self._period = 1.0 / rate_hz
        self._last: Frame | None = None
        self._seq = 0
        # The fake's pixels carry nothing: one read-only black image serves every frame.
        self._rgb = np.zeros((self.height, self.width, 3), dtype=np.uint8)
        self._rgb.flags.writeable = False

    def capture(self) -> Frame | None:
        w = self._w
        w.raise_if_due("camera")
        if w.camera_dropout_now():
            return None
        if self._last is None or w.t - self._last.stamp >= self._period - 1e-9:
            self._seq += 1
            self._last = Frame(self._rgb, None, self.K, w.camera_pose(), w.t, self._seq)
        return self._last


class FakeProprioception:
    def __init__(self, world: FakeWorld) -> None:
        self._w = world

    def read(self) -> ProprioBatch:
        self._w.raise_if_due("proprio")
        s = self._w.take_samples()
        return ProprioBatch(s[:, 0], s[:, 1], s[:, 2], s[:, 3])


class FakeArm:
    joint_names = GANTRY_JOINTS

    def __init__(self, world: FakeWorld) -> None:
        self._w = world

    def joint_state(self) -> JointState:
        w = self._w
        return JointState(GANTRY_JOINTS, w.q.copy(), w.qd.copy(), w.t, w.arm_fault)

    def execute(self, trajectory: Trajectory) -> None:
        self._w.raise_if_due("arm")
        if trajectory.joint_names != GANTRY_JOINTS:
            raise ValueError(f"trajectory for joints {trajectory.joint_names}, this arm has {GANTRY_JOINTS}")
        self._w.execute(trajectory)

    def is_moving(self) -> bool:
        return self._w.is_moving()

    def stop(self) -> None:
        self._w.stop()


class FakeGripper:
    def __init__(self, world: FakeWorld) -> None:
        self._w = world

    def close(self, force_n: float) -> None:
        self._w.raise_if_due("gripper")
        if not np.isfinite(force_n) or force_n <= 0:
            raise ValueError(f"grasp force must be a positive number, got {force_n}")
        self._w.close_gripper(force_n)

    def open(self) -> None:
        self._w.raise_if_due("gripper")
        self._w.open_gripper()


class FakeBackend:
    """Bundles the fake devices; `step(dt)` advances the world in sim time."""

    name = "fake"

    def __init__(self, world: FakeWorld, K: np.ndarray, size: tuple[int, int], rate_hz: float) -> None:
        self.world = world
        self.clock = FakeClock(world)
        self.camera = FakeCamera(world, K, size, rate_hz)
        self.proprio = FakeProprioception(world)
        self.arm = FakeArm(world)
        self.gripper = FakeGripper(world)
        self.closed = False

    def step(self, dt: float) -> None:
        self.world.advance(dt)

    def close(self) -> None:
        self.closed = True

    def oracle(self) -> FakeOracle:
        return FakeOracle(self.world)

    def object_count(self) -> int:
        return len(self.world.objects)

    def evaluation(self) -> dict[str, int]:
        """Ground-truth outcome for summaries (evaluation only, never read by the controller)."""
        return {"correct_bin": self.oracle().correct_bin()}
