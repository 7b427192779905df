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
from typing import Any, Protocol, cast

from pickfsm.registry import Registry

__all__ = ["register", "make_tracker_factory"]


class _Seeded(Protocol):
    seed: int


def _dcf(params: Any, build: Any) -> Any:
    from .dcf import DCFTracker

    return DCFTracker(params)


def _partcf(params: Any, build: Any) -> Any:
    from .partcf import PartCFTracker

    return PartCFTracker(params)


def _opencv(name: str) -> Callable[[Any, Any], Any]:
    def make(params: Any, build: Any) -> Any:
        from .opencv_peers import OpenCVTracker

        return OpenCVTracker(name)

    return make


def register(registry: Registry) -> None:
    from .dcf import DCFParams
    from .opencv_peers import OpenCVTrackerParams, available
    from .partcf import PartCFParams

    registry.add(
        "tracker",
        "dcf",
        _dcf,
        DCFParams,
        "discriminative correlation filter (MOSSE, eq. 5-7), PSR with 11x11 exclusion",
    )
    registry.add(
        "tracker",
        "partcf",
        _partcf,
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
    p = info.params(**(params or {}))

    def make(run: int = 0) -> Any:
        if run and "seed" in type(p).model_fields:
            # A model with a `seed` field has it as an attribute (the trackers' seeds are StrictInt).
            seed = cast(_Seeded, p).seed
            return info.factory(p.model_copy(update={"seed": seed + run}), None)
        return info.factory(p, None)

    return make
