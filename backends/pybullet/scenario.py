"""What the simulated cell holds (bolts, other parts) and how it is simulated."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, StrictFloat, StrictInt, field_validator, model_validator

from pickfsm.backends.failures import MAX_FAILURES, Failure, ObjectSize
from pickfsm.params import MAX_ANGLE_RAD, MAX_FORCE_N, MAX_GAIN, MAX_PRESSURE_KPA, Coordinate, Params

from .bolts import CATEGORIES

MAX_OBJECTS = 100  # bodies on the table: each costs collision checks every physics step
# The table top (world.py builds it): objects placed elsewhere would fall to the floor.
TABLE_X_M = (-0.25, 0.95)
TABLE_Y_M = (-0.75, 0.75)
RANDOM_COVER = 0.35


def _on_table(xy: tuple[float, float]) -> bool:
    return TABLE_X_M[0] <= xy[0] <= TABLE_X_M[1] and TABLE_Y_M[0] <= xy[1] <= TABLE_Y_M[1]


_Strict = Params


def _yaw() -> Any:
    return Field(0.0, ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)


class BoltSpec(_Strict):
    category: str
    position_m: tuple[Coordinate, Coordinate]
    yaw_rad: StrictFloat = _yaw()
    upright: bool = False

    @field_validator("category")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in CATEGORIES:
            raise ValueError(f"unknown bolt category {v!r}; categories: {', '.join(CATEGORIES)}")
        return v


class PartSpec(_Strict):
    """A non-bolt object (seed 000 §4.3): a heavy cuboid, a cylinder, or a soft (compliant) block."""

    shape: Literal["cuboid", "cylinder", "soft"]
    category: str = Field(max_length=100, description="the bin category it is sorted into")
    position_m: tuple[Coordinate, Coordinate]
    yaw_rad: StrictFloat = _yaw()
    size_m: tuple[ObjectSize, ObjectSize, ObjectSize] = Field(
        (0.05, 0.03, 0.03), description="x, y, z (cylinder: d, d, h)"
    )
    mass_kg: StrictFloat = Field(0.1, gt=0, le=50)
    friction: StrictFloat = Field(0.6, gt=0, le=10)
    stiffness_n_per_m: StrictFloat = Field(600.0, gt=0, le=MAX_GAIN, description="soft only: contact stiffness")
    damping_n_s_per_m: StrictFloat = Field(20.0, ge=0, le=MAX_GAIN, description="soft only: contact damping")


class ClutterSpec(PartSpec):
    """A part the cell must leave where it is (clutter beside the bolts): it needs no bin and is not
    one of the objects the mission is asked to place."""

    category: str = Field("clutter", max_length=100, description="a name for the logs (no bin)")


class RandomBolts(_Strict):
    count: StrictInt = Field(4, ge=1, le=12)
    categories: tuple[str, ...] = Field(tuple(CATEGORIES), min_length=1, max_length=len(CATEGORIES))
    placement: Literal["upright", "horizontal", "mixed"] = "mixed"
    region_m: tuple[tuple[Coordinate, Coordinate], tuple[Coordinate, Coordinate]] = Field(
        ((0.40, 0.62), (-0.14, 0.14)), description="(x min, x max), (y min, y max)"
    )
    min_spacing_m: StrictFloat = Field(0.09, gt=0, le=1)

    @model_validator(mode="after")
    def _region_is_a_box(self) -> RandomBolts:
        if any(lo >= hi for lo, hi in self.region_m):
            raise ValueError("region_m: each (min, max) must have min < max")
        return self

    def problems(self) -> list[str]:
        (x0, x1), (y0, y1) = self.region_m
        out = []
        if not (_on_table((x0, y0)) and _on_table((x1, y1))):
            out.append(f"scenario.random_bolts.region_m: must lie on the table (x {TABLE_X_M}, y {TABLE_Y_M})")
        # Random placement (2000 tries a bolt, world.py) fails more and more past a third of
        # the region covered by the spacing discs: 6 in the default region always fit, 7 not always.
        d = self.min_spacing_m
        if self.count * math.pi * d * d / 4 > RANDOM_COVER * (x1 - x0 + d) * (y1 - y0 + d):
            region = [list(r) for r in self.region_m]
            out.append(
                f"scenario.random_bolts: {self.count} bolts {d} m apart do not fit in region_m {region}; "
                "lower count or min_spacing_m, or widen the region"
            )
        return out

    @field_validator("categories")
    @classmethod
    def _known(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [c for c in v if c not in CATEGORIES]
        if bad:
            raise ValueError(f"unknown bolt categories {bad}; categories: {', '.join(CATEGORIES)}")
        return v


class PybulletScenario(_Strict):
    bolts: list[BoltSpec] = Field(default_factory=list, max_length=MAX_OBJECTS)
    random_bolts: RandomBolts | None = None
    parts: list[PartSpec] = Field(default_factory=list, max_length=MAX_OBJECTS)
    clutter: list[ClutterSpec] = Field(default_factory=list, max_length=MAX_OBJECTS)
    failures: list[Failure] = Field(default_factory=list, max_length=MAX_FAILURES)
    gripper_mismatch: StrictFloat = Field(0.03, ge=0, lt=0.5, description="true vs nominal gripper parameters")

    def problems(self, mission: object) -> list[str]:
        bins = getattr(mission, "bins", {})
        sorted_into = {c for b in bins.values() for c in b.categories}
        wanted = [(f"scenario.bolts[{i}].category", b.category) for i, b in enumerate(self.bolts)]
        wanted += [(f"scenario.parts[{i}].category", p.category) for i, p in enumerate(self.parts)]
        if self.random_bolts is not None:
            wanted += [("scenario.random_bolts.categories", c) for c in self.random_bolts.categories]
        out = [
            f"{where}: {cat!r} has no bin (bins take: {', '.join(sorted(sorted_into))})"
            for where, cat in wanted
            if cat not in sorted_into
        ]
        if not self.bolts and not self.parts and self.random_bolts is None:
            out.append("scenario: nothing to pick (give bolts, random_bolts or parts)")
        placed = [(f"scenario.bolts[{i}]", b.position_m) for i, b in enumerate(self.bolts)]
        placed += [(f"scenario.parts[{i}]", p.position_m) for i, p in enumerate(self.parts)]
        placed += [(f"scenario.clutter[{i}]", p.position_m) for i, p in enumerate(self.clutter)]
        out += [
            f"{where}.position_m: {list(xy)} is off the table (x {TABLE_X_M}, y {TABLE_Y_M})"
            for where, xy in placed
            if not _on_table(xy)
        ]
        if self.random_bolts is not None:
            out += self.random_bolts.problems()
        return out


class DepthNoise(_Strict):
    """A D435-like depth error model: σ_z = k·z² (stereo disparity noise), holes on
    specular (metal) surfaces, at grazing angles and at depth edges, and a range gate."""

    k_per_m: StrictFloat = Field(0.0026, ge=0, le=1, description="σ_z = k·z²  (0.08 px subpixel, 50 mm baseline)")
    min_range_m: StrictFloat = Field(0.10, ge=0, le=10)
    max_range_m: StrictFloat = Field(3.0, gt=0, le=20)
    specular_dropout: StrictFloat = Field(0.35, ge=0, le=1, description="fraction of metal pixels without depth")
    grazing_deg: StrictFloat = Field(80.0, gt=0, le=90)
    edge_jump_m: StrictFloat = Field(0.01, gt=0, le=1, description="depth step that invalidates the pixels beside it")

    @model_validator(mode="after")
    def _range(self) -> DepthNoise:
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be below max_range_m")
        return self


class PybulletBackendParams(_Strict):
    gui: bool = False
    physics_hz: StrictFloat = Field(1000.0, ge=240, le=10_000, description="physics steps per second")
    solver_iterations: StrictInt = Field(60, ge=10, le=1000)
    renderer: Literal["tiny", "egl"] = "tiny"
    shadows: bool = Field(False, description="cast shadows (doubles the rendering time)")
    depth_noise: DepthNoise = DepthNoise()
    rgb_noise: StrictFloat = Field(2.0, ge=0, le=255, description="σ of the colour noise, 8-bit levels")
    jpeg_quality: StrictInt | None = Field(
        95, ge=1, le=100, description="colour stream compression; null: lossless PNG"
    )
    depth_unit_m: StrictFloat = Field(
        1e-4, ge=1e-5, le=0.01, description="z16 depth step (D435 default 1 mm; 0.1 mm here)"
    )
    settle_s: StrictFloat = Field(0.5, ge=0, le=60)
    true_force_log: bool = Field(
        False,
        description="log the true grip force at every physics step while the gripper acts (the oracle's "
        "true_force_log, for benchmarks/proprio.py; about 45 µs a step)",
    )
    gripper: Literal["soft", "rigid"] = Field(
        "soft",
        description="soft: the proprioceptive pneumatic gripper of seed 000; rigid: the Panda's own fingers "
        "under position control with a force limit, finger position only (components.contact: finger_position)",
    )
    rigid_speed_m_s: StrictFloat = Field(0.05, gt=0, le=1, description="rigid: finger speed")
    rigid_open_force_n: StrictFloat = Field(20.0, gt=0, le=MAX_FORCE_N, description="rigid: force limit opening")
    # The simulated gripper (true parameters come from the cell's nominal ones and the mismatch).
    pressure_rate_kpa_s: StrictFloat = Field(
        100.0, gt=0, le=MAX_PRESSURE_KPA * 100, description="valve flow limit while filling"
    )
    exhaust_rate_kpa_s: StrictFloat = Field(300.0, gt=0, le=MAX_PRESSURE_KPA * 100)
    pneumatic_time_constant_s: StrictFloat = Field(0.01, gt=0, le=10)
    bellows_length_m: StrictFloat = Field(0.05, gt=0, le=1, description="passive bellows length at rest")
    finger_damping_n_s_per_m: StrictFloat = Field(2.0, ge=0, le=MAX_GAIN)
    finger_friction: StrictFloat = Field(1.0, gt=0, le=10)
    pressure_noise_kpa: StrictFloat = Field(0.2, ge=0, le=100)
    position_noise_m: StrictFloat = Field(2e-5, ge=0, le=0.01)
    arm_position_gain: StrictFloat = Field(0.3, gt=0, le=100)
    arm_velocity_gain: StrictFloat = Field(1.0, gt=0, le=100)
