"""Compiled helpers of the search's constraints (:mod:`cloudtraj.planning.constraints`,
:mod:`cloudtraj.planning.swept`). Sampling and peaks of the trajectories are the
trajectory layer's (:mod:`cloudtraj.trajectory._kernels`)."""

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
def bound_excess(
    q: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    offs: NDArray[np.int64],
    out: NDArray[np.float64],
) -> None:  # pragma: no cover - compiled
    """``out[c]`` = max over the samples of candidate c (rows offs[c]..offs[c + 1] of q
    (M, n)) and the joints of the excess over [lower, upper] (n,) divided by the span
    (negative inside)."""
    n = q.shape[1]
    for c in range(len(offs) - 1):
        worst = -np.inf
        for e in range(offs[c], offs[c + 1]):
            for j in range(n):
                x = max(q[e, j] - upper[j], lower[j] - q[e, j]) / (upper[j] - lower[j])
                worst = max(worst, x)
        out[c] = worst
