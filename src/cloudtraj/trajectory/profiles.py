"""Closed-form point-to-point profiles (thesis eq. 6.7-6.10).

* :class:`Quintic` — one rest-to-rest quintic (eq. 6.7).
* :class:`TwoQuintics` — two rest-to-rest quintics through a via-point (at rest there).
* :class:`SexticVia` — one sextic through a via-point (eq. 6.8-6.10).

All are :class:`~cloudtraj.trajectory.piecewise.PiecewisePolynomial` subclasses, batched
over leading axes ``...``: positions ``(..., n)``, times ``(...,)``, broadcast together.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError
from cloudtraj.trajectory.piecewise import PiecewisePolynomial

__all__ = [
    "Quintic",
    "TwoQuintics",
    "SexticVia",
    "QUINTIC_PEAK_VELOCITY",
    "QUINTIC_PEAK_ACCELERATION",
    "QUINTIC_PEAK_JERK",
    "QUINTIC_PEAK_ACCELERATION_4DP",
]

FloatArray = NDArray[np.float64]

# The peaks of the rest-to-rest quintic q(t) = q0 + D (10 s^3 - 15 s^4 + 6 s^5), s = t / T:
#   velocity      30 s^2 (1 - s)^2 D/T,         largest at s = 1/2:             15/8 D/T;
#   acceleration  60 s (1 - s)(1 - 2 s) D/T^2,  at s = 1/2 -+ 1/(2 sqrt 3):     10/sqrt(3) D/T^2;
#   jerk          60 (1 - 6 s + 6 s^2) D/T^3,   largest at s = 0 and 1:         60 D/T^3.
# So the quickest rest-to-rest quintic over D under limits v, a, j takes
# T = max(15/8 D/v, sqrt(10/sqrt(3) D/a), cbrt(60 D/j)).

#: Peak |velocity| of a rest-to-rest quintic over D in T, in units of D/T: 15/8.
QUINTIC_PEAK_VELOCITY: Final = 15.0 / 8.0
#: Peak |acceleration|, in units of D/T^2: 10/sqrt(3) (5.773502...).
QUINTIC_PEAK_ACCELERATION: Final = 10.0 / math.sqrt(3.0)
#: Peak |jerk|, in units of D/T^3: 60.
QUINTIC_PEAK_JERK: Final = 60.0
#: :data:`QUINTIC_PEAK_ACCELERATION` to four decimals, as the planner's duration estimates
#: (the search bounds and the first candidate) have always used it; kept so that plans stay
#: bit-identical. The difference, 5e-7 relative in the estimate, is immaterial.
QUINTIC_PEAK_ACCELERATION_4DP: Final = 5.7735


def _joint_arrays(**arrays: ArrayLike) -> tuple[list[FloatArray], int]:
    """Validate (..., n) position arrays with a common n; return them and n."""
    names = list(arrays)
    out = [as_float_array(arrays[name], name, min_ndim=1) for name in names]
    n = out[0].shape[-1]
    for name, arr in zip(names[1:], out[1:], strict=True):
        if arr.shape[-1] != n:
            raise InputError(
                f"{name} must have the same number of joints as {names[0]} ({n}), "
                f"got shape {arr.shape}",
                field=name,
            )
    if n == 0:
        raise InputError("positions must have at least one joint", field=names[0])
    return out, n


def _broadcast_batch(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError as exc:
        raise InputError(f"batch shapes {shapes} do not broadcast") from exc


def _positive_time(value: ArrayLike, name: str) -> FloatArray:
    arr = as_float_array(value, name)
    if np.any(arr <= 0.0):
        raise InputError(f"{name} must be positive", field=name, value=value)
    return arr


def _quintic_coeffs(q0: FloatArray, dq: FloatArray, T: FloatArray) -> FloatArray:
    """Rest-to-rest quintic coefficients (..., n, 6) for q0 → q0+dq over T (...,)."""
    Tn = T[..., None]
    c = np.zeros(np.broadcast_shapes(q0.shape, dq.shape, Tn.shape) + (6,))
    c[..., 0] = q0
    c[..., 3] = 10.0 * dq / Tn**3
    c[..., 4] = -15.0 * dq / Tn**4
    c[..., 5] = 6.0 * dq / Tn**5
    return c


class Quintic(PiecewisePolynomial):
    """Rest-to-rest quintic ``q(t) = Σ a_k t^k``, k = 0..5 (eq. 6.7).

    ``q(0) = q0, q(T) = q1``, zero velocity and acceleration at both ends:
    ``q(t) = q0 + (q1 - q0)(10 s³ - 15 s⁴ + 6 s⁵)``, ``s = t/T``.

    Parameters
    ----------
    q0, q1 : (..., n) float, rad
        Start and goal joint positions.
    T : (...,) float, s
        Duration, > 0.

    Attributes
    ----------
    q0, q1 : (..., n) float, rad
    T : (...,) float, s
    """

    _batch_attrs = ("breaks", "coeffs", "q0", "q1", "T")

    def __init__(self, q0: ArrayLike, q1: ArrayLike, T: ArrayLike) -> None:
        (a0, a1), n = _joint_arrays(q0=q0, q1=q1)
        Tv = _positive_time(T, "T")
        batch = _broadcast_batch(a0.shape[:-1], a1.shape[:-1], Tv.shape)
        self.q0 = np.broadcast_to(a0, batch + (n,)).copy()
        self.q1 = np.broadcast_to(a1, batch + (n,)).copy()
        self.T = np.broadcast_to(Tv, batch).copy()
        coeffs = _quintic_coeffs(self.q0, self.q1 - self.q0, self.T)[..., None, :, :]
        breaks = np.stack([np.zeros(batch), self.T], axis=-1)
        self._set(breaks, coeffs)


def _via_arrays(
    q0: ArrayLike, qv: ArrayLike, q1: ArrayLike, T: ArrayLike, tv: ArrayLike | None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Validated, broadcast (q0, qv, q1, tv, T) of a one-via-point profile; tv defaults to T/2."""
    (a0, av, a1), n = _joint_arrays(q0=q0, qv=qv, q1=q1)
    Tv = _positive_time(T, "T")
    tvv = 0.5 * Tv if tv is None else as_float_array(tv, "tv")
    batch = _broadcast_batch(a0.shape[:-1], av.shape[:-1], a1.shape[:-1], Tv.shape, tvv.shape)
    Tb = np.broadcast_to(Tv, batch)
    tvb = np.broadcast_to(tvv, batch)
    if np.any(tvb <= 0.0) or np.any(tvb >= Tb):
        raise InputError("tv must lie strictly between 0 and T", field="tv", value=tv)
    return (
        np.broadcast_to(a0, batch + (n,)).copy(),
        np.broadcast_to(av, batch + (n,)).copy(),
        np.broadcast_to(a1, batch + (n,)).copy(),
        tvb.copy(),
        Tb.copy(),
    )


