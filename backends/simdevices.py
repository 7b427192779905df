"""The devices of a simulated cell, served over the world that simulates it (fake and pybullet backends).

The adapters do what a driver does: refuse a bad command, raise the scripted
driver errors (`SimWorld.raise_if_due`), serve no frame during a scripted
camera dropout; the world does the physics and its sensors' noise, and times
its failures with its `FailureScript`. A backend keeps what is its own, the
camera's picture (`SimCamera._frame`), and bundles the devices in a `SimBackend`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Generic, Protocol, TypeVar

import numpy as np

from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory


class SimWorld(Protocol):
    """What the adapters need of a simulated world."""

    @property
    def t(self) -> float: ...  # sim time, s

    @property
    def arm_fault(self) -> str | None: ...

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def objects(self) -> Sequence[Any]: ...

    def raise_if_due(self, device: str) -> None: ...  # a scripted driver error of `device`, once

    def in_camera_dropout(self) -> bool: ...

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]: ...  # (q, qd), copies

    def execute(self, trajectory: Trajectory) -> None: ...

    def stop(self) -> None: ...

    def is_moving(self) -> bool: ...

    def close_gripper(self, force_n: float) -> None: ...

    def open_gripper(self) -> None: ...

    def take_samples(self) -> np.ndarray: ...  # (t, P1, P2, x_f) rows since the last call, noise and dropouts in

    def advance(self, dt: float) -> None: ...


W = TypeVar("W", bound=SimWorld)


class SimClock:
    def __init__(self, world: SimWorld) -> None:
        self._w = world

    def now(self) -> float:
        return self._w.t


class SimCamera(Generic[W]):
    """At most one new frame per period: between two, the last one again; none during a dropout."""

    def __init__(self, world: W, rate_hz: float) -> None:
        self._w = world
        self._period = 1.0 / rate_hz
        self._last: Frame | None = None
        self._seq = 0

    def capture(self) -> Frame | None:
        w = self._w
        w.raise_if_due("camera")
        if w.in_camera_dropout():
            return None
        if self._last is None or w.t - self._last.stamp >= self._period - 1e-9:
            self._last = self._frame(self._seq + 1)
            self._seq += 1
        return self._last

    def _frame(self, seq: int) -> Frame:
        """The frame the camera takes now, numbered `seq`."""
        raise NotImplementedError


class SimProprioception:
    def __init__(self, world: SimWorld) -> None:
        self._w = world

    def read(self) -> ProprioBatch:
        self._w.raise_if_due("proprio")
        s = self._w.take_samples()
        return ProprioBatch(s[:, 0], s[:, 1], s[:, 2], s[:, 3])


class SimArm:
    def __init__(self, world: SimWorld) -> None:
        self._w = world
        self.joint_names = world.joint_names

    def joint_state(self) -> JointState:
        q, qd = self._w.arm_state()
        return JointState(self.joint_names, q, qd, self._w.t, self._w.arm_fault)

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
    def __init__(self, world: SimWorld) -> None:
        self._w = world

    def close(self, force_n: float) -> None:
        self._w.raise_if_due("gripper")
        if not np.isfinite(force_n) or force_n <= 0:
            raise ValueError(f"grasp force must be a positive number, got {force_n}")
        self._w.close_gripper(force_n)

    def open(self) -> None:
        self._w.raise_if_due("gripper")
        self._w.open_gripper()


class SimBackend(Generic[W]):
    """The devices over one world; `step(dt)` advances it in sim time."""

    def __init__(self, world: W, camera: SimCamera[W]) -> None:
        self.world = world
        self.clock = SimClock(world)
        self.camera = camera
        self.proprio = SimProprioception(world)
        self.arm = SimArm(world)
        self.gripper = SimGripper(world)

    def step(self, dt: float) -> None:
        self.world.advance(dt)

    def object_count(self) -> int:
        return len(self.world.objects)
