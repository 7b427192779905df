"""The results store of a campaign: one SQLite file (`DIR/results.sqlite`), one row per trial.

Only the coordinator writes it, one committed transaction per finished trial,
so a Ctrl-C or a kill at any moment leaves every finished trial in and no
half row (SQLite's rollback journal; at rest the store is the one file). The
`meta` table names the campaign, and each row carries the hash of what its trial
ran (id, seed, overrides, base mission), so `--resume` refuses a folder that holds
another campaign, or rows of this one that its file no longer describes; a campaign
grown by more trials or levels resumes into the same store.

The `trials` columns (lists and mappings as JSON text):

    trial_id, cell (factor -> level), trial_index, seed, outcome (done, incomplete,
    aborted, timeout, error), final_state, objects, objects_wanted (all, or limits.max_objects),
    placed, correct_bin, targets,
    first_try_successes, attempts, phase1, phase2, phase3 (failures detected),
    recoveries, sim_time_s, time_cost_s, task_times_s (of the first-try successes), per_object,
    attempt_log, error (why it did not end done), log_path,
    code_version, spec_hash (what the trial ran), wall_time_s, finished_at

Query it with any SQLite tool: `sqlite3 DIR/results.sqlite "select outcome, count(*)
from trials group by outcome"`; a factor's level is `json_extract(cell, '$.failure')`.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

STORE_NAME = "results.sqlite"
SCHEMA_VERSION = "1"

# column -> SQL type; JSON columns hold text.
COLUMNS: dict[str, str] = {
    "trial_id": "TEXT PRIMARY KEY",
    "cell": "TEXT NOT NULL",
    "trial_index": "INTEGER NOT NULL",
    "seed": "INTEGER NOT NULL",
    "outcome": "TEXT NOT NULL",
    "final_state": "TEXT",
    "objects": "INTEGER",
    "objects_wanted": "INTEGER",
    "placed": "INTEGER",
    "correct_bin": "INTEGER",
    "targets": "INTEGER",
    "first_try_successes": "INTEGER",
    "attempts": "INTEGER",
    "phase1": "INTEGER",
    "phase2": "INTEGER",
    "phase3": "INTEGER",
    "recoveries": "INTEGER",
    "sim_time_s": "REAL",
    "time_cost_s": "REAL",
    "task_times_s": "TEXT",
    "per_object": "TEXT",
    "attempt_log": "TEXT",
    "error": "TEXT",
    "log_path": "TEXT",
    "code_version": "TEXT",
    "spec_hash": "TEXT",
    "wall_time_s": "REAL",
    "finished_at": "TEXT",
}
JSON_COLUMNS = ("cell", "task_times_s", "per_object", "attempt_log")
# What differs between two runs of the same campaign: when and how fast it ran.
WALL_CLOCK_COLUMNS = ("wall_time_s", "finished_at")


class StoreMismatch(ValueError):
    """The folder's store holds another campaign (or another version of this one)."""


class ResultStore:
    def __init__(self, path: Path) -> None:
        self.path = path
        # isolation_level=None: each statement is committed on its own unless in `with self._db`.
        self._db = sqlite3.connect(path, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=DELETE")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute(f"CREATE TABLE IF NOT EXISTS trials ({', '.join(f'{k} {v}' for k, v in COLUMNS.items())})")
        self._db.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        # A store made by an earlier version lacks the columns added since: they are added, empty.
        have = {r[1] for r in self._db.execute("PRAGMA table_info(trials)")}
        for name, kind in COLUMNS.items():
            if name not in have:
                self._db.execute(f"ALTER TABLE trials ADD COLUMN {name} {kind}")

    @classmethod
    def open(cls, folder: Path, meta: dict[str, str], trials: dict[str, str], *, resume: bool) -> ResultStore:
        """The store in `folder` for the campaign `meta` names, whose trials are `trials` (id -> spec
        hash). A new folder (or an empty store) gets a new one; an existing one needs `resume`, the
        same campaign name, and every stored row of these trial ids made by the same spec."""
        folder.mkdir(parents=True, exist_ok=True)
        store = cls(folder / STORE_NAME)
        try:
            old = store.meta()
            if old and store.done_ids():  # a store that never got a row (a failed start) is new
                store._check(folder, old, meta, trials, resume)
            store._write_meta({**old, **meta, "schema": SCHEMA_VERSION})
        except BaseException:
            store.close()
            raise
        return store

    def _check(
        self, folder: Path, old: dict[str, str], meta: dict[str, str], trials: dict[str, str], resume: bool
    ) -> None:
        name = old.get("name")
        if not resume:
            raise StoreMismatch(f"{folder}: holds results of campaign {name!r}; use --resume, or another --out")
        if name != meta["name"] or old.get("schema") != SCHEMA_VERSION:
            raise StoreMismatch(f"{folder}: holds campaign {name!r}, not {meta['name']!r}; use another --out")
        stored = dict(self._db.execute("SELECT trial_id, spec_hash FROM trials").fetchall())
        changed = sorted(t for t, h in stored.items() if t in trials and trials[t] != h)
        if changed:
            shown = ", ".join(changed[:3]) + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
            raise StoreMismatch(
                f"{folder}: {len(changed)} stored trials ({shown}) ran another seed, overrides or base mission "
                "than this file gives them; use another --out"
            )

    @classmethod
    def read(cls, folder: Path) -> ResultStore:
        path = folder / STORE_NAME if folder.is_dir() else folder
        if not path.is_file():
            raise FileNotFoundError(f"{folder}: no {STORE_NAME} (run `pickfsm campaign run FILE --out {folder}`)")
        return cls(path)

    def meta(self) -> dict[str, str]:
        return dict(self._db.execute("SELECT key, value FROM meta").fetchall())

    def _write_meta(self, meta: dict[str, str]) -> None:
        with self._db:
            self._db.execute("BEGIN")
            self._db.executemany("INSERT OR REPLACE INTO meta VALUES (?, ?)", sorted(meta.items()))

    def done_ids(self) -> set[str]:
        return {r[0] for r in self._db.execute("SELECT trial_id FROM trials")}

    def add(self, row: dict[str, Any]) -> None:
        """One finished trial, committed at once (a second row with the same id replaces it)."""
        values = {k: row.get(k) for k in COLUMNS}
        values["finished_at"] = values["finished_at"] or datetime.now(UTC).isoformat(timespec="seconds")
        for k in JSON_COLUMNS:
            values[k] = json.dumps(values[k], sort_keys=True, ensure_ascii=False)
        marks = ", ".join("?" for _ in COLUMNS)
        self._db.execute(
            f"INSERT OR REPLACE INTO trials ({', '.join(COLUMNS)}) VALUES ({marks})", list(values.values())
        )

    def rows(self) -> Iterator[dict[str, Any]]:
        """Every trial, in trial-id order, with the JSON columns read back."""
        cur = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM trials ORDER BY trial_id")
        for values in cur:
            row = dict(zip(COLUMNS, values, strict=True))
            for k in JSON_COLUMNS:
                row[k] = json.loads(row[k]) if row[k] is not None else None
            yield row

    def close(self) -> None:
        self._db.close()
