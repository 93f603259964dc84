r"""``pinavoid bench``: step latency, the distance screen, peers side by side, throughput.

Every figure is the median, p95 and p99 of per-call wall times [µs] with the number of
repetitions. Methods compared with each other are timed in the same process and
*interleaved* (A B C A B C ..., the order rotated every round), because these machines
switch between a fast and a slow phase for minutes at a time; the ratios between
interleaved methods are what to read.

Cases:

1. **step**: :meth:`AvoidanceSolver._step` (kinematics + screen + Coal distances +
   adaptive DLS + null-space term) on the planar 3R with the paper's obstacle, the
   panda with a 6-D task and 1, 10, 100, 1000 spheres, the xarm7 with a 3-D task.
2. **peers** (panda, 6-D task, one sphere near its fourth link, same configuration):
   pink's ``solve_ik`` (FrameTask + PostureTask), pink with a ``SelfCollisionBarrier``
   on link-capsule/sphere pairs (the sphere as a world-fixed object of its collision
   model), and mink's ``solve_ik`` with ``CollisionAvoidanceLimit`` on a MuJoCo model
   generated from the same Pinocchio model and capsules (so the three see the same
   kinematics and the same geometry).
3. **screen**: the exact minimum distance over all link-obstacle pairs by the link-frame
   screen (branch and bound), by brute-force Coal over all pairs, and by Coal's
   ``DynamicAABBTreeCollisionManager``; plus the activation-distance query
   (:meth:`DistanceScreen.compute`) against brute force within the same distance.
4. **throughput**: the paper reproduction (all variants, no figures), wall seconds.
"""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from .distance import DistanceScreen
from .obstacles import ObstacleSet, Sphere
from .robot import Robot, load_robot
from .solver import AvoidanceSolver, SolverOptions

__all__ = ["interleaved", "main", "run", "stats"]

#: Obstacle counts of the screen and scale cases.
SIZES_FULL = (1, 3, 10, 30, 100, 300, 1000)
SIZES_QUICK = (1, 10, 100, 1000)
DT = 1e-3  #: peers' integration step [s]
WITHIN = 0.03  #: activation distance used by the screen case [m] (the solver's d1)


# --------------------------------------------------------------------------- timing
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
    methods: dict[str, Callable[[], Any]], reps: int, warmup: int = 20
) -> dict[str, dict]:
    """Time every method ``reps`` times, interleaved round by round.

    Each round calls every method once, in an order rotated by one each round, so slow
    and fast machine phases hit all methods alike.

    Returns:
        ``{name: stats(...)}``.
    """
    names = list(methods)
    for _ in range(warmup):
        for name in names:
            methods[name]()
    samples: dict[str, list[float]] = {n: [] for n in names}
    clock = time.perf_counter
    for r in range(reps):
        shift = r % len(names)
        for name in names[shift:] + names[:shift]:
            f = methods[name]
            t0 = clock()
            f()
            samples[name].append((clock() - t0) * 1e6)
    return {n: stats(s) for n, s in samples.items()}


# --------------------------------------------------------------------------- scenes
def _clearance(robot: Robot, q: np.ndarray, sphere: Sphere) -> float:
    """Exact distance from ``sphere`` to the closest link capsule at ``q`` [m]."""
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    pair, _ = DistanceScreen(robot).closest(data, ObstacleSet([sphere]), 0.0)
    return pair.distance


def sphere_near_link(robot: Robot, q: np.ndarray, link_index: int, gap: float, radius: float):
    """A sphere beside capsule ``link_index`` at ``q``, ``gap`` [m] from the closest link.

    Tried on the four sides of the capsule (its frame's x and y axes); the side whose
    sphere keeps the largest clearance from every link wins, and the offset is then
    corrected so that the clearance is ``gap`` (capsules of neighbouring links overlap,
    so the link the sphere is closest to may be a neighbour).
    """
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    cap = robot.capsules[link_index]
    M = data.oMi[cap.joint_id]
    R = M.rotation @ cap.rotation_in_joint
    c = M.rotation @ cap.center_in_joint + M.translation
    best = None
    for side in (R[:, 0], -R[:, 0], R[:, 1], -R[:, 1]):
        s = Sphere(c + side * (cap.radius + radius + gap), radius)
        d = _clearance(robot, q, s)
        if best is None or d > best[0]:
            best = (d, side)
    _, side = best
    offset = cap.radius + radius + gap
    for _ in range(30):  # push out until the clearance is gap (within 0.1 mm)
        s = Sphere(c + side * offset, radius, name="near")
        d = _clearance(robot, q, s)
        if abs(d - gap) < 1e-4:
            break
        offset += gap - d
    return s


