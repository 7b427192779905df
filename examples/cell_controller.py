"""A cell controller that uses pickfsm as a library.

    python examples/cell_controller.py [--seed N] [--trip-after S]

What a cell integrator writes around pickfsm:

1. A backend for the cell's own controller SDK (`SdkBackend`): one adapter per
   device, turning the SDK's plain values into pickfsm's types. Here the SDK,
   `VendorCellSdk`, is simulated in-process (pickfsm's fake gantry world for
   the mechanics, and a small ray-cast renderer for the RGB-D camera); a real
   cell's client library takes its place, with the same adapters.
2. Registration of that backend, then the mission from plain data, with the
   real perception components (depth segmentation, depth pose, part-based
   tracker) working on the camera's pixels.
3. The mission chart from `pickfsm.states`, run by `MissionRun`, with two
   listeners of its own: an operator display (one line per transition) and a
   safety input on another thread (a light curtain) that stops the cell safely.

Exit status: 0 when every part is in its bin, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import threading
from typing import Any, NamedTuple

import numpy as np

from pickfsm.backends.fake import FakeOracle, FakeWorld
from pickfsm.backends.fake.scenario import FakeBackendParams, FakeScenario
from pickfsm.config import mission_from_data
from pickfsm.engine import TransitionRecord
from pickfsm.mission import MissionRun
from pickfsm.registry import load_registry
from pickfsm.types import Frame, JointState, ProprioBatch, Trajectory

JOINTS = ("x", "y", "z", "yaw")  # the gantry's axes, as the SDK names them
TABLE_RGB = (170, 172, 168)
PART_RGB = {"M6": (70, 72, 80), "M8": (95, 90, 60), "cuboid": (40, 110, 170)}


# --------------------------------------------------------------------------- the vendor's SDK (simulated)


class VendorCellSdk:
    """Stands in for a cell controller's client library: plain lists and arrays in and out.

    Inside, pickfsm's fake world simulates the gantry, the soft gripper and the
    parts; `grab_rgbd` renders what the camera on the tool sees (table and the
    parts' top faces, ray-cast through the pinhole model)."""

    def __init__(self, world: FakeWorld, K: np.ndarray, size: tuple[int, int]) -> None:
        self._world = world
        self._K = K
        self._w, self._h = size
        u, v = np.meshgrid(np.arange(self._w) + 0.5, np.arange(self._h) + 0.5)
        rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T
        self._rays = rays.reshape(-1, 3)  # camera frame, z = 1: the ray's parameter is the depth

    # -- motion and gripper
    def time(self) -> float:
        return self._world.t

    def advance(self, dt: float) -> None:
        self._world.advance(dt)

    def joint_positions(self) -> list[float]:
        return [float(v) for v in self._world.q]

    def joint_velocities(self) -> list[float]:
        return [float(v) for v in self._world.qd]

    def fault(self) -> str:
        return self._world.arm_fault or ""

    def run_trajectory(self, times: list[float], positions: list[list[float]], velocities: list[list[float]]) -> None:
        t, q, qd = np.asarray(times), np.asarray(positions), np.asarray(velocities)
        self._world.execute(Trajectory(JOINTS, t, q, qd, np.gradient(qd, t, axis=0) if len(t) > 1 else 0 * qd))

    def busy(self) -> bool:
        return self._world.is_moving()

    def halt(self) -> None:
        self._world.stop()

    def grip(self, force_n: float) -> None:
        self._world.close_gripper(force_n)

    def release(self) -> None:
        self._world.open_gripper()

    def pressure_samples(self) -> np.ndarray:
        """Rows (t, P1 kPa, P2 kPa, x_f m) since the last call."""
        return self._world.take_samples()

    # -- camera
    def tool_pose(self) -> np.ndarray:
        return self._world.tool_pose()

    def camera_pose(self) -> np.ndarray:
        return self._world.camera_pose()

    def grab_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        T = self._world.camera_pose()
        origin, dirs = T[:3, 3], self._rays @ T[:3, :3].T
        depth = (0.0 - origin[2]) / dirs[:, 2]  # the table plane z = 0
        rgb = np.tile(np.array(TABLE_RGB, np.uint8), (len(depth), 1))
        for obj in self._world.on_table():
            top = obj.height
            s = (top - origin[2]) / dirs[:, 2]
            hit = origin[:2] + s[:, None] * dirs[:, :2] - obj.xy
            c, sn = np.cos(obj.yaw), np.sin(obj.yaw)
            along, across = hit @ np.array([c, sn]), hit @ np.array([-sn, c])
            size = obj.spec.size_m
            inside = (np.abs(along) <= size[0] / 2) & (np.abs(across) <= size[1] / 2) & (s < depth)
            depth[inside] = s[inside]
            rgb[inside] = PART_RGB.get(obj.spec.category, (90, 90, 90))
        return rgb.reshape(self._h, self._w, 3), depth.reshape(self._h, self._w).astype(np.float32)


# --------------------------------------------------------------------------- the backend: adapters over the SDK


class SdkArm:
    def __init__(self, sdk: VendorCellSdk) -> None:
        self.sdk = sdk

    def joint_state(self) -> JointState:
        q, qd = self.sdk.joint_positions(), self.sdk.joint_velocities()
        return JointState(JOINTS, np.array(q), np.array(qd), self.sdk.time(), self.sdk.fault() or None)

    def execute(self, trajectory: Trajectory) -> None:
        if trajectory.joint_names != JOINTS:
            raise ValueError(f"trajectory for joints {trajectory.joint_names}, this gantry has {JOINTS}")
        self.sdk.run_trajectory(trajectory.t.tolist(), trajectory.q.tolist(), trajectory.qd.tolist())

    def is_moving(self) -> bool:
        return self.sdk.busy()

    def stop(self) -> None:
        self.sdk.halt()


class SdkGripper:
    def __init__(self, sdk: VendorCellSdk) -> None:
        self.sdk = sdk

    def close(self, force_n: float) -> None:
        self.sdk.grip(force_n)

    def open(self) -> None:
        self.sdk.release()


class SdkProprioception:
    def __init__(self, sdk: VendorCellSdk) -> None:
        self.sdk = sdk

    def read(self) -> ProprioBatch:
        rows = self.sdk.pressure_samples()
        return ProprioBatch(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3])


