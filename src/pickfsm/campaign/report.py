"""`pickfsm campaign report`: a campaign's store as the tables of the paper it reproduces,
ours beside the paper's figures.

Layouts (the campaign file's `report`), and the factors each reads:

- `generic`: one row per cell of the grid.
- `seed000_failure_handling` (seed 000 §4.4; factors `failure`, `handling` on/off): the
  time-cost per failure kind with and without failure handling, and the improvement
  (T_off − T_on) / T_on, which the paper reports as 40.7 % (60.15 vs 42.75 s).
- `seed001_table5` (Table 5; `gripper`, `placement`, `category`): grasp success and task
  execution time per end-effector and placement, per category with the chi-square test.
- `seed001_table6` (Table 6; `selector`, `visible_bolts`): success and cycle time per
  target-selection strategy, the optimization-oriented one against each other with the
  difference of rates and its 95 % interval, and success by number of visible bolts.

Definitions (`pickfsm.campaign.trial`): grasp success = targets whose first attempt ends
released with the object in its bin, over the objects the missions were asked for (one
never attempted is a failure); task time = selection to release of
those targets; time-cost = first grasp planning to the final successful placement, for
one-object trials that end with the object in its bin. Trials that raised (`error`) are
counted apart and enter no rate.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from .metrics import Rate, chi_square_successes, mean_sd, rate_difference, wilson

Row = dict[str, Any]
Table = dict[str, Any]  # {"title", "columns", "rows", "notes"}

PAPER_SEED000 = {"time_cost_on_s": 42.75, "time_cost_off_s": 60.15, "improvement": 0.407}
PAPER_TABLE5 = {
    ("parallel", "upright"): (98.4, "8.23 ± 0.51"),
    ("parallel", "horizontal"): (96.8, "8.68 ± 0.64"),
    ("dexterous", "upright"): (97.2, "8.76 ± 0.58"),
    ("dexterous", "horizontal"): (95.6, "9.23 ± 0.72"),
    ("overall", ""): (97.0, "8.73 ± 0.70"),
}
PAPER_TABLE5_CHI2_P = 0.272
PAPER_TABLE6 = {
    "random": (89.7, "8.92 ± 1.21"),
    "confidence": (92.7, "8.77 ± 1.08"),
    "nearest": (93.7, "8.14 ± 0.91"),
    "optimization": (97.0, "8.32 ± 0.84"),
}
PAPER_TABLE6_BY_BOLTS = {"3": 98.7, "4": 97.3, "5": 96.0, "6": 96.0}


# ----------------------------------------------------------------------- what each row gives


def counted(rows: Iterable[Row]) -> list[Row]:
    """The trials that ran (an `error` trial is a fault of the setup, not of a grasp)."""
    return [r for r in rows if r["outcome"] != "error"]


def grasp_success(rows: Iterable[Row]) -> Rate:
    """First-try successes over the grasps the missions were asked for (an object never
    attempted, because nothing detected it, is a failed grasp)."""
    rows = counted(rows)
    return wilson(sum(r["first_try_successes"] or 0 for r in rows), sum(grasps_wanted(r) for r in rows))


def grasps_wanted(row: Row) -> int:
    """The grasps a trial was asked for."""
    wanted = row.get("objects_wanted")
    if wanted is None:  # a store from before the column (no limits.max_objects then): every object
        wanted = row.get("objects") if row.get("objects") is not None else row.get("targets")
    return max(int(wanted or 0), row.get("first_try_successes") or 0)


def task_times(rows: Iterable[Row]) -> list[float]:
    return [t for r in counted(rows) for t in r["task_times_s"] or []]


def time_costs(rows: Iterable[Row]) -> list[float]:
    return [r["time_cost_s"] for r in counted(rows) if r["time_cost_s"] is not None]


def group(rows: Iterable[Row], factors: Sequence[str]) -> dict[tuple[str, ...], list[Row]]:
    out: dict[tuple[str, ...], list[Row]] = {}
    for r in rows:
        out.setdefault(tuple(r["cell"].get(f, "") for f in factors), []).append(r)
    return out


def _pct(rate: Rate) -> float | None:
    return None if not rate.n else round(100 * rate.value, 2)


# ----------------------------------------------------------------------- layouts


def generic_tables(rows: list[Row], factors: list[str]) -> list[Table]:
    columns = [*factors, "trials", "grasp success", "task time", "time-cost", "phase 1/2/3", "recoveries", "outcomes"]
    out_rows = []
    for key, rs in group(rows, factors).items():
        ran = counted(rs)
        phases = "/".join(str(sum(r[f"phase{i}"] or 0 for r in ran)) for i in (1, 2, 3))
        outcomes = ", ".join(f"{k} {n}" for k, n in sorted(Counter(r["outcome"] for r in rs).items()))
        out_rows.append(
            [
                *key,
                len(rs),
                grasp_success(rs).text(),
                mean_sd(task_times(rs)).text(),
                mean_sd(time_costs(rs)).text(),
                phases,
                sum(r["recoveries"] or 0 for r in ran),
                outcomes,
            ]
        )
    return [{"title": "Per cell", "columns": columns, "rows": out_rows, "notes": []}]


def seed000_tables(rows: list[Row]) -> tuple[list[Table], dict[str, Any]]:
    by = group(rows, ["failure", "handling"])
    failures = list(dict.fromkeys(k[0] for k in by))
    table_rows = []
    for failure in failures:
        on, off = (mean_sd(time_costs(by.get((failure, h), []))) for h in ("on", "off"))
        placed_on, placed_off = (_placed_rate(by.get((failure, h), [])) for h in ("on", "off"))
        table_rows.append([failure, on.text(), placed_on.text(), off.text(), placed_off.text()])
    by_handling = group(rows, ["handling"])
    t_on, t_off = (mean_sd(time_costs(by_handling.get((h,), []))) for h in ("on", "off"))
    improvement = (t_off.mean - t_on.mean) / t_on.mean if t_on.n and t_off.n else None
    table_rows.append(["all", t_on.text(), "", t_off.text(), ""])
    table_rows.append(
        [
            "paper (seed 000 §4.4)",
            f"{PAPER_SEED000['time_cost_on_s']:.2f} s",
            "",
            f"{PAPER_SEED000['time_cost_off_s']:.2f} s",
            "",
        ]
    )
    improved = "-" if improvement is None else f"{100 * improvement:.1f} %"
    unplaced = {h: sum(r["time_cost_s"] is None for r in counted(by_handling.get((h,), []))) for h in ("on", "off")}
    notes = [
        f"Improvement (T_off − T_on) / T_on: ours {improved}, paper {100 * PAPER_SEED000['improvement']:.1f} %.",
        "Time-cost: from the first grasp planning to the final successful placement, over the trials whose "
        f"object ends in its bin; not placed within the mission's budget: {unplaced['on']} with handling, "
        f"{unplaced['off']} without (not in the means, which they would only raise).",
    ]
    columns = ["failure", "time-cost, handling on", "placed (on)", "time-cost, handling off", "placed (off)"]
    figures = {"time_cost_on_s": t_on.mean, "time_cost_off_s": t_off.mean, "improvement": improvement}
    return [{"title": "Failure handling (seed 000 §4.4)", "columns": columns, "rows": table_rows, "notes": notes}], {
        "ours": figures,
        "paper": PAPER_SEED000,
    }


def _placed_rate(rows: list[Row]) -> Rate:
    ran = counted(rows)
    return wilson(sum(min(r["correct_bin"] or 0, r["objects"] or 0) for r in ran), sum(r["objects"] or 0 for r in ran))


def table5_tables(rows: list[Row]) -> tuple[list[Table], dict[str, Any]]:
    main_rows: list[list[Any]] = []
    ours: dict[str, Any] = {}
    for (gripper, placement), rs in group(rows, ["gripper", "placement"]).items():
        paper = PAPER_TABLE5.get((_paper_gripper(gripper), placement))
        rate, times = grasp_success(rs), mean_sd(task_times(rs))
        main_rows.append([gripper, placement, rate.text(), times.text(), *(paper or ("", ""))])
        ours[f"{gripper}/{placement}"] = {"success_pct": _pct(rate), "time_s": times.mean}
    rate, times = grasp_success(rows), mean_sd(task_times(rows))
    main_rows.append(["overall", "", rate.text(), times.text(), *PAPER_TABLE5[("overall", "")]])
    ours["overall"] = {"success_pct": _pct(rate), "time_s": times.mean, "time_sd_s": times.sd}
    columns = ["end-effector", "placement", "success", "task time", "paper success %", "paper time (s)"]
    by_cat = group(rows, ["category"])
    counts = {k[0]: grasp_success(rs) for k, rs in by_cat.items()}
    test = chi_square_successes([(r.k, r.n) for r in counts.values()])
    cat_rows = [[c, r.text()] for c, r in counts.items()]
    chi = test.text() if test else "undefined (one category, or no failure at all)"
    ours["chi_square_p"] = test.p if test else None
    tables = [
        {
            "title": "Grasping under controlled conditions (seed 001 Table 5)",
            "columns": columns,
            "rows": main_rows,
            "notes": [],
        },
        {
            "title": "Per category",
            "columns": ["category", "success"],
            "rows": cat_rows,
            "notes": [f"Chi-square across categories: {chi}; paper p = {PAPER_TABLE5_CHI2_P}."],
        },
    ]
    return tables, {"ours": ours, "paper": {"overall_success_pct": 97.0, "overall_time_s": 8.73}}


def _paper_gripper(name: str) -> str:
    # The paper's end-effectors: a parallel gripper and a five-finger hand. Our soft gripper is
    # neither, so its rows have no paper figure beside them (the overall row has).
    return {"rigid": "parallel"}.get(name, name)


def table6_tables(rows: list[Row]) -> tuple[list[Table], dict[str, Any]]:
    by_sel = group(rows, ["selector"])
    rates = {k[0]: grasp_success(rs) for k, rs in by_sel.items()}
    main_rows: list[list[Any]] = []
    ours: dict[str, Any] = {}
    for sel, rs in by_sel.items():
        times = mean_sd(task_times(rs))
        paper = PAPER_TABLE6.get(sel[0], ("", ""))
        main_rows.append([sel[0], rates[sel[0]].text(), times.text(), *paper])
        ours[sel[0]] = {"success_pct": _pct(rates[sel[0]]), "time_s": times.mean}
    notes = []
    best = rates.get("optimization")
    if best is not None:
        for other, rate in rates.items():
            if other != "optimization":
                d = rate_difference(best, rate)
                notes.append(f"optimization − {other}: {d.text()}")
                ours[f"optimization_minus_{other}_pp"] = round(100 * d.value, 2)
    density = [
        [k[0], rate.text(), PAPER_TABLE6_BY_BOLTS.get(k[0], "")]
        for k, rs in group((r for r in rows if r["cell"].get("selector") == "optimization"), ["visible_bolts"]).items()
        for rate in [grasp_success(rs)]
    ]
    columns = ["strategy", "success", "cycle time", "paper success %", "paper time (s)"]
    tables = [
        {
            "title": "Target selection in multi-bolt scenes (seed 001 Table 6)",
            "columns": columns,
            "rows": main_rows,
            "notes": notes,
        },
        {
            "title": "Optimization-oriented selection by visible bolts",
            "columns": ["visible bolts", "success", "paper success %"],
            "rows": density,
            "notes": [],
        },
    ]
    return tables, {"ours": ours, "paper": {k: v[0] for k, v in PAPER_TABLE6.items()}}


LAYOUTS: dict[str, tuple[tuple[str, ...], Callable[[list[Row]], tuple[list[Table], dict[str, Any]]]]] = {
    "seed000_failure_handling": (("failure", "handling"), seed000_tables),
    "seed001_table5": (("gripper", "placement", "category"), table5_tables),
    "seed001_table6": (("selector", "visible_bolts"), table6_tables),
}


# ----------------------------------------------------------------------- the report


def in_file_order(meta: dict[str, str], rows: list[Row]) -> tuple[list[str], list[Row]]:
    """The factors, and the rows sorted, as the campaign file orders them (factors, their levels,
    then the trial index); what the file does not name comes after, by name."""
    levels = _file_levels(meta.get("campaign_text", ""))
    factors = list(levels) + sorted({f for r in rows for f in r["cell"]} - set(levels))

    def key(row: Row) -> tuple[Any, ...]:
        ranks = []
        for f in factors:
            value, known = row["cell"].get(f, ""), levels.get(f, [])
            ranks.append((known.index(value), "") if value in known else (len(known), value))
        return (*ranks, row["trial_index"] or 0)

    return factors, sorted(rows, key=key)


def _file_levels(text: str) -> dict[str, list[str]]:
    from pydantic import ValidationError

    from pickfsm.yamlfile import YamlProblem, load_yaml

    from .spec import CampaignConfig

    try:
        config = CampaignConfig.model_validate(load_yaml(text))
    except (YamlProblem, ValidationError, ValueError):
        return {}
    return {name: list(f.overrides()) for name, f in config.factors.items()}


def build_report(meta: dict[str, str], rows: list[Row]) -> dict[str, Any]:
    """The report as data (`--format json`); `markdown()` renders it."""
    layout = meta.get("report", "generic")
    factors, rows = in_file_order(meta, rows)
    report: dict[str, Any] = {
        "campaign": meta.get("name"),
        "scale": meta.get("scale"),
        "layout": layout,
        "trials_planned": int(meta.get("trials", "0") or 0),
        "trials_done": len(rows),
        "outcomes": dict(sorted(Counter(r["outcome"] for r in rows).items())),
        "code_versions": sorted({r["code_version"] for r in rows if r["code_version"]}),
        "grasp_success": _rate_json(grasp_success(rows)),
        "task_time_s": _spread_json(task_times(rows)),
        "time_cost_s": _spread_json(time_costs(rows)),
        "notes": [],
    }
    tables = []
    if layout in LAYOUTS:
        needed, make = LAYOUTS[layout]
        missing = [f for f in needed if f not in factors]
        if missing:
            report["notes"].append(f"layout {layout}: the campaign has no factor {missing}; the generic table instead")
        else:
            paper_tables, figures = make(rows)
            tables += paper_tables
            report["figures"] = figures
    tables += generic_tables(rows, factors)
    errors = [r for r in rows if r["outcome"] != "done"][:20]
    if errors:
        tables.append(
            {
                "title": "Trials that did not end done, and why (first 20)",
                "columns": ["trial", "outcome", "error"],
                "rows": [[r["trial_id"], r["outcome"], (r["error"] or "")[:200]] for r in errors],
                "notes": [],
            }
        )
    report["tables"] = tables
    return report


def _rate_json(rate: Rate) -> dict[str, Any]:
    return {"k": rate.k, "n": rate.n, "value": None if not rate.n else rate.value, "low": rate.low, "high": rate.high}


def _spread_json(values: list[float]) -> dict[str, Any]:
    s = mean_sd(values)
    return {"n": s.n, "mean": s.mean if s.n else None, "sd": s.sd if s.n else None}


def markdown(report: dict[str, Any]) -> str:
    lines = [f"# Campaign {report['campaign']} ({report['scale']} scale)", ""]
    outcomes = ", ".join(f"{k} {n}" for k, n in report["outcomes"].items())
    lines += [f"{report['trials_done']} of {report['trials_planned']} trials in the store: {outcomes}.", ""]
    lines += [f"Code: {', '.join(report['code_versions']) or 'unknown'}.", ""]
    lines += [f"- {n}" for n in report["notes"]] + ([""] if report["notes"] else [])
    for t in report["tables"]:
        lines += [f"## {t['title']}", "", "| " + " | ".join(t["columns"]) + " |"]
        lines += ["|" + "---|" * len(t["columns"])]
        lines += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in t["rows"]]
        lines += [""] + [f"{n}" for n in t["notes"]] + ([""] if t["notes"] else [])
    return "\n".join(lines).rstrip() + "\n"


def _cell(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")
