"""The pybullet cell's true grip force and the momentum observer that estimates it (slow).

A rigid cuboid is grasped at 4 N, lifted and carried to the bin. The
oracle's grip force (the contact forces projected on the fingers' axes) must
be what the simulated gripper applies, and the observer, fed only P1, P2 and
x_f through the cell's nominal model (3 % off the simulated gripper's true
parameters), must follow it within the accuracy seed 000 asks for.
"""

from __future__ import annotations

import numpy as np
import pytest

from pickfsm.build import BuildContext, bins_from_config
from pickfsm.config import mission_from_data
from pickfsm.perception.table_plane import grasp_pose
from pickfsm.planning import ArmPlannerParams, make_arm_planner
from pickfsm.proprioception.observer import MomentumObserverEstimator, MomentumObserverParams
from pickfsm.types import Candidate, Detection

from conftest import ROOT

pytestmark = pytest.mark.slow

CELL = ROOT / "configs" / "pybullet_cell.yaml"
HOME = np.array([0.48, -0.12, 0.015])
FORCE_N = 4.0


def test_the_observer_follows_the_true_grip_force_through_a_grasp_lift_and_move(registry):
    from pickfsm.backends.pybullet.quiet import pb

    part = {
        "category": "block",
        "shape": "cuboid",
        "size_m": [0.05, 0.03, 0.03],
        "position_m": list(HOME[:2]),
        "mass_kg": 0.2,
        "friction": 0.6,
    }
    data = {
        "version": 1,
        "name": "grip-force",
        "cell": str(CELL),
        "scenario": {"parts": [part]},
        "bins": {"all": {"position_m": [0.35, 0.42, 0.0], "categories": ["block"]}},
    }
    loaded = mission_from_data(data, registry, path=ROOT / "tests" / "grip_force.yaml")
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), 0)
    planner = make_arm_planner(ArmPlannerParams(), build)
    cand = Candidate(0, Detection("block", 0.9, (0, 0, 10, 10)), HOME, 0.0, grasp_pose(HOME, 0.0), "block")
    plan = planner.plan_pick_place(np.array(loaded.config.cell.robot.camera_q), cand, build.bins[0])
    backend = loaded.backend.info.factory(loaded.backend.params, build)
    world, oracle = backend.world, backend.oracle()
    params = loaded.components["contact"].params  # the cell's: the momentum observer, its damping fitted
    assert isinstance(params, MomentumObserverParams)
    estimator = MomentumObserverEstimator(params, loaded.config.cell.gripper)
    truth, estimate = [], []

    def tick(n: int, keep: bool) -> None:
        for _ in range(n):
            backend.step(0.01)
            reading = estimator.update(backend.proprio.read())
            if keep:
                truth.append(oracle.contact_force())
                estimate.append(reading.f_g_n)

    def follow(segment: str, keep: bool) -> None:
        backend.arm.execute(plan.segment(segment))
        while backend.arm.is_moving():
            tick(1, keep)

    try:
        for j, v in zip(world.arm_joints, plan.segment("cam_to_pregrasp").q[-1], strict=False):
            pb.resetJointState(world.robot, j, float(v), 0.0, physicsClientId=world.cid)
        backend.arm.stop()
        tick(20, keep=False)
        follow("pregrasp_to_grasp", keep=False)
        estimator.reset()
        backend.gripper.close(FORCE_N)
        tick(150, keep=False)  # the fingers close, then the grip builds at about 7.5 N/s
        tick(30, keep=True)
        follow("grasp_to_lift", keep=True)
        follow("lift_to_bin", keep=True)  # the joint-space move: the part leans in the fingers
        tick(30, keep=True)
        assert world.pinched() is not None, "the part must still be held over the bin"
    finally:
        backend.close()
    truth_a, estimate_a = np.array(truth), np.array(estimate)
    # The simulated gripper presses with the commanded force; the oracle measures it along the fingers.
    assert np.all(np.abs(truth_a - FORCE_N) < 0.1 * FORCE_N), (truth_a.min(), truth_a.max())
    # Nominal model 3 % off the true one: the estimate's error stays well inside seed 000's 0.2 N RMSE goal.
    err = estimate_a - truth_a
    assert float(np.sqrt(np.mean(err**2))) < 0.2, float(np.sqrt(np.mean(err**2)))
    assert float(np.abs(err).max()) < 0.4, float(np.abs(err).max())
