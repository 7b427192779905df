"""Touching: close and detect contact, verify the grasp (phase 2), hold it (phase 3), release.

Every decision here is taken from the contact estimator's reading, which the
Cell supervisor refreshes each tick from the gripper's pressures and finger
position. A reading that is not `valid` (all samples NaN, or none) is never
decided on: the state waits, and its timeout is the safe way out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pickfsm.engine import ContextView, Event, EventLike, keys
from pickfsm.types import ContactReading, PlacedRecord, box_center

from .services import CellState


def grasp_reading(ctx: ContextView) -> ContactReading | None:
    """The latest reading if it can be decided on, with F_max kept up to date."""
    r = ctx.contact
    if r is None or not r.valid:
        return None
    ctx.f_max_n = max(ctx.f_max_n, r.f_g_max_n)
    return r


def start_closing(state: CellState, ctx: ContextView) -> None:
    """A fresh contact estimate, then the fingers closing with the commanded force."""
    state.cell.contact.reset()
    ctx.f_max_n = 0.0
    state.cell.gripper.close(ctx.grasp_force_n)


class Close(CellState):
    """Close with the commanded force; contact when F_g > σ (eq. 11).

    Full closure (x_f at the collision point) without contact is a grasp
    failure: the object was squeezed out or never between the fingers.
    """

    outcomes = ("contact", "grasp_failed")
    reads = keys("contact", "track", "target", "grasp_force_n")
    writes = keys("f_max_n", "track_box0")

    def on_entry(self, ctx: ContextView) -> EventLike:
        track = ctx.track
        ctx.track_box0 = track.box if track is not None and track.box is not None else ctx.target.detection.box
        start_closing(self, ctx)
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        r = grasp_reading(ctx)
        if r is None:
            return None
        sigma = self.cell.contact.sigma_n
        if r.fingers_closed(self.closed_x_f_m):
            return Event(
                "grasp_failed", f"fingers closed (x_f {1000 * r.x_f_m:.1f} mm) without contact: nothing between them"
            )
        if r.contact:
            if not self.measures_force:
                return Event("contact", f"fingers at rest at x_f {1000 * r.x_f_m:.1f} mm (no force sensing)")
            return Event("contact", f"F_g {r.f_g_max_n:.2f} N > σ {sigma} N")
        return None


@dataclass
class ContactSince:
    t: float | None = None  # when contact was first seen


class CloseAndCarryOn(CellState):
    """Without failure handling (seed 000 §4.4's baseline): close with the commanded force and
    carry on once the fingers stop, whatever is between them: at contact after
    `monitors.verify_s` (the grip builds up), at full closure, or at `grasp_timeout_s`."""

    outcomes = ("closed",)
    reads = keys("contact", "grasp_force_n")
    writes = keys("f_max_n")
    scratch = ContactSince

    def on_entry(self, ctx: ContextView) -> EventLike:
        start_closing(self, ctx)
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        r = grasp_reading(ctx)
        if r is None:
            return None
        if r.fingers_closed(self.closed_x_f_m):
            return Event("closed", f"fingers closed (x_f {1000 * r.x_f_m:.1f} mm); no failure handling: carry on")
        if r.contact and ctx.local.t is None:
            ctx.local.t = ctx.now
        if ctx.local.t is not None and ctx.now - ctx.local.t >= self.cell.config.monitors.verify_s:
            held = f"F_g {r.f_g_n:.2f} N" if self.measures_force else f"fingers at x_f {1000 * r.x_f_m:.1f} mm"
            return Event("closed", f"{held}; no failure handling: carry on")
        return None


class Verify(CellState):
    """Phase 2: did the grasp hold? Contact loss (eq. 12), or μ* > μ0 (eq. 13–16).

    From `monitors.verify_s` after contact μ* is evaluated every tick: above
    μ0 it is a failure at once; the grasp is verified when μ* is below μ0 and
    F_g has built up to `force_settle_fraction` of the commanded force, or,
    if it never does, after `verify_max_s` on μ* alone."""

    outcomes = ("verified", "grasp_failed")
    reads = keys("contact", "track", "track_box0", "grasp_force_n")
    writes = keys("f_max_n", "mu_star")

    def on_tick(self, ctx: ContextView) -> EventLike:
        r = grasp_reading(ctx)
        if r is None:
            return None
        c = self.cell.contact
        if not self.measures_force:
            return self._by_finger_position(ctx, r)
        if r.contact_lost:
            return Event(
                "grasp_failed", f"contact lost while grasping: ΔF_g({c.k}T) = {r.delta_min_n:.2f} N < -Δ {c.delta_n} N"
            )
        if r.fingers_closed(self.closed_x_f_m):
            return Event("grasp_failed", f"fingers closed (x_f {1000 * r.x_f_m:.1f} mm): the part slipped out")
        mon = self.cell.config.monitors
        elapsed = ctx.elapsed
        if elapsed < mon.verify_s:
            return None
        box0 = ctx.track_box0
        track = ctx.track
        if track is None or track.box is None:
            moved = float("inf")  # the target left the tracker: the visual cue says failure
        else:
            moved = float(np.linalg.norm(box_center(track.box) - box_center(box0)))
        mu = self.cell.fusion.probability(r.f_g_n, ctx.f_max_n, moved, (box0[2], box0[3]))
        ctx.mu_star = mu
        detail = f"μ* {mu:.2f} (F_g {r.f_g_n:.2f} of F_max {ctx.f_max_n:.2f} N, moved {moved:.0f} px)"
        if mu > self.cell.fusion.mu0:
            return Event("grasp_failed", f"{detail} > μ0 {self.cell.fusion.mu0}")
        settled = r.f_g_n >= mon.force_settle_fraction * ctx.grasp_force_n
        if not settled and elapsed < mon.verify_max_s:
            return None
        return Event("verified", f"{detail} <= μ0 {self.cell.fusion.mu0}")

    def _by_finger_position(self, ctx: ContextView, r: ContactReading) -> EventLike:
        """Without proprioception phase 2 has one cue: the fingers must not close on through."""
        if r.fingers_closed(self.closed_x_f_m):
            return Event("grasp_failed", f"fingers closed (x_f {1000 * r.x_f_m:.1f} mm): the part slipped out")
        if ctx.elapsed < self.cell.config.monitors.verify_s:
            return None
        return Event(
            "verified",
            f"fingers held at x_f {1000 * r.x_f_m:.1f} mm; no proprioception: the F_g and μ* checks "
            "(eq. 12-16) need the soft gripper",
        )


class HoldMonitor(CellState):
    """Phase 3: while lifting and moving, a sudden drop of F_g (eq. 12) is a pick-up failure;
    so are fingers that have closed completely (the part slipped out slowly)."""

    outcomes = ("contact_lost",)
    reads = keys("contact", "grasp_force_n")
    writes = keys("last_position")

    def on_tick(self, ctx: ContextView) -> EventLike:
        r = ctx.contact
        if r is None or not r.valid:
            return None
        closed = r.fingers_closed(self.closed_x_f_m)
        if not r.contact_lost and not closed:
            return None
        tool = self.cell.planner.forward(self.cell.arm.joint_state().q)[:3, 3]
        # The object falls from under the hand: look for it there.
        ctx.last_position = np.array([tool[0], tool[1], 0.0])
        c = self.cell.contact
        if r.contact_lost:
            why = f"ΔF_g({c.k}T) = {r.delta_min_n:.2f} N < -Δ {c.delta_n} N"
        else:  # a slow slip that eq. 12 does not see ends with the fingers closed
            why = f"fingers closed (x_f {1000 * r.x_f_m:.1f} mm)"
        return Event("contact_lost", f"{why} with {ctx.grasp_force_n:.1f} N commanded")


@dataclass
class ReleaseFrom:
    x_f_m: float = float("nan")  # the fingers' position when the release began


class Release(CellState):
    """Open over the bin; the release is verified when F_g falls below σ (without force
    sensing: when the fingers have opened `OPENED_M` from where they held the part)."""

    OPENED_M = 0.002

    outcomes = ("released",)
    reads = keys("contact", "target", "plan", "cycle_start_s", "attempts")
    writes = keys("placed")

    scratch = ReleaseFrom

    def on_entry(self, ctx: ContextView) -> EventLike:
        r = ctx.contact
        ctx.local.x_f_m = r.x_f_m if r is not None and r.valid else float("nan")
        self.cell.gripper.open()
        return None

    def on_tick(self, ctx: ContextView) -> EventLike:
        r = ctx.contact
        if r is None or not r.valid or not self._let_go(r, ctx.local.x_f_m):
            return None
        target = ctx.target
        start = ctx.cycle_start_s if ctx.cycle_start_s is not None else ctx.now
        record = PlacedRecord(ctx.now, target.id, target.category, ctx.plan.bin_name, ctx.now - start, ctx.attempts)
        ctx.placed = [*ctx.placed, record]
        return Event(
            "released",
            f"{target.category} in bin {ctx.plan.bin_name} after {record.cycle_time_s:.1f} s ({ctx.attempts} attempts)",
        )

    def _let_go(self, r: ContactReading, x_f_start: float) -> bool:
        if self.measures_force:
            return r.f_g_n < self.cell.contact.sigma_n
        if math.isnan(x_f_start):
            return True  # no position to start from: the fingers were commanded open
        return r.x_f_m >= x_f_start + self.OPENED_M
