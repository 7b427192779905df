"""The detector benchmark (benchmarks/detector.py): rows not trained here come from a stored table."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _load() -> Any:
    spec = importlib.util.spec_from_file_location("detector_benchmark", ROOT / "benchmarks" / "detector.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_stored_rows_fill_only_the_models_not_measured_here() -> None:
    bench = _load()
    measured = {"params": 1, "controlled": {}, "challenging": {}}
    stored = json.loads((ROOT / "benchmarks" / "results" / "detector_e10.json").read_text())
    rows = bench.with_stored({"boltlite": measured, "yolov8n": None, "boltlite_no_lca": None}, stored)
    assert rows["boltlite"] is measured  # a model measured now is never replaced
    assert rows["yolov8n (stored)"] == stored["yolov8n"]  # the stored row, named so
    assert rows["boltlite_no_lca"] is None  # neither trained nor stored: listed as not trained
    assert set(stored) >= {"provenance", "yolov8n", "boltlite"}
