"""Adapter between :class:`~pinavoid.solver.AvoidanceSolver` and the compiled step.

:class:`CoreStep` packs the robot's capsules, the options and the limits into one
``_ext.Core`` (which holds references to the solver's own ``pin.Model`` / ``pin.Data``),
re-packs the obstacles only when the obstacle list changes, and turns the preallocated
diagnostics array into the same :class:`~pinavoid.solver.StepDiagnostics` the Python step
returns.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from ..distance import PairDistance
from ..obstacles import Box, Capsule, ObstacleSet, Sphere
from ..solver import (
    ACCELERATION_SLACK,
    MODES,
    SolverOptions,
    SolverState,
    StepDiagnostics,
    StepResult,
)
from . import DIAG_SIZE, Core

__all__ = ["CoreStep", "unsupported"]

_NO_VELOCITY = np.zeros((0, 3))
_NO_DQ = np.zeros(0)


#: The options the core implements, and the values of each choice it knows (in its enum
#: order). An option or a value added to :class:`SolverOptions` later is not silently
#: ignored: such options run the Python step until the core learns them.
CORE_CHOICES = {
    "method": ("dls+avoid", "pinv+avoid", "dls", "pinv"),
    "gain_mapping": ("text", "printed"),
    "gain_profile": ("step", "smooth"),
    "formulation": ("normal",),
    "nullspace_reference": ("J1", "pinv"),
    "multi": ("closest", "all", "blend"),
    "priority": ("switch", "blend"),
    "damping_law": ("linear", "quadratic"),
    "ns_damping_law": ("linear", "quadratic"),
    "geometry": ("capsule",),
}
CORE_NUMBERS = (
    "d1", "d2", "gain_a", "gain_b", "escape_speed", "sigma0", "c0", "ns_sigma0", "ns_c0",
    "joint_limit_gain", "rank_tol", "safety_band", "feedforward_time_constant",
)  # fmt: skip
CORE_OPTIONS = frozenset(
    (*CORE_CHOICES, *CORE_NUMBERS, "obstacle_feedforward", "safety_distance",
     "joint_limit_margin", "max_joint_speed", "use_velocity_limits",
     "max_joint_acceleration")
)  # fmt: skip
#: Options the core does not read, with the value (as a predicate) under which the Python
#: step does exactly what the core does. ``self_collision`` is decided by the solver (it
#: knows whether there are pairs and hands them to the core).
CORE_EQUIVALENT = {
    "self_collision": lambda o: True,
}


def unsupported(options: SolverOptions, robot) -> str | None:
    """Why the compiled step cannot run these options on this robot (``None``: it can).

    ``robot=None`` asks about the options alone.
    """
    unknown = sorted(
        f.name
        for f in fields(options)
        if f.name not in CORE_OPTIONS and not CORE_EQUIVALENT.get(f.name, lambda o: False)(options)
    )
    if unknown:
        return (
            f"option {unknown[0]}={getattr(options, unknown[0])!r} is not implemented in the core"
        )
    for name, valid in CORE_CHOICES.items():
        if getattr(options, name) not in valid:
            return f"{name}={getattr(options, name)!r} is not implemented in the core"
    if options.geometry != "capsule":
        return f"geometry={options.geometry!r} (the core has capsules only)"
    if options.formulation != "normal":
        return f"formulation={options.formulation!r} (the core has the normal rows only)"
    if robot is not None and robot.nq != robot.nv:  # the core's limits are per coordinate
        return f"a robot with nq={robot.nq} != nv={robot.nv}"
    return None


def core_options(o: SolverOptions) -> dict:
    """The options as the core reads them (choices as their index in ``CORE_CHOICES``)."""
    d = {name: valid.index(getattr(o, name)) for name, valid in CORE_CHOICES.items()}
    for name in CORE_NUMBERS:
        d[name] = float(getattr(o, name))
    d["obstacle_feedforward"] = bool(o.obstacle_feedforward)
    d["safety"] = o.safety_distance is not None
    d["safety_distance"] = float(o.safety_distance or 0.0)
    d["joint_limits"] = o.joint_limit_margin is not None
    d["joint_limit_margin"] = float(o.joint_limit_margin or 0.1)
    return d


def _obstacle_arrays(obs: ObstacleSet):
    k = len(obs)
    kinds = np.zeros(k, dtype=np.int32)
    params = np.zeros((k, 3))
    for i, o in enumerate(obs):
        if isinstance(o, Sphere):
            kinds[i], params[i, 0] = 0, o.radius
        elif isinstance(o, Capsule):
            kinds[i], params[i, :2] = 1, (o.radius, o.length)
        elif isinstance(o, Box):
            kinds[i], params[i] = 2, o.size
        else:  # ObstacleSet only holds these three
            raise TypeError(type(o).__name__)
    rot = np.array([np.asarray(r, dtype=float).reshape(9) for r in obs.rotations]).reshape(k, 9)
    return kinds, params, rot, np.ascontiguousarray(obs.bounding_radii, dtype=float)


def _shape_key(obs: ObstacleSet) -> tuple:
    """What the core's obstacle shapes depend on: kind, dimensions, rotation (not position)."""
    key = []
    for o in obs:
        if isinstance(o, Sphere):
            key.append((0, o.radius))
        elif isinstance(o, Capsule):
            key.append((1, o.radius, o.length, np.asarray(o.rotation, dtype=float).tobytes()))
        else:
            key.append((2, tuple(o.size.tolist()), np.asarray(o.rotation, dtype=float).tobytes()))
    return tuple(key)