@functools.lru_cache(maxsize=16)
def panda_scene(robot: Robot, n: int, seed: int = 0) -> ObstacleSet:
    """The panda scene: one sphere 20 mm from the arm near link 4, then ``n - 1`` random ones.

    The random spheres (radius 20 mm, uniform in a 1.6 x 1.6 x 1.2 m box) are kept only
    if they clear the arm by 5 mm: the scene is collision-free, so every method's minimum
    distance is a true distance (Coal's broad phase stops at the first penetration).
    """
    rng = np.random.default_rng(seed)
    near = sphere_near_link(robot, robot.q0, 3, 0.02, 0.05)
    screen = DistanceScreen(robot)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.q0)
    centers, rotations = screen.link_frames(data)
    radius = 0.02
    kept = np.zeros((0, 3))
    while len(kept) < n - 1:
        cand = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.2], size=(max(2 * n, 16), 3))
        # for spheres the point-to-segment bound is the exact distance
        lb = screen.lower_bounds(
            screen.obstacle_in_link(centers, rotations, cand), np.full(len(cand), radius)
        )
        kept = np.vstack([kept, cand[lb.min(axis=0) > 0.005]])
    rest = [Sphere(p, radius, name=f"s{i}") for i, p in enumerate(kept[: n - 1])]
    return ObstacleSet([near, *rest])


def step_cases(sizes: Sequence[int]) -> list[dict]:
    """The step-latency cases: robot, task, configuration, command and obstacles."""
    r3 = load_robot("planar_3r")
    panda = load_robot("panda")
    xarm = load_robot("xarm7")
    cases = [
        {
            "name": "3r_paper_obstacle",
            "robot": r3,
            "task": "planar",
            "q": np.deg2rad([60.0, -60.0, -120.0]),
            "xdot": np.array([0.0, -0.03]),
            "obstacles": ObstacleSet([Sphere([0.085, 0.05, 0.0], 0.04)]),
        }
    ]
    for n in sizes:
        cases.append(
            {
                "name": f"panda_pose_{n}_spheres",
                "robot": panda,
                "task": "pose",
                "q": panda.q0.copy(),
                "xdot": np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1]),
                "obstacles": panda_scene(panda, n),
                "n_obstacles": n,
            }
        )
    # the same panda case with self-collision avoidance switched off (on is the default
    # for the panda, which ships an SRDF): the pair gives the cost of the self rows as a ratio
    cases.append(
        {
            **cases[1],
            "name": "panda_pose_1_spheres_noself",
            "options": SolverOptions(self_collision=False),
        }
    )
    cases.append(
        {
            "name": "xarm7_position_1_sphere",
            "robot": xarm,
            "task": "position",
            "q": xarm.q0.copy(),
            "xdot": np.array([0.05, 0.0, 0.0]),
            "obstacles": ObstacleSet([sphere_near_link(xarm, xarm.q0, 3, 0.02, 0.05)]),
        }
    )
    return cases


