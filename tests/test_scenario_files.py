"""`pinavoid run` on every shipped scenario file, and scenario-format errors naming the key path."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pinavoid import ScenarioError
from pinavoid.scenario import load_scenario, shipped_scenarios

SHIPPED = shipped_scenarios()


@pytest.fixture(scope="module")
def run_all(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pinavoid.cli",
            "run",
            # every other one by its shipped name (as `pinavoid scenarios` lists it)
            *(name if i % 2 else str(path) for i, (name, path) in enumerate(SHIPPED.items())),
            "--out",
            str(out),
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc, out


@pytest.mark.parametrize(
    ("command", "listed"), [("run", "paper_singularity"), ("sweep", "arms_moving_spheres")]
)
def test_an_unknown_bare_name_lists_the_shipped_ones(tmp_path, capsys, command, listed):
    from pinavoid.cli import main

    assert main([command, "paper_singularty", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "paper_singularty: no such file, nor a shipped" in err and listed in err, err
    if command == "run":
        assert "(did you mean 'paper_singularity'?)" in err, err
    assert not (tmp_path / "out").exists()


def test_a_missing_toml_file_is_read_as_a_file_not_a_name(tmp_path, capsys, monkeypatch):
    from pinavoid.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper_singularity.toml", "--out", "out"]) == 2  # not the shipped one
    assert "cannot be read" in capsys.readouterr().err


def test_run_exits_zero_and_prints_the_table(run_all):
    proc, _ = run_all
    assert proc.returncode == 0, proc.stderr
    assert "min clear" in proc.stdout


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_every_shipped_file_writes_its_runs(run_all, name):
    _, out = run_all
    summary = json.loads((out / "summary.json").read_text())
    sc = load_scenario(SHIPPED[name])
    assert set(summary["runs"][name]) == set(sc.variants)
    for variant in sc.variants:
        assert (out / f"{name}_{variant}.npz").is_file()


@pytest.mark.parametrize("name", [n for n in sorted(SHIPPED) if not n.startswith("paper_")])
def test_spatial_files_before_collides(run_all, name):
    _, out = run_all
    runs = json.loads((out / "summary.json").read_text())["runs"][name]
    assert runs["before"]["collided"]


BASE = """
name = "t"
[robot]
source = "panda"
[task]
kind = "position"
duration = 0.1
dt = 0.01
[[obstacles]]
shape = "sphere"
radius = 0.05
center = [0.5, 0.0, 0.5]
[solver]
d1 = 0.08
d2 = 0.04
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_base_document_is_valid(tmp_path):
    sc = load_scenario(_write(tmp_path, BASE))
    assert sc.obstacles[0].radius == 0.05 and sc.solver.d1 == 0.08


@pytest.mark.parametrize(
    "old,new,key",
    [
        ("radius = 0.05", 'radius = "big"', "obstacles[0].radius"),
        ("radius = 0.05", "radius = 0.05\ncolour = 1", "obstacles[0].colour"),
        ("d1 = 0.08", "d1 = 0.08\nturbo = true", "solver.turbo"),
        ("d1 = 0.08", 'd1 = "far"', "solver.d1"),
        ("d2 = 0.04", "d2 = 0.2", "solver.d2"),
        ("dt = 0.01", "dt = 0.01\nspeed = 3", "task.speed"),
        ("duration = 0.1", 'duration = "long"', "task.duration"),
        ('source = "panda"', 'source = "panda"\nee = "x"', "robot.ee"),
        ('source = "panda"', "source = 7", "robot.source"),
        ('name = "t"', 'name = "t"\nrobots = 1', "robots"),
        ("center = [0.5, 0.0, 0.5]", 'center = [0.5, "a", 0.5]', "obstacles[0].center"),
        ('shape = "sphere"', 'shape = "cube"', "obstacles[0].shape"),
    ],
)
def test_format_errors_name_the_key_path(tmp_path, old, new, key):
    assert old in BASE
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, BASE.replace(old, new, 1)))
    assert err.value.key == key
    assert key in str(err.value)


def test_variant_errors_name_the_key_path(tmp_path):
    text = BASE + '\n[variants.before.solver]\nmethod = "pinv"\nd9 = 1\n'
    with pytest.raises(ScenarioError) as err:
        load_scenario(_write(tmp_path, text))
    assert err.value.key == "variants.before.solver.d9"


def test_cli_reports_the_key_path_and_fails(tmp_path):
    path = _write(tmp_path, BASE.replace("radius = 0.05", 'radius = "big"'))
    proc = subprocess.run(
        [sys.executable, "-m", "pinavoid.cli", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "obstacles[0].radius" in proc.stderr + proc.stdout


def test_the_documented_complete_example_parses_and_runs(tmp_path):
    # the scenario-format reference (moved out of the README into docs/scenarios.md)
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenarios.md").read_text()
    text = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    # the example documents every solver option
    from dataclasses import fields

    from pinavoid.solver import SolverOptions

    solver_section = text.split("[solver]", 1)[1].split("[variants", 1)[0]
    for f in fields(SolverOptions):
        assert f"\n{f.name} = " in solver_section, f.name
    (tmp_path / "meshes").mkdir()
    sub = tmp_path / "sc"
    sub.mkdir()
    path = sub / "example.toml"
    path.write_text(text)
    sc = load_scenario(path)
    assert [type(o).__name__ for o in sc.obstacles] == ["Sphere", "Capsule", "Box"]
    assert set(sc.variants) == {"before", "after"}
    from pinavoid.runner import run_scenarios

    summary = run_scenarios([sc], tmp_path / "out", figures=False)
    assert set(summary["runs"]["my_scenario"]) == {"before", "after"}


def test_scenarios_lists_every_shipped_file_with_the_descriptions_in_one_column(capsys):
    from pinavoid.cli import main

    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 * len(SHIPPED)
    starts = set()
    for (name, path), head, where in zip(SHIPPED.items(), lines[::2], lines[1::2], strict=True):
        assert head.startswith(name + " ") and where.strip() == str(path)
        description = load_scenario(path).description
        starts.add(head.index(description))
        assert len(where) - len(where.lstrip()) == head.index(description)
    assert len(starts) == 1  # one column, also after the longest name
