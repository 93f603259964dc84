"""Independent reference computations shared by the tests."""

import numpy as np
import pinocchio as pin


def finite_difference_point_jacobian(robot, q, joint_id, point_world, eps=1e-6):
    """Central differences of a point fixed in joint ``joint_id``'s frame, shape (3, nv)."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, q)
    local = data.oMi[joint_id].actInv(point_world)
    fd = np.zeros((3, robot.nv))
    for i in range(robot.nv):
        d = np.zeros(robot.nv)
        d[i] = eps
        pin.forwardKinematics(model, data, pin.integrate(model, q, d))
        p1 = data.oMi[joint_id].act(local)
        pin.forwardKinematics(model, data, pin.integrate(model, q, -d))
        p0 = data.oMi[joint_id].act(local)
        fd[:, i] = (p1 - p0) / (2 * eps)
    return fd


def closest_series(robot, t, q, obstacles):
    """The run-file series of the closest pair along ``q(t)``, from ``min_distance``.

    Returns the ``clearance``, ``link_index``, ``obstacle_index``, ``point_s``,
    ``point_obstacle`` and ``obstacle_pos`` arrays of a :class:`pinavoid.trajectory.Trajectory`.
    """
    from pinavoid.distance import min_distance

    n = len(t)
    out = {
        "clearance": np.full(n, np.inf),
        "link_index": np.full(n, -1),
        "obstacle_index": np.full(n, -1),
        "point_s": np.full((n, 3), np.nan),
        "point_obstacle": np.full((n, 3), np.nan),
        "obstacle_pos": np.zeros((n, len(obstacles), 3)),
    }
    for i, (ti, qi) in enumerate(zip(t, q, strict=True)):
        out["obstacle_pos"][i] = np.reshape([o.position(ti) for o in obstacles], (-1, 3))
        pair = min_distance(robot, qi, obstacles, ti)
        if pair is not None:
            out["clearance"][i] = pair.distance
            out["link_index"][i] = pair.link_index
            out["obstacle_index"][i] = pair.obstacle_index
            out["point_s"][i] = pair.point_link
            out["point_obstacle"][i] = pair.point_obstacle
    return out


def brute_sphere_clearance(robot, q, spheres, t: float = 0.0) -> float:
    """Plain re-implementation: the smallest capsule (segment + radius) to sphere distance
    over every pair [m], from each segment's closest point (no screen, no Coal).

    ``spheres``: :class:`~pinavoid.obstacles.Sphere` objects, placed at ``t``.
    """
    out = np.inf
    for o in spheres:
        c = np.asarray(o.position(t), dtype=float)
        for (a, b), cap in zip(robot.capsule_segments(q), robot.capsules, strict=True):
            d = b - a
            s = np.clip((c - a) @ d / (d @ d), 0.0, 1.0) if d @ d > 0 else 0.0
            out = min(out, float(np.linalg.norm(a + s * d - c)) - cap.radius - o.radius)
    return out


def mjcf_states(robot, model, data, rng, n: int):
    """``n`` random configurations set in a MuJoCo model built from ``robot`` (yielded after
    ``mj_kinematics``), each checked first: the ``ee`` site has Pinocchio's end-effector pose."""
    import mujoco

    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")
    lo, hi = robot.position_limits
    for _ in range(n):
        q = rng.uniform(lo, hi)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        M = robot.frame_placement(q)
        np.testing.assert_allclose(data.site_xpos[site], M.translation, atol=1e-9)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), M.rotation, atol=1e-9)
        yield q
