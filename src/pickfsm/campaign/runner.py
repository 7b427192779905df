"""Running a campaign's trials on a local process pool or on Ray, into its results store.

The coordinator (this process) hands `TrialTask`s to an executor, writes every
row that comes back to the store at once, and keeps a bounded number of trials
in flight. The same trial function (`pickfsm.campaign.trial.run_trial`) runs in
both executors:

- `LocalPool`: `concurrent.futures.ProcessPoolExecutor` with spawned workers
  (a fresh interpreter each, so no simulator state is shared with the
  coordinator); workers ignore Ctrl-C, which the coordinator takes.
- `RayPool`: the same function as a Ray task (`ray.init()` locally, or the
  cluster at ADDRESS); the nodes need pickfsm installed and, for `--record`,
  DIR on storage they share.

A trial that runs past `timeout_s` is first stopped by itself, safely, through
the chart (`run_trial`); one that does not come back within a grace period
after that (a simulator stuck in C) is killed and recorded as a timeout. A
worker that dies takes the trials in flight with it: each runs again alone, and
the one whose worker dies while it runs alone is recorded as an error.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pickfsm import __version__

from .report import grasps_wanted
from .spec import Campaign, TrialSpec
from .store import ResultStore
from .trial import TrialTask, run_trial

HUNG_GRACE_S = 60.0  # after timeout_s, how long a trial may take to stop itself before it is killed
POLL_S = 0.25


@dataclass
class CampaignProgress:
    total: int
    done: int = 0
    targets: int = 0
    successes: int = 0
    errors: int = 0

    def count(self, row: dict[str, Any]) -> None:
        """One trial's row into the tally (a trial that raised asked for no grasp)."""
        if row["outcome"] != "error":
            self.targets += grasps_wanted(row)
            self.successes += row.get("first_try_successes") or 0

    def note(self) -> str:
        rate = f"{100 * self.successes / self.targets:.1f}%" if self.targets else "-"
        return f"success {self.successes}/{self.targets} ({rate})" + (f", {self.errors} errors" if self.errors else "")


def code_version() -> str:
    """pickfsm's version and, in a git checkout, its commit (`+dirty` with local changes)."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=10
        )
        if commit.returncode != 0:
            return __version__
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        return f"{__version__}+{commit.stdout.strip()}" + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return __version__


def campaign_meta(campaign: Campaign) -> dict[str, str]:
    return {
        "name": campaign.config.name,
        "mission_sha": campaign.mission_sha,
        "campaign_file": str(campaign.path.resolve()),
        "campaign_text": campaign.path.read_text(encoding="utf-8"),
        "mission_file": str(campaign.mission_path),
        "report": campaign.config.report,
        "scale": campaign.scale,
        "trials": str(len(campaign.trials)),
    }


def run_campaign(
    campaign: Campaign,
    store: ResultStore,
    executor: Executor,
    *,
    record: str,
    record_dir: Path | None,
    on_row: Callable[[dict[str, Any], CampaignProgress], None] | None = None,
    stop: threading.Event | None = None,
) -> CampaignProgress:
    """Run every trial the store lacks; returns the tally of this run. Stops early (the
    store consistent, running trials dropped) when `stop` is set."""
    version = code_version()
    hashes = campaign.spec_hashes()
    done = store.done_ids() & set(hashes)
    specs = {t.trial_id: t for t in campaign.trials if t.trial_id not in done}
    progress = CampaignProgress(total=len(campaign.trials), done=len(done))
    for row in store.rows():  # a resumed campaign's tally starts from what it already has
        if row["trial_id"] in done:
            progress.count(row)
    tasks = [
        TrialTask(
            t.trial_id,
            str(campaign.mission_path),
            t.overrides,
            t.seed,
            campaign.config.timeout_s,
            record,
            str(record_dir) if record_dir else None,
        )
        for t in specs.values()
    ]
    for row in executor.run(tasks, stop or threading.Event()):
        spec = specs[row["trial_id"]]
        full = complete_row(row, spec, version, hashes[spec.trial_id])
        store.add(full)
        progress.done += 1
        progress.count(full)
        progress.errors += full["outcome"] in ("error", "timeout")
        if on_row is not None:
            on_row(full, progress)
    return progress


def complete_row(row: dict[str, Any], spec: TrialSpec, version: str, spec_hash: str) -> dict[str, Any]:
    """A worker's row with what the coordinator knows of its trial."""
    return {
        **row,
        "cell": spec.cell,
        "trial_index": spec.index,
        "seed": spec.seed,
        "code_version": version,
        "spec_hash": spec_hash,
    }


