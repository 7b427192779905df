"""What a fake cell holds and what goes wrong in it, as read from a mission's `scenario`.

The failure vocabulary is shared with the other simulated backends (`backends/failures.py`).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from pickfsm.backends.failures import Failure
from pickfsm.registry import NoParams


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FakeObject(_Strict):
    category: str
    position_m: tuple[float, float]
    yaw_rad: float = 0.0
    size_m: tuple[float, float, float] = Field(
        (0.04, 0.012, 0.012), description="length, width (what the fingers close on), height"
    )
    score: float = Field(0.9, ge=0, le=1, description="detector confidence for it")
    hold_force_n: float = Field(1.0, ge=0, description="grip force below which it slips when lifted")
    soft: bool = False
    stiffness_n_per_m: float = Field(400.0, gt=0, description="contact stiffness of a soft object")


UNSUPPORTED = ("disturbance",)


class FakeScenario(_Strict):
    objects: list[FakeObject] = Field(min_length=1)
    failures: list[Failure] = Field(default_factory=list)
    gripper_mismatch: float = Field(
        0.03, ge=0, lt=0.5, description="relative error of the nominal gripper model"
    )
    detection_noise_px: float = Field(0.5, ge=0)

    def problems(self, mission: object) -> list[str]:
        bins = getattr(mission, "bins", {})
        sorted_into = {c for b in bins.values() for c in b.categories}
        out = [
            f"scenario.objects[{i}].category: {o.category!r} has no bin "
            f"(bins take: {', '.join(sorted(sorted_into))})"
            for i, o in enumerate(self.objects)
            if o.category not in sorted_into
        ]
        out += [
            f"scenario.failures[{i}].kind: {f.kind!r} is not simulated by the fake backend "
            "(use drop or displace)"
            for i, f in enumerate(self.failures)
            if f.kind in UNSUPPORTED
        ]
        return out


class FakeBackendParams(_Strict):
    proprio_rate_hz: float = Field(1000.0, gt=0)
    closing_speed_rad_s: float = Field(1.2, gt=0, description="finger link speed when closing freely")
    force_time_constant_s: float = Field(0.05, gt=0, description="rise of the grip force after contact")
    damping_n_m_s: float = Field(0.01, ge=0, description="link damping (seen as force in free motion)")
    pneumatic_time_constant_s: float = Field(0.005, gt=0, description="lag of the bellows pressure")
    pressure_noise_kpa: float = Field(0.2, ge=0)
    position_noise_m: float = Field(2e-5, ge=0)


__all__ = ["FakeBackendParams", "FakeObject", "FakeScenario", "NoParams"]
