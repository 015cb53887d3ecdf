"""retime: exact time-optimality at rest to rest (closed form, Ruckig), exact and 1 ms
limits on fuzzed tasks, free waypoint derivatives, the α trade-off, fixed duration
against the previous B-spline retime, torque, determinism and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.trajectory._retime_bspline import retime_bspline
from cloudtraj.trajectory.double_s import double_s_time, rest_to_rest
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.trajectory.profiles import Quintic
from cloudtraj.trajectory.retime import (
    MAX_SAMPLES,
    RetimedTrajectory,
    RetimeInfo,
    retime,
    sample_times,
    time_scaled,
)

# ABB IRB 6640 joint limits; jerk limit 10x the acceleration limit.
VMAX = np.array([1.91, 1.57, 1.57, 3.31, 2.44, 4.09])
AMAX = np.array([5.44, 5.09, 7.29, 42.01, 27.0, 59.34])
JMAX = 10.0 * AMAX


def _waypoints(seed: int, m: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.5, 1.5, size=(m, 6))


def _check_limits(tr: PiecewisePolynomial, vmax=VMAX, amax=AMAX, jmax=JMAX) -> None:
    """Exact peaks and 0.1 ms samples (ends included) within the limits."""
    pk = tr.peaks()
    assert np.all(pk.qd <= vmax) and np.all(pk.qdd <= amax) and np.all(pk.qddd <= jmax)
    t = np.append(np.arange(0.0, float(tr.duration), 1e-4), float(tr.duration))
    s = tr.sample(t)
    for arr, lim in ((s.qd, vmax), (s.qdd, amax), (s.qddd, jmax)):
        assert np.all(np.abs(arr) <= lim)
    # At rest at both ends.
    for nu in (1, 2):
        assert np.max(np.abs(tr(0.0, nu))) < 1e-9
        assert np.max(np.abs(tr(float(tr.duration), nu))) < 1e-9


def _ruckig_time(q0, v0, a0, q1, v1, a1, vmax, amax, jmax) -> float:
    ruckig = pytest.importorskip("ruckig")
    n = len(q0)
    inp = ruckig.InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q0, v0, a0
    inp.target_position, inp.target_velocity, inp.target_acceleration = q1, v1, a1
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = vmax, amax, jmax
    traj = ruckig.Trajectory(n)
    res = ruckig.Ruckig(n).calculate(inp, traj)
    assert res in (ruckig.Result.Working, ruckig.Result.Finished)
    return float(traj.duration)


# ---------------------------------------------------------------- rest to rest (exact)
@pytest.mark.parametrize(
    ("h", "v", "a", "j", "want"),
    [
        (10.0, 1.0, 2.0, 10.0, 10.0 / 1.0 + 1.0 / 2.0 + 2.0 / 10.0),  # cruise, full accel
        (1e-3, 1.0, 2.0, 10.0, 4.0 * np.cbrt(1e-3 / 20.0)),  # pure jerk pulses
        (1.0, 1.0, 10.0, 10.0, 2.0 + 1.0),  # v·j < a²: Tj = sqrt(v/j) = 1/√10... see below
    ],
)
def test_double_s_time_closed_form(h, v, a, j, want) -> None:
    if a == 10.0:
        # v·j = 10 < a² = 100: Tj = sqrt(v/j), Ta = 2 Tj; cruise T = Ta + h/v.
        tj = np.sqrt(v / j)
        want = 2.0 * tj + h / v
    assert float(double_s_time(h, v, a, j)) == pytest.approx(want, rel=1e-12)


def test_double_s_matches_brute_force_integration() -> None:
    """The piecewise cubic reaches the goal and its time is the closed-form one."""
    q0, q1 = np.array([0.0, 1.0]), np.array([2.0, 0.7])
    v, a, j = np.array([1.0, 2.0]), np.array([3.0, 1.0]), np.array([20.0, 5.0])
    pp = rest_to_rest(q0, q1, v, a, j)
    assert float(pp.duration) == pytest.approx(
        float(np.max(double_s_time(np.abs(q1 - q0), v, a, j))), rel=1e-12
    )
    # Integrate the sampled jerk numerically (trapezoid, fine grid) and compare.
    t = np.linspace(0.0, float(pp.duration), 200_001)
    s = pp.sample(t)
    qd_num = np.concatenate([[0.0 * q0], np.cumsum((s.qdd[1:] + s.qdd[:-1]) / 2, 0)]) * (
        t[1] - t[0]
    )
    np.testing.assert_allclose(qd_num, s.qd, atol=1e-6)
    np.testing.assert_allclose(pp(pp.duration), q1, atol=1e-12)


def test_rest_to_rest_time_equals_ruckig_fuzzed() -> None:
    pytest.importorskip("ruckig")
    rng = np.random.default_rng(2024)
    z = np.zeros(6)
    for _ in range(60):
        q0, q1 = rng.uniform(-2.5, 2.5, (2, 6))
        vmax = VMAX * rng.uniform(0.3, 2.0, 6)
        amax = AMAX * rng.uniform(0.3, 2.0, 6)
        jmax = amax * rng.uniform(2.0, 50.0, 6)
        tr = retime(np.stack([q0, q1]), vmax, amax, jmax, 1.0)
        assert tr.info.method == "double-s"
        tref = _ruckig_time(q0, z, z, q1, z, z, vmax, amax, jmax)
        assert float(tr.duration) == pytest.approx(tref, rel=1e-9)
        _check_limits(tr, vmax, amax, jmax)
        np.testing.assert_allclose(tr(tr.duration), q1, atol=1e-10)


def test_rest_to_rest_beats_previous_retime() -> None:
    q = _waypoints(0, 2)
    new = retime(q, VMAX, AMAX, JMAX, 1.0)
    old = retime_bspline(q, VMAX, AMAX, JMAX, 1.0)
    # The single quintic is ~23 % slower than the bang-bang jerk optimum.
    assert float(new.duration) < 0.9 * float(old.duration)


# ---------------------------------------------------------------- through waypoints
@pytest.mark.parametrize(
    ("seed", "m", "alpha", "knots"),
    [
        (0, 3, 1.0, None),
        (1, 4, 0.9, None),
        (2, 6, 1.0, None),
        (3, 5, 0.1, None),
        (4, 3, 0.0, None),
        (5, 2, 0.5, None),
        (6, 3, 1.0, 3),
        (7, 2, 0.7, 2),
    ],
)
def test_limits_exact_and_at_1ms_fuzzed(seed: int, m: int, alpha: float, knots) -> None:
    q = _waypoints(seed, m)
    tr = retime(q, VMAX, AMAX, JMAX, alpha, knots=knots)
    assert isinstance(tr, RetimedTrajectory) and isinstance(tr.info, RetimeInfo)
    _check_limits(tr)
    info = tr.info
    np.testing.assert_allclose(tr(info.waypoint_times), q, atol=1e-10)
    np.testing.assert_allclose(np.diff(info.waypoint_times), info.intervals, rtol=1e-12)
    assert float(tr.duration) == pytest.approx(float(info.waypoint_times[-1]), rel=1e-12)
    # The reported waypoint derivatives are the trajectory's.
    np.testing.assert_allclose(tr(info.waypoint_times, 1), info.velocities, atol=1e-9)
    np.testing.assert_allclose(tr(info.waypoint_times, 2), info.accelerations, atol=1e-7)
    # C2: velocity and acceleration continuous at every inner break.
    b = tr.breaks[1:-1]  # (none when one polynomial won: the 1-piece candidate)
    for nu in (1, 2) if b.size else ():
        left = tr(b - 1e-9, nu)
        right = tr(b + 1e-9, nu)
        assert np.max(np.abs(left - right)) < 1e-5 * np.max(np.abs(tr.peaks()[nu - 1]))
    # The objective reported is eq. 6.2 of the returned trajectory.
    J = float(np.sum(tr.jerk_integral()))
    np.testing.assert_allclose(info.objective, alpha * 6 * float(tr.duration) + (1 - alpha) * J)


def test_waypoint_velocities_are_free_and_help() -> None:
    """Collinear waypoints: the via-points are flown through (not stopped at), and the
    time lies between the exact optimum (one double-S from start to goal, a lower bound:
    every motion through the via-points is also a motion from start to goal) and 1.1x it."""
    q = np.linspace(0.0, 1.0, 5)[:, None] * np.array([1.0, -0.8, 0.6, 1.2, 0.5, 2.0])
    for knots in (1, 2):
        tr = retime(q, VMAX, AMAX, JMAX, 1.0, knots=knots)
        # Every joint flies through in its direction of motion, at more than half its
        # mean speed over the whole motion (not stopping or crawling at the via-points).
        dq = q[-1] - q[0]
        V = tr.info.velocities[1:-1]
        assert np.all(np.sign(V) == np.sign(dq))
        assert np.all(np.abs(V) > 0.5 * np.abs(dq) / float(tr.duration))
        whole = float(np.max(double_s_time(np.abs(q[-1] - q[0]), VMAX, AMAX, JMAX)))
        assert whole * (1 - 1e-9) <= float(tr.duration) <= 1.1 * whole
        stops = sum(float(retime(q[i : i + 2], VMAX, AMAX, JMAX, 1.0).duration) for i in range(4))
        assert float(tr.duration) < 0.6 * stops


def test_alpha_one_at_least_ruckig_chained_with_same_states() -> None:
    """Ruckig is time-optimal per segment: with our waypoint states it can only be faster;
    our time must also beat the previous retime's minimum time."""
    pytest.importorskip("ruckig")
    for seed in (11, 12, 13):
        q = _waypoints(seed, 4)
        tr = retime(q, VMAX, AMAX, JMAX, 1.0)
        V, A = tr.info.velocities, tr.info.accelerations
        chain = sum(
            _ruckig_time(q[i], V[i], A[i], q[i + 1], V[i + 1], A[i + 1], VMAX, AMAX, JMAX)
            for i in range(3)
        )
        assert float(tr.duration) >= chain * (1 - 1e-6)
        assert float(tr.duration) < 1.5 * chain
        old = retime_bspline(q, VMAX, AMAX, JMAX, 1.0)
        assert float(tr.duration) <= float(old.duration)
        # Some limit is active: minimum time.
        pk = tr.peaks()
        top = max(np.max(pk.qd / VMAX), np.max(pk.qdd / AMAX), np.max(pk.qddd / JMAX))
        assert top > 0.999


