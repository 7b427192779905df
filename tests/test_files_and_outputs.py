"""Files a user names: YAML read strictly and boundedly, `cell:` and `robot.urdf` read only as
regular files, outputs checked before the run and written whole, `--write` careful with the file."""

from __future__ import annotations

import os
import shutil
import stat
import time
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from pickfsm.calibration.cellfile import CellFileError, write_T_flange_cam
from pickfsm.cli import main
from pickfsm.config import ConfigError, mission_from_data, read_yaml
from pickfsm.proprioception.calibrate import CalibrationError, write_contact_params
from pickfsm.registry import load_registry
from pickfsm.safeio import FileProblem, write_atomic
from pickfsm.yamlfile import MAX_DEPTH

from conftest import FAKE_CELL, M6, ROOT, fake_mission

REGISTRY = load_registry(plugins=False)


def invoke(*args: str):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(main, list(args))


def mission_file(tmp_path: Path, **sections) -> Path:  # type: ignore[no-untyped-def]
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(fake_mission([M6], **sections)), encoding="utf-8")
    return path


# ----------------------------------------------------------------------- strict YAML


@pytest.mark.parametrize(
    "text, line",
    [
        (
            "bins:\n  a: {position_m: [0.1, 0.4, 0], categories: [M6]}\nbins:\n  b: {}\n",
            "6:1: duplicate key 'bins' (first given on line 4)",
        ),
        ("retries:\n  grasp: 3\n  grasp: 0\n", "6:3: duplicate key 'grasp' (first given on line 5)"),
        ("scenario:\n  objects:\n    - {category: M6, category: M8}\n", "duplicate key 'category'"),
    ],
)
def test_duplicate_keys_are_refused_at_any_depth(tmp_path, text, line):
    path = tmp_path / "dup.yaml"
    path.write_text(f"version: 1\nname: d\ncell: {FAKE_CELL}\n{text}", encoding="utf-8")
    r = invoke("validate", str(path))
    assert r.exit_code == 2 and line in r.stderr, r.stderr


@pytest.mark.parametrize("value", ["yes", "no", "on", "off", "y", "true", "True", "1_000", "1:30"])
def test_yaml_1_1_booleans_and_sexagesimals_are_not_numbers(tmp_path, value):
    path = mission_file(tmp_path)
    path.write_text(path.read_text() + f"grasp: {{initial_force_n: {value}}}\n", encoding="utf-8")
    r = invoke("validate", str(path))
    assert r.exit_code == 2 and "grasp.initial_force_n: expected a number" in r.stderr, r.stderr


def test_yaml_1_2_numbers_read_as_numbers(tmp_path):
    path = mission_file(tmp_path)
    path.write_text(path.read_text() + "grasp: {initial_force_n: 4e0, max_force_n: 012}\n", encoding="utf-8")
    loaded = mission_from_data(read_yaml(path), REGISTRY, path=path)
    assert loaded.config.grasp.initial_force_n == 4.0 and loaded.config.grasp.max_force_n == 12.0  # not octal


