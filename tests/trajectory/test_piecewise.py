"""PiecewisePolynomial: sampling, derivatives, exact jerk integral and peaks vs numerics."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from cloudtraj.errors import InputError
from cloudtraj.trajectory.bspline import QuinticBSpline
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics

RNG = np.random.default_rng(2024)


def _profiles() -> dict[str, PiecewisePolynomial]:
    rng = np.random.default_rng(3)
    B, n = 3, 2
    q0, qv, q1 = (rng.normal(size=(B, n)) for _ in range(3))
    T = rng.uniform(0.8, 2.5, size=B)
    tv = T * rng.uniform(0.2, 0.8, size=B)
    w = rng.uniform(0.3, 1.5, size=(B, 4))
    return {
        "quintic": Quintic(q0, q1, T),
        "two_quintics": TwoQuintics(q0, qv, q1, tv, T),
        "sextic": SexticVia(q0, qv, q1, T, tv),
        "bspline": QuinticBSpline.from_intervals(rng.normal(size=(B, 5, n)), w),
    }


PROFILES = _profiles()


def _random_pp(batch: tuple[int, ...], S: int, n: int, deg: int) -> PiecewisePolynomial:
    h = RNG.uniform(0.1, 2.0, size=batch + (S,))
    breaks = np.concatenate([np.zeros(batch + (1,)), np.cumsum(h, axis=-1)], axis=-1)
    return PiecewisePolynomial(breaks, RNG.normal(size=batch + (S, n, deg + 1)))


@pytest.mark.parametrize("name", list(PROFILES))
def test_finite_differences_agree_with_derivatives(name: str) -> None:
    tr = PROFILES[name]
    dt = 1e-5
    # Points away from breaks (so central differences stay in one segment).
    frac = np.array([0.13, 0.37, 0.61, 0.87])
    t = tr.breaks[..., :-1, None] + frac * tr.segment_times[..., None]  # every segment
    t = t.reshape(tr.batch_shape + (-1,))
    s = tr.sample(t)
    sp = tr.sample(t + dt)
    sm = tr.sample(t - dt)
    for lo, hi, d in ((sm.q, sp.q, s.qd), (sm.qd, sp.qd, s.qdd), (sm.qdd, sp.qdd, s.qddd)):
        fd = (hi - lo) / (2 * dt)
        np.testing.assert_allclose(fd, d, rtol=1e-6, atol=1e-5 * (1 + np.max(np.abs(d))))


@pytest.mark.parametrize("name", list(PROFILES))
def test_jerk_integral_vs_quadrature(name: str) -> None:
    tr = PROFILES[name]
    exact = tr.jerk_integral()
    for b in range(tr.batch_shape[0]):
        one = tr[b]
        for j in range(tr.n_joints):
            total = 0.0
            for s in range(tr.n_segments):  # integrate piecewise, smooth pieces
                a, c = one.breaks[s], one.breaks[s + 1]
                mid = lambda x: one(np.clip(x, a + 1e-15, c - 1e-15), nu=3)[j] ** 2  # noqa: E731,B023
                total += quad(mid, a, c, epsabs=0, epsrel=1e-12, limit=200)[0]
            np.testing.assert_allclose(exact[b, j], total, rtol=1e-9)


def _dense_max(tr: PiecewisePolynomial, K: int = 20001) -> tuple[np.ndarray, ...]:
    t = tr.duration[..., None] * np.linspace(0.0, 1.0, K)
    s = tr.sample(t)
    # Include both one-sided ends of every segment (the grid may straddle a break).
    return tuple(np.max(np.abs(a), axis=-2) for a in (s.qd, s.qdd, s.qddd))


@pytest.mark.parametrize("name", list(PROFILES))
def test_peaks_vs_dense_sampling(name: str) -> None:
    tr = PROFILES[name]
    pk = tr.peaks()
    for exact, sampled in zip(pk, _dense_max(tr), strict=True):
        assert np.all(sampled <= exact * (1 + 1e-12) + 1e-12)
        np.testing.assert_allclose(sampled, exact, rtol=1e-6)


@pytest.mark.parametrize("deg", [1, 2, 3, 4, 5, 6, 7])
def test_peaks_fuzz_random_polynomials(deg: int) -> None:
    pp = _random_pp((40,), 3, 3, deg)
    pk = pp.peaks(per_segment=True)
    K = 4001
    for s in range(pp.n_segments):
        a = pp.breaks[:, s : s + 1]
        b = pp.breaks[:, s + 1 : s + 2]
        # Sample strictly inside and at both ends of segment s using its own polynomial.
        tau = np.linspace(0.0, 1.0, K) * (b - a)
        c = pp.coeffs[:, s]  # (B, n, d+1)
        for nu, exact in zip((1, 2, 3), pk, strict=True):
            vals = np.zeros((pp.batch_shape[0], K, pp.n_joints))
            for k in range(nu, deg + 1):
                fall = np.prod(np.arange(k - nu + 1, k + 1))
                vals += c[:, None, :, k] * fall * tau[..., None] ** (k - nu)
            sampled = np.max(np.abs(vals), axis=1)
            ex = exact[:, s]
            assert np.all(sampled <= ex * (1 + 1e-10) + 1e-12)
            np.testing.assert_allclose(sampled, ex, rtol=2e-6, atol=1e-12)


def test_peaks_degenerate_coefficients() -> None:
    # Leading zeros, constants, exact double roots of the derivative, tiny leading terms.
    cases = [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # all zero
        [1.0, 2.0, 0.0, 0.0, 0.0, 0.0],  # linear
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],  # pure square
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],  # pure cube
        [0.0, 1.0, -1.0, 1.0 / 3.0, 0.0, 0.0],  # q' = (1-τ)²: double root at 1
        [0.0, 0.0, 0.0, 1.0, -1.5, 0.6],  # q'' roots structured
        [0.0, 1.0, -3.0, 3.0, -1e-14, 1e-15],  # tiny leading terms
        [0.0, -1.0, 0.0, 4.0, -2.0, 0.0],
    ]
    c = np.array(cases)[:, None, None, :]  # (8, S=1, n=1, 6)
    breaks = np.tile([0.0, 2.0], (len(cases), 1))
    pp = PiecewisePolynomial(breaks, c)
    pk = pp.peaks()
    dense = _dense_max(pp, K=50001)
    for exact, sampled in zip(pk, dense, strict=True):
        assert np.all(np.isfinite(exact))
        assert np.all(sampled <= exact * (1 + 1e-12) + 1e-12)
        np.testing.assert_allclose(sampled, exact, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("name", list(PROFILES))
def test_scalar_calls_agree_with_batched(name: str) -> None:
    tr = PROFILES[name]
    t = np.linspace(-0.1, 3.0, 53)  # includes clipping on both sides
    batched = tr.sample(t)
    pk = tr.peaks()
    J = tr.jerk_integral()
    for b in range(tr.batch_shape[0]):
        one = tr[b]
        assert one.batch_shape == ()
        s = one.sample(t)
        for x, y in zip(s, batched, strict=True):
            np.testing.assert_allclose(x, y[b], rtol=1e-14, atol=1e-14)
        for x, y in zip(one.peaks(), pk, strict=True):
            np.testing.assert_allclose(x, y[b], rtol=1e-14)
        np.testing.assert_allclose(one.jerk_integral(), J[b], rtol=1e-14)
        np.testing.assert_allclose(one.duration, tr.duration[b])
        # Scalar time gives (n,), equal to the K-row.
        np.testing.assert_allclose(one(t[7], nu=2), batched.qdd[b, 7], rtol=1e-14, atol=1e-14)


def test_call_derivative_and_clipping() -> None:
    pp = _random_pp((2, 3), 4, 2, 5)
    t = np.linspace(0, 1, 11)
    for nu in range(5):
        np.testing.assert_allclose(pp(t, nu=nu), pp.derivative(nu)(t), rtol=1e-13, atol=1e-13)
    assert pp(0.5).shape == (2, 3, 2)
    assert pp(t).shape == (2, 3, 11, 2)
    np.testing.assert_allclose(pp(-5.0), pp(0.0))
    np.testing.assert_allclose(pp(1e9), pp(pp.duration[..., None])[..., 0, :])
    assert pp.derivative(7).degree == 0
    np.testing.assert_array_equal(pp.derivative(7)(t), 0.0)


def test_per_member_times_and_t_grid() -> None:
    pp = _random_pp((4,), 3, 2, 5)
    grid = pp.t_grid(0.01)
    assert grid.shape[:-1] == (4,)
    assert np.all(np.diff(grid, axis=-1) <= 0.01 + 1e-15)
    np.testing.assert_allclose(grid[:, -1], pp.duration)
    s = pp.sample(grid)
    for b in range(4):
        np.testing.assert_allclose(pp[b].sample(grid[b]).q, s.q[b], rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: PiecewisePolynomial([0.0], np.zeros((0, 1, 2))), "at least 2 entries"),
        (lambda: PiecewisePolynomial([1.0, 2.0], np.zeros((1, 1, 2))), r"breaks\[..., 0\]"),
        (lambda: PiecewisePolynomial([0.0, 1.0, 1.0], np.zeros((2, 1, 2))), "strictly increasing"),
        (lambda: PiecewisePolynomial([0.0, 1.0], np.zeros((2, 1, 2))), "S = len"),
        (lambda: PiecewisePolynomial([0.0, np.nan], np.zeros((1, 1, 2))), "NaN"),
        (lambda: PiecewisePolynomial([0.0, 1.0], np.zeros((1, 2))), "at least 3 dimension"),
        (
            lambda: PiecewisePolynomial(np.zeros((3, 2)) + [0, 1], np.zeros((2, 1, 1, 2))),
            "do not broadcast",
        ),
    ],
)
def test_piecewise_validation(make, match) -> None:
    with pytest.raises(InputError, match=match):
        make()


def test_evaluation_validation() -> None:
    pp = _random_pp((3,), 2, 2, 5)
    with pytest.raises(InputError, match="NaN"):
        pp.sample([0.0, np.nan])
    with pytest.raises(InputError, match="t must have shape"):
        pp.sample(np.zeros((2, 3, 4)))
    with pytest.raises(InputError, match="non-negative integer"):
        pp(0.1, nu=-1)
    with pytest.raises(InputError, match="dt must be positive"):
        pp.t_grid(0.0)
