"""Compiled (numba) kernels of the trajectory layer.

* :func:`bspline_fit`: the fit of the interpolating quintic B-spline
  (:class:`QuinticBSpline`); the numpy :func:`cloudtraj.trajectory.bspline.basis_derivatives`
  and scipy's ``make_interp_spline`` are its references in the tests.
* :func:`grid_samples`, :func:`derivative_peaks`, :func:`fraction_positions`: sampling and
  exact peaks of a batch of piecewise polynomials on raw coefficients, behind
  :meth:`PiecewisePolynomial.sample_grids`, :meth:`PiecewisePolynomial.derivative_peaks`
  and :meth:`PiecewisePolynomial.positions_at_fractions` (the planner's hot paths; the
  numpy :meth:`PiecewisePolynomial.sample` and :meth:`PiecewisePolynomial.peaks` are their
  references in the tests).

Every piecewise kernel takes ``coeffs`` (C, S, n, d + 1), ascending powers of the time
since the segment's start, and ``breaks`` (C, S + 1), s, of C members.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

P = 5  # the degree


@nb.njit(cache=True, nogil=True, inline="always")
def _ders_basis(
    span: int, u: float, nd: int, U: Array, ders: Array, left: Array, right: Array, ndu: Array,
    a: Array,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """``ders[k, r]`` = the k-th derivative (k <= nd) at u of the degree-5 basis function
    ``N_{span - 5 + r}``, r = 0..5, for the knot vector U (The NURBS Book, algorithm
    A2.3; valid where ``U[span] < U[span + 1]``). left, right (6,), ndu (6, 6), a (2, 6):
    scratch."""
    ndu[0, 0] = 1.0
    for j in range(1, P + 1):
        left[j] = u - U[span + 1 - j]
        right[j] = U[span + j] - u
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(P + 1):
        ders[0, j] = ndu[j, P]
    for r in range(P + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, nd + 1):
            d = 0.0
            rk = r - k
            pk = P - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else P - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    f = float(P)
    for k in range(1, nd + 1):
        for j in range(P + 1):
            ders[k, j] *= f
        f *= P - k


@nb.njit(cache=True, nogil=True)
def bspline_fit(
    ts: Array, q: Array, knots: Array, ctrl: Array, coeffs: Array
) -> None:  # pragma: no cover - compiled
    """Fit C quintic B-splines through waypoints at rest at both ends.

    ts (C, m): waypoint times from 0, strictly increasing; q (C, m, n) rad.
    Outputs: knots (C, m + 10), the clamped knot vectors; ctrl (C, m + 4, n), the control
    points, from the collocation system (values at the m times, first and second
    derivatives 0 at both ends) solved by Gaussian elimination with partial pivoting;
    coeffs (C, m - 1, n, 6), each segment's power-basis coefficients in the time since
    its start (ascending), from the basis derivatives at its left end.
    """
    C, m, n = q.shape
    N = m + 4
    A = np.empty((N, N))
    B = np.empty((N, n))
    ders = np.empty((P + 1, P + 1))
    left = np.empty(P + 1)
    right = np.empty(P + 1)
    ndu = np.empty((P + 1, P + 1))
    a = np.empty((2, P + 1))
    fact = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])
    for c in range(C):
        U = knots[c]
        for k in range(P + 1):
            U[k] = ts[c, 0]
            U[m + 4 + k] = ts[c, m - 1]
        for k in range(1, m - 1):
            U[P + k] = ts[c, k]
        A[:, :] = 0.0
        B[:, :] = 0.0
        # rows: the values at the m times, then q', q'' at the start and at the end
        for k in range(m):
            span = min(k + P, m + 3)
            nd = 2 if k == 0 or k == m - 1 else 0
            _ders_basis(span, ts[c, k], nd, U, ders, left, right, ndu, a)
            for r in range(P + 1):
                A[k, span - P + r] = ders[0, r]
                if k == 0:
                    A[m, span - P + r] = ders[1, r]
                    A[m + 1, span - P + r] = ders[2, r]
                elif k == m - 1:
                    A[m + 2, span - P + r] = ders[1, r]
                    A[m + 3, span - P + r] = ders[2, r]
            for j in range(n):
                B[k, j] = q[c, k, j]
        for col in range(N):  # forward elimination, partial pivoting
            piv = col
            for r in range(col + 1, N):
                if abs(A[r, col]) > abs(A[piv, col]):
                    piv = r
            if piv != col:
                for k in range(N):
                    A[col, k], A[piv, k] = A[piv, k], A[col, k]
                for j in range(n):
                    B[col, j], B[piv, j] = B[piv, j], B[col, j]
            for r in range(col + 1, N):
                f = A[r, col] / A[col, col]
                if f != 0.0:
                    for k in range(col, N):
                        A[r, k] -= f * A[col, k]
                    for j in range(n):
                        B[r, j] -= f * B[col, j]
        for r in range(N - 1, -1, -1):  # back substitution
            for j in range(n):
                s = B[r, j]
                for k in range(r + 1, N):
                    s -= A[r, k] * ctrl[c, k, j]
                ctrl[c, r, j] = s / A[r, r]
        for s in range(m - 1):
            span = s + P
            _ders_basis(span, ts[c, s], P, U, ders, left, right, ndu, a)
            for j in range(n):
                for k in range(P + 1):
                    v = 0.0
                    for r in range(P + 1):
                        v += ders[k, r] * ctrl[c, span - P + r, j]
                    coeffs[c, s, j, k] = v / fact[k]


@nb.njit(cache=True, nogil=True)
def grid_samples(
    coeffs: Array,
    breaks: Array,
    K: NDArray[np.int64],
    offs: NDArray[np.int64],
    q: Array,
    qd: Array,
    qdd: Array,
) -> None:  # pragma: no cover - compiled
    """Position, velocity and acceleration of C piecewise polynomials on their own grids.

    K (C,) samples per member, at ``t_k = k * (T / (K - 1))`` (clipped to
    T = breaks[c, S]), stored from ``offs[c]`` (offs (C + 1,)) in q, qd, qdd (sum K, n).
    """
    C, S, n, d1 = coeffs.shape
    for c in range(C):
        T = breaks[c, S]
        h = T / (K[c] - 1)
        seg = 0
        for k in range(K[c]):
            t = min(k * h, T)
            while seg < S - 1 and t >= breaks[c, seg + 1]:
                seg += 1
            tau = t - breaks[c, seg]
            e = offs[c] + k
            for j in range(n):
                p0 = coeffs[c, seg, j, d1 - 1]
                p1 = 0.0
                p2 = 0.0
                for i in range(d1 - 2, -1, -1):
                    p2 = p2 * tau + 2.0 * p1
                    p1 = p1 * tau + p0
                    p0 = p0 * tau + coeffs[c, seg, j, i]
                q[e, j] = p0
                qd[e, j] = p1
                qdd[e, j] = p2


@nb.njit(cache=True, nogil=True, inline="always")
def _horner(p: Array, deg: int, x: float) -> float:  # pragma: no cover
    v = p[deg]
    for k in range(deg - 1, -1, -1):
        v = v * x + p[k]
    return v


@nb.njit(cache=True, nogil=True, inline="always")
def _horner_row(P: Array, j: int, deg: int, x: float) -> float:  # pragma: no cover
    v = P[j, deg]
    for k in range(deg - 1, -1, -1):
        v = v * x + P[j, k]
    return v


@nb.njit(cache=True, nogil=True)
def _max_abs01(
    p: Array, deg: int, ders: Array, pts: Array, new: Array
) -> float:  # pragma: no cover - compiled
    """max |p(s)| over s in [0, 1] for ascending coefficients p[0..deg].

    The maximum is at an end or where p' changes sign. The sign changes of p' are found
    bottom up along its derivatives: the root of the linear one in closed form, then, for
    each higher derivative, its root in every interval between the roots found below
    where it changes sign (it is monotone there), by the Illinois variant of regula falsi
    kept inside the bracket. ders, pts, new: scratch of at least (deg, deg), deg + 1.
    """
    best = max(abs(p[0]), abs(_horner(p, deg, 1.0)))
    m = deg - 1  # degree of p'
    if m < 1:
        return best
    # ders[j] = j-th derivative of p' (j = 0..m - 1), ascending
    for k in range(m + 1):
        ders[0, k] = (k + 1) * p[k + 1]
    for j in range(1, m):
        for k in range(m - j + 1):
            ders[j, k] = (k + 1) * ders[j - 1, k + 1]
    n_pts = 0
    a0, b0 = ders[m - 1, 0], ders[m - 1, 1]
    if b0 != 0.0:
        r = -a0 / b0
        if 0.0 < r < 1.0:
            pts[0] = r
            n_pts = 1
    for j in range(m - 2, -1, -1):
        dj = m - j  # degree of ders[j]
        n_new = 0
        lo = 0.0
        flo = _horner_row(ders, j, dj, lo)
        for e in range(n_pts + 1):
            hi = pts[e] if e < n_pts else 1.0
            fhi = _horner_row(ders, j, dj, hi)
            if (flo < 0.0 < fhi) or (fhi < 0.0 < flo):
                a, b, fa, fb = lo, hi, flo, fhi
                side = 0
                x = 0.5 * (a + b)
                for _ in range(100):
                    prev = x
                    x = (a * fb - b * fa) / (fb - fa)
                    if not a < x < b:
                        x = 0.5 * (a + b)
                    fx = _horner_row(ders, j, dj, x)
                    if fx == 0.0 or abs(x - prev) <= 1e-15:
                        break
                    if (fx < 0.0) == (fa < 0.0):
                        a, fa = x, fx
                        if side == -1:
                            fb *= 0.5
                        side = -1
                    else:
                        b, fb = x, fx
                        if side == 1:
                            fa *= 0.5
                        side = 1
                new[n_new] = x
                n_new += 1
            lo, flo = hi, fhi
        for e in range(n_new):
            pts[e] = new[e]
        n_pts = n_new
    for e in range(n_pts):
        best = max(best, abs(_horner(p, deg, pts[e])))
    return best


@nb.njit(cache=True, nogil=True)
def derivative_peaks(
    coeffs: Array, breaks: Array, nus: NDArray[np.int64], out: Array
) -> None:  # pragma: no cover - compiled
    """``out[i, c, j]`` = max over time of ``|q_j^(nus[i])|`` of member c (out
    (len(nus), C, n); each nus[i] >= 1). Each segment is normalised to s in [0, 1] (the
    derivative's coefficients scaled by powers of its length, as in
    ``PiecewisePolynomial.peaks``), and its maximum found by :func:`_max_abs01`; a
    derivative of order above the degree is 0."""
    C, S, n, d1 = coeffs.shape
    d = d1 - 1
    p = np.zeros(max(d, 1))
    ders = np.zeros((max(d, 1), max(d, 1)))
    pts = np.empty(d + 2)
    new = np.empty(d + 2)
    for c in range(C):
        for j in range(n):
            for i in range(len(nus)):
                nu = nus[i]
                best = 0.0
                if nu <= d:
                    for g in range(S):
                        h = breaks[c, g + 1] - breaks[c, g]
                        hk = 1.0
                        for k in range(d1 - nu):  # q^(nu) in s: sum (k+nu)!/k! c_{k+nu} h^k s^k
                            f = 1
                            for r in range(1, nu + 1):
                                f *= k + r
                            p[k] = f * coeffs[c, g, j, k + nu] * hk
                            hk *= h
                        best = max(best, _max_abs01(p, d - nu, ders, pts, new))
                out[i, c, j] = best


@nb.njit(cache=True, nogil=True)
def fraction_positions(
    coeffs: Array,
    breaks: Array,
    cand: NDArray[np.int64],
    u: Array,
    q: Array,
) -> None:  # pragma: no cover - compiled
    """Positions of C piecewise polynomials at fractions of their motions.

    cand (R,) the member of each request and u (R,) its fraction of the motion in [0, 1]
    (time ``u * T`` with T = breaks[c, S]). Output q (R, n).
    """
    S = coeffs.shape[1]
    n = coeffs.shape[2]
    deg = coeffs.shape[3] - 1
    for r in range(len(u)):
        c = cand[r]
        T = breaks[c, S]
        t = min(max(u[r], 0.0), 1.0) * T
        lo = 0
        hi = S - 1
        while lo < hi:  # the last segment whose start is <= t
            mid = (lo + hi + 1) // 2
            if breaks[c, mid] <= t:
                lo = mid
            else:
                hi = mid - 1
        tau = t - breaks[c, lo]
        for j in range(n):
            q[r, j] = _horner_row(coeffs[c, lo], j, deg, tau)
