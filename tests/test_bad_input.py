"""Bad input everywhere it enters: a typed error, a one-line message, no partial output.

CLI cases run ``python -m pinavoid.cli`` in a subprocess and check exit status 2, one
line on stderr naming the offending thing, no traceback, and that nothing (no partial or
temporary file) was left in the output folder. API cases check the error type and
message.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import pinavoid
from pinavoid.errors import (
    ConfigurationError,
    FrameNotFound,
    InvalidInput,
    OutputError,
    PinavoidError,
    RobotNotFound,
    RunFileError,
    ScenarioError,
    URDFError,
)
from pinavoid.obstacles import Box, Capsule, Sphere
from pinavoid.scenario import load_scenario, parse_scenario, shipped_scenarios
from pinavoid.simulate import Task
from pinavoid.solver import AvoidanceSolver, SolverOptions
from pinavoid.trajectory import Trajectory

# ----------------------------------------------------------------------------- helpers

_JOINT = (
    '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
    '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="2"/></joint>'
)


def _urdf(body: str, name: str = "bot") -> str:
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n{body}\n</robot>\n'


def _mesh_urdf(filename: str) -> str:
    return _urdf(
        '<link name="base"/>\n'
        f'<link name="l1"><collision><geometry><mesh filename="{filename}"/></geometry>'
        "</collision></link>\n" + _JOINT
    )


def cli(*args: str, cwd: Path, debug: bool = False) -> subprocess.CompletedProcess:
    """Run the CLI in a subprocess."""
    cmd = [sys.executable, "-m", "pinavoid.cli"]
    if debug:
        cmd.append("--debug")
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(
        cmd + list(args), cwd=cwd, capture_output=True, text=True, timeout=120, env=env
    )


def assert_cli_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    """Exit status 2, one ``pinavoid: error:`` line naming every needle, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("pinavoid: error:")]
    assert len(errors) == 1, proc.stderr
    line = errors[0]
    # nothing else: no parser chatter from C++ (the reproduce banner, warnings and the
    # progress bars of runs that failed after simulating are allowed)
    others = [
        ln
        for ln in proc.stderr.splitlines()
        if ln.strip()
        and ln != line
        and not ln.startswith(("pinavoid 0", "pinavoid: warning:"))
        and not (ln.startswith("  ") and ln.rstrip().endswith("%"))
    ]
    assert not others, proc.stderr
    for n in needles:
        assert n in line, (n, line)
    return line


def assert_no_partial(root: Path, out: Path | None = None) -> None:
    """No temporary file anywhere under ``root``; ``out`` (if given) missing or empty."""
    leftovers = [p for p in root.rglob("*") if p.name.endswith(".tmp") or ".tmp" in p.name]
    assert not leftovers, leftovers
    if out is not None and out.exists():
        assert out.is_dir() and not any(out.iterdir()), list(out.iterdir())


BASE_SCENARIO = """\
name = "bad"
q0_deg = [60.0, -60.0, -120.0]

[robot]
source = "planar_3r"

[task]
kind = "planar"
velocity = [0.0, -0.03]
duration = 0.05
dt = 0.001

[[obstacles]]
shape = "sphere"
radius = 0.04
center = [0.085, 0.05]

[solver]
method = "dls+avoid"
"""


def _scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _run_bad(tmp_path: Path, text: str, *needles: str) -> None:
    sc = _scenario(tmp_path, text)
    out = tmp_path / "out"
    proc = cli("run", str(sc), "--out", str(out), "--no-figures", cwd=tmp_path)
    assert_cli_error(proc, *needles)
    assert_no_partial(tmp_path, out)


# ----------------------------------------------------------------------------- URDFs (CLI)


def test_cli_missing_urdf(tmp_path):
    proc = cli("info", str(tmp_path / "nope.urdf"), cwd=tmp_path)
    assert_cli_error(proc, "nope.urdf", "no such file")


def test_cli_unreadable_urdf(tmp_path):
    p = tmp_path / "locked.urdf"
    p.write_text(_urdf('<link name="base"/><link name="l1"/>' + _JOINT))
    p.chmod(0)
    try:
        try:
            p.read_bytes()
        except PermissionError:
            pass
        else:
            pytest.skip("running with privileges that read a chmod 000 file (root)")
        proc = cli("info", str(p), cwd=tmp_path)
        assert_cli_error(proc, "locked.urdf", "cannot be read")
    finally:
        p.chmod(0o644)


def test_cli_malformed_urdf_names_parser_line(tmp_path):
    p = tmp_path / "broken.urdf"
    p.write_text('<?xml version="1.0"?>\n<robot name="x">\n<link name="a">\n</robot>\n')
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "broken.urdf", "malformed XML", "line 4")


def test_cli_malformed_urdf_debug_shows_traceback(tmp_path):
    p = tmp_path / "broken.urdf"
    p.write_text("<robot")
    proc = cli("info", str(p), cwd=tmp_path, debug=True)
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr


def test_cli_urdf_root_not_robot(tmp_path):
    p = tmp_path / "foreign.urdf"
    p.write_text("<sdf><model/></sdf>")
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "foreign.urdf", "<sdf>", "<robot>")


