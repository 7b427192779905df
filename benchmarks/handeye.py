"""Hand-eye accuracy: every OpenCV method against our refinement, on the same synthetic data.

For each corner-noise level σ_px, `--seeds` synthetic sessions of `--poses`
stations (a 9x6 board of 25 mm squares, 640x480 camera with fx = 615, the
camera 0.30–0.50 m from the board, tilted up to 35°, rolled up to ±90°) with
robot pose noise `--robot-deg` / `--robot-mm` per axis (default 0.01° /
0.05 mm: seed 001's ±0.05 mm repeatable arm, taken pessimistically as the
per-axis σ). Each session is calibrated by Tsai, Park, Horaud, Andreff,
Daniilidis (cv2.calibrateHandEye) and by `refined` (reprojection of every
corner, jointly with the board pose and per-station flange corrections,
pickfsm.calibration.handeye), in this process, on identical inputs. One more
row runs the image path end to end (rendered images -> findChessboardCorners
+ cornerSubPix -> solvePnP -> calibration) at the same robot noise.

Printed: mean rotation error (deg) and translation error (mm) against the
truth per method, the best OpenCV method's mean, the ratio refined / best
OpenCV (< 1: the refinement is better), the paired difference refined − best
OpenCV over the same sessions with its standard error (negative: better; an
interval that straddles 0 is a tie), and in how many sessions the refinement
beat the best OpenCV method of that session (an oracle pick among five).
Seed 001 (§4.3) reports an overall hand-eye calibration error of 0.217 mm.

    python benchmarks/handeye.py [--seeds 10] [--poses 20] [--noise-px 0.1,0.3,0.5,1.0]
                                 [--robot-deg 0.01] [--robot-mm 0.05] [--no-images]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from pickfsm.calibration.handeye import (
    CLOSED_FORM,
    REFINED,
    BoardObservations,
    NoiseModel,
    calibrate_handeye,
    observe_images,
)
from pickfsm.calibration.se3 import pose_error
from pickfsm.calibration.synthetic import SyntheticSpec, make_synthetic

PAPER_MM = 0.217
METHODS = (*CLOSED_FORM, REFINED)


def session(spec: SyntheticSpec, images: bool) -> dict[str, tuple[float, float]]:
    ds = make_synthetic(spec)
    noise = NoiseModel(None, spec.noise_rot_deg, spec.noise_trans_mm)
    if images:
        assert ds.images is not None
        seen = observe_images(ds.images, spec.board, ds.K)
        T_cam_board, obs = seen.T_cam_board, seen.observations
    else:
        T_cam_board = ds.T_cam_board
        obs = BoardObservations(spec.board.object_points(), ds.image_points, ds.K)
    cal = calibrate_handeye(ds.T_base_flange, T_cam_board, observations=obs, noise=noise)
    missing = [m for m in METHODS if m not in cal.estimates]
    if missing:
        raise RuntimeError(f"seed {spec.seed}: no result from {missing}: {cal.failures}")
    return {m: pose_error(e.T_flange_cam, ds.T_flange_cam) for m, e in cal.estimates.items()}


def level(label: str, specs: list[SyntheticSpec], images: bool) -> dict[str, object]:
    runs = [session(s, images) for s in specs]
    rot = {m: float(np.mean([r[m][0] for r in runs])) for m in METHODS}
    trans = {m: float(np.mean([r[m][1] for r in runs])) for m in METHODS}
    best_t = min(CLOSED_FORM, key=lambda m: trans[m])
    best_r = min(CLOSED_FORM, key=lambda m: rot[m])
    wins_t = sum(r[REFINED][1] <= min(r[m][1] for m in CLOSED_FORM) for r in runs)
    wins_r = sum(r[REFINED][0] <= min(r[m][0] for m in CLOSED_FORM) for r in runs)
    # Paired difference refined - best OpenCV (the same sessions) and its standard error.
    dt = np.array([r[REFINED][1] - r[best_t][1] for r in runs])
    dr = np.array([r[REFINED][0] - r[best_r][0] for r in runs])
    se = np.sqrt(len(runs))
    return {
        "label": label,
        "rot": rot,
        "trans": trans,
        "best_t": best_t,
        "best_r": best_r,
        "wins_t": wins_t,
        "wins_r": wins_r,
        "n": len(runs),
        "diff_t": (dt.mean(), dt.std(ddof=1) / se),
        "diff_r": (dr.mean(), dr.std(ddof=1) / se),
    }


def table(rows: list[dict[str, object]], key: str, best: str, wins: str, diff: str, unit: str, fmt: str) -> None:
    head = ["noise", *METHODS, "best OpenCV", "refined/best", "refined-best ± se", "refined wins"]
    lines = []
    for row in rows:
        values = row[key]
        assert isinstance(values, dict)
        b = str(row[best])
        ratio = values[REFINED] / values[b] if values[b] > 0 else float("nan")
        d, d_se = row[diff]  # type: ignore[misc]
        lines.append(
            [
                str(row["label"]),
                *(format(values[m], fmt) for m in METHODS),
                f"{b} {format(values[b], fmt)}",
                f"{ratio:.2f}",
                f"{d:+.4f} ± {d_se:.4f}",
                f"{row[wins]}/{row['n']}",
            ]
        )
    widths = [max(len(h), *(len(r[i]) for r in lines)) for i, h in enumerate(head)]
    print(f"\n{unit}")
    print("  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(head, widths, strict=True))))
    for r in lines:
        print("  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(r, widths, strict=True))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--noise-px", default="0.1,0.3,0.5,1.0")
    ap.add_argument("--robot-deg", type=float, default=0.01)
    ap.add_argument("--robot-mm", type=float, default=0.05)
    ap.add_argument("--no-images", action="store_true", help="skip the rendered-image row")
    args = ap.parse_args(argv)
    levels = [float(v) for v in args.noise_px.split(",")]
    t0 = time.perf_counter()

    def specs(px: float, render: bool = False) -> list[SyntheticSpec]:
        return [
            SyntheticSpec(
                n_poses=args.poses,
                noise_px=px,
                noise_rot_deg=args.robot_deg,
                noise_trans_mm=args.robot_mm,
                seed=1000 + k,
                render=render,
            )
            for k in range(args.seeds)
        ]

    rows = [level(f"σ_px {px:g}", specs(px), images=False) for px in levels]
    if not args.no_images:
        rows.append(level("images", specs(0.0, render=True), images=True))
    print(
        f"hand-eye calibration, {args.poses} stations, {args.seeds} seeds per row, robot noise "
        f"{args.robot_deg:g}° / {args.robot_mm:g} mm per axis (means over seeds)"
    )
    table(rows, "trans", "best_t", "wins_t", "diff_t", "translation error (mm)", ".4f")
    table(rows, "rot", "best_r", "wins_r", "diff_r", "rotation error (deg)", ".4f")
    print()
    for row in rows:
        t = row["trans"]
        assert isinstance(t, dict)
        verdict = "below" if t[REFINED] < PAPER_MM else "NOT below"
        print(f"{row['label']}: refined {t[REFINED]:.3f} mm, {verdict} seed 001's {PAPER_MM} mm")
    print(f"\n({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
