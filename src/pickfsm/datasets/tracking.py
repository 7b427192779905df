"""A simulated occlusion dataset for the trackers, rendered in the pybullet cell, in the OTB layout.

Each sequence is one eye-in-hand approach and grasp of one target, as the
mission does it: the survey frame (where the mission initialises its
tracker), the joint-space move to the pre-grasp pose (cam_to_pregrasp), the
straight descent (pregrasp_to_grasp), the closing of the fingers and the
lift, planned by the cell's arm planner and executed by the simulated arm.
Frames are captured from the backend's camera (`backend.camera.capture()`) at
`rate_hz`; the ground truth comes from the simulator's oracle and is, as in
OTB, the *whole* extent of the target in the image (the projected outline,
ignoring occluders), clipped to the image; a frame where none of it is in
the image gets the invalid row 0,0,0,0.

What covers the target:

- The gripper. With the cell's own camera mount (65 mm behind the fingers,
  tilted 25° forward) the fingers stay beside the target and cover at most
  ~10–20% of it. The dataset therefore turns the mount about the flange axis
  by `mount_yaw_deg` (±34–46°, adjusted per sequence), so that the hand and
  one finger come between the camera and the target during the descent and
  the grasp; a sequence where fewer than 5 frames are 30–70% covered is
  rendered again with the mount turned more (too little cover) or less
  (too much).
- In some sequences, another object: a visual-only plate (no collision, so it
  cannot disturb the physics) slid across the line of sight between camera
  and target during the approach until it covers a chosen 30–70% of the
  target, then withdrawn.
- The seed's failure cases (seed 000 Fig. 8A b–d), injected as the world's own
  failures: the target pushed away during the approach (`displace`), the
  target squeezed out of the closing fingers (`squeeze_out`, grasp failure),
  and the target dropped while lifting (`drop`, pick-up failure).

Targets are bolts (metal, untextured, as in the mission) and boxes with
letters printed on top (the seed's "TARGET" box, Fig. 8A). The target must be
in plain view in the first frame (at most 30% hidden), where trackers start;
a pushed-away target leaves the gripper's path, so those sequences always
have the occluding plate. A scene whose target cannot be planned for, or is
hidden at the start, is drawn again.

Written per sequence: `SEQ/img/0001.jpg …`, `SEQ/groundtruth_rect.txt` (one
`x,y,w,h` per line, 1-based OTB pixels), `SEQ/occlusion.txt` (the share of
the outline hidden in each frame) and `SEQ/meta.json` (how it was made).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CELL = ROOT / "configs" / "pybullet_cell.yaml"

FailureKind = Literal["none", "displace", "grasp", "pickup"]
BINS = {
    "m4": {"position_m": [0.15, 0.45, 0.0], "categories": ["M4x20"]},
    "m6": {"position_m": [0.40, 0.45, 0.0], "categories": ["M6x30"]},
    "m8": {"position_m": [0.60, 0.42, 0.0], "categories": ["M8x40", "box"]},
    "m10": {"position_m": [0.15, -0.45, 0.0], "categories": ["M10x50"]},
    "m12": {"position_m": [0.40, -0.45, 0.0], "categories": ["M12x60"]},
}
MAX_START_OCCLUSION = 0.3  # share of the target hidden in the first frame, at most
MIN_BAND_FRAMES = 5  # frames with 30-70% of the target covered, at least
WORDS = ("TARGET", "PICK", "BOLT", "CELL", "GRASP", "PART")


@dataclass(frozen=True)
class SequenceSpec:
    """How one sequence is made (all of it follows from the dataset seed)."""

    name: str
    seed: int
    target: Literal["bolt", "box"]
    failure: FailureKind
    occluder: bool
    mount_yaw_deg: float
    occluder_cover: float = 0.5  # share of the target the plate covers at its deepest


@dataclass
class SequenceInfo:
    spec: SequenceSpec
    frames: int
    max_occlusion: float
    covered_30_70: bool
    target_category: str
    band_frames: int = 0
    notes: list[str] = field(default_factory=list)


def plan_sequences(n: int, seed: int) -> list[SequenceSpec]:
    """A balanced mix: failure cases cycle, half boxes; an occluding object in a third of the
    sequences and in every one where the target is pushed away."""
    rng = np.random.default_rng(seed)
    failures: tuple[FailureKind, ...] = ("none", "displace", "grasp", "pickup")
    out = []
    for i in range(n):
        fail = failures[i % 4]
        target: Literal["bolt", "box"] = "box" if (i // 2) % 2 == 0 else "bolt"
        # A pushed target leaves the gripper's path, so its sequence always has the occluding object too.
        occluder = i % 3 == 1 or fail == "displace"
        yaw = float(rng.uniform(34.0, 46.0)) * (1 if rng.random() < 0.5 else -1)
        out.append(
            SequenceSpec(
                f"sim_{i + 1:03d}_{target}_{fail}{'_occ' if occluder else ''}",
                int(rng.integers(1 << 30)),
                target,
                fail,
                occluder,
                round(yaw, 2),
                round(float(rng.uniform(0.35, 0.65)), 2),
            )
        )
    return out


# ----------------------------------------------------------------------- the mission for one sequence


def _mission_data(spec: SequenceSpec, cell_path: Path, rng: np.random.Generator) -> dict[str, Any]:
    from pickfsm.config import read_yaml

    cell = read_yaml(cell_path)
    T = np.array(cell["camera"]["T_flange_cam"], dtype=float)
    a = math.radians(spec.mount_yaw_deg)
    Rz = np.eye(4)
    Rz[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    cell["camera"]["T_flange_cam"] = (Rz @ T).tolist()
    failures: list[dict[str, Any]] = []
    if spec.failure == "displace":
        ang = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(0.025, 0.045)
        failures.append(
            {
                "kind": "displace",
                "after_s": round(float(rng.uniform(1.0, 2.2)), 2),
                "offset_m": [round(d * math.cos(ang), 3), round(d * math.sin(ang), 3)],
            }
        )
    elif spec.failure == "grasp":
        failures.append({"kind": "squeeze_out"})
    elif spec.failure == "pickup":
        failures.append({"kind": "drop", "after_s": 0.3})
    return {
        "version": 1,
        "name": spec.name,
        "cell": cell,
        "scenario": {
            "random_bolts": {
                "count": int(rng.integers(2, 4) if spec.target == "box" else rng.integers(3, 5)),
                "region_m": [[0.42, 0.60], [-0.12, 0.12]],
                "min_spacing_m": 0.09,
            },
            "failures": failures,
        },
        "bins": BINS,
        "limits": {"max_sim_time_s": 60, "tick_s": 0.01},
    }


def _box_texture(word: str, rng: np.random.Generator, path: Path) -> None:
    img = np.full((128, 192, 3), [int(v) for v in rng.integers(200, 245, 3)], np.uint8)
    colour = [int(v) for v in rng.integers(0, 120, 3)]
    scale = 1.6 if len(word) <= 4 else 1.05
    (tw, th), _ = cv2.getTextSize(word, cv2.FONT_HERSHEY_DUPLEX, scale, 4)
    cv2.putText(img, word, ((192 - tw) // 2, (128 + th) // 2), cv2.FONT_HERSHEY_DUPLEX, scale, colour, 4)
    cv2.rectangle(img, (4, 4), (187, 123), colour, 3)
    cv2.imwrite(str(path), img)


def _add_box_target(world: Any, rng: np.random.Generator, texture: Path) -> int:
    """A box with letters on its top face, placed clear of the bolts; returns its object index."""
    import pybullet as pb

    from pickfsm.backends.pybullet.world import SimObject

    c = world.cid
    sx, sy, sz = float(rng.uniform(0.045, 0.06)), float(rng.uniform(0.028, 0.036)), 0.025
    hx, hy, hz = sx / 2, sy / 2, sz / 2
    # Six faces; the top one carries the texture, the others sample a plain corner of it.
    faces = [
        ([[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]], [0, 0, 1], True),
        ([[-hx, -hy, -hz], [-hx, hy, -hz], [hx, hy, -hz], [hx, -hy, -hz]], [0, 0, -1], False),
        ([[hx, -hy, -hz], [hx, hy, -hz], [hx, hy, hz], [hx, -hy, hz]], [1, 0, 0], False),
        ([[-hx, -hy, -hz], [-hx, -hy, hz], [-hx, hy, hz], [-hx, hy, -hz]], [-1, 0, 0], False),
        ([[-hx, hy, -hz], [-hx, hy, hz], [hx, hy, hz], [hx, hy, -hz]], [0, 1, 0], False),
        ([[-hx, -hy, -hz], [hx, -hy, -hz], [hx, -hy, hz], [-hx, -hy, hz]], [0, -1, 0], False),
    ]
    verts: list[list[float]] = []
    norms: list[list[int]] = []
    uvs: list[list[float]] = []
    idx: list[int] = []
    for quad, n, top in faces:
        base = len(verts)
        verts += quad
        norms += [n] * 4
        uvs += [[1, 1], [0, 1], [0, 0], [1, 0]] if top else [[0.01, 0.01]] * 4
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    vis = pb.createVisualShape(
        pb.GEOM_MESH, vertices=verts, indices=idx, uvs=uvs, normals=norms, rgbaColor=[1, 1, 1, 1], physicsClientId=c
    )
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hy, hz], physicsClientId=c)
    from pickfsm.protocols import PlanningError

    others = [world.grasp_point(o)[:2] for o in world.objects]
    for _ in range(500):
        xy = np.array([rng.uniform(0.42, 0.60), rng.uniform(-0.12, 0.12)])
        if all(np.linalg.norm(xy - o) >= 0.105 for o in others):
            break
    else:
        raise PlanningError("no free place for the box")
    yaw = float(rng.uniform(-math.pi / 2, math.pi / 2))
    body = pb.createMultiBody(
        0.08,
        col,
        vis,
        [float(xy[0]), float(xy[1]), hz + 0.001],
        pb.getQuaternionFromEuler([0, 0, yaw]),
        physicsClientId=c,
    )
    pb.changeDynamics(body, -1, lateralFriction=0.8, physicsClientId=c)
    tex = pb.loadTexture(str(texture), physicsClientId=c)
    pb.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=c)
    world.objects.append(SimObject(body, "box", "cuboid", None, False, (sx, sy, sz)))
    world.settle(0.3)
    return len(world.objects) - 1


def _candidate(world: Any, index: int) -> Any:
    """The grasp candidate of object `index` from the truth (the dataset knows its target)."""
    from pickfsm.perception.table_plane import grasp_pose
    from pickfsm.types import Candidate, Detection

    obj = world.objects[index]
    T = world.object_pose(obj)
    p = world.grasp_point(obj)
    if obj.bolt is not None and obj.upright:
        psi = 0.0
    else:
        axis = T[:3, 2] if obj.bolt is not None else T[:3, 0]
        psi = math.atan2(axis[1], axis[0])
        psi = (psi + math.pi / 2) % math.pi - math.pi / 2
    tool = np.array([p[0], p[1], max(p[2], 0.0105)])
    det = Detection(obj.category, 1.0, (0.0, 0.0, 1.0, 1.0))
    return Candidate(
        index, det, p, psi, grasp_pose(tool, psi), obj.category, obj.upright, (obj.size_m[0], obj.size_m[1])
    )


class _Occluder:
    """A visual-only plate slid across the line of sight to the target, then withdrawn."""

    def __init__(self, world: Any, rng: np.random.Generator, cover: float, t0: float, duration: float) -> None:
        import pybullet as pb

        self.pb, self.world = pb, world
        colour = [float(v) for v in rng.uniform(0.1, 0.9, 3)] + [1.0]
        self.half = 0.04
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[self.half, self.half, 0.002], rgbaColor=colour, physicsClientId=world.cid
        )
        self.body = pb.createMultiBody(0, -1, vis, [0, 0, -1.0], physicsClientId=world.cid)
        self.cover, self.t0, self.duration = cover, t0, duration
        self.side = rng.choice([-1.0, 1.0])
        self.axis = int(rng.integers(2))  # slide along the camera's x or y axis

    def place(self, t: float, target_xyz: np.ndarray, target_radius_m: float) -> None:
        """Put the plate where it should be at time t (hidden outside its window)."""
        pb, w = self.pb, self.world
        u = (t - self.t0) / self.duration
        if not 0.0 <= u <= 1.0:
            pb.resetBasePositionAndOrientation(self.body, [0, 0, -1.0], [0, 0, 0, 1], physicsClientId=w.cid)
            return
        T = w.camera_pose()
        cam = T[:3, 3]
        along = 0.45  # the plate's depth between camera and target, as a share of the distance
        centre = cam + along * (target_xyz - cam)
        # Its edge moves from outside the target to `cover` of it and back (a smooth in-and-out).
        depth = 1.0 - along
        r = target_radius_m * (1.0 - depth)  # the target's apparent half-size at the plate's depth
        half = self.half
        reach = math.sin(math.pi * u)  # 0 -> 1 -> 0
        edge = r * (1.0 + 0.6) - reach * (0.6 * r + 2.0 * r * self.cover)
        offset = self.side * (edge + half)
        d = T[:3, self.axis]
        pos = centre + offset * d
        R = T[:3, :3]
        quat = _quat_from_matrix(R)
        pb.resetBasePositionAndOrientation(self.body, pos.tolist(), quat, physicsClientId=w.cid)


def _quat_from_matrix(R: np.ndarray) -> list[float]:
    import pybullet as pb

    # pybullet has no matrix->quaternion: go through Euler angles (XYZ, as getQuaternionFromEuler expects).
    sy = math.hypot(R[0, 0], R[1, 0])
    if sy > 1e-6:
        ex, ey, ez = math.atan2(R[2, 1], R[2, 2]), math.atan2(-R[2, 0], sy), math.atan2(R[1, 0], R[0, 0])
    else:
        ex, ey, ez = math.atan2(-R[1, 2], R[1, 1]), math.atan2(-R[2, 0], sy), 0.0
    return list(pb.getQuaternionFromEuler([ex, ey, ez]))


# ----------------------------------------------------------------------- rendering one sequence


def render_sequence(  # noqa: C901 - issue 15: the scene setup moves to the pybullet backend
    spec: SequenceSpec,
    out_dir: Path,
    cell_path: Path = DEFAULT_CELL,
    rate_hz: float = 10.0,
    on_frame: Callable[[], None] | None = None,
) -> SequenceInfo:
    from pickfsm.config import mission_from_data
    from pickfsm.mission import MissionRun
    from pickfsm.protocols import PlanningError
    from pickfsm.registry import load_registry

    rng = np.random.default_rng(spec.seed)
    data = _mission_data(spec, cell_path, rng)
    data["cell"]["camera"]["rate_hz"] = rate_hz
    loaded = mission_from_data(data, load_registry(plugins=False), path=cell_path)
    run = MissionRun(loaded, seed=spec.seed)
    backend, services = run.backend, run.services
    world, oracle = backend.world, backend.oracle()
    seq_dir = out_dir / spec.name
    if seq_dir.exists():
        shutil.rmtree(seq_dir)  # a sequence rendered again must not keep frames of the previous try
    img_dir = seq_dir / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    try:
        if spec.target == "box":
            tex = seq_dir / "texture.png"
            _box_texture(WORDS[int(rng.integers(len(WORDS)))], rng, tex)
            index = _add_box_target(world, rng, tex)
            tex.unlink()
            order = [index]
        else:
            order = [int(i) for i in rng.permutation([i for i, o in enumerate(world.objects) if o.bolt is not None])]
        # The tracker starts from the survey frame: the target must be in plain view there
        # (with the turned mount the hand can hide part of the table).
        backend.camera.capture()
        order = [i for i in order if oracle.occlusion_ratio(i) <= MAX_START_OCCLUSION]
        if not order:
            raise PlanningError("the target is hidden in the survey frame")
        q = backend.arm.joint_state().q
        plan, errors = None, []
        for index in order:
            obj = world.objects[index]
            others = [_candidate(world, i) for i in range(len(world.objects)) if i != index]
            bin_spec = services.bin_for(obj.category) or services.bins[0]
            try:
                plan = services.planner.plan_pick_place(q, _candidate(world, index), bin_spec, others)
                break
            except PlanningError as exc:
                errors.append(f"{obj.category}: {exc}")
        if plan is None:
            raise PlanningError("no target can be picked: " + "; ".join(errors))
        radius = 0.5 * float(max(obj.size_m))
        occluder = None
        if spec.occluder:
            approach = plan.segment("cam_to_pregrasp").duration
            occluder = _Occluder(
                world, rng, spec.occluder_cover, float(rng.uniform(0.2, 0.5)) * approach, float(rng.uniform(1.2, 2.0))
            )
        period = 1.0 / rate_hz
        rows: list[str] = []
        occ: list[float] = []

        def capture() -> None:
            if occluder is not None:
                occluder.place(world.t, world.object_pose(obj)[:3, 3], radius)
            frame = backend.camera.capture()
            if frame is None:
                return
            full = oracle.full_silhouette(index)
            area = int(full.sum())
            if area == 0:
                rows.append("0,0,0,0")
                occ.append(1.0)
            else:
                ys, xs = np.nonzero(full)
                x0, y0, x1, y1 = int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())
                rows.append(f"{x0 + 1},{y0 + 1},{x1 - x0 + 1},{y1 - y0 + 1}")  # OTB: 1-based
                visible = int((oracle.masks().get(index, np.zeros_like(full)) & full).sum())
                occ.append(round(1.0 - visible / area, 4))
            path = img_dir / f"{len(rows):04d}.jpg"
            cv2.imwrite(str(path), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
            if on_frame is not None:
                on_frame()

        def run_for(seconds: float) -> None:
            for _ in range(max(1, int(round(seconds / period)))):
                backend.step(period)
                capture()

        def follow(segment: str) -> None:
            backend.arm.execute(plan.segment(segment))
            t_end = world.t + plan.segment(segment).duration + 0.05
            while backend.arm.is_moving() and world.t < t_end + 1.0:
                backend.step(period)
                capture()

        capture()  # the survey frame: the tracker starts here
        follow("cam_to_pregrasp")
        follow("pregrasp_to_grasp")
        backend.gripper.close(6.0)
        run_for(0.8)
        follow("grasp_to_lift")
        run_for(0.3)
    finally:
        backend.close()
    (seq_dir / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    (seq_dir / "occlusion.txt").write_text("\n".join(f"{v:.4f}" for v in occ) + "\n")
    mx = max(occ[1:], default=0.0)
    band_frames = sum(1 for v in occ if 0.3 <= v <= 0.7)
    band = band_frames > 0
    info = SequenceInfo(spec, len(rows), mx, band, obj.category, band_frames, notes)
    meta = {
        **asdict(spec),
        "frames": len(rows),
        "max_occlusion": mx,
        "covered_30_70": band,
        "frames_30_70": band_frames,
        "target_category": obj.category,
        "rate_hz": rate_hz,
        "ground_truth": "full projected outline of the target, clipped to the image; OTB 1-based",
    }
    (seq_dir / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return info


def generate(
    out_dir: Path,
    sequences: int,
    seed: int,
    cell_path: Path = DEFAULT_CELL,
    rate_hz: float = 10.0,
    on_frame: Callable[[], None] | None = None,
    on_sequence: Callable[[SequenceInfo], None] | None = None,
) -> list[SequenceInfo]:
    out_dir.mkdir(parents=True, exist_ok=True)
    infos = []
    from pickfsm.protocols import PlanningError

    for spec in plan_sequences(sequences, seed):
        info = None
        # A scene whose target cannot be reached, or is hidden at the start, is drawn again (new seed,
        # same kind of sequence);
        # one where the gripper does not cover 30-70% of the target for a while is rendered again
        # with the mount turned more (too little cover) or less (too much).
        for attempt in range(8):
            try:
                info = render_sequence(spec, out_dir, cell_path, rate_hz, on_frame)
            except PlanningError:
                spec = replace(spec, seed=spec.seed + 7919 * (attempt + 1))
                continue
            if info.band_frames >= MIN_BAND_FRAMES or attempt >= 4:
                break
            sign = 1.0 if spec.mount_yaw_deg >= 0 else -1.0
            turn = 5.0 if info.max_occlusion < 0.3 else -4.0
            yaw = float(np.clip(abs(spec.mount_yaw_deg) + turn, 20.0, 60.0))
            spec = replace(spec, mount_yaw_deg=round(sign * yaw, 2))
        if info is None:
            raise RuntimeError(f"{spec.name}: no reachable target in 8 scenes")
        infos.append(info)
        if on_sequence is not None:
            on_sequence(info)
    index = {
        "seed": seed,
        "sequences": [
            {
                **asdict(i.spec),
                "frames": i.frames,
                "max_occlusion": i.max_occlusion,
                "covered_30_70": i.covered_30_70,
                "frames_30_70": i.band_frames,
            }
            for i in infos
        ],
    }
    (out_dir / "dataset.json").write_text(json.dumps(index, indent=2) + "\n")
    return infos
