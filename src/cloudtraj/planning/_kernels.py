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