@pytest.mark.parametrize(("P", "alpha"), [(1, 1.0), (2, 0.5), (3, 0.2)])
def test_problem_kernel_against_numpy_and_finite_differences(P: int, alpha: float) -> None:
    from cloudtraj.trajectory.retime import _Hermite

    rng = np.random.default_rng(P)
    q = rng.uniform(-1.0, 1.0, (4, 6))
    prob = _Hermite(q, np.stack([VMAX, AMAX, JMAX]), P, 16, alpha)
    z = rng.normal(size=prob.nz) * 0.3
    f, grad, c, jac, J = prob.evaluate(z)[:5]
    ref = prob.evaluate_numpy(z)
    for got, want in zip((f, grad, c, jac, J), ref, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    # J is the exact jerk integral of the trajectory the layout describes.
    pp = prob.to_pp(z)
    assert J == pytest.approx(float(np.sum(pp.jerk_integral())), rel=1e-10)
    # Gradients against central differences (the max-sample rows are smooth away from
    # a switch of the sample; none switches for steps this small at a random point).
    eps = 1e-6
    for col in rng.choice(prob.nz, 8, replace=False):
        dz = np.zeros(prob.nz)
        dz[col] = eps
        fp, _, cp, _, _ = prob.evaluate_numpy(z + dz)
        fm, _, cm, _, _ = prob.evaluate_numpy(z - dz)
        assert grad[col] == pytest.approx((fp - fm) / (2 * eps), rel=1e-5, abs=1e-6 * abs(f))
        np.testing.assert_allclose(jac[:, col], (cp - cm) / (2 * eps), rtol=1e-4, atol=1e-6)


def test_alpha_trades_time_against_jerk() -> None:
    q = _waypoints(7, 5)
    fast = retime(q, VMAX, AMAX, JMAX, 0.9)
    smooth = retime(q, VMAX, AMAX, JMAX, 0.1)
    assert fast.duration < smooth.duration
    assert np.sum(fast.jerk_integral()) > np.sum(smooth.jerk_integral())
    tmin = retime(q, VMAX, AMAX, JMAX, 1.0)
    assert tmin.duration <= fast.duration


def test_fixed_duration_no_more_jerk_than_previous_retime() -> None:
    for seed, m in ((20, 3), (21, 5)):
        q = _waypoints(seed, m)
        old = retime_bspline(q, VMAX, AMAX, JMAX, 0.5)
        T = float(old.duration)
        new = retime(q, VMAX, AMAX, JMAX, duration=T)
        assert float(new.duration) == pytest.approx(T, rel=1e-9)
        assert float(np.sum(new.jerk_integral())) <= float(np.sum(old.jerk_integral())) * (1 + 1e-6)
        _check_limits(new)


def test_repeated_waypoint_is_passed_once() -> None:
    q = _waypoints(11, 4)
    q[2] = q[1]
    tr = retime(q, VMAX, AMAX, JMAX, 0.8, w0=[1.0, 1.0, 1.0])
    ref = retime(q[[0, 1, 3]], VMAX, AMAX, JMAX, 0.8, w0=[1.0, 1.0])
    np.testing.assert_array_equal(tr.coeffs, ref.coeffs)
    assert tr.info.intervals[1] == 0.0 and tr.info.velocities.shape == (4, 6)
    np.testing.assert_allclose(tr(tr.info.waypoint_times), q, atol=1e-10)
    _check_limits(tr)


def test_piecewise_polynomial_path_input() -> None:
    q = _waypoints(30, 2)
    path = Quintic(q[0], q[1], 3.0)
    a = retime(path, VMAX, AMAX, JMAX, 1.0)
    b = retime(q, VMAX, AMAX, JMAX, 1.0)
    np.testing.assert_allclose(a.coeffs, b.coeffs, rtol=1e-12, atol=1e-12)  # q1 rounded
    assert float(a.duration) == pytest.approx(float(b.duration), rel=1e-12)


def test_deterministic_bit_identical() -> None:
    q = _waypoints(8, 5)
    a = retime(q, VMAX, AMAX, JMAX, 0.7)
    b = retime(q.copy(), VMAX.copy(), AMAX.copy(), JMAX.copy(), 0.7)
    np.testing.assert_array_equal(a.breaks, b.breaks)
    np.testing.assert_array_equal(a.coeffs, b.coeffs)


def test_constraint_callback_duration() -> None:
    q = _waypoints(10, 3)
    free = retime(q, VMAX, AMAX, JMAX, 1.0)
    dmin = 1.3 * float(free.duration)
    tr = retime(q, VMAX, AMAX, JMAX, 1.0, constraint=lambda s: [dmin - float(s.duration)])
    assert tr.info.fallback == "slowed"
    assert dmin - 1e-9 <= float(tr.duration) <= dmin * (1 + 1e-6)
    _check_limits(tr)
    with pytest.raises(NoPlanError):
        retime(q, VMAX, AMAX, JMAX, 1.0, constraint=lambda s: [1.0])


def test_robot_torque_limits_hold(robot) -> None:
    """At α = 1 this motion needs 6,960 N m on axis 2 (limit 6,300): slowed until it holds."""
    q = np.array([[0.0, -0.5, 0.0, 0.0, 0.5, 0.0], [1.5, 0.8, -1.0, 2.0, -1.0, 3.0]])
    lim = robot.limits
    args = (q, lim.velocity, lim.acceleration, 10 * lim.acceleration, 1.0)
    base = retime(*args)
    s = base.sample(sample_times(base, 1e-3))
    assert np.any(np.abs(robot.inverse_dynamics(s.q, s.qd, s.qdd)) > lim.torque)
    tr = retime(*args, robot=robot)
    assert tr.info.fallback == "slowed"
    s = tr.sample(sample_times(tr, 1e-3))
    tau = robot.inverse_dynamics(s.q, s.qd, s.qdd)
    assert np.all(np.abs(tau) <= lim.torque)
    assert float(base.duration) < float(tr.duration) < 1.5 * float(base.duration)
    _check_limits(tr, lim.velocity, lim.acceleration, 10 * lim.acceleration)


def test_sample_times() -> None:
    tr = retime(_waypoints(0, 3), VMAX, AMAX, JMAX, 1.0)
    t = sample_times(tr, 1e-3)
    assert t[0] == 0.0 and t[-1] == float(tr.duration)
    assert np.all(np.diff(t) > 0.0) and np.max(np.diff(t)) <= 1e-3 * (1 + 1e-9)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "x"):
        with pytest.raises(InputError, match="dt"):
            sample_times(tr, bad)
    with pytest.raises(InputError, match="at most 10,000,000"):
        sample_times(tr, float(tr.duration) / (MAX_SAMPLES + 5))


