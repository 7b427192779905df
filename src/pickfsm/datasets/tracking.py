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
The bodies the sequence adds to the cell and the truth it reads come from
the backend's `tracking_scene()` (the pybullet backend's), never from the
simulator itself.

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


# ----------------------------------------------------------------------- rendering one sequence


def render_sequence(
    spec: SequenceSpec,
    out_dir: Path,
    cell_path: Path = DEFAULT_CELL,
    rate_hz: float = 10.0,
    on_frame: Callable[[], None] | None = None,
) -> SequenceInfo:
    """Run one approach and grasp in the pybullet cell and write its frames and ground truth."""
    rng = np.random.default_rng(spec.seed)
    run = _start_mission(spec, cell_path, rate_hz, rng)
    backend = run.backend
    seq_dir = out_dir / spec.name
    if seq_dir.exists():
        shutil.rmtree(seq_dir)  # a sequence rendered again must not keep frames of the previous try
    (seq_dir / "img").mkdir(parents=True, exist_ok=True)
    try:
        scene = _scene(backend)
        index, plan = _choose_target(spec, rng, run, scene, seq_dir)
        category = scene.category(index)
        if spec.occluder:
            approach = plan.segment("cam_to_pregrasp").duration
            t0, duration = float(rng.uniform(0.2, 0.5)) * approach, float(rng.uniform(1.2, 2.0))
            scene.add_occluder(rng, spec.occluder_cover, t0, duration)
        frames = _Frames(backend, scene, index, seq_dir / "img", rate_hz, on_frame)
        _approach_grasp_lift(backend, plan, frames)
    finally:
        backend.close()
    return _write_sequence(seq_dir, spec, frames, category, rate_hz)


def _start_mission(spec: SequenceSpec, cell_path: Path, rate_hz: float, rng: np.random.Generator) -> Any:
    """The mission of the sequence, built with its backend (the cell's, through the registry)."""
    from pickfsm.config import mission_from_data
    from pickfsm.mission import MissionRun
    from pickfsm.registry import load_registry

    data = _mission_data(spec, cell_path, rng)
    data["cell"]["camera"]["rate_hz"] = rate_hz
    loaded = mission_from_data(data, load_registry(plugins=False), path=cell_path)
    return MissionRun(loaded, seed=spec.seed)


def _scene(backend: Any) -> Any:
    """The backend's tracking scene: the target, the occluder and the truth the sequence needs."""
    make = getattr(backend, "tracking_scene", None)
    if make is None:
        raise ValueError(f"the tracking dataset is rendered in the pybullet cell, not on backend {backend.name!r}")
    return make()


def _choose_target(
    spec: SequenceSpec, rng: np.random.Generator, run: Any, scene: Any, seq_dir: Path
) -> tuple[int, Any]:
    """The target (a new box, or one of the bolts) and the plan that picks it.

    The tracker starts from the survey frame: the target must be in plain view
    there (with the turned mount the hand can hide part of the table)."""
    from pickfsm.protocols import PlanningError

    backend = run.backend
    if spec.target == "box":
        tex = seq_dir / "texture.png"
        _box_texture(WORDS[int(rng.integers(len(WORDS)))], rng, tex)
        order = [scene.add_box_target(rng, tex)]
        tex.unlink()
    else:
        order = [int(i) for i in rng.permutation(scene.bolts())]
    backend.camera.capture()
    oracle = backend.oracle()
    order = [i for i in order if oracle.occlusion_ratio(i) <= MAX_START_OCCLUSION]
    if not order:
        raise PlanningError("the target is hidden in the survey frame")
    q = backend.arm.joint_state().q
    errors = []
    for index in order:
        target, others = scene.candidates(index)
        category = scene.category(index)
        bin_spec = run.services.bin_for(category) or run.services.bins[0]
        try:
            return index, run.services.planner.plan_pick_place(q, target, bin_spec, others)
        except PlanningError as exc:
            errors.append(f"{category}: {exc}")
    raise PlanningError("no target can be picked: " + "; ".join(errors))


class _Frames:
    """The camera's frames at the dataset's rate, each written with the target's ground truth."""

    def __init__(
        self,
        backend: Any,
        scene: Any,
        index: int,
        img_dir: Path,
        rate_hz: float,
        on_frame: Callable[[], None] | None,
    ) -> None:
        self.backend, self.scene, self.index, self.img_dir = backend, scene, index, img_dir
        self.oracle = backend.oracle()
        self.period = 1.0 / rate_hz
        self.on_frame = on_frame
        self.rows: list[str] = []  # OTB boxes
        self.occ: list[float] = []  # share of the outline hidden

    def capture(self) -> None:
        self.scene.place_occluder(self.index)
        frame = self.backend.camera.capture()
        if frame is None:
            return
        full = self.oracle.full_silhouette(self.index)
        area = int(full.sum())
        if area == 0:
            self.rows.append("0,0,0,0")
            self.occ.append(1.0)
        else:
            ys, xs = np.nonzero(full)
            x0, y0, x1, y1 = int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())
            self.rows.append(f"{x0 + 1},{y0 + 1},{x1 - x0 + 1},{y1 - y0 + 1}")  # OTB: 1-based
            visible = int((self.oracle.masks().get(self.index, np.zeros_like(full)) & full).sum())
            self.occ.append(round(1.0 - visible / area, 4))
        path = self.img_dir / f"{len(self.rows):04d}.jpg"
        cv2.imwrite(str(path), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
        if self.on_frame is not None:
            self.on_frame()

    def run_for(self, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / self.period)))):
            self.backend.step(self.period)
            self.capture()

    def follow(self, segment: Any) -> None:
        """Execute a planned segment, capturing, until the arm stops (or a second past its end)."""
        arm, clock = self.backend.arm, self.backend.clock
        arm.execute(segment)
        t_end = clock.now() + segment.duration + 0.05
        while arm.is_moving() and clock.now() < t_end + 1.0:
            self.backend.step(self.period)
            self.capture()


def _approach_grasp_lift(backend: Any, plan: Any, frames: _Frames) -> None:
    """As the mission does it: from the survey frame (where its tracker starts) to the lift."""
    frames.capture()
    frames.follow(plan.segment("cam_to_pregrasp"))
    frames.follow(plan.segment("pregrasp_to_grasp"))
    backend.gripper.close(6.0)
    frames.run_for(0.8)
    frames.follow(plan.segment("grasp_to_lift"))
    frames.run_for(0.3)


def _write_sequence(seq_dir: Path, spec: SequenceSpec, frames: _Frames, category: str, rate_hz: float) -> SequenceInfo:
    rows, occ = frames.rows, frames.occ
    (seq_dir / "groundtruth_rect.txt").write_text("\n".join(rows) + "\n")
    (seq_dir / "occlusion.txt").write_text("\n".join(f"{v:.4f}" for v in occ) + "\n")
    mx = max(occ[1:], default=0.0)
    band_frames = sum(1 for v in occ if 0.3 <= v <= 0.7)
    band = band_frames > 0
    meta = {
        **asdict(spec),
        "frames": len(rows),
        "max_occlusion": mx,
        "covered_30_70": band,
        "frames_30_70": band_frames,
        "target_category": category,
        "rate_hz": rate_hz,
        "ground_truth": "full projected outline of the target, clipped to the image; OTB 1-based",
    }
    (seq_dir / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return SequenceInfo(spec, len(rows), mx, band, category, band_frames)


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
