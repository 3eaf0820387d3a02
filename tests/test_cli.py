"""The command line (`jaxretrieve sample | plan | demo`): outputs; one-line errors, exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxretrieve
from jaxretrieve import SceneBatch, read_scenes, sample_scenes, scene_to_json
from jaxretrieve.cli import main

PYTHON = "/work/venv/bin/python" if Path("/work/venv/bin/python").exists() else sys.executable
REPO = Path(__file__).resolve().parents[1]
FIELDS = ("shelf_size", "robot_xy", "camera_xyz", "xy", "radius", "height", "valid", "target")


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, *needles: str) -> None:
    assert rc == 2, f"exit status {rc}, stderr {err!r}"
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and err.endswith("\n"), f"expected one stderr line, got {err!r}"
    assert lines[0].startswith("jaxretrieve: error: "), lines[0]
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


def assert_batches_bitwise_equal(a: SceneBatch, b: SceneBatch) -> None:
    na, nb = a.to_numpy(), b.to_numpy()
    for name in FIELDS:
        assert na[name].dtype == nb[name].dtype and na[name].shape == nb[name].shape, name
        assert na[name].tobytes() == nb[name].tobytes(), f"{name}: values differ"


@pytest.fixture
def scene_file(tmp_path, capsys) -> Path:
    """10 scenes of N = 12 written by `sample` (the sampler compile shared with the other files)."""
    path = tmp_path / "scenes.jsonl"
    rc, _, err = run_main(
        capsys, "sample", "--n-objects", 12, "--count", 10, "--seed", 3, "--out", path
    )
    assert rc == 0, err
    return path


def _write_jsonl(path: Path, objs) -> Path:
    path.write_text("".join((o if isinstance(o, str) else json.dumps(o)) + "\n" for o in objs))
    return path


# ----------------------------------------------------------------------------------------------
# sample
# ----------------------------------------------------------------------------------------------


def test_sample_writes_one_line_per_scene(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    rc, out, err = run_main(
        capsys, "sample", "--n-objects", 12, "--count", 10, "--seed", 3, "--out", path
    )
    assert rc == 0, err
    assert out == ""
    assert len(err.splitlines()) == 1 and "wrote 10 scenes" in err
    lines = path.read_text().splitlines()
    assert len(lines) == 10
    for i, line in enumerate(lines):
        obj = json.loads(line)
        assert obj["format"] == "jaxretrieve.scene/1"
        assert len(obj["objects"]) == 12
        assert obj["meta"] == {"seed": 3, "index": i}
    # The file holds exactly the library's scenes for that seed.
    assert_batches_bitwise_equal(
        SceneBatch.from_scenes(read_scenes(path)), sample_scenes(3, 10, 12)
    )


def test_sample_is_byte_reproducible(tmp_path, capsys):
    a, b, c = tmp_path / "a.jsonl", tmp_path / "b.jsonl", tmp_path / "c.jsonl"
    for path, seed in ((a, 11), (b, 11), (c, 12)):
        rc, _, err = run_main(
            capsys, "sample", "--n-objects", 12, "--count", 10, "--seed", seed, "--out", path
        )
        assert rc == 0, err
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_sample_start_index(tmp_path, capsys):
    path = tmp_path / "s.jsonl"
    rc, _, err = run_main(
        capsys,
        "sample",
        "--n-objects",
        12,
        "--count",
        10,
        "--seed",
        3,
        "--start-index",
        30,
        "--out",
        path,
    )
    assert rc == 0, err
    lines = path.read_text().splitlines()
    assert [json.loads(x)["meta"]["index"] for x in lines] == list(range(30, 40))
    assert_batches_bitwise_equal(
        SceneBatch.from_scenes(read_scenes(path)), sample_scenes(3, 10, 12, start_index=30)
    )


@pytest.mark.parametrize(
    "args, needles",
    [
        (["--count", "0"], ["--count", "'0'"]),
        (["--count", "-4"], ["--count"]),
        (["--count", "ten"], ["--count", "ten"]),
        (["--seed", "-1"], ["--seed", "-1"]),
        (["--seed", "1.5"], ["--seed"]),
        (["--seed", str(2**32)], ["--seed"]),
        (["--n-objects", "0"], ["--n-objects"]),
        (["--start-index", "-1"], ["start_index"]),
        (["--bogus", "1"], ["--bogus"]),
        (["--out", "{tmp}/missing/s.jsonl"], ["--out", "missing", "does not exist"]),
        (["--out", "{tmp}/s.txt"], ["--out", "s.txt"]),
        (["--out", "{tmp}/s.json", "--count", "2"], ["--out", ".jsonl"]),
    ],
)
def test_sample_bad_arguments(tmp_path, capsys, args, needles):
    argv = ["sample", "--n-objects", "12", "--count", "10", "--out", str(tmp_path / "s.jsonl")]
    argv += [a.replace("{tmp}", str(tmp_path)) for a in args]
    rc, out, err = run_main(capsys, *argv)
    assert_one_line_error(rc, err, *needles)
    assert out == ""
    assert list(tmp_path.iterdir()) == [], "nothing may be written on a usage error"


@pytest.mark.parametrize("argv", [[], ["frobnicate"], ["sample"], ["plan"]])
def test_bad_command_lines(capsys, argv):
    rc, _, err = run_main(capsys, *argv)
    assert_one_line_error(rc, err)


# ----------------------------------------------------------------------------------------------
# plan: errors (need no planner)
# ----------------------------------------------------------------------------------------------


def _valid_obj() -> dict:
    s = jaxretrieve.Scene.create([[0.25, 0.125], [0.5, 0.25]], [0.03, 0.025], [0.06, 0.07], 1)
    return scene_to_json(s)


def test_plan_missing_file(tmp_path, capsys):
    path = tmp_path / "nope.jsonl"
    rc, out, err = run_main(capsys, "plan", path)
    assert_one_line_error(rc, err, "nope.jsonl")
    assert out == ""


def test_plan_invalid_json(tmp_path, capsys):
    path = _write_jsonl(tmp_path / "bad.jsonl", [_valid_obj(), _valid_obj(), "{not json"])
    rc, out, err = run_main(capsys, "plan", path)
    assert_one_line_error(rc, err, f"{path}:3", "invalid JSON")
    assert out == ""


def test_plan_invalid_scene(tmp_path, capsys):
    bad = _valid_obj()
    bad["objects"][1]["xy"] = [0.26, 0.125]
    path = _write_jsonl(tmp_path / "bad.jsonl", [_valid_obj(), bad])
    rc, out, err = run_main(capsys, "plan", path)
    assert_one_line_error(rc, err, f"{path}:2", "objects 0 and 1 overlap")
    assert out == ""


def test_plan_empty_file(tmp_path, capsys):
    path = tmp_path / "empty.jsonl"
    path.write_text("")
    rc, _, err = run_main(capsys, "plan", path)
    assert_one_line_error(rc, err, "empty.jsonl")


@pytest.mark.parametrize(
    "args",
    [
        ["--case", "IV"],
        ["--motion", "rrt"],
        ["--edge-rule", "cone"],
        ["--robot-size", "-0.01"],
        ["--robot-size", "nan"],
        ["--safety-margin", "inf"],
        ["--safety-margin", "x"],
    ],
)
def test_plan_bad_options(tmp_path, capsys, args):
    path = _write_jsonl(tmp_path / "ok.jsonl", [_valid_obj()])
    rc, out, err = run_main(capsys, "plan", path, *args)
    assert_one_line_error(rc, err, args[0])
    assert out == ""


# ----------------------------------------------------------------------------------------------
# The installed entry point, as a user runs it
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, needle",
    [
        pytest.param(
            ["sample", "--count", "0", "--out", "{tmp}/s.jsonl"], "--count", marks=pytest.mark.slow
        ),
        # Goes past argument parsing: imports the package (and jax) before failing.
        (["sample", "--count", "2", "--out", "{tmp}/missing/s.jsonl"], "does not exist"),
        pytest.param(["plan", "{tmp}/nope.jsonl"], "nope.jsonl", marks=pytest.mark.slow),
    ],
)
def test_subprocess_errors_are_one_line(tmp_path, argv, needle):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    proc = subprocess.run(
        [PYTHON, "-m", "jaxretrieve.cli", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("jaxretrieve: error: ") and needle in lines[0], lines[0]
    assert proc.stdout == ""


# ----------------------------------------------------------------------------------------------
# plan: success (needs jaxretrieve.relocpath)
# ----------------------------------------------------------------------------------------------


def _check_plan_row(row: dict, i: int, target: int, n: int = 12) -> None:
    assert row["format"] == "jaxretrieve.plan/1"
    assert row["scene"] == i
    assert row["n_objects"] == n and row["robot_node"] == n
    assert row["case"] == "I" and row["motion"] == "none"
    edges = row["edges"]
    for e in edges:
        assert isinstance(e, list) and len(e) == 2
        a, b = e
        assert type(a) is int and type(b) is int and 0 <= a < b <= n, e
    assert len({tuple(e) for e in edges}) == len(edges), "duplicate edges"
    assert edges == sorted(edges)
    es = {tuple(e) for e in edges}
    assert row["accessible"] == sorted(j for j in range(n) if (j, n) in es)
    rel = row["relocations"]
    assert row["n_relocated"] == len(rel)
    assert row["success"] == (len(rel) > 0)
    if row["success"]:
        assert rel[-1] == target
        assert rel[0] in row["accessible"]
        assert len(set(rel)) == len(rel) and all(0 <= k < n for k in rel)
        for u, v in zip(rel, rel[1:], strict=False):
            assert (min(u, v), max(u, v)) in es, f"relocation step {u}->{v} is not an edge"


@pytest.mark.parametrize("rule", ["vfh", "swept"])
def test_plan_json_lines(scene_file, capsys, rule):
    rc, out, err = run_main(capsys, "plan", scene_file, "--json", "--edge-rule", rule)
    assert rc == 0, err
    rows = [json.loads(line) for line in out.splitlines()]
    assert len(rows) == 10
    scenes = read_scenes(scene_file)
    for i, (row, s) in enumerate(zip(rows, scenes, strict=True)):
        assert row["edge_rule"] == rule
        _check_plan_row(row, i, s.target)
    # Edges agree with the library's T-graph.
    adj = np.asarray(jaxretrieve.tgraph(SceneBatch.from_scenes(scenes), rule))
    for i, row in enumerate(rows):
        want = [[int(a), int(b)] for a, b in zip(*np.nonzero(np.triu(adj[i], 1)), strict=True)]
        assert row["edges"] == want, f"scene {i}: edges differ from tgraph"
    if rule == "vfh":
        assert any(r["success"] for r in rows)


def test_plan_text_output(scene_file, capsys):
    rc, out, err = run_main(capsys, "plan", scene_file)
    assert rc == 0, err
    lines = out.splitlines()
    assert len(lines) == 10
    for i, line in enumerate(lines):
        assert line.startswith(f"scene {i}: N=12 accessible=")
        assert "relocate: " in line


def test_plan_single_json_scene(tmp_path, capsys):
    path = tmp_path / "one.json"
    path.write_text(json.dumps(_valid_obj()))
    rc, out, err = run_main(capsys, "plan", path, "--json")
    assert rc == 0, err
    (line,) = out.splitlines()
    row = json.loads(line)
    _check_plan_row(row, 0, target=1, n=2)
    # Two well separated objects, both in front of the robot: the target is reachable directly.
    assert row["success"] and row["relocations"][-1] == 1


def test_demo_runs(capsys):
    rc, out, err = run_main(capsys, "demo", "--count", 10, "--n-objects", 12)
    assert rc == 0, err
    lines = out.splitlines()
    assert any(line.split()[:2] == ["12", "vfh"] for line in lines)
    assert any(line.split()[:2] == ["12", "swept"] for line in lines)


@pytest.mark.parametrize("case", ["I", "II", "III"])
@pytest.mark.parametrize("planner", ["proposed", "distance", "vfh"])
def test_plan_cases_and_planners(scene_file, capsys, case, planner):
    rc, out, err = run_main(
        capsys, "plan", scene_file, "--json", "--case", case, "--planner", planner
    )
    if planner != "proposed" and case == "III":
        assert_one_line_error(rc, err, "Case III")
        return
    assert rc == 0, err
    scenes = read_scenes(scene_file)
    for row, s in zip([json.loads(x) for x in out.splitlines()], scenes, strict=True):
        assert (row["planner"], row["case"], row["replan"]) == (planner, case, "always")
        ex = row["executed"]
        assert row["n_executed"] == len(ex) and len(set(ex)) == len(ex)
        assert row["executed_success"] == (bool(ex) and ex[-1] == s.target)
        removed = [e["objects"][0] for e in row["events"] if e["kind"] == "removed"]
        assert removed == ex
        kinds = {e["kind"] for e in row["events"]}
        assert kinds <= {"removed", "failed", "revealed", "replanned", "searched"}


def test_plan_on_change_follows_the_initial_path(scene_file, capsys):
    rc, out, err = run_main(capsys, "plan", scene_file, "--json", "--replan", "on_change")
    assert rc == 0, err
    for row in (json.loads(x) for x in out.splitlines()):
        if row["executed_success"]:
            assert row["executed"] == row["relocations"]


def test_experiment_task_level(tmp_path, capsys):
    path = tmp_path / "exp.json"
    rc, out, err = run_main(
        capsys,
        "experiment",
        "--task-level",
        "--n-objects",
        12,
        "--instances",
        40,
        "--cases",
        "I",
        "II",
        "--json",
        path,
    )
    assert rc == 0, err
    data = json.loads(path.read_text())
    assert data["format"] == "jaxretrieve.experiment/1"
    rows = data["rows"]
    # 2 cases x (proposed always + on_change, distance, vfh)
    assert len(rows) == 8
    for r in rows:
        assert r["instances"] == 40 and 0 <= r["success_rate"] <= 1
        assert r["mean_relocated"] is None or r["mean_relocated"] >= 1
        assert r["paper_mean_relocated"] is not None
    assert "case" in out and "paper" in out


def test_experiment_needs_task_level(capsys):
    rc, out, err = run_main(capsys, "experiment", "--instances", 4)
    assert_one_line_error(rc, err, "task-level")
