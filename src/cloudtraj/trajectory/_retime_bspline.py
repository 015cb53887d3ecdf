"""The first retiming: a C⁴ quintic B-spline whose interval durations alone are free.

Kept as the reference that :func:`cloudtraj.trajectory.retime.retime` must not be worse
than (benchmark and tests); :func:`retime_bspline` is the function.

Time-jerk optimal retiming of a quintic B-spline through waypoints (thesis eq. 6.2).

Minimise over the interval durations ``w`` (m-1,)::

    α · N · Σ_i w_i  +  (1 - α) · Σ_j ∫ q⃛_j(t)² dt

subject to the exact peaks ``max|q̇_j| ≤ vmax_j``, ``max|q̈_j| ≤ amax_j``,
``max|q⃛_j| ≤ jmax_j`` for every joint j (and an optional user constraint).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.trajectory.bspline import QuinticBSpline
from cloudtraj.trajectory.profiles import (
    QUINTIC_PEAK_ACCELERATION,
    QUINTIC_PEAK_JERK,
    QUINTIC_PEAK_VELOCITY,
)
from cloudtraj.trajectory.retime import Fallback

__all__ = ["retime_bspline", "RetimeInfo", "RetimedBSpline", "feasible_scale"]

FloatArray = NDArray[np.float64]

# Rest-to-rest quintic peak factors: v = 15/8 Δ/T, a = 10/sqrt(3) Δ/T², j = 60 Δ/T³.
_KV, _KA, _KJ = QUINTIC_PEAK_VELOCITY, QUINTIC_PEAK_ACCELERATION, QUINTIC_PEAK_JERK


@dataclass(frozen=True)
class RetimeInfo:
    """What :func:`retime` did.

    Attributes
    ----------
    objective : float
        α·N·Σw + (1-α)·Σ_j ∫q⃛_j² dt of the returned trajectory (s + rad²/s⁵ mixed, as in
        eq. 6.2).
    time_term : float, s
        N·Σw.
    jerk_term : float, rad²/s⁵
        Σ_j ∫q⃛_j² dt.
    intervals : (m-1,) float, s
        Returned interval durations.
    initial_intervals : (m-1,) float, s
        The feasible initial guess.
    iterations : int
        SLSQP iterations.
    evaluations : int
        Batched trajectory evaluations (each also gives the finite-difference Jacobian).
    converged : bool
        SLSQP reported success.
    message : str
        SLSQP message.
    fallback : Fallback
        ``NONE`` (optimizer result used as is), ``SCALED`` (optimizer result scaled up
        to exact feasibility), ``INITIAL`` (the feasible initial guess was better) or
        ``SLOWED`` (slowed down until the user constraint held).
    """

    objective: float
    time_term: float
    jerk_term: float
    intervals: FloatArray
    initial_intervals: FloatArray
    iterations: int
    evaluations: int
    converged: bool
    message: str
    fallback: Fallback


class RetimedBSpline(QuinticBSpline):
    """A :class:`QuinticBSpline` returned by :func:`retime`, with its ``info``."""

    info: RetimeInfo


def feasible_scale(
    spline: QuinticBSpline, vmax: FloatArray, amax: FloatArray, jmax: FloatArray
) -> FloatArray:
    """Smallest uniform time scale s making the spline feasible, (...,) float.

    Scaling every time by s scales velocity by 1/s, acceleration by 1/s², jerk by 1/s³,
    so ``s = max_j max(v_j/vmax_j, sqrt(a_j/amax_j), cbrt(j_j/jmax_j))``.
    """
    pk = spline.peaks()
    s = np.maximum(np.maximum(pk.qd / vmax, np.sqrt(pk.qdd / amax)), np.cbrt(pk.qddd / jmax))
    return np.max(s, axis=-1)


def _limit_violation(spline: QuinticBSpline, lim: FloatArray) -> float:
    """max over joints and v/a/j of peak/limit - 1 (≤ 0 is feasible)."""
    pk = spline.peaks()
    ratios = np.stack([pk.qd, pk.qdd, pk.qddd], axis=-2) / lim  # (..., 3, n)
    return float(np.max(ratios) - 1.0)


def _scale_to_feasible(
    waypoints: FloatArray, w: FloatArray, lim: FloatArray, only_up: bool
) -> FloatArray:
    """Scale w uniformly so that every exact peak is ≤ its limit (bitwise, in float)."""
    spline = QuinticBSpline.from_intervals(waypoints, w)
    s = float(feasible_scale(spline, lim[0], lim[1], lim[2]))
    if s <= 0.0:  # no motion at all
        return w
    if only_up and s <= 1.0 and _limit_violation(spline, lim) <= 0.0:
        return w
    w = w * s
    for _ in range(60):  # guard against rounding: nudge until the float check passes
        if _limit_violation(QuinticBSpline.from_intervals(waypoints, w), lim) <= 0.0:
            return w
        w = w * (1.0 + 4e-12)
    raise NoPlanError("retime: could not scale the trajectory to exact feasibility")


def _initial_intervals(waypoints: FloatArray, lim: FloatArray) -> FloatArray:
    """Per-interval rest-to-rest quintic times from the limits (not yet scaled)."""
    dq = np.abs(np.diff(waypoints, axis=0))  # (m-1, n)
    t = np.maximum(
        np.maximum(_KV * dq / lim[0], np.sqrt(_KA * dq / lim[1])), np.cbrt(_KJ * dq / lim[2])
    )
    w = np.max(t, axis=1)
    top = float(np.max(w))
    floor = 1e-3 * top if top > 0.0 else 1.0
    return np.maximum(w, floor)


def retime_bspline(
    waypoints: ArrayLike,
    vmax: ArrayLike,
    amax: ArrayLike,
    jmax: ArrayLike,
    alpha: float,
    *,
    constraint: Callable[[QuinticBSpline], ArrayLike] | None = None,
    w0: ArrayLike | None = None,
    tol: float = 1e-10,
    max_iter: int = 200,
) -> RetimedBSpline:
    """Time-jerk optimal quintic B-spline through waypoints under exact v/a/j limits.

    Minimises ``α·N·Σw + (1-α)·Σ_j ∫q⃛_j² dt`` (eq. 6.2) over the interval durations w
    with SLSQP on ``log w`` (deterministic, bounded to [w_init/50, 50·w_init]); the
    constraints are the per-segment, per-joint exact peaks over their limits. Gradients
    are central finite differences evaluated as one batched spline evaluation.

    The initial guess is the rest-to-rest quintic time of every interval
    (``1.875|Δq|/v``, ``sqrt(5.7735|Δq|/a)``, ``cbrt(60|Δq|/j)``, worst joint), then
    scaled uniformly to exact feasibility in closed form (times × s scale v, a, j by
    1/s, 1/s², 1/s³). After optimizing the result is checked exactly; if it violates a
    limit it is scaled up to feasibility; if the initial guess is better it is used.

    Parameters
    ----------
    waypoints : (m, n) float, rad
        Joint positions, m ≥ 2.
    vmax, amax, jmax : (n,) float, rad/s, rad/s², rad/s³
        Positive limits (symmetric: |q̇| ≤ vmax ...).
    alpha : float
        Weight in [0, 1]; 1 = minimum time, 0 = minimum jerk (then the intervals go to
        their upper bounds).
    constraint : callable, optional
        ``constraint(spline) -> g`` (k,) float with g ≤ 0 feasible (e.g. torque margin),
        for a :class:`QuinticBSpline` with empty batch shape. Added to SLSQP; the
        returned trajectory satisfies it to ``1e-9`` (slowed down if needed).
    w0 : (m-1,) float, s, optional
        Initial interval durations, positive (scaled to feasibility first).
    tol : float
        SLSQP ``ftol`` on the objective normalised by its initial value.
    max_iter : int
        SLSQP iteration limit.

    Returns
    -------
    RetimedBSpline
        A :class:`QuinticBSpline` (batch shape ()) through the waypoints, with ``info``
        (:class:`RetimeInfo`: ``objective``, ``intervals``, ``iterations`` ...).

    Raises
    ------
    InputError
        Bad shapes, fewer than 2 waypoints, non-positive limits, α outside [0, 1], NaN.
    NoPlanError
        The user constraint cannot be satisfied even after slowing down 20×.
    """
    q = as_float_array(waypoints, "waypoints", shape=(None, None))
    m, n = q.shape
    if m < 2:
        raise InputError(f"need at least 2 waypoints (start and goal), got {m}", field="waypoints")
    if n < 1:
        raise InputError("waypoints must have at least one joint", field="waypoints")
    lims = []
    for name, value in (("vmax", vmax), ("amax", amax), ("jmax", jmax)):
        arr = as_float_array(value, name, shape=(n,))
        if np.any(arr <= 0.0):
            raise InputError(f"{name} must be positive", field=name, value=value)
        lims.append(arr)
    lim = np.stack(lims)  # (3, n)
    try:
        a = float(alpha)
    except (TypeError, ValueError) as exc:
        raise InputError("alpha must be a number in [0, 1]", field="alpha", value=alpha) from exc
    if not 0.0 <= a <= 1.0:  # also rejects NaN
        raise InputError("alpha must be in [0, 1]", field="alpha", value=alpha)
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise InputError("max_iter must be a positive integer", field="max_iter", value=max_iter)
    if not (float(tol) > 0.0):
        raise InputError("tol must be positive", field="tol", value=tol)
    if constraint is not None and not callable(constraint):
        raise InputError("constraint must be callable", field="constraint")

    if w0 is None:
        w_start = _initial_intervals(q, lim)
    else:
        w_start = as_float_array(w0, "w0", shape=(m - 1,))
        if np.any(w_start <= 0.0):
            raise InputError("w0 must be positive", field="w0", value=w0)
    w_init = _scale_to_feasible(q, w_start, lim, only_up=False)

    k = m - 1
    h = 1e-6
    time_weight = a * n
    jerk_weight = 1.0 - a
    cache: dict[bytes, tuple[float, FloatArray, FloatArray, FloatArray]] = {}
    n_eval = [0]

    def objective_parts(spl: QuinticBSpline) -> FloatArray:
        return np.sum(spl.jerk_integral(), axis=-1)

    def evaluate(x: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray]:
        """Objective, its gradient, constraints (≥ 0 feasible) and their Jacobian at x."""
        key = x.tobytes()
        if key in cache:
            return cache[key]
        n_eval[0] += 1
        X = np.repeat(x[None, :], 2 * k + 1, axis=0)
        X[1 : k + 1] += h * np.eye(k)
        X[k + 1 :] -= h * np.eye(k)
        W = np.exp(X)
        spl = QuinticBSpline.from_intervals(q, W)
        F = time_weight * np.sum(W, axis=-1) + jerk_weight * objective_parts(spl)
        pk = spl.peaks(per_segment=True)
        G = np.concatenate(
            [
                (1.0 - pk.qd / lim[0]).reshape(2 * k + 1, -1),
                (1.0 - pk.qdd / lim[1]).reshape(2 * k + 1, -1),
                (1.0 - pk.qddd / lim[2]).reshape(2 * k + 1, -1),
            ],
            axis=-1,
        )
        if constraint is not None:
            user = np.stack(
                [
                    np.atleast_1d(np.asarray(constraint(spl[i]), dtype=np.float64)).ravel()
                    for i in range(2 * k + 1)
                ]
            )
            G = np.concatenate([G, -user], axis=-1)
        grad = (F[1 : k + 1] - F[k + 1 :]) / (2.0 * h)
        jac = ((G[1 : k + 1] - G[k + 1 :]) / (2.0 * h)).T
        out = (float(F[0]), grad, G[0], jac)
        if len(cache) > 64:
            cache.clear()
        cache[key] = out
        return out

    x0 = np.log(w_init)
    f0 = evaluate(x0)[0]
    fscale = f0 if f0 > 0.0 else 1.0
    bounds = [(xi - np.log(50.0), xi + np.log(50.0)) for xi in x0]
    res = minimize(
        lambda x: evaluate(x)[0] / fscale,
        x0,
        jac=lambda x: evaluate(x)[1] / fscale,
        method="SLSQP",
        bounds=bounds,
        constraints=[
            {"type": "ineq", "fun": lambda x: evaluate(x)[2], "jac": lambda x: evaluate(x)[3]}
        ],
        options={"maxiter": max_iter, "ftol": float(tol)},
    )

    def total(w: FloatArray) -> tuple[float, float, float]:
        spl = QuinticBSpline.from_intervals(q, w)
        tt = n * float(np.sum(w))
        jj = float(np.sum(spl.jerk_integral()))
        return a * tt + (1.0 - a) * jj, tt, jj

    def user_ok(w: FloatArray) -> bool:
        if constraint is None:
            return True
        g = np.asarray(constraint(QuinticBSpline.from_intervals(q, w)), dtype=np.float64)
        return bool(np.all(g <= 1e-9))

    w_opt = np.exp(np.asarray(res.x, dtype=np.float64))
    fallback = Fallback.NONE
    if not np.all(np.isfinite(w_opt)):
        w_opt, fallback = w_init, Fallback.INITIAL
    else:
        w_fix = _scale_to_feasible(q, w_opt, lim, only_up=True)
        if not np.array_equal(w_fix, w_opt):
            fallback = Fallback.SCALED
        w_opt = w_fix
    if (
        fallback is not Fallback.INITIAL
        and user_ok(w_init)
        and (total(w_init)[0] < total(w_opt)[0] or not user_ok(w_opt))
    ):
        w_opt, fallback = w_init, Fallback.INITIAL
    if not user_ok(w_opt):
        for i in range(1, 62):
            w_try = w_opt * 1.05**i
            if user_ok(w_try):
                w_opt, fallback = w_try, Fallback.SLOWED
                break
        else:
            raise NoPlanError("retime: the constraint callback is violated even 20x slower")

    obj, tt, jj = total(w_opt)
    base = QuinticBSpline.from_intervals(q, w_opt)
    out = RetimedBSpline.__new__(RetimedBSpline)
    for name in QuinticBSpline._batch_attrs:
        setattr(out, name, getattr(base, name))
    out.info = RetimeInfo(
        objective=obj,
        time_term=tt,
        jerk_term=jj,
        intervals=w_opt,
        initial_intervals=w_init,
        iterations=int(getattr(res, "nit", 0)),
        evaluations=n_eval[0],
        converged=bool(res.success),
        message=str(res.message),
        fallback=fallback,
    )
    return out
