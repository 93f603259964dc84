"""The step cases: ``AvoidanceSolver.step`` (the public API) on every robot and backend.

Rows come in pairs that differ in one thing only (the backend, or self-collision on/off),
timed in one interleaved context, so their ratios are read from one run. The core
runs the paper's law (``SolverOptions(**PAPER_LAW, self_collision=False)``, the
"core law" rows) and the default options (the continuous law, self-collision rows for the
panda); ``solver.backend`` is recorded for every row.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..obstacles import ObstacleSet
from ..robot import load_robot
from ..solver import PAPER_LAW, AvoidanceSolver, SolverOptions
from .scenes import arm_trajectory, panda_scene, planar_trajectory
from .timing import FLOOR, interleaved, timer_floor

#: The law the core implements (the continuous default and self-collision rows run in Python).
CORE_LAW = SolverOptions(**PAPER_LAW, self_collision=False)
#: Obstacle counts from which a case is timed in the "heavy" context (fewer repetitions).
HEAVY = 300


def step_cases(sizes: Sequence[int]) -> list[dict]:
    """The step cases: robot, task, options, backend, trajectory and obstacles."""
    r3 = load_robot("planar_3r")
    panda = load_robot("panda")
    xarm = load_robot("xarm7")
    t3 = planar_trajectory(r3)
    tp = arm_trajectory(panda)
    tx = arm_trajectory(xarm)
    o3 = ObstacleSet([t3.moving_sphere()])
    cases = []
    for backend in ("core", "python"):
        cases.append(
            {"name": f"3r_paper_obstacle/{backend}", "robot": r3, "task": "planar",
             "options": CORE_LAW, "backend": backend, "traj": t3, "obstacles": o3,
             "law": "core law"}
        )  # fmt: skip
    for n in sizes:
        for backend in ("core", "python"):
            cases.append(
                {"name": f"panda_pose_{n}_spheres/{backend}", "robot": panda, "task": "pose",
                 "options": CORE_LAW, "backend": backend, "traj": tp,
                 "obstacles": panda_scene(panda, n), "law": "core law"}
            )  # fmt: skip
    # the default options (continuous law; self-collision rows on for the panda, which ships
    # an SRDF) and the same without the self rows: the pair gives the cost of the self rows
    for name, options in (
        ("panda_pose_1_spheres/default", SolverOptions()),
        ("panda_pose_1_spheres/default_noself", SolverOptions(self_collision=False)),
    ):
        cases.append(
            {"name": name, "robot": panda, "task": "pose", "options": options,
             "backend": "core", "traj": tp, "obstacles": panda_scene(panda, 1),
             "law": "default options"}
        )  # fmt: skip
    cases.append(
        {"name": "xarm7_position_1_sphere/core", "robot": xarm, "task": "position",
         "options": CORE_LAW, "backend": "core", "traj": tx,
         "obstacles": ObstacleSet([tx.moving_sphere()]), "law": "core law"}
    )  # fmt: skip
    return cases


def solver_call(solver: AvoidanceSolver, traj, obstacles: ObstacleSet):
    """``f(k)``: one public ``solver.step`` on sample ``k`` of ``traj``.

    The obstacles of sample ``k`` are ``traj.sensed_sets(obstacles)[k]`` (the scene with
    the moving sphere at its sensed position), built before timing.
    """
    sets = traj.sensed_sets(obstacles)
    qs = [np.ascontiguousarray(q) for q in traj.q]
    m = solver.task_dim
    xds = [np.ascontiguousarray(x[:m]) for x in traj.xdot]
    ts = [float(t) for t in traj.t]
    n = len(qs)
    step = solver.step

    def f(k: int):
        i = k % n
        return step(qs[i], xds[i], sets[i], ts[i])

    return f


def bench_steps(cases: list[dict], reps: int, floors: dict | None = None) -> list[dict]:
    """Per-call cost of every case, through ``AvoidanceSolver.step``.

    Cases below :data:`HEAVY` obstacles are interleaved together; the heavier ones (both
    backends) in a second context with fewer repetitions. Each context also times the
    :func:`~.timing.timer_floor` in its rounds; its statistics go to ``floors[context]``.
    """
    methods, meta = {}, {}
    for c in cases:
        solver = AvoidanceSolver(c["robot"], c["task"], c["options"], backend=c["backend"])
        f = solver_call(solver, c["traj"], c["obstacles"])
        results = [f(k) for k in range(len(c["traj"].q))]
        modes = [r.diagnostics.mode for r in results]
        methods[c["name"]] = f
        meta[c["name"]] = {
            "robot": c["robot"].name,
            "task": c["task"],
            "law": c["law"],
            "backend_requested": c["backend"],
            "backend": solver.backend,
            "fallback_reason": solver.fallback_reason,
            "nv": c["robot"].nv,
            "n_links": len(c["robot"].capsules),
            "n_obstacles": len(c["obstacles"]),
            "self_collision": solver.self_screen is not None,
            "avoiding_fraction": modes.count("avoiding") / len(modes),
            "min_clearance_m": float(min(r.diagnostics.clearance for r in results)),
            "dq_finite": bool(all(np.all(np.isfinite(r.dq)) for r in results)),
            "samples": len(results),
        }
    floors = {} if floors is None else floors
    heavy = [n for n in methods if meta[n]["n_obstacles"] >= HEAVY]
    light = {n: f for n, f in methods.items() if n not in heavy}
    out = interleaved({**light, FLOOR: timer_floor()}, reps)
    floors["light"] = out.pop(FLOOR)
    ctx = dict.fromkeys(out, "light")
    if heavy:
        hv = interleaved(
            {**{n: methods[n] for n in heavy}, FLOOR: timer_floor()}, max(reps // 5, 50), seed=1
        )
        floors["heavy"] = hv.pop(FLOOR)
        out.update(hv)
        ctx.update(dict.fromkeys(heavy, "heavy"))
    return [{"case": n, **meta[n], **out[n], "context": ctx[n]} for n in methods]


def ratio(step_rows: list[dict], slow: str, fast: str) -> float:
    """Median of case ``slow`` over that of case ``fast`` (both from the same context)."""
    by = {s["case"]: s for s in step_rows}
    if by[slow]["context"] != by[fast]["context"]:
        raise ValueError(f"{slow} and {fast} were timed in different contexts")
    return by[slow]["median_us"] / by[fast]["median_us"]


__all__ = ["CORE_LAW", "bench_steps", "ratio", "solver_call", "step_cases"]
