"""The pick-and-place mission chart (DESIGN.md; seed 000 Fig. 2 and §2.2, seed 001 §3.2–3.3).

    Cell (supervisor: sensing, arm watchdog, mission watchdog)
    ├─ Reset        arm to the camera pose                       -> Survey
    ├─ Survey       detect, recover 3D grasp poses               -> Select
    ├─ Select       argmin J_i over feasible candidates          -> Approach | Done
    ├─ Approach  ‖  Motion: ToPreGrasp -> Descend -> AtGrasp      done  -> Grasp
    │               Watch:  TargetWatch (phase 1)                 moved -> Relocate, lost -> Reset
    ├─ Grasp        Close -> Verify (phase 2) -> Grasped          done  -> Transport
    │                                                             grasp_failed -> Relocate
    ├─ Transport ‖  Motion: Lift -> ToBin -> AtBin                done  -> Place
    │               Watch:  HoldMonitor (phase 3)                 contact_lost -> raise force, Relocate
    ├─ Place        Lower -> Release -> Released                  done  -> Reset (next object)
    ├─ Relocate     Retreat -> Redetect                           found -> Approach, not_found -> Reset
    ├─ Done
    └─ Aborted      safe stop (spent budget, watchdog, arm fault, backend error)

Every recovery edge spends its own retry budget (`retries:` in the mission);
a placement refills them all.

With `monitors.handling: false` (the baseline of seed 000 §4.4) Approach, Grasp
and Transport are plain sequences with no monitor (Close carries on whatever it
feels) and there is no Relocate: every pick-and-place goes to the bin, and the
next Survey finds what is still on the table.
"""

from __future__ import annotations

from typing import TypedDict

from pickfsm.engine import Chart, ChartBuilder, Transition
from pickfsm.engine.chart import Scope

from .context import CellContext
from .grasp import Close, CloseAndCarryOn, HoldMonitor, Release, Verify
from .motion import FollowSegment, MoveToCamera, Retreat
from .perception import GraspWatch, Redetect, Select, Survey, TargetWatch
from .services import CellServices
from .supervisor import CellSupervisor, SafeStop, next_object, raise_grasp_force

BUDGETS = ("relocate", "grasp", "pick", "reset")

# Which detection phase each failure event belongs to (for summaries).
FAILURE_PHASE = {"moved": 1, "lost": 1, "grasp_failed": 2, "contact_lost": 3}


class _TimeLimit(TypedDict):
    """A state's time limit, as `Scope.state` keywords."""

    timeout: float | None
    timeout_event: str


def build_pick_place_chart(s: CellServices) -> Chart:
    cfg = s.config
    mon = cfg.monitors
    motion: _TimeLimit = {"timeout": mon.motion_timeout_s, "timeout_event": "motion_timeout"}

    b = ChartBuilder(
        "Cell",
        context=CellContext,
        behaviour=CellSupervisor(s),
        initial="Reset",
        timeout=cfg.limits.max_sim_time_s,
        timeout_event="watchdog",
        on={"arm_fault": "Aborted", "watchdog": "Aborted", "motion_timeout": "Aborted"},
    )
    for name in BUDGETS:
        b.budget(name, getattr(cfg.retries, name))

    b.state("Reset", MoveToCamera(s), on={"arrived": "Survey", "unreachable": "Aborted"}, **motion)
    b.state(
        "Survey",
        Survey(s),
        on={"surveyed": "Select", "timeout": Transition("Reset", consumes="reset", reason="no camera frame")},
        timeout=mon.survey_timeout_s,
    )
    b.state("Select", Select(s), on={"selected": "Approach", "none_left": "Done"})

    if mon.handling:
        _monitored_pick(b, s, motion)
    else:
        _pick_to_the_end(b, s, motion)

    with b.composite(
        "Place",
        on={
            "done": Transition("Reset", resets=BUDGETS, action=next_object(s)),
            "release_failed": "Aborted",
        },
    ) as place:
        place.state("Lower", FollowSegment(s, "bin_to_release"), on={"arrived": "Release"}, **motion)
        place.state(
            "Release",
            Release(s),
            on={"released": "Released"},
            timeout=mon.release_timeout_s,
            timeout_event="release_failed",
        )
        place.final("Released")

    if mon.handling:
        _relocate(b, s, motion)

    b.final("Done")
    b.abort("Aborted", SafeStop(s))
    return b.build()


