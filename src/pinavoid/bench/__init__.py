r"""``pinavoid bench``: the step through the public API against its peers, the screen, throughput.

Every figure is the median, p95 and p99 of per-call wall times [µs] with the number of
repetitions. The rules that make the comparisons fair (issue 14):

- methods compared with each other are timed in one process and one *context*: each
  round calls every method once, in an order drawn at random for that round
  (:func:`~.timing.interleaved`), and every ratio is read from one context;
- every call takes the next sample of a recorded trajectory (configuration, task velocity,
  position of the moving sphere: :mod:`~.scenes`), the same sequence for every method, so
  no cache keyed on q (pink's barrier has one) can skip work;
- every method runs through its public API (``AvoidanceSolver.step``, ``pink.solve_ik``,
  ``mink.solve_ik``);
- the distance baseline is Pinocchio's one-call C++ brute force
  (``pin.computeDistances`` over every link-obstacle pair).

Two laws are measured and labelled: the paper's law ("core law" rows) and the default
options (the continuous law with self-collision rows, "default options" rows); both run on
the compiled core where it implements them (``backend`` says which step ran).

Modules: :mod:`~.timing` (statistics, interleaving), :mod:`~.scenes` (scenes, trajectories),
:mod:`~.steps` (step cases), :mod:`~.peer_pink`, :mod:`~.peer_mink`, :mod:`~.peer_placo`
(peer adapters; ``placo_worker.py`` is PlaCo's side, run by PlaCo's own Python),
:mod:`~.peers` (the peer context), :mod:`~.baselines` (screen, C++ brute force, broad
phase), :mod:`~.throughput`, :mod:`~.report` (targets, table, plot).
"""

from __future__ import annotations

import json
import os
import platform
import sys
from typing import Any

from .peer_mink import panda_mjcf
from .report import format_report, plot, targets
from .scenes import arm_trajectory, panda_scene, planar_trajectory, sphere_near_link
from .timing import interleaved, stats

__all__ = [
    "arm_trajectory",
    "format_report",
    "interleaved",
    "machine",
    "main",
    "panda_mjcf",
    "panda_scene",
    "planar_trajectory",
    "plot",
    "run",
    "sphere_near_link",
    "stats",
    "targets",
]

#: Obstacle counts of the screen and scale cases.
SIZES_FULL = (1, 3, 10, 30, 100, 300, 1000)
SIZES_QUICK = (1, 10, 100, 1000)


def machine() -> dict:
    """What the figures were measured on."""
    import coal
    import numpy as np
    import pinocchio as pin

    info = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "numpy": np.__version__,
        "pinocchio": pin.__version__,
        "coal": getattr(coal, "__version__", "?"),
    }
    for mod in ("pink", "mink", "mujoco", "qpsolvers", "daqp", "quadprog", "proxsuite"):
        try:
            m = __import__(mod)
            info[mod] = getattr(m, "__version__", "installed")
        except ImportError:
            info[mod] = None
    return info


def run(quick: bool = False, peers: bool = True) -> dict:
    """Run every case and return the results (what ``--json`` writes)."""
    from .baselines import bench_screen
    from .peers import bench_peers
    from .steps import bench_steps, ratio, step_cases
    from .throughput import bench_throughput

    reps = 300 if quick else 3000
    out: dict[str, Any] = {"machine": machine(), "quick": quick}
    floors: dict = {}
    out["step"] = bench_steps(step_cases((1, 10, 100, 1000)), reps, floors)
    out["floor"] = floors
    out["self_collision_ratio"] = ratio(
        out["step"], "panda_pose_1_spheres/default", "panda_pose_1_spheres/default_noself"
    )
    out["peers"] = bench_peers(reps // 2 if quick else 3000) if peers else None
    out["screen"] = bench_screen(SIZES_QUICK if quick else SIZES_FULL, 200 if quick else 2000)
    out["throughput"] = bench_throughput(1 if quick else 3, 0 if quick else 1)
    out["targets"] = targets(out)
    return out


def main(args) -> int:
    """Entry point of ``pinavoid bench`` (args: ``quick``, ``json``, ``plot``, ``no_peers``)."""
    from .._io import check_target, write_text

    for target in (args.json, args.plot):
        if target:
            check_target(target)  # a bad output path fails before the benchmark, not after
    r = run(quick=bool(args.quick), peers=not bool(args.no_peers))
    print(format_report(r))
    if args.json:
        write_text(args.json, json.dumps(r, indent=1, default=float))
    if args.plot:
        plot(r, args.plot)
    return 0