# ---------------------------------------------------------------- never worse (issue 26)
D2R = np.pi / 180.0
FANG_V = np.array([100, 95, 100, 150, 130, 110.0]) * D2R
FANG_A = np.array([60, 60, 75, 70, 90, 80.0]) * D2R
FANG_J = np.array([60, 66, 85, 70, 75, 70.0]) * D2R
FANG_T1 = np.array([[-10, 20, 15, 150, 30, 120], [55, 35, 30, 10, 70, 25.0]]) * D2R


def _score(tr: PiecewisePolynomial, alpha: float) -> float:
    """Eq. 6.2 recomputed from the trajectory (not from info)."""
    J = float(np.sum(tr.jerk_integral()))
    return alpha * tr.n_joints * float(tr.duration) + (1.0 - alpha) * J


@pytest.mark.parametrize("alpha", [0.999, 0.99, 0.9])
def test_fang_t1_alpha_below_one_never_worse_than_alpha_one(alpha: float) -> None:
    """Issue 26's reproducer: at α = 0.999 the answer scored 27.45 while the α = 1 answer
    scores 23.99 under the same objective. Ruckig gives the time-optimal reference."""
    fast = retime(FANG_T1, FANG_V, FANG_A, FANG_J, 1.0)
    z = np.zeros(6)
    tref = _ruckig_time(FANG_T1[0], z, z, FANG_T1[1], z, z, FANG_V, FANG_A, FANG_J)
    assert float(fast.duration) == pytest.approx(tref, rel=1e-9)
    tr = retime(FANG_T1, FANG_V, FANG_A, FANG_J, alpha)
    assert _score(tr, alpha) <= _score(fast, alpha) * (1 + 1e-12)
    assert tr.info.objective == pytest.approx(_score(tr, alpha), rel=1e-12)
    assert float(tr.duration) >= float(fast.duration) * (1 - 1e-12)  # α = 1 is the fastest
    _check_limits(tr, FANG_V, FANG_A, FANG_J)


