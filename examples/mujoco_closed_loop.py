"""Closed loop on MuJoCo physics: pinavoid's joint velocity drives a simulated Panda.

The Panda holds its end-effector position while a sphere (radius 50 mm) sweeps through the
space of its elbow. Every control tick (10 ms) the loop reads the *measured* joint angles
and the sphere's position from MuJoCo, calls ``Controller.step`` (the velocity from the
sensed positions is estimated by the controller), and sends the joint velocity to MuJoCo's
velocity servos (``<velocity kv=...>`` actuators, with gravity, 5 physics steps of 2 ms per
tick). MuJoCo's own ``mj_geomDistance`` checks the clearance independently.

The MJCF is built from the Pinocchio model and pinavoid's link capsules
(:func:`pinavoid.bench.panda_mjcf`), so both see the same kinematics and geometry. Two runs:
``"tracking"`` (damped least squares, no avoidance) and ``"avoiding"`` (the default law).

Run: ``python examples/mujoco_closed_loop.py [--seconds 4] [--urdf FILE [--package-dirs DIR ...]
[--ee-frame NAME]]`` (another arm: the MJCF export takes revolute and prismatic joints; the
sphere then passes 15 mm inside the capsule half-way along the chain, see
:func:`sphere_path_for`).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

import pinavoid
from pinavoid import Controller, SolverOptions, Sphere, Target
from pinavoid.bench import panda_mjcf

DT = 0.01  # control tick [s]
SUBSTEPS = 5  # physics steps per tick (timestep 2 ms)


def build_physics(robot: pinavoid.Robot, sphere: Sphere) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """MuJoCo model: the Panda's capsules, a sphere, one velocity servo per joint."""
    xml = panda_mjcf(robot, sphere)
    joints = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    servos = "\n".join(f'    <velocity joint="{j}" kv="20"/>' for j in joints)
    xml = xml.replace(
        "<worldbody>",
        f'<option timestep="{DT / SUBSTEPS}" integrator="implicitfast"/>\n  <worldbody>',
    ).replace("</mujoco>", f"  <actuator>\n{servos}\n  </actuator>\n</mujoco>")
    model = mujoco.MjModel.from_xml_string(xml)
    # contacts only between the robot and the sphere (overlapping link capsules would push)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle0")
    model.geom_contype[:] = 1
    model.geom_conaffinity[:] = 0
    model.geom_contype[sid] = 0
    model.geom_conaffinity[sid] = 1
    return model, mujoco.MjData(model)


def panda_sphere_path(t: float) -> np.ndarray:
    """The sphere's centre [m]: from the side, through the Panda's elbow space, at 0.1 m/s."""
    return np.array([0.0, 0.35 - 0.1 * t, 0.75])


def sphere_path_for(robot: pinavoid.Robot):
    """Any arm: a line at 0.1 m/s that passes 15 mm inside the middle capsule at t = 3.5 s."""
    i = len(robot.capsules) // 2
    a, b = robot.capsule_segments(robot.q0)[i]
    axis = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-6:
        side = np.cross(axis, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    across = np.cross(side, axis)
    passing = 0.5 * (a + b) + across * (robot.capsules[i].radius + 0.05 - 0.015)
    return lambda t: passing + side * (0.35 - 0.1 * t)


def run(robot: pinavoid.Robot, options: SolverOptions, seconds: float, sphere_path) -> dict:
    """One closed-loop run; the numbers the example prints."""
    sphere = Sphere(sphere_path(0.0), 0.05, name="sphere")
    model, data = build_physics(robot, sphere)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle0")
    caps = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"cap{i}")
        for i in range(len(robot.capsules))
    ]
    data.qpos[:] = robot.dof_values(robot.q0)
    mujoco.mj_forward(model, data)
    ctrl = Controller(robot, "position", options, dt=DT, obstacles=[sphere])
    goal = Target.point(robot.ee_position(robot.q0), gain=5.0)
    worst = {"clearance": np.inf, "mujoco_distance": np.inf, "ee_error": 0.0, "servo_lag": 0.0}
    for k in range(round(seconds / DT)):
        t = k * DT
        model.geom_pos[sid] = sphere_path(t)  # move the sphere (a world geom)
        mujoco.mj_forward(model, data)
        q = robot.q_from_dof(data.qpos.copy())  # the measured configuration
        out = ctrl.step(q, goal, t=t, obstacle_positions=[data.geom_xpos[sid]])
        data.ctrl[:] = out.dq
        for _ in range(SUBSTEPS):
            mujoco.mj_step(model, data)
        d = out.diagnostics
        worst["clearance"] = min(worst["clearance"], d.clearance)
        worst["ee_error"] = max(worst["ee_error"], d.position_error)
        worst["servo_lag"] = max(worst["servo_lag"], float(np.max(np.abs(data.qvel - out.dq))))
        for g in caps:
            dist = mujoco.mj_geomDistance(model, data, g, sid, 1.0, None)
            worst["mujoco_distance"] = min(worst["mujoco_distance"], dist)
    worst["contacts_at_end"] = int(data.ncon)
    return worst


def main(argv: list[str] | None = None) -> int:
    """Run both variants and print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="simulated time [s]")
    parser.add_argument("--urdf", default=None, help="another arm (revolute/prismatic joints)")
    parser.add_argument("--package-dirs", nargs="*", default=[], help="for package:// URIs")
    parser.add_argument("--ee-frame", default=None, help="end-effector frame")
    args = parser.parse_args(argv)
    if args.urdf is None:
        robot = pinavoid.load_robot("panda")
        path = panda_sphere_path
    else:
        robot = pinavoid.load_robot(
            args.urdf, ee_frame=args.ee_frame, package_dirs=args.package_dirs
        )
        path = sphere_path_for(robot)
    base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1)
    variants = {"tracking": base.replace(method="dls"), "avoiding": base}
    print(
        f"{'variant':<9s} {'min clearance [mm]':>19s} {'MuJoCo distance [mm]':>21s} "
        f"{'max ee error [mm]':>18s} {'max servo lag [rad/s]':>22s}"
    )
    for name, opts in variants.items():
        r = run(robot, opts, args.seconds, path)
        print(
            f"{name:<9s} {r['clearance'] * 1e3:19.1f} {r['mujoco_distance'] * 1e3:21.1f} "
            f"{r['ee_error'] * 1e3:18.2f} {r['servo_lag']:22.3f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
