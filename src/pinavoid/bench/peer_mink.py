"""Mink (``mink.solve_ik``) with its ``CollisionAvoidanceLimit`` on an MJCF of the same model."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..obstacles import Sphere
from ..robot import Robot
from .scenes import DT, Trajectory

WITHIN = 0.03  #: mink's collision detection distance [m] (the solver's d1)


def panda_mjcf(robot: Robot, obstacle: Sphere) -> str:
    """MJCF of ``robot``'s kinematic tree with its link capsules and a world sphere.

    Built from the Pinocchio model (joint placements, axes, limits) and the capsules, so
    MuJoCo sees the same kinematics and the same collision geometry as pinavoid. (The
    example-robot-data URDF itself does not load in MuJoCo: ``package://`` mesh paths and
    COLLADA visual meshes.)
    """
    model = robot.model
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)
    ee = model.frames[robot.ee_frame_id]

    def vec(v):
        return " ".join(f"{x:.17g}" for x in v)

    def quat(R):
        x, y, z, w = pin.Quaternion(R).coeffs()
        return vec([w, x, y, z])

    def body(j: int, indent: str) -> str:
        M = model.jointPlacements[j]
        kind = model.joints[j].shortname()
        axes = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}
        if kind.startswith("JointModelR") and kind[-1] in axes:
            jtype, axis = "hinge", axes[kind[-1]]
        elif kind.startswith("JointModelP") and kind[-1] in axes:
            jtype, axis = "slide", axes[kind[-1]]
        else:
            raise ValueError(f"joint type {kind} not handled by the MJCF export")
        iq = model.joints[j].idx_q
        lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        lines = [
            f'{indent}<body name="{model.names[j]}" pos="{vec(M.translation)}" '
            f'quat="{quat(M.rotation)}">',
            f'{indent}  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-3 1e-3 1e-3"/>',
            f'{indent}  <joint name="{model.names[j]}" type="{jtype}" axis="{vec(axis)}" '
            f'range="{lo:.17g} {hi:.17g}" limited="true"/>',
        ]
        for i, cap in enumerate(robot.capsules):
            if cap.joint_id != j:
                continue
            a, b = cap.endpoints_in_joint()
            if cap.half_length > 1e-9:
                lines.append(
                    f'{indent}  <geom name="cap{i}" type="capsule" size="{cap.radius:.17g}" '
                    f'fromto="{vec(a)} {vec(b)}"/>'
                )
            else:
                lines.append(
                    f'{indent}  <geom name="cap{i}" type="sphere" size="{cap.radius:.17g}" '
                    f'pos="{vec(a)}"/>'
                )
        if ee.parentJoint == j:
            lines.append(
                f'{indent}  <site name="ee" pos="{vec(ee.placement.translation)}" '
                f'quat="{quat(ee.placement.rotation)}"/>'
            )
        for c in children.get(j, []):
            lines.append(body(c, indent + "  "))
        lines.append(f"{indent}</body>")
        return "\n".join(lines)

    tree = "\n".join(body(c, "    ") for c in children.get(0, []))
    return f"""<mujoco model="{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <geom name="obstacle" type="sphere" size="{obstacle.radius:.17g}" pos="{vec(obstacle.position())}"/>
{tree}
  </worldbody>
</mujoco>"""


class MinkPeer:
    """Mink with ``ConfigurationLimit`` + ``CollisionAvoidanceLimit`` (capsules vs the sphere).

    The sphere is a world geom whose ``geom_pos`` is set to the sample's position before
    every call; then ``Configuration.update(q_k)`` (mj_kinematics + mj_comPos) and
    ``solve_ik``. Note: mink skips parent-child body pairs, so the sphere (a world geom) is
    never checked against the first link.
    """

    def __init__(self, robot: Robot, traj: Trajectory, solver: str):
        import mink
        import mujoco

        self.traj, self.solver = traj, solver
        self.mujoco = mujoco
        sphere = Sphere(traj.sphere[0], traj.radius)
        self.mjmodel = mujoco.MjModel.from_xml_string(panda_mjcf(robot, sphere))
        self.gid = mujoco.mj_name2id(self.mjmodel, mujoco.mjtObj.mjOBJ_GEOM, "obstacle")
        self.n_caps = len(robot.capsules)
        self.configuration = mink.Configuration(self.mjmodel)
        q0 = traj.q[0].copy()
        self.configuration.update(q0)
        frame_task = mink.FrameTask("ee", "site", position_cost=1.0, orientation_cost=1.0)
        T0 = self.configuration.get_transform_frame_to_world("ee", "site")
        frame_task.set_target(mink.SE3.from_translation(np.array([0.01, 0.0, 0.0])) @ T0)
        posture_task = mink.PostureTask(self.mjmodel, cost=1e-3)
        posture_task.set_target(q0)
        self.tasks = [frame_task, posture_task]
        caps = [f"cap{i}" for i in range(self.n_caps)]
        self.limits = [
            mink.ConfigurationLimit(self.mjmodel),
            mink.CollisionAvoidanceLimit(
                self.mjmodel,
                geom_pairs=[(caps, ["obstacle"])],
                minimum_distance_from_collisions=0.0,
                collision_detection_distance=WITHIN,
            ),
        ]
        self._solve_ik = mink.solve_ik

    def __call__(self, k: int):
        """One call on sample ``k``: the joint velocity, shape (nv,) [rad/s]."""
        i = self.traj.index(k)
        self.mjmodel.geom_pos[self.gid] = self.traj.sphere[i]
        self.configuration.update(self.traj.q[i])
        return self._solve_ik(
            self.configuration, self.tasks, DT, solver=self.solver, damping=1e-12,
            limits=self.limits,
        )  # fmt: skip

    def min_distance(self, k: int) -> float:
        """Minimum capsule-sphere distance as MuJoCo computes it after the call on ``k`` [m]."""
        self(k)
        mj = self.mujoco
        best = math.inf
        for i in range(self.n_caps):
            gid = mj.mj_name2id(self.mjmodel, mj.mjtObj.mjOBJ_GEOM, f"cap{i}")
            best = min(
                best,
                mj.mj_geomDistance(self.mjmodel, self.configuration.data, gid, self.gid, 1.0, None),
            )
        return float(best)
