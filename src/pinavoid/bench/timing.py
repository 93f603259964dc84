"""Per-call timing: statistics and the interleaved, randomly ordered rounds."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def stats(samples_us: Sequence[float]) -> dict:
    """Median, p95, p99 [µs] and the repetition count of a list of timings."""
    a = np.asarray(samples_us, dtype=float)
    return {
        "median_us": float(np.median(a)),
        "p95_us": float(np.percentile(a, 95)),
        "p99_us": float(np.percentile(a, 99)),
        "reps": int(a.size),
    }


def interleaved(
    methods: dict[str, Callable[[int], Any]], reps: int, warmup: int = 20, seed: int = 0
) -> dict[str, dict]:
    """Time every method ``reps`` times, interleaved round by round in a random order.

    Round ``k`` calls every method once with the same input index ``k`` (each method
    takes the ``k``-th entry, modulo its length, of a recorded input sequence that is the
    same for every method), in an order drawn at random for that round, so machine phases
    and cache effects of the call order hit all methods alike. Warm-up rounds use the
    indices before the timed ones and are not recorded. A method with a true attribute
    ``self_timed`` (a peer in another process, timed there) returns its own time [µs],
    which is recorded instead of the wall time of the call.

    Args:
        methods: ``{name: f(k)}``.
        reps: timed rounds.
        warmup: untimed rounds first.
        seed: seed of the call order.

    Returns:
        ``{name: stats(...)}``.
    """
    names = list(methods)
    rng = np.random.default_rng(seed)
    for k in range(warmup):
        for name in names:
            methods[name](k)
    samples: dict[str, list[float]] = {n: [] for n in names}
    self_timed = {n: bool(getattr(methods[n], "self_timed", False)) for n in names}
    clock = time.perf_counter
    for r in range(reps):
        k = warmup + r
        for j in rng.permutation(len(names)):
            name = names[j]
            f = methods[name]
            t0 = clock()
            own = f(k)
            wall = (clock() - t0) * 1e6
            samples[name].append(own if self_timed[name] else wall)
    return {n: stats(s) for n, s in samples.items()}