@pytest.mark.parametrize(("seed", "m"), [(40, 4), (41, 6)])
def test_multi_waypoint_alpha_monotone_and_never_worse(seed: int, m: int) -> None:
    q = _waypoints(seed, m)
    fast = retime(q, VMAX, AMAX, JMAX, 1.0)
    for alpha in (0.999, 0.9, 0.5):
        tr = retime(q, VMAX, AMAX, JMAX, alpha)
        assert _score(tr, alpha) <= _score(fast, alpha) * (1 + 1e-12)
        assert float(tr.duration) >= float(fast.duration) * (1 - 1e-12)
        _check_limits(tr)
        # Never worse than stopping at every waypoint (double-S per segment) either.
        stops = [retime(q[i : i + 2], VMAX, AMAX, JMAX, 1.0) for i in range(m - 1)]
        T = sum(float(s.duration) for s in stops)
        J = sum(float(np.sum(s.jerk_integral())) for s in stops)
        assert tr.info.objective <= (alpha * 6 * T + (1 - alpha) * J) * (1 + 1e-12)


def _random_task(seed: int):
    """A random task: 3-6 waypoints of 2-6 joints, random v/a/j limits (rad, s)."""
    rng = np.random.default_rng(seed)
    m, n = int(rng.integers(3, 7)), int(rng.integers(2, 7))
    q = rng.uniform(-2.0, 2.0, (m, n))
    vm, am = rng.uniform(0.5, 3.0, n), rng.uniform(1.0, 20.0, n)
    return q, vm, am, am * rng.uniform(2.0, 30.0, n)


