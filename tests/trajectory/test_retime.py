"""retime: exact and sampled feasibility, α trade-off, determinism, constraint callback."""

from __future__ import annotations

import numpy as np
import pytest

from cloudtraj.errors import InputError
from cloudtraj.trajectory.bspline import QuinticBSpline
from cloudtraj.trajectory.retime import RetimeInfo, retime

# ABB IRB 6640 joint limits; jerk limit 10x the acceleration limit.
VMAX = np.array([1.91, 1.57, 1.57, 3.31, 2.44, 4.09])
AMAX = np.array([5.44, 5.09, 7.29, 42.01, 27.0, 59.34])
JMAX = 10.0 * AMAX


def _waypoints(seed: int, m: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.5, 1.5, size=(m, 6))


def _check_sampled(tr: QuinticBSpline) -> None:
    t = np.arange(0.0, float(tr.duration) + 1e-3, 1e-3)
    s = tr.sample(t)
    for arr, lim in ((s.qd, VMAX), (s.qdd, AMAX), (s.qddd, JMAX)):
        assert np.all(np.abs(arr) <= lim)


@pytest.mark.parametrize(
    ("seed", "m", "alpha"), [(0, 2, 0.5), (1, 4, 0.9), (2, 6, 1.0), (3, 5, 0.1), (4, 3, 0.0)]
)
def test_limits_respected_exactly_and_at_1ms(seed: int, m: int, alpha: float) -> None:
    q = _waypoints(seed, m)
    tr = retime(q, VMAX, AMAX, JMAX, alpha)
    assert isinstance(tr, QuinticBSpline) and isinstance(tr.info, RetimeInfo)
    pk = tr.peaks()
    assert np.all(pk.qd <= VMAX) and np.all(pk.qdd <= AMAX) and np.all(pk.qddd <= JMAX)
    _check_sampled(tr)
    np.testing.assert_allclose(tr.sample(tr.times).q, q, atol=1e-10)
    np.testing.assert_allclose(np.diff(tr.times), tr.info.intervals, rtol=1e-12)
    # The objective reported is the eq. 6.2 objective of the returned trajectory.
    J = float(np.sum(tr.jerk_integral()))
    want = alpha * 6 * float(tr.duration) + (1 - alpha) * J
    np.testing.assert_allclose(tr.info.objective, want, rtol=1e-9)
    # Never worse than the feasible initial guess.
    init = QuinticBSpline.from_intervals(q, tr.info.initial_intervals)
    f_init = alpha * 6 * float(init.duration) + (1 - alpha) * float(np.sum(init.jerk_integral()))
    assert tr.info.objective <= f_init * (1 + 1e-12)


def test_alpha_trades_time_against_jerk() -> None:
    q = _waypoints(7, 6)
    fast = retime(q, VMAX, AMAX, JMAX, 0.9)
    smooth = retime(q, VMAX, AMAX, JMAX, 0.1)
    assert fast.duration < smooth.duration
    assert np.sum(fast.jerk_integral()) > np.sum(smooth.jerk_integral())
    tmin = retime(q, VMAX, AMAX, JMAX, 1.0)
    assert tmin.duration <= fast.duration
    # Minimum time is at least limited: some limit is active.
    pk = tmin.peaks()
    assert max(np.max(pk.qd / VMAX), np.max(pk.qdd / AMAX), np.max(pk.qddd / JMAX)) > 0.999


def test_deterministic_bit_identical() -> None:
    q = _waypoints(8, 5)
    a = retime(q, VMAX, AMAX, JMAX, 0.7)
    b = retime(q.copy(), VMAX.copy(), AMAX.copy(), JMAX.copy(), 0.7)
    np.testing.assert_array_equal(a.info.intervals, b.info.intervals)
    np.testing.assert_array_equal(a.coeffs, b.coeffs)
    np.testing.assert_array_equal(a.control_points, b.control_points)


def test_constraint_callback_velocity_makes_it_slower() -> None:
    q = _waypoints(9, 4)
    free = retime(q, VMAX, AMAX, JMAX, 0.9)
    cap = 0.5 * float(free.peaks().qd[0])  # halve the first joint's peak velocity

    def slow_joint0(tr: QuinticBSpline) -> np.ndarray:
        return np.atleast_1d(tr.peaks().qd[..., 0] - cap)

    tr = retime(q, VMAX, AMAX, JMAX, 0.9, constraint=slow_joint0)
    assert float(tr.peaks().qd[0]) <= cap + 1e-9
    assert tr.duration > free.duration
    _check_sampled(tr)


def test_constraint_callback_duration() -> None:
    q = _waypoints(10, 3)
    free = retime(q, VMAX, AMAX, JMAX, 1.0)
    dmin = 1.3 * float(free.duration)
    tr = retime(q, VMAX, AMAX, JMAX, 1.0, constraint=lambda s: [dmin - float(s.duration)])
    assert float(tr.duration) >= dmin - 1e-9
    assert float(tr.duration) <= dmin * (1 + 1e-6)


def test_w0_and_standstill_segments() -> None:
    q = _waypoints(11, 4)
    q[2] = q[1]  # a via-point repeated: zero-motion interval
    tr = retime(q, VMAX, AMAX, JMAX, 0.8, w0=[1.0, 1.0, 1.0])
    _check_sampled(tr)
    np.testing.assert_allclose(tr.sample(tr.times).q, q, atol=1e-10)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"waypoints": np.zeros(6)}, "must have shape"),
        ({"waypoints": np.zeros((2, 6, 1))}, "must have shape"),
        ({"waypoints": np.zeros((1, 6))}, "at least 2 waypoints"),
        ({"waypoints": np.full((3, 6), np.nan)}, "NaN"),
        ({"vmax": np.zeros(6)}, "vmax must be positive"),
        ({"amax": -AMAX}, "amax must be positive"),
        ({"jmax": JMAX[:5]}, "jmax must have shape"),
        ({"vmax": np.full(6, np.nan)}, "NaN"),
        ({"alpha": 1.5}, r"alpha must be in \[0, 1\]"),
        ({"alpha": -0.1}, r"alpha must be in \[0, 1\]"),
        ({"alpha": float("nan")}, r"alpha must be in \[0, 1\]"),
        ({"alpha": "x"}, "alpha must be a number"),
        ({"w0": [1.0, 0.0]}, "w0 must be positive"),
        ({"w0": [1.0]}, "w0 must have shape"),
        ({"max_iter": 0}, "max_iter"),
        ({"constraint": 3}, "constraint must be callable"),
    ],
)
def test_retime_validation(kwargs: dict, match: str) -> None:
    args = {"waypoints": _waypoints(0, 3), "vmax": VMAX, "amax": AMAX, "jmax": JMAX, "alpha": 0.5}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        retime(**args)
