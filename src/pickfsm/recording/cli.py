"""`pickfsm replay` and `pickfsm inspect`: recorded logs, re-run and described.

Mounted on `pickfsm` by `pickfsm.cli`. Exit codes:

- replay: 0 identical (for a truncated log: identical up to where it ends); 1 diverged; 2 a file that is
  not a usable log: unreadable, not a pickfsm log, damaged (a corrupt chunk, a malformed message), or a
  bad --set. A damaged log is refused, with one line per problem: it is no regression test.
- inspect: 0 read whole (a truncated log included: it says so); 2 damaged (what could be read is
  printed, then one line per problem) or not a log at all.

Problems go to stderr as `error: ...` lines; never a traceback, whatever the file holds.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import click

from pickfsm.cliutil import bug, fail, load_registry_with_warnings, parse_sets, printable
from pickfsm.config import ConfigError

SHOWN_PROBLEMS = 100  # on a terminal; --json lists them all


def _problem_lines(problems: list[str]) -> list[str]:
    if len(problems) <= SHOWN_PROBLEMS:
        return problems
    more = f"... and {len(problems) - SHOWN_PROBLEMS} more problems (--json lists them all)"
    return [*problems[:SHOWN_PROBLEMS], more]


def _echo(text: str) -> None:
    click.echo(printable(text))  # a log's strings cannot drive the terminal


@click.command()
@click.argument("log", type=click.Path(dir_okay=False))
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="replay with another parameter, e.g. --set components.contact.delta_n=0.5",
)
@click.option(
    "--proprio-only", is_flag=True, help="only re-run the contact estimator over the recorded proprioception (fast)"
)
@click.option("--exact", is_flag=True, help="compare commands bit for bit instead of within each quantity's tolerance")
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
def replay(log: str, sets: tuple[str, ...], proprio_only: bool, exact: bool, as_json: bool) -> None:
    """Re-run a recorded mission's machine over its log and compare.

    Prints whether the transition sequence and the commands are identical and,
    where they diverge, the first divergence. Commands' numbers agree within a
    tolerance per quantity (joint positions 1e-6 rad, velocities 1e-5 rad/s,
    times 1e-6 s, forces 1e-6 N), since their last bits differ between CPUs;
    --exact compares them bit for bit. A truncated log is replayed up to where
    it ends. With --proprio-only, compares the contact and contact-loss
    decisions tick by tick.

    Exits 0 identical (a truncated log: identical up to its end), 1 diverged,
    2 a file that is not a usable log: unreadable, damaged (corrupt chunks or
    malformed messages, listed one per line: a damaged log is refused) or a
    bad --set.
    """
    from pickfsm.recording.log import LogError
    from pickfsm.replay import replay_log, replay_proprio

    overrides = parse_sets(sets) or None
    try:
        if proprio_only:
            result: Any = replay_proprio(log, load_registry_with_warnings(), overrides)
        else:
            result = replay_log(log, load_registry_with_warnings(), overrides, exact=exact)
    except LogError as exc:
        fail(_problem_lines(exc.problems))
    except ConfigError as exc:
        fail(exc.problems)
    except ValueError as exc:
        fail([str(exc)])
    except Exception as exc:  # noqa: BLE001 - the promise is no traceback: say what broke, as a bug
        fail(bug(f"{log}: cannot replay", exc))
    if proprio_only:
        _print_proprio(log, result, as_json)
    else:
        _print_replay(log, result, as_json)
    sys.exit(0 if result.identical else 1)


def _print_proprio(log: str, pr: Any, as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps(pr.__dict__, indent=2))
        return
    verdict = "identical" if pr.identical else "DIFFERENT"
    _echo(f"{log}: contact decisions {verdict} over {pr.ticks} ticks, {pr.samples} samples ({pr.sim_time_s:.1f} s)")
    for line in pr.changed[:20]:
        _echo(f"  {line}")
    if len(pr.changed) > 20:
        _echo(f"  ... {len(pr.changed) - 20} more")


def _verdict(report: Any) -> str:
    how = "bit for bit" if report.exact else "within tolerance"
    if report.truncated:
        cut = f"the truncated log (t={report.truncated_at_s:.3f} s)"
        return (
            f"identical up to the end of {cut}" if report.identical else f"DIVERGED before the end of {cut}"
        ) + f", commands compared {how}"
    return ("identical" if report.identical else "DIVERGED") + f", commands compared {how}"


def _print_replay(log: str, report: Any, as_json: bool) -> None:
    if as_json:
        out = {k: v for k, v in report.__dict__.items() if k not in ("trace",)}
        click.echo(json.dumps(out, indent=2, default=str))
        return
    _echo(
        f"{log}: {_verdict(report)}: {report.replayed_transitions} transitions replayed "
        f"({report.recorded_transitions} recorded), {report.commands_checked} commands compared"
    )
    for slot, why in report.replayed_components.items():
        _echo(f"  components.{slot}: served from the log ({why})")
    if report.truncated:
        _echo(
            f"  the log is truncated at t={report.truncated_at_s:.3f} s: {report.transitions_identical} of its "
            f"{report.recorded_transitions} transitions up to there replayed identically"
        )
    if report.largest_deviation:
        _echo(f"  largest difference in a command: {report.largest_deviation}")
    if report.first_divergence:
        _echo(f"  first divergence: {report.first_divergence}")
        for change in report.environment_changes:
            _echo(f"  recorded on another machine: {change}")
        if not report.environment_known:
            _echo(
                "  the log does not say which CPU and library versions recorded it (a divergence in the last "
                "bits of a number may come from them)"
            )
    if report.truncated:
        _echo(f"  replay stopped where the log ends (t={report.truncated_at_s:.3f} s)")
    else:
        _echo(f"  replay ended {report.summary.get('final_state')} at t={report.summary.get('sim_time_s')} s")


@click.command()
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="print as JSON")
def inspect(log: str, as_json: bool) -> None:
    """Channels, rates, duration, transitions, failures and the recording machine of a log.

    Every chunk's CRC and every message is checked. Exits 0 when the log reads
    whole (a truncated log too: it says so), 2 when it is damaged: what could
    be read is printed, then one `error:` line per problem (a corrupt chunk,
    with what it held; a malformed message, as `FILE: TOPIC, message N: ...`);
    2 also when the file is not a pickfsm log at all.
    """
    from pickfsm.recording.log import LogError, inspect_log
    from pickfsm.states import FAILURE_PHASE

    try:
        info = inspect_log(log, FAILURE_PHASE)
    except LogError as exc:
        fail(_problem_lines(exc.problems))
    except Exception as exc:  # noqa: BLE001 - the promise is no traceback: say what broke, as a bug
        fail(bug(f"{log}: cannot inspect", exc))
    if as_json:
        click.echo(json.dumps(info, indent=2))
    else:
        _print_inspection(info)
    if info["problems"]:
        fail(_problem_lines(info["problems"]))


def _print_inspection(info: dict[str, Any]) -> None:
    _echo(
        f"{info['path']}: mission {info['mission']!r}, backend {info['backend']}, seed {info['seed']}, "
        f"{info['duration_s']:.2f} s, written by pickfsm {info['pickfsm']}"
        + (f" (TRUNCATED: {info['truncation']})" if info["truncated"] else "")
        + (f" (DAMAGED: {len(info['problems'])} problems)" if info["problems"] else "")
    )
    _echo(f"recorded on: {_machine(info['environment'])}")
    _echo(f"final state: {info['final_state']}")
    _echo(f"{'channel':<24} {'messages':>9} {'rate Hz':>9}")
    for topic, ch in info["channels"].items():
        rate = f"{ch['rate_hz']:9.1f}" if ch["rate_hz"] else f"{'':>9}"
        _echo(f"{topic:<24} {ch['messages']:>9} {rate}")
    _echo(f"{len(info['transitions'])} transitions:")
    for tr in info["transitions"]:
        _echo(f"  {tr['t']:9.3f}  {tr['from']:>12} --{tr['event']}--> {tr['to']:<12} {tr['reason']}")
    _echo(f"{len(info['failures'])} failures detected:")
    for f_ in info["failures"]:
        _echo(f"  {f_['t']:9.3f}  phase {f_['phase']} {f_['event']} in {f_['state']}: {f_['reason']}")


def _machine(env: dict[str, str]) -> str:
    if not env:
        return "not recorded in this log (CPU and library versions unknown)"
    libs = ", ".join(f"{k.removeprefix('lib.')} {v}" for k, v in sorted(env.items()) if k.startswith("lib."))
    return f"{env.get('cpu', '?')}, {env.get('platform', '?')}, Python {env.get('python', '?')}" + (
        f"; {libs}" if libs else ""
    )
