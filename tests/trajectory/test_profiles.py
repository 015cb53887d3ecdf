"""Closed-form profiles: boundary conditions, via-points, known peak factors, validation."""

from __future__ import annotations

import numpy as np
import pytest

from cloudtraj.errors import InputError
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics

RNG = np.random.default_rng(11)


def test_quintic_boundary_conditions_and_known_factors() -> None:
    q0 = np.array([0.0, 1.0, -2.0])
    q1 = np.array([1.0, 3.0, -2.5])
    T = 2.0
    tr = Quintic(q0, q1, T)
    assert isinstance(tr, PiecewisePolynomial)
    assert tr.batch_shape == () and tr.n_joints == 3 and tr.degree == 5 and tr.n_segments == 1
    s = tr.sample(np.array([0.0, T]))
    np.testing.assert_allclose(s.q[0], q0, atol=1e-14)
    np.testing.assert_allclose(s.q[1], q1, atol=1e-13)
    for d in (s.qd, s.qdd):
        np.testing.assert_allclose(d, 0.0, atol=1e-13)
    dq = np.abs(q1 - q0)
    pk = tr.peaks()
    np.testing.assert_allclose(pk.qd, 1.875 * dq / T, rtol=1e-12)
    np.testing.assert_allclose(pk.qdd, 10 / np.sqrt(3) * dq / T**2, rtol=1e-12)
    np.testing.assert_allclose(pk.qddd, 60 * dq / T**3, rtol=1e-12)
    np.testing.assert_allclose(tr.jerk_integral(), 720 * dq**2 / T**5, rtol=1e-12)
    # Symmetry of the rest-to-rest quintic: midpoint position.
    np.testing.assert_allclose(tr(T / 2), (q0 + q1) / 2, atol=1e-14)


def test_quintic_broadcasting() -> None:
    T = np.array([1.0, 2.0, 4.0])
    tr = Quintic(np.zeros(2), np.ones(2), T)
    assert tr.batch_shape == (3,)
    np.testing.assert_allclose(tr.duration, T)
    np.testing.assert_allclose(tr.peaks().qd[:, 0], 1.875 / T)


def test_two_quintics_via_point_rest_and_jerk_jump() -> None:
    q0, qv, q1 = np.array([0.0, 0.5]), np.array([1.0, -0.5]), np.array([0.2, 0.7])
    tr = TwoQuintics(q0, qv, q1, tv=0.8, T=2.0)
    assert tr.n_segments == 2
    np.testing.assert_allclose(tr.breaks, [0.0, 0.8, 2.0])
    s = tr.sample(np.array([0.0, 0.8, 2.0]))
    np.testing.assert_allclose(s.q, np.stack([q0, qv, q1]), atol=1e-13)
    np.testing.assert_allclose(s.qd, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.qdd, 0.0, atol=1e-12)
    # Jerk is discontinuous at the via-point (allowed): left limit 60Δ/tv³ vs right.
    c = tr.coeffs
    left = sum(c[0, :, k] * k * (k - 1) * (k - 2) * 0.8 ** (k - 3) for k in range(3, 6))
    right = 6 * c[1, :, 3]
    np.testing.assert_allclose(left, 60 * (qv - q0) / 0.8**3, rtol=1e-12)
    np.testing.assert_allclose(right, 60 * (q1 - qv) / 1.2**3, rtol=1e-12)
    assert np.all(np.abs(left - right) > 1.0)


def test_sextic_via_conditions_and_closed_form() -> None:
    q0 = RNG.normal(size=(4, 3))
    qv = RNG.normal(size=(4, 3))
    q1 = RNG.normal(size=(4, 3))
    T = RNG.uniform(0.5, 3.0, size=4)
    tv = T * RNG.uniform(0.1, 0.9, size=4)
    tr = SexticVia(q0, qv, q1, T, tv)
    assert tr.degree == 6 and tr.batch_shape == (4,)
    t = np.stack([np.zeros(4), tv, T], axis=-1)
    s = tr.sample(t)
    np.testing.assert_allclose(s.q, np.stack([q0, qv, q1], axis=-2), atol=1e-12)
    for d in (s.qd, s.qdd):
        np.testing.assert_allclose(d[:, [0, 2]], 0.0, atol=1e-10)
    # Independent closed form: q = q0 + Δf·(10s³-15s⁴+6s⁵) + c·s³(1-s)³.
    tt = np.linspace(0, 1, 37)[None, :] * T[:, None]
    sn = tt / T[:, None]
    sv = tv / T
    quint = lambda x: 10 * x**3 - 15 * x**4 + 6 * x**5  # noqa: E731
    cc = (qv - q0 - (q1 - q0) * quint(sv)[:, None]) / (sv**3 * (1 - sv) ** 3)[:, None]
    ref = (
        q0[:, None, :]
        + (q1 - q0)[:, None, :] * quint(sn)[..., None]
        + cc[:, None, :] * (sn**3 * (1 - sn) ** 3)[..., None]
    )
    np.testing.assert_allclose(tr(tt), ref, atol=1e-11)


def test_sextic_default_tv_is_half() -> None:
    a = SexticVia([0.0], [2.0], [1.0], 3.0)
    b = SexticVia([0.0], [2.0], [1.0], 3.0, tv=1.5)
    np.testing.assert_array_equal(a.coeffs, b.coeffs)
    np.testing.assert_allclose(a(1.5), [2.0], atol=1e-13)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Quintic([0.0, 1.0], [1.0, 2.0], 0.0), "T must be positive"),
        (lambda: Quintic([0.0, 1.0], [1.0, 2.0], -1.0), "T must be positive"),
        (lambda: Quintic([0.0, 1.0], [1.0, 2.0, 3.0], 1.0), "same number of joints"),
        (lambda: Quintic([0.0, np.nan], [1.0, 2.0], 1.0), "NaN"),
        (lambda: Quintic(0.0, 1.0, 1.0), "at least 1 dimension"),
        (lambda: Quintic(np.zeros((2, 3)), np.zeros((3, 3)), 1.0), "do not broadcast"),
        (lambda: TwoQuintics([0.0], [1.0], [2.0], 1.0, 1.0), "strictly between 0 and T"),
        (lambda: TwoQuintics([0.0], [1.0], [2.0], 0.0, 1.0), "strictly between 0 and T"),
        (lambda: SexticVia([0.0], [1.0], [2.0], 1.0, tv=1.5), "strictly between 0 and T"),
        (lambda: SexticVia([0.0], [1.0], [2.0], np.inf), "NaN or inf"),
    ],
)
def test_profile_validation(make, match) -> None:
    with pytest.raises(InputError, match=match):
        make()
