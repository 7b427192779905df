"""Synthetic bolt detection datasets, rendered in the pybullet cell, in the YOLO layout (seed 001 §4.1).

    DIR/images/{train,val,test}/NAME.jpg    the eye-in-hand camera's colour image (640x480)
    DIR/labels/{train,val,test}/NAME.txt    one "class cx cy w h" row per visible bolt (0..1)
    DIR/depth/{train,val,test}/NAME.png     the camera's depth of the same view: a 16-bit PNG in
                                            steps of 0.0001 m (`DEPTH_UNIT_M`), 0 = no depth
    DIR/data.yaml                           the YOLO data file: the subsets and the five classes
    DIR/meta.json                           how it was made: the plan of every scene, and per
                                            image its scene, what the cell stamps on a frame
                                            (`camera`: K, T_base_cam, T_base_tool,
                                            gripper_opening_m) and its bolts (the truth)

YOLO tools read `images/` and `labels/` only; `depth/` and the robot state are
there so that depth-based perception can be scored on exactly the images the
learned detector is: `read_frame(DIR, subset, NAME)` gives back the
`pickfsm.types.Frame` the cell's camera would have delivered.

The seed's dataset has two parts: a *controlled* one (five bolt categories,
~400 images each, no stacking, no background clutter) and a *challenging*
external test set (illumination variation, clustered bolts, partial occlusion,
reflective surfaces, cluttered backgrounds). `--split` picks which to render.

Scenes: one world (the cell's Panda, table and camera) per scene, and several
views of it, the arm's joints set directly to put the camera 0.485–0.525 m over
the table looking down 21–29° from the vertical (around the mission's survey
view: the `CAMERA_*` ranges), the bolts laid out again
for each view. Whole scenes go to train, val or test (as the seed keeps one
acquisition sequence in one subset). All of it follows from the seed:
`plan_dataset` is a pure function of it (no simulator), and each view's
placements are drawn from its own seeded stream.

The images are what the cell's camera gives (its colour noise and JPEG stream)
of what the simulator renders; the challenging part adds exposure (gain,
gamma), motion blur and sensor noise to them. The depth is the camera's too
(the backend's stereo noise model on the rendered depth: holes on the metal,
at grazing angles and beside depth edges, its z16 stream), the same for both
parts (a stereo matcher does not see the colour effects), drawn from a stream
of its own so that the colour images are the same with or without it.

The labels come from the renderer's segmentation mask: the box of each bolt's
visible pixels (the YOLO convention for a partly hidden object); a bolt with
fewer than `MIN_VISIBLE_PX` visible pixels, or less than `MIN_VISIBLE_FRACTION`
of its unoccluded outline, gets no row. The dataset reaches the cell's dressing
through the backend's `bolt_scene()`, never by importing the backend.

Writing: everything goes to `DIR/.incomplete/` first, then moves into place,
`meta.json` last; an interrupted run leaves only `DIR/.incomplete/`. A folder
already holding a dataset (or an unfinished run) is refused unless `overwrite`.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from pickfsm.depthpng import decode_depth_png
from pickfsm.types import Frame

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CELL = ROOT / "configs" / "pybullet_cell.yaml"

Split = Literal["controlled", "challenging"]
CLASSES = ("M4x20", "M6x30", "M8x40", "M10x50", "M12x60")  # the cell's bolt categories, in its order
SUBSETS = ("train", "val", "test")
VIEWS_PER_SCENE: dict[str, int] = {"controlled": 6, "challenging": 4}
MAX_IMAGES = 100_000
MIN_VISIBLE_PX = 25
# The camera around the mission's survey view (0.505 m above the table, 25° from the vertical
# towards +x, looking at (0.50, 0)). The five categories are nearly one shape at five sizes, so the
# detector tells them by their size in the image; from a tilted camera that size also depends on
# where in the image a bolt lies (1.4x from top to bottom), which the network can learn only if
# the views keep the survey's geometry: a small jitter of each pose parameter, not any view.
CAMERA_LOOK_AT_M = ((0.47, 0.53), (-0.03, 0.03))
CAMERA_HEIGHT_M = (0.485, 0.525)
CAMERA_TILT_DEG = (21.0, 29.0)
CAMERA_AZIMUTH_DEG = (-8.0, 8.0)
CAMERA_ROLL_DEG = (-8.0, 8.0)
MIN_VISIBLE_FRACTION = 0.3
CONTROLLED_JPEG = 92
OURS = ("images", "labels", "depth", "data.yaml", "meta.json", ".incomplete")  # what a run writes in DIR
KINDS = ("images", "labels", "depth")  # the per-image folders
DEPTH_UNIT_M = 1e-4  # the z16 step of the depth PNGs (the cell camera's own default)
STAGING = ".incomplete"
DISTRACTOR_SIZES = {"nut": (0.007, 0.019), "washer": (0.009, 0.024), "box": (0.012, 0.045), "pin": (0.003, 0.008)}
TEXTURES = ("noise", "wood", "grid", "speckle")


# ----------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class BoltPlan:
    category: str
    upright: bool


@dataclass(frozen=True)
class ViewPlan:
    """One image: the camera's pose, the bolts, and (challenging) what makes it hard."""

    view: int
    seed: int
    look_at: tuple[float, float]
    height_m: float
    tilt_deg: float
    azimuth_deg: float
    roll_deg: float
    bolts: tuple[BoltPlan, ...]
    apart_m: float = 0.02  # the least gap between bolts laid out apart
    avoid_fingers: bool = True  # keep the bolts clear of the fingers in the image
    clusters: bool = False  # bolts in touching groups (side by side, crossing)
    finger_opening_m: float | None = None  # a bolt tucked under a finger, the fingers opened this far
    plate_cover: float | None = None  # a plate over about this share of one bolt
    gain: float = 1.0
    gamma: float = 1.0
    blur_px: int = 0  # motion blur: a line kernel this long
    blur_deg: float = 0.0
    noise_sigma: float = 0.0  # Gaussian noise on top of the camera's, 8-bit levels
    jpeg_quality: int = CONTROLLED_JPEG


