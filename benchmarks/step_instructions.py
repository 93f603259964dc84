"""Instructions per public ``AvoidanceSolver.step`` call, counted with callgrind (repeatable under load).

For each case the script runs itself twice under ``valgrind --tool=callgrind`` (N calls and
0 calls of the bench's :func:`pinavoid.bench.steps.solver_call`, after 200 warm-up calls,
``PYTHONHASHSEED=0``) and prints (I(N) - I(0)) / N. The setup (imports, trajectories) costs
~1-10 G instructions and varies by ~0.1 % from run to run, so the per-call figure is good to
about +-3k instructions for the panda cases at N = 5000 (less for the 3R). Slow: ~1-2 min per
case under valgrind.

    python benchmarks/step_instructions.py [--n 5000] [3r panda default 3r_python tick]

``tick`` is one ``Controller.step`` instead (panda pose task with feedback along the
recorded trajectory, default options, the sphere sensed at its recorded position).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys

CASES = ("3r", "panda", "default", "3r_python", "tick")


def child(case: str, n: int) -> None:
    """The measured process: build the case, warm up, call ``n`` times."""
    from pinavoid.bench.scenes import arm_trajectory, panda_scene, planar_trajectory
    from pinavoid.bench.steps import CORE_LAW, solver_call
    from pinavoid.obstacles import ObstacleSet
    from pinavoid.robot import load_robot
    from pinavoid.solver import AvoidanceSolver, SolverOptions

    if case == "tick":
        f = _controller_tick()
    elif case.startswith("3r"):
        robot = load_robot("planar_3r")
        traj = planar_trajectory(robot)
        backend = "python" if case == "3r_python" else "core"
        solver = AvoidanceSolver(robot, "planar", CORE_LAW, backend=backend)
        f = solver_call(solver, traj, ObstacleSet([traj.moving_sphere()]))
    else:
        robot = load_robot("panda")
        traj = arm_trajectory(robot)
        options = CORE_LAW if case == "panda" else SolverOptions()
        f = solver_call(AvoidanceSolver(robot, "pose", options), traj, panda_scene(robot, 1))
    for k in range(200):
        f(k)
    for k in range(n):
        f(k)


def _controller_tick():
    """``f(k)``: one ``Controller.step`` on sample ``k`` of the panda's recorded trajectory."""
    import numpy as np
    import pinocchio as pin

    from pinavoid.bench.scenes import arm_trajectory, panda_scene
    from pinavoid.controller import Controller, Target
    from pinavoid.robot import load_robot
    from pinavoid.solver import SolverOptions

    robot = load_robot("panda")
    traj = arm_trajectory(robot)
    scene = panda_scene(robot, 1)
    sets = traj.sensed_sets(scene)
    qs = [np.ascontiguousarray(q) for q in traj.q]
    targets = [Target.pose(pin.SE3(np.eye(3), robot.ee_position(q)), gain=1.0) for q in traj.q]
    seen = [s.positions(float(t)) for s, t in zip(sets, traj.t, strict=True)]
    ctrl = Controller(robot, "pose", SolverOptions(), dt=1e-3, obstacles=sets[0])
    clock = [0.0]

    def f(k: int):
        i = k % len(qs)
        clock[0] += 1e-3
        return ctrl.step(qs[i], targets[i], t=clock[0], obstacle_positions=seen[i])

    return f


def count(case: str, n: int) -> int:
    """Instructions of one child run."""
    env = dict(os.environ, PYTHONHASHSEED="0")
    out = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable,
         __file__, "--child", case, str(n)],
        capture_output=True, text=True, env=env, check=True,
    ).stderr  # fmt: skip
    return int(re.search(r"Collected : (\d+)", out).group(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", choices=[*CASES, []])
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(a.child[0], int(a.child[1]))
        return
    for case in a.cases or CASES[:3]:
        per = (count(case, a.n) - count(case, 0)) / a.n
        print(f"{case:<10s} {per:10.0f} instructions per call (N = {a.n})", flush=True)


if __name__ == "__main__":
    main()
