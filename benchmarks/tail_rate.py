"""How often this machine interrupts a call, as a function of the call's duration.

``zlib.crc32`` of 4 KiB to 256 KiB (a fixed amount of C work per size, no allocation) is timed
in interleaved random rounds; for each size the script prints the median, p99 / median, the
fraction of calls that took more than 10 µs (and 30 µs) longer than the median, and that
fraction divided by the median duration: the rate [1/s] of the events that lengthen a call.
If that rate is the same for every size, the events come from outside the call (timer ticks,
the hypervisor) and hit a call with a probability proportional to its duration: a call of
duration d is in that tail for a fraction ~rate x d of the calls, so its p99 is set by them
as soon as rate x d > 1 %.

    python benchmarks/tail_rate.py [--rounds 6000]
"""

from __future__ import annotations

import argparse
import time
import zlib

import numpy as np

SIZES = (4 << 10, 16 << 10, 32 << 10, 64 << 10, 128 << 10, 256 << 10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=6000)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    bufs = {s: memoryview(bytes(rng.integers(0, 256, s, dtype=np.uint8))) for s in SIZES}
    crc, clock = zlib.crc32, time.perf_counter
    wall = {s: [] for s in SIZES}
    for _ in range(a.rounds):
        for j in rng.permutation(len(SIZES)):
            s = SIZES[j]
            b = bufs[s]
            t0 = clock()
            crc(b)
            wall[s].append((clock() - t0) * 1e6)
    print("size      median µs  p99/median  >median+10µs  >median+30µs  rate [1/s]")
    for s in SIZES:
        t = np.array(wall[s])
        med = float(np.median(t))
        f10, f30 = float(np.mean(t > med + 10)), float(np.mean(t > med + 30))
        print(
            f"{s >> 10:4d} KiB  {med:9.1f}  {np.percentile(t, 99) / med:10.2f}  {f10:12.4f}"
            f"  {f30:12.4f}  {f10 / med * 1e6:10.0f}"
        )


if __name__ == "__main__":
    main()