def test_cli_urdf_without_movable_joints(tmp_path):
    p = tmp_path / "rigid.urdf"
    p.write_text(
        _urdf(
            '<link name="base"/><link name="l1"/>'
            '<joint name="j" type="fixed"><parent link="base"/><child link="l1"/></joint>'
        )
    )
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "rigid.urdf", "no movable joint")


@pytest.mark.parametrize(
    "filename", ["package://no_such_pkg/meshes/l1.stl", "meshes/missing.stl"], ids=["pkg", "rel"]
)
def test_cli_missing_mesh(tmp_path, filename):
    p = tmp_path / "meshy.urdf"
    p.write_text(_mesh_urdf(filename))
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "meshy.urdf", "could not be loaded", filename)


def test_cli_urdf_parser_message_is_one_line(tmp_path):
    """Regression: urdfdom printed its own 'Error:' lines on stderr next to ours."""
    p = tmp_path / "orphan.urdf"
    p.write_text(_urdf('<link name="l1"/>' + _JOINT.replace('link="base"', 'link="ghost"')))
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "orphan.urdf", "parent link [ghost]")


def test_cli_urdf_bad_number(tmp_path):
    p = tmp_path / "num.urdf"
    p.write_text(
        _urdf('<link name="base"/><link name="l1"/>' + _JOINT.replace('lower="-3"', 'lower="abc"'))
    )
    proc = cli("info", str(p), cwd=tmp_path)
    assert_cli_error(proc, "num.urdf", "(abc)")


def test_cli_unknown_robot_lists_known(tmp_path):
    proc = cli("info", "no_such_robot", cwd=tmp_path)
    assert_cli_error(proc, "'no_such_robot'", "known names", "'planar_3r'", "'panda'")


def test_cli_unknown_ee_frame_lists_frames(tmp_path):
    proc = cli("info", "planar_3r", "--ee-frame", "tool9", cwd=tmp_path)
    assert_cli_error(proc, "'tool9'", "'ee'", "'link3'")


# ----------------------------------------------------------------------------- scenarios (CLI)


def test_cli_scenario_missing_file(tmp_path):
    out = tmp_path / "out"
    proc = cli("run", str(tmp_path / "none.toml"), "--out", str(out), cwd=tmp_path)
    assert_cli_error(proc, "none.toml", "cannot be read")
    assert_no_partial(tmp_path, out)


def test_cli_scenario_invalid_toml(tmp_path):
    text = BASE_SCENARIO.replace("[task]", "[task]\nbroken = [1, 2\n", 1)
    _run_bad(tmp_path, text, "s.toml", "not valid TOML", "at line 10")


def test_cli_scenario_not_utf8(tmp_path):
    sc = tmp_path / "s.toml"
    sc.write_bytes(b'name = "\xff\xfe"\n')
    out = tmp_path / "out"
    proc = cli("run", str(sc), "--out", str(out), cwd=tmp_path)
    assert_cli_error(proc, "s.toml", "UTF-8")
    assert_no_partial(tmp_path, out)


def test_cli_scenario_unknown_top_key(tmp_path):
    _run_bad(tmp_path, "speed = 3\n" + BASE_SCENARIO, "at speed", "unknown key", "valid keys")


def test_cli_scenario_unknown_nested_key(tmp_path):
    text = BASE_SCENARIO.replace('shape = "sphere"', 'shape = "sphere"\ncolour = "red"')
    _run_bad(tmp_path, text, "obstacles[0].colour", "unknown key")


def test_cli_scenario_unknown_solver_option(tmp_path):
    _run_bad(tmp_path, BASE_SCENARIO + "d3 = 0.1\n", "solver.d3", "unknown key")


def test_cli_scenario_wrong_type_with_key_path(tmp_path):
    text = BASE_SCENARIO.replace("radius = 0.04", 'radius = "big"')
    _run_bad(tmp_path, text, "obstacles[0].radius", "expected a number", "str")


def test_cli_scenario_wrong_type_vector(tmp_path):
    text = BASE_SCENARIO.replace("velocity = [0.0, -0.03]", 'velocity = ["up", 0]')
    _run_bad(tmp_path, text, "task.velocity", "list of numbers")


def test_cli_scenario_missing_required_key(tmp_path):
    text = BASE_SCENARIO.replace("duration = 0.05\n", "")
    _run_bad(tmp_path, text, "task.duration", "required")


def test_cli_scenario_nan_in_q0(tmp_path):
    text = BASE_SCENARIO.replace("q0_deg = [60.0, -60.0, -120.0]", "q0 = [1.0, nan, 0.0]")
    _run_bad(tmp_path, text, "at q0", "finite")


def test_cli_scenario_wrong_q0_size(tmp_path):
    text = BASE_SCENARIO.replace("q0_deg = [60.0, -60.0, -120.0]", "q0 = [1.0, 0.5]")
    _run_bad(tmp_path, text, "q0", "expected 3 values", "got 2")


