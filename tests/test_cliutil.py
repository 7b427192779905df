"""What the commands share: the table of problem lines and the output-folder check."""

from __future__ import annotations

import string
from pathlib import Path

import pytest

from pickfsm.cliutil import MESSAGES, bug, output_folder_problem, problem


@pytest.mark.parametrize("kind", sorted(MESSAGES))
def test_every_message_names_its_fields_and_starts_with_what_it_is_about(kind: str) -> None:
    fields = [name for _, name, _, _ in string.Formatter().parse(MESSAGES[kind]) if name]
    assert fields and len(fields) == len(set(fields)), MESSAGES[kind]
    assert fields[0] in ("option", "what")  # the line opens with the flag (or thing) it is about
    line = problem(kind, **{name: f"<{name}>" for name in fields})
    assert "{" not in line and line.startswith(f"<{fields[0]}>")


def test_a_message_missing_a_field_is_a_key_error_not_a_half_line() -> None:
    with pytest.raises(KeyError):
        problem("at_least", option="--cycles")


def test_a_bug_line_names_the_exception_and_asks_for_a_report() -> None:
    assert bug("x.mcap: cannot replay", ValueError("bad")) == (
        "x.mcap: cannot replay: ValueError: bad (a pickfsm bug: please report it)"
    )


def test_an_output_folder_must_be_a_folder_or_be_makeable(tmp_path: Path) -> None:
    assert output_folder_problem("--out", tmp_path) is None
    assert output_folder_problem("--out", tmp_path / "new") is None
    file = tmp_path / "f"
    file.write_text("")
    assert output_folder_problem("--out", file) == f"--out {file}: exists and is not a folder"
    deep = tmp_path / "no" / "new"
    assert output_folder_problem("--out", deep) == f"--out {deep}: the folder {deep.parent} does not exist"
