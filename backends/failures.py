"""The failure vocabulary of the simulated backends, and the phase watcher that times it.

Failures are scripted against the phases the *world* observes from the
commands it receives, never against the controller's states: an arm motion
that ends near an object while the gripper is open and empty is an approach,
a close command starts a grasp, an arm motion while holding is a transport.
`attempt` counts occurrences of that phase over the whole mission, from 1;
with `category` set, only the occurrences on objects of that category count.
Each backend applies them as physically as it can: `FailureScript` holds a
mission's failures and decides when each is due; the world (a `ScriptedWorld`)
supplies one handler per kind it simulates.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, StrictFloat, StrictInt, field_validator

from pickfsm.params import MAX_DURATION_S, Offset, Params, SignedForce

MAX_ATTEMPT = 1000
MAX_FAILURES = 100  # scripted failures in one mission

# An object a two-finger gripper can take: each extent in (0, 0.5] m.
ObjectSize = Annotated[float, Strict(), Field(gt=0, le=0.5)]


class _Strict(Params):
    @field_validator("message", "category", check_fields=False)
    @classmethod
    def _one_printable_line(cls, v: str | None) -> str | None:
        # Messages end up in summaries printed on a terminal.
        if v is not None and (not v.isprintable() or len(v) > 200):
            raise ValueError("must be one line of at most 200 printable characters")
        return v


def _attempt() -> Any:
    return Field(1, ge=1, le=MAX_ATTEMPT, description="the how-many-th occurrence of the phase")


def _delay(default: float) -> Any:
    return Field(default, ge=0, le=MAX_DURATION_S)


def _when() -> Any:
    return Field(ge=0, le=MAX_DURATION_S, description="sim time, s")


def _lasting(default: float | None = None) -> Any:
    return Field(default, gt=0, le=MAX_DURATION_S) if default is not None else Field(gt=0, le=MAX_DURATION_S)


class Displace(_Strict):
    """Target pushed while the gripper approaches (phase 1): a small push is 'moved',
    a push out of the close-range view is 'lost'."""

    kind: Literal["displace"]
    attempt: StrictInt = _attempt()
    category: str | None = Field(None, description="count only phases on objects of this category")
    after_s: StrictFloat = _delay(0.3)
    offset_m: tuple[Offset, Offset] = (0.03, 0.0)


class SqueezeOut(_Strict):
    """The object slides out between the closing fingers: full closure, no contact."""

    kind: Literal["squeeze_out"]
    attempt: StrictInt = _attempt()
    category: str | None = Field(None, description="count only phases on objects of this category")
    offset_m: tuple[Offset, Offset] = (0.0, 0.03)


class PopOut(_Strict):
    """Pinched, then popped away `after_s` after contact (seed 000 Fig. 10B).

    With `over_s` > 0 it slides out gradually instead: the force fades and the
    object drifts over that time, too slowly for the contact-loss test, so only
    the fused visual-proprioceptive check (eq. 13–16) catches it."""

    kind: Literal["pop_out"]
    attempt: StrictInt = _attempt()
    category: str | None = Field(None, description="count only phases on objects of this category")
    after_s: StrictFloat = _delay(0.12)
    over_s: StrictFloat = _delay(0.0)
    offset_m: tuple[Offset, Offset] = (0.04, 0.0)


class Drop(_Strict):
    """The held object falls during the `attempt`-th transport (an external knock)."""

    kind: Literal["drop"]
    attempt: StrictInt = _attempt()
    category: str | None = Field(None, description="count only phases on objects of this category")
    after_s: StrictFloat = _delay(0.5)


class CameraDropout(_Strict):
    kind: Literal["camera_dropout"]
    start_s: StrictFloat = _when()
    duration_s: StrictFloat = _lasting()


class ProprioNaN(_Strict):
    kind: Literal["proprio_nan"]
    start_s: StrictFloat = _when()
    duration_s: StrictFloat = _lasting()


class ArmFault(_Strict):
    kind: Literal["arm_fault"]
    at_s: StrictFloat = _when()
    message: str = "joint 3 over-current"


class DeviceError(_Strict):
    """A driver call that raises once, at its first use after `at_s`."""

    kind: Literal["device_error"]
    at_s: StrictFloat = _when()
    device: Literal["camera", "proprio", "arm", "gripper"]
    message: str = "driver error"


class Disturbance(_Strict):
    """An external push on the object nearest the tool, at a time (a collision, a knock)."""

    kind: Literal["disturbance"]
    at_s: StrictFloat = _when()
    force_n: tuple[SignedForce, SignedForce, SignedForce] = (0.0, 0.0, -20.0)
    duration_s: StrictFloat = _lasting(0.05)


Failure = Annotated[
    Displace | SqueezeOut | PopOut | Drop | CameraDropout | ProprioNaN | ArmFault | DeviceError | Disturbance,
    Field(discriminator="kind"),
]


@dataclass
class PhaseWatcher:
    """Counts the phases the world sees (overall and per object category) and
    remembers when the current one began and on what."""

    approach_t0: float = -1.0
    approach_obj: Any = None
    transport_t0: float = -1.0
    fired: set[int] = field(default_factory=set)
    counts: dict[str, dict[str | None, int]] = field(
        default_factory=lambda: {"approach": {}, "grasp": {}, "transport": {}}
    )
    current: dict[str, str | None] = field(default_factory=dict)

    def _count(self, phase: str, category: str | None) -> None:
        for key in {None, category}:  # every occurrence, and the category's (once if it has none)
            self.counts[phase][key] = self.counts[phase].get(key, 0) + 1
        self.current[phase] = category

    def approach(self, obj: Any, t: float, category: str | None = None) -> None:
        """An arm motion towards `obj` with the gripper open and empty (None: something else)."""
        if obj is None:
            self.approach_t0, self.approach_obj = -1.0, None
        elif self.approach_obj is not obj or self.approach_t0 < 0:
            self._count("approach", category)
            self.approach_t0, self.approach_obj = t, obj

    def grasp(self, category: str | None = None) -> None:
        self.approach_t0, self.approach_obj = -1.0, None
        self._count("grasp", category)

    def transport(self, t: float, category: str | None = None) -> bool:
        """An arm motion while holding; True when it starts a new transport."""
        if self.transport_t0 >= 0:
            return False
        self._count("transport", category)
        self.transport_t0 = t
        return True

    def released(self) -> None:
        self.transport_t0 = -1.0

    def is_attempt(self, phase: str, failure: Any) -> bool:
        """The current `phase` is the failure's `attempt`-th (on its category, if it names one)."""
        category = getattr(failure, "category", None)
        if category is not None and self.current.get(phase) != category:
            return False
        return self.counts[phase].get(category, 0) == failure.attempt

    def in_approach(self, failure: Any) -> bool:
        return self.approach_t0 >= 0 and self.approach_obj is not None and self.is_attempt("approach", failure)

    def in_transport(self, failure: Any) -> bool:
        return self.transport_t0 >= 0 and self.is_attempt("transport", failure)


