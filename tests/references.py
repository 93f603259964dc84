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
