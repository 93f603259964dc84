"""What the p99 of the step is: the step's own variation, GC, the OS, or cold caches.

Three cases of ``pinavoid bench`` (3R core, panda core, panda Python) and its timer floor
(``zlib.crc32`` of 64 KiB) are timed in interleaved random rounds as the bench does; for
every call the script also records whether a garbage collection started during it
(``gc.callbacks``) and whether the thread was context-switched during it
(``getrusage(RUSAGE_THREAD)``, read outside the timed window). Then, per case: the warm cost
of each of the 200 recorded states (the minimum of 15 back-to-back calls: the step's own
variation) and the cost of a cold call (after touching 8 MB, outside the timed window).

    python benchmarks/step_tail.py [--rounds 3000] [--gc on|off|freeze]

``--gc off`` times the rounds with ``gc.disable()``, ``--gc freeze`` after ``gc.collect();
gc.freeze()`` (the objects of the setup moved out of the collector's generations).
"""

from __future__ import annotations

import argparse
import gc
import resource
import time

import numpy as np

from pinavoid.bench.steps import solver_call, step_cases
from pinavoid.bench.timing import timer_floor
from pinavoid.solver import AvoidanceSolver

CASES = ("3r_paper_obstacle/core", "panda_pose_1_spheres/core", "panda_pose_1_spheres/python")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3000)
    ap.add_argument("--gc", choices=("on", "off", "freeze"), default="on")
    a = ap.parse_args()
    methods = {}
    for c in step_cases((1,)):
        if c["name"] in CASES:
            s = AvoidanceSolver(c["robot"], c["task"], c["options"], backend=c["backend"])
            methods[c["name"]] = solver_call(s, c["traj"], c["obstacles"])
    methods["timer floor"] = timer_floor()
    names = list(methods)
    n_gc = [0]
    gc.callbacks.append(lambda phase, info: n_gc.__setitem__(0, n_gc[0] + (phase == "start")))

    def switches() -> int:
        r = resource.getrusage(resource.RUSAGE_THREAD)
        return r.ru_nvcsw + r.ru_nivcsw

    rng = np.random.default_rng(0)
    wall = {n: [] for n in names}
    gcs = {n: [] for n in names}
    sw = {n: [] for n in names}
    clock = time.perf_counter
    for k in range(20):
        for n in names:
            methods[n](k)
    if a.gc == "off":
        gc.disable()
    elif a.gc == "freeze":
        gc.collect()
        gc.freeze()
    for r in range(a.rounds):
        for j in rng.permutation(len(names)):
            n = names[j]
            g0, s0 = n_gc[0], switches()
            t0 = clock()
            methods[n](20 + r)
            w = (clock() - t0) * 1e6
            sw[n].append(switches() != s0)
            gcs[n].append(n_gc[0] != g0)
            wall[n].append(w)
    gc.enable()
    big = np.zeros(8 << 20, dtype=np.uint8)
    print(
        f"{a.rounds} interleaved rounds (gc {a.gc}); per case: median, p99 [µs], p99/median; share of the"
    )
    print("tail calls (> p99) with a GC / a context switch during them; warm per-state cost")
    print("(min of 15 back-to-back calls) median and max/median; cold call median [µs]")
    for n in names:
        w, g, s = np.array(wall[n]), np.array(gcs[n]), np.array(sw[n])
        med, p99 = np.median(w), np.percentile(w, 99)
        tail = w > p99
        f = methods[n]
        warm = np.array(
            [min(_timed(f, k) for _ in range(15)) for k in range(200)]
        )  # the 200 recorded states
        cold = []
        for k in range(100):
            big += 1  # evicts L1/L2 and most of L3
            cold.append(_timed(f, k))
        print(
            f"{n:<30s} {med:7.1f} {p99:7.1f} {p99 / med:5.2f}x | gc {g[tail].mean():.2f} "
            f"switch {s[tail].mean():.2f} | warm {np.median(warm):6.1f} "
            f"{warm.max() / np.median(warm):5.2f}x | cold {np.median(cold):7.1f}"
        )


def _timed(f, k: int) -> float:
    t0 = time.perf_counter()
    f(k)
    return (time.perf_counter() - t0) * 1e6


if __name__ == "__main__":
    main()
