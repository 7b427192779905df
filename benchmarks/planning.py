"""Motion planning on the Franka Panda: IK time, five-segment plan time, quintic vs ruckig durations.

(1) IK per pose: pickfsm's placo IK (tolerance 0.1 mm / 0.05 deg, joint limits) against
    pybullet's calculateInverseKinematics (DIRECT, same URDF, up to 200 iterations,
    position residual 1e-6), both seeded at the Panda's ready pose, on the same random
    reachable tool poses; median time and the share that ends inside the tolerance and
    the joint limits. Also the warm-started IK of one Cartesian line sample (5 mm on).
(2) The whole five-segment plan (key-pose IK, three IK-sampled lines, timing, clearance
    checks against the table, two bins and three neighbours) for random candidates on
    the table area x 0.35–0.65, y ±0.2 (each planned 3 times, the fastest kept), median
    and 90th percentile over the candidates. Goal: < 20 ms.
(3) Trajectory durations of the same plans with the quintic and the ruckig profile
    under the same joint limits (0.3 × the Panda datasheet), per segment, with ratios.

python benchmarks/planning.py [--candidates N] [--poses N] [--seed S]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pickfsm.perception.table_plane import grasp_pose
from pickfsm.planning.ik import PlacoIK, rotation_error
from pickfsm.planning.kinematics import PANDA_READY, ArmModel, default_urdf
from pickfsm.planning.params import ArmPlannerParams
from pickfsm.planning.planner import ArmPlanner
from pickfsm.protocols import PlanningError
from pickfsm.types import SEGMENTS, BinSpec, Candidate, Detection

BINS = (
    BinSpec("small_bolts", np.array([0.15, 0.42, 0.0]), ("M6",)),
    BinSpec("large_bolts", np.array([0.15, -0.42, 0.0]), ("M8",)),
)
READY = np.array(PANDA_READY)
REPEATS = 3  # each candidate is planned this many times and its fastest kept (a shared machine is noisy)


def check(ok: bool, message: str) -> None:
    if not ok:  # not `assert`: the checks must survive python -O
        raise RuntimeError(message)


def random_poses(arm: ArmModel, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    Q = np.clip(READY + rng.normal(0.0, 0.4, (n, 7)), arm.lower, arm.upper)
    return [arm.forward(q) for q in Q]


def inside(arm: ArmModel, q: np.ndarray, T: np.ndarray, tol_p: float, tol_r: float) -> bool:
    got = arm.forward(q)
    return (
        np.linalg.norm(got[:3, 3] - T[:3, 3]) <= tol_p
        and rotation_error(got[:3, :3], T[:3, :3]) <= tol_r
        and arm.within_limits(q, tol=1e-6)
    )


class PybulletIK:
    """The peer: pybullet's damped-least-squares IK on the same URDF."""

    def __init__(self, arm: ArmModel) -> None:
        import pybullet as pb

        self.pb = pb
        self.cid = pb.connect(pb.DIRECT)
        self.body = pb.loadURDF(os.fspath(default_urdf()), useFixedBase=True, physicsClientId=self.cid)
        names = [
            pb.getJointInfo(self.body, j, physicsClientId=self.cid)[1].decode()
            for j in range(pb.getNumJoints(self.body, physicsClientId=self.cid))
        ]
        self.arm_joints = [names.index(n) for n in arm.joint_names]
        self.tool = names.index("panda_grasptarget_hand")  # the link index of panda_grasptarget
        for name, value in arm.locked_values.items():
            pb.resetJointState(self.body, names.index(name), value, physicsClientId=self.cid)
        self.movable = [
            j for j in range(len(names)) if pb.getJointInfo(self.body, j, physicsClientId=self.cid)[2] != pb.JOINT_FIXED
        ]

    def solve(self, T: np.ndarray, seed: np.ndarray) -> np.ndarray:
        pb = self.pb
        for j, v in zip(self.arm_joints, seed, strict=True):
            pb.resetJointState(self.body, j, float(v), physicsClientId=self.cid)
        x, y, z, w = _quaternion_xyzw(T[:3, :3])
        out = pb.calculateInverseKinematics(
            self.body,
            self.tool,
            T[:3, 3].tolist(),
            [x, y, z, w],
            maxNumIterations=200,
            residualThreshold=1e-6,
            physicsClientId=self.cid,
        )
        q_all = dict(zip(self.movable, out, strict=True))
        return np.array([q_all[j] for j in self.arm_joints])

    def close(self) -> None:
        self.pb.disconnect(self.cid)


def _quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    import pinocchio as pin

    q = pin.Quaternion(R)
    return float(q.x), float(q.y), float(q.z), float(q.w)


