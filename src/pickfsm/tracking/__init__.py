"""Visual tracking under partial occlusion (seed 000 §3.2) and an OTB-style evaluation toolkit (§4.2).

Trackers, all behind `pickfsm.protocols.Tracker` (`init(rgb, box)`,
`update(rgb) -> TrackResult`), registered under these names:

- `dcf`: the plain discriminative correlation filter (eq. 5–7, MOSSE family),
  PSR with the 11×11 exclusion window (`tracking.dcf`);
- `partcf`: the seed's occlusion-robust part-based tracker (`tracking.partcf`);
- `csrt`, `kcf`, `mil`, `boosting`, `tld`, `medianflow`, `mosse`: OpenCV's,
  where the installed OpenCV has them (`tracking.opencv_peers`).

`tracking.evaluation` is the OTB one-pass evaluation (`pickfsm.datasets.tracking` renders the
simulated occlusion dataset), `tracking.cli` the commands.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, cast

from pickfsm.registry import Registry

if TYPE_CHECKING:
    from pickfsm.build import BuildContext

__all__ = ["register", "make_tracker_factory"]


class _Seeded(Protocol):
    seed: int


def _opencv(name: str) -> Callable[[Any, Any], Any]:
    """The factory of OpenCV's tracker `name` (one closure per name: the parameters say nothing of it)."""
    from .opencv_peers import OpenCVTracker

    return lambda params, build: OpenCVTracker(name)


def register(registry: Registry) -> None:
    """The trackers (the `pickfsm` entry point `tracking`)."""
    from .dcf import DCFParams, DCFTracker
    from .opencv_peers import OpenCVTrackerParams, available
    from .partcf import PartCFParams, PartCFTracker

    registry.add(
        "tracker",
        "dcf",
        lambda params, build: DCFTracker(params),
        DCFParams,
        "discriminative correlation filter (MOSSE, eq. 5-7), PSR with 11x11 exclusion",
    )
    registry.add(
        "tracker",
        "partcf",
        lambda params, build: PartCFTracker(params),
        PartCFParams,
        "part-based correlation filters: occlusion from the parts' PSRs, re-acquisition, scale",
    )
    for name, summary in available().items():
        registry.add("tracker", name, _opencv(name), OpenCVTrackerParams, summary)


def tracker_registry() -> Registry:
    """pickfsm's own registry (no plugins), where the trackers are looked up by name."""
    from pickfsm.registry import load_registry

    return load_registry(plugins=False)


def make_tracker_factory(name: str, params: dict[str, Any] | None = None) -> Callable[..., Any]:
    """A function `make(run=0)` that makes a fresh tracker `name` (raises LookupError if unknown).
    A tracker with a `seed` parameter (its random initialisation) gets `seed + run`, so repeated
    runs of a stochastic tracker differ."""
    info = tracker_registry().get("tracker", name)
    if info.backends:
        raise LookupError(
            f"tracker {name!r} reads the {'/'.join(info.backends)} cell, not images: it cannot track a sequence"
        )
    p = info.params(**(params or {}))
    # A sequence is tracked outside any mission: these trackers read only their parameters.
    no_mission = cast("BuildContext", None)

    def make(run: int = 0) -> Any:
        if run and "seed" in type(p).model_fields:
            # A model with a `seed` field has it as an attribute (the trackers' seeds are StrictInt).
            seed = cast(_Seeded, p).seed
            return info.factory(p.model_copy(update={"seed": seed + run}), no_mission)
        return info.factory(p, no_mission)

    return make