class CoreStep:
    """The compiled step of one solver (see :class:`~pinavoid.solver.AvoidanceSolver`).

    Args:
        solver: the solver; its ``model``, ``data``, options and limits are used.
    """

    def __init__(self, solver):
        robot = solver.robot
        caps = robot.capsules
        self.capsules = caps
        self.nv = robot.nv
        lo, hi = robot.position_limits
        self.core = Core(
            solver.model,
            solver.data,
            int(robot.ee_frame_id),
            len(solver.rows),
            np.array([c.joint_id for c in caps], dtype=np.int32),
            np.array([c.frame_id for c in caps], dtype=np.int32),
            np.array([np.asarray(c.rotation_in_joint).reshape(9) for c in caps]).reshape(-1, 9),
            np.array([c.center_in_joint for c in caps], dtype=float).reshape(-1, 3),
            np.array([c.half_length for c in caps], dtype=float),
            np.array([c.radius for c in caps], dtype=float),
            np.ascontiguousarray(solver.velocity_limits, dtype=float),
            np.ascontiguousarray(lo, dtype=float),
            np.ascontiguousarray(hi, dtype=float),
            core_options(solver.options),
        )
        screen = solver.self_screen
        if screen is not None:  # the pairs, chosen in Python (SRDF, adjacency), passed once
            sc = screen.capsules
            self.core.set_self_collision(
                np.array([c.joint_id for c in sc], dtype=np.int32),
                np.array([np.asarray(c.rotation_in_joint).reshape(9) for c in sc]).reshape(-1, 9),
                np.array([c.center_in_joint for c in sc], dtype=float).reshape(-1, 3),
                np.array([c.half_length for c in sc], dtype=float),
                np.array([c.radius for c in sc], dtype=float),
                np.array([p.index_a for p in screen.pairs], dtype=np.int32),
                np.array([p.index_b for p in screen.pairs], dtype=np.int32),
            )
        if solver.acceleration_limits is not None:
            self.core.set_acceleration_limits(
                np.ascontiguousarray(solver.acceleration_limits, dtype=float), ACCELERATION_SLACK
            )
        self.diag = np.zeros(DIAG_SIZE)
        self.run = self._run
        self._obstacles: tuple = ()
        self._obs_set: ObstacleSet | None = None
        self._shape_key: tuple = ()

    def _use(self, obs: ObstacleSet) -> None:
        """Hand the obstacles to the core when they differ from the last call's."""
        if obs is self._obs_set:
            return
        # a copy of the last set shares its obstacle tuple (Controller.sensed): O(1), not O(K)
        same = obs.obstacles is self._obstacles or (
            len(obs.obstacles) == len(self._obstacles)
            and all(a is b for a, b in zip(obs.obstacles, self._obstacles, strict=True))
        )
        if not same or self._obs_set is None:
            # new objects of the same shapes (e.g. rebuilt at new positions on every call):
            # the core's Coal shapes still fit, only the positions (passed per step) differ
            key = _shape_key(obs)
            if key != self._shape_key or self._obs_set is None:
                self.core.set_obstacles(*_obstacle_arrays(obs))
                self._shape_key = key
            self._obstacles = obs.obstacles
        self._obs_set = obs

    def _place(self, obs: ObstacleSet, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Hand ``obs`` to the core; their centres and velocities at ``t``, shapes (K, 3)."""
        self._use(obs)
        if obs.all_static:
            return obs.center0, obs.velocity0
        return obs.positions(t), obs.velocities(t)

    def step(
        self,
        q: np.ndarray,
        xdot: np.ndarray,
        obs: ObstacleSet,
        t: float,
        state: SolverState | None = None,
    ) -> StepResult:
        """The step on validated inputs (as ``AvoidanceSolver._step``).

        ``state`` (the previous step's, or ``None``) passes its time, executed velocity and
        filtered obstacle velocities to the core; the step's own are returned in ``diagnostics.state``.
        """
        pos, vel = self._place(obs, t)
        dq = np.empty(self.nv)
        vel_out = np.empty((len(obs), 3))
        flat = vel_out.reshape(-1)  # a view: the core writes (3K,)
        if state is None:
            prev, has_state, dt, prev_dq = _NO_VELOCITY, False, 0.0, _NO_DQ
        else:
            prev = np.ascontiguousarray(state.obstacle_velocity, dtype=float).reshape(-1, 3)
            has_state, dt = True, float(t) - float(state.t)
            prev_dq = np.ascontiguousarray(state.dq, dtype=float)  # the velocity executed
        filtered = self.core.step(
            q, xdot, pos, vel, prev, has_state, dt, prev_dq, dq, self.diag, flat
        )
        return StepResult(dq, self.diagnostics(t, dq, vel_out if filtered else _NO_VELOCITY))

    def try_step(self, q, xdot, obstacles, t, state=None) -> StepResult | None:
        """The public step without Python-side validation, or ``None`` to take the checked path.

        Runs when ``q`` and ``xdot`` are contiguous float64 vectors, ``obstacles`` an
        :class:`ObstacleSet` and ``t`` a finite number; the core checks sizes and finiteness
        and steps only if they hold, so invalid input reaches the Python validation (and
        its errors) unchanged.
        """
        if state is not None or type(obstacles) is not ObstacleSet or type(t) not in (float, int):
            return None  # a state takes the checked path (its validation)
        if not math.isfinite(t):
            return None
        pos, vel = self._place(obstacles, t)
        dq = np.empty(self.nv)
        vel_out = np.empty((len(obstacles), 3))
        flat = vel_out.reshape(-1)
        try:
            status = self.core.step_checked(q, xdot, pos, vel, dq, self.diag, flat)
        except TypeError:  # not float64 vectors: let the checked path convert or reject
            return None
        if status & 7:
            return None
        return StepResult(dq, self.diagnostics(t, dq, vel_out if status else _NO_VELOCITY))

    def min_distance(self, q: np.ndarray, obs: ObstacleSet, t: float) -> tuple[float, int, int]:
        """The exact minimum link-obstacle distance at ``q`` (the core's screen and Coal).

        Writes the forward kinematics of ``q`` into the solver's ``data``. The core's
        branch and bound (the link-frame lower bounds, Coal in their order), the same
        result as :meth:`~pinavoid.distance.DistanceScreen.closest`.

        Args:
            q: configuration, shape (nq,), float64.
            obs: the obstacles (handed to the core when their shapes change).
            t: time [s] (places moving obstacles).

        Returns:
            ``(distance [m], link_index, obstacle_index)``; ``(inf, -1, -1)`` without
            obstacles. ``self.core.n_narrow`` is the number of Coal calls it made.
        """
        pos, _ = self._place(obs, t)
        return self.core.min_distance(q, pos)

    def _run(self, q0, inputs: dict, rec: dict, report_every: int, progress) -> None:
        """The simulation loop in C++ (see :func:`pinavoid.simulate.simulate`)."""
        self._use(inputs.pop("obstacles"))
        self.core.run(np.ascontiguousarray(q0, dtype=float), inputs, rec, report_every, progress)

    def diagnostics(
        self, t: float, dq: np.ndarray, obstacle_velocity: np.ndarray = _NO_VELOCITY
    ) -> StepDiagnostics:
        """The :class:`StepDiagnostics` of the last step (at ``t``, velocity ``dq``).

        Built from the diagnostics array; ``state`` carries ``t``, ``dq`` and the step's
        filtered obstacle velocities, shape (K, 3) or (0, 3) when there are none.
        """
        d = self.diag
        v = d.tolist()
        closest = None
        if v[9] == 1.0:
            li = int(v[11])
            c = d[14:29].copy()  # one copy; the records' vectors are views of it
            closest = PairDistance(
                v[10],
                self.capsules[li].link,
                li,
                int(v[12]),
                int(v[13]),
                c[0:3],
                c[3:6],
                c[6:9],
                c[9:12],
                c[12:15],
            )
        mode = MODES[int(v[4])]
        return StepDiagnostics(
            v[0],
            v[1],
            v[2],
            v[3],
            mode,
            v[5],
            closest,
            int(v[6]),
            v[7],
            v[8],
            self_clearance=v[31],
            nonfinite=v[32] == 1.0,
            safety_weight=v[30],
            accel_scale=v[33],
            state=SolverState(float(t), dq, obstacle_velocity),
        )
