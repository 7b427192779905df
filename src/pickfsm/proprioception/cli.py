"""`pickfsm calibrate contact` and `pickfsm plot proprio`.

Mount with `calibrate.add_command(calibrate_contact)` (it is named
"contact") and `plot.add_command(plot_proprio)` ("proprio"). Exit codes:
0 success, 2 bad input (one line per problem on stderr, never a traceback).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import click

from pickfsm.cliutil import fail, load_registry_with_warnings, problem
from pickfsm.safeio import FileProblem, check_output

if TYPE_CHECKING:
    from pickfsm.proprioception.workflow import ContactRun


@click.command("contact")
@click.argument("mission_or_cell", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--cycles", type=int, default=5, show_default=True, help="free close/open cycles to record")
@click.option(
    "--force-n",
    "forces",
    type=float,
    multiple=True,
    help="commanded closing force, cycled through (repeat for several; default 4 and 8 N)",
)
@click.option("--margin-n", type=float, default=0.15, show_default=True, help="ε_safe: σ = μ_max + ε_safe (N)")
@click.option(
    "--estimator",
    type=click.Choice(["quasistatic", "momentum_observer"]),
    default=None,
    help="the estimator to calibrate (default: the cell's components.contact.name)",
)
@click.option(
    "--fit-damping/--no-fit-damping",
    default=True,
    show_default=True,
    help="momentum observer: also fit the fingers' viscous damping from the same motions",
)
@click.option(
    "--from-log",
    "from_log",
    type=click.Path(dir_okay=False, path_type=Path),
    help="read free motions from a saved log (.npz) instead of recording them",
)
@click.option(
    "--save-log",
    "save_log",
    type=click.Path(dir_okay=False, path_type=Path),
    help="save the recorded free motions (.npz, drawn by `pickfsm plot proprio`)",
)
@click.option("--seed", type=int, default=0, show_default=True, help="seed of the simulated backends")
@click.option(
    "--write", is_flag=True, help="write σ (and the fitted damping) into the cell config's components.contact"
)
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
def calibrate_contact(
    mission_or_cell: Path,
    cycles: int,
    forces: tuple[float, ...],
    margin_n: float,
    estimator: str | None,
    fit_damping: bool,
    from_log: Path | None,
    save_log: Path | None,
    seed: int,
    write: bool,
    as_json: bool,
) -> None:
    """Contact threshold σ = μ_max + ε_safe from free open/close motions (seed 000 §3.3.2).

    \b
    pickfsm calibrate contact configs/pybullet_cell.yaml
    pickfsm calibrate contact examples/failure_recovery.yaml --estimator momentum_observer
    pickfsm calibrate contact CELL --save-log free.npz ... --from-log free.npz --write

    The gripper is closed and opened CYCLES times where the arm stands, with
    nothing between the fingers; μ_max is the largest |F_g| the estimator
    reports away from the two stops. With --write, σ goes into the cell
    config's components.contact.sigma_n (and, for the momentum observer, the
    fitted damping into damping_n_s_per_m), keeping the file's comments when
    its layout allows (it says when it could not).
    """
    from pickfsm.proprioception.calibrate import CalibrationError
    from pickfsm.proprioception.workflow import ContactRequest, run_contact_calibration

    _check_options(cycles, margin_n, from_log, save_log)
    request = ContactRequest(
        mission_or_cell,
        cycles=cycles,
        forces_n=forces,
        margin_n=margin_n,
        estimator=estimator,
        fit_damping=fit_damping,
        from_log=from_log,
        save_log=save_log,
        seed=seed,
        write=write,
    )
    try:
        run = run_contact_calibration(request, load_registry_with_warnings(), progress=_progress)
    except CalibrationError as exc:
        fail(exc.problems)
    notes = _write_sigma(run, mission_or_cell) if write else []
    if save_log is not None:
        notes.append(f"saved the free motions to {save_log}")
    _report(run, notes, written=write, as_json=as_json)


def _check_options(cycles: int, margin_n: float, from_log: Path | None, save_log: Path | None) -> None:
    if cycles < 1:
        fail(problem("at_least", option="--cycles", least=1))
    if from_log is not None and save_log is not None:
        why = "--from-log reads free motions, --save-log records them"
        fail(problem("exclusive", option="--from-log", other="--save-log", why=why))
    if margin_n < 0:
        fail(problem("at_least", option="--margin-n", least=0))
    if save_log is not None:
        try:  # before the gripper moves: a log that cannot be written is refused first
            check_output(save_log, "--save-log")
        except FileProblem as exc:
            fail(str(exc))


def _progress(line: str) -> None:
    click.echo(line, err=True)


def _write_sigma(run: ContactRun, mission_or_cell: Path) -> list[str]:
    """Write σ (and the fitted damping) into the cell's components.contact; the lines that say so."""
    from pickfsm.proprioception.calibrate import CalibrationError, write_contact_params

    assert run.cell_path is not None  # the workflow refused a mission with its cell inline
    updates = run.updates
    try:
        kept = write_contact_params(run.cell_path, updates, default_name=run.configured_name)
    except CalibrationError as exc:
        fail(exc.problems)
    notes = [
        f"wrote {', '.join(f'{k} = {v}' for k, v in updates.items())} into {run.cell_path} "
        f"(components.contact){'' if kept else '; its comments could not be kept'}"
    ]
    own = run.mission_contact
    if own is not None and "sigma_n" in own:
        notes.append(
            f"note: {mission_or_cell} sets its own components.contact.sigma_n ({own['sigma_n']}), "
            "which overrides the cell's"
        )
    return notes


