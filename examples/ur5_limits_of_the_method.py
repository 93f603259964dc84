"""What the method can and cannot do on a UR5, which has no redundancy for a pose task.

A sphere drops onto the forearm while the tool holds its pose. With six joints and a
6-D task the null space is {0}: the avoidance term vanishes and the arm is hit exactly as
with the plain pseudo-inverse. Safety priority (``safety_distance``) keeps clearance by
giving up the pose. Relaxing the task to 3-D position frees three degrees of freedom,
which the method then uses.

Another 6-DOF arm (``--urdf FILE [--package-dirs DIR ...] [--ee-frame NAME] [--q0 V ...]``,
default q0 the robot's own; other joint counts are refused, the point is nv = 6): the sphere
comes head on at 80 mm/s towards the middle capsule, along the direction the position task's
null space moves it, so that it would be 20 mm deep in it at t = 2 s
(:func:`_arm.sphere_at_capsule`).

Run: ``python examples/ur5_limits_of_the_method.py [--urdf FILE ...] [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _arm
import numpy as np

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate
from pinavoid.solver import AvoidanceSolver, SolverOptions


def main(argv: list[str] | None = None) -> int:
    """Run pose/position tasks with and without avoidance and print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _arm.add_urdf_args(parser)
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    if args.urdf is None:
        robot = pinavoid.load_robot("ur5")
        q0 = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])
        falling = Sphere(center=[0.35, 0.03, 0.62], radius=0.05, velocity=[0, 0, -0.08])
    else:
        robot, q0 = _arm.load_foreign(args)
        if robot.nv != 6:
            parser.error(f"this example is about 6 joints and a 6-D pose, the arm has {robot.nv}")
        start, v = _arm.sphere_at_capsule(
            robot, q0, "position", radius=0.05, depth=0.02, speed=0.08, t_hit=2.0, mode="approach"
        )
        falling = Sphere(center=start, radius=0.05, velocity=v)
    base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1, multi="all")
    for kind in ("pose", "position"):
        J = AvoidanceSolver(robot, kind).task_jacobian(q0)
        print(f"{kind}: task {J.shape[0]}-D, {robot.nv} joints, redundancy {robot.nv - J.shape[0]}")
    runs = {
        "pose/pinv": ("pose", base.replace(method="pinv")),
        "pose/avoid": ("pose", base),
        "pose/safety": ("pose", base.replace(safety_distance=0.02)),
        "position/pinv": ("position", base.replace(method="pinv")),
        "position/avoid": ("position", base),
    }
    print(f"{'run':<15s} {'min clear [mm]':>15s} {'max ee err [mm]':>16s}")
    for label, (kind, opts) in runs.items():
        task = Task(kind=kind, duration=2.0, dt=0.01, feedback_gain=2.0)
        traj = simulate(robot, task, q0, [falling], opts)
        s = traj.meta["summary"]
        print(
            f"{label:<15s} {s['min_clearance_m'] * 1e3:15.1f} {s['max_tracking_error_m'] * 1e3:16.2f}"
        )
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            traj.save(Path(args.out) / f"ur5_{label.replace('/', '_')}.npz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
