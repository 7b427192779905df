"""Campaign throughput: trials per hour with 1 and 2 local workers, Ray beside the process
pool on the same trials, and the mission's sim/wall factor inside a trial.

Runs the same trials (default: the quick scale of campaigns/seed000_failure_handling.yaml,
10 one-object trials in the pybullet cell) three times into fresh stores, side by side:
the process pool with 1 worker, with 2, and Ray with 2 CPUs. Prints trials per hour for
each, the ratios 2 workers / 1 worker (goal >= 1.8) and Ray / pool (goal within 10 %),
checks that the three stores agree row for row (but for wall times), and the mission's
sim/wall factor: sim time over the wall time of the trials of the 1-worker run, each
trial on one core (goal >= 3).

    python benchmarks/campaign.py [CAMPAIGN] [--full] [--trials N] [--no-ray]

(`--full --trials 4`: 40 trials, the figures in the README.)
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

from pickfsm.campaign.runner import LocalPool, RayPool, campaign_meta, run_campaign
from pickfsm.campaign.spec import load_campaign
from pickfsm.campaign.store import COLUMNS, WALL_CLOCK_COLUMNS, ResultStore
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]


def timed_run(camp, folder: Path, executor) -> tuple[float, list[dict]]:  # type: ignore[no-untyped-def]
    store = ResultStore.open(folder, campaign_meta(camp), camp.spec_hashes(), resume=False)
    t0 = time.perf_counter()
    try:
        run_campaign(camp, store, executor, record="none", record_dir=None)
        wall = time.perf_counter() - t0
        rows = list(store.rows())
    finally:
        executor.close()
        store.close()
    return wall, rows


def content(folder: Path) -> list[tuple[object, ...]]:
    kept = [c for c in COLUMNS if c not in WALL_CLOCK_COLUMNS]
    with sqlite3.connect(folder / "results.sqlite") as db:
        return db.execute(f"SELECT {', '.join(kept)} FROM trials ORDER BY trial_id").fetchall()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", nargs="?", default=str(ROOT / "campaigns" / "seed000_failure_handling.yaml"))
    ap.add_argument("--full", action="store_true", help="the full scale, not --quick")
    ap.add_argument("--trials", type=int, default=None, help="only the first N trials of each cell")
    ap.add_argument("--no-ray", action="store_true", help="leave Ray out")
    args = ap.parse_args()

    camp = load_campaign(args.campaign, load_registry(), quick=not args.full, trials=args.trials)
    n = len(camp.trials)
    print(f"{camp.config.name}: {n} trials ({'full' if args.full else 'quick'} scale)")
    runs: dict[str, tuple[float, list[dict]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        peers = [("pool, 1 worker", lambda: LocalPool(1)), ("pool, 2 workers", lambda: LocalPool(2))]
        if not args.no_ray:
            peers.append(("ray, 2 CPUs", lambda: RayPool(None, 2)))
        for i, (name, make) in enumerate(peers):
            runs[name] = timed_run(camp, Path(tmp) / str(i), make())
            print(f"  {name:<16} {runs[name][0]:8.1f} s   {3600 * n / runs[name][0]:8.1f} trials/h", flush=True)
        same = all(content(Path(tmp) / str(i)) == content(Path(tmp) / "0") for i in range(len(peers)))
    one, two = runs["pool, 1 worker"][0], runs["pool, 2 workers"][0]
    print(f"2 workers / 1 worker: {one / two:.2f}x (goal >= 1.8)")
    if "ray, 2 CPUs" in runs:
        ray = runs["ray, 2 CPUs"][0]
        change = 100 * (ray - two) / two
        print(f"ray / pool (2 each): {two / ray:.2f}x throughput ({change:+.1f} % wall; goal within 10 %)")
    print(f"stores identical but for wall times: {same}")
    rows = runs["pool, 1 worker"][1]
    # The monitors render the camera while approaching and grasping; the no-handling baseline
    # renders only its surveys, so its trials are shown apart.
    for label, part in (
        ("all trials", rows),
        ("monitored (handling on)", [r for r in rows if r["cell"].get("handling", "on") == "on"]),
    ):
        sim = sum(r["sim_time_s"] or 0 for r in part)
        wall = sum(r["wall_time_s"] or 0 for r in part)
        if wall:
            print(f"sim/wall inside a trial, {label} (1 worker, setup included): {sim / wall:.2f} (goal >= 3)")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