def test_deep_nesting_and_alias_bombs_are_refused(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("scenario: " + "[" * 600 + "]" * 600 + "\n", encoding="utf-8")
    r = invoke("validate", str(deep))
    assert r.exit_code == 2 and "Traceback" not in r.output
    deep.write_text("a: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1) + "\n", encoding="utf-8")
    assert f"nested more than {MAX_DEPTH} levels deep" in invoke("validate", str(deep)).stderr
    bomb = tmp_path / "bomb.yaml"
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    bomb.write_text("\n".join(levels) + "\n", encoding="utf-8")
    r = invoke("validate", str(bomb))
    assert r.exit_code == 2 and "aliases count each time they are used" in r.stderr


def test_a_50_mb_file_is_refused_from_its_size(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:  # sparse: no 50 MB written
        f.truncate(50 * 2**20)
    t0 = time.perf_counter()
    r = invoke("validate", str(big))
    took = time.perf_counter() - t0
    assert r.exit_code == 2 and "50.0 MiB; files over 4 MiB are refused" in r.stderr
    # Refused from its size before a byte is read: far under the 2 s a user would wait.
    assert took < 2.0


# ----------------------------------------------------------------------- what `cell:` may name


def _cell_problem(tmp_path: Path, cell: str) -> str:
    path = tmp_path / "m.yaml"
    path.write_text(
        f"version: 1\nname: c\ncell: {cell}\nbins: {{a: {{position_m: [0.1, 0.4, 0], categories: [M6]}}}}\n",
        encoding="utf-8",
    )
    r = invoke("validate", str(path))
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    return r.stderr


def test_cell_must_be_a_regular_file(tmp_path):
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    assert "a FIFO (named pipe), not a regular file" in _cell_problem(tmp_path, str(fifo))  # no hang
    assert "a device, not a regular file" in _cell_problem(tmp_path, "/dev/zero")
    assert "a folder, not a regular file" in _cell_problem(tmp_path, str(tmp_path))
    loop = tmp_path / "loop.yaml"
    loop.symlink_to(tmp_path / "loop.yaml")
    assert "cannot read" in _cell_problem(tmp_path, str(loop))
    assert "no such file" in _cell_problem(tmp_path, str(tmp_path / "absent.yaml"))


def test_a_file_that_is_not_a_cell_is_not_echoed(tmp_path):
    secret = tmp_path / "secret.yaml"
    secret.write_text("root: hunter2\nadmin_token: s3cr3t-value\n", encoding="utf-8")
    err = _cell_problem(tmp_path, str(secret))
    assert "not a cell config (it has no `backend:` key)" in err
    assert "hunter2" not in err and "admin_token" not in err and "s3cr3t" not in err


def test_robot_urdf_names_a_urdf_file_only(tmp_path):
    cell = read_yaml(FAKE_CELL)
    for urdf, message in (("/etc/passwd", "must name a .urdf file"), ("/nonexistent/arm.urdf", "no such file")):
        cell["robot"]["urdf"] = urdf
        with pytest.raises(ConfigError) as exc:
            mission_from_data(fake_mission(cell=cell), REGISTRY, path=tmp_path / "m.yaml")
        assert any(p.startswith("cell.robot.urdf:") and message in p for p in exc.value.problems)


def test_keys_from_a_file_are_shortened_and_control_characters_escaped(tmp_path):
    data = fake_mission([M6])
    data["retries"] = {"x" * 500: 1, "bad\x1b[2Jkey": 2}
    with pytest.raises(ConfigError) as exc:
        mission_from_data(data, REGISTRY, path=tmp_path / "m.yaml")
    assert all(len(line) < 400 and "\x1b" not in line for line in exc.value.problems)


def test_abort_messages_cannot_carry_escape_codes():
    data = fake_mission([M6], [{"kind": "arm_fault", "at_s": 1.0, "message": "\x1b[2J\x1b[31mpwned"}])
    with pytest.raises(ConfigError, match=r"scenario.failures\[0\].message: .*printable"):
        mission_from_data(data, REGISTRY, path=ROOT / "m.yaml")


# ----------------------------------------------------------------------- outputs of `run`


@pytest.mark.parametrize("option", ["--trace", "--summary", "--record", "--proprio-log"])
def test_an_output_onto_an_input_is_refused_before_the_run(tmp_path, option):
    path = mission_file(tmp_path)
    before = path.read_bytes()
    r = invoke("run", str(path), option, str(path), "-q")
    assert r.exit_code == 2 and "is an input of this run" in r.stderr
    assert path.read_bytes() == before
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    path.write_text(yaml.safe_dump(fake_mission([M6], cell="cell.yaml")), encoding="utf-8")
    r = invoke("run", str(path), option, str(cell), "-q")
    assert r.exit_code == 2 and "is an input of this run" in r.stderr
    assert cell.read_bytes() == FAKE_CELL.read_bytes()


def test_outputs_are_checked_before_the_run(tmp_path):
    path = mission_file(tmp_path)
    ro = tmp_path / "ro.json"
    ro.write_text("{}")
    ro.chmod(0o444)
    ro_dir = tmp_path / "ro"
    ro_dir.mkdir()
    ro_dir.chmod(0o555)
    r = invoke(
        "run",
        str(path),
        "-q",
        "--trace",
        str(tmp_path / "missing" / "t.jsonl"),
        "--summary",
        str(ro),
        "--record",
        str(ro_dir / "r.mcap"),
        "--proprio-log",
        "/dev/full/p.npz",
    )
    lines = r.stderr.splitlines()
    assert r.exit_code == 2 and len(lines) == 4, r.stderr
    assert "--trace" in lines[0] and "the folder" in lines[0] and "does not exist" in lines[0]
    assert "--summary" in lines[1] and "read-only" in lines[1]
    assert "--record" in lines[2] and "not writable" in lines[2]
    assert "--proprio-log" in lines[3] and "cannot be written" in lines[3]
    folder = invoke("run", str(path), "-q", "--trace", str(tmp_path))
    assert folder.exit_code == 2 and "is a directory" in folder.stderr
    same = invoke("run", str(path), "-q", "--trace", str(tmp_path / "x"), "--summary", str(tmp_path / "x"))
    assert same.exit_code == 2 and "the same file as --trace" in same.stderr


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_loses_only_what_could_not_be_written(tmp_path):
    path = mission_file(tmp_path)
    trace = tmp_path / "t.jsonl"
    r = invoke("run", str(path), "-q", "--trace", str(trace), "--summary", "/dev/full")
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert "--summary /dev/full: not written: no space left on the device" in r.stderr
    assert f"kept: --trace {trace}" in r.stderr
    assert trace.read_text().count("\n") > 10


def test_outputs_are_written_whole(tmp_path, monkeypatch):
    target = tmp_path / "s.json"
    target.write_text("old")

    def no_space(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", no_space)
    with pytest.raises(OSError):
        write_atomic(target, "new" * 1000)
    assert target.read_text() == "old"  # the old file, never half of the new one
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]  # no temporary left behind


# ----------------------------------------------------------------------- `--write`


def test_write_keeps_the_mode_and_follows_symlinks(tmp_path):
    real = tmp_path / "real.yaml"
    shutil.copy(FAKE_CELL, real)
    real.chmod(0o640)
    link = tmp_path / "link.yaml"
    link.symlink_to(real)
    write_contact_params(link, {"sigma_n": 0.61})
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    assert read_yaml(real)["components"]["contact"]["sigma_n"] == 0.61


def test_write_refuses_read_only_files_and_folders(tmp_path):
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    cell.chmod(0o444)
    with pytest.raises(CalibrationError, match="read-only"):
        write_contact_params(cell, {"sigma_n": 0.61})
    with pytest.raises(CellFileError, match="read-only"):
        write_T_flange_cam(cell, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert cell.read_bytes() == FAKE_CELL.read_bytes() and stat.S_IMODE(cell.stat().st_mode) == 0o444
    folder = tmp_path / "ro"
    folder.mkdir()
    shutil.copy(FAKE_CELL, folder / "cell.yaml")
    folder.chmod(0o555)
    with pytest.raises(CalibrationError, match="not writable"):
        write_contact_params(folder / "cell.yaml", {"sigma_n": 0.61})
    with pytest.raises(FileProblem, match="read-only"):
        write_atomic(cell, "x")


def test_calibrate_write_refuses_a_read_only_cell_before_calibrating(tmp_path):
    cell = tmp_path / "cell.yaml"
    shutil.copy(FAKE_CELL, cell)
    cell.chmod(0o444)
    r = invoke("calibrate", "contact", str(cell), "--write")
    assert r.exit_code == 2 and "--write" in r.stderr and "read-only" in r.stderr and "Traceback" not in r.output
    r = invoke("calibrate", "handeye", "--synthetic", "--cell", str(cell), "--write")
    assert r.exit_code == 2 and "read-only" in r.stderr
