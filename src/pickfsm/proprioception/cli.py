"""`pickfsm calibrate contact` and `pickfsm plot proprio`.

Mount with `calibrate.add_command(calibrate_contact)` (it is named
"contact") and `plot.add_command(plot_proprio)` ("proprio"). Exit codes:
0 success, 2 bad input (one line per problem on stderr, never a traceback).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from pickfsm.cliutil import fail, load_registry_with_warnings
from pickfsm.safeio import FileProblem, check_output

# An object the scenario needs, far from the gripper, for a cell file given alone.
PLACEHOLDER_SCENARIOS: dict[str, dict[str, Any]] = {
    "pybullet": {"parts": [{"shape": "cuboid", "category": "calibration", "position_m": [0.45, -0.3]}]},
    "fake": {"objects": [{"category": "calibration", "position_m": [0.45, -0.3]}]},
}
PLACEHOLDER_BIN = {"position_m": [0.35, 0.42, 0.0], "categories": ["calibration"]}


def _load_target(path: Path, registry: Any) -> tuple[Any, Path | None, dict[str, Any]]:
    """(LoadedMission, the cell file to write to, the mission's own components) for a mission or a cell."""
    from pickfsm.config import ConfigError, mission_from_data, read_yaml

    try:
        data = read_yaml(path)
    except ConfigError as exc:
        fail(exc.problems)
    if not isinstance(data, dict):
        fail(f"{path}: the top level must be a mapping")
    cell_path: Path | None
    own: dict[str, Any] = {}
    if "cell" in data:  # a mission
        cell = data["cell"]
        cell_path = (path.parent / cell).resolve() if isinstance(cell, str) else None
        own = data.get("components") or {}
        mission = data
    elif "backend" in data:  # a cell
        cell_path = path.resolve()
        backend = data["backend"].get("name") if isinstance(data["backend"], dict) else None
        mission = {
            "version": 1,
            "name": "calibrate-contact",
            "cell": str(cell_path),
            "scenario": PLACEHOLDER_SCENARIOS.get(str(backend), {}),
            "bins": {"calibration": PLACEHOLDER_BIN},
        }
    else:
        fail(f"{path}: neither a mission (no `cell:`) nor a cell config (no `backend:`)")
    try:
        loaded = mission_from_data(mission, registry, path=path)
    except ConfigError as exc:
        lines = exc.problems if exc.located else [f"{path}: {p}" for p in exc.problems]
        if "cell" not in data:
            lines.append(f"{path}: a cell given alone needs a scenario for its backend; give a mission file instead")
        fail(lines)
    return loaded, cell_path, own if isinstance(own, dict) else {}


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
def calibrate_contact(  # noqa: C901 - issue 15: to become a workflow that returns its result, with a thin command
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
    from pickfsm.build import BuildContext, bins_from_config
    from pickfsm.proprioception.calibrate import (
        CalibrationError,
        estimator_params,
        record_free_motions,
        write_contact_params,
    )
    from pickfsm.proprioception.calibrate import calibrate_contact as run_calibration
    from pickfsm.proprioception.recording import ProprioLogError, load_proprio_log

    if cycles < 1:
        fail("--cycles must be at least 1")
    if from_log is not None and save_log is not None:
        fail("--from-log reads free motions; --save-log records them: give one of the two")
    if margin_n < 0:
        fail("--margin-n must be >= 0")
    registry = load_registry_with_warnings()
    loaded, cell_path, own = _load_target(mission_or_cell, registry)
    model = loaded.config.cell.gripper
    configured = loaded.components.get("contact")
    configured_name = configured.info.name if configured is not None else "quasistatic"
    name = estimator or configured_name
    if name not in ("quasistatic", "momentum_observer"):
        fail(
            f"components.contact.name is {name!r}; calibration knows quasistatic and momentum_observer "
            "(pick one with --estimator)"
        )
    values = configured.params.model_dump() if configured is not None and configured.info.name == name else {}
    if write:
        if cell_path is None:
            fail(f"{mission_or_cell}: the mission holds its cell inline; --write needs a cell file")
        if name != configured_name:
            fail(
                f"--write: the cell uses the {configured_name!r} contact estimator; calibrate that one, or set "
                f"components.contact.name: {name} in {cell_path} first"
            )
        try:
            check_output(cell_path, "--write")
        except FileProblem as exc:
            fail(str(exc))
    try:
        params = estimator_params(name, values)
        if from_log is not None:
            log = load_proprio_log(from_log)
        else:
            click.echo(f"closing and opening the gripper {cycles} times with nothing between the fingers ...", err=True)
            build = BuildContext(loaded.config, loaded.cell_dir, loaded.scenario, bins_from_config(loaded.config), seed)
            try:
                backend = loaded.backend.info.factory(loaded.backend.params, build)
            except (ValueError, OSError) as exc:
                fail(f"{mission_or_cell}: cannot set up the cell: {exc}")
            try:
                log = record_free_motions(backend, model, cycles=cycles, forces_n=forces or (4.0, 8.0))
            finally:
                backend.close()
            if save_log is not None:
                log.meta.update({"sigma_n": params.sigma_n, "delta_n": params.delta_n, "k": params.k})
                log.save(save_log)
        cal = run_calibration(log, model, name, params, margin_n=margin_n, fit_damping=fit_damping)
    except (CalibrationError, ProprioLogError) as exc:
        fail(getattr(exc, "problems", None) or [str(exc)])
    result = cal.as_dict()
    result["current_sigma_n"] = params.sigma_n
    notes: list[str] = []
    if write:
        assert cell_path is not None
        updates: dict[str, Any] = {"sigma_n": cal.sigma_n}
        if cal.damping_n_s_per_m is not None:
            updates["damping_n_s_per_m"] = cal.damping_n_s_per_m
        try:
            kept = write_contact_params(cell_path, updates, default_name=configured_name)
        except CalibrationError as exc:
            fail(exc.problems)
        result["written"] = str(cell_path)
        notes.append(
            f"wrote {', '.join(f'{k} = {v}' for k, v in updates.items())} into {cell_path} "
            f"(components.contact){'' if kept else '; its comments could not be kept'}"
        )
        mission_contact = own.get("contact") if isinstance(own, dict) else None
        if isinstance(mission_contact, dict) and "sigma_n" in mission_contact:
            notes.append(
                f"note: {mission_or_cell} sets its own components.contact.sigma_n "
                f"({mission_contact['sigma_n']}), which overrides the cell's"
            )
    if save_log is not None:
        notes.append(f"saved the free motions to {save_log}")
    if as_json:
        click.echo(json.dumps(result, indent=2, sort_keys=True))
    else:
        click.echo(f"contact estimator   {name}")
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
        click.echo(f"σ = μ_max + ε_safe  {cal.sigma_n:g} N  (configured: {params.sigma_n:g} N)")
    for line in notes:
        click.echo(line, err=as_json)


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
    from pickfsm.proprioception.recording import ProprioLogError, load_proprio_log

    try:
        w, h = (int(v) for v in size.lower().split("x"))
        if not (200 <= w <= 10000 and 200 <= h <= 10000):
            raise ValueError
    except ValueError:
        fail(f"--size {size!r}: expected WxH, each 200 to 10000 pixels")
    if t0 is not None and t1 is not None and t1 <= t0:
        fail(f"--t1 ({t1}) must be after --t0 ({t0})")
    try:
        log = load_proprio_log(log_path)
        path = draw(log, out, t_range=(t0, t1), estimator=estimator, title=title, renderer=renderer, size=(w, h))
    except (ProprioLogError, PlotError) as exc:
        fail(str(exc))
    click.echo(f"wrote {path}")
