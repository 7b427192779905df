"""The report's PNG plots: grasp success per cell with its Wilson interval, and the
distributions of task time and time-cost per cell (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .report import grasp_success, group, in_file_order, task_times, time_costs
from .spec import cell_key

Row = dict[str, Any]


def write_plots(meta: dict[str, str], rows: list[Row], out_dir: Path) -> list[Path]:
    """success.png and times.png in out_dir, cells in the campaign file's order; the paths written."""
    import matplotlib

    matplotlib.use("Agg")  # no screen; set before pyplot loads
    import matplotlib.pyplot as plt

    title = str(meta.get("name"))
    factors, rows = in_file_order(meta, rows)
    cells = group(rows, factors)
    labels = [cell_key(dict(zip(factors, k, strict=True))) or "all" for k in cells]
    written = [_success_plot(plt, cells, labels, out_dir / "success.png", title)]
    if any(task_times(rs) or time_costs(rs) for rs in cells.values()):
        written.append(_times_plot(plt, cells, labels, out_dir / "times.png", title))
    return written


def _success_plot(plt: Any, cells: dict[tuple[str, ...], list[Row]], labels: list[str], path: Path, title: str) -> Path:
    rates = [grasp_success(rs) for rs in cells.values()]
    fig, ax = plt.subplots(figsize=(8, 0.4 * len(labels) + 1.5))
    y = range(len(labels))
    values = [100 * r.value if r.n else 0.0 for r in rates]
    err = [
        [100 * (r.value - r.low) if r.n else 0 for r in rates],
        [100 * (r.high - r.value) if r.n else 0 for r in rates],
    ]
    ax.barh(list(y), values, xerr=err, color="#4c72b0", capsize=3)
    ax.set_yticks(list(y), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.set_xlabel("grasp success, % (Wilson 95 % interval)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _times_plot(plt: Any, cells: dict[tuple[str, ...], list[Row]], labels: list[str], path: Path, title: str) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.4 * len(labels) + 1.5), sharey=True)
    for ax, values, name in (
        (axes[0], [task_times(rs) for rs in cells.values()], "task time (selection to release), s"),
        (axes[1], [time_costs(rs) for rs in cells.values()], "time-cost (first planning to placement), s"),
    ):
        ax.boxplot([v or [float("nan")] for v in values], orientation="horizontal", widths=0.6)
        ax.set_xlabel(name)
    axes[0].set_yticks(range(1, len(labels) + 1), labels, fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
