r"""Joint position limits: a repulsive null-space velocity and a step clamp that keeps q inside.

Two pure functions, meant to be hooked into the solver and the simulator:

* :func:`joint_limit_velocity` is a secondary-task velocity that pushes joints away from
  their limits once they are within ``margin`` of them. Projected on the task null space
  (:math:`\dot q \mathrel{+}= P\,v_{lim}`, :math:`P = I - J^+ J`) it does not disturb the
  end-effector task:

  .. math::

      v_i = g\,\Big(\rho\big(\tfrac{m - (q_i - l_i)}{m}\big)
            - \rho\big(\tfrac{m - (u_i - q_i)}{m}\big)\Big), \qquad
      \rho(s) = \mathrm{clip}(s, 0, 1)^2,

  so :math:`v_i = 0` farther than :math:`m` from both limits, grows smoothly (C¹) to
  :math:`\pm g` at the limit, and points into the admissible interval.

* :func:`clamp_step` makes a joint velocity consistent with the limits for one explicit
  Euler step: :math:`q + \dot q\,\Delta t \in [l, u]`. The returned velocity is the
  velocity that is actually executed, so what is recorded is what moved the robot
  (a clamp of q after integration would record a velocity the robot did not have).

Both assume a vector space of joints (``nq == nv``: revolute and prismatic joints); joints
with an infinite limit (continuous joints) are left free on that side.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInput

__all__ = ["clamp_step", "joint_limit_velocity", "within_limits"]


def _vectors(q, lower, upper) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.asarray(q, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    if q.ndim != 1 or lo.shape != q.shape or hi.shape != q.shape:
        raise InvalidInput(
            "limits",
            f"q, lower, upper must be vectors of one shape, got {q.shape}, {lo.shape}, {hi.shape}",
        )
    if not np.all(np.isfinite(q)):
        raise InvalidInput("q", "must be finite")
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise InvalidInput("limits", "need lower <= upper (no NaN)")
    return q, lo, hi


def joint_limit_velocity(q, lower, upper, margin: float = 0.1, gain: float = 0.5) -> np.ndarray:
    r"""Repulsive joint velocity away from the position limits (see the module docstring).

    Args:
        q: configuration, shape (nv,) [rad or m].
        lower: lower limits, shape (nv,) (``-inf``: none).
        upper: upper limits, shape (nv,) (``+inf``: none).
        margin: :math:`m` > 0, distance to a limit at which the push starts [rad or m];
            on a joint whose range is narrower than ``2 * margin`` it is scaled to half
            the range so the two sides never fight over the whole range.
        gain: :math:`g` >= 0, push speed at the limit [rad/s or m/s].

    Returns:
        :math:`v`, shape (nv,); zero on joints farther than the margin from both limits.
    """
    q, lo, hi = _vectors(q, lower, upper)
    if not margin > 0 or not np.isfinite(margin):
        raise InvalidInput("margin", f"must be finite and > 0, got {margin!r}")
    if not gain >= 0 or not np.isfinite(gain):
        raise InvalidInput("gain", f"must be finite and >= 0, got {gain!r}")
    m = np.minimum(margin, np.where(np.isfinite(hi - lo), 0.5 * (hi - lo), np.inf))
    m = np.where(m > 0, m, 1.0)  # zero-width range: nothing to push (clamp_step pins it)
    with np.errstate(invalid="ignore"):
        s_lo = np.clip((m - (q - lo)) / m, 0.0, 1.0)
        s_hi = np.clip((m - (hi - q)) / m, 0.0, 1.0)
    s_lo = np.where(np.isfinite(lo), s_lo, 0.0)
    s_hi = np.where(np.isfinite(hi), s_hi, 0.0)
    return gain * (s_lo**2 - s_hi**2)


def clamp_step(q, dq, dt: float, lower, upper) -> np.ndarray:
    r"""Clip each joint's velocity so one Euler step stays inside the limits.

    .. math::

        \dot q_i' = \mathrm{clip}\Big(\dot q_i,\ \frac{l_i - q_i}{\Delta t},
        \ \frac{u_i - q_i}{\Delta t}\Big)

    A joint that starts outside its range (numerical drift) is allowed to move back in
    and never further out. Only joints that would cross a limit change; the others keep
    their velocity, so the task is disturbed only by the joints that are blocked.

    Args:
        q: configuration, shape (nv,).
        dq: joint velocity, shape (nv,) [rad/s or m/s].
        dt: time step [s] > 0.
        lower: lower limits, shape (nv,).
        upper: upper limits, shape (nv,).

    Returns:
        The executable velocity, shape (nv,): ``q + dq' * dt`` is within ``[lower, upper]``
        (up to rounding) for every joint that started inside.
    """
    q, lo, hi = _vectors(q, lower, upper)
    dq = np.asarray(dq, dtype=float)
    if dq.shape != q.shape or not np.all(np.isfinite(dq)):
        raise InvalidInput("dq", f"expected finite shape {q.shape}, got {dq.shape}")
    if not dt > 0 or not np.isfinite(dt):
        raise InvalidInput("dt", f"must be finite and > 0, got {dt!r}")
    vmin = (lo - q) / dt
    vmax = (hi - q) / dt
    # outside the range on one side: may still move inwards, never outwards
    vmax = np.where(q > hi, 0.0, vmax)
    vmin = np.where(q < lo, 0.0, vmin)
    return np.clip(dq, vmin, vmax)


def within_limits(q_series, lower, upper, tol: float = 1e-9) -> bool:
    """True when every configuration of ``q_series`` (shape (T, nv)) is inside the limits."""
    qs = np.atleast_2d(np.asarray(q_series, dtype=float))
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    return bool(np.all(qs >= lo - tol) and np.all(qs <= hi + tol))