def test_cli_scenario_inf_obstacle_centre(tmp_path):
    text = BASE_SCENARIO.replace("center = [0.085, 0.05]", "center = [inf, 0.05]")
    _run_bad(tmp_path, text, "obstacles[0].center", "finite")


def test_cli_scenario_nan_obstacle_velocity(tmp_path):
    text = BASE_SCENARIO.replace(
        "center = [0.085, 0.05]", "center = [0.1, 0.05]\nvelocity = [nan, 0]"
    )
    _run_bad(tmp_path, text, "obstacles[0].velocity", "finite")


def test_cli_scenario_nan_task_velocity(tmp_path):
    text = BASE_SCENARIO.replace("velocity = [0.0, -0.03]", "velocity = [0.0, -inf]")
    _run_bad(tmp_path, text, "task.velocity", "finite")


def test_cli_scenario_nan_solver_option(tmp_path):
    _run_bad(tmp_path, BASE_SCENARIO + "c0 = nan\n", "solver.c0", "finite")


def test_cli_scenario_huge_integer(tmp_path):
    """Regression: a TOML integer too large for a float raised OverflowError."""
    text = BASE_SCENARIO.replace("duration = 0.05", "duration = 1" + "0" * 400)
    _run_bad(tmp_path, text, "task.duration", "finite number")


def test_api_scenario_huge_integer_in_vector():
    doc = {
        "robot": {"source": "planar_3r"},
        "task": {"kind": "planar", "duration": 1.0},
        "q0": [0, 10**400, 0],
    }
    with pytest.raises(ScenarioError, match="q0"):
        parse_scenario(doc)


def test_cli_scenario_negative_radius(tmp_path):
    text = BASE_SCENARIO.replace("radius = 0.04", "radius = -0.04")
    _run_bad(tmp_path, text, "obstacles[0].radius", "> 0")


def test_cli_scenario_zero_dt(tmp_path):
    text = BASE_SCENARIO.replace("dt = 0.001", "dt = 0.0")
    _run_bad(tmp_path, text, "task.dt", "> 0")


def test_cli_scenario_negative_duration(tmp_path):
    text = BASE_SCENARIO.replace("duration = 0.05", "duration = -1.0")
    _run_bad(tmp_path, text, "task.duration", "> 0")


def test_cli_scenario_d2_not_below_d1(tmp_path):
    _run_bad(tmp_path, BASE_SCENARIO + "d1 = 0.02\nd2 = 0.02\n", "solver.d2", "must be < d1")


def test_cli_scenario_sigma0_not_positive(tmp_path):
    _run_bad(tmp_path, BASE_SCENARIO + "sigma0 = 0.0\n", "solver.sigma0", "> 0")


def test_cli_scenario_bad_variant_option(tmp_path):
    text = BASE_SCENARIO + '\n[variants.fast.solver]\nmethod = "warp"\n'
    _run_bad(tmp_path, text, "variants.fast.solver.method", "warp", "dls+avoid")


def test_cli_scenario_unknown_shape(tmp_path):
    text = BASE_SCENARIO.replace('shape = "sphere"', 'shape = "torus"')
    _run_bad(tmp_path, text, "obstacles[0].shape", "torus", "sphere")


def test_cli_scenario_unknown_robot(tmp_path):
    text = BASE_SCENARIO.replace('source = "planar_3r"', 'source = "planar_9r"')
    _run_bad(tmp_path, text, "'planar_9r'", "known names", "'planar_3r'")


def test_cli_scenario_robot_path_missing(tmp_path):
    text = BASE_SCENARIO.replace('source = "planar_3r"', 'source = "robots/arm.urdf"')
    _run_bad(tmp_path, text, "arm.urdf", "no such file")


# ----------------------------------------------------------------------------- output (CLI)


def test_cli_run_out_dir_not_writable(tmp_path):
    blocker = tmp_path / "somefile"
    blocker.write_text("not a folder")
    sc = shipped_scenarios()["paper_singularity"]
    proc = cli("run", str(sc), "--out", str(blocker / "sub"), "--no-figures", cwd=tmp_path)
    assert_cli_error(proc, "somefile/sub")
    assert blocker.read_text() == "not a folder"
    assert_no_partial(tmp_path)


def test_cli_reproduce_out_dir_not_writable(tmp_path):
    blocker = tmp_path / "somefile"
    blocker.write_text("x")
    proc = cli("reproduce", "--out", str(blocker / "sub"), "--no-figures", cwd=tmp_path)
    assert_cli_error(proc, "cannot write", "somefile/sub")
    assert_no_partial(tmp_path)


# ----------------------------------------------------------------------------- run files


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    """A complete run file of a short planar scenario."""
    d = tmp_path_factory.mktemp("good")
    sc = parse_scenario(
        {
            "robot": {"source": "planar_3r"},
            "q0_deg": [60.0, -60.0, -120.0],
            "task": {"kind": "planar", "velocity": [0.0, -0.03], "duration": 0.02, "dt": 0.001},
        }
    )
    robot = sc.load_robot()
    from pinavoid.simulate import simulate

    traj = simulate(robot, sc.task, sc.initial_q(robot), [], sc.solver)
    return traj.save(d / "good.npz")


