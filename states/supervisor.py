"""The Cell's own behaviour (sensing and the arm watchdog), the safe stop, and transition actions."""

from __future__ import annotations

from pickfsm.engine import Action, ContextView, Event, EventLike, action, keys

from .services import CellServices, CellState


class CellSupervisor(CellState):
    """Runs first every tick (outermost state): the arm watchdog and proprioception.

    The contact estimator sees every proprioceptive sample, whatever state is
    active, so its history is continuous; its latest reading goes into the
    context. (Frames are taken by the states that look: rendering or
    transferring images costs.) An arm that reports a fault raises `arm_fault`.
    """

    outcomes = ("arm_fault",)
    writes = keys("contact")

    def on_tick(self, ctx: ContextView) -> EventLike:
        fault = self.cell.arm.joint_state().fault
        if fault:
            return Event("arm_fault", fault)
        ctx.contact = self.cell.contact.update(self.cell.proprio.read())
        return None


class SafeStop(CellState):
    """Aborted: stop the arm where it is. The gripper keeps its grip (opening could drop a part)."""

    def on_entry(self, ctx: ContextView) -> EventLike:
        self.cell.arm.stop()
        return None


def raise_grasp_force(services: CellServices) -> Action:
    """Pick-up failure: retry with a firmer grip (seed 000 §4.3.3: 4 N, then 8 N)."""
    policy = services.config.grasp

    @action(reads=["grasp_force_n"], writes=["grasp_force_n"])
    def raise_force(ctx: ContextView) -> None:
        ctx.grasp_force_n = min(ctx.grasp_force_n + policy.force_step_n, policy.max_force_n)

    return raise_force


def next_object(services: CellServices) -> Action:
    """After a placement: the next object starts again from the initial force."""
    policy = services.config.grasp

    @action(writes=["grasp_force_n", "target", "cycle_start_s", "attempts"])
    def reset(ctx: ContextView) -> None:
        ctx.grasp_force_n = policy.initial_force_n
        ctx.target = None
        ctx.cycle_start_s = None
        ctx.attempts = 0

    return reset
