"""Pinavoid against pink, pink + barrier and mink + collision limit, in one interleaved context.

The panda, a 6-D pose task, one sphere 15-25 mm from link 4; every call of every method
takes the next sample of the same recorded trajectory (:func:`~.scenes.arm_trajectory`).
Pinavoid runs three ways in the same context: the paper's law on the compiled core (the
law the core implements), the same law on the Python backend, and the default options
(continuous law, self-collision rows; the core runs them too). ``ratio_to_pinavoid`` is a
peer's median over the core-law row's, ``ratio_to_pinavoid_default`` over the
default-options row's. PlaCo needs pin 3.8, which cannot be imported beside the core built
against pin 4.1: with ``PINAVOID_PLACO_PYTHON`` naming a Python that has ``placo``, it runs
in a worker process called in lockstep from the same rounds (:mod:`~.peer_placo`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from ..robot import load_robot
from ..solver import AvoidanceSolver, SolverOptions
from .scenes import arm_trajectory, panda_scene
from .steps import CORE_LAW, solver_call
from .timing import FLOOR, interleaved, timer_floor


def _fastest(candidates: dict[str, Callable[[int], Any]], reps: int = 40) -> tuple[str, dict]:
    """The fastest QP solver among those that work, by interleaved median."""
    ok = {}
    for name, f in candidates.items():
        try:
            dq = f(0)
        except Exception:
            continue
        if dq is not None and np.all(np.isfinite(dq)):
            ok[name] = f
    if not ok:
        raise RuntimeError("no QP solver works")
    st = interleaved(ok, reps, warmup=5)
    best = min(st, key=lambda n: st[n]["median_us"])
    return best, {n: s["median_us"] for n, s in st.items()}


def bench_peers(reps: int) -> dict:
    """Every method on the panda pose task with one moving sphere, interleaved."""
    import qpsolvers

    robot = load_robot("panda")
    traj = arm_trajectory(robot)
    obstacles = panda_scene(robot, 1)
    n = len(traj.q)
    methods: dict[str, Callable[[int], Any]] = {}
    info: dict[str, dict] = {}
    for name, options, backend in (
        ("pinavoid", CORE_LAW, "core"),
        ("pinavoid/python", CORE_LAW, "python"),
        ("pinavoid/default", SolverOptions(), "core"),
    ):
        solver = AvoidanceSolver(robot, "pose", options, backend=backend)
        f = solver_call(solver, traj, obstacles)
        res = [f(k) for k in range(n)]
        methods[name] = f
        info[name] = {
            "law": "default options" if name.endswith("default") else "core law",
            "backend": solver.backend,
            "fallback_reason": solver.fallback_reason,
            "includes": "AvoidanceSolver.step: input checks, FK + Jacobians + screen + Coal "
            "distance + adaptive DLS (SVD) + null-space avoidance term + diagnostics records",
            "min_distance_m": res[0].diagnostics.clearance,
            "dq_finite": bool(all(np.all(np.isfinite(r.dq)) for r in res)),
        }
    wanted = [s for s in ("daqp", "quadprog", "proxqp") if s in qpsolvers.available_solvers]
    skipped: dict[str, str] = {}
    try:
        from .peer_pink import PinkPeer

        for barrier in (False, True):
            cands = {s: PinkPeer(robot, traj, barrier, s) for s in wanted}
            best, per_solver = _fastest(cands)
            name = "pink+barrier" if barrier else "pink"
            peer = cands[best]
            methods[name] = peer
            entry = {
                "solver": best,
                "solver_medians_us": per_solver,
                "includes": "sphere placement + Configuration.update (FK + Jacobians"
                + (" + computeDistances over 10 capsule-sphere pairs" if barrier else "")
                + ") + build_ik + QP (FrameTask + PostureTask"
                + (" + SelfCollisionBarrier" if barrier else "")
                + ")",
                "dq_finite": bool(all(np.all(np.isfinite(peer(k))) for k in range(n))),
            }
            if barrier:
                entry["min_distance_m"] = peer.min_distance(0)
            info[name] = entry
    except ImportError as exc:
        skipped["pink"] = str(exc)
    try:
        from .peer_mink import MinkPeer

        cands = {s: MinkPeer(robot, traj, s) for s in wanted}
        best, per_solver = _fastest(cands)
        peer = cands[best]
        methods["mink+collision"] = peer
        info["mink+collision"] = {
            "solver": best,
            "solver_medians_us": per_solver,
            "includes": "sphere geom_pos + Configuration.update (mj_kinematics + mj_comPos) + "
            "QP (FrameTask + PostureTask, ConfigurationLimit + CollisionAvoidanceLimit over 10 "
            "capsule-sphere geom pairs, broad phase + mj_geomDistance); note: mink skips "
            "parent-child body pairs, so the sphere (a world geom) is never checked against "
            "the first link",
            "model": "MJCF generated from the Pinocchio model and pinavoid's capsules",
            "min_distance_m": peer.min_distance(0),
            "dq_finite": bool(all(np.all(np.isfinite(peer(k))) for k in range(n))),
        }
    except ImportError as exc:
        skipped["mink"] = str(exc)
    placo = None
    python = os.environ.get("PINAVOID_PLACO_PYTHON")
    if not python:
        skipped["placo"] = (
            "needs pin 3.8 in its own environment: set PINAVOID_PLACO_PYTHON to a Python "
            "with placo installed"
        )
    else:
        from .peer_placo import PlacoPeer

        try:
            placo = PlacoPeer(robot, traj, python)
        except (OSError, RuntimeError, ValueError) as exc:
            skipped["placo"] = f"the worker did not start: {exc}"
        else:
            methods["placo"] = placo
            info["placo"] = {
                "solver": "placo",
                "includes": "state vector assignment + update_kinematics + KinematicsSolver."
                "solve (FrameTask + regularization, AvoidSelfCollisions constraint over 10 "
                "capsule-sphere pairs, velocity limits), timed inside its worker process "
                "(pin 3.8), called in lockstep from the same rounds",
                "python": python,
                "min_distance_m": placo.min_distance(0),
                "dq_finite": bool(all(np.isfinite(placo(k)) for k in range(n))),
            }
    try:
        st = interleaved({**methods, FLOOR: timer_floor()}, reps, seed=2)
    finally:
        if placo is not None:
            placo.close()
    floor = st.pop(FLOOR)
    base = st["pinavoid"]["median_us"]
    base_default = st["pinavoid/default"]["median_us"]
    rows = [
        {
            "method": name,
            **info[name],
            **st[name],
            "ratio_to_pinavoid": st[name]["median_us"] / base,
            "ratio_to_pinavoid_default": st[name]["median_us"] / base_default,
        }
        for name in methods
    ]
    return {
        "robot": "panda",
        "task": "pose",
        "obstacle": f"sphere r={traj.radius * 1e3:.0f} mm, 15-25 mm from link 4, moving with q",
        "samples": n,
        "rows": rows,
        "skipped": skipped,
        "floor": floor,
    }
