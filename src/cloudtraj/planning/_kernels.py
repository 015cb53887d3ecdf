"""Compiled helpers of the search's evaluation (see ``PlanProblem._evaluate``)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True)
def anchor_sweeps(
    S: NDArray[np.float64],
    offs: NDArray[np.int64],
    m: int,
    sw: NDArray[np.float64],
    anchor: NDArray[np.int64],
    swa: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """Sweeps of the samples of several candidates, stored one after the other.

    S : (M - 1, P) pair steps between consecutive samples (rows across two candidates are
        ignored); offs : (C + 1,) first sample of each candidate; m : coarse stride.
    Outputs, (M, P) / (M,):

    * ``sw[e]``: half the larger of the two steps around sample e (0 outside the motion):
      checked with this sweep, samples e and e + 1 cover the chord between them;
    * ``anchor[e]``: the coarse sample nearest e (every m-th sample of its candidate, and
      its last), ties to the earlier one;
    * ``swa[j]`` at an anchor j: the max over the samples e it anchors of ``sw[e]`` plus the
      path length between j and e (the sum of the steps between them), so that one check
      of j with ``swa[j]`` clear proves every sample it anchors clear with its own ``sw``.
    """
    P = S.shape[1]
    for c in range(len(offs) - 1):
        e0, e1 = offs[c], offs[c + 1]
        K = e1 - e0
        for k in range(K):
            e = e0 + k
            for p in range(P):
                before = S[e - 1, p] if k > 0 else 0.0
                after = S[e, p] if k < K - 1 else 0.0
                sw[e, p] = 0.5 * max(before, after)
                swa[e, p] = 0.0
            lo = (k // m) * m
            hi = min(lo + m, K - 1)
            anchor[e] = e0 + (lo if k - lo <= hi - k else hi)
        for k in range(K):
            e = e0 + k
            j = anchor[e]
            for p in range(P):
                dist = 0.0
                for f in range(min(e, j), max(e, j)):
                    dist += S[f, p]
                swa[j, p] = max(swa[j, p], sw[e, p] + dist)


@numba.njit(cache=True, nogil=True)
def peak_ratios(
    x: NDArray[np.float64],
    limit: NDArray[np.float64],
    offs: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """``out[c]`` = max over the samples of candidate c (rows offs[c]..offs[c + 1] of x
    (M, n)) and the joints of ``|x| / limit`` (limit (n,))."""
    n = x.shape[1]
    for c in range(len(offs) - 1):
        best = 0.0
        for e in range(offs[c], offs[c + 1]):
            for j in range(n):
                best = max(best, abs(x[e, j]) / limit[j])
        out[c] = best


@numba.njit(cache=True, nogil=True)
def grid_samples(
    coeffs: NDArray[np.float64],
    breaks: NDArray[np.float64],
    K: NDArray[np.int64],
    offs: NDArray[np.int64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    qdd: NDArray[np.float64],
    over: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """Position, velocity and acceleration of C piecewise polynomials on their own grids.

    coeffs (C, S, n, d + 1), ascending powers of the time since the segment's start;
    breaks (C, S + 1); K (C,) samples per candidate, at ``t_k = k * (T / (K - 1))``
    (clipped to T = breaks[c, S]), stored from ``offs[c]`` in q, qd, qdd (sum K, n).
    over (C,): max over samples and joints of the excess over [lower, upper] divided by
    the span (negative inside).
    """
    C, S, n, d1 = coeffs.shape
    for c in range(C):
        T = breaks[c, S]
        h = T / (K[c] - 1)
        seg = 0
        worst = -np.inf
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
                x = max(q[e, j] - upper[j], lower[j] - q[e, j]) / (upper[j] - lower[j])
                worst = max(worst, x)
        over[c] = worst


@numba.njit(cache=True, nogil=True, inline="always")
def _horner(p: NDArray[np.float64], deg: int, x: float) -> float:  # pragma: no cover
    v = p[deg]
    for k in range(deg - 1, -1, -1):
        v = v * x + p[k]
    return v


@numba.njit(cache=True, nogil=True, inline="always")
def _horner_row(P: NDArray[np.float64], j: int, deg: int, x: float) -> float:  # pragma: no cover
    v = P[j, deg]
    for k in range(deg - 1, -1, -1):
        v = v * x + P[j, k]
    return v


@numba.njit(cache=True, nogil=True)
def _max_abs01(
    p: NDArray[np.float64],
    deg: int,
    ders: NDArray[np.float64],
    pts: NDArray[np.float64],
    new: NDArray[np.float64],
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


@numba.njit(cache=True, nogil=True)
def velocity_acceleration_peaks(
    coeffs: NDArray[np.float64],
    breaks: NDArray[np.float64],
    vmax: NDArray[np.float64],
    amax: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """max |q'| and max |q''| (C, n) over each of C piecewise polynomials (coeffs
    (C, S, n, d + 1), ascending powers of the time since the segment's start; breaks
    (C, S + 1)), per joint. Each segment is normalised to s in [0, 1] (the derivative's
    coefficients scaled by powers of its length), as in ``PiecewisePolynomial.peaks``."""
    C, S, n, d1 = coeffs.shape
    d = d1 - 1
    pv = np.zeros(max(d, 1))
    pa = np.zeros(max(d - 1, 1))
    ders = np.zeros((max(d, 1), max(d, 1)))
    pts = np.empty(d + 2)
    new = np.empty(d + 2)
    for c in range(C):
        for j in range(n):
            vbest = 0.0
            abest = 0.0
            for g in range(S):
                h = breaks[c, g + 1] - breaks[c, g]
                hk = 1.0
                for k in range(d):  # velocity in s: sum (k+1) c_{k+1} h^k s^k
                    pv[k] = (k + 1) * coeffs[c, g, j, k + 1] * hk
                    hk *= h
                if d >= 1:
                    vbest = max(vbest, _max_abs01(pv, d - 1, ders, pts, new))
                hk = 1.0
                for k in range(d - 1):  # acceleration in s
                    pa[k] = (k + 2) * (k + 1) * coeffs[c, g, j, k + 2] * hk
                    hk *= h
                if d >= 2:
                    abest = max(abest, _max_abs01(pa, d - 2, ders, pts, new))
            vmax[c, j] = vbest
            amax[c, j] = abest


@numba.njit(cache=True, nogil=True)
def fraction_positions(
    coeffs: NDArray[np.float64],
    breaks: NDArray[np.float64],
    cand: NDArray[np.int64],
    u: NDArray[np.float64],
    q: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """Positions of C piecewise polynomials at fractions of their motions.

    coeffs (C, S, n, d + 1), ascending powers of the time since the segment's start;
    breaks (C, S + 1); cand (R,) the candidate of each request and u (R,) its fraction of
    the motion in [0, 1] (time ``u * T`` with T = breaks[c, S]). Output q (R, n).

    A fraction, unlike a time, does not change when a motion is traversed faster: at the
    same u, a uniformly time-scaled candidate is at the same configuration.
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