class TwoQuintics(PiecewisePolynomial):
    """Two rest-to-rest quintics through a via-point.

    The first piece goes from ``q0`` to ``qv`` on ``[0, tv]``, the second from ``qv`` to
    ``q1`` on ``[tv, T]``; each piece has zero velocity and acceleration at both of its
    ends, so the trajectory stops at the via-point. Jerk is discontinuous at ``tv``.

    Parameters
    ----------
    q0, qv, q1 : (..., n) float, rad
        Start, via and goal joint positions.
    tv : (...,) float, s
        Via-point time, 0 < tv < T.
    T : (...,) float, s
        Total duration, > 0.
    """

    _batch_attrs = ("breaks", "coeffs", "q0", "qv", "q1", "tv", "T")

    def __init__(
        self, q0: ArrayLike, qv: ArrayLike, q1: ArrayLike, tv: ArrayLike, T: ArrayLike
    ) -> None:
        self.q0, self.qv, self.q1, self.tv, self.T = _via_arrays(q0, qv, q1, T, tv)
        batch = self.T.shape
        c1 = _quintic_coeffs(self.q0, self.qv - self.q0, self.tv)
        c2 = _quintic_coeffs(self.qv, self.q1 - self.qv, self.T - self.tv)
        breaks = np.stack([np.zeros(batch), self.tv, self.T], axis=-1)
        self._set(breaks, np.stack([c1, c2], axis=-3))


class SexticVia(PiecewisePolynomial):
    """One sextic through a via-point (eq. 6.8-6.10).

    ``q(0) = q0, q'(0) = q''(0) = 0, q(tv) = qv, q(T) = q1, q'(T) = q''(T) = 0``.
    Hence ``a0 = q0, a1 = a2 = 0`` and ``a3..a6`` solve the 4x4 linear system (eq. 6.10)
    of the remaining four conditions, written in normalised time ``s = t/T`` (which makes
    the matrix depend on ``tv/T`` only) and solved batched. The matrix is regular for
    every ``0 < tv < T``: its kernel on the last three rows is ``s³(1-s)³`` which does
    not vanish at ``tv/T``.

    Parameters
    ----------
    q0, qv, q1 : (..., n) float, rad
        Start, via and goal joint positions.
    T : (...,) float, s
        Duration, > 0.
    tv : (...,) float, s, optional
        Via-point time, 0 < tv < T; default ``T/2``.
    """

    _batch_attrs = ("breaks", "coeffs", "q0", "qv", "q1", "tv", "T")

    def __init__(
        self,
        q0: ArrayLike,
        qv: ArrayLike,
        q1: ArrayLike,
        T: ArrayLike,
        tv: ArrayLike | None = None,
    ) -> None:
        self.q0, self.qv, self.q1, self.tv, self.T = _via_arrays(q0, qv, q1, T, tv)
        batch, n = self.T.shape, self.q0.shape[-1]
        sv = self.tv / self.T
        k = np.arange(3, 7, dtype=np.float64)
        A = np.empty(batch + (4, 4))
        A[..., 0, :] = sv[..., None] ** k  # q(tv) = qv
        A[..., 1, :] = 1.0  # q(T) = q1
        A[..., 2, :] = k  # q'(T) = 0
        A[..., 3, :] = k * (k - 1.0)  # q''(T) = 0
        rhs = np.zeros(batch + (4, n))
        rhs[..., 0, :] = self.qv - self.q0
        rhs[..., 1, :] = self.q1 - self.q0
        b = np.linalg.solve(A, rhs)  # (..., 4, n): b_k = a_k T^k
        coeffs = np.zeros(batch + (n, 7))
        coeffs[..., 0] = self.q0
        Tp = self.T[..., None, None] ** k  # (..., 1, 4)
        coeffs[..., 3:] = np.swapaxes(b, -1, -2) / Tp
        breaks = np.stack([np.zeros(batch), self.T], axis=-1)
        self._set(breaks, coeffs[..., None, :, :])
