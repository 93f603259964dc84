"""The step's cost warm and cold: what a call pays when other work has evicted its caches.

For each row, per round (rows in random order): two untimed calls, a timed warm call, then
``--evict`` MiB of memory written (outside the timed window), then a timed cold call, on the
same recorded state. Rows: the public ``AvoidanceSolver.step`` (panda, one sphere, the core
law and the default options), the raw ``Core.step_fast`` call (arrays prepared), Pinocchio's
``computeJointJacobians`` through its Python binding, ``np.empty(7)`` and the timer floor
(``zlib.crc32`` of 64 KiB). Prints the medians [µs].

    python benchmarks/step_cold.py [--rounds 400] [--evict 32]
"""

from __future__ import annotations

import argparse
import time
import zlib

import numpy as np
import pinocchio as pin

from pinavoid.bench.steps import step_cases
from pinavoid.solver import AvoidanceSolver


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=400)
    ap.add_argument("--evict", type=int, default=32, help="MiB written between warm and cold")
    a = ap.parse_args()
    cases = {c["name"]: c for c in step_cases((1,))}
    c = cases["panda_pose_1_spheres/core"]
    s = AvoidanceSolver(c["robot"], c["task"], c["options"], backend="core")
    d = cases["panda_pose_1_spheres/default"]
    sd = AvoidanceSolver(d["robot"], d["task"], d["options"], backend="core")
    sets = c["traj"].sensed_sets(c["obstacles"])
    qs = [np.ascontiguousarray(q) for q in c["traj"].q]
    xs = [np.ascontiguousarray(x[:6]) for x in c["traj"].xdot]
    t = [float(v) for v in c["traj"].t]
    pos = [o.positions(ti) for o, ti in zip(sets, t, strict=True)]
    vel = [o.velocities(ti) for o, ti in zip(sets, t, strict=True)]
    s.step(qs[0], xs[0], sets[0], t[0])  # the core holds the obstacle shapes from here
    fast, dq = s._core.core.step_fast, np.empty(7)
    floor = memoryview(bytes(65536))
    rows = {
        "public step (core law)": lambda i: s.step(qs[i], xs[i], sets[i], t[i]),
        "public step (default options)": lambda i: sd.step(qs[i], xs[i], sets[i], t[i]),
        "raw Core.step_fast": lambda i: fast(qs[i], xs[i], pos[i], vel[i], 0.0, False, dq),
        "pin.computeJointJacobians": lambda i: pin.computeJointJacobians(s.model, s.data, qs[i]),
        "np.empty(7)": lambda i: np.empty(7),
        "timer floor (crc32 64 KiB)": lambda i: zlib.crc32(floor),
    }
    buf = np.zeros(a.evict << 17)
    names = list(rows)
    warm = {n: [] for n in names}
    cold = {n: [] for n in names}
    rng = np.random.default_rng(0)
    clock = time.perf_counter
    for r in range(a.rounds):
        i = r % len(qs)
        for j in rng.permutation(len(names)):
            n = names[j]
            f = rows[n]
            f(i)
            f(i)
            t0 = clock()
            f(i)
            warm[n].append((clock() - t0) * 1e6)
            buf += 1.0
            t0 = clock()
            f(i)
            cold[n].append((clock() - t0) * 1e6)
    print(f"{'row':32s} {'warm µs':>8s} {'cold µs':>8s}   (after writing {a.evict} MiB)")
    for n in names:
        print(f"{n:32s} {np.median(warm[n]):8.2f} {np.median(cold[n]):8.2f}")


if __name__ == "__main__":
    main()
