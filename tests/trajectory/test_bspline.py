"""Quintic B-spline: against scipy make_interp_spline, boundary conditions, continuity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from cloudtraj.errors import InputError
from cloudtraj.trajectory.bspline import QuinticBSpline, basis_derivatives, clamped_knots
from cloudtraj.trajectory.profiles import Quintic

RNG = np.random.default_rng(5)


def _random_batch(B: int, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    w = RNG.uniform(0.2, 2.0, size=(B, m - 1))
    times = np.concatenate([np.zeros((B, 1)), np.cumsum(w, axis=-1)], axis=-1)
    return times, RNG.normal(size=(B, m, n))


@pytest.mark.parametrize("m", [2, 3, 4, 6, 9])
def test_matches_scipy_make_interp_spline(m: int) -> None:
    B, n = 7, 3
    times, q = _random_batch(B, m, n)
    spl = QuinticBSpline(times, q)
    assert spl.batch_shape == (B,) and spl.n_segments == m - 1 and spl.degree == 5
    assert spl.knots.shape == (B, m + 10) and spl.control_points.shape == (B, m + 4, n)
    z = np.zeros(n)
    t = np.linspace(0.0, 1.0, 301)[None, :] * spl.duration[:, None]
    got = spl.sample(t)
    for b in range(B):
        ref = make_interp_spline(times[b], q[b], k=5, bc_type=([(1, z), (2, z)], [(1, z), (2, z)]))
        np.testing.assert_array_equal(ref.t, spl.knots[b])
        scale = np.max(np.abs(ref.c))
        np.testing.assert_allclose(spl.control_points[b], ref.c, atol=1e-11 * scale)
        for nu, arr in enumerate(got):
            want = ref(t[b], nu)
            np.testing.assert_allclose(arr[b], want, atol=1e-9 * (1 + np.max(np.abs(want))))


def _numpy_fit(ts: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Control points and power-basis coefficients from the numpy basis_derivatives and a
    batched numpy.linalg.solve of the same collocation system."""
    batch, m, n = ts.shape[:-1], ts.shape[-1], q.shape[-1]
    knots = clamped_knots(ts)
    span = np.broadcast_to(np.clip(np.arange(m) + 5, 5, m + 3), batch + (m,))
    D = basis_derivatives(knots, ts, 2, span=span)
    A = np.concatenate([D[..., :, 0, :], D[..., 0, 1:3, :], D[..., -1, 1:3, :]], axis=-2)
    ctrl = np.linalg.solve(A, np.concatenate([q, np.zeros(batch + (4, n))], axis=-2))
    Dl = basis_derivatives(knots, ts[..., :-1], 5, span=span[..., :-1])
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])
    return ctrl, np.einsum("...skc,...cj->...sjk", Dl, ctrl) / fact


@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
@pytest.mark.parametrize("m", [2, 3, 6])
def test_compiled_fit_matches_the_numpy_basis(batch: tuple[int, ...], m: int) -> None:
    w = RNG.uniform(0.05, 2.0, size=batch + (m - 1,))
    ts = np.concatenate([np.zeros(batch + (1,)), np.cumsum(w, axis=-1)], axis=-1)
    q = RNG.uniform(-3.0, 3.0, size=batch + (m, 6))
    spl = QuinticBSpline(ts, q)
    ctrl, coeffs = _numpy_fit(ts, q)
    assert spl.coeffs.shape == coeffs.shape and spl.control_points.shape == ctrl.shape
    np.testing.assert_allclose(spl.control_points, ctrl, rtol=0, atol=1e-12)
    # coefficient k scales like 1 / w^k: compare each power relative to its own size
    scale = np.max(np.abs(coeffs), axis=tuple(range(coeffs.ndim - 1)))
    err = np.abs(spl.coeffs - coeffs) / (1 + scale)
    assert err.max() <= 1e-12, err.max()