def _truncated(good: Path, dst: Path) -> Path:
    data = good.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    return dst


def _foreign(dst: Path) -> Path:
    np.savez(dst, a=np.arange(3))
    return dst


def _wrong_format(good: Path, dst: Path) -> Path:
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array('{"format": "other/9"}')
    np.savez(dst, **arrays)
    return dst


def _missing_series(good: Path, dst: Path) -> Path:
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files if k != "q"}
    np.savez(dst, **arrays)
    return dst


def _text(dst: Path) -> Path:
    dst.write_text("t,q\n0,1\n")
    return dst


def _bad_meta_json(good: Path, dst: Path) -> Path:
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["meta"] = np.array("{not json")
    np.savez(dst, **arrays)
    return dst


def _ragged(good: Path, dst: Path) -> Path:
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["q"] = arrays["q"][:-1]
    np.savez(dst, **arrays)
    return dst


BAD_RUNS = {
    "truncated": (lambda g, d: _truncated(g, d), "not a readable"),
    "foreign": (lambda g, d: _foreign(d), "no 'meta'"),
    "wrong_format": (_wrong_format, "other/9"),
    "missing_series": (_missing_series, "missing series ['q']"),
    "text": (lambda g, d: _text(d), "not a readable"),
    "bad_meta_json": (_bad_meta_json, "meta is not JSON"),
    "ragged": (_ragged, "['q']"),
}


@pytest.mark.parametrize("kind", sorted(BAD_RUNS))
def test_api_bad_run_file(good_run, tmp_path, kind):
    make, needle = BAD_RUNS[kind]
    p = make(good_run, tmp_path / f"{kind}.npz")
    with pytest.raises(RunFileError) as ei:
        Trajectory.load(p)
    assert f"{kind}.npz" in str(ei.value)
    assert needle in str(ei.value)


def test_api_run_file_missing(tmp_path):
    with pytest.raises(RunFileError, match="no such file"):
        Trajectory.load(tmp_path / "gone.npz")


def test_good_run_file_loads(good_run):
    assert len(Trajectory.load(good_run)) > 0


@pytest.mark.parametrize("kind", ["truncated", "foreign", "text"])
def test_cli_play_bad_run_file(good_run, tmp_path, kind):
    make, needle = BAD_RUNS[kind]
    p = make(good_run, tmp_path / f"{kind}.npz")
    html = tmp_path / "out.html"
    proc = cli("play", "--html", str(html), str(p), cwd=tmp_path)
    assert_cli_error(proc, f"{kind}.npz", needle)
    assert not html.exists()
    assert_no_partial(tmp_path)


def test_truncated_zip_is_really_truncated(good_run, tmp_path):
    """Guard for the fixture: half of an npz is not a valid zip."""
    p = _truncated(good_run, tmp_path / "t.npz")
    assert not zipfile.is_zipfile(p) or p.stat().st_size < good_run.stat().st_size


# ----------------------------------------------------------------------------- API


def test_api_load_robot_missing(tmp_path):
    with pytest.raises(URDFError, match="no such file"):
        pinavoid.load_robot(tmp_path / "x.urdf")


def test_api_load_robot_malformed_has_line(tmp_path):
    p = tmp_path / "m.urdf"
    p.write_text('<robot name="r">\n<link name="a"/>\n<joint name="j"\n</robot>\n')
    with pytest.raises(URDFError, match=r"line \d+") as ei:
        pinavoid.load_robot(p)
    assert ei.value.path == str(p)


def test_api_load_robot_empty_file(tmp_path):
    p = tmp_path / "empty.urdf"
    p.write_text("")
    with pytest.raises(URDFError, match="malformed"):
        pinavoid.load_robot(p)


def test_api_load_robot_no_movable_joint(tmp_path):
    p = tmp_path / "one.urdf"
    p.write_text(_urdf('<link name="base"/>'))
    with pytest.raises(URDFError, match="no movable joint"):
        pinavoid.load_robot(p)


def test_api_urdf_zero_joint_axis(tmp_path):
    """Regression: a zero axis loaded as a joint that moves nothing."""
    p = tmp_path / "axis.urdf"
    p.write_text(_urdf('<link name="base"/><link name="l1"/>' + _JOINT.replace("0 0 1", "0 0 0")))
    with pytest.raises(URDFError, match="'j1': axis must be finite and non-zero"):
        pinavoid.load_robot(p)


def test_api_urdf_negative_radius(tmp_path):
    """Regression: a negative cylinder radius became a capsule of negative radius."""
    p = tmp_path / "neg.urdf"
    p.write_text(
        _urdf(
            '<link name="base"/><link name="l1"><collision><geometry>'
            '<cylinder radius="-0.1" length="0.2"/></geometry></collision></link>' + _JOINT
        )
    )
    with pytest.raises(URDFError, match=r"'l1'.*cylinder radius"):
        pinavoid.load_robot(p)


