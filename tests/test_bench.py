"""The benchmark's cases run, and every compared method agrees (no timing assertions)."""

import argparse
import json
import math

import numpy as np
import pytest

from pinavoid import bench
from pinavoid.distance import DistanceScreen, brute_force_distances


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick run, peers included when installed, JSON and plot written."""
    out = tmp_path_factory.mktemp("bench")
    peers = all(_has(m) for m in ("pink", "mink", "mujoco", "qpsolvers"))
    args = argparse.Namespace(
        quick=True, json=str(out / "b.json"), plot=str(out / "b.png"), no_peers=not peers
    )
    assert bench.main(args) == 0
    return json.loads((out / "b.json").read_text()), out


def _has(mod: str) -> bool:
    try:
        __import__(mod)
    except ImportError:
        return False
    return True


def test_quick_run_writes_json_and_plot(quick):
    r, out = quick
    assert (out / "b.png").stat().st_size > 0
    assert {"machine", "step", "screen", "throughput", "targets"} <= set(r)
    for s in r["step"] + [t for row in r["screen"] for t in row["timing"].values()]:
        assert s["reps"] > 0 and s["median_us"] > 0


def test_every_step_case_returns_a_finite_avoiding_step(quick):
    r, _ = quick
    for s in r["step"]:
        assert s["dq_finite"], s["case"]
        assert s["mode"] == "avoiding", s["case"]


def test_screen_and_brute_force_agree_on_the_minimum_distance(quick):
    r, _ = quick
    for row in r["screen"]:
        d = row["min_distance_m"]
        assert d["screen"] > 0  # the scene is collision-free
        assert d["screen"] == pytest.approx(d["brute_force"], abs=1e-9)
        # Coal 3.0's broad phase returns the last pair evaluated, not the closest, once
        # several objects are near (coal PR #885): it is compared where it is right
        if row["n_obstacles"] == 1:
            assert d["screen"] == pytest.approx(d["broadphase"], abs=1e-9)
        assert row["broadphase_correct"] == (abs(d["broadphase"] - d["brute_force"]) < 1e-9)
        assert row["pairs_within"]["screen"] == row["pairs_within"]["brute_force"]
        assert row["narrow_calls"]["screen_min"] <= row["narrow_calls"]["brute_min"]


def test_peers_return_valid_steps_and_the_same_minimum_distance(quick):
    r, _ = quick
    if r["peers"] is None:
        pytest.skip("pink/mink not installed")
    rows = {x["method"]: x for x in r["peers"]["rows"]}
    ours = rows["pinavoid"]["min_distance_m"]
    assert ours == pytest.approx(0.02, abs=1e-4)
    for name, x in rows.items():
        assert x["dq_finite"], name
        if "min_distance_m" in x:
            assert x["min_distance_m"] == pytest.approx(ours, abs=1e-6), name


def test_panda_scene_is_collision_free_and_deterministic(panda):
    a = bench.panda_scene(panda, 50)
    b = bench.panda_scene(panda, 50, 0)
    assert np.array_equal(a.positions(0.0), b.positions(0.0))
    d = brute_force_distances(panda, panda.q0, a)
    assert d.min() > 0.0
    assert d[:, 0].min() == pytest.approx(0.02, abs=1e-4)


def test_generated_mjcf_matches_pinocchio_kinematics(panda):
    mujoco = pytest.importorskip("mujoco")
    import pinocchio as pin

    sphere = bench.panda_scene(panda, 1)[0]
    m = mujoco.MjModel.from_xml_string(bench.panda_mjcf(panda, sphere))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    lo, hi = panda.position_limits
    for _ in range(5):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        M = panda.frame_placement(q)
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
        np.testing.assert_allclose(d.site_xpos[sid], M.translation, atol=1e-9)
        np.testing.assert_allclose(d.site_xmat[sid].reshape(3, 3), M.rotation, atol=1e-9)
    assert isinstance(pin.SE3.Identity(), pin.SE3)


def test_stats_and_interleaving():
    calls = []
    st = bench.interleaved({"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}, 10, 0)
    assert st["a"]["reps"] == st["b"]["reps"] == 10
    assert calls[:4] == ["a", "b", "b", "a"]  # order rotates every round
    s = bench.stats([1.0, 2.0, 3.0])
    assert s["median_us"] == 2.0 and s["reps"] == 3 and math.isfinite(s["p99_us"])


def test_screen_closest_matches_compute_closest(panda):
    """closest_within (used by the solver) is compute(...).closest."""
    import pinocchio as pin

    screen = DistanceScreen(panda)
    data = panda.model.createData()
    rng = np.random.default_rng(7)
    lo, hi = panda.position_limits
    obs = bench.panda_scene(panda, 100)
    for _ in range(20):
        q = rng.uniform(lo, hi)
        pin.forwardKinematics(panda.model, data, q)
        pin.updateFramePlacements(panda.model, data)
        for within in (0.03, 0.2, math.inf):
            a = screen.closest_within(data, obs, 0.0, within)
            b = screen.compute(data, obs, 0.0, within).closest
            assert (a is None) == (b is None)
            if a is not None:
                assert a.distance == b.distance
                assert (a.link_index, a.obstacle_index) == (b.link_index, b.obstacle_index)
                np.testing.assert_array_equal(a.point_link, b.point_link)
                np.testing.assert_array_equal(a.normal, b.normal)


def test_self_collision_cost_is_measured_on_and_off(quick):
    r, _ = quick
    by_case = {s["case"]: s for s in r["step"]}
    assert by_case["panda_pose_1_spheres"]["self_collision"] is True
    assert by_case["panda_pose_1_spheres_noself"]["self_collision"] is False
    ratio = r["self_collision_ratio"]
    assert ratio == pytest.approx(
        by_case["panda_pose_1_spheres"]["median_us"]
        / by_case["panda_pose_1_spheres_noself"]["median_us"]
    )
