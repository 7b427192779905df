"""What a fake cell holds and what goes wrong in it, as read from a mission's `scenario`.

Failures are scripted against the phases the fake world itself observes from
the commands it receives (an arm motion towards an object with an empty open
gripper is an approach; a close command starts a grasp; an arm motion while
holding is a transport), never against the controller's states. `attempt`
counts occurrences of that phase over the whole mission, from 1.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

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


class Displace(_Strict):
    """Target pushed while the gripper approaches (phase 1): a small push is 'moved',
    a push out of the close-range view is 'lost'."""

    kind: Literal["displace"]
    attempt: int = Field(1, ge=1)
    after_s: float = Field(0.3, ge=0)
    offset_m: tuple[float, float] = (0.03, 0.0)


class SqueezeOut(_Strict):
    """The object slides out between the closing fingers: full closure, no contact."""

    kind: Literal["squeeze_out"]
    attempt: int = Field(1, ge=1)
    offset_m: tuple[float, float] = (0.0, 0.03)


class PopOut(_Strict):
    """Pinched, then popped away `after_s` after contact (seed 000 Fig. 10B).

    With `over_s` > 0 it slides out gradually instead: the force fades and the
    object drifts over that time, too slowly for the contact-loss test, so only
    the fused visual-proprioceptive check (eq. 13–16) catches it."""

    kind: Literal["pop_out"]
    attempt: int = Field(1, ge=1)
    after_s: float = Field(0.12, ge=0)
    over_s: float = Field(0.0, ge=0)
    offset_m: tuple[float, float] = (0.04, 0.0)


class Drop(_Strict):
    """The held object falls during the `attempt`-th transport (an external knock)."""

    kind: Literal["drop"]
    attempt: int = Field(1, ge=1)
    after_s: float = Field(0.5, ge=0)


class CameraDropout(_Strict):
    kind: Literal["camera_dropout"]
    start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)


class ProprioNaN(_Strict):
    kind: Literal["proprio_nan"]
    start_s: float = Field(ge=0)
    duration_s: float = Field(gt=0)


class ArmFault(_Strict):
    kind: Literal["arm_fault"]
    at_s: float = Field(ge=0)
    message: str = "joint 3 over-current"


class DeviceError(_Strict):
    """A driver call that raises once, at its first use after `at_s`."""

    kind: Literal["device_error"]
    at_s: float = Field(ge=0)
    device: Literal["camera", "proprio", "arm", "gripper"]
    message: str = "driver error"


Failure = Annotated[
    Displace | SqueezeOut | PopOut | Drop | CameraDropout | ProprioNaN | ArmFault | DeviceError,
    Field(discriminator="kind"),
]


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
        return [
            f"scenario.objects[{i}].category: {o.category!r} has no bin "
            f"(bins take: {', '.join(sorted(sorted_into))})"
            for i, o in enumerate(self.objects)
            if o.category not in sorted_into
        ]


class FakeBackendParams(_Strict):
    proprio_rate_hz: float = Field(1000.0, gt=0)
    closing_speed_rad_s: float = Field(1.2, gt=0, description="finger link speed when closing freely")
    force_time_constant_s: float = Field(0.05, gt=0, description="rise of the grip force after contact")
    damping_n_m_s: float = Field(0.01, ge=0, description="link damping (seen as force in free motion)")
    pneumatic_time_constant_s: float = Field(0.005, gt=0, description="lag of the bellows pressure")
    pressure_noise_kpa: float = Field(0.2, ge=0)
    position_noise_m: float = Field(2e-5, ge=0)
    bin_half_size_m: float = Field(0.12, gt=0)


__all__ = ["FakeBackendParams", "FakeObject", "FakeScenario", "NoParams"]