@dataclass(frozen=True)
class LightPlan:
    direction: tuple[float, float, float]
    colour: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float
    shadows: bool


@dataclass(frozen=True)
class PatchPlan:
    """A sheet on the table under the views: a flat colour or a generated texture."""

    texture: str | None
    colour: tuple[float, float, float]
    centre: tuple[float, float]
    size_m: tuple[float, float]
    yaw: float


@dataclass(frozen=True)
class DistractorPlan:
    kind: str  # nut | washer | box | pin
    size_m: float
    colour: tuple[float, float, float] | None  # None: the bolts' shiny metal


@dataclass(frozen=True)
class ScenePlan:
    scene: int
    subset: str
    seed: int
    views: tuple[ViewPlan, ...]
    light: LightPlan | None = None  # None: the cell's default light
    shine: float | None = None  # the bolts' specular colour (None: the cell's)
    patch: PatchPlan | None = None
    distractors: tuple[DistractorPlan, ...] = ()

    def pool(self) -> list[str]:
        """The bolts the scene's world holds: per category, as many as its busiest view shows."""
        need = {c: max(sum(b.category == c for b in v.bolts) for v in self.views) for c in CLASSES}
        return [c for c in CLASSES for _ in range(need[c])]


def plan_dataset(
    split: Split, n: int, seed: int, val_fraction: float = 0.15, test_fraction: float = 0.15
) -> list[ScenePlan]:
    """The scenes of an `n`-image dataset: a pure function of the seed (no simulator)."""
    if n < 1:
        raise ValueError("n must be at least 1")
    rng = np.random.default_rng(seed)
    per = VIEWS_PER_SCENE[split]
    sizes = [per] * (n // per) + ([n % per] if n % per else [])
    subsets = assign_subsets(len(sizes), val_fraction, test_fraction, rng)
    counts = [_bolt_count(split, rng) for _ in range(n)]
    cats = _balanced_categories(sum(counts), rng)
    scenes, start = [], 0
    for s, size in enumerate(sizes):
        views = []
        for v in range(size):
            k = counts[start + v]
            mine, cats = cats[:k], cats[k:]
            views.append(_view(split, v, mine, rng))
        start += size
        scenes.append(_scene(split, s, subsets[s], tuple(views), rng))
    return scenes


def assign_subsets(scenes: int, val_fraction: float, test_fraction: float, rng: np.random.Generator) -> list[str]:
    """Train, val or test for each scene, whole scenes only, in the given shares (at least one scene
    each for a share above zero once there are three scenes)."""
    if val_fraction < 0 or test_fraction < 0 or val_fraction + test_fraction >= 1:
        raise ValueError("val and test fractions must be at least 0, and leave scenes for training")
    n_test, n_val = (_share(scenes, f) for f in (test_fraction, val_fraction))
    order = rng.permutation(scenes)
    out = ["train"] * scenes
    for k, i in enumerate(order):
        out[int(i)] = "test" if k < n_test else "val" if k < n_test + n_val else "train"
    return out


def _share(scenes: int, fraction: float) -> int:
    k = int(round(fraction * scenes))
    return 1 if k == 0 and fraction > 0 and scenes >= 3 else k


def _bolt_count(split: Split, rng: np.random.Generator) -> int:
    if split == "controlled":
        return int(rng.integers(1, 5))
    return int(rng.choice([2, 3, 4, 5, 6, 7], p=[0.1, 0.2, 0.25, 0.2, 0.15, 0.1]))


def _balanced_categories(total: int, rng: np.random.Generator) -> list[str]:
    """`total` categories, each class as often as the others (±1), in a shuffled order."""
    rounds = -(-total // len(CLASSES))
    seq = [CLASSES[int(i)] for _ in range(rounds) for i in rng.permutation(len(CLASSES))]
    return seq[:total]


def _view(split: Split, v: int, cats: list[str], rng: np.random.Generator) -> ViewPlan:
    upright_p = 0.5 if split == "controlled" else 0.4
    pose = _camera_pose(rng)
    bolts = tuple(BoltPlan(c, bool(rng.random() < upright_p)) for c in cats)
    view_seed = int(rng.integers(1 << 31))
    if split == "controlled":
        return ViewPlan(v, view_seed, bolts=bolts, **pose)
    hard: dict[str, Any] = {
        "apart_m": 0.006,
        "avoid_fingers": False,
        "clusters": bool(rng.random() < 0.6),
        "finger_opening_m": round(float(rng.uniform(0.0, 0.04)), 4) if rng.random() < 0.35 else None,
        "plate_cover": round(float(rng.uniform(0.3, 0.65)), 3) if rng.random() < 0.25 else None,
        "gain": round(float(rng.uniform(0.55, 1.45)), 3),
        "gamma": round(float(rng.uniform(0.65, 1.5)), 3),
        "blur_px": int(rng.integers(3, 16)) if rng.random() < 0.4 else 0,
        "blur_deg": round(float(rng.uniform(0.0, 180.0)), 1),
        "noise_sigma": round(float(rng.uniform(1.0, 9.0)), 2),
        "jpeg_quality": int(rng.integers(40, 96)),
    }
    return ViewPlan(v, view_seed, bolts=bolts, **pose, **hard)


def _scene(split: Split, s: int, subset: str, views: tuple[ViewPlan, ...], rng: np.random.Generator) -> ScenePlan:
    scene_seed = int(rng.integers(1 << 31))
    if split == "controlled":
        return ScenePlan(s, subset, scene_seed, views)
    reflective = bool(rng.random() < 0.5)
    el, az = math.radians(float(rng.uniform(25, 90))), float(rng.uniform(-math.pi, math.pi))
    tint = [(1.0, 1.0, 1.0), (1.0, 0.85, 0.65), (0.75, 0.85, 1.0)][int(rng.integers(3))]
    colour = _rgb([float(np.clip(t + rng.normal(0, 0.05), 0.5, 1.0)) for t in tint])
    light = LightPlan(
        (round(math.cos(el) * math.cos(az), 4), round(math.cos(el) * math.sin(az), 4), round(math.sin(el), 4)),
        colour,
        round(float(rng.uniform(0.25, 0.8)), 3),
        round(float(rng.uniform(0.2, 0.8)), 3),
        round(float(rng.uniform(0.6, 1.5) if reflective else rng.uniform(0.02, 0.3)), 3),
        bool(rng.random() < 0.3),
    )
    shine = 1.0 if reflective else round(float(rng.uniform(0.4, 0.9)), 3)
    centre = np.mean([v.look_at for v in views], axis=0)
    patch = _patch(rng, centre) if rng.random() < 0.6 else None
    distractors = _distractors(rng) if rng.random() < 0.7 else ()
    return ScenePlan(s, subset, scene_seed, views, light, shine, patch, distractors)


def _rgb(c: list[float]) -> tuple[float, float, float]:
    return (round(c[0], 3), round(c[1], 3), round(c[2], 3))


def _patch(rng: np.random.Generator, centre: np.ndarray) -> PatchPlan:
    texture = None if rng.random() < 0.3 else TEXTURES[int(rng.integers(len(TEXTURES)))]
    return PatchPlan(
        texture,
        _rgb(rng.uniform(0.1, 0.9, 3).tolist()),
        (round(float(centre[0] + rng.uniform(-0.1, 0.1)), 4), round(float(centre[1] + rng.uniform(-0.1, 0.1)), 4)),
        (round(float(rng.uniform(0.25, 0.7)), 3), round(float(rng.uniform(0.25, 0.7)), 3)),
        round(float(rng.uniform(-math.pi, math.pi)), 4),
    )


def _distractors(rng: np.random.Generator) -> tuple[DistractorPlan, ...]:
    out = []
    for _ in range(int(rng.integers(2, 9))):
        kind = ("nut", "washer", "box", "pin")[int(rng.choice(4, p=[0.3, 0.25, 0.25, 0.2]))]
        lo, hi = DISTRACTOR_SIZES[kind]
        metal = kind != "box" and rng.random() < 0.65
        colour = None if metal else _rgb(rng.uniform(0.05, 0.95, 3).tolist())
        out.append(DistractorPlan(kind, round(float(rng.uniform(lo, hi)), 4), colour))
    return tuple(out)


# ----------------------------------------------------------------------- image effects


def exposure(rgb: np.ndarray, gain: float, gamma: float) -> np.ndarray:
    """A camera's exposure and tone curve: out = 255 · (gain · in / 255) ** gamma."""
    if gain == 1.0 and gamma == 1.0:
        return rgb
    x = np.arange(256, dtype=np.float32) / 255.0
    lut = np.clip(255.0 * np.clip(gain * x, 0, 1) ** gamma + 0.5, 0, 255).astype(np.uint8)
    return cv2.LUT(rgb, lut)


def motion_blur(rgb: np.ndarray, length_px: int, angle_deg: float) -> np.ndarray:
    """A straight camera shake of `length_px` pixels along `angle_deg`."""
    if length_px < 2:
        return rgb
    k = np.zeros((length_px, length_px), np.float32)
    c = (length_px - 1) / 2
    dx, dy = math.cos(math.radians(angle_deg)) * c, math.sin(math.radians(angle_deg)) * c
    cv2.line(k, (round(c - dx), round(c - dy)), (round(c + dx), round(c + dy)), 1.0, 1)
    return cv2.filter2D(rgb, -1, k / k.sum(), borderType=cv2.BORDER_REFLECT)


def sensor_noise(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma <= 0:
        return rgb
    noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(rgb.astype(np.float32) + noise, 0, 255).astype(np.uint8)


def texture_image(kind: str, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A table surface (BGR): stained `noise`, `wood` grain, a cutting mat's `grid`, `speckle`d concrete."""
    base = rng.uniform(40, 220, 3).astype(np.float32)
    coarse = cv2.resize(rng.random((8, 8), dtype=np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    fine = rng.random((size, size), dtype=np.float32)
    if kind == "wood":
        y = np.arange(size, dtype=np.float32)[:, None]
        grain = 0.5 + 0.5 * np.sin(y * float(rng.uniform(0.15, 0.5)) + 6.0 * coarse)
        shade = 0.55 + 0.45 * grain + 0.08 * fine
    elif kind == "grid":
        step = int(rng.integers(12, 33))
        lines = (np.arange(size) % step < 2).astype(np.float32)
        shade = 0.75 + 0.05 * fine + 0.5 * np.maximum(lines[:, None], lines[None, :])
    elif kind == "speckle":
        shade = 0.75 + 0.25 * coarse + 0.5 * (fine - 0.5) * (fine > 0.7)
    else:
        shade = 0.5 + 0.8 * coarse + 0.1 * fine
    return np.clip(shade[:, :, None] * base[None, None, :], 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------- rendering


@dataclass
class ImageInfo:
    name: str
    subset: str
    scene: int
    boxes: int
    record: dict[str, Any] = field(default_factory=dict)


def _start_backend(plan: ScenePlan, cell_path: Path, registry: Any = None) -> tuple[Any, Any]:
    """The pybullet cell of the scene (its bolts parked off the table), built through the registry;
    with the mission's config (for the camera's intrinsics)."""
    from pickfsm.build import BuildContext, bins_from_config
    from pickfsm.config import mission_from_data, read_yaml
    from pickfsm.registry import load_registry

    cell = read_yaml(cell_path)
    if isinstance(cell, dict) and isinstance(cell.get("backend"), dict):
        cell["backend"]["settle_s"] = 0.0  # nothing moves: the views set poses directly
    pool = plan.pool() or [CLASSES[0]]
    bolts = [{"category": c, "position_m": [0.9, round(-0.7 + 0.02 * i, 3)]} for i, c in enumerate(pool)]
    data = {
        "version": 1,
        "name": f"bolts-scene-{plan.scene}",
        "cell": cell,
        "scenario": {"bolts": bolts},
        "bins": {"all": {"position_m": [0.0, 0.62, 0.0], "categories": list(CLASSES)}},
    }
    loaded = mission_from_data(data, registry or load_registry(plugins=False), path=cell_path)
    build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), plan.seed)
    return loaded.backend.info.factory(loaded.backend.params, build), loaded.config


def _bolt_scene(backend: Any) -> Any:
    make = getattr(backend, "bolt_scene", None)
    if make is None:
        raise ValueError(f"the bolt dataset is rendered in the pybullet cell, not on backend {backend.name!r}")
    scene = make()
    if tuple(scene.categories()) != CLASSES:
        raise ValueError(f"the cell's bolt categories {list(scene.categories())} are not the dataset's {list(CLASSES)}")
    return scene


def _dress(scene: Any, plan: ScenePlan, staging: Path) -> None:
    """The scene's light, the bolts' shine, the table patch and the distractors (challenging)."""
    if plan.light is not None:
        li = plan.light
        scene.set_light(li.direction, li.colour, li.ambient, li.diffuse, li.specular, li.shadows)
    if plan.shine is not None:
        scene.set_shine(plan.shine)
    if plan.patch is not None:
        p = plan.patch
        tex = None
        if p.texture is not None:
            tex = staging / f"texture_{plan.scene}.png"
            cv2.imwrite(str(tex), texture_image(p.texture, np.random.default_rng([plan.seed, 1])))
        scene.lay_patch(p.centre, p.size_m, p.yaw, (*p.colour, 1.0), tex)
        if tex is not None:
            tex.unlink()
    for d in plan.distractors:
        scene.add_distractor(d.kind, d.size_m, None if d.colour is None else (*d.colour, 1.0))


class _Pool:
    """The scene's bolts by category; each view takes the ones it shows."""

    def __init__(self, bolts: list[tuple[int, str]]) -> None:
        self.bolts = bolts

    def take(self, plans: tuple[BoltPlan, ...]) -> list[tuple[int, bool]]:
        free = list(self.bolts)
        out = []
        for b in plans:
            k = next(k for k, (_, c) in enumerate(free) if c == b.category)
            out.append((free.pop(k)[0], b.upright))
        return out


def _camera_pose(rng: np.random.Generator) -> dict[str, Any]:
    """A camera pose near the survey view (the `CAMERA_*` ranges)."""
    (x0, x1), (y0, y1) = CAMERA_LOOK_AT_M
    return {
        "look_at": (round(float(rng.uniform(x0, x1)), 4), round(float(rng.uniform(y0, y1)), 4)),
        "height_m": round(float(rng.uniform(*CAMERA_HEIGHT_M)), 4),
        "tilt_deg": round(float(rng.uniform(*CAMERA_TILT_DEG)), 2),
        "azimuth_deg": round(float(rng.uniform(*CAMERA_AZIMUTH_DEG)), 2),
        "roll_deg": round(float(rng.uniform(*CAMERA_ROLL_DEG)), 2),
    }


def _aim(scene: Any, view: ViewPlan, rng: np.random.Generator) -> dict[str, Any]:
    """Put the camera where the view asks; a pose the arm cannot reach is drawn again nearby."""
    pose: tuple[tuple[float, float], float, float, float, float] = (
        view.look_at,
        view.height_m,
        view.tilt_deg,
        view.azimuth_deg,
        view.roll_deg,
    )
    for attempt in range(12):
        if scene.aim(*pose):
            return {"as_planned": attempt == 0, "look_at": list(pose[0]), "height_m": pose[1], "tilt_deg": pose[2]}
        again = _camera_pose(rng)
        pose = (again["look_at"], again["height_m"], again["tilt_deg"], again["azimuth_deg"], again["roll_deg"])
    raise RuntimeError(f"view {view.view}: the arm reaches no camera pose over the table")


def _lay_out(scene: Any, view: ViewPlan, bolts: list[tuple[int, bool]], rng: np.random.Generator) -> None:
    """Controlled: each bolt alone, 2 cm clear of the others and of the fingers in the image.
    Challenging: one bolt under a finger, the others in touching groups of 2-3 or apart."""
    if view.finger_opening_m is None and not view.clusters:
        for b in bolts:
            scene.place(rng, [b], view.apart_m, view.avoid_fingers)
        return
    rest = list(bolts)
    if view.finger_opening_m is not None and rest:
        at = scene.under_finger_px(rng)
        if at is not None:
            scene.place(rng, [rest.pop(0)], 0.003, False, at_px=at)
    while rest:
        k = min(len(rest), int(rng.integers(2, 4))) if view.clusters else 1
        group, rest = rest[:k], rest[k:]
        placed = scene.place(rng, group, 0.004, False, cluster_gap_m=(0.0005, 0.004), cross=rng.random() < 0.35)
        if not placed and len(group) > 1:
            for b in group:
                scene.place(rng, [b], 0.004, False)


def _truth(backend: Any, scene: Any, boxes: list[Any]) -> list[dict[str, Any]]:
    """Each placed bolt: the oracle's position (mid-shank) and pose, and what the image shows of it."""
    objects = backend.oracle().objects()
    upright = dict(scene.placed())
    out = []
    for b in boxes:
        o = objects[b.index]
        out.append(
            {
                "category": b.category,
                "upright": bool(upright[b.index]),
                "position_m": [round(float(v), 5) for v in o.grasp_point],
                "T_base_bolt": np.round(o.T_base_object, 6).tolist(),
                "box_px": list(b.box) if b.box is not None else None,
                "visible_px": b.visible_px,
                "full_px": b.full_px,
                "visible_fraction": round(b.visible_fraction, 4),
                "labelled": labelled(b.visible_px, b.visible_fraction),
            }
        )
    return out


def labelled(visible_px: int, visible_fraction: float) -> bool:
    """Whether a bolt shows enough of itself to be labelled."""
    return visible_px >= MIN_VISIBLE_PX and visible_fraction >= MIN_VISIBLE_FRACTION


def label_rows(bolts: list[dict[str, Any]], size: tuple[int, int]) -> list[str]:
    """YOLO rows (class cx cy w h, normalised, 6 decimals) of the labelled bolts."""
    w, h = size
    rows = []
    for b in bolts:
        if not b["labelled"]:
            continue
        x0, y0, x1, y1 = b["box_px"]
        cx, cy, bw, bh = (x0 + x1 + 1) / 2 / w, (y0 + y1 + 1) / 2 / h, (x1 - x0 + 1) / w, (y1 - y0 + 1) / h
        rows.append(f"{CLASSES.index(b['category'])} {cx:.6f} {cy:.6f} {bw:.6f} {bh:.6f}")
    return rows


def _render_view(backend: Any, scene: Any, pool: _Pool, plan: ScenePlan, view: ViewPlan, staging: Path) -> ImageInfo:
    rng = np.random.default_rng(view.seed)
    scene.clear()
    camera = _aim(scene, view, rng)
    scene.set_fingers(0.04 if view.finger_opening_m is None else view.finger_opening_m)
    _lay_out(scene, view, pool.take(view.bolts), rng)
    for d in range(len(plan.distractors)):
        scene.scatter(rng, d, float(rng.uniform(0.0005, 0.01)))
    placed = [i for i, _ in scene.placed()]
    if view.plate_cover is not None and placed:
        scene.cover(rng, placed[int(rng.integers(len(placed)))], view.plate_cover)
    shot = scene.capture()
    rgb = motion_blur(exposure(shot.rgb, view.gain, view.gamma), view.blur_px, view.blur_deg)
    rgb = sensor_noise(scene.as_camera(rgb), view.noise_sigma, rng)
    bolts = _truth(backend, scene, shot.boxes)
    size = (rgb.shape[1], rgb.shape[0])
    rows = label_rows(bolts, size)
    name = f"s{plan.scene:04d}_v{view.view}"
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, view.jpeg_quality])
    (staging / "images" / plan.subset / f"{name}.jpg").write_bytes(jpg.tobytes())
    (staging / "labels" / plan.subset / f"{name}.txt").write_text("".join(r + "\n" for r in rows))
    # The depth's own stream: drawing it from the view's or the camera's would change the colour noise.
    depth = scene.camera_depth(shot, np.random.default_rng([view.seed, 2]))
    (staging / "depth" / plan.subset / f"{name}.png").write_bytes(scene.depth_png(depth, DEPTH_UNIT_M))
    camera["T_base_cam"] = np.round(shot.T_base_cam, 6).tolist()
    camera["finger_opening_m"] = 0.04 if view.finger_opening_m is None else view.finger_opening_m
    camera.update(_stamped(shot))
    record = {"name": name, "subset": plan.subset, "scene": plan.scene, "view": view.view, "camera": camera}
    record.update(bolts=bolts, not_placed=len(view.bolts) - len(placed))
    return ImageInfo(name, plan.subset, plan.scene, len(rows), record)


def _stamped(shot: Any) -> dict[str, Any]:
    """What a real cell stamps on a frame besides T_base_cam: the intrinsics and the robot state
    (the tool pose and the fingers' opening: a depth segmenter's self filter needs them)."""
    return {
        "K": np.round(shot.K, 6).tolist(),
        "T_base_tool": np.round(shot.T_base_tool, 6).tolist(),
        "gripper_opening_m": round(float(shot.gripper_opening_m), 6),
    }


def render_scene(
    plan: ScenePlan,
    staging: Path,
    cell_path: Path = DEFAULT_CELL,
    on_image: Callable[[ImageInfo], None] | None = None,
    registry: Any = None,
) -> tuple[list[ImageInfo], dict[str, Any]]:
    """Build the scene's world, render its views into `staging`; the images and the camera's model."""
    backend, config = _start_backend(plan, cell_path, registry)
    infos = []
    try:
        scene = _bolt_scene(backend)
        _dress(scene, plan, staging)
        pool = _Pool([b for b in scene.bolts()])
        for view in plan.views:
            infos.append(_render_view(backend, scene, pool, plan, view, staging))
            if on_image is not None:
                on_image(infos[-1])
    finally:
        backend.close()
    cam = config.cell.camera
    return infos, {"width": cam.width, "height": cam.height, "K": np.round(cam.K, 6).tolist()}


# ----------------------------------------------------------------------- the dataset folder


def output_problem(out_dir: Path, overwrite: bool) -> str | None:
    """Why `out_dir` cannot take the dataset (None: it can): it holds files a run does not write,
    or a dataset or an unfinished run and `overwrite` is not given."""
    if not out_dir.is_dir():
        return None
    entries = sorted(p.name for p in out_dir.iterdir())
    foreign = [e for e in entries if e not in OURS]
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        return f"the folder holds {foreign[0]!r}{more}, not of a bolts dataset; choose a new or empty folder"
    if entries and not overwrite:
        what = "a bolts dataset" if "meta.json" in entries else f"an unfinished run ({STAGING})"
        return f"the folder holds {what}; give --overwrite to replace it"
    return None


def _prepare(out_dir: Path, overwrite: bool) -> Path:
    problem = output_problem(out_dir, overwrite)
    if problem:
        raise FileExistsError(f"{out_dir}: {problem}")
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in OURS:
        path = out_dir / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
    staging = out_dir / STAGING
    for kind in KINDS:
        for subset in SUBSETS:
            (staging / kind / subset).mkdir(parents=True)
    return staging


def _data_yaml() -> str:
    names = ", ".join(CLASSES)
    return f"path: .\ntrain: images/train\nval: images/val\ntest: images/test\nnc: {len(CLASSES)}\nnames: [{names}]\n"


def _finish(out_dir: Path, staging: Path, meta: dict[str, Any]) -> None:
    """Move the images, labels and depth into place, then data.yaml, then meta.json (the run is complete)."""
    from pickfsm.safeio import write_atomic

    for kind in KINDS:
        os.replace(staging / kind, out_dir / kind)
    write_atomic(out_dir / "data.yaml", _data_yaml())
    write_atomic(out_dir / "meta.json", json.dumps(meta, indent=1) + "\n")
    shutil.rmtree(staging)


@dataclass
class DatasetInfo:
    images: int
    boxes: int
    per_subset: dict[str, int]
    per_class: dict[str, int]
    seconds: float


def generate(
    out_dir: Path,
    split: Split,
    n: int,
    seed: int,
    cell_path: Path = DEFAULT_CELL,
    val_fraction: float = 0.15,
    test_fraction: float = 0.15,
    overwrite: bool = False,
    on_image: Callable[[ImageInfo], None] | None = None,
) -> DatasetInfo:
    """Render the dataset into `out_dir` (refused if it holds one already, unless `overwrite`)."""
    t0 = time.perf_counter()
    scenes = plan_dataset(split, n, seed, val_fraction, test_fraction)
    from pickfsm.registry import load_registry

    registry = load_registry(plugins=False)
    staging = _prepare(out_dir, overwrite)
    infos: list[ImageInfo] = []
    camera: dict[str, Any] = {}
    for plan in scenes:
        done, camera = render_scene(plan, staging, cell_path, on_image, registry)
        infos += done
    meta = {
        "split": split,
        "seed": seed,
        "n": n,
        "val_fraction": val_fraction,
        "test_fraction": test_fraction,
        "classes": list(CLASSES),
        "camera": camera,
        "depth": {"folder": "depth", "format": "png16", "unit_m": DEPTH_UNIT_M, "no_depth": 0},
        "label_rule": f"visible pixels >= {MIN_VISIBLE_PX} and >= {MIN_VISIBLE_FRACTION} of the unoccluded outline",
        "scenes": [{k: v for k, v in asdict(s).items() if k != "views"} | {"views": len(s.views)} for s in scenes],
        "views": [asdict(v) | {"scene": s.scene} for s in scenes for v in s.views],
        "images": [i.record for i in infos],
    }
    _finish(out_dir, staging, meta)
    per_class = {c: 0 for c in CLASSES}
    for i in infos:
        for b in i.record["bolts"]:
            per_class[b["category"]] += int(b["labelled"])
    per_subset = {s: sum(1 for i in infos if i.subset == s) for s in SUBSETS}
    return DatasetInfo(len(infos), sum(i.boxes for i in infos), per_subset, per_class, time.perf_counter() - t0)


# ----------------------------------------------------------------------- reading an image back


def read_frame(dataset_dir: Path, subset: str, name: str) -> Frame:
    """Image `name` of `subset` as the cell's camera delivered it: RGB, depth (NaN where none), K,
    T_base_cam, T_base_tool and the gripper opening, so any perception component runs on it.

    `seq` is the image's index in meta.json and `stamp` the moment it was read (as a live camera
    stamps its frames): a component that caches its work per frame (seq, stamp) sees each read as
    a new frame. A dataset made before depth was written gives depth and the robot state as None."""
    folder = Path(dataset_dir)
    index, record, unit = _image_record(folder, subset, name)
    rgb = cv2.imread(str(folder / "images" / subset / f"{name}.jpg"), cv2.IMREAD_COLOR)
    if rgb is None:
        raise FileNotFoundError(f"{folder}: cannot read images/{subset}/{name}.jpg")
    depth = None
    if unit is not None:
        depth = decode_depth_png((folder / "depth" / subset / f"{name}.png").read_bytes(), unit)
    cam = record["camera"]
    tool = cam.get("T_base_tool")
    return Frame(
        cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB),
        depth,
        np.array(cam["K"] if "K" in cam else _meta(folder)[2], dtype=float),
        np.array(cam["T_base_cam"], dtype=float),
        time.monotonic(),
        index,
        T_base_tool=None if tool is None else np.array(tool, dtype=float),
        gripper_opening_m=cam.get("gripper_opening_m"),
    )


def _image_record(folder: Path, subset: str, name: str) -> tuple[int, dict[str, Any], float | None]:
    """(index in meta.json, the image's record, the depth unit or None where there is no depth)."""
    images, unit, _ = _meta(folder)
    found = images.get((subset, name))
    if found is None:
        raise FileNotFoundError(f"{folder}: meta.json lists no image {subset}/{name}")
    return found[0], found[1], unit


def _meta(folder: Path) -> tuple[dict[tuple[str, str], tuple[int, dict[str, Any]]], float | None, list[Any]]:
    path = folder / "meta.json"
    try:
        st = path.stat()
    except FileNotFoundError:
        raise FileNotFoundError(f"{folder}: no meta.json (not a bolts dataset, or an unfinished run)") from None
    return _read_meta(str(path.resolve()), st.st_mtime_ns, st.st_size)


@lru_cache(maxsize=4)
def _read_meta(
    path: str, mtime_ns: int, size: int
) -> tuple[dict[tuple[str, str], tuple[int, dict[str, Any]]], float | None, list[Any]]:
    """meta.json indexed by (subset, name), read once per version of the file (a large dataset's
    meta.json takes a while to parse; the mtime and size in the key see it rewritten)."""
    meta = json.loads(Path(path).read_text())
    images = {(im["subset"], im["name"]): (i, im) for i, im in enumerate(meta["images"])}
    depth = meta.get("depth")
    return images, (float(depth["unit_m"]) if depth else None), meta["camera"]["K"]