def test_api_urdf_dropped_collision_element(tmp_path):
    """Regression: urdfdom dropped an empty <geometry> silently, leaving l1 unprotected."""
    p = tmp_path / "empty.urdf"
    p.write_text(
        _urdf(
            '<link name="base"/><link name="l1"><collision><geometry/></collision></link>' + _JOINT
        )
    )
    with pytest.raises(URDFError, match="no child element"):
        pinavoid.load_robot(p)


def test_api_urdf_unsupported_joint_type(tmp_path):
    p = tmp_path / "float.urdf"
    p.write_text(
        _urdf('<link name="base"/><link name="l1"/>' + _JOINT.replace("revolute", "floating"))
    )
    # a floating joint in a URDF chain is not an arm joint (pinavoid's floating base is the
    # `base` option): refused, whichever of the two checks fires first
    with pytest.raises((InvalidInput, URDFError), match=r"nq == nv|no movable joint"):
        pinavoid.load_robot(p)


def test_api_missing_mesh(tmp_path):
    p = tmp_path / "mesh.urdf"
    p.write_text(_mesh_urdf("package://ghost/m.dae"))
    with pytest.raises(URDFError, match=r"ghost/m\.dae"):
        pinavoid.load_robot(p)


def test_api_unreadable_mesh(tmp_path):
    """A mesh file that exists but is garbage: a clear URDFError, not a crash."""
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "junk.stl").write_bytes(b"\x00garbage" * 3)
    p = tmp_path / "mesh.urdf"
    p.write_text(_mesh_urdf("meshes/junk.stl"))
    try:
        robot = pinavoid.load_robot(p)
    except URDFError as exc:
        assert "junk.stl" in str(exc)
    else:  # assimp read it as an empty mesh: the capsule must still be finite
        for c in robot.capsules:
            assert np.all(np.isfinite(c.center_in_joint)) and math.isfinite(c.radius)


def test_api_unknown_robot():
    with pytest.raises(RobotNotFound) as ei:
        pinavoid.load_robot("robbie")
    assert "planar_3r" in ei.value.known
    assert "did you mean" not in str(ei.value)  # nothing close
    with pytest.raises(RobotNotFound, match=r"\(did you mean 'panda'\?\)"):
        pinavoid.load_robot("pandaa")


def test_did_you_mean_offers_the_closest_valid_name_only_when_close():
    from pinavoid.errors import did_you_mean

    assert did_you_mean("xarm", ["panda", "xarm7", "ur5"]) == " (did you mean 'xarm7'?)"
    assert did_you_mean("panda_hnd", ["panda_hand", "panda_link8"]) == (
        " (did you mean 'panda_hand'?)"
    )
    assert did_you_mean("kuka", ["panda", "xarm7", "ur5"]) == ""
    assert did_you_mean("anything", []) == ""


def test_api_unknown_frame(r3):
    with pytest.raises(FrameNotFound) as ei:
        r3.frame_id("hand")
    assert "ee" in ei.value.valid
    with pytest.raises(FrameNotFound):
        pinavoid.load_robot("planar_3r", ee_frame="hand")


def test_api_unknown_locked_joint():
    with pytest.raises(FrameNotFound, match="joint 'wrist'"):
        pinavoid.load_robot("planar_3r", locked_joints=["wrist"])


@pytest.mark.parametrize(
    "q", [[0.0, 0.0], [0, 0, 0, 0], [0.0, math.nan, 0.0], [math.inf, 0, 0], "abc", [[0, 0, 0]]]
)
def test_api_bad_q(r3, q):
    with pytest.raises(ConfigurationError) as ei:
        r3.ee_position(q)
    assert ei.value.name == "q"


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Sphere([0.1, math.nan], 0.05), "center"),
        (lambda: Sphere([0.1, 0.0], 0.0), "radius"),
        (lambda: Sphere([0.1, 0.0], -1.0), "radius"),
        (lambda: Sphere([0.1, 0.0], math.inf), "radius"),
        (lambda: Sphere([0.1, 0.0], 0.05, velocity=[math.inf, 0]), "velocity"),
        (lambda: Capsule([0, 0, 0], 0.05, 0.1, axis=[0, 0, 0]), "axis"),
        (lambda: Box([0, 0, 0], size=[0.1, 0.0, 0.1]), "size"),
        (lambda: Box([0, 0, 0], size=[0.1, 0.1, 0.1], rotation=2 * np.eye(3)), "rotation"),
    ],
)
def test_api_bad_obstacle(make, name):
    with pytest.raises(InvalidInput) as ei:
        make()
    assert name in ei.value.name


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"d1": 0.02, "d2": 0.03}, "options.d2"),
        ({"d1": 0.02, "d2": 0.02}, "options.d2"),
        ({"sigma0": 0.0}, "options.sigma0"),
        ({"sigma0": -0.1}, "options.sigma0"),
        ({"c0": math.nan}, "options.c0"),
        ({"gain_a": math.inf}, "options.gain_a"),
        ({"max_joint_speed": 0.0}, "options.max_joint_speed"),
        ({"max_joint_speed": math.nan}, "options.max_joint_speed"),
        ({"method": "magic"}, "options.method"),
        ({"safety_distance": 0.5}, "options.safety_distance"),
        ({"use_velocity_limits": "yes"}, "options.use_velocity_limits"),
    ],
)
def test_api_bad_options(kwargs, name):
    with pytest.raises(InvalidInput) as ei:
        SolverOptions(**kwargs)
    assert ei.value.name == name


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"dt": 0.0}, "task.dt"),
        ({"dt": -1e-3}, "task.dt"),
        ({"duration": 0.0}, "task.duration"),
        ({"duration": math.inf}, "task.duration"),
        ({"velocity": [math.nan, 0.0]}, "task.velocity"),
        ({"velocity": [0.0, 0.0, 0.0]}, "task.velocity"),
        ({"kind": "dance"}, "task.kind"),
        ({"dt": 2.0, "duration": 1.0}, "task.dt"),
    ],
)
def test_api_bad_task(kwargs, name):
    with pytest.raises(InvalidInput) as ei:
        Task(**kwargs)
    assert ei.value.name == name


