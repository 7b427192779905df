"""Whatever the selector, the mission never picks an infeasible candidate (seed 001 §3.3)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pickfsm.backends.fake.planner import GantryPlanner, GantryPlannerParams
from pickfsm.perception.table_plane import grasp_pose
from pickfsm.selection import (
    ConfidenceSelector,
    NearestSelector,
    OptimizationParams,
    OptimizationSelector,
    RandomSelector,
    SelectorParams,
    plan_feasible,
)
from pickfsm.types import BinSpec, Candidate, Detection

BIN = BinSpec("b", np.array([0.15, 0.42, 0.0]), ("M6",))
PLANNER = GantryPlanner(GantryPlannerParams(workspace_max=(0.6, 0.6, 0.6)))


def bin_for(category: str) -> BinSpec | None:
    return BIN if category == "M6" else None


candidate = st.tuples(
    st.floats(0.3, 0.8),
    st.floats(-0.2, 0.2),
    st.floats(0.0, 1.0),
    st.sampled_from(["M6", "M6", "M8"]),
    st.floats(5, 80),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(candidate, min_size=1, max_size=6), st.integers(0, 3))
def test_selected_candidates_are_always_feasible(specs, which):  # type: ignore[no-untyped-def]
    cands = []
    for i, (x, y, score, cat, size) in enumerate(specs):
        p = np.array([x, y, 0.006])
        cands.append(Candidate(i, Detection(cat, score, (100.0, 100.0, size, size)), p, 0.0, grasp_pose(p, 0.0), cat))
    selector = [
        OptimizationSelector(OptimizationParams()),
        ConfidenceSelector(SelectorParams()),
        NearestSelector(SelectorParams()),
        RandomSelector(SelectorParams(), np.random.default_rng(0)),
    ][which]
    q = PLANNER.camera_configuration()
    feasible, plans, rejected = plan_feasible(PLANNER, selector.s_min, bin_for, q, cands)
    assert len(feasible) + len(rejected) == len(cands)
    i = selector.select(feasible, plans, np.array([c.position_base for c in cands]))
    if not feasible:
        assert i is None
        return
    chosen = feasible[i]
    # Every constraint holds for the choice: confidence, a bin, inside the workspace.
    assert chosen.score >= selector.s_min
    assert chosen.category == "M6"
    assert chosen.position_base[0] <= 0.6
    assert all(any(r.startswith(f"#{c.id} ") for r in rejected) for c in cands if c not in feasible)
