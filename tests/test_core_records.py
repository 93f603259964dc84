"""The compiled step's result records: real NamedTuples, complete, and never aliasing scratch memory.

``pinavoid._core.step`` builds the records with ``tuple.__new__`` (no Python ``__new__`` per
record) and the core writes into buffers reused from call to call; these tests check that
the records are what their constructors would build and that no record changes when the
next step runs.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import pinavoid
from pinavoid.distance import PairDistance
from pinavoid.obstacles import ObstacleSet, Sphere
from pinavoid.solver import (
    PAPER_LAW,
    AvoidanceSolver,
    SolverOptions,
    SolverState,
    StepDiagnostics,
    StepResult,
)

try:
    from pinavoid._core import step as core_step
except (ImportError, pinavoid.CoreUnavailable) as exc:  # a source tree without a build
    if os.environ.get("CI"):
        raise
    pytest.skip(f"the compiled core is not usable: {exc}", allow_module_level=True)


def _near_sphere(panda, q, speed):
    """A sphere moving at ``speed`` [m/s] 3 cm from the panda's hand at ``q``."""
    p = panda.ee_position(q) + np.array([0.0, 0.0, 0.03 + 0.05 + 0.05])
    return Sphere(p, 0.05, velocity=speed)


def _records_ok(res):
    assert type(res) is StepResult and len(res) == len(StepResult._fields)
    d = res.diagnostics
    assert type(d) is StepDiagnostics and len(d) == len(StepDiagnostics._fields)
    assert d == StepDiagnostics(**d._asdict())  # what the constructor builds from the same values
    assert type(d.state) is SolverState and len(d.state) == 3
    assert d.state.dq is res.dq and d.accel_scale == 1.0
    assert isinstance(d.mode, str) and isinstance(d.n_active, int)
    assert isinstance(d.nonfinite, bool)
    if d.closest is not None:
        c = d.closest
        assert type(c) is PairDistance and len(c) == len(PairDistance._fields)
        assert isinstance(c.link, str) and isinstance(c.joint_id, int)
        assert all(np.shape(getattr(c, f)) == (3,) for f in PairDistance._fields[5:])


@pytest.mark.parametrize(
    "options", [SolverOptions(), SolverOptions(**PAPER_LAW)], ids=["default", "paper"]
)
def test_records_are_complete_namedtuples_and_survive_the_next_step(panda, options):
    solver = AvoidanceSolver(panda, "pose", options)
    if solver.backend != "core":
        pytest.skip(f"the core does not run these options: {solver.fallback_reason}")
    rng = np.random.default_rng(3)
    q = panda.q0.copy()
    obs = ObstacleSet([_near_sphere(panda, q, [0.2, -0.1, 0.05])])
    xdot = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.1])
    first = solver.step(q, xdot, obs, 0.0)  # the public fast path (no state)
    _records_ok(first)
    assert first.diagnostics.closest is not None
    keep = {f: np.array(getattr(first.diagnostics.closest, f)) for f in PairDistance._fields[5:]}
    keep_dq = first.dq.copy()
    keep_vel = np.array(first.diagnostics.state.obstacle_velocity)
    # more steps, through both paths (a state takes the checked path), other inputs
    state = first.diagnostics.state
    for k in range(1, 4):
        qk = q + 0.05 * rng.standard_normal(q.shape)
        # the same shape moving otherwise: the core keeps its obstacles and buffers
        other = ObstacleSet([_near_sphere(panda, qk, rng.standard_normal(3))])
        res = solver.step(qk, -xdot, other, 0.01 * k, state)
        _records_ok(res)
        state = res.diagnostics.state
        solver.step(qk, xdot * 0.5, other, 0.01 * k + 0.005)
    for f, v in keep.items():  # the earlier records are untouched
        np.testing.assert_array_equal(getattr(first.diagnostics.closest, f), v)
    np.testing.assert_array_equal(first.dq, keep_dq)
    np.testing.assert_array_equal(first.diagnostics.state.obstacle_velocity, keep_vel)
    if options.feedforward_time_constant > 0:  # the continuous law filters the velocities
        assert keep_vel.shape == (1, 3) and np.any(keep_vel != 0.0)
        assert state.obstacle_velocity.shape == (1, 3)


def test_a_record_layout_change_fails_at_import(monkeypatch):
    core_step._check_fields()  # the layouts match today
    bad = dict(core_step._FIELDS)
    bad[StepDiagnostics] = bad[StepDiagnostics][:-1]
    monkeypatch.setattr(core_step, "_FIELDS", bad)
    with pytest.raises(ImportError, match="StepDiagnostics"):
        core_step._check_fields()


@pytest.mark.parametrize("backend", ["core", "python"])
def test_an_integer_time_beyond_the_float_range_is_invalid_input(r3, backend):
    solver = AvoidanceSolver(r3, "planar", backend=backend)
    with pytest.raises(pinavoid.InvalidInput, match="t"):
        solver.step(r3.q0, np.zeros(2), None, 10**400)
    a = solver.step(r3.q0, np.array([0.01, 0.0]), None, 2).dq  # an int time in range runs
    b = solver.step(r3.q0, np.array([0.01, 0.0]), None, 2.0).dq
    np.testing.assert_array_equal(a, b)
