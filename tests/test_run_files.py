"""Run files and summary.json: the JSON schemas in docs/schemas, reloading from anywhere,
a clear error when the robot's files moved, and the progress output."""

import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema")
referencing = pytest.importorskip("referencing")

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "docs" / "schemas"
LITE6 = ROOT / "tests" / "data" / "foreign" / "ufactory_lite6"

SCENARIO = """
name = "{name}"
q0 = [0.0, 0.5, 1.2, 0.0, 0.6, 0.0]

[robot]
source = "arm/lite6.urdf"
package_dirs = ["arm"]
ee_frame = "link_eef"

[task]
kind = "{kind}"
velocity = {velocity}
duration = 0.2
dt = 0.01
feedback_gain = 2.0
{obstacles}
[variants.before.solver]
method = "pinv"

[variants.after.solver]
method = "dls+avoid"
"""

BALL = """
[[obstacles]]
name = "ball"
shape = "sphere"
radius = 0.05
center = [0.255, 0.322, 0.365]
velocity = [0.0, -0.06, 0.0]
"""


def _validator(name: str):
    resources = []
    for p in SCHEMAS.glob("*.schema.json"):
        schema = json.loads(p.read_text())
        resources.append((p.name, referencing.Resource.from_contents(schema)))
    registry = referencing.Registry().with_resources(resources)
    schema = json.loads((SCHEMAS / name).read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema, registry=registry)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two scenarios (with and without an obstacle) run from a folder with a relative URDF."""
    base = tmp_path_factory.mktemp("rec")
    shutil.copytree(LITE6, base / "arm")
    files = []
    for name, kind, vel, obs in (
        ("with_ball", "position", "[0.0, 0.0, 0.0]", BALL),
        ("free_pose", "pose", "[0.0, 0.0, 0.0, 0.0, 0.0, 0.1]", ""),
    ):
        path = base / f"{name}.toml"
        path.write_text(SCENARIO.format(name=name, kind=kind, velocity=vel, obstacles=obs))
        files.append(path.name)  # relative to the working directory, as users type it
    out = base / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "pinavoid.cli", "run", *files, "--out", str(out), "--no-figures"],
        capture_output=True,
        text=True,
        cwd=base,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return base, out, proc


def test_summary_json_matches_its_schema(recorded):
    _, out, _ = recorded
    summary = json.loads((out / "summary.json").read_text())
    _validator("summary.schema.json").validate(summary)
    free = summary["runs"]["free_pose"]["after"]
    assert free["min_clearance_m"] is None  # no obstacle: null, not "inf"
    # the schema is not vacuous: the old "inf" string and a dropped field are refused
    bad = json.loads(json.dumps(summary))
    bad["runs"]["free_pose"]["after"]["min_clearance_m"] = "inf"
    with pytest.raises(jsonschema.ValidationError):
        _validator("summary.schema.json").validate(bad)
    del bad["runs"]["free_pose"]["after"]["steps"]
    with pytest.raises(jsonschema.ValidationError):
        _validator("summary.schema.json").validate(bad)


def test_run_meta_matches_its_schema_with_absolute_paths(recorded):
    from pinavoid import Trajectory

    base, out, _ = recorded
    validator = _validator("run-meta.schema.json")
    for npz in sorted(out.glob("*.npz")):
        meta = Trajectory.load(npz).meta
        validator.validate(meta)
        spec = meta["robot"]
        assert Path(spec["source"]) == (base / "arm" / "lite6.urdf").resolve()
        assert spec["package_dirs"] == [str((base / "arm").resolve())]
    meta = json.loads(json.dumps(meta))
    meta["robot"]["source"] = "arm/lite6.urdf"  # a relative path is what the schema forbids
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(meta)


def test_example_robot_data_robots_are_stored_by_name():
    from pinavoid import load_robot

    assert load_robot("panda").spec["source"] == "panda"


def _play(run: Path, cwd: Path, html: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pinavoid.cli", "play", str(run), "--html", str(html)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def test_play_works_from_another_folder_and_says_when_the_urdf_moved(recorded, tmp_path):
    base, out, _ = recorded
    run = out / "with_ball_after.npz"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    proc = _play(run, elsewhere, tmp_path / "a.html")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a.html").stat().st_size > 0
    moved = base / "arm_moved"
    os.rename(base / "arm", moved)
    try:
        proc = _play(run, elsewhere, tmp_path / "b.html")
    finally:
        os.rename(moved, base / "arm")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "no longer exists" in lines[0] and "lite6.urdf" in lines[0]
    assert str(run) in lines[0]  # names the run file


def test_old_relative_paths_get_a_clear_error(recorded, tmp_path):
    from pinavoid import RunFileError, Trajectory

    _, out, _ = recorded
    traj = Trajectory.load(out / "with_ball_after.npz")
    traj.meta["robot"] = dict(traj.meta["robot"], source="kortex_description/arm.urdf")
    with pytest.raises(RunFileError, match="relative path"):
        traj.robot()


def test_progress_is_plain_lines_in_logs_and_a_bar_on_a_terminal():
    from pinavoid.runner import Progress

    log = io.StringIO()
    p = Progress("sc/after", log, tty=False)
    for f in np.linspace(0.0, 1.0, 21):
        p(f)
    p.close()
    text = log.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    # each line ends with the percentage (what the CLI tests recognise as progress)
    assert [ln.rsplit(" ", 1)[1].rstrip("%") for ln in lines] == [
        "25.0",
        "50.0",
        "75.0",
        "100.0",
    ]
    assert all(len(ln) < 100 for ln in lines)
    term = io.StringIO()
    p = Progress("sc/after", term, tty=True)
    for f in np.linspace(0.0, 1.0, 21):
        p(f)
    p.close()
    text = term.getvalue()
    assert text.count("\r") == 21 and text.endswith("\n") and text.count("\n") == 1
    assert "#" * 30 in text.rsplit("\r", 1)[1]  # the full bar at the end


def test_cli_run_log_has_no_carriage_returns(recorded):
    _, _, proc = recorded  # stderr is a pipe here, as in CI
    assert "\r" not in proc.stderr
    assert "with_ball/after" in proc.stderr and "100.0%" in proc.stderr


def test_step_counts_and_orientation_error(recorded):
    """samples = steps + 1 = what mode_fraction is over; pose runs report |log3(R_ref R^T)|."""
    import pinocchio as pin

    from pinavoid import Trajectory

    _, out, _ = recorded
    summary = json.loads((out / "summary.json").read_text())
    for sc, variants in summary["runs"].items():
        for variant, s in variants.items():
            traj = Trajectory.load(out / f"{sc}_{variant}.npz")
            assert s["samples"] == len(traj.t) == s["steps"] + 1
            modes = traj.series["mode"]
            for i, name in enumerate(("tracking", "avoiding", "safety", "plain")):
                assert s["mode_fraction"][name] * s["samples"] == pytest.approx(
                    np.count_nonzero(modes == i)
                )
            if s["task"]["kind"] != "pose":
                assert s["max_orientation_error_rad"] is None
                continue
            # independent: the rotation angle from the trace, R_ref = exp(w t) R0
            robot = traj.robot()
            w = np.array(s["task"]["velocity"][3:])
            R0 = robot.frame_placement(traj.q[0]).rotation
            angles = []
            for q, t in zip(traj.q, traj.t, strict=True):
                R = robot.frame_placement(q).rotation
                R_ref = pin.exp3(w * t) @ R0
                c = (np.trace(R_ref @ R.T) - 1.0) / 2.0
                angles.append(np.arccos(np.clip(c, -1.0, 1.0)))
            assert s["max_orientation_error_rad"] == pytest.approx(max(angles), abs=1e-7)
            assert s["final_orientation_error_rad"] == pytest.approx(angles[-1], abs=1e-7)
            if variant == "before":  # feed-forward twist + feedback: a small, non-zero error
                assert s["max_orientation_error_rad"] < 1e-3