# --------------------------------------------------------------------------- case 1
def bench_steps(cases: list[dict], reps: int) -> list[dict]:
    """Step latency of every case (cases interleaved with each other)."""
    methods, meta = {}, {}
    for c in cases:
        solver = AvoidanceSolver(c["robot"], c["task"], c.get("options"))
        res = solver._step(c["q"], c["xdot"], c["obstacles"], 0.0)
        methods[c["name"]] = lambda s=solver, c=c: s._step(c["q"], c["xdot"], c["obstacles"], 0.0)
        meta[c["name"]] = {
            "robot": c["robot"].name,
            "task": c["task"],
            "nv": c["robot"].nv,
            "n_links": len(c["robot"].capsules),
            "n_obstacles": len(c["obstacles"]),
            "mode": res.diagnostics.mode,
            "self_collision": solver.self_screen is not None,
            "clearance_m": res.diagnostics.clearance,
            "dq_finite": bool(np.all(np.isfinite(res.dq))),
        }
    # the 1000-obstacle case costs ~10x the others: give it fewer repetitions
    heavy = {n for n in methods if meta[n]["n_obstacles"] >= 300}
    light = {n: f for n, f in methods.items() if n not in heavy}
    out = interleaved(light, reps)
    if heavy:
        out.update(interleaved({n: methods[n] for n in heavy}, max(reps // 5, 50)))
    return [{"case": n, **meta[n], **out[n]} for n in methods]


# --------------------------------------------------------------------------- case 2
def _pink_problem(robot: Robot, obstacle: Sphere, barrier: bool):
    """Pink on a copy of the model (pink sets attributes on the Model it is given)."""
    import pink
    from pink.tasks import FrameTask, PostureTask

    model = pin.Model(robot.model)
    data = model.createData()
    collision_model = collision_data = None
    barriers = []
    if barrier:
        collision_model = pin.GeometryModel()
        ids = []
        for cap in robot.capsules:
            ids.append(
                collision_model.addGeometryObject(
                    pin.GeometryObject(
                        f"{cap.link}_capsule",
                        cap.joint_id,
                        pin.SE3(cap.rotation_in_joint, cap.center_in_joint),
                        coal.Capsule(cap.radius, 2 * cap.half_length),
                    )
                )
            )
        sid = collision_model.addGeometryObject(
            pin.GeometryObject(
                "obstacle", 0, pin.SE3(np.eye(3), obstacle.position()), obstacle.geometry
            )
        )
        for i in ids:
            collision_model.addCollisionPair(pin.CollisionPair(i, sid))
        collision_data = pin.GeometryData(collision_model)
        barriers.append(
            pink.barriers.SelfCollisionBarrier(
                n_collision_pairs=len(ids), gain=1.0, safe_displacement_gain=1.0, d_min=0.0
            )
        )
    q = robot.q0.copy()
    configuration = pink.Configuration(
        model, data, q, collision_model=collision_model, collision_data=collision_data
    )
    frame_task = FrameTask(robot.ee_frame, position_cost=1.0, orientation_cost=1.0)
    target = configuration.get_transform_frame_to_world(robot.ee_frame).copy()
    target.translation = target.translation + np.array([0.01, 0.0, 0.0])
    frame_task.set_target(target)
    posture_task = PostureTask(cost=1e-3)
    posture_task.set_target(q)
    return configuration, [frame_task, posture_task], barriers, q


def _pink_step(configuration, tasks, barriers, q, solver: str):
    import pink

    configuration.update(q)
    return pink.solve_ik(configuration, tasks, DT, solver=solver, barriers=barriers or None)


def panda_mjcf(robot: Robot, obstacle: Sphere) -> str:
    """MJCF of ``robot``'s kinematic tree with its link capsules and a world sphere.

    Built from the Pinocchio model (joint placements, axes, limits) and the capsules, so
    MuJoCo sees the same kinematics and the same collision geometry as pinavoid. (The
    example-robot-data URDF itself does not load in MuJoCo: ``package://`` mesh paths and
    COLLADA visual meshes.)
    """
    model = robot.model
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)
    ee = model.frames[robot.ee_frame_id]

    def vec(v):
        return " ".join(f"{x:.17g}" for x in v)

    def quat(R):
        x, y, z, w = pin.Quaternion(R).coeffs()
        return vec([w, x, y, z])

    def body(j: int, indent: str) -> str:
        M = model.jointPlacements[j]
        kind = model.joints[j].shortname()
        axes = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}
        if kind.startswith("JointModelR") and kind[-1] in axes:
            jtype, axis = "hinge", axes[kind[-1]]
        elif kind.startswith("JointModelP") and kind[-1] in axes:
            jtype, axis = "slide", axes[kind[-1]]
        else:
            raise ValueError(f"joint type {kind} not handled by the MJCF export")
        iq = model.joints[j].idx_q
        lo, hi = model.lowerPositionLimit[iq], model.upperPositionLimit[iq]
        lines = [
            f'{indent}<body name="{model.names[j]}" pos="{vec(M.translation)}" '
            f'quat="{quat(M.rotation)}">',
            f'{indent}  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-3 1e-3 1e-3"/>',
            f'{indent}  <joint name="{model.names[j]}" type="{jtype}" axis="{vec(axis)}" '
            f'range="{lo:.17g} {hi:.17g}" limited="true"/>',
        ]
        for i, cap in enumerate(robot.capsules):
            if cap.joint_id != j:
                continue
            a, b = cap.endpoints_in_joint()
            if cap.half_length > 1e-9:
                lines.append(
                    f'{indent}  <geom name="cap{i}" type="capsule" size="{cap.radius:.17g}" '
                    f'fromto="{vec(a)} {vec(b)}"/>'
                )
            else:
                lines.append(
                    f'{indent}  <geom name="cap{i}" type="sphere" size="{cap.radius:.17g}" '
                    f'pos="{vec(a)}"/>'
                )
        if ee.parentJoint == j:
            lines.append(
                f'{indent}  <site name="ee" pos="{vec(ee.placement.translation)}" '
                f'quat="{quat(ee.placement.rotation)}"/>'
            )
        for c in children.get(j, []):
            lines.append(body(c, indent + "  "))
        lines.append(f"{indent}</body>")
        return "\n".join(lines)

    tree = "\n".join(body(c, "    ") for c in children.get(0, []))
    return f"""<mujoco model="{robot.name}">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <geom name="obstacle" type="sphere" size="{obstacle.radius:.17g}" pos="{vec(obstacle.position())}"/>
{tree}
  </worldbody>
</mujoco>"""


def _mink_problem(robot: Robot, obstacle: Sphere):
    import mink
    import mujoco

    mjmodel = mujoco.MjModel.from_xml_string(panda_mjcf(robot, obstacle))
    configuration = mink.Configuration(mjmodel)
    q = robot.q0.copy()
    configuration.update(q)
    frame_task = mink.FrameTask("ee", "site", position_cost=1.0, orientation_cost=1.0)
    T0 = configuration.get_transform_frame_to_world("ee", "site")
    frame_task.set_target(mink.SE3.from_translation(np.array([0.01, 0.0, 0.0])) @ T0)
    posture_task = mink.PostureTask(mjmodel, cost=1e-3)
    posture_task.set_target(q)
    caps = [f"cap{i}" for i in range(len(robot.capsules))]
    limits = [
        mink.ConfigurationLimit(mjmodel),
        mink.CollisionAvoidanceLimit(
            mjmodel,
            geom_pairs=[(caps, ["obstacle"])],
            minimum_distance_from_collisions=0.0,
            collision_detection_distance=WITHIN,
        ),
    ]
    return mjmodel, configuration, [frame_task, posture_task], limits, q


def _mink_step(configuration, tasks, limits, q, solver: str):
    import mink

    configuration.update(q)
    return mink.solve_ik(configuration, tasks, DT, solver=solver, damping=1e-12, limits=limits)


def _mujoco_min_distance(mjmodel, configuration, n_caps: int) -> float:
    """Minimum capsule-sphere distance as MuJoCo computes it (mj_geomDistance)."""
    import mujoco

    sid = mujoco.mj_name2id(mjmodel, mujoco.mjtObj.mjOBJ_GEOM, "obstacle")
    best = math.inf
    for i in range(n_caps):
        gid = mujoco.mj_name2id(mjmodel, mujoco.mjtObj.mjOBJ_GEOM, f"cap{i}")
        best = min(best, mujoco.mj_geomDistance(mjmodel, configuration.data, gid, sid, 1.0, None))
    return float(best)


def _fastest(candidates: dict[str, Callable[[], Any]], reps: int = 40) -> tuple[str, dict]:
    """The fastest QP solver among those that work, by interleaved median."""
    ok = {}
    for name, f in candidates.items():
        try:
            dq = f()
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
    """Pinavoid vs pink, pink + barrier and mink + collision limit on the panda, interleaved."""
    import qpsolvers

    robot = load_robot("panda")
    obstacles = panda_scene(robot, 1)
    sphere = obstacles[0]
    q = robot.q0.copy()
    xdot = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1])
    solver = AvoidanceSolver(robot, "pose")
    ours = solver._step(q, xdot, obstacles, 0.0)
    methods: dict[str, Callable[[], Any]] = {
        "pinavoid": lambda: solver._step(q, xdot, obstacles, 0.0)
    }
    info: dict[str, dict] = {
        "pinavoid": {
            "includes": "FK + Jacobians + screen + Coal distance + adaptive DLS (SVD) + "
            "null-space avoidance term",
            "min_distance_m": ours.diagnostics.clearance,
            "dq_finite": bool(np.all(np.isfinite(ours.dq))),
        }
    }
    wanted = [s for s in ("daqp", "quadprog", "proxqp") if s in qpsolvers.available_solvers]
    skipped = {}
    try:
        import pink  # noqa: F401

        for barrier in (False, True):
            cfg, tasks, barriers, q_p = _pink_problem(robot, sphere, barrier)
            cands = {
                s: (lambda s=s, c=cfg, t=tasks, b=barriers, q=q_p: _pink_step(c, t, b, q, s))
                for s in wanted
            }
            best, per_solver = _fastest(cands)
            name = "pink+barrier" if barrier else "pink"
            methods[name] = cands[best]
            dq = cands[best]()
            entry = {
                "solver": best,
                "solver_medians_us": per_solver,
                "includes": "Configuration.update (FK + Jacobians"
                + (" + computeDistances over 10 capsule-sphere pairs" if barrier else "")
                + ") + build_ik + QP (FrameTask + PostureTask"
                + (" + SelfCollisionBarrier" if barrier else "")
                + ")",
                "dq_finite": bool(np.all(np.isfinite(dq))),
            }
            if barrier:
                entry["min_distance_m"] = float(
                    min(r.min_distance for r in cfg.collision_data.distanceResults)
                )
            info[name] = entry
    except ImportError as exc:
        skipped["pink"] = str(exc)
    try:
        import mink  # noqa: F401

        mjmodel, cfg, tasks, limits, q_m = _mink_problem(robot, sphere)
        cands = {s: (lambda s=s: _mink_step(cfg, tasks, limits, q_m, s)) for s in wanted}
        best, per_solver = _fastest(cands)
        methods["mink+collision"] = cands[best]
        dq = cands[best]()
        info["mink+collision"] = {
            "solver": best,
            "solver_medians_us": per_solver,
            "includes": "Configuration.update (mj_kinematics + mj_comPos) + QP (FrameTask + "
            "PostureTask, ConfigurationLimit + CollisionAvoidanceLimit over 10 "
            "capsule-sphere geom pairs, broad phase + mj_geomDistance); note: mink skips "
            "parent-child body pairs, so the sphere (a world geom) is never checked against "
            "the first link",
            "model": "MJCF generated from the Pinocchio model and pinavoid's capsules",
            "min_distance_m": _mujoco_min_distance(mjmodel, cfg, len(robot.capsules)),
            "dq_finite": bool(np.all(np.isfinite(dq))),
        }
    except ImportError as exc:
        skipped["mink"] = str(exc)
    st = interleaved(methods, reps)
    base = st["pinavoid"]["median_us"]
    rows = []
    for name in methods:
        rows.append(
            {
                "method": name,
                **info[name],
                **st[name],
                "ratio_to_pinavoid": st[name]["median_us"] / base,
            }
        )
    return {
        "robot": "panda",
        "task": "pose",
        "obstacle": "sphere r=50 mm, 20 mm from link 4",
        "rows": rows,
        "skipped": skipped,
    }


