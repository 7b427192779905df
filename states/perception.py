"""Seeing: survey the scene, select a target, watch it (phase 1), find it again."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickfsm.engine import ContextView, Event, EventLike, keys
from pickfsm.perception.projection import anchor_point, displacement_m
from pickfsm.types import Frame

from .services import CellServices, CellState


def look(cell: CellServices, ctx: ContextView) -> Frame | None:
    """Take the camera's latest frame into the context (None: it gave none this time)."""
    frame = cell.camera.capture()
    if frame is not None:
        ctx.frame = frame
    return frame


def fresh_frame(cell: CellServices, ctx: ContextView, since: float) -> Frame | None:
    """The latest frame if it was taken at or after `since` (the camera pose must be current)."""
    frame = look(cell, ctx)
    if frame is None or frame.stamp < since:
        return None
    return frame


@dataclass
class LookData:
    since: float = 0.0  # when the state was entered: older frames were taken elsewhere


class _FreshLook(CellState):
    """Detect once, in the first frame taken after entry (so the camera is where it should be)."""

    writes = keys("frame", "candidates")
    scratch = LookData

    def on_entry(self, ctx: ContextView) -> EventLike:
        ctx.local.since = ctx.now
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        frame = fresh_frame(self.cell, ctx, ctx.local.since)
        if frame is None:
            return None
        detections = self.cell.detector.detect(frame)
        ctx.candidates = self.cell.pose.estimate(frame, detections)
        return self.looked(ctx, len(detections))

    def looked(self, ctx: ContextView, detections: int) -> EventLike:
        raise NotImplementedError


class Survey(_FreshLook):
    """Detect candidates from the camera pose: class, box, score, 3D grasp pose."""

    outcomes = ("surveyed",)

    def looked(self, ctx: ContextView, detections: int) -> EventLike:
        return Event("surveyed", f"{detections} detections, {len(ctx.candidates)} with a 3D pose")


class Select(CellState):
    """Pick the next target: argmin J_i over the feasible candidates (or a baseline rule)."""

    outcomes = ("selected", "none_left")
    reads = keys("candidates", "placed")
    writes = keys("target", "plan", "last_position", "cycle_start_s", "attempts")

    def on_entry(self, ctx: ContextView) -> EventLike:
        wanted = self.cell.config.limits.max_objects
        if wanted is not None and len(ctx.placed) >= wanted:
            return Event("none_left", f"{len(ctx.placed)} objects placed: limits.max_objects")
        q = self.cell.arm.joint_state().q
        feasible, plans, rejected = self.cell.plan_feasible(q, ctx.candidates)
        neighbours = np.array([c.position_base for c in ctx.candidates]).reshape(-1, 3)
        i = self.cell.selector.select(feasible, plans, neighbours)
        if i is None:
            why = f"{len(ctx.candidates)} candidates, none feasible"
            return Event("none_left", why + (": " + "; ".join(rejected) if rejected else ""))
        target = feasible[i]
        ctx.target, ctx.plan = target, plans[i]
        ctx.last_position = np.asarray(target.position_base, dtype=float)
        if ctx.cycle_start_s is None:
            ctx.cycle_start_s = ctx.now
        ctx.attempts = ctx.attempts + 1
        return Event(
            "selected", f"#{target.id} {target.category} (score {target.score:.2f}) of {len(feasible)} feasible"
        )


@dataclass
class WatchData:
    seq: int = -1  # the last frame looked at
    lost: int = 0  # frames in a row the tracker lost the target
    no_frame_since: float = 0.0
    anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the target's 3D point, base frame


@dataclass
class FrameSeen:
    seq: int = -1


