r"""The peers in a sweep's closed loop: pink with a collision barrier, mink with its limit.

Both are :class:`~pinavoid.sweep.methods.Method`\ s (``uses_grid = False``) that close the
same loop as pinavoid's own laws on a sweep :class:`~pinavoid.sweep.types.Scene`:

At tick :math:`k` (:math:`t_k = k\,\Delta t`, :math:`k = 0 \dots n`,
:math:`n = \mathrm{round}(T/\Delta t)`, the :math:`N = n + 1` samples of
:func:`pinavoid.simulate`):

1. the reference :math:`(x_{ref}, R_{ref}, v_{ref})` = ``task.reference(t_k, x_0, R_0)``
   and the commanded twist :math:`\dot x = v_{ref} + K e` of
   :meth:`pinavoid.controller.Controller.command` (position error, and
   :math:`\log_3(R_{ref} R^\top)` for pose tasks);
2. the peer's ``solve_ik`` is asked to achieve that motion in one tick: its ``FrameTask``
   target (task gain 1) is the current end-effector pose displaced by the twist,
   :math:`p + v\,\Delta t` and :math:`\exp_3(\omega\,\Delta t)\,R` (position tasks: the
   current orientation, orientation cost 0), plus a small ``PostureTask`` towards
   :math:`q_0`; the obstacles are first moved to their positions at :math:`t_k`;
3. a failed solve (exception, QP infeasible, non-finite or misshaped velocity) counts as
   one solver failure and the tick commands :math:`\dot q = 0`;
4. the limits pinavoid's :class:`~pinavoid.controller.Controller` applies: the velocity
   limits (URDF unless ``use_velocity_limits`` is off or ``method == "pinv"``, and
   ``max_joint_speed``; a uniform scale as :meth:`AvoidanceSolver.step`), the acceleration
   limits and the braking bound when ``max_joint_acceleration`` is set, and the position
   limits by :meth:`pinavoid.robot.Robot.clamp_step`;
5. :math:`q_{k+1} = \mathrm{integrate}(q_k, \dot q_k \Delta t)` (``pin.integrate``);
6. the measurement of every method, :class:`pinavoid.sweep.measure.Measure` (obstacle
   and self clearance, the self pairs always measured as for pinavoid's methods).

**Pink** (``pin-pink``): ``FrameTask`` (position cost 50, orientation cost 10 or 0, as
pink's dual-arm barrier example ``examples/barriers/kukas_self_collision.py``),
``PostureTask`` cost 1e-3, its default configuration limit and a ``VelocityLimit`` at the
limits above, and a ``SelfCollisionBarrier`` over every (link capsule, obstacle) pair of a
Pinocchio collision model holding the capsules (:attr:`Robot.capsules`) and the obstacles
(world objects placed at their positions before each solve), gain 20 and safe-displacement
gain 1 and :math:`d_{min}` = 5 cm as in that example. Pink's ``Barrier`` caches its distances and
Jacobian keyed on :math:`q` alone, so a resting arm would never see an obstacle move: the
cache is cleared before every solve. QP solver: ``daqp``.

**Mink**: on an MJCF of the same kinematic tree, capsules and obstacles
(:func:`robot_mjcf`): ``FrameTask`` (position cost 1, orientation cost 1 or 0,
``lm_damping`` 1), ``PostureTask`` cost 1e-2, ``solve_ik`` damping 1e-3 and the QP solver
``quadprog`` as mink's ``examples/arm_iiwa.py`` / ``arm_ur5e.py``; limits
``ConfigurationLimit``, ``VelocityLimit`` (``arm_ur5e.py`` uses one) at the limits above and
``CollisionAvoidanceLimit`` over (capsule geoms, obstacle geoms) with detection distance
``options.d1`` and minimum distance 0 (mink's default gain 0.85). Mink skips geom pairs
whose bodies are parent and child, so the obstacles (world geoms) are never checked
against the first link; and its limit ignores the obstacles' velocities (standing still is
always allowed).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin

from ..controller import Controller, Target, braking_bound
from ..errors import ConfigurationError, InvalidInput
from ..obstacles import Box, Capsule, Obstacle, Sphere, as_obstacle_set, obstacle_to_dict
from ..robot import Robot
from ..selfcollision import capsule_geometry_model
from ..simulate import _velocity_names, q0_limit_violations
from ..solver import SolverOptions, limit_acceleration
from .types import RunRecord, Scene

__all__ = [
    "MINK_SOLVER",
    "PINK_BARRIER_GAIN",
    "PINK_SOLVER",
    "MinkMethod",
    "PinkMethod",
    "peer_velocity_limits",
    "robot_mjcf",
    "tick_target",
]

PINK_SOLVER = "daqp"  #: pink's QP solver (installed; the first of qpsolvers' list)
PINK_BARRIER_GAIN = 20.0  #: pink's dual-arm example (``kukas_self_collision.py``)
PINK_POSITION_COST = 50.0  #: [cost]/[m], same example
PINK_ORIENTATION_COST = 10.0  #: [cost]/[rad], same example (pose tasks)
PINK_POSTURE_COST = 1e-3  #: [cost]/[rad], same example
PINK_D_MIN = 0.05  #: the barrier's minimum distance [m], same example
MINK_SOLVER = "quadprog"  #: mink's examples (``arm_iiwa.py``, ``arm_ur5e.py``)
MINK_POSITION_COST = 1.0  #: mink's ``arm_iiwa.py``
MINK_ORIENTATION_COST = 1.0  #: same (pose tasks)
MINK_LM_DAMPING = 1.0  #: same
MINK_POSTURE_COST = 1e-2  #: same
MINK_DAMPING = 1e-3  #: ``solve_ik`` damping of the same example


# ---------------------------------------------------------------------- the loop's parts
def tick_target(M: pin.SE3, xdot: np.ndarray, dt: float, pose: bool) -> pin.SE3:
    r"""The pose the end effector should reach after one tick of the commanded twist.

    .. math::

        p^+ = p + v\,\Delta t, \qquad R^+ = \exp_3(\omega\,\Delta t)\,R
        \quad (\text{pose tasks; else } R^+ = R),

    with :math:`\dot x = (v, \omega)` in world axes (``v`` the velocity of the frame origin),
    as :meth:`pinavoid.controller.Controller.command` returns it.

    Args:
        M: current end-effector placement in the world.
        xdot: commanded task velocity, shape (3,) or (6,) [m/s, rad/s].
        dt: tick length [s].
        pose: ``xdot`` holds an angular part.

    Returns:
        The target placement (a new ``pin.SE3``).
    """
    p = M.translation + xdot[:3] * dt
    R = pin.exp3(xdot[3:6] * dt) @ M.rotation if pose else M.rotation.copy()
    return pin.SE3(R, p)


def peer_velocity_limits(robot: Robot, options: SolverOptions) -> np.ndarray:
    """The joint speed limits pinavoid's solver applies, shape (nv,) [rad/s] (``inf``: none).

    The URDF limits (unless ``options.use_velocity_limits`` is off or the method is the
    unlimited ``"pinv"``) and ``options.max_joint_speed``, as
    :class:`pinavoid.solver.AvoidanceSolver` builds them.
    """
    limits = np.full(robot.nv, np.inf)
    if options.use_velocity_limits and options.method != "pinv":
        limits = np.minimum(limits, robot.velocity_limits)
    if options.max_joint_speed is not None:
        limits = np.minimum(limits, options.max_joint_speed)
    return limits


class _Limits:
    r"""The limits the Controller applies after its solver, for a peer's velocity.

    Velocity limits: a uniform scale :math:`\dot q / \max(1, \max_j |\dot q_j| / v_j)`
    (as ``AvoidanceSolver``); with ``max_joint_acceleration``:
    :func:`pinavoid.solver.limit_acceleration` of the change from the previous executed
    velocity (no avoidance rows: one uniform scale), the velocity clip, then the braking
    bound of every bounded joint (:func:`pinavoid.controller.braking_bound`); then the
    position limits by :meth:`Robot.clamp_step`.
    """

    def __init__(self, robot: Robot, options: SolverOptions, dt: float, positions: bool):
        self.robot, self.dt, self.positions = robot, dt, positions
        self.v = peer_velocity_limits(robot, options)
        self.has_v = bool(np.any(np.isfinite(self.v)))
        acc = options.max_joint_acceleration
        self.acc = None if acc is None else np.broadcast_to(np.asarray(acc, float), (robot.nv,))
        lim = robot.dof_limits
        self.brake = self.acc is not None and positions and bool(lim.bounded.any())

    def before_position(self, dq: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
        """Velocity and acceleration limits (what the solver itself applies)."""
        if self.has_v:
            ratio = float(np.max(np.abs(dq) / self.v))
            if ratio > 1.0:
                dq = dq / ratio
        if self.acc is not None and prev is not None:
            dq, _, _ = limit_acceleration(dq, prev, self.acc * self.dt, None)
            if self.has_v:
                dq = np.clip(dq, -self.v, self.v)
        return dq

    def position(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The braking bound (with acceleration limits) and the position-limit clamp."""
        if not self.positions:
            return dq
        if self.brake:
            lim = self.robot.dof_limits
            b = lim.bounded
            x = q[lim.q_index[b]]
            up = braking_bound(lim.upper[b] - x, self.acc[b], self.dt)
            lo = braking_bound(x - lim.lower[b], self.acc[b], self.dt)
            dq = dq.copy()
            dq[b] = np.clip(dq[b], -lo, up)
        return self.robot.clamp_step(q, dq, self.dt)