# --------------------------------------------------------------------------- case 3
class _BroadPhase:
    """Coal's dynamic AABB tree: obstacles registered once, the link capsules updated per query."""

    def __init__(self, screen: DistanceScreen, obstacles: ObstacleSet):
        self.screen = screen
        pos = obstacles.positions(0.0)
        self.obstacle_objects = [
            coal.CollisionObject(g, coal.Transform3s(R, p))
            for g, R, p in zip(obstacles.geometries, obstacles.rotations, pos, strict=True)
        ]
        self.obstacle_manager = coal.DynamicAABBTreeCollisionManager()
        self.obstacle_manager.registerObjects(self.obstacle_objects)
        self.obstacle_manager.setup()
        self.link_objects = [
            coal.CollisionObject(coal.Capsule(c.radius, 2 * c.half_length), coal.Transform3s())
            for c in screen.robot.capsules
        ]
        self.link_manager = coal.DynamicAABBTreeCollisionManager()
        self.link_manager.registerObjects(self.link_objects)
        self.link_manager.setup()
        self._T = coal.Transform3s()

    def min_distance(self, data: pin.Data) -> float:
        centers, rotations = self.screen.link_frames(data)
        T = self._T
        for obj, c, R in zip(self.link_objects, centers, rotations, strict=True):
            T.setRotation(R)
            T.setTranslation(c)
            obj.setTransform(T)
            obj.computeAABB()
        self.link_manager.update()
        # Coal 3.0 caveat: the default callback shares one DistanceResult across pairs
        # and the specialised shape-shape distances (sphere-capsule among them) overwrite
        # its min_distance unconditionally, so with many objects the manager can return
        # the last pair evaluated rather than the closest (coal-library/coal PR #885).
        # A Python callback cannot be substituted (the base class is not constructible
        # from Python and DistanceCallBackDefault's distance() is not overridable).
        cb = coal.DistanceCallBackDefault()
        self.link_manager.distance(self.obstacle_manager, cb)
        return float(cb.data.result.min_distance)


