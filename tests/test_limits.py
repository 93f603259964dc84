import numpy as np
import pytest

from pinavoid import InvalidInput
from pinavoid.limits import clamp_step, joint_limit_velocity, within_limits

LO = np.array([-1.0, -2.0, 0.0, -np.inf])
HI = np.array([1.0, 2.0, 0.1, np.inf])


def test_zero_far_from_limits():
    v = joint_limit_velocity([0.0, 0.5, 0.05, 100.0], LO, HI, margin=0.2, gain=1.0)
    np.testing.assert_array_equal(v, np.zeros(4))


def test_pushes_into_the_range_and_reaches_gain_at_the_limit():
    v = joint_limit_velocity([-1.0, 2.0, 0.0, 0.0], LO, HI, margin=0.2, gain=0.7)
    assert v[0] == pytest.approx(0.7) and v[1] == pytest.approx(-0.7)
    # narrow joint (range 0.1 < 2 margin): margin shrinks to half the range
    assert v[2] == pytest.approx(0.7)
    assert v[3] == 0.0  # no limit, no push


def test_monotone_and_c1_at_the_margin():
    qs = np.linspace(-1.0, -0.7, 301)
    v = np.array([joint_limit_velocity([q, 0, 0.05, 0], LO, HI, 0.2, 1.0)[0] for q in qs])
    assert np.all(np.diff(v) <= 1e-15)  # decreasing towards the inside
    eps = 1e-6
    slope = joint_limit_velocity([-0.8 - eps, 0, 0.05, 0], LO, HI, 0.2, 1.0)[0] / eps
    assert abs(slope) < 1e-4  # quadratic onset: zero slope at q = lower + margin


def test_clamp_step_keeps_q_inside_and_leaves_free_joints(rng):
    for _ in range(200):
        q = rng.uniform(np.maximum(LO, -5), np.minimum(HI, 5))
        dq = rng.normal(0, 20, 4)
        dt = 0.01
        out = clamp_step(q, dq, dt, LO, HI)
        q1 = q + out * dt
        assert np.all(q1 >= LO - 1e-12) and np.all(q1 <= HI + 1e-12)
        free = (q + dq * dt >= LO) & (q + dq * dt <= HI)
        np.testing.assert_array_equal(out[free], dq[free])
        # never reverses a joint
        assert np.all(out * dq >= 0)


def test_clamp_step_outside_may_move_back_not_further():
    q = np.array([1.2, -2.5, 0.05, 0.0])
    out = clamp_step(q, [1.0, -1.0, 0.0, 0.0], 0.01, LO, HI)
    assert out[0] == 0.0 and out[1] == 0.0
    out = clamp_step(q, [-1.0, 1.0, 0.0, 0.0], 0.01, LO, HI)
    np.testing.assert_array_equal(out[:2], [-1.0, 1.0])


def test_within_limits():
    assert within_limits([[0, 0, 0.05, 9]], LO, HI)
    assert not within_limits([[0, 0, 0.05, 9], [1.1, 0, 0, 0]], LO, HI)


@pytest.mark.parametrize(
    "call",
    [
        lambda: joint_limit_velocity([0, 0], LO, HI),
        lambda: joint_limit_velocity([0, 0, 0, 0], LO, HI, margin=0.0),
        lambda: joint_limit_velocity([0, 0, 0, 0], LO, HI, gain=-1.0),
        lambda: joint_limit_velocity([np.nan, 0, 0, 0], LO, HI),
        lambda: joint_limit_velocity([0, 0, 0, 0], HI, LO),
        lambda: clamp_step([0, 0, 0, 0], [0, 0, 0], 0.01, LO, HI),
        lambda: clamp_step([0, 0, 0, 0], [0, 0, 0, 0], 0.0, LO, HI),
    ],
)
def test_bad_input(call):
    with pytest.raises(InvalidInput):
        call()


def test_nullspace_push_does_not_disturb_the_task(panda):
    # the hook the solver will use: dq += P v_lim, P = I - J^+ J
    from pinavoid.solver import AvoidanceSolver

    lo, hi = panda.position_limits
    q = lo + 0.02 * (hi - lo)  # near the lower limits
    J = AvoidanceSolver(panda, "position").task_jacobian(q)
    P = np.eye(panda.nv) - np.linalg.pinv(J) @ J
    v = joint_limit_velocity(q, lo, hi, margin=0.2, gain=0.5)
    assert np.linalg.norm(v) > 0
    np.testing.assert_allclose(J @ (P @ v), 0.0, atol=1e-10)
    assert (P @ v) @ v > 0  # still a push away from the limits


def test_hook_keeps_the_joint_off_its_limit_and_the_task_on_track():
    """The hook proposed for the solver, applied outside it: dq += P v_lim, then clamp_step."""
    import pinocchio as pin

    import pinavoid
    from pinavoid.solver import AvoidanceSolver

    robot = pinavoid.load_robot("talos_arm")
    lo, hi = robot.position_limits
    q0 = np.array([0.4, 0.3, -1.2, 0.5, 0.3, 0.1])  # the task drives arm_left_2 to its limit 0
    v, dt = np.array([-0.05, 0.0, 0.0]), 0.01
    result = {}
    for use in (False, True):
        solver = AvoidanceSolver(robot, "position")
        q, x0, err, qmin = q0.copy(), robot.ee_position(q0), 0.0, np.inf
        for i in range(200):
            dq = solver.step(q, v).dq
            if use:
                J = solver.task_jacobian(q)
                P = np.eye(robot.nv) - np.linalg.pinv(J) @ J
                dq = dq + P @ joint_limit_velocity(q, lo, hi, margin=0.3, gain=1.0)
            q = pin.integrate(robot.model, q, clamp_step(q, dq, dt, lo, hi) * dt)
            qmin = min(qmin, q[0])
            err = max(err, np.linalg.norm(robot.ee_position(q) - x0 - v * (i + 1) * dt))
        result[use] = (qmin, err)
    assert result[False][0] == pytest.approx(0.0, abs=1e-12) and result[False][1] > 0.005
    assert result[True][0] > 0.0 and result[True][1] < 0.001  # 9.8 mm -> 0.37 mm