def _alpha_one_is_the_fastest(seed: int) -> None:
    q, vm, am, jm = _random_task(seed)
    fast = retime(q, vm, am, jm, 1.0)
    T1 = float(fast.duration)
    for alpha in (0.999, 0.9, 0.5):
        tr = retime(q, vm, am, jm, alpha)
        assert float(tr.duration) >= T1 * (1 - 1e-12), (seed, alpha)
        _check_limits(tr, vm, am, jm)
    # ... and no slower than stopping at every waypoint (double-S rest to rest, Ruckig's
    # exact time per segment) or the quintic B-spline through the same waypoints slowed
    # uniformly to its exact limits.
    z = np.zeros(q.shape[1])
    stops = sum(_ruckig_time(q[i], z, z, q[i + 1], z, z, vm, am, jm) for i in range(len(q) - 1))
    assert T1 <= stops * (1 + 1e-9)
    from cloudtraj.trajectory.bspline import QuinticBSpline

    dq = np.abs(np.diff(q, axis=0))
    spl = QuinticBSpline.from_intervals(q, np.max(double_s_time(dq, vm, am, jm), axis=1))
    pk = spl.peaks()
    lam = max(np.max(pk.qd / vm), np.sqrt(np.max(pk.qdd / am)), np.cbrt(np.max(pk.qddd / jm)))
    assert T1 <= float(spl.duration) * lam * (1 + 1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_alpha_one_is_the_fastest_on_random_tasks(seed: int) -> None:
    """Issue 37: for every α < 1 the duration is ≥ the α = 1 duration on the same task."""
    _alpha_one_is_the_fastest(seed)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3, 43))
