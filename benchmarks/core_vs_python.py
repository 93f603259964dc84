"""The step through the public API, compiled core vs numpy reference, interleaved.

Each round times one call of every method in a random order; every call gets the next
configuration, task velocity and time of a recorded trajectory (the same sequence for both
methods), so no cache can help either. Two ways to pass the obstacles: one ``ObstacleSet``
held by the caller and placed by ``t`` ("set+t", moving obstacles move), or a fresh list of
new ``Sphere`` objects at the recorded positions on every call ("fresh list"). Prints medians,
p99 and the ratio python/core.

    python benchmarks/core_vs_python.py [--rounds 3000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import pinavoid
from pinavoid.obstacles import ObstacleSet, Sphere
from pinavoid.scenario import load_scenario
from pinavoid.simulate import simulate
from pinavoid.solver import PAPER_LAW, AvoidanceSolver, SolverOptions


def cases():
    """(name, robot, task, options, qs, xdots, obstacle lists) from recorded runs."""
    root = pinavoid.__file__.rsplit("/", 1)[0] + "/scenarios/"
    out = []
    for name, file, variant in (
        ("3r_paper_obstacle", "paper_moving_obstacle.toml", "after"),
        ("panda_sphere_all", "panda_static_sphere.toml", "after"),
        ("xarm7_moving_hand", "xarm7_moving_hand.toml", "after"),
    ):
        sc = load_scenario(root + file)
        robot = sc.load_robot()
        # the law the core implements (the continuous default and self rows run in Python)
        o = sc.variants[variant].replace(**PAPER_LAW, self_collision=False)
        run = simulate(robot, sc.task, sc.initial_q(robot), sc.obstacles, o, backend="python")
        xdots = np.diff(run.ee_ref, axis=0, prepend=run.ee_ref[:1]) / sc.task.dt
        dim = len(AvoidanceSolver(robot, sc.task.kind, o, backend="python").rows)
        xd = np.zeros((len(run.q), dim))
        xd[:, : min(dim, 3)] = xdots[:, : min(dim, 3)]
        obstacles = [
            [
                Sphere(center=run.obstacle_pos[i, k], radius=ob.radius)
                for k, ob in enumerate(sc.obstacles)
            ]
            for i in range(len(run.q))
        ]
        out.append((name, robot, sc.task.kind, o, run.q, xd, obstacles, sc.obstacles, run.t))
    # the headline case: panda pose task, one sphere, the core's (paper) law
    sc = load_scenario(root + "panda_static_sphere.toml")
    robot = sc.load_robot()
    run = simulate(robot, sc.task, sc.initial_q(robot), sc.obstacles, sc.variants["after"])
    obs1 = [
        [Sphere(center=run.obstacle_pos[i, 0], radius=sc.obstacles[0].radius)]
        for i in range(len(run.q))
    ]
    out.append(
        (
            "panda_pose_1sphere_paperlaw",
            robot,
            "pose",
            SolverOptions(**PAPER_LAW, self_collision=False),
            run.q,
            np.zeros((len(run.q), 6)),
            obs1,
            sc.obstacles,
            run.t,
        )
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    print(
        f"{'case':28s} {'obstacles':10s} {'python µs':>10s} {'p99':>7s} {'core µs':>8s} "
        f"{'p99':>6s} {'ratio':>6s}"
    )
    for name, robot, task, o, qs, xds, obstacles, scenario_obs, ts in cases():
        held = ObstacleSet(scenario_obs)
        for how in ("set+t", "fresh list"):
            solvers = {
                "python": AvoidanceSolver(robot, task, o, backend="python"),
                "core": AvoidanceSolver(robot, task, o, backend="core"),
            }
            if solvers["core"].backend != "core":
                raise SystemExit(
                    f"{name}: the core does not run: {solvers['core'].fallback_reason}"
                )
            times = {k: [] for k in solvers}
            keys = list(solvers)
            n = len(qs)
            for r in range(args.rounds):
                i = r % n
                q, xd = qs[i], xds[i]
                obs, t = (held, float(ts[i])) if how == "set+t" else (obstacles[i], 0.0)
                rng.shuffle(keys)
                for k in keys:
                    s = solvers[k]
                    t0 = time.perf_counter_ns()
                    s.step(q, xd, obs, t)
                    times[k].append(time.perf_counter_ns() - t0)
            med = {k: np.median(v) / 1e3 for k, v in times.items()}
            p99 = {k: np.percentile(v, 99) / 1e3 for k, v in times.items()}
            print(
                f"{name:28s} {how:10s} {med['python']:10.1f} {p99['python']:7.1f} "
                f"{med['core']:8.1f} {p99['core']:6.1f} {med['python'] / med['core']:6.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