def test_api_bad_step_inputs(r3):
    solver = AvoidanceSolver(r3, "planar")
    q = np.deg2rad([60.0, -60.0, -120.0])
    with pytest.raises(InvalidInput, match="xdot"):
        solver.step(q, [math.nan, 0.0])
    with pytest.raises(InvalidInput, match="xdot"):
        solver.step(q, [0.0, 0.0, 0.0])
    with pytest.raises(InvalidInput, match=r"^t:"):
        solver.step(q, [0.0, 0.0], t=math.inf)
    with pytest.raises(ConfigurationError):
        solver.step(q[:2], [0.0, 0.0])
    with pytest.raises(InvalidInput, match="task"):
        AvoidanceSolver(r3, "elbow")
    with pytest.raises(InvalidInput, match="options"):
        AvoidanceSolver(r3, "planar", {"d1": 0.1})


def test_api_bad_within(r3):
    from pinavoid.distance import distances

    with pytest.raises(InvalidInput, match="within"):
        distances(r3, r3.q0, [Sphere([0.3, 0.0], 0.05)], within=math.nan)
    with pytest.raises(InvalidInput, match="within"):
        distances(r3, r3.q0, [Sphere([0.3, 0.0], 0.05)], within=-1.0)


def test_api_scenario_errors(tmp_path):
    p = _scenario(tmp_path, BASE_SCENARIO.replace("dt = 0.001", "dt = 'small'"))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    assert ei.value.key == "task.dt" and ei.value.path == str(p)
    with pytest.raises(ScenarioError, match="TOML table"):
        parse_scenario([1, 2])  # type: ignore[arg-type]
    with pytest.raises(ScenarioError, match="robot"):
        parse_scenario({"task": {"kind": "planar", "duration": 1.0}})
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]"):
        parse_scenario(
            {
                "robot": {"source": "planar_3r"},
                "task": {"kind": "planar", "duration": 1.0},
                "obstacles": [{"shape": "box", "radius": 1.0, "size": [1, 1, 1]}],
            }
        )


def test_api_save_under_a_file(tmp_path, good_run):
    blocker = tmp_path / "f"
    blocker.write_text("x")
    traj = Trajectory.load(good_run)
    with pytest.raises(OutputError) as ei:
        traj.save(blocker / "sub" / "run.npz")
    assert "sub" in ei.value.path
    assert_no_partial(tmp_path)


def test_api_run_scenarios_out_under_a_file(tmp_path):
    from pinavoid.runner import run_scenarios

    blocker = tmp_path / "f"
    blocker.write_text("x")
    with pytest.raises(OutputError):
        run_scenarios([shipped_scenarios()["paper_singularity"]], blocker / "out", figures=False)


def test_api_run_scenarios_bad_scenario_creates_nothing(tmp_path):
    """Regression: a bad scenario used to leave an empty output folder behind."""
    from pinavoid.runner import run_scenarios

    sc = _scenario(tmp_path, "oops = 1\n")
    out = tmp_path / "out"
    with pytest.raises(ScenarioError):
        run_scenarios([sc], out, figures=False)
    assert not out.exists()


def test_every_error_is_a_pinavoid_error():
    for cls in (
        ConfigurationError,
        FrameNotFound,
        InvalidInput,
        OutputError,
        RobotNotFound,
        RunFileError,
        ScenarioError,
        URDFError,
    ):
        assert issubclass(cls, PinavoidError)


# ----------------------------------------------------------------------------- hardening
# (names, the one writer, resource bounds, q0 limits, --strict; the attacks themselves are
# in tests/test_hostile.py, the guarantees in docs/guarantees.md)

from pinavoid import bounds  # noqa: E402
from pinavoid._io import OutputSet, check_target, path_under, safe_name, write_text  # noqa: E402
from pinavoid.errors import NumericalError, ResourceLimitError  # noqa: E402

