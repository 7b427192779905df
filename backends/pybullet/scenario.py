"""What the simulated cell holds (bolts, other parts) and how it is simulated."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from pickfsm.backends.failures import Failure

from .bolts import CATEGORIES


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BoltSpec(_Strict):
    category: str
    position_m: tuple[float, float]
    yaw_rad: float = 0.0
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
    category: str = Field(description="the bin category it is sorted into")
    position_m: tuple[float, float]
    yaw_rad: float = 0.0
    size_m: tuple[float, float, float] = Field((0.05, 0.03, 0.03), description="x, y, z (cylinder: d, d, h)")
    mass_kg: float = Field(0.1, gt=0)
    friction: float = Field(0.6, gt=0)
    stiffness_n_per_m: float = Field(600.0, gt=0, description="soft only: contact stiffness")
    damping_n_s_per_m: float = Field(20.0, ge=0, description="soft only: contact damping")


class RandomBolts(_Strict):
    count: int = Field(4, ge=1, le=12)
    categories: tuple[str, ...] = tuple(CATEGORIES)
    placement: Literal["upright", "horizontal", "mixed"] = "mixed"
    region_m: tuple[tuple[float, float], tuple[float, float]] = ((0.40, 0.62), (-0.14, 0.14))
    min_spacing_m: float = Field(0.09, gt=0)

    @field_validator("categories")
    @classmethod
    def _known(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        bad = [c for c in v if c not in CATEGORIES]
        if bad:
            raise ValueError(f"unknown bolt categories {bad}; categories: {', '.join(CATEGORIES)}")
        return v


class PybulletScenario(_Strict):
    bolts: list[BoltSpec] = Field(default_factory=list)
    random_bolts: RandomBolts | None = None
    parts: list[PartSpec] = Field(default_factory=list)
    failures: list[Failure] = Field(default_factory=list)
    gripper_mismatch: float = Field(0.03, ge=0, lt=0.5, description="true vs nominal gripper parameters")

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
        return out


class DepthNoise(_Strict):
    """A D435-like depth error model: σ_z = k·z² (stereo disparity noise), holes on
    specular (metal) surfaces, at grazing angles and at depth edges, and a range gate."""

    k_per_m: float = Field(0.0026, ge=0, description="σ_z = k·z²  (0.08 px subpixel, 50 mm baseline)")
    min_range_m: float = Field(0.10, ge=0)
    max_range_m: float = Field(3.0, gt=0)
    specular_dropout: float = Field(0.35, ge=0, le=1, description="fraction of metal pixels without depth")
    grazing_deg: float = Field(80.0, gt=0, le=90)
    edge_jump_m: float = Field(0.01, gt=0, description="depth step that invalidates the pixels beside it")


class PybulletBackendParams(_Strict):
    gui: bool = False
    physics_hz: float = Field(1000.0, ge=240)
    solver_iterations: int = Field(60, ge=10)
    renderer: Literal["tiny", "egl"] = "tiny"
    shadows: bool = Field(False, description="cast shadows (doubles the rendering time)")
    depth_noise: DepthNoise = DepthNoise()
    rgb_noise: float = Field(2.0, ge=0, description="σ of the colour noise, 8-bit levels")
    jpeg_quality: int | None = Field(95, ge=1, le=100, description="colour stream compression; null: lossless PNG")
    depth_unit_m: float = Field(1e-4, gt=0, description="z16 depth step (D435 default 1 mm; 0.1 mm here)")
    settle_s: float = Field(0.5, ge=0)
    # The simulated gripper (true parameters come from the cell's nominal ones and the mismatch).
    pressure_rate_kpa_s: float = Field(100.0, gt=0, description="valve flow limit while filling")
    exhaust_rate_kpa_s: float = Field(300.0, gt=0)
    pneumatic_time_constant_s: float = Field(0.01, gt=0)
    bellows_length_m: float = Field(0.05, gt=0, description="passive bellows length at rest")
    finger_damping_n_s_per_m: float = Field(2.0, ge=0)
    finger_friction: float = Field(1.0, gt=0)
    pressure_noise_kpa: float = Field(0.2, ge=0)
    position_noise_m: float = Field(2e-5, ge=0)
    arm_position_gain: float = Field(0.3, gt=0)
    arm_velocity_gain: float = Field(1.0, gt=0)
