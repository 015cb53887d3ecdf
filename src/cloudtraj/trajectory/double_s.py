"""Time-optimal jerk-limited rest-to-rest motion: the synchronized double-S profile.

For one joint moving ``h = |q1 - q0|`` from rest to rest under symmetric limits
``|q̇| ≤ v``, ``|q̈| ≤ a``, ``|q⃛| ≤ j`` the minimum-time motion is the 7-phase
"double-S" (jerk-limited trapezoid): jerk ``+j, 0, -j, 0, -j, 0, +j`` with phase lengths
``Tj, Ta-2Tj, Tj, Tv, Tj, Ta-2Tj, Tj`` (Biagiotti & Melchiorri, *Trajectory Planning for
Automatic Machines and Robots*, 2008, sec. 3.4, with zero boundary velocities):

* if ``v·j ≥ a²``: ``Tj = a/j``, ``Ta = Tj + v/a``; else ``Tj = sqrt(v/j)``, ``Ta = 2 Tj``;
* ``Tv = h/v - Ta``; if ``Tv ≤ 0`` the cruise velocity is not reached: ``Tv = 0`` and
  if ``h ≥ 2 a³/j²``: ``Tj = a/j``, ``Ta = Tj/2 + sqrt(Tj²/4 + h/a)``; else
  ``Tj = cbrt(h/(2j))``, ``Ta = 2 Tj``;
* duration ``T = 2 Ta + Tv``.

Several joints are synchronized to the slowest joint's time ``T*``: every other joint's
own optimal profile is stretched in time by ``λ = T*/T_k ≥ 1`` (velocity, acceleration and
jerk scale by 1/λ, 1/λ², 1/λ³, so it stays feasible). The result is exact minimum time for
the multi-joint rest-to-rest task and is piecewise cubic: a :class:`PiecewisePolynomial`
of degree 3 on the union of the joints' phase boundaries.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cloudtraj.trajectory.piecewise import PiecewisePolynomial

__all__ = ["double_s_phases", "double_s_time", "rest_to_rest"]

FloatArray = NDArray[np.float64]


def double_s_phases(
    h: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Phase times of the minimum-time rest-to-rest double-S, elementwise.

    Parameters
    ----------
    h : (...,) float, rad
        Distance ``|Δq|`` ≥ 0.
    v, a, j : (...,) float, rad/s, rad/s², rad/s³
        Positive limits.

    Returns
    -------
    Tj, Ta, Tv : (...,) float, s
        Jerk phase, acceleration phase (``Ta ≥ 2 Tj``) and cruise durations; the total
        time is ``2 Ta + Tv`` (0 where ``h == 0``).
    """
    h, v, a, j = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (h, v, a, j)))
    full = v * j >= a * a
    tj = np.where(full, a / j, np.sqrt(v / j))
    ta = np.where(full, tj + v / a, 2.0 * tj)
    tv = h / v - ta
    short = tv <= 0.0
    big = h >= 2.0 * a**3 / j**2
    tj_s = np.where(big, a / j, np.cbrt(h / (2.0 * j)))
    ta_s = np.where(big, 0.5 * tj_s + np.sqrt(0.25 * tj_s**2 + h / a), 2.0 * tj_s)
    tj = np.where(short, tj_s, tj)
    ta = np.where(short, ta_s, ta)
    tv = np.where(short, 0.0, tv)
    return tj, ta, tv


def double_s_time(h: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray) -> FloatArray:
    """Minimum rest-to-rest time ``2 Ta + Tv`` (s) of :func:`double_s_phases`, elementwise."""
    _, ta, tv = double_s_phases(h, v, a, j)
    return 2.0 * ta + tv