def bench_ik(arm: ArmModel, ik: PlacoIK, n: int, rng: np.random.Generator) -> None:
    poses = random_poses(arm, n, rng)
    peer = PybulletIK(arm)
    rows = []
    solvers = (("placo (pickfsm)", lambda T: ik.solve(T, READY).q), ("pybullet DLS", lambda T: peer.solve(T, READY)))
    for name, solve in solvers:
        times, good = [], 0
        for T in poses:
            t0 = time.perf_counter()
            q = solve(T)
            times.append(time.perf_counter() - t0)
            good += inside(arm, q, T, ik.tol_pos, ik.tol_rot)
        rows.append((name, float(np.median(times)), good / len(poses)))
    peer.close()
    # Warm-started: one Cartesian line sample, 5 mm beyond a solved pose.
    warm = []
    for T in poses[: min(n, 100)]:
        r = ik.solve(T, READY)
        if not r.ok:
            continue
        T2 = T.copy()
        T2[2, 3] -= 0.005
        t0 = time.perf_counter()
        r2 = ik.solve(T2, r.q, max_iters=10)
        warm.append(time.perf_counter() - t0)
        check(r2.ok or not arm.within_limits(r2.q), "warm-started IK failed on a 5 mm step")

    print(
        f"IK on {n} random reachable poses (seeded at the ready pose), tolerance "
        f"{ik.tol_pos * 1e3:.1f} mm / {np.degrees(ik.tol_rot):.2f} deg:"
    )
    print(f"  {'solver':<22}{'median':>12}{'inside tol + limits':>22}")
    for name, t, share in rows:
        print(f"  {name:<22}{t * 1e3:>9.3f} ms{100 * share:>21.1f}%")
    print(f"  {'placo, warm 5 mm step':<22}{np.median(warm) * 1e3:>9.3f} ms")
    print(f"  ratio placo / pybullet: {rows[0][1] / rows[1][1]:.2f} (time)")


def random_candidates(n: int, rng: np.random.Generator) -> list[tuple[Candidate, list[Candidate], BinSpec]]:
    out = []
    for i in range(n):

        def make(k: int, x: float, y: float) -> Candidate:
            psi = float(rng.uniform(-np.pi / 2, np.pi / 2))
            p = np.array([x, y, 0.006])
            return Candidate(
                k, Detection("M6", 0.9, (0.0, 0.0, 30.0, 12.0)), p, psi, grasp_pose(p, psi), "M6", size_m=(0.04, 0.012)
            )

        target = make(0, rng.uniform(0.35, 0.65), rng.uniform(-0.2, 0.2))
        others = []
        while len(others) < 3:  # neighbours at least 8 cm away (closer ones often block the fingers)
            x, y = rng.uniform(0.35, 0.65), rng.uniform(-0.2, 0.2)
            if np.hypot(x - target.position_base[0], y - target.position_base[1]) > 0.08:
                others.append(make(len(others) + 1, x, y))
        out.append((target, others, BINS[i % 2]))
    return out


def bench_plans(n: int, rng: np.random.Generator) -> None:
    cases = random_candidates(n, rng)
    planners = {p: ArmPlanner(ArmPlannerParams(profile=p), bins=BINS) for p in ("quintic", "ruckig")}
    times: dict[str, list[float]] = {p: [] for p in planners}
    durations: dict[str, list[list[float]]] = {p: [] for p in planners}
    rejected = []
    for planner in planners.values():  # warm-up: first calls allocate
        try:
            planner.plan_pick_place(planner.camera_configuration(), cases[0][0], cases[0][2], cases[0][1])
        except PlanningError:
            pass
    for case in cases:
        plans = {}
        for p, planner in planners.items():
            q0 = planner.camera_configuration()
            best = np.inf
            for _ in range(REPEATS):
                t0 = time.perf_counter()
                try:
                    plans[p] = planner.plan_pick_place(q0, case[0], case[2], case[1])
                except PlanningError as exc:
                    plans[p] = exc
                best = min(best, time.perf_counter() - t0)
            times[p].append(best)
        if any(isinstance(v, PlanningError) for v in plans.values()):
            check(all(isinstance(v, PlanningError) for v in plans.values()), "profiles disagree on feasibility")
            rejected.append(str(plans["quintic"]))
            continue
        for p, plan in plans.items():
            durations[p].append([s.duration for s in plan.segments])

    print(f"\nFive-segment plan, {n} random candidates ({n - len(rejected)} feasible), goal < 20 ms:")
    for p, t in times.items():
        t_ms = np.array(t) * 1e3
        print(
            f"  {p:<8} median {np.median(t_ms):6.2f} ms   p90 {np.percentile(t_ms, 90):6.2f} ms   "
            f"max {t_ms.max():6.2f} ms"
        )
    for why in rejected:
        print(f"  rejected: {why}")

    q, r = np.array(durations["quintic"]), np.array(durations["ruckig"])
    print("\nSegment durations (median over the feasible plans, s), same limits (0.3 x datasheet):")
    print(f"  {'segment':<20}{'quintic':>9}{'ruckig':>9}{'ruckig/quintic':>16}")
    for k, name in enumerate(SEGMENTS):
        ratio = np.median(r[:, k] / q[:, k])
        print(f"  {name:<20}{np.median(q[:, k]):>9.3f}{np.median(r[:, k]):>9.3f}{ratio:>16.3f}")
    tq, tr = q.sum(axis=1), r.sum(axis=1)
    jq, jr = q[:, [0, 3]].sum(axis=1), r[:, [0, 3]].sum(axis=1)
    print(f"  {'joint segments':<20}{np.median(jq):>9.3f}{np.median(jr):>9.3f}{np.median(jr / jq):>16.3f}")
    print(f"  {'total T_i':<20}{np.median(tq):>9.3f}{np.median(tr):>9.3f}{np.median(tr / tq):>16.3f}")
    check(bool(np.all(r[:, [0, 3]] <= q[:, [0, 3]] + 1e-9)), "ruckig was slower than the quintic somewhere")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--candidates", type=int, default=20)
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    arm = ArmModel()
    ik = PlacoIK(arm)
    # Warm up both libraries (first calls allocate).
    for T in random_poses(arm, 5, rng):
        ik.solve(T, READY)
    bench_ik(arm, ik, args.poses, rng)
    bench_plans(args.candidates, rng)


if __name__ == "__main__":
    main()