class SdkCamera:
    """RGB-D at `rate_hz`, stamped with the robot state a real cell puts on its frames."""

    def __init__(self, sdk: VendorCellSdk, K: np.ndarray, rate_hz: float, opening_m: float) -> None:
        self.sdk, self.K, self._period, self._opening = sdk, K, 1.0 / rate_hz, opening_m
        self._last: Frame | None = None

    def capture(self) -> Frame | None:
        t = self.sdk.time()
        if self._last is None or t - self._last.stamp >= self._period - 1e-9:
            rgb, depth = self.sdk.grab_rgbd()
            seq = 1 if self._last is None else self._last.seq + 1
            self._last = Frame(rgb, depth, self.K, self.sdk.camera_pose(), t, seq, self.sdk.tool_pose(), self._opening)
        return self._last


class SdkClock:
    def __init__(self, sdk: VendorCellSdk) -> None:
        self.sdk = sdk

    def now(self) -> float:
        return self.sdk.time()


class SdkBackend:
    name = "vendor_cell"

    def __init__(self, sdk: VendorCellSdk, K: np.ndarray, rate_hz: float, opening_m: float) -> None:
        self.sdk = sdk
        self.clock, self.arm, self.gripper = SdkClock(sdk), SdkArm(sdk), SdkGripper(sdk)
        self.proprio, self.camera = SdkProprioception(sdk), SdkCamera(sdk, K, rate_hz, opening_m)

    def step(self, dt: float) -> None:
        self.sdk.advance(dt)  # a real cell runs on its own clock: this would wait for it

    def close(self) -> None:
        self.sdk.halt()

    # For the report only: the simulator knows where the parts really are (a real
    # cell would count them at the bins); nothing the controller decides reads these.
    def object_count(self) -> int:
        return len(self.sdk._world.objects)

    def evaluation(self) -> dict[str, int]:
        return {"correct_bin": FakeOracle(self.sdk._world).correct_bin()}


def make_sdk_backend(params: FakeBackendParams, build: Any) -> SdkBackend:
    cell = build.mission.cell
    cam = cell.camera
    K = cam.K
    world = FakeWorld(
        build.scenario,
        params,
        cell.gripper,
        list(build.bins),
        np.array(cam.T_flange_cam, dtype=float),
        np.array(cell.robot.camera_q, dtype=float),
        build.rng("vendor-cell"),
    )
    return SdkBackend(VendorCellSdk(world, K, (cam.width, cam.height)), K, cam.rate_hz, cell.gripper.x_open_m)


# --------------------------------------------------------------------------- the mission


def part(category: str, x: float, y: float, size: tuple[float, float, float], yaw: float = 0.0) -> dict[str, Any]:
    return {"category": category, "position_m": [x, y], "size_m": list(size), "yaw_rad": yaw}


SIZES = {"M6": (0.040, 0.012, 0.012), "M8": (0.050, 0.016, 0.016), "cuboid": (0.050, 0.030, 0.030)}
TEMPLATES = [{"category": c, "long_m": s[0], "short_m": s[1], "height_m": s[2]} for c, s in SIZES.items()]

