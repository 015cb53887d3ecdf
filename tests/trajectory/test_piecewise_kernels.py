"""PiecewisePolynomial's compiled batch methods (sample_grids, derivative_peaks,
positions_at_fractions) against its numpy sample() and peaks() and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from cloudtraj.errors import InputError
from cloudtraj.trajectory.bspline import QuinticBSpline
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics


def _profiles() -> dict[str, PiecewisePolynomial]:
    rng = np.random.default_rng(5)
    B, n = 4, 3
    q0, qv, q1 = (rng.normal(size=(B, n)) for _ in range(3))
    T = rng.uniform(0.8, 2.5, size=B)
    tv = T * rng.uniform(0.2, 0.8, size=B)
    w = rng.uniform(0.3, 1.5, size=(B, 4))
    breaks = np.concatenate([np.zeros((B, 1)), np.cumsum(w, axis=1)], axis=1)
    return {
        "quintic": Quintic(q0, q1, T),
        "two_quintics": TwoQuintics(q0, qv, q1, tv, T),
        "sextic": SexticVia(q0, qv, q1, T, tv),
        "bspline": QuinticBSpline.from_intervals(rng.normal(size=(B, 5, n)), w),
        "cubic": PiecewisePolynomial(breaks, rng.normal(size=(B, 4, n, 4))),
        "linear": PiecewisePolynomial(breaks, rng.normal(size=(B, 4, n, 2))),
    }


PROFILES = _profiles()


@pytest.mark.parametrize("name", list(PROFILES))
def test_sample_grids_are_sample_on_each_members_grid(name):
    tr = PROFILES[name]
    dt = 0.013
    g = tr.sample_grids(dt)
    T = tr.duration
    np.testing.assert_array_equal(g.counts, np.ceil(T / dt).astype(np.int64) + 1)
    np.testing.assert_array_equal(g.offsets, np.concatenate([[0], np.cumsum(g.counts)]))
    for b in range(len(T)):
        s = tr[b].sample(np.linspace(0.0, T[b], g.counts[b]))
        rows = slice(g.offsets[b], g.offsets[b + 1])
        for ours, ref in ((g.q, s.q), (g.qd, s.qd), (g.qdd, s.qdd)):
            np.testing.assert_allclose(ours[rows], ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", list(PROFILES))
def test_derivative_peaks_equal_peaks_and_bound_dense_samples(name):
    """The compiled peaks against the closed-form/companion peaks() (1e-12 relative), and
    brute force: never below the largest of 20,001 samples, and at most a sample's
    spacing of slope above it."""
    tr = PROFILES[name]
    pk = tr.peaks()
    ours = tr.derivative_peaks((1, 2, 3))
    for i, ref in enumerate((pk.qd, pk.qdd, pk.qddd)):
        scale = max(float(np.max(ref)), 1e-300)
        np.testing.assert_allclose(ours[i], ref, rtol=1e-12, atol=1e-12 * scale)
    t = np.linspace(0.0, 1.0, 20001)
    for b in range(len(tr)):
        s = tr[b].sample(t * tr.duration[b])
        for i, dense in enumerate((s.qd, s.qdd, s.qddd)):
            sampled = np.abs(dense).max(axis=0)
            assert np.all(ours[i, b] >= sampled * (1 - 1e-12) - 1e-12)
            assert np.all(ours[i, b] <= sampled * (1 + 1e-3) + 1e-9)
    # an order above the degree is 0; any subset and order of nus gives the same numbers
    np.testing.assert_array_equal(tr.derivative_peaks((7,)), np.zeros((1, len(tr), 3)))
    np.testing.assert_array_equal(tr.derivative_peaks((2,))[0], ours[1])


def test_positions_at_fractions_and_batch_shapes():
    tr = PROFILES["bspline"]
    rng = np.random.default_rng(1)
    members = rng.integers(0, len(tr), 50)
    u = rng.uniform(-0.1, 1.1, 50)  # clipped to [0, 1]
    q = tr.positions_at_fractions(members, u)
    for r in range(50):
        b = members[r]
        ref = tr[b].sample(np.clip(u[r], 0, 1) * tr.duration[b]).q
        np.testing.assert_allclose(q[r], ref, rtol=0, atol=1e-12)
    # a 2-D batch is flattened in C order; a single trajectory is a batch of one
    two = tr.breaks.reshape(2, 2, -1), tr.coeffs.reshape((2, 2) + tr.coeffs.shape[1:])
    tr2 = PiecewisePolynomial(*two)
    assert tr2.derivative_peaks((1,)).shape == (1, 2, 2, 3)
    np.testing.assert_array_equal(
        tr2.derivative_peaks((1,)).reshape(1, 4, 3), tr.derivative_peaks((1,))
    )
    one = tr[0]
    assert one.derivative_peaks((1, 2)).shape == (2, 3)
    assert one.sample_grids(0.1).counts.shape == (1,)


def test_kernel_methods_validate_their_input():
    tr = PROFILES["quintic"]
    with pytest.raises(InputError, match="dt"):
        tr.sample_grids(0.0)
    with pytest.raises(InputError, match="dt"):
        tr.sample_grids(float("nan"))
    with pytest.raises(InputError, match="orders"):
        tr.derivative_peaks((0, 1))
    with pytest.raises(InputError, match="orders"):
        tr.derivative_peaks(())
    with pytest.raises(InputError, match="members"):
        tr.positions_at_fractions([0, 4], [0.5, 0.5])
    with pytest.raises(InputError, match="same shape"):
        tr.positions_at_fractions([0, 1], [0.5])