def _make_measure(robot: Robot, obstacles):
    """S1's shared measurement, self pairs on (as every method's record is measured)."""
    from .measure import Measure

    return Measure(robot, obstacles, self_collision=True)


def _check_peer_task(name: str, task) -> None:
    if task.kind not in ("position", "pose"):
        raise InvalidInput(
            "task.kind", f"the {name} peer supports 'position' and 'pose' tasks, got {task.kind!r}"
        )


# ---------------------------------------------------------------------- the closed loop
class _PeerMethod:
    """The closed loop shared by the peers; subclasses build the backend (``_backend``).

    Attributes:
        last_xdot: the commanded twists of the last :meth:`run`, shape (N, m)
            [m/s, rad/s] (what the FrameTask targets were built from).
    """

    name = "peer"
    uses_grid = False

    def _backend(self, scene: Scene, robot: Robot, options: SolverOptions, obstacles):
        raise NotImplementedError

    def run(
        self,
        scene: Scene,
        robot: Robot,
        options: SolverOptions,
        keep_trajectory: bool = False,
    ) -> RunRecord:
        """Close the loop of the module docstring on ``scene``.

        Args:
            scene: the scene (task, ``q0``, obstacles).
            robot: the scene's robot (its capsules are the collision geometry).
            options: the sweep's solver options (``d1``, the velocity and acceleration
                limits).
            keep_trajectory: also return the run as a playable
                :class:`~pinavoid.trajectory.Trajectory`.

        Returns:
            The :class:`~pinavoid.sweep.types.RunRecord`, ``N = n + 1`` samples.

        Raises:
            InvalidInput: a planar task, or a joint or obstacle the peer cannot model.
            ConfigurationError: ``q0`` outside the position limits (as
                :func:`pinavoid.simulate`).
        """
        task = scene.task
        _check_peer_task(self.name, task)
        obstacles = as_obstacle_set(list(scene.obstacles))
        q = robot.check_q(scene.q0, "q0")
        if task.enforce_position_limits:  # as pinavoid.simulate
            bad = q0_limit_violations(robot, q)
            if bad:
                raise ConfigurationError("q0", f"outside the joint position limits: {bad}")
        dt = float(task.dt)
        n = task.steps
        pose = task.kind == "pose"
        backend = self._backend(scene, robot, options, obstacles)
        measure = _make_measure(robot, obstacles)
        ctrl = Controller(robot, task.kind, options, dt=dt)  # its command() only
        limits = _Limits(robot, options, dt, bool(task.enforce_position_limits))
        M0 = robot.frame_placement(q)
        x0, R0 = M0.translation.copy(), M0.rotation.copy()
        K = float(task.feedback_gain)
        N = n + 1
        rec_t = np.arange(N) * dt
        rec_q = np.zeros((N, robot.nq))
        rec_dq = np.zeros((N, robot.nv))
        rec_ee = np.zeros((N, 3))
        rec_ref = np.zeros((N, 3))
        rec_xdot = np.zeros((N, task.dim))
        rec_clear = np.full(N, math.inf)
        rec_self = np.full(N, math.nan)
        rec_obs = np.zeros((N, len(obstacles), 3))
        rec_ori = np.zeros(N) if pose else None
        failures = 0
        prev = None
        wall = 0.0
        for k in range(N):
            t = k * dt
            w0 = time.perf_counter()
            x_ref, R_ref, v_ref = task.reference(t, x0, R0)
            target = Target(x_ref, R_ref if pose else None, v_ref, K)
            xdot, _, r_err = ctrl.command(q, target)
            M = robot.frame_placement(q)
            goal = tick_target(M, xdot, dt, pose)
            positions = obstacles.positions(t) if len(obstacles) else np.zeros((0, 3))
            try:
                dq = np.asarray(backend.solve(q, goal, positions), dtype=float)
                ok = dq.shape == (robot.nv,) and bool(np.all(np.isfinite(dq)))
            except Exception:  # a failing peer is a failure count, not a crash
                ok = False
            if not ok:
                failures += 1
                dq = np.zeros(robot.nv)
            dq = limits.before_position(dq, prev)
            if k < n:
                dq_exec = limits.position(q, dq)
                q_next = np.asarray(pin.integrate(robot.model, q, dq_exec * dt))
                if limits.positions:
                    q_next = robot.clip_to_limits(q_next)  # rounding in q + dq*dt only
            else:  # the last sample's velocity is never executed (as pinavoid.simulate)
                dq_exec, q_next = dq, q
            wall += time.perf_counter() - w0
            rec_q[k] = q
            rec_dq[k] = dq_exec
            rec_ee[k] = M.translation
            rec_ref[k] = x_ref
            rec_xdot[k] = xdot
            rec_obs[k] = positions
            if pose:
                rec_ori[k] = r_err
            rec_clear[k], rec_self[k] = measure(q, t)
            prev = dq_exec
            q = q_next
        record = RunRecord(
            t=rec_t,
            q=rec_q,
            dq=rec_dq,
            ee=rec_ee,
            ee_ref=rec_ref,
            clearance=rec_clear,
            self_clearance=rec_self,
            orientation_error=rec_ori,
            solver_failures=failures,
            wall_time_s=wall,
        )
        self.last_xdot = rec_xdot  # the commanded twists, shape (N, m) (for tests)
        if keep_trajectory:
            record.trajectory = self._trajectory(scene, robot, options, record, rec_obs)
        return record

    def _trajectory(self, scene, robot, options, record: RunRecord, obs_pos):
        """The run as a :class:`~pinavoid.trajectory.Trajectory` (solver-only series neutral)."""
        from ..simulate import joint_accelerations, summarize
        from ..trajectory import MODE_NAMES, Trajectory

        N = len(record.t)
        series = {
            "t": record.t,
            "q": record.q,
            "dq": record.dq,
            "ee": record.ee,
            "ee_ref": record.ee_ref,
            "clearance": record.clearance,
            "link_index": np.full(N, -1, dtype=np.int32),
            "obstacle_index": np.full(N, -1, dtype=np.int32),
            "point_s": np.full((N, 3), np.nan),
            "point_obstacle": np.full((N, 3), np.nan),
            "sigma_min": np.full(N, np.nan),  # not a pinavoid solver: not computed
            "damping": np.zeros(N),
            "gain_a": np.zeros(N),
            "gain_b": np.zeros(N),
            "mode": np.full(N, MODE_NAMES.index("plain"), dtype=np.int8),
            "obstacle_pos": obs_pos,
            "self_clearance": record.self_clearance,
            "nonfinite": np.zeros(N, dtype=bool),
            "ddq": joint_accelerations(record.dq, record.t),
        }
        if record.orientation_error is not None:
            series["orientation_error"] = record.orientation_error
        traj = Trajectory(series, {})
        traj.meta = {
            "robot": robot.spec,
            "robot_name": robot.name,
            "ee_frame": robot.ee_frame,
            "joint_names": _velocity_names(robot.model),
            "task": scene.task.to_dict(),
            "q0": np.asarray(scene.q0, dtype=float).tolist(),
            "obstacles": [obstacle_to_dict(o) for o in scene.obstacles],
            "options": options.to_dict(),
            "scenario": f"sweep scene {scene.index}",
            "variant": self.name,
            "method": self.name,
            "solver_failures": record.solver_failures,
        }
        summary = summarize(traj)
        summary["wall_time_s"] = record.wall_time_s
        traj.meta["summary"] = summary
        return traj