def _phase_table(
    dq: FloatArray, v: FloatArray, a: FloatArray, j: FloatArray, T: float
) -> tuple[FloatArray, FloatArray]:
    """Per joint (n,): phase end times (n, 7) on [0, T] and phase jerks (n, 7)."""
    h = np.abs(dq)
    tj, ta, tv = double_s_phases(h, v, a, j)
    own = 2.0 * ta + tv
    moving = h > 0.0
    lam = np.where(moving, T / np.where(moving, own, 1.0), 1.0)
    tc = ta - 2.0 * tj
    lens = np.stack([tj, tc, tj, tv, tj, tc, tj], axis=-1) * lam[:, None]
    lens = np.maximum(lens, 0.0)
    sign = np.sign(dq)
    jerk = (j / lam**3 * sign)[:, None] * np.array([1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0])
    jerk = np.where(moving[:, None], jerk, 0.0)
    ends = np.cumsum(lens, axis=-1)
    ends[:, -1] = T
    return ends, jerk


def rest_to_rest(
    q0: FloatArray,
    q1: FloatArray,
    vmax: FloatArray,
    amax: FloatArray,
    jmax: FloatArray,
    duration: float | None = None,
) -> PiecewisePolynomial:
    """Synchronized time-optimal jerk-limited rest-to-rest motion (piecewise cubic).

    Parameters
    ----------
    q0, q1 : (n,) float, rad
        Start and goal (at rest), not equal.
    vmax, amax, jmax : (n,) float, rad/s, rad/s², rad/s³
        Positive limits.
    duration : float, s, optional
        Stretch to this duration (≥ the minimum time); default: the minimum time.

    Returns
    -------
    PiecewisePolynomial
        Degree 3, batch shape (), on the union of the joints' phase boundaries (phases
        shorter than 1e-12·T are merged away). Velocity, acceleration and jerk stay
        within the limits up to rounding (the caller checks the exact peaks).
    """
    dq = np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64)
    tmin = float(np.max(double_s_time(np.abs(dq), vmax, amax, jmax)))
    T = tmin if duration is None else max(float(duration), tmin)
    ends, jerk = _phase_table(dq, vmax, amax, jmax, T)
    n = dq.shape[0]
    # Exact state at every phase start by integrating the constant-jerk pieces.
    starts = np.concatenate([np.zeros((n, 1)), ends[:, :-1]], axis=1)
    lens = ends - starts
    state = np.zeros((n, 8, 3))  # q, v, a at the start of phase k (k = 7: the end)
    state[:, 0, 0] = q0
    for k in range(7):
        d = lens[:, k]
        q, v, ac = state[:, k, 0], state[:, k, 1], state[:, k, 2]
        jk = jerk[:, k]
        state[:, k + 1, 0] = q + v * d + ac * d**2 / 2.0 + jk * d**3 / 6.0
        state[:, k + 1, 1] = v + ac * d + jk * d**2 / 2.0
        state[:, k + 1, 2] = ac + jk * d
    # Merged breaks: the union of the phase boundaries, near-duplicates dropped.
    cand = np.unique(np.concatenate([[0.0, T], ends.ravel()]))
    cand = cand[(cand >= 0.0) & (cand <= T)]
    keep = [0.0]
    tol = 1e-12 * T
    for t in cand[1:]:
        if t - keep[-1] > tol:
            keep.append(float(t))
    keep[-1] = T
    breaks = np.asarray(keep)
    left = breaks[:-1]
    mid = 0.5 * (breaks[:-1] + breaks[1:])
    S = left.shape[0]
    coeffs = np.zeros((S, n, 4))
    for i in range(n):
        k = np.minimum(np.searchsorted(ends[i], mid, side="right"), 6)
        tau = left - starts[i, k]
        q, v, ac = state[i, k, 0], state[i, k, 1], state[i, k, 2]
        jk = jerk[i, k]
        coeffs[:, i, 0] = q + v * tau + ac * tau**2 / 2.0 + jk * tau**3 / 6.0
        coeffs[:, i, 1] = v + ac * tau + jk * tau**2 / 2.0
        coeffs[:, i, 2] = (ac + jk * tau) / 2.0
        coeffs[:, i, 3] = jk / 6.0
    return PiecewisePolynomial._from_arrays(breaks, coeffs)
