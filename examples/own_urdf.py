"""Load your own URDF and run the solver on it.

``examples/data/my_arm.urdf`` is a small 4-joint spatial arm (yaw, then three pitch
joints; cylinders as collision geometry, which become the link capsules as they are).
Any other arm works the same way: ``--urdf FILE`` (``--package-dirs DIR ...`` for its
``package://`` meshes, ``--ee-frame NAME``, ``--q0`` one value per degree of freedom,
default the robot's own reference configuration).

With the bundled arm, the end effector moves back towards the base at 80 mm/s (3-D position
task on 4 joints: one degree of redundancy) past a sphere of radius 40 mm; the plain
pseudo-inverse drives the upper arm into it, the avoiding solver bends the chain around it.

With ``--urdf``, the end effector holds its position (feedback gain 2/s) while a sphere of
radius 40 mm moves at 50 mm/s for 2 s towards the middle of the arm (the capsule half-way
along the chain), so that it would end 10 mm deep in it (see :func:`incoming_sphere`).
The plain pseudo-inverse ignores it; the avoiding solver moves the link out of the way
with the redundant joints while the end effector stays put.

Run: ``python examples/own_urdf.py [--urdf FILE [--package-dirs DIR ...] [--ee-frame NAME]]
[--q0 V ...] [--out DIR]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pinocchio as pin

import pinavoid
from pinavoid import SolverOptions, Sphere, Task, simulate

HERE = Path(__file__).resolve().parent
MY_ARM_Q0 = [0.0, 0.6, 0.9, 0.6]  # [rad] the bundled arm, bent (its zero is straight up)


def incoming_sphere(robot: pinavoid.Robot, q0: np.ndarray, speed: float = 0.05) -> Sphere:
    """A sphere that would press 10 mm into the middle capsule at t = 2 s if it stayed put.

    It comes along the direction in which the redundant joints can move that capsule's
    midpoint most (the top singular direction of :math:`J_m P`, with :math:`J_m` the
    midpoint's Jacobian by finite differences and :math:`P` the null-space projector of the
    end-effector position task), so any arm with redundancy can give way.
    """
    i = len(robot.capsules) // 2
    model = robot.model

    def mid(q):
        a, b = robot.capsule_segments(q)[i]
        return 0.5 * (a + b)

    h = 1e-6
    Jm = np.column_stack(
        [(mid(pin.integrate(model, q0, h * e)) - mid(q0)) / h for e in np.eye(robot.nv)]
    )
    J = robot.frame_jacobian(q0)[:3]
    P = np.eye(robot.nv) - np.linalg.pinv(J) @ J
    u = np.linalg.svd(Jm @ P)[0][:, 0]
    reach = robot.capsules[i].radius + 0.04 - 0.010  # centre distance at t = 2 s
    # of the two ways along u, the one whose path keeps clear of the other links
    paths = []
    for sign in (1.0, -1.0):
        start = mid(q0) - sign * u * (reach + 2.0 * speed)
        others = [
            _point_segment_distance(p, a, b) - c.radius - 0.04
            for p in np.linspace(start, start + sign * u * 2.0 * speed, 11)
            for k, ((a, b), c) in enumerate(
                zip(robot.capsule_segments(q0), robot.capsules, strict=True)
            )
            if k != i
        ]
        paths.append((min(others, default=np.inf), sign, start))
    _, sign, start = max(paths, key=lambda p: p[0])
    return Sphere(center=start, radius=0.04, velocity=sign * speed * u, name="sphere")


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    s = np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * ab)))


def main(argv: list[str] | None = None) -> int:
    """Load the URDF, describe it, run before/after, print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--urdf", default=None, help="URDF file (default: the bundled arm)")
    parser.add_argument(
        "--package-dirs", nargs="*", default=[], help="folders for package:// mesh URIs"
    )
    parser.add_argument("--ee-frame", default=None, help="end-effector frame")
    parser.add_argument(
        "--q0", nargs="*", type=float, default=None, help="start, one value per DOF [rad, m]"
    )
    parser.add_argument("--out", default=None, help="folder for the .npz runs")
    args = parser.parse_args(argv)

    if args.urdf is None:
        robot = pinavoid.load_robot(HERE / "data" / "my_arm.urdf", ee_frame="tool")
        dof = MY_ARM_Q0 if args.q0 is None else args.q0
    else:
        robot = pinavoid.load_robot(
            args.urdf, ee_frame=args.ee_frame, package_dirs=args.package_dirs
        )
        dof = args.q0
    q0 = robot.q0.copy() if dof is None else robot.q_from_dof(dof, "--q0")
    print(robot.describe())
    if args.urdf is None:  # the bundled arm: the end effector moves back past a sphere
        task = Task(kind="position", velocity=[-0.08, 0.0, 0.0], duration=2.0, dt=0.01)
        sphere = Sphere(center=[-0.023, 0.0, 0.314], radius=0.04, name="sphere")
        base = SolverOptions(d1=0.05, d2=0.025, escape_speed=0.1)
    else:  # any arm: the end effector holds its position, a sphere comes at the arm
        task = Task(kind="position", duration=2.0, dt=0.01, feedback_gain=2.0)
        sphere = incoming_sphere(robot, q0)
        base = SolverOptions(d1=0.08, d2=0.04, escape_speed=0.1)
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
