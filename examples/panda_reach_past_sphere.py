"""A Panda reaching past a static sphere: plain pseudo-inverse vs. obstacle avoidance.

The end effector moves at (0, 150, -50) mm/s for 2.5 s (3-D position task, four redundant
degrees of freedom). The plain pseudo-inverse swings the elbow into a sphere of radius
60 mm; with avoidance the elbow goes around it and the end effector stays on its path.

Another arm (``--urdf FILE [--package-dirs DIR ...] [--ee-frame NAME] [--q0 V ...]``, default
q0 the robot's own):
the end effector moves at 100 mm/s for 2.5 s sideways (horizontal, perpendicular to the
base-to-end-effector direction), and the static sphere is placed where the plain
pseudo-inverse takes the middle capsule in the second half of the run, 20 mm deep in it,
clear of the arm at the start (see :func:`sphere_in_the_way`).

Run: ``python examples/panda_reach_past_sphere.py [--urdf FILE ...] [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import _arm
import numpy as np

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate
from pinavoid.solver import SolverOptions


def sideways_task(robot: pinavoid.Robot, q0: np.ndarray, speed: float = 0.1) -> Task:
    """Position task: the end effector moves horizontally, perpendicular to the base-ee line."""
    p = robot.ee_position(q0)
    side = np.cross([0.0, 0.0, 1.0], p)
    if np.linalg.norm(side) < 1e-6:  # end effector above the base: any horizontal direction
        side = np.array([0.0, 1.0, 0.0])
    return Task(
        kind="position", velocity=speed * side / np.linalg.norm(side), duration=2.5, dt=0.01
    )


def sphere_in_the_way(
    robot: pinavoid.Robot, task: Task, q0: np.ndarray, radius: float = 0.06
) -> Sphere:
    r"""A static sphere 20 mm deep in the middle capsule where the pseudo-inverse takes it.

    Runs the plain pseudo-inverse without obstacle. For each of its configurations from half
    time to the end (every 0.25 s) and 12 directions around the middle capsule's axis (30
    degrees apart, from the direction :math:`u` in which the task's null space moves the
    capsule most, :func:`_arm.self_motion_direction`), a sphere 20 mm deep in that capsule's
    midpoint; kept: the one that is farthest from the whole arm at the start and from the
    other links all along the plain run (the smaller of the two clearances).
    """
    free = simulate(robot, task, q0, [], SolverOptions(method="pinv"))
    qs = free.series["q"]
    i = _arm.middle_capsule(robot)
    reach = robot.capsules[i].radius + radius - 0.020
    best = (-np.inf, None)
    for q in qs[len(qs) // 2 :: 25]:
        a, b = robot.capsule_segments(q)[i]
        m, axis = 0.5 * (a + b), (b - a) / max(np.linalg.norm(b - a), 1e-9)
        u = _arm.self_motion_direction(robot, q, "position", i)
        u = u - (u @ axis) * axis
        u /= max(np.linalg.norm(u), 1e-9)
        w = np.cross(axis, u)
        for angle in np.deg2rad(np.arange(0, 360, 30)):
            c = m + reach * (np.cos(angle) * u + np.sin(angle) * w)
            start = _arm.clearance_to_others(robot, q0, c[None], radius, -1)
            along = min(_arm.clearance_to_others(robot, p, c[None], radius, i) for p in qs[::10])
            best = max(best, (min(start, along), c), key=lambda x: x[0])
    centre = best[1]
    return Sphere(center=centre, radius=radius, name="sphere")


def main(argv: list[str] | None = None) -> int:
    """Run both variants, print the summary, optionally save the runs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _arm.add_urdf_args(parser)
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    if args.urdf is None:
        robot = pinavoid.load_robot("panda")
        q0 = robot.q0
        task = Task(kind="position", velocity=[0.0, 0.15, -0.05], duration=2.5, dt=0.01)
        sphere = Sphere(center=[0.0, 0.2, 0.7], radius=0.06, name="sphere")
    else:
        robot, q0 = _arm.load_foreign(args)
        task = sideways_task(robot, q0)
        sphere = sphere_in_the_way(robot, task, q0)
    base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1, multi="all")
    variants = {"before": base.replace(method="pinv"), "after": base}
    print(f"{'variant':<8s} {'min clearance [mm]':>19s} {'max ee error [mm]':>18s}")
    for name, opts in variants.items():
        traj = simulate(robot, task, q0, [sphere], opts)
        s = traj.meta["summary"]
        print(
            f"{name:<8s} {s['min_clearance_m'] * 1e3:19.1f} {s['max_tracking_error_m'] * 1e3:18.2f}"
        )
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            traj.save(Path(args.out) / f"panda_reach_past_sphere_{name}.npz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
