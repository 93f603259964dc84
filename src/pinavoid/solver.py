r"""The solver: gradient projection with distance-switched gains and adaptive DLS (paper eqs. 8-18).

One :meth:`AvoidanceSolver.step` maps (configuration, commanded task velocity, obstacles,
time) to a joint velocity and a :class:`StepDiagnostics` record:

.. math::

    \dot q = J_1 \dot x + a\,[N P]^{\dagger}_{\lambda}\,(b\,v_{esc} + v_{obs} - N J_1 \dot x),
    \qquad J_1 = J^\top (J J^\top + C^2 I)^{-1}, \quad P = I - J^+ J,

where :math:`J` is the task Jacobian (rows of Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame
Jacobian of the end effector), :math:`N` stacks the normal rows :math:`n^\top J_S` of the
point Jacobian :math:`J_S` at the mark point S of each active link-obstacle pair (paper
eq. 8, projected on the escape normal :math:`n`), and :math:`[\,\cdot\,]^\dagger_\lambda`
is a damped pseudo-inverse whose damping grows as the singular values of :math:`NP` vanish
(the algorithmic singularity the paper leaves open). With ``formulation="point"`` the
full point velocity :math:`J_S` is used, as printed in eq. 11, with
:math:`\dot x_S = b\,v_{esc}\,n`.

The damping follows eq. 17, :math:`C^2 = C_0^2 (1 - \sigma_m/\sigma_0)` for
:math:`\sigma_m < \sigma_0`, or its C¹ variant :math:`C_0^2 (1 - \sigma_m/\sigma_0)^2`.

Gains (eq. 13, read with the text): :math:`a = A` inside the dangerous zone
:math:`d < d_1` (the avoidance term is on: S stops approaching), :math:`b = B` inside the
extremely dangerous zone :math:`d < d_2 < d_1` (S is also pushed away at
:math:`B\,v_{esc}`). ``gain_mapping="printed"`` swaps the thresholds as eq. 13 is printed.

Everything the solver needs per step is preallocated in the solver object; the step is a
function of its arguments only (the solver's Pinocchio data is scratch space).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ._validate import finite_float, finite_vector, positive
from .distance import DistanceScreen, PairDistance
from .errors import CoreUnavailable, InvalidInput
from .limits import joint_limit_velocity
from .obstacles import Obstacle, ObstacleSet, as_obstacle_set
from .robot import Robot

__all__ = [
    "BACKENDS",
    "METHODS",
    "MODES",
    "OPTION_CHOICES",
    "TASK_KINDS",
    "AvoidanceSolver",
    "SolverOptions",
    "StepDiagnostics",
    "StepResult",
    "damped_inverse_apply",
    "damping",
    "gains",
]

#: Solver methods: the paper's eq. 18, eq. 12 (pseudo-inverse + avoidance), DLS only, plain J⁺.
METHODS = ("dls+avoid", "pinv+avoid", "dls", "pinv")
#: Task kinds and the rows of the 6-D LOCAL_WORLD_ALIGNED frame Jacobian they use.
TASK_KINDS = {"planar": (0, 1), "position": (0, 1, 2), "pose": (0, 1, 2, 3, 4, 5)}
#: Per-step modes reported in :class:`StepDiagnostics` (index = code stored in runs).
MODES = ("tracking", "avoiding", "safety", "plain")
#: The valid values of every choice option (the compiled core numbers them in this order).
OPTION_CHOICES = {
    "gain_mapping": ("text", "printed"),
    "gain_profile": ("step", "smooth"),
    "formulation": ("normal", "point"),
    "nullspace_reference": ("J1", "pinv"),
    "multi": ("closest", "all"),
    "damping_law": ("linear", "quadratic"),
    "ns_damping_law": ("linear", "quadratic"),
    "geometry": ("capsule", "mesh"),
}
#: Step implementations: the compiled core (default where the options allow) and numpy.
BACKENDS = ("core", "python")


@dataclass(frozen=True)
class SolverOptions:
    r"""Every parameter of the solver, validated on construction.

    Attributes:
        method: one of :data:`METHODS`; ``"dls+avoid"`` is the paper's eq. 18,
            ``"pinv"`` the plain pseudo-inverse used for the "before" runs.
        d1: dangerous-zone distance [m]: the avoidance term switches on below it.
        d2: extremely-dangerous-zone distance [m], ``0 < d2 < d1``: the escape gain
            switches on below it.
        gain_a: A, the value of gain a in its zone (dimensionless).
        gain_b: B, the value of gain b in its zone (dimensionless).
        gain_mapping: ``"text"`` (a switched by d1, b by d2: both gains matter) or
            ``"printed"`` (eq. 13 as printed: a by d2, b by d1).
        gain_profile: ``"step"`` (eq. 13) or ``"smooth"`` (C¹ smoothstep ramps: a from
            0 at the outer threshold to A at the inner one, b from 0 at its threshold to B
            at contact).
        escape_speed: :math:`v_{esc}`, speed of S along the normal when b = 1 [m/s].
        obstacle_feedforward: add the obstacle's approach speed along the normal to the
            escape velocity of S (moving obstacles).
        formulation: ``"normal"`` (1-D per pair along the normal, default) or
            ``"point"`` (full point velocity of S, eq. 11).
        nullspace_reference: ``"J1"`` (the term cancels the velocity the damped task
            motion gives S, default) or ``"pinv"`` (eq. 18 as printed, :math:`J_S J^+\dot x`).
        multi: ``"closest"`` (the paper: only the closest pair) or ``"all"`` (every pair
            within the activation distance contributes one row).
        sigma0: :math:`\sigma_0`, singular value below which DLS damping starts [m/rad].
        c0: :math:`C_0`, maximum damping [m/rad].
        damping_law: ``"linear"`` (eq. 17) or ``"quadratic"`` (C¹: squared ratio).
        ns_sigma0: singular value of :math:`NP` below which the avoidance inverse is
            damped [m/rad].
        ns_c0: maximum damping of the avoidance inverse [m/rad].
        ns_damping_law: damping law of the avoidance inverse (default C¹ ``"quadratic"``).
        max_joint_speed: uniform joint speed limit [rad/s] (``None``: none).
        use_velocity_limits: also respect the URDF velocity limits (not with ``"pinv"``,
            the unlimited reference; ``max_joint_speed`` applies to every method).
        joint_limit_margin: distance to a position limit [rad or m] below which a
            null-space velocity pushes the joint back (``None``: off; see
            :func:`pinavoid.limits.joint_limit_velocity`).
        joint_limit_gain: speed of that push at the limit [rad/s or m/s].
        safety_distance: hard minimum clearance [m]; below it avoidance takes priority
            over tracking (``None`` disables the safety-priority mode).
        geometry: ``"capsule"`` or ``"mesh"`` for the narrow phase.
        rank_tol: singular values below ``rank_tol`` are treated as zero when forming
            :math:`P = I - J^+ J` and in the plain pseudo-inverse.
    """

    method: str = "dls+avoid"
    d1: float = 0.03
    d2: float = 0.015
    gain_a: float = 1.0
    gain_b: float = 1.0
    gain_mapping: str = "text"
    gain_profile: str = "step"
    escape_speed: float = 0.05
    obstacle_feedforward: bool = True
    formulation: str = "normal"
    nullspace_reference: str = "J1"
    multi: str = "closest"
    sigma0: float = 0.04
    c0: float = 0.04
    damping_law: str = "linear"
    ns_sigma0: float = 0.02
    ns_c0: float = 0.02
    ns_damping_law: str = "quadratic"
    max_joint_speed: float | None = None
    use_velocity_limits: bool = True
    safety_distance: float | None = None
    joint_limit_margin: float | None = None
    joint_limit_gain: float = 0.5
    geometry: str = "capsule"
    rank_tol: float = 1e-10

    def __post_init__(self):
        for name, valid in {"method": METHODS, **OPTION_CHOICES}.items():
            if getattr(self, name) not in valid:
                raise InvalidInput(
                    f"options.{name}", f"expected one of {list(valid)}, got {getattr(self, name)!r}"
                )
        for name in ("d1", "d2", "sigma0", "ns_sigma0", "rank_tol"):
            positive(f"options.{name}", getattr(self, name))
        for name in ("gain_a", "gain_b", "escape_speed", "c0", "ns_c0"):
            positive(f"options.{name}", getattr(self, name), allow_zero=True)
        if self.d2 >= self.d1:
            raise InvalidInput(
                "options.d2",
                f"must be < d1 (inner zone inside the outer one), got d2={self.d2} >= d1={self.d1}",
            )
        if self.max_joint_speed is not None:
            positive("options.max_joint_speed", self.max_joint_speed)
        if self.joint_limit_margin is not None:
            positive("options.joint_limit_margin", self.joint_limit_margin)
        positive("options.joint_limit_gain", self.joint_limit_gain, allow_zero=True)
        if self.safety_distance is not None:
            sd = finite_float("options.safety_distance", self.safety_distance)
            if sd >= self.d1:
                raise InvalidInput("options.safety_distance", f"must be < d1={self.d1}, got {sd}")
        for name in ("obstacle_feedforward", "use_velocity_limits"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInput(
                    f"options.{name}", f"expected true/false, got {getattr(self, name)!r}"
                )

    @property
    def avoids(self) -> bool:
        """True when the method includes obstacle avoidance."""
        return self.method.endswith("+avoid")

    @property
    def damps(self) -> bool:
        """True when the method uses adaptive DLS."""
        return self.method.startswith("dls")

    @property
    def activation_distance(self) -> float:
        """Distance below which a pair can influence the step [m]."""
        return max(self.d1, self.d2)

    def to_dict(self) -> dict:
        """Plain dict of every option."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "options") -> SolverOptions:
        """Build from a dict, rejecting unknown keys (named with ``where``)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InvalidInput(f"{where}.{unknown[0]}", f"unknown option; valid: {sorted(known)}")
        return cls(**d)

    def replace(self, **changes) -> SolverOptions:
        """A copy with some options changed (validated again)."""
        return replace(self, **changes)


class StepDiagnostics(NamedTuple):
    r"""What one solver step did.

    Attributes:
        sigma_min: smallest singular value of the task Jacobian :math:`\sigma_m`.
        damping: DLS damping :math:`C^2` (eq. 17).
        gain_a: gain a of the closest pair (eq. 13).
        gain_b: gain b of the closest pair (eq. 13).
        mode: one of :data:`MODES`.
        clearance: distance of the closest pair within the activation distance [m]
            (``inf`` when none is in range).
        closest: that pair, or ``None``.
        n_active: number of pairs contributing to the avoidance term.
        scale: factor (<= 1) applied to meet joint speed limits.
        ns_sigma_min: smallest singular value of :math:`NP` (``nan`` when inactive).
    """

    sigma_min: float
    damping: float
    gain_a: float
    gain_b: float
    mode: str
    clearance: float
    closest: PairDistance | None
    n_active: int
    scale: float
    ns_sigma_min: float


class StepResult(NamedTuple):
    """Joint velocity and diagnostics of one step.

    Attributes:
        dq: joint velocity, shape (nv,) [rad/s].
        diagnostics: a :class:`StepDiagnostics`.
    """

    dq: np.ndarray
    diagnostics: StepDiagnostics


# --------------------------------------------------------------------------- pieces


def damping(sigma_min: float, sigma0: float, c0: float, law: str = "linear") -> float:
    r"""DLS damping :math:`C^2` for the smallest singular value (paper eq. 17).

    .. math::

        C^2 = \begin{cases} C_0^2\,(1 - \sigma_m/\sigma_0) & \sigma_m < \sigma_0 \\
        0 & \sigma_m \ge \sigma_0 \end{cases}

    ``law="quadratic"`` uses :math:`C_0^2 (1 - \sigma_m/\sigma_0)^2`, whose derivative
    is continuous at :math:`\sigma_0`.

    Args:
        sigma_min: :math:`\sigma_m` >= 0.
        sigma0: :math:`\sigma_0` > 0.
        c0: :math:`C_0` >= 0.
        law: ``"linear"`` or ``"quadratic"``.

    Returns:
        :math:`C^2` >= 0.
    """
    if sigma_min >= sigma0:
        return 0.0
    ratio = 1.0 - max(sigma_min, 0.0) / sigma0
    return c0 * c0 * (ratio if law == "linear" else ratio * ratio)


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def gains(distance: float, opts: SolverOptions) -> tuple[float, float]:
    """Gains (a, b) at a clearance ``distance`` [m] (paper eq. 13, see :class:`SolverOptions`)."""
    d_a, d_b = (opts.d1, opts.d2) if opts.gain_mapping == "text" else (opts.d2, opts.d1)
    if opts.gain_profile == "step":
        a = opts.gain_a if distance < d_a else 0.0
        b = opts.gain_b if distance < d_b else 0.0
        return a, b
    inner = min(d_a, d_b)
    a = (
        opts.gain_a * _smoothstep((d_a - distance) / max(d_a - inner, 1e-12))
        if d_a > inner
        else (opts.gain_a * _smoothstep((d_a - distance) / d_a))
    )
    b = opts.gain_b * _smoothstep((d_b - distance) / d_b)
    return a, b


def damped_inverse_apply(
    M: np.ndarray, e: np.ndarray, sigma0: float, c0: float, law: str = "quadratic"
) -> tuple[np.ndarray, float]:
    r"""Apply a singular-value-wise damped pseudo-inverse of ``M`` to ``e``.

    .. math::

        M^\dagger_\lambda e = \sum_i \frac{\sigma_i}{\sigma_i^2 + \lambda(\sigma_i)^2}
        \,v_i\,u_i^\top e, \qquad \lambda(\sigma)^2 = \text{damping}(\sigma, \sigma_0, c_0)

    Each factor tends to 0 as :math:`\sigma_i \to 0` when :math:`c_0 > 0`, so the result
    is continuous through rank changes and bounded by
    :math:`\|e\| \max_\sigma \sigma/(\sigma^2 + \lambda(\sigma)^2)`.

    Args:
        M: shape (k, n).
        e: shape (k,).
        sigma0: damping threshold.
        c0: maximum damping.
        law: damping law (see :func:`damping`).

    Returns:
        ``(x, sigma_min)``: x of shape (n,), and the smallest singular value of M.
    """
    k = M.shape[0]
    if k == 1:
        g = M[0]
        s2 = float(g @ g)
        s = math.sqrt(s2)
        lam2 = damping(s, sigma0, c0, law)
        denom = s2 + lam2
        if denom <= 1e-300:
            return np.zeros(M.shape[1]), s
        return g * (float(e[0]) / denom), s
    U, S, Vt = np.linalg.svd(M, full_matrices=False)
    factors = np.empty_like(S)
    for i, s in enumerate(S.tolist()):
        denom = s * s + damping(s, sigma0, c0, law)
        factors[i] = s / denom if denom > 1e-300 else 0.0
    return Vt.T @ (factors * (U.T @ e)), float(S[-1]) if len(S) else 0.0


def _point_jacobian(J6: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Linear Jacobian of a point at offset r from a frame, from its LWA 6-D Jacobian."""
    Jv, Jw = J6[:3], J6[3:]
    # v_S = v_O + w x r = v_O - r x w
    return Jv - np.array(
        [
            r[1] * Jw[2] - r[2] * Jw[1],
            r[2] * Jw[0] - r[0] * Jw[2],
            r[0] * Jw[1] - r[1] * Jw[0],
        ]
    )


