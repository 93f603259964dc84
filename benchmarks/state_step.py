"""The step with a state (every ``Controller`` tick passes one) and a whole controller tick.

Warm costs (best of 5 repeats of N back-to-back calls, ``timeit``) for the panda pose task
with one sphere near link 4 and the default options (continuous law with its
obstacle-velocity filter, 20 self-collision pairs):

- ``solver.step`` without a state, with a state (the fast path, ``Core.step_fast_state``),
  and with a state through the validated path (the fast path switched off on that solver);
- ``Controller.step``: command, sensed obstacles, the step with the state, limit clamping,
  integration.

    python benchmarks/state_step.py [--n 20000]
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
import pinocchio as pin

from pinavoid.bench.scenes import arm_trajectory, panda_scene
from pinavoid.controller import Controller, Target
from pinavoid.robot import load_robot
from pinavoid.solver import AvoidanceSolver, SolverOptions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    a = ap.parse_args()
    robot = load_robot("panda")
    traj = arm_trajectory(robot)
    scene = panda_scene(robot, 1)
    obs = traj.sensed_sets(scene)[5]
    q = np.ascontiguousarray(traj.q[5])
    xdot = np.ascontiguousarray(traj.xdot[5][:6])
    fast = AvoidanceSolver(robot, "pose", SolverOptions())
    slow = AvoidanceSolver(robot, "pose", SolverOptions())
    if slow._core is not None:
        slow._core.try_step = lambda *args: None  # every call takes the validated path
    state = fast.step(q, xdot, obs, 0.1).diagnostics.state
    ctrl = Controller(robot, "pose", SolverOptions(), dt=0.001, obstacles=obs)
    target = Target.pose(pin.SE3(np.eye(3), robot.ee_position(q)), gain=1.0)
    clock = [0.0]

    def tick():
        clock[0] += 0.001
        return ctrl.step(q, target, t=clock[0])

    rows = {
        "solver.step, no state": lambda: fast.step(q, xdot, obs, 0.1),
        "solver.step, state (fast path)": lambda: fast.step(q, xdot, obs, 0.101, state),
        "solver.step, state (validated path)": lambda: slow.step(q, xdot, obs, 0.101, state),
        "Controller.step (one tick)": tick,
    }
    print(f"backend: {fast.backend}; panda pose, 1 sphere, default options")
    for name, f in rows.items():
        us = min(timeit.repeat(f, number=a.n, repeat=5)) / a.n * 1e6
        print(f"{name:40s} {us:8.2f} µs")


if __name__ == "__main__":
    main()
