"""What every `pickfsm` command shares: exit codes, one-line errors, text safe to print.

Exit codes: 0 success; 1 the mission ended Aborted (or a replay diverged);
2 a bad file, bad arguments or an output that cannot be written (one line per
problem on stderr, never a traceback); 3 the mission ended Done with objects
it was asked to place still in the cell; 128 + N stopped by signal N
(130 Ctrl-C, 143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

import click

from pickfsm.config import printable
from pickfsm.registry import Registry, load_registry
from pickfsm.safeio import writable_folder

EXIT_ABORTED = 1
EXIT_BAD_INPUT = 2
EXIT_INCOMPLETE = 3

# The problem lines the commands print for their options, one shape per kind of problem, so the
# same problem reads the same in every command. (A file's own problems come from where it is read:
# the mission's validation, the log reader, the dataset reader.)
MESSAGES: dict[str, str] = {
    "expected": "{option} {value!r}: expected {what}",
    "at_least": "{option} must be at least {least}",
    "after": "{option} ({value}) must be after {other} ({other_value})",
    "exclusive": "{option} and {other}: give one of the two ({why})",
    "needs": "{option} needs {what}",
    "none_given": "{option}: give at least one {what}",
    "no_file": "{option} {path}: no such file",
    "not_a_folder": "{option} {path}: exists and is not a folder",
    "no_parent": "{option} {path}: the folder {parent} does not exist",
    "read_only": "{option} {path}: the folder {folder} is not writable",
    "not_made": "{option} {path}: cannot be made: {why}",
    "not_written": "{option} {path}: not written: {why}",
    "bug": "{what}: {error_type}: {error} (a pickfsm bug: please report it)",
}


def problem(kind: str, **fields: Any) -> str:
    """The line of `MESSAGES[kind]` with its fields filled in."""
    return MESSAGES[kind].format(**fields)


def bug(what: str, exc: BaseException) -> str:
    """The line for an error that should not happen: what failed, the exception, and to report it."""
    return problem("bug", what=what, error_type=type(exc).__name__, error=exc)


class CommandError(click.ClickException):
    """What every command reports for a bad file, flag or output: one `error:` line per
    problem on stderr and exit 2, shown by click like any of its own usage errors."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, problems: list[str] | str, where: str | None = None) -> None:
        lines = [problems] if isinstance(problems, str) else list(problems)
        self.lines = [printable(f"{where}: {line}" if where else line) for line in lines]
        super().__init__("; ".join(self.lines))

    def show(self, file: Any = None) -> None:
        for line in self.lines:
            click.echo(f"error: {line}", err=True)


def fail(problems: list[str] | str, where: str | None = None) -> NoReturn:
    """Stop the command with `CommandError`: one `error:` line per problem, exit 2."""
    raise CommandError(problems, where)


def output_folder_problem(option: str, path: Path) -> str | None:
    """Why `option` cannot take a command's output folder, or None: it must be a writable folder,
    or not exist yet in a writable folder (made once the inputs have been checked)."""
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            return problem("not_a_folder", option=option, path=path)
        return None if writable_folder(path) else problem("read_only", option=option, path=path, folder=path)
    if not path.parent.is_dir():
        return problem("no_parent", option=option, path=path, parent=path.parent)
    return None if writable_folder(path.parent) else problem("read_only", option=option, path=path, folder=path.parent)


def load_registry_with_warnings() -> Registry:
    """The registry, with a warning line for each plugin that failed to load."""
    registry = load_registry()
    for line in registry.load_errors:
        click.echo(f"warning: {printable(line)}", err=True)
    return registry


def parse_sets(values: tuple[str, ...]) -> dict[str, Any]:
    """`--set KEY=VALUE` options as {dotted key: YAML value}."""
    from pickfsm.config import ConfigError, parse_yaml_value

    out = {}
    for item in values:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            fail(
                problem("expected", option="--set", value=item, what="KEY=VALUE (e.g. components.contact.sigma_n=0.9)")
            )
        try:
            out[key] = parse_yaml_value(raw, f"--set {key}")
        except ConfigError as exc:
            fail(exc.problems)
    return out


class Progress:
    """rich progress bars on a terminal; plain, sparse lines otherwise."""

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.done = total, label, 0
        self._bar: Any = None
        self._task: Any = None

    @contextmanager
    def run(self) -> Iterator[Progress]:
        if sys.stderr.isatty():
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            with Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                transient=True,
            ) as bar:
                self._bar = bar
                self._task = bar.add_task(self.label, total=self.total)
                yield self
            self._bar = None
        else:
            yield self

    def advance(self, note: str = "") -> None:
        self.advance_by(1, note)

    def advance_by(self, n: int, note: str = "") -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(self._task, advance=n, description=f"{self.label} {note}".strip())

    def say(self, line: str) -> None:
        if self._bar is not None:
            self._bar.console.print(line)
        else:
            click.echo(line, err=True)