def _brute_min(screen: DistanceScreen, data: pin.Data, obstacles: ObstacleSet) -> tuple[float, int]:
    """Coal over every pair, no screen (same placement code as the screen)."""
    centers, rotations = screen.link_frames(data)
    pos = obstacles.positions(0.0)
    best, calls = math.inf, 0
    for li in range(screen.n_links):
        c, R = centers[li], rotations[li]
        for k in range(len(obstacles)):
            best = min(best, screen.narrow_distance(data, li, obstacles, k, c, R, pos[k]))
            calls += 1
    return best, calls


def _brute_within(screen, data, obstacles, within) -> tuple[int, int]:
    centers, rotations = screen.link_frames(data)
    pos = obstacles.positions(0.0)
    n_in = 0
    for li in range(screen.n_links):
        c, R = centers[li], rotations[li]
        for k in range(len(obstacles)):
            n_in += screen.narrow_distance(data, li, obstacles, k, c, R, pos[k]) <= within
    return n_in, screen.n_links * len(obstacles)


def bench_screen(sizes: Sequence[int], reps: int) -> list[dict]:
    """Screen vs brute force vs Coal's broad phase, for every obstacle count."""
    robot = load_robot("panda")
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.q0)
    pin.updateFramePlacements(robot.model, data)
    screen = DistanceScreen(robot)
    rows = []
    for n in sizes:
        obs = panda_scene(robot, n)
        bp = _BroadPhase(screen, obs)
        pair, calls = screen.closest(data, obs, 0.0)
        report = screen.compute(data, obs, 0.0, WITHIN)
        d_brute, brute_calls = _brute_min(screen, data, obs)
        n_in, _ = _brute_within(screen, data, obs, WITHIN)
        d_bp = bp.min_distance(data)
        r = max(reps // max(1, n // 30), 30)
        st = interleaved(
            {
                "screen_min": lambda o=obs: screen.closest(data, o, 0.0),
                "brute_min": lambda o=obs: _brute_min(screen, data, o),
                "broadphase_min": lambda b=bp: b.min_distance(data),
                "screen_within": lambda o=obs: screen.compute(data, o, 0.0, WITHIN),
                "brute_within": lambda o=obs: _brute_within(screen, data, o, WITHIN),
            },
            r,
            warmup=3,
        )
        rows.append(
            {
                "n_obstacles": n,
                "n_pairs": screen.n_links * n,
                "min_distance_m": {
                    "screen": pair.distance,
                    "brute_force": d_brute,
                    "broadphase": d_bp,
                },
                "narrow_calls": {
                    "screen_min": calls,
                    "brute_min": brute_calls,
                    "broadphase_min": None,  # inside Coal's C++, not observable
                    "screen_within": report.n_narrow_phase,
                    "brute_within": brute_calls,
                },
                "broadphase_correct": abs(d_bp - d_brute) < 1e-9,
                "pairs_within": {"screen": len(report.pairs), "brute_force": int(n_in)},
                "timing": st,
                "speedup": {
                    "screen_vs_brute_min": st["brute_min"]["median_us"]
                    / st["screen_min"]["median_us"],
                    "screen_vs_broadphase_min": st["broadphase_min"]["median_us"]
                    / st["screen_min"]["median_us"],
                    "screen_vs_brute_within": st["brute_within"]["median_us"]
                    / st["screen_within"]["median_us"],
                },
                "call_reduction_min": brute_calls / max(calls, 1),
                "call_reduction_within": brute_calls / max(report.n_narrow_phase, 1),
            }
        )
    return rows


# --------------------------------------------------------------------------- case 4
def bench_throughput(reps: int) -> dict:
    """Wall seconds of the paper reproduction (every variant, no figures), in process."""
    from .runner import run_scenarios
    from .scenario import paper_scenarios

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


# --------------------------------------------------------------------------- driver
def machine() -> dict:
    """What the figures were measured on."""
    import coal as _coal

    info = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
        "pinocchio": pin.__version__,
        "coal": getattr(_coal, "__version__", "?"),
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
    reps = 300 if quick else 3000
    sizes = SIZES_QUICK if quick else SIZES_FULL
    out: dict[str, Any] = {"machine": machine(), "quick": quick}
    out["step"] = bench_steps(step_cases((1, 10, 100, 1000)), reps)
    by_case = {x["case"]: x for x in out["step"]}
    out["self_collision_ratio"] = (
        by_case["panda_pose_1_spheres"]["median_us"]
        / by_case["panda_pose_1_spheres_noself"]["median_us"]
    )
    out["peers"] = bench_peers(reps // 2 if quick else 2000) if peers else None
    out["screen"] = bench_screen(sizes, 200 if quick else 2000)
    out["throughput"] = bench_throughput(1 if quick else 3)
    out["targets"] = targets(out)
    return out


def targets(r: dict) -> list[dict]:
    """The issue's targets against the measured figures."""
    step = {s["case"]: s for s in r["step"]}
    t = []

    def add(name, value, limit, ok, unit):
        t.append({"target": name, "value": value, "limit": limit, "met": bool(ok), "unit": unit})

    s3 = step["3r_paper_obstacle"]["median_us"]
    add("3R step median", s3, 25, s3 <= 25, "µs")
    p1 = step["panda_pose_1_spheres"]
    add("panda 1 sphere median", p1["median_us"], 40, p1["median_us"] <= 40, "µs")
    add("panda 1 sphere p99", p1["p99_us"], 80, p1["p99_us"] <= 80, "µs")
    p1k = step["panda_pose_1000_spheres"]["median_us"]
    add("panda 1000 spheres median", p1k, 1000, p1k <= 1000, "µs")
    if r.get("peers"):
        rows = {x["method"]: x for x in r["peers"]["rows"]}
        if "mink+collision" in rows:
            v = rows["mink+collision"]["ratio_to_pinavoid"]
            add("faster than mink+collision", v, 3, v >= 3, "x")
        if "pink+barrier" in rows:
            v = rows["pink+barrier"]["ratio_to_pinavoid"]
            add("faster than pink+barrier", v, 10, v >= 10, "x")
    for row in r["screen"]:
        n = row["n_obstacles"]
        if n >= 10:
            v = row["call_reduction_min"]
            add(f"narrow calls reduction, {n} obstacles", v, 5, v >= 5, "x")
        v = row["speedup"]["screen_vs_broadphase_min"]
        add(f"faster than broad phase, {n} obstacles", v, 1, v > 1, "x")
        if n == 1:
            v = row["speedup"]["screen_vs_brute_min"]
            add("not slower than brute force, 1 obstacle", v, 1, v >= 1, "x")
    w = r["throughput"]["wall_s_median"]
    add("reproduction wall", w, 2.0, w <= 2.0, "s")
    return t


def format_report(r: dict) -> str:
    """The printed table."""
    L = []
    m = r["machine"]
    L.append(
        f"machine: {m['platform']}, {m['cpu_count']} cores, Python {m['python']}, "
        f"pinocchio {m['pinocchio']}, coal {m['coal']}, numpy {m['numpy']}"
    )
    L.append("")
    L.append("1. step latency (AvoidanceSolver._step; cases interleaved)")
    L.append(
        f"{'case':<28s} {'mode':<9s} {'median':>8s} {'p95':>8s} {'p99':>8s} {'reps':>6s}   [µs]"
    )
    for s in r["step"]:
        L.append(
            f"{s['case']:<28s} {s['mode']:<9s} {s['median_us']:8.1f} {s['p95_us']:8.1f} "
            f"{s['p99_us']:8.1f} {s['reps']:6d}"
        )
    sc = r.get("self_collision_ratio")
    if sc is not None:
        L.append(
            f"self-collision cost: panda 1 sphere with / without self rows = {sc:.2f}x "
            "(same run, interleaved)"
        )
    if r.get("peers"):
        L.append("")
        L.append("2. peers: panda, 6-D task, one sphere 20 mm from link 4 (interleaved)")
        L.append(
            f"{'method':<16s} {'qp':<9s} {'median':>8s} {'p95':>8s} {'p99':>8s} {'reps':>6s} "
            f"{'x ours':>7s} {'min dist':>9s}"
        )
        for x in r["peers"]["rows"]:
            md = x.get("min_distance_m")
            L.append(
                f"{x['method']:<16s} {x.get('solver', '-'):<9s} {x['median_us']:8.1f} "
                f"{x['p95_us']:8.1f} {x['p99_us']:8.1f} {x['reps']:6d} "
                f"{x['ratio_to_pinavoid']:7.2f} {('-' if md is None else f'{md * 1e3:7.3f}mm'):>9s}"
            )
        for name, why in r["peers"]["skipped"].items():
            L.append(f"  {name}: skipped ({why})")
    L.append("")
    L.append("3. screen: exact min distance, panda, N spheres (medians [µs]; narrow calls)")
    L.append(
        f"{'N':>5s} {'screen':>8s} {'brute':>8s} {'broadph':>8s} {'calls s/b':>10s} "
        f"{'x brute':>8s} {'x broad':>8s} | within {WITHIN * 1e3:.0f} mm: {'screen':>7s} {'brute':>8s} {'calls':>9s}"
    )
    for row in r["screen"]:
        st = row["timing"]
        nc = row["narrow_calls"]
        d = row["min_distance_m"]
        same = abs(d["screen"] - d["brute_force"]) < 1e-9
        bp_note = (
            ""
            if row["broadphase_correct"]
            else f"  broad phase WRONG: {d['broadphase'] * 1e3:.1f} mm (Coal bug)"
        )
        L.append(
            f"{row['n_obstacles']:5d} {st['screen_min']['median_us']:8.1f} "
            f"{st['brute_min']['median_us']:8.1f} {st['broadphase_min']['median_us']:8.1f} "
            f"{nc['screen_min']:>4d}/{nc['brute_min']:<5d} "
            f"{row['speedup']['screen_vs_brute_min']:8.1f} "
            f"{row['speedup']['screen_vs_broadphase_min']:8.1f} |        "
            f"{st['screen_within']['median_us']:7.1f} {st['brute_within']['median_us']:8.1f} "
            f"{nc['screen_within']:>4d}/{nc['brute_within']:<5d}{'' if same else '  MIN DISTANCE MISMATCH'}{bp_note}"
        )
    tp = r["throughput"]
    L.append("")
    L.append(
        f"4. reproduction: {tp['runs']} runs, {tp['steps']} steps, no figures: "
        f"{tp['wall_s_median']:.2f} s wall (median of {tp['reps']}), {tp['us_per_step']:.1f} µs/step"
    )
    L.append("")
    L.append("targets")
    for t in r["targets"]:
        L.append(
            f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {t['value']:.2f} {t['unit']} "
            f"(target {'<=' if t['unit'] in ('µs', 's') else '>='} {t['limit']})"
        )
    return "\n".join(L)


def plot(r: dict, path: str) -> None:
    """Cost against the number of obstacles (log-log)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = r["screen"]
    n = [row["n_obstacles"] for row in rows]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for key, label in (
        ("screen_min", "link-frame screen (min distance)"),
        ("brute_min", "brute-force Coal (min distance)"),
        ("broadphase_min", "Coal DynamicAABBTree (min distance)"),
        ("screen_within", f"screen, pairs within {WITHIN * 1e3:.0f} mm"),
    ):
        ax1.loglog(n, [row["timing"][key]["median_us"] for row in rows], "o-", label=label)
    steps = [s for s in r["step"] if s["case"].startswith("panda_pose_")]
    ax1.loglog(
        [s["n_obstacles"] for s in steps],
        [s["median_us"] for s in steps],
        "k^--",
        label="full solver step (panda, 6-D)",
    )
    ax1.set_xlabel("number of sphere obstacles")
    ax1.set_ylabel("median time [µs]")
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.loglog(n, [row["narrow_calls"]["brute_min"] for row in rows], "o-", label="brute force")
    ax2.loglog(
        n,
        [max(row["narrow_calls"]["screen_min"], 1) for row in rows],
        "o-",
        label="screen (min distance)",
    )
    ax2.loglog(
        n,
        [max(row["narrow_calls"]["screen_within"], 1) for row in rows],
        "o-",
        label=f"screen (within {WITHIN * 1e3:.0f} mm)",
    )
    ax2.set_xlabel("number of sphere obstacles")
    ax2.set_ylabel("Coal narrow-phase calls")
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(f"pinavoid on the panda ({r['machine']['cpu_count']}-core machine)")
    fig.tight_layout()
    import io

    from ._io import write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    write_bytes(path, buf.getvalue())  # the project's one writer (atomic, never a special file)


def main(args) -> int:
    """Entry point of ``pinavoid bench`` (args: ``quick``, ``json``, ``plot``, ``no_peers``)."""
    from ._io import check_target, write_text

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
