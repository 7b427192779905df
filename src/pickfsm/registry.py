"""The one registry through which a mission file names every pluggable component.

A mission can name only components registered here; nothing in a file is ever
imported or evaluated. Every component registers beside its own code, pickfsm's
and other packages' alike, through the `pickfsm` entry-point group, whose
entries point at a function `register(registry: Registry) -> None`:

    [project.entry-points.pickfsm]
    mycell = "mycell.pickfsm_plugin:register"

A registry is an ordinary object; `load_registry()` builds a fresh one each
call, so tests can extend their own without touching anybody else's.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel

from pickfsm.params import Params

if TYPE_CHECKING:
    from pickfsm.build import BuildContext

# factory(params, build) -> component: the component's validated parameters and what the mission gives.
Factory = Callable[[Any, "BuildContext"], Any]

ENTRY_POINT_GROUP = "pickfsm"
# Entry points whose target is in pickfsm itself are its own components, not plugins.
OWN_PREFIX = "pickfsm."

# Kinds of components, and the key each is configured under in a mission file.
KINDS: dict[str, str] = {
    "backend": "cell.backend",
    "detector": "components.detector",
    "pose_estimator": "components.pose",
    "tracker": "components.tracker",
    "contact_estimator": "components.contact",
    "failure_fusion": "components.fusion",
    "target_selector": "components.selector",
    "motion_planner": "components.planner",
}


class NoParams(Params):
    """Parameters of a component that takes none."""


@dataclass(frozen=True)
class ComponentInfo:
    kind: str
    name: str
    factory: Factory
    params: type[BaseModel]
    summary: str
    # Backends only: the model of the mission's `scenario` section.
    scenario: type[BaseModel] | None = None
    source: str = "pickfsm"
    # The backends it can run on (empty: any), checked when a mission is loaded.
    backends: tuple[str, ...] = ()
    # Backends only: preflight(params, build, planner) -> problems, the checks the backend
    # would make when started that its parameters and the planner's robot model allow now.
    preflight: Callable[..., list[str]] | None = None


class UnknownComponent(LookupError):
    def __init__(self, kind: str, name: str, known: list[str]) -> None:
        self.kind, self.name, self.known = kind, name, known
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        label = kind.replace("_", " ")
        super().__init__(f"unknown {label} {name!r}{hint}; known: {', '.join(known) or '(none)'}")


class Registry:
    def __init__(self) -> None:
        self._items: dict[tuple[str, str], ComponentInfo] = {}
        self.load_errors: list[str] = []

    def add(
        self,
        kind: str,
        name: str,
        factory: Factory,
        params: type[BaseModel] = NoParams,
        summary: str = "",
        *,
        scenario: type[BaseModel] | None = None,
        source: str = "pickfsm",
        backends: tuple[str, ...] = (),
        preflight: Callable[..., list[str]] | None = None,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown component kind {kind!r}; kinds: {', '.join(KINDS)}")
        if (kind, name) in self._items:
            raise ValueError(f"{kind} {name!r} is registered twice")
        self._items[(kind, name)] = ComponentInfo(
            kind, name, factory, params, summary, scenario, source, backends, preflight
        )

    def get(self, kind: str, name: str) -> ComponentInfo:
        try:
            return self._items[(kind, name)]
        except KeyError:
            raise UnknownComponent(kind, name, self.names(kind)) from None

    def names(self, kind: str) -> list[str]:
        return sorted(n for k, n in self._items if k == kind)

    def __iter__(self) -> Iterator[ComponentInfo]:
        return iter(sorted(self._items.values(), key=lambda c: (c.kind, c.name)))

    def __contains__(self, key: tuple[str, str]) -> bool:
        return key in self._items


class RegistrationError(RuntimeError):
    """pickfsm's own components could not be registered: a broken install."""


def load_registry(*, plugins: bool = True) -> Registry:
    """pickfsm's own components plus (unless `plugins=False`) those of installed plugins.

    Both register the same way, through the `pickfsm` entry-point group (pickfsm's
    own entries are in its pyproject.toml, one per package that has components), so
    there is no central list. A broken plugin is recorded in `load_errors`; a broken
    entry of pickfsm's own is a bug and raises."""
    registry = Registry()
    own = 0
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.value.startswith(OWN_PREFIX):
            own += 1
            try:
                ep.load()(registry)
            except Exception as exc:
                raise RegistrationError(f"pickfsm's entry point {ep.name!r} ({ep.value}): {exc}") from exc
        elif plugins:
            try:
                ep.load()(registry)
            except Exception as exc:  # noqa: BLE001 - a broken plugin must not stop the CLI
                registry.load_errors.append(f"plugin {ep.name!r} ({ep.value}): {exc}")
    if own == 0:
        raise RegistrationError(
            "pickfsm's components are not registered: its install metadata has no `pickfsm` entry points; "
            'reinstall it (pip install -e ".[dev]")'
        )
    return registry
