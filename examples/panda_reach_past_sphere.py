"""A Panda reaching past a static sphere: plain pseudo-inverse vs. obstacle avoidance.

The end effector moves at (0, 150, -50) mm/s for 2.5 s (3-D position task, four redundant
degrees of freedom). The plain pseudo-inverse swings the elbow into a sphere of radius
60 mm; with avoidance the elbow goes around it and the end effector stays on its path.

Run: ``python examples/panda_reach_past_sphere.py [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate
from pinavoid.solver import SolverOptions


def main(argv: list[str] | None = None) -> int:
    """Run both variants, print the summary, optionally save the runs."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    robot = pinavoid.load_robot("panda")
    task = Task(kind="position", velocity=[0.0, 0.15, -0.05], duration=2.5, dt=0.01)
    sphere = Sphere(center=[0.0, 0.2, 0.7], radius=0.06, name="sphere")
    base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1, multi="all")
    variants = {"before": base.replace(method="pinv"), "after": base}
    print(f"{'variant':<8s} {'min clearance [mm]':>19s} {'max ee error [mm]':>18s}")
    for name, opts in variants.items():
        traj = simulate(robot, task, robot.q0, [sphere], opts)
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
