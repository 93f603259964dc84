r"""Tests aimed at specific wrong solvers: each fails when one deliberate bug is put in.

The bugs (issue 13) and the property that catches each, computed by hand on the planar 3R
(kinematics from ``test_paper_reference``, which does not call pinavoid):

1. eq. 18's reference term switched to the printed :math:`J_S J^+ \dot x`: with A = 1 and
   the avoidance inverse undamped, S's normal speed equals its target *even where DLS damps
   the task* (:math:`J_1 \ne J^+`), :math:`n^T J_S \dot q = b\,v_{esc}`;
2. gain A's value ignored: the avoidance term scales with A,
   :math:`n^T J_S (\dot q - J_1 \dot x) = A\,(b\,v_{esc} - n^T J_S J_1 \dot x)`;
3. the sign of the ``formulation = "point"`` target flipped: with no task motion S moves
   away from the obstacle, :math:`n^T J_S \dot q = (u\cdot n)^2\,b\,v_{esc}/|u|^2 > 0`
   with :math:`u = J_S v` and v the null-space direction of J;
4. per-pair weights ignored in ``multi = "all"`` (and the default ``"blend"``): a pair at the
   edge of d1 (gain a ≈ 0 with the smooth profile) barely changes the step of the closest
   pair alone;
5. tracking error along x only: ``max_tracking_error_m`` is the Euclidean norm of an error
   that lies along y and z.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate, summarize
from pinavoid.solver import AvoidanceSolver, SolverOptions
from pinavoid.trajectory import Trajectory
from test_paper_reference import PAPER, fk, jacobian, link_distances, point_jacobian

#: A configuration 6 mm/rad from the stretched singularity (σ_min < σ0: DLS damps).
Q_NEAR_SINGULAR = np.array([0.2, 0.05, 0.0])
XDOT = np.array([0.004, 0.006])  # [m/s]
OBSTACLE_RADIUS = 0.04
#: The paper's single-pair law and the continuous default's blend of every pair.
MULTI = ["closest", "blend"]


@pytest.fixture(scope="module")
def robot():
    return pinavoid.load_robot("planar_3r")


def obstacle_near(q, link, u, gap, side=1.0):
    """Centre of an obstacle ``gap`` [m] from link ``link`` at fraction ``u`` along it."""
    p = fk(q)
    a, b = p[link], p[link + 1]
    d = b - a
    n = side * np.array([-d[1], d[0]]) / np.linalg.norm(d)
    return a + u * d + n * (0.005 + OBSTACLE_RADIUS + gap)


def closest(q, centre):
    """(distance, link, axis point S, normal n) of the closest link, by hand."""
    return min(
        ((d, k, s, n) for k, (d, s, n) in enumerate(link_distances(q, centre, OBSTACLE_RADIUS))),
        key=lambda x: x[0],
    )


def step(robot, q, xdot, centres, **options):
    opts = SolverOptions(**{**PAPER, "method": "dls+avoid", **options})
    solver = AvoidanceSolver(robot, "planar", opts)
    obstacles = [Sphere(tuple(c), OBSTACLE_RADIUS) for c in centres]
    return solver.step(q, xdot, obstacles)


def null_direction(q):
    """Unit vector spanning the null space of the 3R's task Jacobian, shape (3,)."""
    return np.linalg.svd(jacobian(q))[2][-1]


def j1(q, c2):
    J = jacobian(q)
    return J.T @ np.linalg.inv(J @ J.T + c2 * np.eye(2))


# --------------------------------------------------------------------------- 1: eq. 18's J1
def _setup_singular(robot):
    q = Q_NEAR_SINGULAR
    centre = obstacle_near(q, 1, 0.7, 0.010)  # link 2, inside d2: a = A, b = B
    d, k, s, n = closest(q, centre)
    row = n @ point_jacobian(q, k, s)  # n^T J_S
    sigma = np.linalg.svd(jacobian(q), compute_uv=False)[-1]
    c2 = PAPER["c0"] ** 2 * (1.0 - sigma / PAPER["sigma0"])  # eq. 17
    P = np.outer(null_direction(q), null_direction(q))
    assert k == 1 and d < PAPER["d2"] and sigma < PAPER["sigma0"]
    assert np.linalg.norm(row @ P) > PAPER["ns_sigma0"]  # the avoidance inverse is undamped
    return q, centre, row, c2