LIMITED_URDF = _urdf(
    '<link name="base"/>'
    '<link name="l1"><collision><geometry><cylinder radius="0.01" length="0.2"/></geometry>'
    '<origin xyz="0.1 0 0" rpy="0 1.5708 0"/></collision></link>'
    '<link name="l2"><collision><geometry><cylinder radius="0.01" length="0.2"/></geometry>'
    '<origin xyz="0.1 0 0" rpy="0 1.5708 0"/></collision></link><link name="ee"/>'
    '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>'
    '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="2"/></joint>'
    '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.2 0 0"/>'
    '<axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="2"/></joint>'
    '<joint name="je" type="fixed"><parent link="l2"/><child link="ee"/>'
    '<origin xyz="0.2 0 0"/></joint>'
)


@pytest.mark.parametrize("name", ["a", "paper_singularity", "v1.2", "x+y", "A-b_c.9"])
def test_safe_name_accepts(name):
    assert safe_name(name) == name


@pytest.mark.parametrize(
    "name",
    ["", ".", "..", "../x", "a/b", "/abs", ".hidden", "-rf", "a b", "a\x00b", "é", "a" * 121],
)
def test_safe_name_refuses(name):
    with pytest.raises(InvalidInput, match="cannot be used in a file name"):
        safe_name(name)


def test_path_under_refuses_a_symlink_out(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", tmp_path / "out" / "link")
    assert path_under(tmp_path / "out", "ok.npz") == tmp_path / "out" / "ok.npz"
    with pytest.raises(OutputError, match="outside the output folder"):
        path_under(tmp_path / "out", "link")


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o002, 0o077])
def test_writer_honours_the_umask(tmp_path, umask):
    """Regression: every output was 0600 whatever the umask (mkstemp without a chmod)."""
    old = os.umask(umask)
    try:
        write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "f.txt").stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("kind", ["fifo", "symlink", "folder", "dangling symlink"])
def test_writer_refuses_to_replace_special_files(tmp_path, kind):
    target = tmp_path / "t.json"
    (tmp_path / "real").write_text("keep")
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "symlink":
        os.symlink(tmp_path / "real", target)
    elif kind == "dangling symlink":
        os.symlink(tmp_path / "nowhere", target)
    else:
        target.mkdir()
    before = os.lstat(target)
    with pytest.raises(OutputError, match="refusing to replace it"):
        write_text(target, "new")
    after = os.lstat(target)
    assert (after.st_ino, after.st_mode) == (before.st_ino, before.st_mode)
    assert (tmp_path / "real").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real", "t.json"]  # no temp file