class Executor:
    """Runs trial tasks and yields their rows as they finish (in any order)."""

    def run(self, tasks: list[TrialTask], stop: threading.Event) -> Iterator[dict[str, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        """Release what the executor started."""


def failed_row(task: TrialTask, outcome: str, error: str) -> dict[str, Any]:
    return {"trial_id": task.trial_id, "seed": task.seed, "outcome": outcome, "error": error}


# ----------------------------------------------------------------------- local processes


@dataclass
class _InFlight:
    task: TrialTask
    alone: bool = False  # run by itself, after a worker died beside it
    started: float | None = None  # when the pool reported it running (monotonic)


def _result(fut: Future[dict[str, Any]], entry: _InFlight) -> tuple[dict[str, Any] | None, bool]:
    """(the row, or None when it must run again; whether its worker died)."""
    try:
        return fut.result(), False
    except BrokenProcessPool:
        if entry.alone:
            return failed_row(entry.task, "error", "the worker process died running this trial alone"), True
        return None, True
    except Exception as exc:  # noqa: BLE001 - a task that cannot be sent or received is a row
        return failed_row(entry.task, "error", f"{type(exc).__name__}: {exc}"), False


def _worker_init(threads: int) -> None:
    # Ctrl-C reaches the whole process group: the coordinator takes it and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


TrialFunction = Callable[[TrialTask], dict[str, Any]]


class LocalPool(Executor):
    """`trial`: the function each worker runs (a module-level one: workers are spawned)."""

    def __init__(self, workers: int, *, trial: TrialFunction = run_trial, hung_grace_s: float = HUNG_GRACE_S) -> None:
        self.workers = workers
        self.threads = max(1, (os.cpu_count() or 1) // workers)
        self.trial = trial
        self.hung_grace_s = hung_grace_s
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(self.threads,),
        )

    def run(self, tasks: list[TrialTask], stop: threading.Event) -> Iterator[dict[str, Any]]:
        queue = list(reversed(tasks))
        suspects: list[TrialTask] = []  # in flight when a worker died: each runs again, alone
        running: dict[Future[dict[str, Any]], _InFlight] = {}
        self._pool = self._new_pool()
        try:
            while (queue or suspects or running) and not stop.is_set():
                self._submit(queue, suspects, running)
                finished, _ = wait(running, timeout=POLL_S, return_when=FIRST_COMPLETED)
                crashed = False
                for fut in finished:
                    entry = running.pop(fut)
                    row, died = _result(fut, entry)
                    crashed |= died
                    if row is not None:
                        yield row
                    elif died:
                        suspects.append(entry.task)
                hung = self._overdue(running)
                for fut in hung:
                    why = f"did not stop within {self.hung_grace_s:g} s of its timeout: killed"
                    yield failed_row(running.pop(fut).task, "timeout", why)
                if crashed or hung:
                    # The pool starts anew; what was still running runs again (alone, after a death).
                    (suspects if crashed else queue).extend(e.task for e in running.values())
                    running.clear()
                    self._kill()
                    self._pool = self._new_pool()
        finally:
            self._kill()

    def _submit(
        self, queue: list[TrialTask], suspects: list[TrialTask], running: dict[Future[dict[str, Any]], _InFlight]
    ) -> None:
        assert self._pool is not None
        if suspects:
            if not running:
                task = suspects.pop()
                running[self._pool.submit(self.trial, task)] = _InFlight(task, alone=True)
            return
        while queue and len(running) < 2 * self.workers:
            task = queue.pop()
            running[self._pool.submit(self.trial, task)] = _InFlight(task)

    def _overdue(self, running: dict[Future[dict[str, Any]], _InFlight]) -> list[Future[dict[str, Any]]]:
        now, out = time.monotonic(), []
        for fut, entry in running.items():
            if entry.started is None and fut.running():
                entry.started = now
            elif entry.started is not None and now - entry.started > entry.task.timeout_s + self.hung_grace_s:
                out.append(fut)
        return out

    def _kill(self) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # ProcessPoolExecutor cannot stop a running task: its workers are terminated (Python 3.14
        # has terminate_workers(); before it, the pool's own process table).
        processes = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            if p.is_alive():
                p.terminate()
        for p in processes:
            p.join(timeout=10)

    def close(self) -> None:
        self._kill()


# ----------------------------------------------------------------------- Ray


class RayPool(Executor):
    """The trials as Ray tasks, one CPU each (`pip install -e ".[ray]"`)."""

    def __init__(self, address: str | None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError('--ray needs Ray: pip install -e ".[ray]"') from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                kwargs["address"] = address
            elif workers:
                kwargs["num_cpus"] = workers
            try:
                ray.init(**kwargs)
            except Exception as exc:  # noqa: BLE001 - Ray raises many kinds (connection, bad address)
                where = f"the Ray cluster at {address}" if address else "a local Ray"
                raise RuntimeError(f"--ray: cannot start {where}: {type(exc).__name__}: {exc}") from None
            self._started = True
        self._remote = ray.remote(num_cpus=1, max_retries=1)(run_trial)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))

    def run(self, tasks: list[TrialTask], stop: threading.Event) -> Iterator[dict[str, Any]]:
        ray = self._ray
        queue = list(reversed(tasks))
        running: dict[Any, tuple[TrialTask, float]] = {}
        try:
            while (queue or running) and not stop.is_set():
                while queue and len(running) < 2 * self.slots:
                    task = queue.pop()
                    running[self._remote.remote(task)] = (task, time.monotonic())
                ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    task, _ = running.pop(ref)
                    try:
                        yield ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a crashed task is a row
                        yield failed_row(task, "error", f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
                yield from self._kill_overdue(running)
        finally:
            for ref in running:
                ray.cancel(ref, force=True)

    def _kill_overdue(self, running: dict[Any, tuple[TrialTask, float]]) -> Iterable[dict[str, Any]]:
        # Queued tasks count from submission: with at most 2x the cluster's CPUs in flight, a task
        # waits at most one trial before it starts.
        now = time.monotonic()
        for ref, (task, submitted) in list(running.items()):
            if now - submitted > 2 * task.timeout_s + HUNG_GRACE_S:
                self._ray.cancel(ref, force=True)
                del running[ref]
                yield failed_row(task, "timeout", f"did not stop within {HUNG_GRACE_S:g} s of its timeout: killed")

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
