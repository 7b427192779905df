"""The package list in pyproject.toml covers every module directory (an editable
install would hide a missing one; a wheel would not)."""

from __future__ import annotations

import tomllib

from conftest import ROOT


def test_every_package_directory_is_listed_and_has_an_init():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    mapping = config["package-dir"]
    found = set()
    for prefix, folder in (
        ("pickfsm", "src/pickfsm"),
        ("pickfsm.backends", mapping["pickfsm.backends"]),
        ("pickfsm.states", mapping["pickfsm.states"]),
    ):
        base = ROOT / folder
        for init in base.rglob("*.py"):
            rel = init.parent.relative_to(base)
            if "__pycache__" in rel.parts:
                continue
            name = ".".join([prefix, *rel.parts])
            assert (init.parent / "__init__.py").exists(), f"{init.parent} has no __init__.py"
            found.add(name)
    assert found == listed, (found - listed, listed - found)
    assert (ROOT / "src" / "pickfsm" / "py.typed").exists()