def test_writer_with_root_refuses_a_folder_that_leaves_it(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", tmp_path / "out" / "sub")
    with pytest.raises(OutputError, match="outside"):
        write_text(tmp_path / "out" / "sub" / "f.txt", "x", root=tmp_path / "out")
    assert not any((tmp_path / "elsewhere").iterdir())
    write_text(tmp_path / "out" / "f.txt", "x", root=tmp_path / "out")  # inside: fine


def test_check_target_needs_a_writable_folder(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_target(tmp_path / "file" / "sub" / "x.json")
    assert check_target(tmp_path / "new" / "deeper" / "x.json")  # missing folders are made


def test_output_set_refuses_duplicates_case_insensitively(tmp_path):
    outs = OutputSet(tmp_path / "out")
    outs.reserve(["a.npz", "b.npz"])
    with pytest.raises(InvalidInput, match="written twice"):
        outs.reserve(["A.npz"])
    assert not (tmp_path / "out").exists()  # reserving creates nothing


def test_limits_parse_and_override():
    assert bounds.parse_assignment("max_steps=1e7") == ("max_steps", 10_000_000)
    assert bounds.parse_assignment("max-record-bytes=2GiB") == ("max_record_bytes", 2 << 30)
    for bad in ("max_steps", "nope=1", "max_steps=-1", "max_steps=inf", "max_steps=x"):
        with pytest.raises(InvalidInput):
            bounds.parse_assignment(bad)
    default = bounds.current().max_steps
    with bounds.override(max_steps=5):
        assert bounds.current().max_steps == 5
    assert bounds.current().max_steps == default
    with pytest.raises(InvalidInput, match="unknown limit"):
        with bounds.override(max_everything=1):
            pass


def test_task_steps_are_bounded_before_allocation(r3):
    """Regression: duration=1e9 died with a 7.28 TiB _ArrayMemoryError; 1e308/1e-10 overflowed."""
    from pinavoid.simulate import simulate

    for duration, dt in ((1e9, 1e-3), (1e308, 1e-10), (2e4, 1e-3)):
        task = Task("planar", duration=duration, dt=dt)
        with pytest.raises(ResourceLimitError, match="max_steps") as info:
            _ = task.steps
        assert info.value.estimate == pytest.approx(duration / dt)
        with pytest.raises(ResourceLimitError):
            simulate(r3, task, r3.q0)
    with bounds.override(max_steps=10**8):
        assert Task("planar", duration=2e4, dt=1e-3).steps == 20_000_000  # lifted: no error


def test_recorded_memory_is_bounded(r3):
    from pinavoid.simulate import simulate

    obstacles = [Sphere((5.0 + i, 5.0), 0.01) for i in range(50)]
    task = Task("planar", duration=100.0, dt=1e-4)  # 1e6 steps x 50 obstacles: ~1.3 GB
    expected = bounds.record_bytes(1_000_000, r3.nq, r3.nv, 50)
    with bounds.override(max_record_bytes=1 << 30):
        with pytest.raises(ResourceLimitError, match="max_record_bytes") as info:
            simulate(r3, task, r3.q0, obstacles)
    assert info.value.estimate == expected
    assert expected == (1_000_000 + 1) * 8 * (20 + 3 + 6 + 150)


def test_simulate_refuses_q0_outside_the_limits(tmp_path):
    """Regression: the first step teleported the arm into its limits with a recorded dq of 0."""
    from pinavoid.simulate import simulate

    p = tmp_path / "lim.urdf"
    p.write_text(LIMITED_URDF)
    robot = pinavoid.load_robot(p)
    with pytest.raises(ConfigurationError, match=r"j1 = 1\.5 not in \[-1, 1\]"):
        simulate(robot, Task("planar", duration=0.01, dt=0.01), [1.5, 0.0])
    traj = simulate(
        robot, Task("planar", duration=0.01, dt=0.01, enforce_position_limits=False), [1.5, 0.0]
    )
    assert traj.q[0, 0] == 1.5  # no limits enforced: the start is kept


def _lim_scenario(tmp_path: Path, q0: str) -> Path:
    p = tmp_path / "lim.urdf"
    p.write_text(LIMITED_URDF)
    text = (
        BASE_SCENARIO.replace('source = "planar_3r"', f'source = "{p}"')
        .replace("q0_deg = [60.0, -60.0, -120.0]", f"q0 = {q0}")
        .replace("duration = 0.05", "duration = 0.02")
    )
    return _scenario(tmp_path, text)


def test_cli_project_q0_warns_once_and_starts_projected(tmp_path):
    sc = _lim_scenario(tmp_path, "[1.7, 0.5]")
    out = tmp_path / "out"
    proc = cli("run", str(sc), "--out", str(out), "--no-figures", "--project-q0", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("pinavoid: warning:")]
    assert len(warnings) == 1 and "j1 = 1.7 not in [-1, 1]" in warnings[0], proc.stderr
    traj = Trajectory.load(out / "bad_default.npz")
    assert traj.q[0].tolist() == np.clip([1.7, 0.5], [-1.0, -2.0], [1.0, 2.0]).tolist()
    proc = cli("run", str(sc), "--out", str(tmp_path / "o2"), "--no-figures", cwd=tmp_path)
    assert_cli_error(proc, "q0", "outside the joint limits", "--project-q0")
    assert not (tmp_path / "o2").exists()


def test_cli_check_validates_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    sc = shipped_scenarios()["paper_singularity"]
    proc = cli("run", str(sc), "--out", str(out), "--check", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    listed = [ln.strip() for ln in proc.stdout.splitlines()[1:]]
    assert (
        str(out / "summary.json") in listed and str(out / "paper_singularity_after.npz") in listed
    )
    assert not out.exists()


def test_cli_limit_lifts_a_refusal(tmp_path):
    text = BASE_SCENARIO.replace("center = [0.085, 0.05]", "center = [5e6, 0.05]")
    sc = _scenario(tmp_path, text)
    out = tmp_path / "out"
    assert_cli_error(
        cli("run", str(sc), "--out", str(out), "--check", cwd=tmp_path), "max_magnitude"
    )
    proc = cli(
        "--limit", "max_magnitude=1e7", "run", str(sc), "--out", str(out), "--check", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr


def test_cli_nonfinite_steps_warn_without_strict_and_fail_with_it(tmp_path):
    """Regression: an escape speed of 1e308 froze the arm without a word."""
    text = BASE_SCENARIO.replace(
        'method = "dls+avoid"', 'method = "dls+avoid"\nescape_speed = 1e308'
    )
    text = text.replace("[solver]", "[solver]\nd1 = 0.2\nd2 = 0.1")
    sc = _scenario(tmp_path, text)
    out = tmp_path / "out"
    base = ["--limit", "max_magnitude=1e308", "run", str(sc), "--out", str(out), "--no-figures"]
    proc = cli(*base, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "RuntimeWarning" not in proc.stderr, proc.stderr  # numpy's warnings do not leak
    warnings = [ln for ln in proc.stderr.splitlines() if ln.startswith("pinavoid: warning:")]
    assert len(warnings) == 1 and "non-finite" in warnings[0], proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    bad = summary["runs"]["bad"]["default"]["nonfinite_steps"]
    assert bad > 0 and f"{bad} of" in warnings[0]
    out2 = tmp_path / "out2"
    proc = cli(*base[:-3], "--out", str(out2), "--no-figures", "--strict", cwd=tmp_path)
    assert_cli_error(proc, "non-finite", "--strict")
    assert not out2.exists()


def test_numerical_and_resource_errors_are_pinavoid_errors():
    assert issubclass(NumericalError, PinavoidError)
    assert issubclass(ResourceLimitError, PinavoidError)