def _report(run: ContactRun, notes: list[str], *, written: bool, as_json: bool) -> None:
    """The result on stdout (JSON or a table), then the notes (on stderr with --json)."""
    if as_json:
        result = run.as_dict()
        if written:
            result["written"] = str(run.cell_path)
        click.echo(json.dumps(result, indent=2, sort_keys=True))
    else:
        _print_contact(run)
    for line in notes:
        click.echo(line, err=as_json)


def _print_contact(run: ContactRun) -> None:
    cal = run.calibration
    click.echo(f"contact estimator   {run.estimator}")
    click.echo(f"free samples        {cal.samples} (away from the stops)")
    if cal.damping_n_s_per_m is not None:
        click.echo(
            f"fitted damping      {cal.damping_n_s_per_m:g} N·s/m  (μ_max without it: "
            f"{cal.mu_max_without_damping_n:.3f} N)"
        )
    click.echo(
        f"μ_max               {cal.mu_max_n:.3f} N  (F_g = {cal.f_at_max_n:+.3f} N at t = {cal.t_at_max_s:.3f} s)"
    )
    click.echo(f"ε_safe              {cal.margin_n:g} N")
    click.echo(f"σ = μ_max + ε_safe  {cal.sigma_n:g} N  (configured: {run.configured_sigma_n:g} N)")


@click.command("proprio")
@click.argument("log_path", metavar="LOG", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="image to write (.png)")
@click.option("--t0", type=float, default=None, help="from this time (s)")
@click.option("--t1", type=float, default=None, help="to this time (s)")
@click.option(
    "--estimator",
    type=click.Choice(["quasistatic", "momentum_observer"]),
    default=None,
    help="recompute F_g from the raw samples with this estimator (default: the recorded F_g)",
)
@click.option("--title", default=None, help="figure title (default: the mission's name)")
@click.option("--renderer", type=click.Choice(["auto", "matplotlib", "opencv"]), default="auto", show_default=True)
@click.option("--size", default="1400x1000", show_default=True, help="image size WxH in pixels")
def plot_proprio(
    log_path: Path,
    out: Path,
    t0: float | None,
    t1: float | None,
    estimator: str | None,
    title: str | None,
    renderer: str,
    size: str,
) -> None:
    """Draw P1, P2, x_f and F_g over time with σ, the contact and contact-loss events
    and the active state, like seed 000 Figure 10, from a proprioception log
    (`pickfsm run --proprio-log`, or `pickfsm calibrate contact --save-log`)."""
    from pickfsm.proprioception.plot import PlotError
    from pickfsm.proprioception.plot import plot_proprio as draw
    from pickfsm.proprioception.proprio_log import ProprioLogError, load_proprio_log

    try:
        w, h = (int(v) for v in size.lower().split("x"))
        if not (200 <= w <= 10000 and 200 <= h <= 10000):
            raise ValueError
    except ValueError:
        fail(problem("expected", option="--size", value=size, what="WxH, each 200 to 10000 pixels"))
    if t0 is not None and t1 is not None and t1 <= t0:
        fail(problem("after", option="--t1", value=t1, other="--t0", other_value=t0))
    try:
        log = load_proprio_log(log_path)
        path = draw(log, out, t_range=(t0, t1), estimator=estimator, title=title, renderer=renderer, size=(w, h))
    except (ProprioLogError, PlotError) as exc:
        fail(str(exc))
    click.echo(f"wrote {path}")
