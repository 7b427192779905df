"""What a fake cell holds and what goes wrong in it, as read from a mission's `scenario`.

The failure vocabulary is shared with the other simulated backends (`backends/failures.py`).
"""

from __future__ import annotations

from pydantic import Field, StrictFloat

from pickfsm.backends.failures import MAX_FAILURES, Failure, ObjectSize
from pickfsm.params import MAX_ANGLE_RAD, MAX_FORCE_N, MAX_GAIN, Coordinate, Params
from pickfsm.registry import NoParams

MAX_OBJECTS = 200

_Strict = Params


class FakeObject(_Strict):
    category: str = Field(max_length=100)
    position_m: tuple[Coordinate, Coordinate]
    yaw_rad: StrictFloat = Field(0.0, ge=-MAX_ANGLE_RAD, le=MAX_ANGLE_RAD)
    size_m: tuple[ObjectSize, ObjectSize, ObjectSize] = Field(
        (0.04, 0.012, 0.012), description="length, width (what the fingers close on), height"
    )
    score: StrictFloat = Field(0.9, ge=0, le=1, description="detector confidence for it")
    hold_force_n: StrictFloat = Field(
        1.0, ge=0, le=MAX_FORCE_N, description="grip force below which it slips when lifted"
    )
    soft: bool = False
    stiffness_n_per_m: StrictFloat = Field(400.0, gt=0, le=MAX_GAIN, description="contact stiffness of a soft object")


UNSUPPORTED = ("disturbance",)


class FakeScenario(_Strict):
    objects: list[FakeObject] = Field(min_length=1, max_length=MAX_OBJECTS)
    failures: list[Failure] = Field(default_factory=list, max_length=MAX_FAILURES)
    gripper_mismatch: StrictFloat = Field(0.03, ge=0, lt=0.5, description="relative error of the nominal gripper model")
    detection_noise_px: StrictFloat = Field(0.5, ge=0, le=100)

    def problems(self, mission: object) -> list[str]:
        bins = getattr(mission, "bins", {})
        sorted_into = {c for b in bins.values() for c in b.categories}
        out = [
            f"scenario.objects[{i}].category: {o.category!r} has no bin (bins take: {', '.join(sorted(sorted_into))})"
            for i, o in enumerate(self.objects)
            if o.category not in sorted_into
        ]
        camera_q = getattr(getattr(getattr(mission, "cell", None), "robot", None), "camera_q", None)
        if camera_q is not None and len(camera_q) != 4:
            out.append(f"cell.robot.camera_q: the fake gantry has 4 joints (x, y, z, yaw), got {len(camera_q)}")
        out += [
            f"scenario.failures[{i}].kind: {f.kind!r} is not simulated by the fake backend (use drop or displace)"
            for i, f in enumerate(self.failures)
            if f.kind in UNSUPPORTED
        ]
        return out


class FakeBackendParams(_Strict):
    proprio_rate_hz: StrictFloat = Field(1000.0, ge=10, le=20_000, description="P1, P2, x_f samples per second")
    closing_speed_rad_s: StrictFloat = Field(1.2, gt=0, le=100, description="finger link speed when closing freely")
    force_time_constant_s: StrictFloat = Field(0.05, gt=0, le=10, description="rise of the grip force after contact")
    damping_n_m_s: StrictFloat = Field(0.01, ge=0, le=10, description="link damping (seen as force in free motion)")
    pneumatic_time_constant_s: StrictFloat = Field(0.005, gt=0, le=10, description="lag of the bellows pressure")
    pressure_noise_kpa: StrictFloat = Field(0.2, ge=0, le=100)
    position_noise_m: StrictFloat = Field(2e-5, ge=0, le=0.01)


__all__ = ["FakeBackendParams", "FakeObject", "FakeScenario", "NoParams"]
