"""The paper reproduction (every variant, no figures), wall seconds, in process."""

from __future__ import annotations

import tempfile
import time

import numpy as np


def bench_throughput(reps: int) -> dict:
    """Wall seconds of ``run_scenarios(paper_scenarios(), figures=False)``, median of ``reps``."""
    from ..runner import run_scenarios
    from ..scenario import paper_scenarios

    walls, n_runs, steps = [], 0, 0
    for _ in range(reps):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = run_scenarios(paper_scenarios(), tmp, figures=False, stream=None)
            walls.append(time.perf_counter() - t0)
        runs = [r for sc in summary["runs"].values() for r in sc.values()]
        n_runs = len(runs)
        steps = sum(r["steps"] + 1 for r in runs)
    return {
        "runs": n_runs,
        "steps": steps,
        "wall_s_median": float(np.median(walls)),
        "wall_s_all": walls,
        "us_per_step": float(np.median(walls)) / steps * 1e6,
        "reps": reps,
        "includes": "robot loading + scenario parsing + simulation + summary.json and .npz writes",
    }
