"""Proprioception of the soft gripper: its model, the fingertip force, contact and contact loss."""

from __future__ import annotations

from typing import Any


def _momentum_observer(params: Any, build: Any) -> Any:
    from pickfsm.proprioception.observer import MomentumObserverEstimator

    return MomentumObserverEstimator(params, build.mission.cell.gripper)


def register(registry: Any) -> None:
    """The proprioception components: the momentum-observer contact estimator."""
    from pickfsm.proprioception.observer import MomentumObserverParams

    registry.add(
        "contact_estimator",
        "momentum_observer",
        _momentum_observer,
        MomentumObserverParams,
        "F_g from the generalized momentum observer (eq. 8–9); contact (eq. 11), loss (eq. 12)",
    )
