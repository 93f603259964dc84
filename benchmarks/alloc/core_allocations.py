"""Count malloc/realloc calls inside the compiled step (after a warm-up), per option family.

    gcc -O2 -shared -fPIC benchmarks/alloc/count_malloc.c -o /tmp/libcount.so -ldl
    LD_PRELOAD=/tmp/libcount.so python benchmarks/alloc/core_allocations.py

Calls ``Core.step`` directly (no Python-side wrapper) on 400 random states with three spheres
near random links; the warm-up pass creates the SVD of every row count once.
"""

import ctypes
import os

import numpy as np

import pinavoid

lib = ctypes.CDLL(os.environ.get("PINAVOID_COUNT_MALLOC", "/tmp/libcount.so"))
lib.pa_stop.restype = ctypes.c_long
from pinavoid.obstacles import ObstacleSet, Sphere  # noqa: E402
from pinavoid.solver import AvoidanceSolver, SolverOptions  # noqa: E402

for rname, task, opts in [
    ("panda", "pose", SolverOptions()),
    ("panda", "pose", SolverOptions(multi="all", d1=0.08, d2=0.04)),
    ("xarm7", "position", SolverOptions(multi="all", d1=0.08, d2=0.04, safety_distance=0.02)),
    (
        "panda",
        "position",
        SolverOptions(
            joint_limit_margin=0.5, nullspace_reference="pinv", multi="all", gain_profile="smooth"
        ),
    ),
    (
        "panda",
        "pose",
        SolverOptions(
            safety_distance=0.01, method="pinv+avoid", gain_mapping="printed", max_joint_speed=0.3
        ),
    ),
    (
        "planar_3r",
        "planar",
        SolverOptions(
            multi="all",
            damping_law="quadratic",
            ns_damping_law="linear",
            obstacle_feedforward=False,
        ),
    ),
    ("xarm7", "pose", SolverOptions(method="pinv")),
    ("xarm7", "pose", SolverOptions(method="dls", joint_limit_margin=0.4)),
]:
    r = pinavoid.load_robot(rname)
    s = AvoidanceSolver(r, task, opts)
    c = s._core
    rng = np.random.default_rng(0)
    lo, hi = r.position_limits
    import pinocchio as pin

    states = []
    for _ in range(400):
        q = rng.uniform(lo, hi)
        pin.forwardKinematics(r.model, r.data, q)
        pin.updateFramePlacements(r.model, r.data)
        pos = np.array(
            [
                r.data.oMf[r.capsules[j].frame_id].translation + rng.normal(size=3) * 0.05
                for j in rng.integers(len(r.capsules), size=3)
            ]
        )
        states.append((q, rng.normal(size=len(s.rows)) * 0.1, pos))
    oset = ObstacleSet([Sphere(center=p, radius=0.03) for p in states[0][2]])
    c._use(oset)
    dq = np.empty(r.nv)
    vel = np.zeros((3, 3))
    modes = {}
    for q, xd, pos in states:  # warm-up: every row count meets its SVD once
        c.core.step(q, xd, pos, vel, dq, c.diag)
    lib.pa_start()
    for q, xd, pos in states:
        c.core.step(q, xd, pos, vel, dq, c.diag)
    n = lib.pa_stop()
    for q, xd, pos in states:
        c.core.step(q, xd, pos, vel, dq, c.diag)
        m = int(c.diag[4])
        modes[m] = modes.get(m, 0) + 1
    print(rname, task, "mallocs in", len(states), "steps:", n, "modes", modes)