# --------------------------------------------------------------------------- solver


def _load_core():
    """Import the compiled step (raises :class:`~pinavoid.errors.CoreUnavailable`)."""
    from ._core.step import CoreStep, unsupported

    return CoreStep, unsupported



class AvoidanceSolver:
    """Obstacle- and singularity-avoiding redundancy resolution for one robot and task.

    Args:
        robot: the robot (see :func:`pinavoid.load_robot`).
        task: ``"planar"`` (x, y of the end effector), ``"position"`` (3-D) or
            ``"pose"`` (6-D twist of the end-effector frame: linear velocity of its origin
            and angular velocity, both in world axes).
        options: a :class:`SolverOptions` (defaults if omitted).
        backend: ``"core"`` (default: the compiled step, :mod:`pinavoid._core`; options it
            does not implement, ``geometry="mesh"`` and ``formulation="point"``, run the
            Python step) or ``"python"`` (the numpy step, the readable reference).
            :attr:`backend` tells which one runs and :attr:`fallback_reason` why not the
            core. A source tree without a build warns and runs the Python step; a core
            built against another pin raises :class:`~pinavoid.errors.CoreUnavailable`.
    """

    def __init__(
        self,
        robot: Robot,
        task: str = "position",
        options: SolverOptions | None = None,
        backend: str = "core",
    ):
        if task not in TASK_KINDS:
            raise InvalidInput("task", f"expected one of {list(TASK_KINDS)}, got {task!r}")
        self.robot = robot
        self.task = task
        self.rows = list(TASK_KINDS[task])
        self.options = options if options is not None else SolverOptions()
        if not isinstance(self.options, SolverOptions):
            raise InvalidInput(
                "options", f"expected SolverOptions, got {type(self.options).__name__}"
            )
        self.model = robot.model
        self.data = robot.model.createData()
        self.screen = DistanceScreen(robot, self.options.geometry)
        nv = robot.nv
        self._eye = np.eye(nv)
        limits = np.full(nv, np.inf)
        # the plain pseudo-inverse (the paper's "before" runs) ignores the URDF limits; an
        # explicit max_joint_speed applies to every method
        if self.options.use_velocity_limits and self.options.method != "pinv":
            limits = np.minimum(limits, robot.velocity_limits)
        if self.options.max_joint_speed is not None:
            limits = np.minimum(limits, self.options.max_joint_speed)
        self.velocity_limits = limits
        self._has_limits = bool(np.any(np.isfinite(limits)))
        self._q_lo, self._q_hi = robot.position_limits
        if backend not in BACKENDS:
            raise InvalidInput("backend", f"expected one of {list(BACKENDS)}, got {backend!r}")
        self._core = None
        self.backend = "python"
        self.fallback_reason: str | None = None
        if backend == "core":
            try:
                CoreStep, unsupported = _load_core()
            except CoreUnavailable as exc:
                if exc.built_against is not None:
                    raise  # built against another pin: a broken install, say so
                # a source tree without a build: the Python step, with a warning
                warnings.warn(f"{exc}; using the Python step", RuntimeWarning, stacklevel=2)
                self.fallback_reason = exc.reason
            else:
                self.fallback_reason = unsupported(self.options, robot)
                if self.fallback_reason is None:
                    self._core = CoreStep(self)
                    self.backend = "core"

    @property
    def task_dim(self) -> int:
        """Dimension m of the task velocity."""
        return len(self.rows)

    def task_jacobian(self, q) -> np.ndarray:
        """Task Jacobian at ``q``, shape (m, nv)."""
        q = self.robot.check_q(q)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(
            self.model, self.data, self.robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED
        )[self.rows]

    def task_position(self, q) -> np.ndarray:
        """End-effector position at ``q``, shape (3,) [m]."""
        return self.robot.ee_position(q)

    def point_jacobian(self, pair: PairDistance) -> np.ndarray:
        """Linear Jacobian of the mark point S of ``pair``, shape (3, nv), in world axes.

        Valid for the kinematic state of the last step (or :meth:`task_jacobian`) call.
        """
        Jj = pin.getJointJacobian(self.model, self.data, pair.joint_id, pin.LOCAL_WORLD_ALIGNED)
        r = pair.point_link - self.data.oMi[pair.joint_id].translation
        return _point_jacobian(Jj, r)

    # ------------------------------------------------------------------ the step
    def step(
        self,
        q,
        xdot,
        obstacles: ObstacleSet | Sequence[Obstacle] | Obstacle | None = None,
        t: float = 0.0,
    ) -> StepResult:
        """One step: joint velocity for the commanded task velocity.

        Args:
            q: configuration, shape (nq,).
            xdot: commanded task velocity, shape (m,) [m/s] (and [rad/s] for pose).
            obstacles: obstacles (list, one, or an :class:`ObstacleSet` to avoid repacking).
            t: time [s] (places moving obstacles).

        Returns:
            A :class:`StepResult`; ``dq`` is always finite.
        """
        if self._core is not None:  # float64 vectors and an ObstacleSet: checked in C++
            res = self._core.try_step(q, xdot, obstacles, t)
            if res is not None:
                return res
        q = self.robot.check_q(q)
        xdot = finite_vector("xdot", xdot, self.task_dim)
        t = finite_float("t", t)
        obs = as_obstacle_set(obstacles)
        return self._step(q, xdot, obs, t)

    def normal_row(self, pair: PairDistance) -> np.ndarray:
        r"""The avoidance row :math:`n^\top J_S` of ``pair``, shape (nv,).

        With :math:`r` the offset of S from the origin of the joint frame and the joint's
        ``LOCAL_WORLD_ALIGNED`` Jacobian :math:`(J_v; J_\omega)`,
        :math:`v_S = J_v\dot q + \omega \times r`, so

        .. math::

            n^\top J_S = n^\top J_v + (r \times n)^\top J_\omega
                       = \begin{pmatrix} n \\ r \times n \end{pmatrix}^{\!\top} J_{joint},

        one (6,) x (6, nv) product instead of forming the (3, nv) :math:`J_S`.
        Valid for the kinematic state of the last step.
        """
        Jj = pin.getJointJacobian(self.model, self.data, pair.joint_id, pin.LOCAL_WORLD_ALIGNED)
        n0, n1, n2 = pair.normal.tolist()
        r0, r1, r2 = (pair.point_link - self.data.oMi[pair.joint_id].translation).tolist()
        w = np.array([n0, n1, n2, r1 * n2 - r2 * n1, r2 * n0 - r0 * n2, r0 * n1 - r1 * n0])
        return w @ Jj

    def _step(self, q: np.ndarray, xdot: np.ndarray, obs: ObstacleSet, t: float) -> StepResult:
        """The step on validated inputs, by the backend in use."""
        if self._core is not None:
            return self._core.step(q, xdot, obs, t)
        return self._step_python(q, xdot, obs, t)

    def _step_python(
        self, q: np.ndarray, xdot: np.ndarray, obs: ObstacleSet, t: float
    ) -> StepResult:
        """The numpy step (the reference of the compiled one)."""
        o = self.options
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        # the task rows are always the first m rows of the 6-D frame Jacobian
        J = pin.getFrameJacobian(model, data, self.robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)[
            : len(self.rows)
        ]
        m, n = J.shape
        # thin SVD: only the first min(m, n) singular vectors are ever used
        U, S, Vt = np.linalg.svd(J, full_matrices=False)
        sigma_min = float(S[-1]) if m <= n else 0.0
        smax = float(S[0]) if len(S) else 0.0
        tol = o.rank_tol * max(1.0, smax)
        rank = int(np.count_nonzero(S > tol))
        utx = U.T @ xdot
        # DLS factors s / (s^2 + C^2), or the pseudo-inverse's 1/s above the rank tolerance
        c2 = damping(sigma_min, o.sigma0, o.c0, o.damping_law) if o.damps else 0.0
        finv = np.array([1.0 / s if s > tol else 0.0 for s in S.tolist()])
        f = S / (S * S + c2) if c2 > 0 else finv
        dq_task = Vt.T @ (f * utx)
        if o.joint_limit_margin is not None and o.method != "pinv":
            # push away from the position limits inside the task's null space (P v)
            v_lim = joint_limit_velocity(
                q, self._q_lo, self._q_hi, o.joint_limit_margin, o.joint_limit_gain
            )
            if v_lim.any():
                Vr = Vt[:rank]
                dq_task = dq_task + (v_lim - Vr.T @ (Vr @ v_lim))

        if o.method == "pinv" or o.method == "dls":
            mode = "plain" if o.method == "pinv" else "tracking"
            return self._result(dq_task, sigma_min, c2, 0.0, 0.0, mode, math.inf, None, 0)

        # -------- obstacle avoidance in the null space of the task
        if o.multi == "closest":
            closest = self.screen.closest_within(data, obs, t, o.activation_distance)
            pairs = () if closest is None else (closest,)
        else:
            pairs = self.screen.compute(data, obs, t, o.activation_distance).pairs
            closest = pairs[0] if pairs else None
        clearance = closest.distance if closest is not None else math.inf
        if closest is None:
            return self._result(dq_task, sigma_min, c2, 0.0, 0.0, "tracking", clearance, None, 0)
        a0, b0 = gains(clearance, o)
        rows, targets, weights = [], [], []
        for p in pairs:  # one pair for multi="closest", every pair in range for "all"
            a, b = gains(p.distance, o)
            if a <= 0.0:
                continue
            speed = b * o.escape_speed
            if o.obstacle_feedforward:
                speed += max(float(p.obstacle_velocity @ p.normal), 0.0)
            if o.formulation == "normal":
                rows.append(self.normal_row(p))
                targets.append(speed)
                weights.append(a)
            else:
                sel = [0, 1] if self.task == "planar" else [0, 1, 2]
                Jp = self.point_jacobian(p)[sel]
                rows.extend(Jp)
                targets.extend((speed * p.normal[sel]).tolist())
                weights.extend([a] * len(sel))
        if not rows:
            return self._result(dq_task, sigma_min, c2, a0, b0, "tracking", clearance, closest, 0)
        N = np.array(rows)
        target = np.array(targets)
        safety = o.safety_distance is not None and clearance < o.safety_distance
        if safety:
            dq = self._safety_step(J, xdot, N, target, c2)
            return self._result(
                dq, sigma_min, c2, a0, b0, "safety", clearance, closest, len(weights)
            )
        # null-space projector of the task: P = I - V_r V_r^T
        Vr = Vt[:rank]
        P = self._eye - Vr.T @ Vr
        if o.nullspace_reference == "J1":
            ref = N @ dq_task
        else:
            ref = N @ (Vt.T @ (finv * utx))
        # rows weighted by sqrt(a_i / a_max); all weights equal (one pair) leaves them as is
        a_max = max(weights)
        M = N @ P
        e = target - ref
        if min(weights) < a_max:
            sw = np.sqrt(np.array(weights) / a_max)
            M *= sw[:, None]
            e *= sw
        h, ns_sigma = damped_inverse_apply(M, e, o.ns_sigma0, o.ns_c0, o.ns_damping_law)
        dq = dq_task + a_max * (P @ h)
        return self._result(
            dq, sigma_min, c2, a0, b0, "avoiding", clearance, closest, len(weights), ns_sigma
        )

    def _result(
        self, dq, sigma_min, c2, a, b, mode, clearance, closest, n_active, ns_sigma=math.nan
    ) -> StepResult:
        """Apply the joint speed limits and package the step's diagnostics."""
        dq, scale = self._limit(dq)
        return StepResult(
            dq,
            StepDiagnostics(
                sigma_min, c2, a, b, mode, clearance, closest, n_active, scale, ns_sigma
            ),
        )

    def _safety_step(
        self, J: np.ndarray, xdot: np.ndarray, N: np.ndarray, target: np.ndarray, c2: float
    ):
        """Avoidance first, task in the null space of the avoidance rows."""
        o = self.options
        dq_avoid, _ = damped_inverse_apply(N, target, o.ns_sigma0, o.ns_c0, o.ns_damping_law)
        _, S, Vt = np.linalg.svd(N, full_matrices=True)
        r = int(np.count_nonzero(S > o.rank_tol * max(1.0, float(S[0]) if len(S) else 0.0)))
        Vr = Vt[:r]
        P_N = self._eye - Vr.T @ Vr
        dq_task, _ = damped_inverse_apply(
            J @ P_N, xdot - J @ dq_avoid, o.sigma0, o.c0, o.damping_law
        )
        return dq_avoid + P_N @ dq_task

    def _limit(self, dq: np.ndarray) -> tuple[np.ndarray, float]:
        if not np.isfinite(dq).all():
            dq = np.zeros_like(dq)  # cannot happen for finite input; never return NaN
        if not self._has_limits:
            return dq, 1.0
        ratio = float((np.abs(dq) / self.velocity_limits).max())
        if ratio > 1.0:
            return dq / ratio, 1.0 / ratio
        return dq, 1.0
