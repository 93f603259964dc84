"""The paper reproduction: the before runs fail as the paper shows, the after runs as measured."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pinavoid.runner import run_scenarios
from pinavoid.scenario import load_scenario, paper_scenarios
from pinavoid.simulate import Task, simulate
from pinavoid.solver import SolverOptions
from pinavoid.trajectory import SERIES, Trajectory


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    summary = run_scenarios(paper_scenarios(), out, figures=True)
    return out, summary


def test_paper_scenarios_are_as_stated_in_the_paper():
    s1, s2, s3 = (load_scenario(p) for p in paper_scenarios())
    np.testing.assert_allclose(np.rad2deg(s1.q0), [60, -60, -120])
    np.testing.assert_allclose(np.rad2deg(s2.q0), [60, -60, -45])
    np.testing.assert_allclose(np.rad2deg(s3.q0), [60, -60, -120])
    for s in (s1, s3):
        (o,) = s.obstacles
        assert o.radius == 0.04
        np.testing.assert_allclose(o.position(0.0), [0.085, 0.05, 0.0])
    np.testing.assert_allclose(s3.obstacles[0].velocity(0.0), [0.045, 0.01, 0.0])
    assert s2.obstacles == []
    assert (s1.task.duration, s2.task.duration, s3.task.duration) == (5.0, 3.4, 7.0)
    np.testing.assert_allclose(s1.task.to_dict()["velocity"], [0.0, -0.03])
    np.testing.assert_allclose(s2.task.to_dict()["velocity"], [0.04, -0.06])
    np.testing.assert_allclose(s3.task.to_dict()["velocity"], [0.03, 0.0])
    assert all(s.task.feedback_gain == 0.0 for s in (s1, s2, s3))  # the paper's open loop
    for s in (s1, s2, s3):
        assert s.variants["before"].method == "pinv" and s.variants["after"].method == "dls+avoid"


def test_static_obstacle_before_collides_after_keeps_clearance(reproduction):
    runs = reproduction[1]["runs"]["paper_static_obstacle"]
    assert runs["before"]["collided"] and runs["before"]["min_clearance_m"] < -0.02
    assert not runs["after"]["collided"] and runs["after"]["min_clearance_m"] > 0.003
    assert runs["after"]["max_tracking_error_m"] < 1e-4


def test_singularity_before_blows_up_after_stays_smooth(reproduction):
    runs = reproduction[1]["runs"]["paper_singularity"]
    assert runs["before"]["min_sigma"] < 0.002 and runs["before"]["max_joint_speed"] > 20
    assert runs["after"]["min_sigma"] > 0.01 and runs["after"]["max_joint_speed"] < 2.0
    # the target leaves the workspace (|x(3.4 s)| = 602.5 mm > 600 mm): some error is unavoidable
    assert 0.0025 < runs["after"]["max_tracking_error_m"] < 0.01


def test_moving_obstacle_claim_and_safety_priority(reproduction):
    runs = reproduction[1]["runs"]["paper_moving_obstacle"]
    assert runs["before"]["collided"]
    # measured: the paper's method cannot keep the obstacle off the arm here (README explains why)
    assert runs["after"]["collided"]
    assert not runs["after_safety"]["collided"] and runs["after_safety"]["min_clearance_m"] > 0.002
    assert runs["after_safety"]["max_tracking_error_m"] > 0.05  # tracking gives way instead


def test_outputs_are_complete(reproduction):
    out, summary = reproduction
    on_disk = json.loads((out / "summary.json").read_text())
    assert set(on_disk["runs"]) == {
        "paper_static_obstacle",
        "paper_singularity",
        "paper_moving_obstacle",
    }
    for name, variants in on_disk["runs"].items():
        for variant, s in variants.items():
            for key in (
                "min_clearance_m",
                "collided",
                "min_sigma",
                "max_joint_speed",
                "max_tracking_error_m",
                "duration_s",
                "steps",
                "wall_time_s",
                "options",
            ):
                assert key in s
            traj = Trajectory.load(out / f"{name}_{variant}.npz")
            assert set(SERIES) <= set(traj.series)
            assert traj.duration == pytest.approx(s["duration_s"])
            assert (
                traj.meta["summary"]["min_clearance_m"] == s["min_clearance_m"]
                or s["min_clearance_m"] == "inf"
            )
    pngs = sorted(p.name for p in out.glob("*.png"))
    for prefix in (
        "paper_static_obstacle",
        "paper_singularity",
        "paper_moving_obstacle",
        "paper_moving_obstacle_after_safety",
    ):
        for kind in ("locus", "sigma", "joint_velocity", "clearance"):
            # no clearance figure for the scenario without obstacles
            assert (f"{prefix}_{kind}.png" in pngs) == (
                kind != "clearance" or prefix != "paper_singularity"
            )
    for f in on_disk["files"]:
        assert (out / f).is_file()


def test_recorded_run_is_consistent(reproduction):
    out, _ = reproduction
    traj = Trajectory.load(out / "paper_static_obstacle_after.npz")
    robot = traj.robot()
    i = len(traj) // 2
    np.testing.assert_allclose(robot.ee_position(traj.q[i]), traj.ee[i], atol=1e-12)
    np.testing.assert_allclose(traj.q[i + 1], traj.q[i] + traj.dq[i] * 1e-3, atol=1e-12)
    np.testing.assert_allclose(traj.ee_ref[i], [0.2, -0.03 * traj.t[i], 0.0], atol=1e-12)
    assert traj.obstacles()[0].radius == 0.04


def test_simulation_is_deterministic(r3):
    from pinavoid.obstacles import Sphere

    task = Task("planar", [0.03, 0.0], 0.5, 1e-3)
    obs = [Sphere((0.085, 0.05), 0.04, velocity=(0.045, 0.01))]
    a = simulate(r3, task, np.deg2rad([60, -60, -120]), obs, SolverOptions())
    b = simulate(r3, task, np.deg2rad([60, -60, -120]), obs, SolverOptions())
    for k in SERIES:
        assert np.array_equal(a.series[k], b.series[k])


def test_feedback_gain_closes_the_loop(r3):
    task_open = Task("planar", [0.0, -0.03], 1.0, 5e-3)
    task_closed = Task("planar", [0.0, -0.03], 1.0, 5e-3, feedback_gain=20.0)
    q0 = np.deg2rad([60, -60, -120])
    e_open = simulate(r3, task_open, q0, [], SolverOptions()).meta["summary"][
        "final_tracking_error_m"
    ]
    e_closed = simulate(r3, task_closed, q0, [], SolverOptions()).meta["summary"][
        "final_tracking_error_m"
    ]
    assert e_closed < e_open


def test_reproduce_cli(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pinavoid.cli",
            "reproduce",
            "--out",
            str(tmp_path / "o"),
            "--no-figures",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "paper_singularity" in r.stdout and "min clear" in r.stdout
    assert (tmp_path / "o" / "summary.json").is_file()


def test_cli_bad_input_is_one_line_exit_2(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "pinavoid.cli", "info", "no_such_robot"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert (
        r.stderr.strip().count("\n") == 0
        and "no_such_robot" in r.stderr
        and "Traceback" not in r.stderr
    )


def test_moving_obstacle_contact_is_geometrically_unavoidable():
    """The README's claim: from t ~ 4.8 s no configuration on the path keeps the obstacle off."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "moving_obstacle_feasibility.py"
    spec = importlib.util.spec_from_file_location("feasibility", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ee0, v_ee = np.array([0.2, 0.0]), np.array([0.03, 0.0])
    c0, v_obs = np.array([0.085, 0.05]), np.array([0.045, 0.01])

    def best(t):
        return mod.best_enclosing_clearance(ee0 + v_ee * t, c0 + v_obs * t, n_q1=1800)

    assert best(1.0) > 0.05
    assert best(4.5) > 0.0
    assert best(5.0) < 0.0
    assert best(6.5) == -np.inf
