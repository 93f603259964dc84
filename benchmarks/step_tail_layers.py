"""How much of the step's p99 is the C++ call and how much the Python layer around it.

The panda pose step with one sphere (the bench's ``panda_pose_1_spheres/core`` case) is timed
twice in the same interleaved random rounds: through the public ``AvoidanceSolver.step`` and as
the raw ``Core.step_fast`` call on preallocated arrays (positions and velocities of every
recorded sample computed before timing), beside two Python-backend rows (the working sets that
evict caches in ``pinavoid bench``) and the timer floor (``zlib.crc32`` of 64 KiB)::

    python benchmarks/step_tail_layers.py [--rounds 3000]

Prints median, p99 and p99 / median per row.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pinavoid.bench.steps import solver_call, step_cases
from pinavoid.bench.timing import timer_floor
from pinavoid.solver import AvoidanceSolver

ROWS = ("panda_pose_1_spheres/core", "panda_pose_1_spheres/python", "3r_paper_obstacle/python")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3000)
    a = ap.parse_args()
    cases = {c["name"]: c for c in step_cases((1,))}
    methods = {}
    for name in ROWS:
        c = cases[name]
        s = AvoidanceSolver(c["robot"], c["task"], c["options"], backend=c["backend"])
        methods[name] = solver_call(s, c["traj"], c["obstacles"])
        if c["backend"] != "core":
            continue
        core, traj = s._core, c["traj"]
        sets = traj.sensed_sets(c["obstacles"])
        core._use(sets[0])  # the same shapes in every sample: only the positions change
        qs = [np.ascontiguousarray(q) for q in traj.q]
        xds = [np.ascontiguousarray(x[: s.task_dim]) for x in traj.xdot]
        pos = [
            np.ascontiguousarray(o.positions(float(t))) for o, t in zip(sets, traj.t, strict=True)
        ]
        vel = [
            np.ascontiguousarray(o.velocities(float(t))) for o, t in zip(sets, traj.t, strict=True)
        ]
        dq = np.empty(s.robot.nv)

        def raw(k, core=core, qs=qs, xds=xds, pos=pos, vel=vel, dq=dq):
            i = k % len(qs)
            return core.core.step_fast(qs[i], xds[i], pos[i], vel[i], 0.0, False, dq)

        methods["raw Core.step_fast"] = raw
    methods["timer floor"] = timer_floor()
    names = list(methods)
    rng = np.random.default_rng(1)
    wall = {n: [] for n in names}
    for k in range(20):
        for n in names:
            methods[n](k)
    clock = time.perf_counter
    for r in range(a.rounds):
        for j in rng.permutation(len(names)):
            n = names[j]
            t0 = clock()
            methods[n](20 + r)
            wall[n].append((clock() - t0) * 1e6)
    for n in names:
        w = np.array(wall[n])
        med, p99 = np.median(w), np.percentile(w, 99)
        print(f"{n:30s} median {med:8.1f} µs  p99 {p99:8.1f} µs  p99/median {p99 / med:5.2f}")


if __name__ == "__main__":
    main()
