"""Per-call timing: statistics, the interleaved randomly ordered rounds, and the timer floor."""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

try:  # context switches of this thread (Linux): the OS taking the CPU during a call
    import resource

    _RUSAGE_THREAD = resource.RUSAGE_THREAD

    def _switches() -> int:
        r = resource.getrusage(_RUSAGE_THREAD)
        return r.ru_nvcsw + r.ru_nivcsw

except (ImportError, AttributeError):  # pragma: no cover - not Linux
    _switches = None

#: Bytes the timer floor checksums (a fixed amount of C work, ~15 µs here).
FLOOR_BYTES = 1 << 16
#: Name of the timer-floor method in an interleaved context.
FLOOR = "timer floor"


def timer_floor(n_bytes: int = FLOOR_BYTES) -> Callable[[int], Any]:
    """``f(k)``: a fixed-work C call, ``zlib.crc32`` of ``n_bytes`` preallocated bytes.

    Timed in the same rounds as the methods it sits beside, it shows what the machine
    adds to a call that does the same work every time (no Python objects, no allocation,
    a 64 KiB working set): its p99 / median is the floor of that ratio in that context.
    """
    buf = memoryview(bytes(np.random.default_rng(0).integers(0, 256, n_bytes, dtype=np.uint8)))
    crc = zlib.crc32

    def f(k: int) -> int:
        return crc(buf)

    return f


def stats(samples_us: Sequence[float], switched: Sequence[bool] | None = None) -> dict:
    """Median, p95, p99 [µs] and the repetition count of a list of timings.

    With ``switched`` (per call: the thread was context-switched during it), also the
    fraction of such calls and ``p99_quiet_us``, the p99 of the others.
    """
    a = np.asarray(samples_us, dtype=float)
    out = {
        "median_us": float(np.median(a)),
        "p95_us": float(np.percentile(a, 95)),
        "p99_us": float(np.percentile(a, 99)),
        "reps": int(a.size),
    }
    if switched is not None:
        s = np.asarray(switched, dtype=bool)
        out["switched_fraction"] = float(s.mean())
        quiet = a[~s]
        out["p99_quiet_us"] = float(np.percentile(quiet, 99)) if quiet.size else None
    return out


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
    which is recorded instead of the wall time of the call. On Linux the thread's context
    switches are read before and after every call, outside the timed window (the same
    for every method), so the statistics also say how many calls the OS interrupted.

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
    switched: dict[str, list[bool]] = {n: [] for n in names}
    self_timed = {n: bool(getattr(methods[n], "self_timed", False)) for n in names}
    clock = time.perf_counter
    sw = _switches if _switches is not None else (lambda: 0)
    for r in range(reps):
        k = warmup + r
        for j in rng.permutation(len(names)):
            name = names[j]
            f = methods[name]
            s0 = sw()
            t0 = clock()
            own = f(k)
            wall = (clock() - t0) * 1e6
            switched[name].append(sw() != s0)
            samples[name].append(own if self_timed[name] else wall)
    return {n: stats(s, switched[n] if _switches is not None else None) for n, s in samples.items()}
