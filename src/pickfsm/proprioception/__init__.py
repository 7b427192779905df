"""Proprioception of the soft gripper: its model, the fingertip force, contact and contact loss."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pickfsm.registry import Registry


def register(registry: Registry) -> None:
    """The contact estimators (the `pickfsm` entry point `proprioception`), each on the cell's gripper model."""
    from .contact import ContactThresholds, QuasiStaticContactEstimator
    from .finger_position import FingerPositionContact, FingerPositionParams
    from .observer import MomentumObserverEstimator, MomentumObserverParams

    registry.add(
        "contact_estimator",
        "quasistatic",
        lambda params, build: QuasiStaticContactEstimator(params, build.mission.cell.gripper),
        ContactThresholds,
        "F_g from the static gripper balance; contact (eq. 11) and loss (eq. 12)",
    )
    registry.add(
        "contact_estimator",
        "finger_position",
        lambda params, build: FingerPositionContact(params, build.mission.cell.gripper),
        FingerPositionParams,
        "a gripper without proprioception: contact when the fingers rest open; no force (rigid gripper)",
    )
    registry.add(
        "contact_estimator",
        "momentum_observer",
        lambda params, build: MomentumObserverEstimator(params, build.mission.cell.gripper),
        MomentumObserverParams,
        "F_g from the generalized momentum observer (eq. 8–9); contact (eq. 11), loss (eq. 12)",
    )