MISSION: dict[str, Any] = {
    "version": 1,
    "name": "vendor-cell",
    "cell": {
        "version": 1,
        "name": "vendor-cell",
        "backend": {"name": "vendor_cell", "proprio_rate_hz": 1000},
        "robot": {"camera_q": [0.45, 0.0, 0.40, 0.0]},
        "camera": {
            "width": 640,
            "height": 480,
            "fx": 600.0,
            "fy": 600.0,
            "cx": 320.0,
            "cy": 240.0,
            "rate_hz": 15,
            "T_flange_cam": [[1, 0, 0, 0], [0, 1, 0, 0.03], [0, 0, 1, -0.12], [0, 0, 0, 1]],
        },
        "gripper": {
            "area_m2": 3.0e-4,
            "k_a_n_per_m": 800.0,
            "r_y_m_per_rad": 0.01,
            "r_x_m_per_rad": 0.04,
            "x_open_m": 0.04,
            "inertia_kg_m2": 1.0e-4,
            "p2_kpa": 20.0,
            "closed_x_f_m": 0.0008,
        },
        "components": {
            # The simulated camera draws no fingers, so no self filter (a real cell's needs one).
            "detector": {"name": "depth_segmentation", "templates": TEMPLATES, "self_filter": False},
            "pose": {"name": "depth"},
            "tracker": {"name": "partcf"},
            "contact": {"name": "quasistatic", "sigma_n": 0.8, "delta_n": 0.75, "k": 3},
            "fusion": {"name": "paper", "alpha": -1.0, "beta": -0.002, "blend": 0.5, "mu0": 0.5},
            "selector": {"name": "optimization"},
            "planner": {"name": "gantry"},
        },
    },
    "scenario": {
        "objects": [
            part("M6", 0.40, 0.06, SIZES["M6"]),
            part("M8", 0.50, -0.05, SIZES["M8"], 0.6),
            part("cuboid", 0.46, 0.10, SIZES["cuboid"]),
        ]
    },
    "bins": {
        "small_bolts": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]},
        "large_bolts": {"position_m": [0.15, -0.42, 0.0], "categories": ["M8"]},
        "parts": {"position_m": [0.75, 0.42, 0.0], "categories": ["cuboid"]},
    },
    "limits": {"max_sim_time_s": 300, "tick_s": 0.01},
}


# --------------------------------------------------------------------------- the controller's own listeners


class OperatorDisplay:
    """One line per transition, as an operator panel would show it."""

    def __init__(self, out: Any = sys.stdout) -> None:
        self.out, self.lines = out, 0

    def __call__(self, rec: TransitionRecord) -> None:
        self.lines += 1
        why = f"  ({rec.reason})" if rec.reason else ""
        print(f"[{rec.t:7.2f} s] {rec.source:>12} --{rec.event}--> {rec.target}{why}", file=self.out)


class LightCurtain(threading.Thread):
    """A safety input on its own thread: when it trips, the cell stops safely (the
    machine aborts through the chart before its next tick: the arm is stopped)."""

    def __init__(self, run: MissionRun, trip_after_s: float | None) -> None:
        super().__init__(name="light-curtain", daemon=True)
        self.run_, self.trip_after_s, self.tripped = run, trip_after_s, threading.Event()
        self.stopped = threading.Event()
        self.tripped_at_s: float | None = None  # the cell's time when it tripped

    def run(self) -> None:
        clock = self.run_.backend.clock
        while not self.stopped.wait(0.001):
            now = clock.now()
            if self.trip_after_s is not None and now >= self.trip_after_s:
                self.tripped_at_s = now
                self.tripped.set()
                self.run_.request_stop("light curtain interrupted", "safety_stop")
                return


class CellRun(NamedTuple):
    summary: dict[str, Any]
    run: MissionRun  # its backend, trace and listeners
    curtain: LightCurtain


def run_cell(seed: int = 0, trip_after_s: float | None = None, out: Any = sys.stdout) -> CellRun:
    """Runs the mission once; returns its summary, the run and the light curtain."""
    registry = load_registry()
    registry.add(
        "backend",
        "vendor_cell",
        make_sdk_backend,
        FakeBackendParams,
        "a cell behind its vendor's SDK (simulated here)",
        scenario=FakeScenario,
    )
    loaded = mission_from_data(MISSION, registry)
    run = MissionRun(loaded, seed=seed, listeners=[OperatorDisplay(out)])
    curtain = LightCurtain(run, trip_after_s)
    curtain.start()
    try:
        summary = run.run()
    finally:
        curtain.stopped.set()
        curtain.join(5.0)
    return CellRun(summary, run, curtain)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trip-after", type=float, default=None, help="trip the light curtain at this sim time (s)")
    args = parser.parse_args(argv)
    s = run_cell(args.seed, args.trip_after).summary
    print(
        f"{s['final_state']}: {s['placed']} of {s['objects']} placed, {s.get('correct_bin')} in the right bin, "
        f"{s['sim_time_s']:.1f} s"
    )
    return 0 if s["final_state"] == "Done" and s["placed"] == s["objects"] else 1


if __name__ == "__main__":
    sys.exit(main())
