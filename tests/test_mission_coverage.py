"""Every transition the mission chart declares is taken by some run of the fake cell."""

from __future__ import annotations

from pickfsm.backends.fake.planner import GantryPlanner, GantryPlannerParams
from pickfsm.config import load_mission, mission_from_data
from pickfsm.mission import MissionRun
from pickfsm.protocols import PlanningError
from pickfsm.registry import load_registry

from conftest import M6, M8, ROOT, fake_mission


class NoRetreatPlanner(GantryPlanner):
    """A planner that cannot back away (e.g. a ceiling above the tool)."""

    def plan_retreat(self, q_start, height_m):  # type: ignore[no-untyped-def]
        raise PlanningError("no room to retreat: ceiling")


def _runs(registry):  # type: ignore[no-untyped-def]
    def go(data, reg=registry):  # type: ignore[no-untyped-def]
        loaded = mission_from_data(data, reg, path=ROOT / "tests" / "m.yaml")
        run = MissionRun(loaded, seed=0)
        run.run()
        return run

    yield MissionRun(load_mission(ROOT / "examples" / "fake_recovery.yaml", registry), seed=0)
    yield go(fake_mission([M6], [{"kind": "arm_fault", "at_s": 1.0}]))
    yield go(fake_mission([M6, M8], limits={"max_sim_time_s": 4.0, "tick_s": 0.01}))
    yield go(fake_mission([M6], monitors={"motion_timeout_s": 0.3}))
    yield go(fake_mission([M6], [{"kind": "camera_dropout", "start_s": 0.0, "duration_s": 4.0}]))
    yield go(fake_mission([M6], [{"kind": "proprio_nan", "start_s": 7.0, "duration_s": 10.0}]))
    # The survey pose itself is out of reach: Reset cannot plan its way there.
    cell = load_mission(ROOT / "examples" / "fake_recovery.yaml", registry).config.cell.model_dump()
    cell["robot"]["camera_q"] = [0.45, 0.0, 0.9, 0.0]
    yield go(fake_mission([M6], cell=cell))
    plugins = load_registry(plugins=False)
    plugins.add("motion_planner", "no_retreat", lambda p, b: NoRetreatPlanner(p), GantryPlannerParams)
    yield go(
        fake_mission([M6], [{"kind": "squeeze_out", "attempt": 1}], components={"planner": {"name": "no_retreat"}}),
        plugins,
    )


def test_every_declared_transition_is_taken(registry):
    taken: set[tuple[str, str, str]] = set()
    chart = None
    for run in _runs(registry):
        if not run.machine.finished:
            run.run()
        chart = run.chart
        taken |= {(r.via, r.event, r.target) for r in run.machine.trace}
    declared = {(t.source.name, t.event, t.target.name) for t in chart.transitions}
    assert declared - taken == set()
