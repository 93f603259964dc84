"""Shared by the examples: the ``--urdf`` options and a scene placed relative to the arm.

Not an example itself (the leading underscore keeps it out of ``tests/test_examples.py``).
The examples import it as a sibling module (a script's own folder is on ``sys.path``).
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

import pinavoid
from pinavoid.solver import AvoidanceSolver


def add_urdf_args(parser: argparse.ArgumentParser) -> None:
    """``--urdf FILE [--package-dirs DIR ...] [--ee-frame NAME]``, as in ``own_urdf.py``."""
    parser.add_argument("--urdf", default=None, help="another arm's URDF (default: the example's)")
    parser.add_argument(
        "--package-dirs", nargs="*", default=[], help="folders for package:// mesh URIs"
    )
    parser.add_argument("--ee-frame", default=None, help="end-effector frame (with --urdf)")
    parser.add_argument(
        "--q0",
        nargs="*",
        type=float,
        default=None,
        help="start with --urdf, one value per DOF [rad, m] (default: the robot's own q0)",
    )


def load_foreign(args: argparse.Namespace) -> tuple[pinavoid.Robot, np.ndarray]:
    """The arm of ``--urdf`` (meshes through ``--package-dirs``) and its start ``(nq,)``.

    Prints the head of :meth:`pinavoid.Robot.describe` (name, source, nq / nv, joints, end
    effector) first, so the output says which arm the numbers are for.
    """
    robot = pinavoid.load_robot(args.urdf, ee_frame=args.ee_frame, package_dirs=args.package_dirs)
    q0 = robot.q0.copy() if args.q0 is None else robot.q_from_dof(args.q0, "--q0")
    head = robot.describe().splitlines()
    print("\n".join(head[: next(k for k, ln in enumerate(head) if ln.startswith("end")) + 1]))
    return robot, q0


def middle_capsule(robot: pinavoid.Robot) -> int:
    """Index of the capsule half-way along the chain (the "elbow" of any arm)."""
    return len(robot.capsules) // 2


def capsule_midpoint(robot: pinavoid.Robot, q: np.ndarray, i: int) -> np.ndarray:
    """Midpoint ``(3,)`` [m] of capsule ``i``'s segment at configuration ``q``."""
    a, b = robot.capsule_segments(q)[i]
    return 0.5 * (a + b)


def self_motion_direction(robot: pinavoid.Robot, q: np.ndarray, kind: str, i: int) -> np.ndarray:
    r"""Unit direction ``(3,)`` in which the task's null space moves capsule ``i`` most.

    The top left singular vector of :math:`J_m P`, with :math:`J_m` ``(3, nv)`` the Jacobian
    of the capsule's midpoint (finite differences through ``pin.integrate``) and
    :math:`P = I - J^+ J` the null-space projector of the ``kind`` task (``"pose"`` or
    ``"position"``). If the task leaves no null space (:math:`P = 0`) the midpoint's own top
    direction is used: the arm cannot give way along it while holding the task.
    """
    h = 1e-6
    m0 = capsule_midpoint(robot, q, i)
    Jm = np.column_stack(
        [
            (capsule_midpoint(robot, pin.integrate(robot.model, q, h * e), i) - m0) / h
            for e in np.eye(robot.nv)
        ]
    )
    J = AvoidanceSolver(robot, kind).task_jacobian(q)
    P = np.eye(robot.nv) - np.linalg.pinv(J) @ J
    M = Jm @ P if np.linalg.norm(Jm @ P) > 1e-9 else Jm
    return np.linalg.svd(M)[0][:, 0]


def clearance_to_others(
    robot: pinavoid.Robot, q: np.ndarray, points: np.ndarray, radius: float, i: int
) -> float:
    """Least clearance [m] of spheres at ``points`` ``(n, 3)`` to every capsule but ``i``."""
    out = np.inf
    for k, ((a, b), cap) in enumerate(zip(robot.capsule_segments(q), robot.capsules, strict=True)):
        if k == i:
            continue
        ab = b - a
        s = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.linalg.norm(points - (a + s[:, None] * ab), axis=1) - cap.radius - radius
        out = min(out, float(d.min()))
    return out


def sphere_at_capsule(
    robot: pinavoid.Robot,
    q: np.ndarray,
    kind: str,
    *,
    radius: float,
    depth: float,
    speed: float,
    t_hit: float,
    mode: str,
) -> tuple[np.ndarray, np.ndarray]:
    r"""Start ``(3,)`` [m] and velocity ``(3,)`` [m/s] of a sphere aimed at the middle capsule.

    With the arm at rest at ``q``, at ``t_hit`` [s] the sphere's centre is at
    :math:`m \pm u\,(r_c + r - \text{depth})` (``m`` the capsule's midpoint, ``u`` the
    direction :func:`self_motion_direction` made perpendicular to the capsule axis, ``r_c``
    its radius): ``depth`` [m] inside it. ``mode="approach"``: it comes along :math:`\mp u`
    (head on, towards the capsule); ``mode="cross"``: along :math:`u \times` axis (it passes
    by). Of the two sides :math:`\pm u`, the one whose path keeps farther from the other links.
    """
    i = middle_capsule(robot)
    a, b = robot.capsule_segments(q)[i]
    m, axis = 0.5 * (a + b), (b - a) / max(np.linalg.norm(b - a), 1e-9)
    u = self_motion_direction(robot, q, kind, i)
    u = u - (u @ axis) * axis
    u /= max(np.linalg.norm(u), 1e-9)
    reach = robot.capsules[i].radius + radius - depth
    best = None
    for sign in (1.0, -1.0):
        hit = m + sign * reach * u
        v = -sign * speed * u if mode == "approach" else speed * np.cross(u, axis)
        start = hit - v * t_hit
        path = start + np.outer(np.linspace(0.0, 2.0 * t_hit, 21), v)
        score = clearance_to_others(robot, q, path, radius, i)
        if best is None or score > best[0]:
            best = (score, start, v)
    return best[1], best[2]
