"""The tracking package's components: registered by name, strict parameters, one interface."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pickfsm.datasets.tracking import plan_sequences
from pickfsm.registry import Registry
from pickfsm.tracking import make_tracker_factory, register, tracker_registry
from pickfsm.tracking.opencv_peers import OpenCVTracker, available, missing
from pickfsm.types import TrackResult


def test_register_adds_our_trackers_and_the_opencv_ones_this_build_has() -> None:
    reg = Registry()
    register(reg)
    names = reg.names("tracker")
    assert {"dcf", "partcf"} <= set(names)
    assert set(available()) <= set(names)
    assert not set(missing()) & set(names)
    assert "mil" in available()  # in every OpenCV 4.5+ / 5 build, contrib or not
    for name in names:
        info = reg.get("tracker", name)
        assert info.summary
        assert info.params.model_config.get("extra") == "forbid"
        assert info.params.model_config.get("frozen") is True


def test_params_reject_unknown_keys() -> None:
    info = tracker_registry().get("tracker", "partcf")
    with pytest.raises(ValidationError):
        info.params(gird=(2, 2))
    assert info.params(grid=(2, 2)).grid == (2, 2)


@pytest.mark.parametrize("name", ["dcf", "partcf", *sorted(available())])
def test_every_tracker_follows_the_protocol(name: str) -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    t = make_tracker_factory(name)()
    assert callable(getattr(t, "init", None)) and callable(getattr(t, "update", None))
    t.init(img, (60.0, 40.0, 30.0, 30.0))
    res = t.update(img)
    assert isinstance(res, TrackResult)
    if res.box is not None:
        assert len(res.box) == 4 and all(isinstance(v, float) for v in res.box)


def test_an_opencv_tracker_this_build_lacks_says_how_to_get_it() -> None:
    for name in missing():
        with pytest.raises(LookupError, match="opencv-contrib-python-headless"):
            OpenCVTracker(name)


def test_unknown_tracker_is_a_lookup_error_naming_the_known_ones() -> None:
    with pytest.raises(LookupError, match="partcf"):
        make_tracker_factory("partfc")


def test_a_tracker_that_reads_a_simulated_cell_cannot_track_a_sequence() -> None:
    assert tracker_registry().get("tracker", "fake").backends == ("fake",)
    with pytest.raises(LookupError, match="reads the fake cell, not images"):
        make_tracker_factory("fake")


def test_dataset_plan_mixes_targets_occluders_and_failures() -> None:
    specs = plan_sequences(21, seed=0)
    assert len(specs) == 21 and len({s.name for s in specs}) == 21
    assert {s.failure for s in specs} == {"none", "displace", "grasp", "pickup"}
    assert {s.target for s in specs} == {"box", "bolt"}
    assert 5 <= sum(s.occluder for s in specs) <= 10
    assert all(34 <= abs(s.mount_yaw_deg) <= 46 for s in specs)
    assert plan_sequences(21, seed=0) == specs  # reproducible
    assert plan_sequences(21, seed=1) != specs