# ---------------------------------------------------------------------- pink
class _PinkBackend:
    """Pink on a copy of the model with the capsules and the obstacles as a collision model."""

    def __init__(
        self, robot: Robot, obstacles, options: SolverOptions, q0, pose: bool, dt, d_min: float
    ):
        import pink
        from pink.barriers import SelfCollisionBarrier
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask, PostureTask

        self.dt = dt
        model = pin.Model(robot.model)  # pink sets attributes on the model it is given
        data = model.createData()
        gm = capsule_geometry_model(robot.capsules)  # object i: capsule i, on its joint
        caps = range(len(robot.capsules))
        self.rotations = [np.asarray(o.rotation) for o in obstacles]
        self.obstacle_ids = [
            gm.addGeometryObject(
                pin.GeometryObject(
                    f"obstacle{k}", 0, pin.SE3(o.rotation, o.position(0.0)), o.geometry.clone()
                )
            )
            for k, o in enumerate(obstacles)
        ]
        for c in caps:
            for s in self.obstacle_ids:
                gm.addCollisionPair(pin.CollisionPair(c, s))
        self.collision_model = gm
        self.configuration = pink.Configuration(
            model, data, np.asarray(q0, float), collision_model=gm,
            collision_data=pin.GeometryData(gm),
        )  # fmt: skip
        self.frame_task = FrameTask(
            robot.ee_frame,
            position_cost=PINK_POSITION_COST,
            orientation_cost=PINK_ORIENTATION_COST if pose else 0.0,
        )
        posture = PostureTask(cost=PINK_POSTURE_COST)
        posture.set_target(np.asarray(q0, float))
        self.tasks = [self.frame_task, posture]
        v = peer_velocity_limits(robot, options)
        self.limits = [ConfigurationLimit(model)]
        if np.any(np.isfinite(v)):
            self.limits.append(VelocityLimit(model, np.where(np.isfinite(v), v, 1e30)))
        n_pairs = len(caps) * len(self.obstacle_ids)
        self.barriers = (
            [
                SelfCollisionBarrier(
                    n_collision_pairs=n_pairs,
                    gain=PINK_BARRIER_GAIN,
                    safe_displacement_gain=1.0,
                    d_min=d_min,
                )
            ]
            if n_pairs
            else []
        )
        self.clear_cache = True
        self._solve_ik = pink.solve_ik

    def place(self, positions: np.ndarray) -> None:
        """Move the obstacles (world objects) to ``positions``, shape (K, 3) [m]."""
        objs = self.collision_model.geometryObjects
        for gid, R, p in zip(self.obstacle_ids, self.rotations, positions, strict=True):
            objs[gid].placement = pin.SE3(R, np.asarray(p, float))

    def solve(self, q: np.ndarray, goal: pin.SE3, positions: np.ndarray) -> np.ndarray:
        """One ``pink.solve_ik`` for the tick: joint velocity, shape (nv,) [rad/s]."""
        self.place(positions)
        self.configuration.update(q)  # kinematics and every pair's distance
        if self.clear_cache:
            # pink's Barrier caches (q, Jacobian, h) keyed on q alone: a resting arm would
            # keep the distances of a moved obstacle's old position
            for b in self.barriers:
                b._Barrier__q_cache = None
        self.frame_task.set_target(goal)
        return self._solve_ik(
            self.configuration, self.tasks, self.dt, solver=PINK_SOLVER, limits=self.limits,
            barriers=self.barriers or None,
        )  # fmt: skip


