"""Motion states: start a trajectory on entry, report arrival, stop the arm when halted.

They read like BehaviorTree.CPP's StatefulActionNode: on_entry = onStart,
on_tick = onRunning, on_halt = onHalted (a monitor fired, or the mission aborted).
"""

from __future__ import annotations

from pickfsm.engine import ContextView, Event, EventLike, keys
from pickfsm.protocols import PlanningError
from pickfsm.types import Trajectory

from .services import CellServices, CellState


class _ArmMotion(CellState):
    outcomes: tuple[str, ...] = ("arrived", "unreachable")

    def trajectory(self, ctx: ContextView) -> Trajectory:
        raise NotImplementedError

    def on_entry(self, ctx: ContextView) -> EventLike:
        try:
            traj = self.trajectory(ctx)
        except PlanningError as exc:
            return Event("unreachable", str(exc))
        self.cell.arm.execute(traj)
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        if not self.cell.arm.is_moving():
            return "arrived"
        return None

    def on_halt(self, ctx: ContextView) -> None:
        self.cell.arm.stop()


class FollowSegment(_ArmMotion):
    """Follow one of the five segments of the selected target's plan."""

    outcomes = ("arrived",)
    reads = keys("plan")

    def __init__(self, services: CellServices, segment: str) -> None:
        super().__init__(services)
        self.segment = segment

    def trajectory(self, ctx: ContextView) -> Trajectory:
        if ctx.plan is None:
            raise RuntimeError(f"no plan to follow for segment {self.segment!r}")
        return ctx.plan.segment(self.segment)

    def describe(self) -> str:
        return f"FollowSegment({self.segment})"


class MoveToCamera(_ArmMotion):
    """Reset: back to the image-acquisition pose (joint space)."""

    def trajectory(self, ctx: ContextView) -> Trajectory:
        q = self.cell.arm.joint_state().q
        return self.cell.planner.plan_joint_move(q, self.cell.planner.camera_configuration())


class Retreat(_ArmMotion):
    """First step of a relocation: open the gripper and rise to get a view of the target."""

    outcomes = ("arrived", "unreachable")

    def on_entry(self, ctx: ContextView) -> EventLike:
        self.cell.gripper.open()
        return super().on_entry(ctx)

    def trajectory(self, ctx: ContextView) -> Trajectory:
        q = self.cell.arm.joint_state().q
        return self.cell.planner.plan_retreat(q, self.cell.config.monitors.relocate_view_height_m)
