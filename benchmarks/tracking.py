"""Tracker speed on one core: 640x480 RGB frames, a textured target of about 80x80 px.

The target drifts and grows slowly over a textured background (300 frames by
default); every tracker runs the same frames in this process, with OpenCV and
the BLAS libraries held to one thread. Time is the tracker's own (init and
updates; frame synthesis excluded). Prints FPS and ms/frame per tracker and,
last, `partcf/<peer>: X` speed ratios against each OpenCV peer present.
Goal: partcf >= 150 FPS (not the bottleneck of a 30 Hz camera loop).

    python benchmarks/tracking.py [--frames N] [--trackers partcf,dcf,csrt,kcf,mil] [--size 80]

CSRT and KCF need opencv-contrib-python-headless; missing peers are listed and skipped.
"""

from __future__ import annotations

import argparse
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pickfsm.tracking import make_tracker_factory, tracker_registry  # noqa: E402


def frames(n: int, size: int, seed: int = 0) -> tuple[list[np.ndarray], tuple[float, float, float, float]]:
    rng = np.random.default_rng(seed)
    bg = cv2.GaussianBlur((rng.random((480, 640)) * 255).astype(np.float32), (0, 0), 6.0)
    bg = cv2.normalize(bg, None, 60, 140, cv2.NORM_MINMAX).astype(np.uint8)
    tex = cv2.GaussianBlur((rng.random((4 * size, 4 * size)) * 255).astype(np.float32), (0, 0), 5.0)
    tex = cv2.normalize(tex, None, 20, 235, cv2.NORM_MINMAX).astype(np.uint8)
    out = []
    x0, y0 = 320.0 - size / 2, 240.0 - size / 2
    for i in range(n):
        s = 1.0 + 0.2 * np.sin(i / 40)  # grows and shrinks by 20%
        w = size * s
        x, y = x0 + 60 * np.sin(i / 25), y0 + 40 * np.cos(i / 30)
        img = bg.copy()
        t = cv2.resize(tex, (int(round(w)), int(round(w))), interpolation=cv2.INTER_AREA)
        xi, yi = int(round(x)), int(round(y))
        img[yi : yi + t.shape[0], xi : xi + t.shape[1]] = t
        out.append(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB))
    return out, (x0, y0, float(size), float(size))


def time_tracker(name: str, imgs: list[np.ndarray], box: tuple[float, float, float, float]) -> float:
    t = make_tracker_factory(name)()
    t0 = time.perf_counter()
    t.init(imgs[0], box)
    for img in imgs[1:]:
        t.update(img)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--trackers", default="partcf,dcf,csrt,kcf,mil")
    ap.add_argument("--size", type=int, default=80, help="target side, px")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    known = set(tracker_registry().names("tracker"))
    wanted = [t.strip() for t in args.trackers.split(",") if t.strip()]
    absent = [t for t in wanted if t not in known]
    names = [t for t in wanted if t in known]
    imgs, box = frames(args.frames, args.size)
    print(f"{len(imgs)} frames 640x480, target {args.size}x{args.size} px, one thread; OpenCV {cv2.__version__}")
    if absent:
        print(f"not in this OpenCV build (skipped): {', '.join(absent)}")
    time_tracker(names[0], imgs[:5], box)  # warm-up (imports, FFT plans)
    fps = {}
    print(f"{'tracker':<12} {'FPS':>8} {'ms/frame':>9}")
    for name in names:
        best = min(time_tracker(name, imgs, box) for _ in range(2))
        fps[name] = len(imgs) / best
        print(f"{name:<12} {fps[name]:8.0f} {1000 * best / len(imgs):9.2f}")
    if "partcf" in fps:
        for peer in ("csrt", "kcf", "mil", "boosting", "tld", "medianflow", "mosse"):
            if peer in fps:
                print(f"partcf/{peer}: {fps['partcf'] / fps[peer]:.2f}")


if __name__ == "__main__":
    main()