# A world's handler of one failure kind: applies the failure if it is due now; True when it did.
Handler = Callable[[Any], bool]


class FailureScript:
    """One mission's failures, what has fired of them, and the phases that time them.

    Failures timed by the world's phases and by sim time go to the world's
    handler for their kind (`apply`, once a tick; `fire_first`, at the moment a
    phase allows it); the windows (camera dropout, NaN samples) and the driver
    errors are the same for every world and are decided here."""

    def __init__(self, failures: Iterable[Any]) -> None:
        self.failures = list(failures)
        self.watch = PhaseWatcher()
        # Each raises once: at the first use of its device from its time on.
        self.pending_errors = {i: f for i, f in enumerate(self.failures) if isinstance(f, DeviceError)}

    def apply(self, handlers: Mapping[type, Handler]) -> None:
        """Offer each failure not fired yet to the handler of its kind (in scenario order)."""
        for i, f in enumerate(self.failures):
            handler = handlers.get(type(f))
            if handler is not None and i not in self.watch.fired and handler(f):
                self.watch.fired.add(i)

    def fire_first(self, kind: type, phase: str) -> Any:
        """The first failure of `kind` not fired yet whose attempt the current `phase` is, now fired (or None)."""
        for i, f in enumerate(self.failures):
            if isinstance(f, kind) and i not in self.watch.fired and self.watch.is_attempt(phase, f):
                self.watch.fired.add(i)
                return f
        return None

    def raise_if_due(self, device: str, t: float) -> None:
        for i, f in list(self.pending_errors.items()):
            if f.device == device and t >= f.at_s:
                del self.pending_errors[i]
                raise RuntimeError(f"{device}: {f.message}")

    def in_camera_dropout(self, t: float) -> bool:
        return any(isinstance(f, CameraDropout) and f.start_s <= t < f.start_s + f.duration_s for f in self.failures)

    def blank_proprio(self, samples: np.ndarray) -> None:
        """NaN the readings (not the stamps) of the (t, P1, P2, x_f) rows that fall in a dropout, in place."""
        t = samples[:, 0]
        for f in self.failures:
            if isinstance(f, ProprioNaN):
                samples[(t >= f.start_s) & (t < f.start_s + f.duration_s), 1:] = np.nan


class ScriptedWorld:
    """What every simulated world shares: its failure script, and the arm fault that stops its arm."""

    t: float

    def __init__(self, failures: Iterable[Any]) -> None:
        self.script = FailureScript(failures)
        # The script's parts, under the names the worlds have always had.
        self.failures, self.watch = self.script.failures, self.script.watch
        self.pending_errors = self.script.pending_errors
        self.arm_fault: str | None = None  # from the fault on, the arm ignores commands and reports it

    def stop(self) -> None:
        raise NotImplementedError

    def raise_if_due(self, device: str) -> None:
        """A driver error of `device` due now raises (once)."""
        self.script.raise_if_due(device, self.t)

    def in_camera_dropout(self) -> bool:
        return self.script.in_camera_dropout(self.t)

    def _on_arm_fault(self, f: ArmFault) -> bool:
        if self.t < f.at_s:
            return False
        self.arm_fault = f.message
        self.stop()
        return True