def _approach_motion(m: Scope, s: CellServices, motion: _TimeLimit) -> None:
    m.state("ToPreGrasp", FollowSegment(s, "cam_to_pregrasp"), on={"arrived": "Descend"}, **motion)
    m.state("Descend", FollowSegment(s, "pregrasp_to_grasp"), on={"arrived": "AtGrasp"}, **motion)
    m.final("AtGrasp")


def _transport_motion(m: Scope, s: CellServices, motion: _TimeLimit) -> None:
    m.state("Lift", FollowSegment(s, "grasp_to_lift"), on={"arrived": "ToBin"}, **motion)
    m.state("ToBin", FollowSegment(s, "lift_to_bin"), on={"arrived": "AtBin"}, **motion)
    m.final("AtBin")


def _monitored_pick(b: ChartBuilder, s: CellServices, motion: _TimeLimit) -> None:
    """Approach, Grasp and Transport, each watched by its detection phase (seed 000 §3)."""
    mon = s.config.monitors
    with b.parallel(
        "Approach",
        join="any",
        on={
            "done": "Grasp",
            "moved": Transition("Relocate", consumes="relocate"),
            "lost": Transition("Reset", consumes="reset"),
        },
    ) as approach:
        with approach.region("ApproachWatch") as watch:
            watch.state("TargetWatch", TargetWatch(s))
        with approach.region("ApproachMotion") as m:
            _approach_motion(m, s, motion)

    with b.composite(
        "Grasp",
        GraspWatch(s),
        on={"done": "Transport", "grasp_failed": Transition("Relocate", consumes="grasp")},
    ) as grasp:
        grasp.state(
            "Close", Close(s), on={"contact": "Verify"}, timeout=mon.grasp_timeout_s, timeout_event="grasp_failed"
        )
        grasp.state(
            "Verify",
            Verify(s),
            on={"verified": "Grasped"},
            timeout=mon.verify_max_s + 1.0,
            timeout_event="grasp_failed",
        )
        grasp.final("Grasped")

    with b.parallel(
        "Transport",
        join="any",
        on={
            "done": "Place",
            "contact_lost": Transition("Relocate", consumes="pick", action=raise_grasp_force(s)),
        },
    ) as transport:
        with transport.region("TransportWatch") as watch:
            watch.state("HoldMonitor", HoldMonitor(s))
        with transport.region("TransportMotion") as m:
            _transport_motion(m, s, motion)


def _pick_to_the_end(b: ChartBuilder, s: CellServices, motion: _TimeLimit) -> None:
    """The baseline of seed 000 §4.4: the same motions with no monitor; whatever happens, the
    pick-and-place goes on to the bin, and the next survey finds what is still on the table."""
    with b.composite("Approach", on={"done": "Grasp"}) as m:
        _approach_motion(m, s, motion)
    with b.composite("Grasp", on={"done": "Transport"}) as grasp:
        grasp.state(
            "Close",
            CloseAndCarryOn(s),
            on={"closed": "Grasped"},
            timeout=s.config.monitors.grasp_timeout_s,
            timeout_event="closed",
        )
        grasp.final("Grasped")
    with b.composite("Transport", on={"done": "Place"}) as m:
        _transport_motion(m, s, motion)


def _relocate(b: ChartBuilder, s: CellServices, motion: _TimeLimit) -> None:
    with b.composite("Relocate") as relocate:
        relocate.state(
            "Retreat",
            Retreat(s),
            on={"arrived": "Redetect", "unreachable": Transition("Reset", consumes="reset")},
            **motion,
        )
        relocate.state(
            "Redetect",
            Redetect(s),
            timeout=s.config.monitors.survey_timeout_s,
            timeout_event="not_found",
            on={"found": "Approach", "not_found": Transition("Reset", consumes="reset")},
        )
