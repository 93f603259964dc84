"""An xArm7 holding its end-effector pose while a hand (a sphere) passes by its elbow.

6-D pose task with zero velocity, closed loop (K = 2/s): the only freedom left is the
elbow's self-motion (one degree of redundancy). The sphere (radius 50 mm) crosses the
workspace at 200 mm/s; the plain pseudo-inverse keeps the arm still and is hit, the
avoiding solver swings the elbow out of the way while the pose is held.

Another arm (``--urdf FILE [--package-dirs DIR ...] [--ee-frame NAME] [--q0 V ...]``, default
q0 the robot's own; it needs at least 7 degrees of freedom, else a 6-D pose leaves no
redundancy): the hand crosses at 200 mm/s, passing 20 mm inside the middle capsule at
t = 2 s, offset from it along the direction the pose's null space moves that capsule
(:func:`_arm.sphere_at_capsule`).

Run: ``python examples/xarm7_hand_passing.py [--urdf FILE ...] [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _arm
import numpy as np
import pinocchio as pin

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate
from pinavoid.solver import SolverOptions


def main(argv: list[str] | None = None) -> int:
    """Run both variants, print clearance and pose error, optionally save the runs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _arm.add_urdf_args(parser)
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    task = Task(kind="pose", duration=4.0, dt=0.01, feedback_gain=2.0)
    if args.urdf is None:
        robot = pinavoid.load_robot("xarm7")
        q0 = np.array([0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0])
        hand = Sphere(center=[0.05, -0.4, 0.6], radius=0.05, velocity=[0.0, 0.2, 0.0], name="hand")
    else:
        robot, q0 = _arm.load_foreign(args)
        if robot.nv < 7:
            parser.error(f"a 6-D pose on {robot.nv} joints leaves no redundancy: needs >= 7")
        start, v = _arm.sphere_at_capsule(
            robot, q0, "pose", radius=0.05, depth=0.02, speed=0.2, t_hit=2.0, mode="cross"
        )
        hand = Sphere(center=start, radius=0.05, velocity=v, name="hand")
    base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1, multi="all")
    R0 = robot.frame_placement(q0).rotation
    print(
        f"{'variant':<8s} {'min clear [mm]':>15s} {'max pos err [mm]':>17s} {'max rot err [deg]':>18s}"
    )
    for name, opts in {"before": base.replace(method="pinv"), "after": base}.items():
        traj = simulate(robot, task, q0, [hand], opts)
        s = traj.meta["summary"]
        rot = max(
            np.linalg.norm(pin.log3(robot.frame_placement(q).rotation @ R0.T))
            for q in traj.series["q"]
        )
        print(
            f"{name:<8s} {s['min_clearance_m'] * 1e3:15.1f} "
            f"{s['max_tracking_error_m'] * 1e3:17.2f} {np.rad2deg(rot):18.3f}"
        )
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            traj.save(Path(args.out) / f"xarm7_hand_passing_{name}.npz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
