"""Mission and cell files: validation, messages, merging, overrides (src/pickfsm/config.py)."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pickfsm.config import ConfigError, load_mission, mission_from_data
from pickfsm.registry import load_registry

ROOT = Path(__file__).resolve().parents[1]
FAKE_CELL = ROOT / "configs" / "fake_cell.yaml"
DATA = Path(__file__).resolve().parent / "data"
REGISTRY = load_registry(plugins=False)
CELL = yaml.safe_load(FAKE_CELL.read_text(encoding="utf-8"))
# The smallest mission the fake cell runs: one object, one bin that takes it.
MINIMAL = {
    "version": 1,
    "name": "minimal",
    "cell": CELL,
    "scenario": {"objects": [{"category": "M6", "position_m": [0.4, 0.0]}]},
    "bins": {"small": {"position_m": [0.15, 0.42, 0.0], "categories": ["M6"]}},
}


def minimal(**changes) -> dict:
    data = copy.deepcopy(MINIMAL)
    data.update(copy.deepcopy(changes))
    return data


def problems_of(data, **kwargs) -> list[str]:
    with pytest.raises(ConfigError) as exc:
        mission_from_data(data, REGISTRY, **kwargs)
    problems = exc.value.problems
    assert problems, "a ConfigError always says what is wrong"
    for line in problems:
        assert "\n" not in line
    assert str(exc.value) == "\n".join(problems)
    return problems


# ----------------------------------------------------------------------- valid files


def test_minimal_mission_with_an_inline_cell_loads():
    m = mission_from_data(minimal(), REGISTRY)
    assert m.config.name == "minimal"
    assert m.backend.info.name == "fake"
    assert set(m.components) == {"detector", "pose", "tracker", "contact", "fusion", "selector", "planner"}
    contact = m.components["contact"].params
    assert (contact.sigma_n, contact.delta_n, contact.k) == (0.8, 0.75, 3)
    assert m.scenario is not None and m.scenario.objects[0].category == "M6"
    assert m.config.bins["small"].categories == ("M6",)
    assert m.config.retries.relocate == 5  # defaults filled in
    assert m.cell_dir == Path.cwd()


def test_minimal_mission_with_a_relative_cell_path_loads(tmp_path):
    (tmp_path / "configs").mkdir()
    shutil.copy(FAKE_CELL, tmp_path / "configs" / "cell.yaml")
    (tmp_path / "missions").mkdir()
    path = tmp_path / "missions" / "m.yaml"
    path.write_text(yaml.safe_dump(minimal(cell="../configs/cell.yaml")), encoding="utf-8")
    m = load_mission(path, REGISTRY)
    assert m.path == path
    assert m.cell_dir == (tmp_path / "configs").resolve()
    assert m.config.cell.name == "fake-cell"
    assert m.config.cell.camera.fx == 615.0
    assert m.components["pose"].params.grasp_height_m == 0.006


def test_the_shipped_example_loads():
    m = load_mission(ROOT / "examples" / "fake_recovery.yaml", REGISTRY)
    assert len(m.scenario.objects) == 4
    assert m.config.monitors.relocate_radius_m == 0.06
    assert m.cell_dir == (ROOT / "configs").resolve()


# ----------------------------------------------------------------------- broken files


def test_wrong_type():
    assert problems_of(minimal(limits={"tick_s": "abc"})) == ["limits.tick_s: expected a number, got 'abc'"]
    assert problems_of(minimal(retries={"grasp": 2.5})) == ["retries.grasp: expected an integer, got 2.5"]
    assert problems_of(minimal(bins=[1, 2])) == ["bins: expected a mapping, got a list"]


def test_unknown_key_with_did_you_mean():
    assert problems_of(minimal(retries={"relocat": 2})) == [
        "retries.relocat: unknown key (did you mean 'relocate'? allowed: relocate, grasp, pick, reset)"
    ]
    assert problems_of(minimal(components={"contakt": {"name": "quasistatic"}})) == [
        "components.contakt: unknown key (did you mean 'contact'? "
        "allowed: detector, pose, tracker, contact, fusion, selector, planner)"
    ]


def test_unknown_key_in_the_cell():
    cell = copy.deepcopy(CELL)
    cell["gripper"]["area"] = 1.0
    (line,) = problems_of(minimal(cell=cell))
    assert line.startswith("cell.gripper.area: unknown key (did you mean 'area_m2'? allowed: area_m2, ")


def test_missing_key():
    data = minimal()
    del data["name"]
    assert problems_of(data) == ["name: required key missing"]
    data = minimal()
    del data["bins"]
    assert problems_of(data) == ["bins: required key missing"]


def test_a_missing_component_slot_lists_the_choices():
    cell = copy.deepcopy(CELL)
    del cell["components"]["detector"]
    known = ", ".join(REGISTRY.names("detector"))
    assert "fake" in known
    assert problems_of(minimal(cell=cell)) == [f"components.detector: required (choose one of: {known})"]


def test_bad_yaml_syntax_gives_line_and_column(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nbins: {a: [1, 2}\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_mission(path, REGISTRY)
    # Line 2, column 16 is the '}' that closes a flow list still open.
    assert exc.value.problems == [f"{path}:2:16: YAML syntax error: did not find expected ',' or ']'"]


def test_bad_yaml_fixture_file():
    path = DATA / "bad_syntax.yaml"
    with pytest.raises(ConfigError) as exc:
        load_mission(path, REGISTRY)
    (line,) = exc.value.problems
    assert line.startswith(f"{path}:5:1: ")  # the first token after the unclosed mapping
    assert "YAML syntax error" in line


def test_unknown_component_lists_the_known_ones():
    assert problems_of(minimal(components={"contact": {"name": "quasi"}})) == [
        "components.contact.name: unknown contact estimator 'quasi' (did you mean 'quasistatic'?); "
        f"known: {', '.join(REGISTRY.names('contact_estimator'))}"
    ]
    (line,) = problems_of(minimal(components={"selector": {"name": "greedy"}}))
    assert (
        line == "components.selector.name: unknown target selector 'greedy'; "
        "known: confidence, nearest, optimization, random"
    )


def test_unknown_backend():
    cell = copy.deepcopy(CELL)
    cell["backend"] = {"name": "fak"}
    known = ", ".join(REGISTRY.names("backend"))
    assert problems_of(minimal(cell=cell)) == [
        f"cell.backend.name: unknown backend 'fak' (did you mean 'fake'?); known: {known}"
    ]


def test_value_out_of_range():
    (line,) = problems_of(minimal(components={"contact": {"sigma_n": -1}}))
    assert line.startswith("components.contact.sigma_n: must be > 0")
    (line,) = problems_of(minimal(components={"fusion": {"blend": 1.5}}))
    assert line.startswith("components.fusion.blend: must be <= 1")
    cell = copy.deepcopy(CELL)
    cell["gripper"]["area_m2"] = 0
    (line,) = problems_of(minimal(cell=cell))
    assert line.startswith("cell.gripper.area_m2: must be > 0")


def test_grasp_force_ordering():
    assert problems_of(minimal(grasp={"initial_force_n": 20.0})) == ["grasp: initial_force_n must be <= max_force_n"]


def test_scenario_object_with_no_bin():
    data = minimal()
    data["scenario"]["objects"].append({"category": "M10", "position_m": [0.1, 0.1]})
    assert problems_of(data) == ["scenario.objects[1].category: 'M10' has no bin (bins take: M6)"]


def test_unknown_failure_kind():
    data = minimal()
    data["scenario"]["failures"] = [{"kind": "drop"}, {"kind": "explode", "attempt": 1}]
    (line,) = problems_of(data)
    assert line.startswith("scenario.failures[1].kind: unknown kind 'explode' (one of: ")
    assert "'displace'" in line and "'pop_out'" in line
    data["scenario"]["failures"] = [{"attempt": 1}]
    assert problems_of(data) == ["scenario.failures[0]: needs a kind key"]


@pytest.mark.parametrize(("top", "what"), [([1, 2], "a list"), ("cell", "a string"), (None, "empty"), (3, "int")])
def test_top_level_not_a_mapping(top, what):
    assert problems_of(top) == [f"(top level): must be a mapping of keys, not {what}"]


def test_top_level_not_a_mapping_in_a_file(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- a\n- b\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_mission(path, REGISTRY)
    assert exc.value.problems == ["(top level): must be a mapping of keys, not a list"]
    assert not exc.value.located  # the CLI prefixes the file


def test_missing_cell_file(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(minimal(cell="nope.yaml")), encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_mission(path, REGISTRY)
    assert exc.value.problems == [f"cell: {(tmp_path / 'nope.yaml').resolve()}: no such file"]


def test_missing_mission_file(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_mission(tmp_path / "absent.yaml", REGISTRY)
    assert exc.value.problems == [f"{tmp_path / 'absent.yaml'}: no such file"]
    assert exc.value.located


def test_cell_file_that_is_not_a_mapping(tmp_path):
    (tmp_path / "cell.yaml").write_text("42\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        mission_from_data(minimal(cell="cell.yaml"), REGISTRY, path=tmp_path / "m.yaml")
    assert exc.value.problems == [
        f"cell: {(tmp_path / 'cell.yaml').resolve()}: the top level must be a mapping, not int"
    ]


def test_several_problems_are_all_reported():
    problems = problems_of(minimal(foo=1, limits={"tick_s": 0}, retries={"pick": -1}))
    assert sorted(problems) == sorted(
        [
            "foo: unknown key (allowed: version, name, description, cell, scenario, components, bins, "
            "retries, grasp, monitors, limits)",
            "limits.tick_s: must be >= 0.0001",
            "retries.pick: must be >= 0",
        ]
    )


@pytest.mark.parametrize("name", sorted(p.name for p in DATA.glob("*.yaml")))
def test_every_broken_fixture_is_a_config_error(name):
    with pytest.raises(ConfigError) as exc:
        load_mission(DATA / name, REGISTRY)
    assert exc.value.problems
    assert all("\n" not in line for line in exc.value.problems)


def test_cell_path_with_a_nul_byte_is_a_config_error():
    problems_of(minimal(cell="cell\x00.yaml"))


def test_a_key_with_a_newline_still_gives_one_line():
    problems_of(minimal(retries={"re\nlocate": 1}))  # asserts no "\n" in any problem


# ----------------------------------------------------------------------- merging


def test_mission_component_overrides_one_key_and_keeps_the_cells_others():
    m = mission_from_data(minimal(components={"contact": {"sigma_n": 0.5}}), REGISTRY)
    p = m.components["contact"].params
    assert (p.sigma_n, p.delta_n, p.k) == (0.5, 0.75, 3)  # 0.75 and 3 from the cell
    assert m.components["contact"].info.name == "quasistatic"
    # Naming the same component again is still a merge.
    m = mission_from_data(minimal(components={"fusion": {"name": "paper", "blend": 0.2}}), REGISTRY)
    f = m.components["fusion"].params
    assert (f.alpha, f.beta, f.blend, f.mu0) == (-1.0, -0.002, 0.2, 0.5)


def test_naming_another_component_replaces_the_cells_spec():
    cell = copy.deepcopy(CELL)
    cell["components"]["selector"] = {"name": "optimization", "lambda_d": 0.5}
    # lambda_d is no parameter of 'confidence': a merge would be refused, a replacement is not.
    m = mission_from_data(minimal(cell=cell, components={"selector": {"name": "confidence", "s_min": 0.7}}), REGISTRY)
    sel = m.components["selector"]
    assert sel.info.name == "confidence"
    assert sel.params.model_dump() == {"s_min": 0.7}
    # And the cell's own choice stands when the mission says nothing.
    m = mission_from_data(minimal(cell=cell), REGISTRY)
    assert m.components["selector"].params.lambda_d == 0.5


def test_defaults_fill_slots_nobody_names():
    cell = copy.deepcopy(CELL)
    for slot in ("contact", "fusion", "selector"):
        del cell["components"][slot]
    m = mission_from_data(minimal(cell=cell), REGISTRY)
    assert {s: m.components[s].info.name for s in ("contact", "fusion", "selector")} == {
        "contact": "quasistatic",
        "fusion": "paper",
        "selector": "optimization",
    }


# ----------------------------------------------------------------------- overrides


def test_set_override_of_a_component_parameter():
    m = mission_from_data(minimal(), REGISTRY, overrides={"components.contact.sigma_n": 0.5})
    p = m.components["contact"].params
    assert (p.sigma_n, p.delta_n, p.k) == (0.5, 0.75, 3)


def test_set_overrides_of_cell_and_mission_values(tmp_path):
    shutil.copy(FAKE_CELL, tmp_path / "cell.yaml")
    m = mission_from_data(
        minimal(cell="cell.yaml"),
        REGISTRY,
        path=tmp_path / "m.yaml",
        overrides={"cell.gripper.area_m2": 4.0e-4, "limits.tick_s": 0.02, "retries.grasp": 1},
    )
    assert m.config.cell.gripper.area_m2 == 4.0e-4
    assert m.config.cell.gripper.k_a_n_per_m == 800.0
    assert m.config.limits.tick_s == 0.02
    assert m.config.retries.grasp == 1


def test_a_bad_override_is_reported_like_a_bad_file():
    assert problems_of(minimal(), overrides={"components.contact.sigma_n": "abc"}) == [
        "components.contact.sigma_n: expected a number, got 'abc'"
    ]
    (line,) = problems_of(minimal(), overrides={"components.contact.sigma_n": 0})
    assert line.startswith("components.contact.sigma_n: must be > 0")


# ----------------------------------------------------------------------- property

# No control characters (a key or path with a newline gives a two-line problem: see the
# xfail test above) and no "/" (a relative `cell:` path must stay in a directory that is not there).
_text = st.text(alphabet=st.characters(exclude_categories=("Cc", "Cs"), exclude_characters="/"), max_size=10)
_leaf = st.none() | st.booleans() | st.integers() | st.floats() | _text
_yamlish = st.recursive(
    _leaf,
    lambda children: st.lists(children, max_size=4) | st.dictionaries(_text | st.integers(), children, max_size=4),
    max_leaves=12,
)
_top_keys = st.sampled_from(
    [
        "version",
        "name",
        "description",
        "cell",
        "scenario",
        "components",
        "bins",
        "retries",
        "grasp",
        "monitors",
        "limits",
        "extra",
    ]
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


_EXAMPLE = yaml.safe_load((ROOT / "examples" / "fake_recovery.yaml").read_text(encoding="utf-8"))
_EXAMPLE["cell"] = CELL
_EXAMPLE_PATHS = [p for p in _paths(_EXAMPLE) if p]
_NOWHERE = Path("/nonexistent-pickfsm-test-dir/m.yaml")  # relative cell paths resolve to nothing


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.one_of(_yamlish, st.dictionaries(_top_keys, _yamlish, max_size=8)))
def test_arbitrary_data_gives_only_config_errors(data):
    try:
        mission_from_data(data, REGISTRY, path=_NOWHERE)
    except ConfigError as exc:
        assert exc.problems and all("\n" not in line for line in exc.problems)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutations=st.lists(st.tuples(st.sampled_from(_EXAMPLE_PATHS), _yamlish), min_size=1, max_size=3))
def test_a_mutated_example_gives_only_config_errors(mutations):
    data = copy.deepcopy(_EXAMPLE)
    for path, value in mutations:
        node = data
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed this path
    try:
        mission_from_data(data, REGISTRY, path=_NOWHERE)
    except ConfigError as exc:
        assert exc.problems and all("\n" not in line for line in exc.problems)