class PinkMethod(_PeerMethod):
    """Pink (``pink.solve_ik``) with a ``SelfCollisionBarrier`` in the sweep's closed loop.

    See the module docstring for the tuning (pink's dual-arm barrier example).
    """

    name = "pink"
    d_min = PINK_D_MIN  #: the barrier's minimum distance [m]

    def _backend(self, scene, robot, options, obstacles):
        pose = scene.task.kind == "pose"
        dt = float(scene.task.dt)
        return _PinkBackend(robot, obstacles, options, scene.q0, pose, dt, self.d_min)


# ---------------------------------------------------------------------- mink
def _vec(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _quat(R) -> str:
    x, y, z, w = pin.Quaternion(np.asarray(R, float)).coeffs()
    return _vec([w, x, y, z])


def _obstacle_geom(k: int, o: Obstacle) -> str:
    pos = _vec(o.position(0.0))
    if isinstance(o, Sphere):
        return f'<geom name="obstacle{k}" type="sphere" size="{o.radius:.17g}" pos="{pos}"/>'
    if isinstance(o, Capsule):
        size = f"{o.radius:.17g} {0.5 * o.length:.17g}"
        return (
            f'<geom name="obstacle{k}" type="capsule" size="{size}" pos="{pos}" '
            f'quat="{_quat(o.rotation)}"/>'
        )
    if isinstance(o, Box):
        return (
            f'<geom name="obstacle{k}" type="box" size="{_vec(0.5 * o.size)}" pos="{pos}" '
            f'quat="{_quat(o.rotation)}"/>'
        )
    raise InvalidInput("obstacles", f"the mink peer cannot export {type(o).__name__}")


def robot_mjcf(robot: Robot, obstacles=()) -> str:
    """MJCF of ``robot``'s kinematic tree with its link capsules and the world obstacles.

    Built from the Pinocchio model (joint placements, axes, position limits) and
    :attr:`Robot.capsules` (geoms ``cap0 ... cap{L-1}``), so MuJoCo sees the same kinematics
    and collision geometry as pinavoid; the obstacles are world geoms ``obstacle0 ...``
    (spheres, capsules or boxes) at their positions at ``t = 0``, and the end-effector frame
    is the site ``ee``. Capsules on the fixed base (joint 0) are not exported (they
    never move; mink would skip them as welded to the world anyway). Only single-axis revolute and prismatic joints (``q`` entries equal
    to MuJoCo's ``qpos``).

    Args:
        robot: the robot (panda, xarm7, any tree of R/P joints).
        obstacles: the obstacles (:class:`~pinavoid.obstacles.Obstacle`).

    Returns:
        The MJCF text.

    Raises:
        InvalidInput: a joint or obstacle type the export does not handle.
    """
    model = robot.model
    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(model.parents[j], []).append(j)
    ee = model.frames[robot.ee_frame_id]
    axes = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}

    def body(j: int, indent: str) -> list[str]:
        M = model.jointPlacements[j]
        kind = model.joints[j].shortname()
        if kind.startswith("JointModelR") and kind[-1] in axes and kind != "JointModelRUBZ":
            jtype, axis = "hinge", axes[kind[-1]]
        elif kind.startswith("JointModelP") and kind[-1] in axes:
            jtype, axis = "slide", axes[kind[-1]]
        else:
            raise InvalidInput(
                "robot", f"joint {model.names[j]} ({kind}) is not handled by the MJCF export"
            )
        iq = model.joints[j].idx_q
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        rng = (
            f' range="{lo:.17g} {hi:.17g}" limited="true"'
            if math.isfinite(lo) and math.isfinite(hi) and hi > lo
            else ' limited="false"'
        )
        out = [
            f'{indent}<body name="{model.names[j]}" pos="{_vec(M.translation)}" '
            f'quat="{_quat(M.rotation)}">',
            f'{indent}  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-3 1e-3 1e-3"/>',
            f'{indent}  <joint name="{model.names[j]}" type="{jtype}" axis="{_vec(axis)}"{rng}/>',
        ]
        for i, cap in enumerate(robot.capsules):
            if cap.joint_id != j:
                continue
            a, b = cap.endpoints_in_joint()
            if cap.half_length > 1e-9:
                out.append(
                    f'{indent}  <geom name="cap{i}" type="capsule" size="{cap.radius:.17g}" '
                    f'fromto="{_vec(a)} {_vec(b)}"/>'
                )
            else:
                out.append(
                    f'{indent}  <geom name="cap{i}" type="sphere" size="{cap.radius:.17g}" '
                    f'pos="{_vec(a)}"/>'
                )
        if ee.parentJoint == j:
            out.append(
                f'{indent}  <site name="ee" pos="{_vec(ee.placement.translation)}" '
                f'quat="{_quat(ee.placement.rotation)}"/>'
            )
        for c in children.get(j, []):
            out.extend(body(c, indent + "  "))
        out.append(f"{indent}</body>")
        return out

    obs = [f"    {_obstacle_geom(k, o)}" for k, o in enumerate(obstacles)]
    tree = [line for c in children.get(0, []) for line in body(c, "    ")]
    return "\n".join(
        [
            f'<mujoco model="{robot.name}">',
            '  <compiler angle="radian" autolimits="true"/>',
            "  <worldbody>",
            *obs,
            *tree,
            "  </worldbody>",
            "</mujoco>",
        ]
    )


