"""The pybullet backend: the protocols of pickfsm.protocols over a PybulletWorld."""

from __future__ import annotations

from typing import Any

import numpy as np

from pickfsm.backends.simdevices import SimBackend, SimCamera
from pickfsm.depthpng import depth_to_z16, z16_to_depth
from pickfsm.types import Frame

from .bolt_scene import BoltScene
from .camera import EncodedFrame, decode_rgb, encode_rgb, noisy_depth, noisy_rgb
from .oracle import PybulletOracle
from .tracking_scene import TrackingScene
from .world import PybulletWorld


class PybulletCamera(SimCamera[PybulletWorld]):
    """Renders on demand, at most at `rate_hz`; between renders it serves the last frame."""

    def __init__(self, world: PybulletWorld, rate_hz: float, rng: np.random.Generator) -> None:
        super().__init__(world, rate_hz)
        self._rng = rng
        self.renders = 0
        self.last_encoded: EncodedFrame | None = None

    def _frame(self, seq: int) -> Frame:
        w = self._w
        view = w.render()
        self.renders += 1
        metal = np.isin(view.seg & ((1 << 24) - 1), [o.body for o in w.objects if o.kind == "bolt"])
        depth = noisy_depth(view.depth_true, w.K, metal, w.params.depth_noise, self._rng)
        rgb = noisy_rgb(view.rgb, w.params.rgb_noise, self._rng)
        # The stream: compressed colour, z16 depth; the controller gets what decodes from it.
        p = w.params
        fmt, rgb_bytes = encode_rgb(rgb, p.jpeg_quality)
        z16 = depth_to_z16(depth, p.depth_unit_m)
        self.last_encoded = EncodedFrame(fmt, rgb_bytes, z16, p.depth_unit_m)
        rgb, depth = decode_rgb(rgb_bytes), z16_to_depth(z16, p.depth_unit_m)
        # The pose a real system would report: arm kinematics times the (calibrated) mount.
        return Frame(
            rgb,
            depth,
            w.K.copy(),
            w.camera_pose(),
            w.t,
            seq,
            T_base_tool=w.tool_pose(),
            gripper_opening_m=w.finger_state()[0],
        )


class PybulletBackend(SimBackend[PybulletWorld]):
    name = "pybullet"

    def __init__(self, world: PybulletWorld, camera_rate_hz: float, rng: np.random.Generator) -> None:
        self.camera: PybulletCamera
        super().__init__(world, PybulletCamera(world, camera_rate_hz, rng))
        self._final: dict[str, Any] | None = None

    def close(self) -> None:
        if self._final is None:
            self._final = self._evaluate()
        self.world.close()

    def oracle(self) -> PybulletOracle:
        return PybulletOracle(self.world)

    def evaluation(self) -> dict[str, Any]:
        """Ground-truth outcome for summaries (evaluation only); kept from before close()."""
        return self._final if self._final is not None else self._evaluate()

    def _evaluate(self) -> dict[str, Any]:
        oracle = self.oracle()
        return {"correct_bin": oracle.correct_bin(), "in_bin_by_category": oracle.in_bin_by_category()}

    def tracking_scene(self) -> TrackingScene:
        """The cell dressed for a tracking sequence (`pickfsm dataset tracking`)."""
        return TrackingScene(self.world)

    def bolt_scene(self) -> BoltScene:
        """The cell dressed for bolt detection images (`pickfsm dataset bolts`), with the camera's noise."""
        return BoltScene(self.world, self.camera._rng)
