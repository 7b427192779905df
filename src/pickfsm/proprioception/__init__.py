"""Proprioception of the soft gripper: its model, the fingertip force, contact and contact loss."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pickfsm.registry import Registry


def _quasistatic(params: Any, build: Any) -> Any:
    from .contact import QuasiStaticContactEstimator

    return QuasiStaticContactEstimator(params, build.mission.cell.gripper)


def _momentum_observer(params: Any, build: Any) -> Any:
    from .observer import MomentumObserverEstimator

    return MomentumObserverEstimator(params, build.mission.cell.gripper)


def register(registry: Registry) -> None:
    """The contact estimators (the `pickfsm` entry point `proprioception`)."""
    from .contact import ContactThresholds
    from .observer import MomentumObserverParams

    registry.add(
        "contact_estimator",
        "quasistatic",
        _quasistatic,
        ContactThresholds,
        "F_g from the static gripper balance; contact (eq. 11) and loss (eq. 12)",
    )
    registry.add(
        "contact_estimator",
        "momentum_observer",
        _momentum_observer,
        MomentumObserverParams,
        "F_g from the generalized momentum observer (eq. 8–9); contact (eq. 11), loss (eq. 12)",
    )