@pytest.mark.parametrize("multi", MULTI)
def test_eq18_reference_term_cancels_the_damped_task_motion(robot, multi):
    q, centre, row, c2 = _setup_singular(robot)
    dq, diag = step(robot, q, XDOT, [centre], multi=multi)
    assert diag.mode == "avoiding" and diag.scale == 1.0
    assert diag.damping == pytest.approx(c2, rel=1e-12)
    target = PAPER["gain_b"] * PAPER["escape_speed"]
    # the J1 reference: S's normal speed is exactly the target
    assert row @ dq == pytest.approx(target, abs=1e-12)
    # the printed form leaves the difference between the damped and undamped task motion
    dq_p, _ = step(robot, q, XDOT, [centre], multi=multi, nullspace_reference="pinv")
    J = jacobian(q)
    offset = row @ (j1(q, c2) - J.T @ np.linalg.inv(J @ J.T)) @ XDOT
    assert abs(offset) > 1e-3  # the two forms differ here by more than 1 mm/s
    assert row @ dq_p == pytest.approx(target + offset, abs=1e-12)


# --------------------------------------------------------------------------- 2: gain A
@pytest.mark.parametrize("multi", MULTI)
@pytest.mark.parametrize("gain_a", [0.25, 0.5, 2.0])
def test_avoidance_term_scales_with_gain_a(robot, gain_a, multi):
    q, centre, row, c2 = _setup_singular(robot)
    dq, diag = step(robot, q, XDOT, [centre], gain_a=gain_a, multi=multi)
    assert diag.gain_a == gain_a and diag.scale == 1.0
    task = row @ j1(q, c2) @ XDOT
    target = PAPER["gain_b"] * PAPER["escape_speed"]
    assert row @ dq - task == pytest.approx(gain_a * (target - task), abs=1e-12)


# --------------------------------------------------------------------------- 3: point target
@pytest.mark.parametrize("multi", MULTI)
def test_point_formulation_pushes_the_mark_point_away(robot, multi):
    q = np.array([0.4, 0.5, 0.6])
    centre = obstacle_near(q, 1, 0.6, 0.008)
    d, k, s, n = closest(q, centre)
    assert k == 1 and d < PAPER["d2"]
    # S is the witness point on the capsule's surface, 5 mm from the axis towards the obstacle
    Js = point_jacobian(q, k, s - 0.005 * n)
    u = Js @ null_direction(q)
    assert np.linalg.norm(u) > PAPER["ns_sigma0"]  # undamped
    dq, diag = step(robot, q, np.zeros(2), [centre], formulation="point", multi=multi)
    assert diag.mode == "avoiding"
    speed = PAPER["gain_b"] * PAPER["escape_speed"]
    normal_speed = n @ Js @ dq
    assert normal_speed > 0.0
    assert normal_speed == pytest.approx((u @ n) ** 2 * speed / (u @ u), rel=1e-9)
    # and the whole velocity of S is the projection of the target on what S can do
    np.testing.assert_allclose(Js @ dq, u * (u @ (speed * n)) / (u @ u), atol=1e-12)


# --------------------------------------------------------------------------- 4: weights
@pytest.mark.parametrize("multi", ["all", "blend"])
def test_several_pairs_are_weighted_by_their_gains(robot, multi):
    q = np.array([0.4, 0.5, 0.6])
    near = obstacle_near(q, 1, 0.6, 0.005)  # well inside d2: a = A
    # a second obstacle just inside d1 on the other side of link 3: a ~ 1e-5 A
    far = obstacle_near(q, 2, 0.5, PAPER["d1"] - 2e-5, side=-1.0)
    d_far = closest(q, far)[0]
    assert PAPER["d1"] - 1e-4 < d_far < PAPER["d1"]
    opts = {"gain_profile": "smooth"}
    dq_one, _ = step(robot, q, XDOT, [near, far], multi="closest", **opts)
    dq_all, diag = step(robot, q, XDOT, [near, far], multi=multi, **opts)
    dq_none, _ = step(robot, q, XDOT, [], **opts)
    assert diag.n_active == 2
    avoid = np.linalg.norm(dq_one - dq_none)
    assert avoid > 0.05  # the near pair's avoidance term is large
    # the almost-inactive pair changes the step by a tiny fraction of it
    assert np.linalg.norm(dq_all - dq_one) < 0.01 * avoid


# --------------------------------------------------------------------------- 5: tracking error
def test_tracking_error_is_the_euclidean_norm(robot):
    run = simulate(robot, Task("planar", [0.0, -0.03], 0.05, 1e-3), np.deg2rad([60, -60, -120]))
    rng = np.random.default_rng(3)
    offset = np.column_stack(
        [np.zeros(len(run)), rng.uniform(-3e-3, 3e-3, len(run)), rng.uniform(-4e-3, 4e-3, len(run))]
    )
    series = dict(run.series, ee_ref=run.ee + offset)
    s = summarize(Trajectory(series, run.meta))
    err = [math.hypot(y, z) for _, y, z in offset]
    assert s["max_tracking_error_m"] == pytest.approx(max(err), rel=1e-12)
    assert s["final_tracking_error_m"] == pytest.approx(err[-1], rel=1e-12)
