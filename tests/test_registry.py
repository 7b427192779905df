"""The component registry and plugin loading (src/pickfsm/registry.py)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest
from pydantic import BaseModel

import pickfsm.fusion as fusion_module
import pickfsm.registry as registry_module
from pickfsm import proprioception
from pickfsm.registry import (
    ENTRY_POINT_GROUP,
    KINDS,
    NoParams,
    RegistrationError,
    Registry,
    UnknownComponent,
    load_registry,
)


class ThresholdParams(BaseModel):
    sigma: float = 1.0


def factory(params: Any, build: Any) -> str:
    return "built"


def test_add_get_names():
    r = Registry()
    r.add("contact_estimator", "b_est", factory, ThresholdParams, "second")
    r.add("contact_estimator", "a_est", factory, summary="first")
    r.add("tracker", "kcf", factory)
    info = r.get("contact_estimator", "b_est")
    assert (info.kind, info.name, info.params, info.summary, info.source) == (
        "contact_estimator",
        "b_est",
        ThresholdParams,
        "second",
        "pickfsm",
    )
    assert info.factory(None, None) == "built"
    assert r.get("contact_estimator", "a_est").params is NoParams
    assert r.names("contact_estimator") == ["a_est", "b_est"]  # sorted
    assert r.names("tracker") == ["kcf"]
    assert r.names("detector") == []
    assert ("tracker", "kcf") in r and ("tracker", "csrt") not in r
    assert [(c.kind, c.name) for c in r] == [
        ("contact_estimator", "a_est"),
        ("contact_estimator", "b_est"),
        ("tracker", "kcf"),
    ]


def test_duplicate_registration_is_refused():
    r = Registry()
    r.add("detector", "yolo", factory)
    with pytest.raises(ValueError, match="registered twice"):
        r.add("detector", "yolo", factory)
    r.add("tracker", "yolo", factory)  # same name, other kind: fine


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown component kind 'detektor'") as exc:
        Registry().add("detektor", "yolo", factory)
    for kind in KINDS:
        assert kind in str(exc.value)


def test_unknown_component_lists_known_names_with_did_you_mean():
    r = Registry()
    for name in ("quasistatic", "momentum", "learned"):
        r.add("contact_estimator", name, factory)
    with pytest.raises(UnknownComponent) as exc:
        r.get("contact_estimator", "quasistatik")
    msg = str(exc.value)
    assert msg == (
        "unknown contact estimator 'quasistatik' (did you mean 'quasistatic'?); known: learned, momentum, quasistatic"
    )
    assert (exc.value.kind, exc.value.name, exc.value.known) == (
        "contact_estimator",
        "quasistatik",
        ["learned", "momentum", "quasistatic"],
    )
    assert isinstance(exc.value, LookupError)


def test_unknown_component_without_a_close_match_or_any_known():
    r = Registry()
    r.add("detector", "yolo", factory)
    assert str(pytest.raises(UnknownComponent, r.get, "detector", "zzzz").value) == (
        "unknown detector 'zzzz'; known: yolo"
    )
    assert str(pytest.raises(UnknownComponent, r.get, "tracker", "kcf").value) == (
        "unknown tracker 'kcf'; known: (none)"
    )


def test_builtin_components_are_registered():
    r = load_registry(plugins=False)
    assert "quasistatic" in r.names("contact_estimator")
    assert r.names("failure_fusion") == ["paper"]
    assert r.names("target_selector") == ["confidence", "nearest", "optimization", "random"]
    assert "fake" in r.names("backend")
    assert r.load_errors == []
    assert load_registry(plugins=False) is not r  # a fresh one each call


@dataclass
class FakeEntryPoint:
    name: str
    value: str
    target: Any

    def load(self) -> Any:
        if isinstance(self.target, Exception):
            raise self.target
        return self.target


def _register_mycell(registry: Registry) -> None:
    registry.add("detector", "mycell_detector", factory, summary="plugin detector", source="mycell")


def _register_broken(registry: Registry) -> None:
    raise RuntimeError("needs a GPU")


def test_load_registry_picks_up_plugins_and_records_broken_ones(monkeypatch):
    groups = []

    def fake_entry_points(*, group: str):
        groups.append(group)
        return [
            # pickfsm's own entry points register its components the same way.
            FakeEntryPoint("fusion", "pickfsm.fusion:register", fusion_module.register),
            FakeEntryPoint("proprioception", "pickfsm.proprioception:register", proprioception.register),
            FakeEntryPoint("mycell", "mycell.pickfsm_plugin:register", _register_mycell),
            FakeEntryPoint("broken", "broken.plugin:register", _register_broken),
            FakeEntryPoint("missing", "missing.module:register", ModuleNotFoundError("No module named 'missing'")),
            # A plugin that re-registers a built-in name is refused, not fatal.
            FakeEntryPoint("clash", "clash:register", lambda r: r.add("contact_estimator", "quasistatic", factory)),
        ]

    monkeypatch.setattr(registry_module, "entry_points", fake_entry_points)
    r = load_registry()
    assert groups == [ENTRY_POINT_GROUP] == ["pickfsm"]
    info = r.get("detector", "mycell_detector")
    assert (info.source, info.summary) == ("mycell", "plugin detector")
    assert r.get("failure_fusion", "paper").source == "pickfsm"
    assert r.load_errors == [
        "plugin 'broken' (broken.plugin:register): needs a GPU",
        "plugin 'missing' (missing.module:register): No module named 'missing'",
        "plugin 'clash' (clash:register): contact_estimator 'quasistatic' is registered twice",
    ]
    # The built-ins are all still there.
    assert "quasistatic" in r.names("contact_estimator")


def test_load_registry_without_plugins_loads_only_pickfsms_own_entry_points(monkeypatch):
    def fake_entry_points(*, group: str):
        return [
            FakeEntryPoint("fusion", "pickfsm.fusion:register", fusion_module.register),
            FakeEntryPoint("mycell", "mycell.pickfsm_plugin:register", AssertionError("plugin loaded")),
        ]

    monkeypatch.setattr(registry_module, "entry_points", fake_entry_points)
    r = load_registry(plugins=False)
    assert r.names("failure_fusion") == ["paper"]
    assert r.names("detector") == [] and r.load_errors == []


def test_a_broken_entry_point_of_pickfsms_own_raises_and_a_missing_install_is_named(monkeypatch):
    def broken(*, group: str):
        return [FakeEntryPoint("fusion", "pickfsm.fusion:register", ImportError("cannot import name 'PaperFusion'"))]

    monkeypatch.setattr(registry_module, "entry_points", broken)
    with pytest.raises(RegistrationError, match=r"entry point 'fusion' \(pickfsm.fusion:register\): cannot import"):
        load_registry(plugins=False)
    monkeypatch.setattr(registry_module, "entry_points", lambda *, group: [])
    with pytest.raises(RegistrationError, match="not registered.*reinstall"):
        load_registry()


def test_every_package_with_a_register_function_is_an_entry_point():
    """No central list: what registers, registers through pyproject's entry points."""
    import tomllib

    from conftest import ROOT

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"]["pickfsm"]
    registering = set()
    for root, package in ((ROOT / "src" / "pickfsm", "pickfsm"), (ROOT / "backends", "pickfsm.backends")):
        for path in root.rglob("*.py"):
            if "def register(registry" in path.read_text():
                parts = path.relative_to(root).with_suffix("").parts
                parts = parts[:-1] if parts[-1] == "__init__" else parts
                registering.add(".".join((package, *parts)) + ":register")
    assert registering == set(declared.values())
