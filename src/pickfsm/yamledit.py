"""Editing one block of a YAML file as text, so its comments and layout survive.

`yaml.safe_dump` would lose every comment of a hand-written cell config; the
calibration commands instead rewrite only the lines they change, then check
the result by parsing it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass
class TopLevelBlock:
    """The lines of a top-level `key:` mapping written in block style."""

    lines: list[str]  # the whole file, each line with its ending
    newline: str
    header: int  # index of the `key:` line
    body: list[int]  # indices of the block's content lines (no blanks, no comments)
    child: int  # indentation of the block's direct children

    def indent(self, i: int) -> int:
        return len(self.lines[i]) - len(self.lines[i].lstrip(" "))

    def child_key(self, name: str) -> int | None:
        """Index of the direct child `name:` line, if any."""
        return next(
            (i for i in self.body if self.indent(i) == self.child and re.match(rf"{name}\s*:", self.lines[i].lstrip())),
            None,
        )


def top_level_block(text: str, key: str) -> TopLevelBlock | None:
    """The block under the top-level `key:` (None if absent, empty, or not plain block style)."""
    lines = text.splitlines(keepends=True)
    newline = "\r\n" if "\r\n" in text[:2000] else "\n"
    content = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]

    def indent(i: int) -> int:
        return len(lines[i]) - len(lines[i].lstrip(" "))

    header = next((i for i in content if re.match(rf"{key}\s*:\s*(#.*)?$", lines[i].rstrip("\r\n"))), None)
    if header is None or indent(header) != 0:
        return None
    body = []
    for i in content:
        if i <= header:
            continue
        if indent(i) == 0:
            break
        body.append(i)
    if not body:
        return None
    child = indent(body[0])
    if any(indent(i) < child for i in body):
        return None
    return TopLevelBlock(lines, newline, header, body, child)
