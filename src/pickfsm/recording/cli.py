"""`pickfsm replay` and `pickfsm inspect`: recorded logs, re-run and described.

Mounted on `pickfsm` by `pickfsm.cli`. Exit codes: 0 identical (or read),
1 diverged, 2 a bad file (one line per problem, never a traceback).
"""

from __future__ import annotations

import json
import sys

import click

from pickfsm.cliutil import fail
from pickfsm.config import ConfigError



@click.command()
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE",
              help="replay with another parameter, e.g. --set components.contact.delta_n=0.5")
@click.option("--proprio-only", is_flag=True,
              help="only re-run the contact estimator over the recorded proprioception (fast)")
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
def replay(log: str, sets: tuple[str, ...], proprio_only: bool, as_json: bool) -> None:
    """Re-run a recorded mission's machine over its log and compare.

    Prints whether the transition sequence and the commands are identical and,
    where they diverge, the first divergence. With --proprio-only, compares the
    contact and contact-loss decisions tick by tick. Exits 0 identical, 1
    diverged, 2 bad file.
    """
    from pickfsm.recording.log import LogError
    from pickfsm.recording.replay import replay_log, replay_proprio

    try:
        if proprio_only:
            pr = replay_proprio(log, load_registry_with_warnings(), parse_sets(sets) or None)
        else:
            report = replay_log(log, load_registry_with_warnings(), parse_sets(sets) or None)
    except (LogError, ConfigError, ValueError) as exc:
        fail(exc.problems if isinstance(exc, ConfigError) else [str(exc)])
        return
    if proprio_only:
        if as_json:
            click.echo(json.dumps(pr.__dict__, indent=2))
        else:
            verdict = "identical" if pr.identical else "DIFFERENT"
            click.echo(f"{log}: contact decisions {verdict} over {pr.ticks} ticks, {pr.samples} samples "
                       f"({pr.sim_time_s:.1f} s)")  # fmt: skip
            for line in pr.changed[:20]:
                click.echo(f"  {line}")
            if len(pr.changed) > 20:
                click.echo(f"  ... {len(pr.changed) - 20} more")
        sys.exit(0 if pr.identical else 1)
    if as_json:
        out = {k: v for k, v in report.__dict__.items() if k not in ("trace",)}
        click.echo(json.dumps(out, indent=2, default=str))
    else:
        verdict = "identical" if report.identical else "DIVERGED"
        click.echo(f"{log}: {verdict}: {report.replayed_transitions} transitions replayed "
                   f"({report.recorded_transitions} recorded), {report.commands_checked} commands compared")  # fmt: skip
        for slot, why in report.replayed_components.items():
            click.echo(f"  components.{slot}: served from the log ({why})")
        if report.truncated:
            click.echo("  the log is truncated: replayed up to its last complete chunk")
        if report.first_divergence:
            click.echo(f"  first divergence: {report.first_divergence}")
        click.echo(f"  replay ended {report.summary.get('final_state')} at t={report.summary.get('sim_time_s')} s")
    sys.exit(0 if report.identical else 1)


@click.command()
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="print as JSON")
def inspect(log: str, as_json: bool) -> None:
    """Channels, rates, duration, transitions and failures of a recorded log."""
    from pickfsm.recording.log import LogError, inspect_log

    try:
        info = inspect_log(log)
    except LogError as exc:
        fail([str(exc)])
        return
    if as_json:
        click.echo(json.dumps(info, indent=2))
        return
    click.echo(f"{info['path']}: mission {info['mission']!r}, backend {info['backend']}, seed {info['seed']}, "
               f"{info['duration_s']:.2f} s, written by pickfsm {info['pickfsm']}"
               + (" (TRUNCATED)" if info["truncated"] else ""))  # fmt: skip
    click.echo(f"final state: {info['final_state']}")
    click.echo(f"{'channel':<24} {'messages':>9} {'rate Hz':>9}")
    for topic, ch in info["channels"].items():
        rate = f"{ch['rate_hz']:9.1f}" if ch["rate_hz"] else f"{'':>9}"
        click.echo(f"{topic:<24} {ch['messages']:>9} {rate}")
    click.echo(f"{len(info['transitions'])} transitions:")
    for tr in info["transitions"]:
        click.echo(f"  {tr['t']:9.3f}  {tr['from']:>12} --{tr['event']}--> {tr['to']:<12} {tr['reason']}")
    click.echo(f"{len(info['failures'])} failures detected:")
    for f_ in info["failures"]:
        click.echo(f"  {f_['t']:9.3f}  phase {f_['phase']} {f_['event']} in {f_['state']}: {f_['reason']}")
