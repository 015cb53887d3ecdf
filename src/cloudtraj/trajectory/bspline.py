"""Batched interpolating quintic B-splines (thesis eq. 6.11-6.12, Gasparetto & Zanotto 2007).

The spline of degree p = 5 interpolates the start, the via-points and the goal at given
times, with zero velocity and acceleration at both ends, and is C⁴ (jerk and snap
continuous) at every interior waypoint.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError
from cloudtraj.trajectory.piecewise import PiecewisePolynomial

__all__ = ["QuinticBSpline", "basis_derivatives", "clamped_knots"]

FloatArray = NDArray[np.float64]

DEGREE = 5


def clamped_knots(times: FloatArray, p: int = DEGREE) -> FloatArray:
    """Clamped knot vector (..., m + 2p) from waypoint times (..., m).

    The end times are repeated p+1 times, each interior waypoint time appears once.
    """
    first = np.repeat(times[..., :1], p + 1, axis=-1)
    last = np.repeat(times[..., -1:], p + 1, axis=-1)
    return np.concatenate([first, times[..., 1:-1], last], axis=-1)


def _inv(den: FloatArray) -> FloatArray:
    """1/den with 0 where den == 0 (repeated knots: the basis term vanishes)."""
    safe = np.where(den != 0.0, den, 1.0)
    return np.where(den != 0.0, 1.0 / safe, 0.0)


def basis_derivatives(
    knots: FloatArray, x: FloatArray, nu_max: int, p: int = DEGREE, span: NDArray | None = None
) -> FloatArray:
    """Derivatives of all B-spline basis functions (Cox-de Boor recursion), batched.

    Parameters
    ----------
    knots : (..., L) float, s
        Non-decreasing knot vector, clamped (p+1 equal knots at each end).
    x : (..., P) float, s
        Evaluation points in ``[knots[p], knots[-p-1]]``. A point on an interior knot
        belongs to the span on its right; the right end belongs to the last span.
    nu_max : int
        Highest derivative order.
    span : (..., P) int, optional
        Knot span index of each point (skips the search).

    Returns
    -------
    (..., P, nu_max+1, L-p-1) float
        ``out[..., i, k, j] = d^k B_{j,p}/dt^k (x_i)``, unit 1/s^k.
    """
    n_ctrl = knots.shape[-1] - p - 1
    if span is None:
        span = np.sum(knots[..., None, :] <= x[..., :, None], axis=-1) - 1
        span = np.clip(span, p, n_ctrl - 1)
    u = knots[..., None, :]  # (..., 1, L)
    xx = x[..., :, None]  # (..., P, 1)
    L = knots.shape[-1]
    levels = [(np.arange(L - 1) == span[..., None]).astype(np.float64)]
    # inv[q] = (1/(u[j+q] - u[j]))_j, j = 0..L-1-q, shape (..., 1, L-q).
    inv = [np.empty(0)] + [_inv(u[..., q:] - u[..., : L - q]) for q in range(1, p + 1)]
    for q in range(1, p + 1):
        prev = levels[-1]
        nq = L - 1 - q
        left = (xx - u[..., :nq]) * inv[q][..., :nq] * prev[..., :nq]
        right = (u[..., q + 1 : q + 1 + nq] - xx) * inv[q][..., 1 : 1 + nq] * prev[..., 1 : 1 + nq]
        levels.append(left + right)

    memo: dict[tuple[int, int], FloatArray] = {}

    def deriv(k: int, q: int) -> FloatArray:
        """k-th derivative of the degree-q basis functions, (..., P, L-1-q)."""
        if k == 0:
            return levels[q]
        if k > q:
            return np.zeros(levels[q].shape)
        key = (k, q)
        if key not in memo:
            lower = deriv(k - 1, q - 1)  # length L - q
            nq = L - 1 - q
            iq = inv[q]
            memo[key] = q * (lower[..., :nq] * iq[..., :nq] - lower[..., 1 : 1 + nq] * iq[..., 1:])
        return memo[key]

    return np.stack([deriv(k, p) for k in range(nu_max + 1)], axis=-2)


class QuinticBSpline(PiecewisePolynomial):
    """Interpolating quintic B-spline through waypoints, at rest at both ends, C⁴ inside.

    How knots and control points follow from the via-points: with m waypoint times
    ``t_0 < … < t_{m-1}`` (start, m-2 via-points, goal) the knot vector has m + 10
    entries, ``[t_0]*6 + [t_1, …, t_{m-2}] + [t_{m-1}]*6`` (clamped at the ends, one
    simple knot per interior waypoint, so the pieces between waypoints are C⁴-joined
    quintics). There are m + 4 control points ``P_i`` of the spline
    ``q(t) = Σ_i P_i B_{i,5}(t)`` (de Boor / Cox-de Boor basis); they solve the
    (m+4)x(m+4) collocation system of m interpolation conditions ``q(t_k) = q_k`` and 4
    boundary conditions ``q'(t_0) = q''(t_0) = q'(t_{m-1}) = q''(t_{m-1}) = 0``, solved
    per batch member by Gaussian elimination with partial pivoting in a compiled kernel
    (:mod:`cloudtraj.trajectory._kernels`; six times the speed of batched
    :func:`numpy.linalg.solve` with :func:`basis_derivatives`). The result equals
    ``scipy.interpolate.make_interp_spline(times, q, k=5, bc_type=([(1, 0), (2, 0)],
    [(1, 0), (2, 0)]))``. For m = 2 it is the rest-to-rest quintic
    (control points ``q_0, q_0, q_0, q_1, q_1, q_1``).

    The spline is then converted exactly to the local power basis of
    :class:`PiecewisePolynomial` (one segment per waypoint interval, coefficients from the
    basis derivatives at each segment's left end).

    Time origin: ``times`` may start anywhere; the trajectory is shifted to start at
    ``t = 0`` (``duration = times[-1] - times[0]``). The stored ``times``, ``knots`` and
    ``breaks`` are the shifted ones; the original start is ``t_start``.

    Parameters
    ----------
    times : (..., m) float, s
        Strictly increasing waypoint times, m ≥ 2.
    waypoints : (..., m, n) float, rad
        Joint positions at those times.

    Attributes
    ----------
    times : (..., m) float, s
        Shifted waypoint times (``times[..., 0] == 0``); equal to ``breaks``.
    t_start : (...,) float, s
        The original ``times[..., 0]``.
    waypoints : (..., m, n) float, rad
    knots : (..., m + 10) float, s
    control_points : (..., m + 4, n) float, rad
    """

    _batch_attrs = (
        "breaks",
        "coeffs",
        "times",
        "t_start",
        "waypoints",
        "knots",
        "control_points",
    )

    def __init__(self, times: ArrayLike, waypoints: ArrayLike) -> None:
        t = as_float_array(times, "times", min_ndim=1)
        q = as_float_array(waypoints, "waypoints", min_ndim=2)
        m = t.shape[-1]
        if m < 2:
            raise InputError(
                f"need at least 2 waypoint times (start and goal), got {m}", field="times"
            )
        if q.shape[-2] != m:
            raise InputError(
                f"waypoints must have shape (..., m, n) with m = {m} (len(times)), got {q.shape}",
                field="waypoints",
            )
        if q.shape[-1] == 0:
            raise InputError("waypoints must have at least one joint", field="waypoints")
        if np.any(np.diff(t, axis=-1) <= 0.0):
            raise InputError("times must be strictly increasing", field="times", value=times)
        try:
            batch = np.broadcast_shapes(t.shape[:-1], q.shape[:-2])
        except ValueError as exc:
            raise InputError(
                f"batch shapes of times {t.shape[:-1]} and waypoints {q.shape[:-2]} do not "
                "broadcast"
            ) from exc
        t = np.broadcast_to(t, batch + (m,))
        q = np.broadcast_to(q, batch + q.shape[-2:])
        self._fit(t, q)

    @classmethod
    def from_intervals(cls, waypoints: ArrayLike, intervals: ArrayLike) -> QuinticBSpline:
        """Build from waypoints and the time intervals between them.

        Parameters
        ----------
        waypoints : (..., m, n) float, rad
        intervals : (..., m-1) float, s
            Durations w_i between consecutive waypoints, > 0.
        """
        w = as_float_array(intervals, "intervals", min_ndim=1)
        if np.any(w <= 0.0):
            raise InputError("intervals must be positive", field="intervals", value=intervals)
        times = np.concatenate([np.zeros(w.shape[:-1] + (1,)), np.cumsum(w, axis=-1)], axis=-1)
        return cls(times, waypoints)

    def _fit(self, t: FloatArray, q: FloatArray) -> None:
        from cloudtraj.trajectory._kernels import bspline_fit

        batch = t.shape[:-1]
        m = t.shape[-1]
        n = q.shape[-1]
        t0 = t[..., 0].copy()
        ts = t - t0[..., None]
        ts[..., 0] = 0.0
        C = int(np.prod(batch, dtype=np.int64))
        knots = np.empty((C, m + 2 * DEGREE))
        ctrl = np.empty((C, m + 4, n))
        coeffs = np.empty((C, m - 1, n, DEGREE + 1))
        bspline_fit(
            np.ascontiguousarray(ts.reshape(C, m)),
            np.ascontiguousarray(q.reshape(C, m, n)),
            knots,
            ctrl,
            coeffs,
        )
        self.times = ts
        self.t_start = t0
        self.waypoints = np.array(q)
        self.knots = knots.reshape(batch + knots.shape[1:])
        self.control_points = ctrl.reshape(batch + ctrl.shape[1:])
        self._set(ts, coeffs.reshape(batch + coeffs.shape[1:]))