def test_alpha_one_is_the_fastest_on_random_tasks_fuzzed(seed: int) -> None:
    _alpha_one_is_the_fastest(seed)


def _published(name: str):
    import yaml
    from tests.conftest import SHARED

    f = SHARED / "data/retime/published-tasks.yaml"
    if not f.is_file():
        pytest.skip("shared/data/retime/published-tasks.yaml is not present")
    task = yaml.safe_load(f.read_text())["tasks"][name]
    lim = task["limits"]
    v, a, j = (np.array(lim[k], dtype=float) * D2R for k in ("velocity", "acceleration", "jerk"))
    return np.array(task["waypoints_deg"], dtype=float) * D2R, v, a, j


def test_yu2025_task4_alpha_one() -> None:
    """Yu 2025 Task 4 (four waypoints, Fang's Task 1 limits): α = 1 was 8.506 s, while
    α = 0.9 returned 8.002 s (issue 37). Now α = 1 is the fastest, below 7.70 s (the
    chain's best found by a global search is 7.667 s, joint 3 alone needs 7.52 s; see
    bench_retime), within the limits at 0.1 ms, through the waypoints."""
    q, v, a, j = _published("yu2025_task4")
    fast = retime(q, v, a, j, 1.0)
    assert float(fast.duration) < 7.70
    _check_limits(fast, v, a, j)
    assert np.max(np.abs(fast(fast.info.waypoint_times) - q)) < 1e-9
    slow = retime(q, v, a, j, 0.9)
    assert float(slow.duration) >= float(fast.duration)


def test_alpha_one_passes_the_waypoints_exactly() -> None:
    """Ruckig reaches a target to its position precision (about 1e-8): on bench_retime's
    multi-waypoint path 167 the chain passed a waypoint 4.8e-9 rad off. Each segment's end
    error is now taken out by a rest-to-rest jerk correction: the waypoints are met to
    rounding, and position, velocity and acceleration stay continuous at every break."""
    rng = np.random.default_rng(2)
    for _ in range(168):
        m = int(rng.integers(3, 9))
        q = rng.uniform(-1.5, 1.5, (m, 6))
    tr = retime(q, VMAX, AMAX, JMAX, 1.0)
    assert np.max(np.abs(tr(tr.info.waypoint_times) - q)) < 1e-12
    b = tr.breaks[1:-1]
    for nu, tol in ((0, 1e-10), (1, 1e-9), (2, 1e-8)):
        assert np.max(np.abs(tr(b - 1e-12, nu) - tr(b + 1e-12, nu))) < tol
    _check_limits(tr)


def test_alpha_one_is_ruckig_exact_per_segment() -> None:
    """At α = 1 every segment between the reported waypoint states takes Ruckig's exact
    minimum time for those states (independent call), and the chain stops nowhere."""
    q = _waypoints(42, 5)
    tr = retime(q, VMAX, AMAX, JMAX, 1.0)
    info = tr.info
    V, A = info.velocities, info.accelerations
    for i in range(4):
        t = _ruckig_time(q[i], V[i], A[i], q[i + 1], V[i + 1], A[i + 1], VMAX, AMAX, JMAX)
        assert info.intervals[i] == pytest.approx(t, rel=1e-6)
    stops = sum(float(retime(q[i : i + 2], VMAX, AMAX, JMAX, 1.0).duration) for i in range(4))
    assert float(tr.duration) < stops
    _check_limits(tr)


