"""PlaCo (C++ QP IK on Pinocchio) with its self-collision constraint, in a worker process.

PlaCo needs pin 3.8, and the pip ``pin`` libraries carry no version in their names, so it
cannot be imported beside pinavoid's core (built against pin 4.1). It runs in its own
environment (``PINAVOID_PLACO_PYTHON``: a Python with ``placo`` installed, e.g.
``python3 -m venv /tmp/placo && /tmp/placo/bin/pip install placo``) as
:mod:`~.placo_worker`, fed the same trajectory as every other method, and called in
lockstep from the interleaved rounds: while PlaCo works the main process waits on the pipe,
so both see the same machine phase. The worker times each call itself (set the state
vector, ``update_kinematics``, ``solve``), so the pipe's round trip is not charged to PlaCo.

The robot is a URDF generated from the Pinocchio model (same joints and placements), whose
collision cylinders are replaced by Coal capsules of pinavoid's radii and lengths in the
worker; the sphere is the last link of three prismatic joints (masked in the solver), placed
per sample. Only the capsule-sphere pairs are kept (10 for the panda).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile

import numpy as np
import pinocchio as pin

from ..robot import Robot
from .peer_mink import WITHIN
from .scenes import DT, Trajectory

ENV = "PINAVOID_PLACO_PYTHON"  #: environment variable naming PlaCo's Python


def placo_urdf(robot: Robot, radius: float) -> str:
    """URDF of ``robot``'s tree, cylinder placeholders for its capsules, a sphere on x/y/z slides."""
    m = robot.model

    def f(v) -> str:
        return " ".join(f"{float(x):.17g}" for x in np.atleast_1d(v))

    def origin(M) -> str:
        return f'<origin xyz="{f(M.translation)}" rpy="{f(pin.rpy.matrixToRpy(M.rotation))}"/>'

    inertial = (
        '<inertial><mass value="0.1"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" '
        'ixz="0" iyz="0"/></inertial>'
    )
    axes = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}
    link = {0: "root", **{j: f"L_{m.names[j]}" for j in range(1, m.njoints)}}
    out = ['<robot name="bench">', '<link name="root"/>']
    for j in range(1, m.njoints):
        kind = m.joints[j].shortname()
        if kind[-1] not in axes or not kind.startswith(("JointModelR", "JointModelP")):
            raise ValueError(f"joint type {kind} not handled by the URDF export")
        jtype = "revolute" if kind.startswith("JointModelR") else "prismatic"
        cols = "".join(
            f'<collision name="cap{i}">{origin(pin.SE3(c.rotation_in_joint, c.center_in_joint))}'
            f'<geometry><cylinder radius="{f(c.radius)}" length="{f(2 * c.half_length)}"/>'
            "</geometry></collision>"
            for i, c in enumerate(robot.capsules)
            if c.joint_id == j
        )
        iq = m.joints[j].idx_q
        out.append(f'<link name="{link[j]}">{inertial}{cols}</link>')
        out.append(
            f'<joint name="{m.names[j]}" type="{jtype}"><parent link="{link[m.parents[j]]}"/>'
            f'<child link="{link[j]}"/>{origin(m.jointPlacements[j])}<axis xyz="{axes[kind[-1]]}"/>'
            f'<limit lower="{f(m.lowerPositionLimit[iq])}" upper="{f(m.upperPositionLimit[iq])}" '
            f'effort="100" velocity="{f(m.velocityLimit[m.joints[j].idx_v])}"/></joint>'
        )
    ee = m.frames[robot.ee_frame_id]
    out.append('<link name="ee"/>')
    out.append(
        f'<joint name="ee_fixed" type="fixed"><parent link="{link[ee.parentJoint]}"/>'
        f'<child link="ee"/>{origin(ee.placement)}</joint>'
    )
    prev = "root"
    for a in "xyz":
        col = (
            f'<collision name="obstacle"><geometry><sphere radius="{f(radius)}"/></geometry>'
            "</collision>"
            if a == "z"
            else ""
        )
        out.append(f'<link name="o{a}">{inertial}{col}</link>')
        out.append(
            f'<joint name="obst_{a}" type="prismatic"><parent link="{prev}"/>'
            f'<child link="o{a}"/><axis xyz="{axes[a.upper()]}"/>'
            '<limit lower="-5" upper="5" effort="1" velocity="1"/></joint>'
        )
        prev = f"o{a}"
    out.append("</robot>")
    return "\n".join(out)


class PlacoPeer:
    """The PlaCo worker, called in lockstep; ``self_timed``: a call returns its own time [µs]."""

    self_timed = True

    def __init__(self, robot: Robot, traj: Trajectory, python: str):
        self.folder = tempfile.TemporaryDirectory(prefix="pinavoid-placo-")
        d = self.folder.name
        with open(os.path.join(d, "robot.urdf"), "w") as fh:
            fh.write(placo_urdf(robot, traj.radius))
        m = robot.model
        spec = {
            "joints": [m.names[j] for j in range(1, m.njoints)],
            "capsules": [{"radius": c.radius, "length": 2 * c.half_length} for c in robot.capsules],
            "q": traj.q.tolist(),
            "sphere": traj.sphere.tolist(),
            "dt": DT,
            "within": WITHIN,
        }
        with open(os.path.join(d, "spec.json"), "w") as fh:
            json.dump(spec, fh)
        worker = os.path.join(os.path.dirname(__file__), "placo_worker.py")
        self.proc = subprocess.Popen(
            [python, worker, d], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, bufsize=1,
        )  # fmt: skip
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            self.close()
            raise RuntimeError(f"the PlaCo worker did not start (got {line!r})")

    def _ask(self, msg: str) -> float:
        self.proc.stdin.write(msg + "\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def __call__(self, k: int) -> float:
        """One PlaCo call on sample ``k``; its wall time [µs] (``nan`` if dq was not finite)."""
        return self._ask(str(k))

    def min_distance(self, k: int) -> float:
        """PlaCo's minimum capsule-sphere distance at sample ``k`` [m]."""
        return self._ask(f"d {k}")

    def close(self) -> None:
        """Stop the worker."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("q\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
        self.folder.cleanup()
