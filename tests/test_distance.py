import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pinavoid import InvalidInput
from pinavoid.distance import DistanceScreen, brute_force_distances, distances, min_distance
from pinavoid.obstacles import Box, Capsule, Sphere


def point_segment(p, a, b):
    ab = b - a
    s = np.clip((p - a) @ ab / (ab @ ab), 0, 1)
    return np.linalg.norm(p - (a + s * ab))


def analytic_3r_min(q, center, radius, link_radius=0.005):
    """Paper eqs. 4-7: distance from the obstacle centre to each link segment, minus radii."""
    pts = [np.zeros(2)]
    ang = 0.0
    for qi in q:
        ang += qi
        pts.append(pts[-1] + 0.2 * np.array([np.cos(ang), np.sin(ang)]))
    return (
        min(point_segment(np.asarray(center[:2]), pts[i], pts[i + 1]) for i in range(3))
        - radius
        - link_radius
    )


def test_3r_min_distance_matches_point_to_segment(r3, rng):
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 3)
        c = rng.uniform(-0.6, 0.6, 2)
        rad = rng.uniform(0.01, 0.1)
        got = min_distance(r3, q, [Sphere(c, rad)])
        assert got.distance == pytest.approx(analytic_3r_min(q, c, rad), abs=1e-9)


def test_paper_initial_pair(r3):
    q = np.deg2rad([60, -60, -120])
    rep = distances(r3, q, [Sphere((0.085, 0.05), 0.04)], within=0.05)
    assert rep.n_pairs == 3 and rep.n_narrow_phase == 1 and rep.n_screened_out == 2
    p = rep.closest
    assert p.link == "link1"
    # |y_t1| of eq. 4 minus the radii: obstacle in link 1's frame
    y = -np.sin(np.pi / 3) * 0.085 + np.cos(np.pi / 3) * 0.05
    assert p.distance == pytest.approx(abs(y) - 0.04 - 0.005, abs=1e-12)
    # witness point and normal: S on link 1, normal from the obstacle to S
    assert np.linalg.norm(p.point_link - p.point_obstacle) == pytest.approx(p.distance, abs=1e-12)
    np.testing.assert_allclose(p.normal, (p.point_link - p.point_obstacle) / p.distance, atol=1e-9)
    assert p.point_link_local[0] == pytest.approx(
        np.cos(np.pi / 3) * 0.085 + np.sin(np.pi / 3) * 0.05, abs=1e-9
    )


def _random_obstacles(rng, k):
    obs = []
    for _ in range(k):
        c = rng.uniform([-0.7, -0.7, -0.1], [0.7, 0.7, 1.1])
        kind = rng.integers(3)
        if kind == 0:
            obs.append(Sphere(c, rng.uniform(0.01, 0.15)))
        elif kind == 1:
            obs.append(Box(c, rng.uniform(0.02, 0.2, 3)))
        else:
            obs.append(
                Capsule(c, rng.uniform(0.01, 0.08), rng.uniform(0, 0.3), axis=rng.normal(size=3))
            )
    return obs


@pytest.mark.parametrize("name", ["panda", "xarm7"])
@pytest.mark.parametrize("geometry", ["capsule", "mesh"])
def test_screen_matches_brute_force_coal(name, geometry, request, rng):
    robot = request.getfixturevalue(name)
    lo, hi = robot.position_limits
    within = 0.1
    found = 0
    for _ in range(150):
        q = rng.uniform(lo, hi)
        obs = _random_obstacles(rng, 6)
        bf = brute_force_distances(robot, q, obs, geometry=geometry)
        rep = distances(robot, q, obs, within=within, geometry=geometry)
        got = {(p.link_index, p.obstacle_index): p.distance for p in rep.pairs}
        want = {(i, k): bf[i, k] for i, k in zip(*np.nonzero(bf <= within), strict=True)}
        assert set(got) == set(want), "the screen dropped or invented a pair"
        for key, d in got.items():
            assert d == pytest.approx(want[key], abs=1e-9)
        best = min_distance(robot, q, obs, geometry=geometry)
        assert best.distance == pytest.approx(bf.min(), abs=1e-9)
        assert rep.n_screened_out + rep.n_narrow_phase == rep.n_pairs
        found += len(got)
    assert found > 50  # the test exercised pairs in range


@settings(max_examples=150, deadline=None)
@given(
    q=st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
    c=st.lists(st.floats(-0.7, 0.7), min_size=3, max_size=3),
    radius=st.floats(0.001, 0.3),
    within=st.floats(0.0, 0.2),
)
def test_screen_is_conservative_property(r3, q, c, radius, within):
    obs = [Sphere(c, radius)]
    bf = brute_force_distances(r3, q, obs)
    rep = distances(r3, q, obs, within=within)
    assert {p.link_index for p in rep.pairs} == set(np.nonzero(bf[:, 0] <= within)[0].tolist())


def test_screen_rejects_most_pairs_for_far_obstacles(panda, rng):
    obs = [Sphere(rng.uniform(-3, 3, 3) + np.array([5.0, 0, 0]), 0.05) for _ in range(100)]
    rep = distances(panda, panda.q0, obs, within=0.05)
    assert (
        rep.n_narrow_phase == 0 and rep.n_screened_out == rep.n_pairs == len(panda.capsules) * 100
    )


def test_no_obstacles(r3):
    assert min_distance(r3, np.zeros(3), []) is None
    rep = distances(r3, np.zeros(3), None)
    assert rep.pairs == () and rep.min_distance == np.inf


def test_penetration_is_negative_with_finite_normal(r3):
    # obstacle centre exactly on link 1's axis
    p = min_distance(r3, np.zeros(3), [Sphere((0.1, 0.0, 0.0), 0.03)])
    assert p.distance == pytest.approx(-0.035)
    assert np.all(np.isfinite(p.normal)) and np.linalg.norm(p.normal) == pytest.approx(1.0)


def test_lower_bounds_are_exact_for_spheres(panda, rng):
    screen = DistanceScreen(panda)
    import pinocchio as pin

    data = panda.data
    for _ in range(20):
        q = rng.uniform(*panda.position_limits)
        pin.forwardKinematics(panda.model, data, q)
        obs = [Sphere(rng.uniform(-0.7, 0.7, 3), 0.05) for _ in range(5)]
        centers, rot = screen.link_frames(data)
        lb = screen.lower_bounds(
            screen.obstacle_in_link(centers, rot, np.array([o.position() for o in obs])),
            np.array([0.05] * 5),
        )
        np.testing.assert_allclose(lb, brute_force_distances(panda, q, obs), atol=1e-9)


def test_bad_within(r3):
    with pytest.raises(InvalidInput, match="within"):
        distances(r3, np.zeros(3), [Sphere((0, 0), 0.1)], within=-1)
    with pytest.raises(InvalidInput, match="geometry"):
        distances(r3, np.zeros(3), [Sphere((0, 0), 0.1)], geometry="sdf")
