"""What every `pickfsm` command shares: exit codes, one-line errors, text safe to print.

Exit codes: 0 success; 1 the mission ended Aborted (or a replay diverged);
2 a bad file, bad arguments or an output that cannot be written (one line per
problem on stderr, never a traceback); 3 the mission ended Done with objects
it was asked to place still in the cell; 128 + N stopped by signal N
(130 Ctrl-C, 143 SIGTERM, 129 SIGHUP).
"""

from __future__ import annotations

from typing import Any, NoReturn

import click

from pickfsm.config import printable
from pickfsm.registry import Registry, load_registry

EXIT_ABORTED = 1
EXIT_BAD_INPUT = 2
EXIT_INCOMPLETE = 3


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
            fail([f"--set {item!r}: expected KEY=VALUE (e.g. components.contact.sigma_n=0.9)"])
        try:
            out[key] = parse_yaml_value(raw, f"--set {key}")
        except ConfigError as exc:
            fail(exc.problems)
    return out