class TargetWatch(CellState):
    """Phase 1: while approaching, has the target moved, or is it lost?

    The camera moves with the hand, so the tracked box is compared with where
    the target *should* appear now. The anchor is the 3D point seen at the
    centre of the initial box, at the target's depth (the point on that
    pixel's ray closest to the target's grasp point); each frame it is
    projected through the frame's camera pose, and the gap to the tracked
    box centre is turned into metres at the anchor's depth and compared with
    `monitors.moved_m`. While the tracker reports the target occluded its box
    is a guess, and no decision is taken from it.
    """

    outcomes = ("moved", "lost")
    reads = keys("target")
    writes = keys("frame", "track")
    scratch = WatchData

    def on_entry(self, ctx: ContextView) -> EventLike:
        frame, target, data = ctx.frame, ctx.target, ctx.local
        data.no_frame_since = ctx.now
        if frame is None or target is None:
            return Event("lost", "no frame to start tracking from")
        self.cell.tracker.init(frame.rgb, target.detection.box)
        anchor = anchor_point(frame, target.detection.box, np.asarray(target.position_base, float))
        data.anchor = tuple(float(v) for v in anchor)
        data.seq = frame.seq
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        mon, data = self.cell.config.monitors, ctx.local
        frame = look(self.cell, ctx)
        if frame is None or frame.seq == data.seq:
            if ctx.now - data.no_frame_since > mon.survey_timeout_s:
                return Event("lost", f"no camera frame for {mon.survey_timeout_s} s")
            return None
        data.seq = frame.seq
        data.no_frame_since = ctx.now
        res = self.cell.tracker.update(frame.rgb)
        ctx.track = res
        if res.lost or res.box is None:
            data.lost += 1
            if data.lost >= mon.lost_frames:
                return Event("lost", f"tracker lost the target for {data.lost} frames (PSR {res.psr:.1f})")
            return None
        data.lost = 0
        if res.occluded:
            return None
        moved = displacement_m(frame, np.asarray(data.anchor), res.box)
        if moved is not None and moved > mon.moved_m:
            return Event(
                "moved",
                f"target {1000 * moved:.0f} mm from where it was detected "
                f"(> {1000 * mon.moved_m:.0f} mm, PSR {res.psr:.1f})",
            )
        return None


class GraspWatch(CellState):
    """Keeps the tracker on the target while the fingers close (the visual cue of phase 2)."""

    writes = keys("frame", "track")
    scratch = FrameSeen

    def on_tick(self, ctx: ContextView) -> EventLike:
        frame = look(self.cell, ctx)
        if frame is not None and frame.seq != ctx.local.seq:
            ctx.local.seq = frame.seq
            ctx.track = self.cell.tracker.update(frame.rgb)
        return None


class Redetect(_FreshLook):
    """Relocation: look again near where the target was; found -> approach it again."""

    outcomes = ("found", "not_found")
    writes = keys("frame", "candidates", "target", "plan", "attempts", "last_position")

    def looked(self, ctx: ContextView, detections: int) -> EventLike:
        radius = self.cell.config.monitors.relocate_radius_m
        last = ctx.last_position
        near = [
            c for c in ctx.candidates if last is not None and np.linalg.norm((c.position_base - last)[:2]) <= radius
        ]
        if not near:
            return Event(
                "not_found",
                f"nothing within {1000 * radius:.0f} mm of the last position ({detections} detections in view)",
            )
        q = self.cell.arm.joint_state().q
        near.sort(key=lambda c: float(np.linalg.norm((c.position_base - last)[:2])))
        feasible, plans, rejected = self.cell.plan_feasible(q, near, ctx.candidates)
        if not feasible:
            return Event("not_found", "found again but not graspable: " + "; ".join(rejected))
        ctx.target, ctx.plan = feasible[0], plans[0]
        ctx.attempts = ctx.attempts + 1
        ctx.last_position = np.asarray(feasible[0].position_base, dtype=float)
        gap = float(np.linalg.norm((feasible[0].position_base - last)[:2]))
        return Event("found", f"{feasible[0].category} {1000 * gap:.0f} mm from its last position")