def test_status_says_when_the_solve_did_not_converge() -> None:
    q = _waypoints(43, 5)
    tr = retime(q, VMAX, AMAX, JMAX, 0.5, max_iter=1)
    assert tr.info.status == "not converged" and not tr.info.converged
    assert "iteration" in tr.info.reason.lower()
    ok = retime(q[:3], VMAX, AMAX, JMAX, 0.5)
    assert ok.info.status in ("converged", "not converged")
    assert (ok.info.reason == "") == (ok.info.status == "converged")
    exact = retime(q[:2], VMAX, AMAX, JMAX, 1.0)
    assert exact.info.status == "exact" and exact.info.chosen == "double-s"


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"waypoints": np.zeros(6)}, "must have shape"),
        ({"waypoints": np.zeros((1, 6))}, "at least 2 distinct waypoints"),
        ({"waypoints": np.ones((4, 6))}, "at least 2 distinct waypoints"),
        ({"waypoints": np.full((3, 6), np.nan)}, "waypoints contains NaN or inf"),
        ({"waypoints": [[0.0] * 6, [np.inf] + [0.0] * 5]}, "waypoints contains NaN or inf"),
        ({"vmax": np.zeros(6)}, "vmax must be positive"),
        ({"amax": -AMAX}, "amax must be positive"),
        ({"jmax": np.r_[JMAX[:5], 0.0]}, "jmax must be positive"),
        ({"jmax": JMAX[:5]}, "jmax must have shape"),
        ({"vmax": np.full(6, np.nan)}, "vmax contains NaN or inf"),
        ({"amax": np.full(6, np.inf)}, "amax contains NaN or inf"),
        ({"alpha": 1.5}, r"alpha must be in \[0, 1\]"),
        ({"alpha": float("nan")}, r"alpha must be in \[0, 1\]"),
        ({"alpha": "x"}, "alpha must be a number"),
        ({"alpha": "0.5"}, "alpha must be a number"),
        ({"alpha": True}, "alpha must be a number"),
        ({"alpha": [0.5, 0.5]}, "alpha must be a number"),
        ({"w0": [1.0, 0.0]}, "w0 must be positive"),
        ({"w0": [1.0]}, "w0 must have shape"),
        ({"knots": 0}, r"knots must be an integer in \[1, 16\]"),
        ({"knots": 17}, r"knots must be an integer in \[1, 16\]"),
        ({"waypoints": [[0.0] * 6, [101.0] + [0.0] * 5]}, r"within \+-100 rad"),
        ({"jmax": np.r_[JMAX[:5], 1e-4]}, r"jmax must lie in \[0.001, 1e\+06\]"),
        ({"samples": 2}, "samples must be an integer"),
        ({"duration": -1.0}, "duration must be positive"),
        ({"duration": float("nan")}, "duration contains NaN"),
        ({"max_iter": 0}, "max_iter"),
        ({"constraint": 3}, "constraint must be callable"),
    ],
)
def test_retime_validation(kwargs: dict, match: str) -> None:
    args = {"waypoints": _waypoints(0, 3), "vmax": VMAX, "amax": AMAX, "jmax": JMAX, "alpha": 0.5}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        retime(**args)


def test_robot_joint_count_and_zero_torque_limit(robot) -> None:
    from dataclasses import replace

    q = np.zeros((2, 5))
    q[1] = 0.1
    with pytest.raises(InputError, match="waypoints have 5 joints, the robot 6") as e:
        retime(q, VMAX[:5], AMAX[:5], JMAX[:5], 1.0, robot=robot)
    assert e.value.field == "waypoints"
    tau = robot.limits.torque.copy()
    tau[2] = 0.0
    bad = replace(robot, limits=replace(robot.limits, torque=tau))
    q6 = np.zeros((2, 6))
    q6[1, 0] = 0.1
    with pytest.raises(InputError, match="joint 3 torque limit must be > 0") as e:
        retime(q6, VMAX, AMAX, JMAX, 1.0, robot=bad)
    assert e.value.field == "robot.limits.torque[2]"


