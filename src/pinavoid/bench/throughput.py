"""The paper reproduction (every variant, no figures): its simulation, and the whole run, in process.

Two figures: the **simulation** (what issue 14 targets: "the reproduction's simulation
(without figures)"), the sum over every scenario variant of one
:func:`pinavoid.simulate.simulate` call (the solver's construction, the loop, the
recorded series and the run's summary) on the parsed scenarios and loaded robots, once on
the default (compiled) backend and once on ``backend="python"`` (the Python step, the
reference), interleaved run by run; and the **whole reproduction**,
``run_scenarios(paper_scenarios(), figures=False)``: parsing, robot loading, the
simulation, and writing the ``.npz`` files and ``summary.json``.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np


def _simulations(plan, backend: str) -> tuple[float, int]:
    """Wall seconds of every variant's ``simulate`` call on ``backend``, and the steps."""
    from ..simulate import simulate

    wall, steps = 0.0, 0
    for sc, robot, q0 in zip(plan.scenarios, plan.robots, plan.q0, strict=True):
        for opts in sc.variants.values():
            t0 = time.perf_counter()
            traj = simulate(robot, sc.task, q0, sc.obstacles, opts, backend=backend)
            wall += time.perf_counter() - t0
            steps += traj.meta["summary"]["samples"]
    return wall, steps


def bench_throughput(reps: int, python_reps: int = 1) -> dict:
    """The reproduction's simulation (core and Python backends) and the whole run.

    Args:
        reps: repetitions of the core simulation and of the whole run (medians).
        python_reps: repetitions of the Python-backend simulation (0: not measured).
    """
    from ..runner import plan_runs, run_scenarios
    from ..scenario import paper_scenarios

    with tempfile.TemporaryDirectory() as tmp:
        plan = plan_runs(paper_scenarios(), tmp, figures=False)
    core, python = [], []
    steps = 0
    for r in range(max(reps, python_reps)):  # core and python runs alternate
        if r < reps:
            w, steps = _simulations(plan, "core")
            core.append(w)
        if r < python_reps:
            w, _ = _simulations(plan, "python")
            python.append(w)
    walls, n_runs = [], 0
    for _ in range(reps):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            summary = run_scenarios(paper_scenarios(), tmp, figures=False, stream=None)
            walls.append(time.perf_counter() - t0)
        n_runs = sum(len(sc) for sc in summary["runs"].values())
    sim = float(np.median(core))
    sim_py = float(np.median(python)) if python else None
    return {
        "runs": n_runs,
        "steps": steps,
        "simulation_s_median": sim,
        "simulation_s_all": core,
        "simulation_us_per_step": sim / steps * 1e6,
        "simulation_python_s_median": sim_py,
        "simulation_python_s_all": python,
        "simulation_ratio": None if sim_py is None else sim / sim_py,
        "wall_s_median": float(np.median(walls)),
        "wall_s_all": walls,
        "us_per_step": float(np.median(walls)) / steps * 1e6,
        "reps": reps,
        "python_reps": python_reps,
        "includes": "simulation: simulate() per variant (solver build, loop, series, "
        "summary) on parsed scenarios and loaded robots; wall: run_scenarios (parsing + robot "
        "loading + simulation + .npz and summary.json writes)",
    }
