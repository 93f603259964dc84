"""Load your own URDF and run the solver on it.

``examples/data/my_arm.urdf`` is a small 4-joint spatial arm (yaw, then three pitch
joints; cylinders as collision geometry, which become the link capsules as they are).
A 3-D position task on 4 joints leaves one degree of redundancy. The end effector moves
back towards the base; the plain pseudo-inverse drives the upper arm into a sphere, the
avoiding solver bends the chain around it.

Run: ``python examples/own_urdf.py [--urdf FILE --ee-frame NAME] [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import pinavoid
from pinavoid.obstacles import Sphere
from pinavoid.simulate import Task, simulate
from pinavoid.solver import SolverOptions

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    """Load the URDF, describe it, run before/after, print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", default=str(HERE / "data" / "my_arm.urdf"))
    parser.add_argument("--ee-frame", default="tool")
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    robot = pinavoid.load_robot(args.urdf, ee_frame=args.ee_frame)
    print(robot.describe())
    q0 = np.array([0.0, 0.6, 0.9, 0.6])
    task = Task(kind="position", velocity=[-0.08, 0.0, 0.0], duration=2.0, dt=0.01)
    sphere = Sphere(center=[-0.023, 0.0, 0.314], radius=0.04, name="sphere")
    base = SolverOptions(d1=0.05, d2=0.025, escape_speed=0.1)
    print(f"\n{'variant':<8s} {'min clearance [mm]':>19s} {'max ee error [mm]':>18s}")
    for name, opts in {"before": base.replace(method="pinv"), "after": base}.items():
        traj = simulate(robot, task, q0, [sphere], opts)
        s = traj.meta["summary"]
        print(
            f"{name:<8s} {s['min_clearance_m'] * 1e3:19.1f} {s['max_tracking_error_m'] * 1e3:18.2f}"
        )
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            traj.save(Path(args.out) / f"own_urdf_{name}.npz")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