def test_interpolation_rest_and_c4_continuity() -> None:
    times, q = _random_batch(5, 6, 4)
    spl = QuinticBSpline(times, q)
    s = spl.sample(spl.times)
    np.testing.assert_allclose(s.q, q, atol=1e-11)
    for d in (s.qd, s.qdd):
        np.testing.assert_allclose(d[:, [0, -1]], 0.0, atol=1e-10)
    # Left limits of derivatives 0..4 at the interior knots (end of segment s)
    # equal the right values (start of segment s+1): C4.
    h = spl.segment_times[..., :-1, None]
    c = spl.coeffs
    for nu in range(5):
        k = np.arange(nu, 6)
        fall = np.array([np.prod(np.arange(kk - nu + 1, kk + 1)) for kk in k], dtype=float)
        left = np.sum(c[:, :-1, :, nu:] * fall * h[..., None] ** (k - nu), axis=-1)
        right = c[:, 1:, :, nu] * fall[0]
        np.testing.assert_allclose(left, right, atol=1e-8 * (1 + np.max(np.abs(right))))


def test_two_waypoints_is_plain_quintic() -> None:
    q0, q1 = RNG.normal(size=(3, 2)), RNG.normal(size=(3, 2))
    T = np.array([0.5, 1.0, 3.0])
    spl = QuinticBSpline(np.stack([np.zeros(3), T], axis=-1), np.stack([q0, q1], axis=-2))
    ref = Quintic(q0, q1, T)
    np.testing.assert_allclose(spl.coeffs, ref.coeffs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(
        spl.control_points, np.stack([q0] * 3 + [q1] * 3, axis=-2), atol=1e-12
    )


def test_time_shift_and_from_intervals() -> None:
    times, q = _random_batch(1, 5, 2)
    a = QuinticBSpline(times[0] + 10.0, q[0])
    b = QuinticBSpline.from_intervals(q[0], np.diff(times[0]))
    assert a.t_start == 10.0 and b.t_start == 0.0
    np.testing.assert_allclose(a.duration, times[0, -1])
    np.testing.assert_allclose(a.coeffs, b.coeffs, atol=1e-9)
    assert a.times[0] == 0.0


def test_indexing_keeps_class_and_attributes() -> None:
    times, q = _random_batch(6, 4, 3)
    spl = QuinticBSpline(times.reshape(2, 3, 4), q.reshape(2, 3, 4, 3))
    assert spl.batch_shape == (2, 3)
    one = spl[1, 2]
    assert isinstance(one, QuinticBSpline) and one.batch_shape == ()
    np.testing.assert_array_equal(one.control_points, spl.control_points[1, 2])
    np.testing.assert_array_equal(one.knots, spl.knots[1, 2])
    sub = spl[:, 1:]
    assert sub.batch_shape == (2, 2)
    np.testing.assert_array_equal(sub.coeffs, spl.coeffs[:, 1:])
    with pytest.raises(IndexError):
        one[0]


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: QuinticBSpline([0.0], [[1.0]]), "at least 2 waypoint times"),
        (lambda: QuinticBSpline([0.0, 1.0, 2.0], [[1.0], [2.0]]), "must have shape"),
        (lambda: QuinticBSpline([0.0, 1.0, 1.0], np.zeros((3, 2))), "strictly increasing"),
        (lambda: QuinticBSpline([0.0, 2.0, 1.0], np.zeros((3, 2))), "strictly increasing"),
        (lambda: QuinticBSpline([0.0, 1.0], [1.0, 2.0]), "at least 2 dimension"),
        (lambda: QuinticBSpline([0.0, 1.0], [[np.nan], [1.0]]), "NaN"),
        (lambda: QuinticBSpline.from_intervals(np.zeros((3, 2)), [1.0, 0.0]), "positive"),
        (lambda: QuinticBSpline.from_intervals(np.zeros((3, 2)), [1.0, -1.0]), "positive"),
    ],
)
def test_bspline_validation(make, match) -> None:
    with pytest.raises(InputError, match=match):
        make()
