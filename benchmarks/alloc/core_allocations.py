"""Count malloc/realloc calls inside the compiled step (after a warm-up), per option family.

    gcc -O2 -shared -fPIC benchmarks/alloc/count_malloc.c -o /tmp/libcount.so -ldl
    LD_PRELOAD=/tmp/libcount.so python benchmarks/alloc/core_allocations.py

Calls ``Core.step_fast_state`` directly (no Python-side wrapper; what it counts includes the
buffer-protocol reads of its arguments and the ``bytes`` it returns) on 400 random states with three spheres
near random links, with a previous state (time 10 ms earlier, a random executed velocity:
the acceleration limits apply where set); the warm-up pass creates the SVD of every row
count once. Then ``Core.min_distance`` (the screen alone) on 100 spheres.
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
    ("panda", "pose", SolverOptions(max_joint_acceleration=2.0, max_joint_speed=0.5)),
    ("xarm7", "position", SolverOptions(max_joint_acceleration=2.0, multi="all", d1=0.08)),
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
        states.append((q, rng.normal(size=len(s.rows)) * 0.1, pos, rng.normal(size=r.nv) * 0.3))
    oset = ObstacleSet([Sphere(center=p, radius=0.03) for p in states[0][2]])
    c._use(oset)
    dq = np.empty(r.nv)
    vel = np.zeros((3, 3))
    prev_vel = np.zeros((3, 3))
    step = c.core.step_fast_state
    modes = {}
    for q, xd, pos, v0 in states:  # warm-up: every row count meets its SVD once
        step(q, xd, pos, vel, 0.0, False, dq, v0, prev_vel, 0.01)
    lib.pa_start()
    for q, xd, pos, v0 in states:
        step(q, xd, pos, vel, 0.0, False, dq, v0, prev_vel, 0.01)
    n = lib.pa_stop()
    for q, xd, pos, v0 in states:
        m = int(np.frombuffer(step(q, xd, pos, vel, 0.0, False, dq, v0, prev_vel, 0.01))[4])
        modes[m] = modes.get(m, 0) + 1
    print(rname, task, "mallocs in", len(states), "steps:", n, "modes", modes)

# the screen alone: Core.min_distance on 100 spheres
r = pinavoid.load_robot("panda")
s = AvoidanceSolver(r, "position")
rng = np.random.default_rng(1)
oset = ObstacleSet([Sphere(center=p, radius=0.03) for p in rng.normal(size=(100, 3)) * 0.6])
s._core._use(oset)
lo, hi = r.position_limits
qs = [rng.uniform(lo, hi) for _ in range(400)]
pos = oset.positions(0.0)
for q in qs:
    s._core.core.min_distance(q, pos)
lib.pa_start()
for q in qs:
    s._core.core.min_distance(q, pos)
n = lib.pa_stop()
print("panda min_distance, 100 spheres: mallocs in", len(qs), "calls:", n)
