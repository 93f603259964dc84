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


def _same_diagnostics(a: StepDiagnostics, b: StepDiagnostics) -> None:
    """Field by field, exactly (NaN equal to NaN; arrays elementwise)."""
    for f in StepDiagnostics._fields:
        x, y = getattr(a, f), getattr(b, f)
        if f == "closest":
            assert (x is None) == (y is None)
            if x is not None:
                for g in PairDistance._fields:
                    np.testing.assert_array_equal(getattr(x, g), getattr(y, g), err_msg=g)
        elif f == "state":
            assert x.t == y.t
            np.testing.assert_array_equal(x.dq, y.dq)
            np.testing.assert_array_equal(x.obstacle_velocity, y.obstacle_velocity)
        else:
            assert x == y or (x != x and y != y), (f, x, y)


@pytest.mark.parametrize(
    "options", [SolverOptions(), SolverOptions(**PAPER_LAW)], ids=["default", "paper"]
)
def test_diagnostics_read_late_are_those_of_their_step(panda, options):
    """The fast path builds the records when they are read: after other steps, they must
    still be the step's own (a snapshot, not the core's reused buffers)."""
    solver = AvoidanceSolver(panda, "pose", options)
    if solver.backend != "core":
        pytest.skip(f"the core does not run these options: {solver.fallback_reason}")
    rng = np.random.default_rng(11)
    q = panda.q0.copy()
    xdot = np.array([0.05, 0.0, 0.02, 0.0, 0.1, 0.0])
    steps = []
    for k in range(6):
        qk = q + 0.05 * rng.standard_normal(q.shape)
        obs = ObstacleSet([_near_sphere(panda, qk, 0.3 * rng.standard_normal(3))])
        steps.append((qk, obs, 0.01 * k, solver.step(qk, xdot, obs, 0.01 * k)))
    assert all(r._diagnostics is None for *_, r in steps)  # nothing built yet
    for qk, obs, t, late in steps:
        now = solver.step(qk, xdot, obs, t)  # the same step again, read at once
        _same_diagnostics(late.diagnostics, now.diagnostics)
        np.testing.assert_array_equal(late.dq, now.dq)
        assert late.diagnostics is late.diagnostics  # built once
        assert late.diagnostics.state.dq is late.dq
    d = steps[-1][3].diagnostics
    assert d.closest is not None and d.n_active >= 1
    if options.feedforward_time_constant > 0:  # the snapshot carries the filtered velocities
        assert d.state.obstacle_velocity.shape == (1, 3)
        assert np.any(d.state.obstacle_velocity != 0.0)


def test_step_result_behaves_as_a_record(panda):
    import pickle

    solver = AvoidanceSolver(panda, "pose")
    obs = ObstacleSet([_near_sphere(panda, panda.q0, [0.1, 0.0, 0.0])])
    res = solver.step(panda.q0, np.full(6, 0.05), obs, 0.0)
    dq, diag = res  # unpacks as (dq, diagnostics)
    assert dq is res.dq and diag is res.diagnostics and len(res) == 2
    assert res[0] is dq and res[1] is diag and res[-1] is diag
    assert res._asdict() == {"dq": dq, "diagnostics": diag}
    with pytest.raises(AttributeError, match="read-only"):
        res.dq = np.zeros(7)
    with pytest.raises(AttributeError):
        res.diagnostics = diag
    back = pickle.loads(pickle.dumps(res))
    np.testing.assert_array_equal(back.dq, dq)
    _same_diagnostics(back.diagnostics, diag)
    other = res._replace(dq=np.zeros(7))
    assert type(other) is StepResult and other.diagnostics is diag and not np.any(other.dq)
    with pytest.raises(ValueError, match="valid"):
        res._replace(speed=1.0)
    assert "StepResult(dq=" in repr(res)
    eager = StepResult(dq, diag)  # what the Python step builds
    assert eager.diagnostics is diag and tuple(eager) == (dq, diag)


@pytest.mark.parametrize(
    "options",
    [SolverOptions(), SolverOptions(max_joint_acceleration=5.0), SolverOptions(**PAPER_LAW)],
    ids=["default", "accel", "paper"],
)
def test_a_step_with_a_state_takes_the_fast_path_and_matches_the_checked_one(panda, options):
    """The fast path with a state (every Controller tick) against the validated path of the
    same core: a list q cannot take the fast path, so both paths run the same step."""
    solver = AvoidanceSolver(panda, "pose", options)
    if solver.backend != "core":
        pytest.skip(f"the core does not run these options: {solver.fallback_reason}")
    rng = np.random.default_rng(5)
    q = panda.q0.copy()
    xdot = np.array([0.05, -0.02, 0.02, 0.0, 0.1, 0.0])
    state = None
    for k in range(8):
        qk = q + 0.05 * rng.standard_normal(q.shape)
        obs = ObstacleSet([_near_sphere(panda, qk, 0.3 * rng.standard_normal(3))])
        t = 0.004 * k
        fast = solver.step(qk, xdot, obs, t, state)
        assert fast._diagnostics is None  # the fast path: records not built yet
        checked = solver.step(qk.tolist(), xdot, obs, t, state)
        assert checked._diagnostics is not None  # the validated path builds them
        np.testing.assert_array_equal(fast.dq, checked.dq)
        _same_diagnostics(fast.diagnostics, checked.diagnostics)
        # the next state: the executed velocity (here a smaller one, as a clamp would give)
        state = fast.diagnostics.state._replace(dq=0.5 * fast.dq)
    if options.max_joint_acceleration is not None:
        assert fast.diagnostics.accel_scale <= 1.0
    # invalid states still raise the validated path's errors
    with pytest.raises(pinavoid.InvalidInput, match=r"state\.dq"):
        solver.step(q, xdot, obs, 0.1, state._replace(dq=np.full(7, np.nan)))
    with pytest.raises(pinavoid.InvalidInput, match=r"state\.dq"):
        solver.step(q, xdot, obs, 0.1, state._replace(dq=np.zeros(3)))
    with pytest.raises(pinavoid.InvalidInput, match="state"):
        solver.step(q, xdot, obs, 0.1, (0.0, np.zeros(7), np.zeros((0, 3))))
