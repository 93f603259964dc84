"""Regression tests, named after what broke."""

import numpy as np

from pinavoid import AvoidanceSolver, Sphere, Task, load_robot, simulate

ONE_DOF = """<robot name="one">
  <link name="base"/>
  <link name="l1"><collision><origin xyz="0.1 0 0" rpy="0 1.5708 0"/>
    <geometry><cylinder radius="0.02" length="0.2"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
</robot>
"""


def test_one_dof_robot_steps_and_simulates(tmp_path):
    """eigenpy returns a (6,) Jacobian for nv = 1; the step used to die at ``m, n = J.shape``."""
    urdf = tmp_path / "one.urdf"
    urdf.write_text(ONE_DOF)
    robot = load_robot(urdf, ee_frame="l1")
    assert robot.nv == 1
    sphere = Sphere([0.1, 0.05, 0.0], 0.02)
    for options in (None,):
        dq, diag = AvoidanceSolver(robot, "planar", options).step([0.0], [0.0, 0.01], [sphere])
        assert dq.shape == (1,) and np.all(np.isfinite(dq))
    traj = simulate(robot, Task("planar", velocity=[0.0, 0.01], duration=0.05, dt=0.01), [0.0])
    assert traj.dq.shape == (6, 1)