def test_waypoints_outside_robot_bounds(robot) -> None:
    q = np.zeros((2, 6))
    q[1, 1] = robot.limits.upper[1] + 0.1
    with pytest.raises(InputError, match=r"waypoint 1 is outside the robot's joint bounds") as e:
        retime(q, VMAX, AMAX, JMAX, 1.0, robot=robot)
    assert e.value.field == "waypoints[1]"


# ---------------------------------------------------------------- torque inside (issue 26)
def _torque_peak(tr: PiecewisePolynomial, robot, dt: float = 1e-4) -> float:
    """Largest |tau| / limit at samples of step dt (ends included)."""
    t = np.append(np.arange(0.0, float(tr.duration), dt), float(tr.duration))
    s = tr.sample(t)
    return float(np.max(np.abs(robot.inverse_dynamics(s.q, s.qd, s.qdd)) / robot.limits.torque))


def test_torque_is_a_constraint_of_the_alpha_one_solve(robot) -> None:
    """Through 5 waypoints the free α = 1 motion exceeds the torque limits; with the robot
    only the segments that need it are slowed: faster than the least uniform slow-down of
    the free motion that holds at 0.1 ms (bisection here), and within the limits at
    0.1 ms."""
    lim = robot.limits
    rng = np.random.default_rng(3)
    q = rng.uniform(0.3 * lim.lower, 0.3 * lim.upper, (5, 6))
    args = (q, lim.velocity, lim.acceleration, 10 * lim.acceleration, 1.0)
    free = retime(*args)
    assert _torque_peak(free, robot) > 1.1
    tr = retime(*args, robot=robot)
    assert _torque_peak(tr, robot) <= 1.0
    _check_limits(tr, lim.velocity, lim.acceleration, 10 * lim.acceleration)
    np.testing.assert_allclose(tr(tr.info.waypoint_times), q, atol=1e-10)
    lo, hi = 1.0, 2.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _torque_peak(time_scaled(free, mid), robot) <= 1.0 else (mid, hi)
    assert float(tr.duration) < 0.98 * hi * float(free.duration)


@pytest.mark.parametrize("alpha", [0.9])
def test_torque_with_alpha_below_one_within_limits(robot, alpha: float) -> None:
    lim = robot.limits
    q = np.random.default_rng(4).uniform(0.3 * lim.lower, 0.3 * lim.upper, (4, 6))
    args = (q, lim.velocity, lim.acceleration, 10 * lim.acceleration)
    tr = retime(*args, alpha, robot=robot)
    fast = retime(*args, 1.0, robot=robot)
    assert _torque_peak(tr, robot) <= 1.0
    assert _score(tr, alpha) <= _score(fast, alpha) * (1 + 1e-12)


# ---------------------------------------------------------------- the safety rule
def test_sample_envelope_bounds_the_signal_between_samples() -> None:
    """Signals with a smooth peak, a kink (rate jump, as torque under a jerk switch) and a
    fast oscillation: the envelope of 1 ms samples is above the true |s| on a 1 µs grid
    over every interval, and it adds at most 2·max|Δs| of the neighbouring steps."""
    from cloudtraj.trajectory.envelope import sample_envelope

    fine = np.linspace(0.0, 0.5, 500_001)
    signals = {
        "sine": lambda t: np.sin(2 * np.pi * 3.0 * t),
        "kink": lambda t: 1.0 - 40.0 * np.abs(t - 0.2503),
        "fast": lambda t: 0.5 * np.cos(2 * np.pi * 40.0 * t) + 0.2 * t,
    }
    tk = np.arange(0.0, 0.5 + 1e-12, 1e-3)
    for name, f in signals.items():
        s = f(tk)[:, None]
        e = sample_envelope(s)
        true = np.abs(f(fine))
        k = np.minimum((fine / 1e-3).astype(int), len(tk) - 2)  # interval of each point
        bound = np.maximum(e[k, 0], e[k + 1, 0])
        assert np.all(true <= bound + 1e-12), name
        assert np.all(e[:, 0] >= np.abs(s[:, 0]))
        assert np.max(e[:, 0] - np.abs(s[:, 0])) <= 2.0 * np.max(np.abs(np.diff(s[:, 0]))) + 1e-12
    # Members stored one after the other: no interval spans two of them.
    a = np.array([[0.0], [0.1], [5.0], [5.0]])
    e = sample_envelope(a, offsets=[0, 2, 4])
    assert e[1, 0] < 1.0 and e[2, 0] == pytest.approx(5.0)