class _MinkBackend:
    """Mink on :func:`robot_mjcf`: FrameTask, PostureTask and three limits (module docstring)."""

    def __init__(self, robot: Robot, obstacles, options: SolverOptions, q0, pose: bool, dt):
        import mink
        import mujoco

        self.dt = dt
        self.mjmodel = mujoco.MjModel.from_xml_string(robot_mjcf(robot, obstacles))
        m = self.mjmodel
        if m.nq != robot.nq or m.nv != robot.nv:  # pragma: no cover - guarded by the export
            raise InvalidInput("robot", f"MJCF has nq={m.nq}, robot nq={robot.nq}")
        self.gids = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle{k}")
            for k in range(len(obstacles))
        ]
        self.configuration = mink.Configuration(m)
        self.configuration.update(np.asarray(q0, float))
        self.frame_task = mink.FrameTask(
            "ee",
            "site",
            position_cost=MINK_POSITION_COST,
            orientation_cost=MINK_ORIENTATION_COST if pose else 0.0,
            lm_damping=MINK_LM_DAMPING,
        )
        posture = mink.PostureTask(m, cost=MINK_POSTURE_COST)
        posture.set_target(np.asarray(q0, float))
        self.tasks = [self.frame_task, posture]
        self.limits = [mink.ConfigurationLimit(m)]
        v = peer_velocity_limits(robot, options)
        names = _velocity_names(robot.model)
        vel = {names[i]: float(v[i]) for i in range(robot.nv) if math.isfinite(v[i])}
        if vel:
            self.limits.append(mink.VelocityLimit(m, vel))
        caps = [f"cap{i}" for i in range(len(robot.capsules)) if robot.capsules[i].joint_id]
        if self.gids and caps:
            self.limits.append(
                mink.CollisionAvoidanceLimit(
                    m,
                    geom_pairs=[(caps, [f"obstacle{k}" for k in range(len(self.gids))])],
                    minimum_distance_from_collisions=0.0,
                    collision_detection_distance=float(options.d1),
                )
            )
        self._se3 = mink.SE3
        self._solve_ik = mink.solve_ik

    def solve(self, q: np.ndarray, goal: pin.SE3, positions: np.ndarray) -> np.ndarray:
        """One ``mink.solve_ik`` for the tick: joint velocity, shape (nv,) [rad/s]."""
        for gid, p in zip(self.gids, positions, strict=True):
            self.mjmodel.geom_pos[gid] = p
        self.configuration.update(q)  # mj_kinematics: world geoms placed from geom_pos
        self.frame_task.set_target(self._se3.from_matrix(goal.homogeneous))
        return self._solve_ik(
            self.configuration, self.tasks, self.dt, MINK_SOLVER, MINK_DAMPING, limits=self.limits
        )


class MinkMethod(_PeerMethod):
    """Mink (``mink.solve_ik``) with its ``CollisionAvoidanceLimit`` in the sweep's closed loop.

    See the module docstring for the tuning (mink's arm examples).
    """

    name = "mink"

    def _backend(self, scene, robot, options, obstacles):
        pose = scene.task.kind == "pose"
        return _MinkBackend(robot, obstacles, options, scene.q0, pose, float(scene.task.dt))
