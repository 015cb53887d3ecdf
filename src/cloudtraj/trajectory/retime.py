"""Jerk-limited, near time-optimal retiming through waypoints (thesis eq. 6.2).

:func:`retime` returns a :class:`PiecewisePolynomial` through the given joint waypoints,
at rest at both ends, that minimises::

    α · N · T  +  (1 - α) · Σ_j ∫ q⃛_j(t)² dt        (T = total duration, N = joints)

under ``|q̇_j| ≤ vmax_j``, ``|q̈_j| ≤ amax_j``, ``|q⃛_j| ≤ jmax_j`` (checked at the exact
polynomial peaks) and optionally the torque limits of a :class:`~cloudtraj.robot.Robot`.

How
---
* **Two waypoints, α = 1**: the exact answer, the synchronized time-optimal double-S
  (:mod:`cloudtraj.trajectory.double_s`, piecewise cubic).
* **Otherwise**: every waypoint interval is split into ``knots`` equal pieces; each
  piece is a quintic Hermite polynomial between the states ``(q, q̇, q̈)`` of its two
  knots, so the trajectory is C² (jerk may jump at a knot, as in a bang-bang profile).
  The decision variables are the interval durations (as logarithms), the velocities and
  accelerations at the interior waypoints and the full states of the extra knots. SLSQP
  solves the problem with analytic gradients; the limits are imposed at ``samples``
  points per piece and the result is then checked at the exact peaks and, if a peak
  exceeds its limit, stretched uniformly in time (velocity, acceleration and jerk scale
  by 1/λ, 1/λ², 1/λ³) until every exact peak holds.
* **Warm start**: the better (by the objective) of two feasible guesses: per interval the
  time-optimal rest-to-rest time of the slowest joint with waypoint velocities from the
  neighbouring mean speeds, and the C⁴ quintic B-spline on those intervals (the previous
  ``retime``), each stretched or shrunk to exact feasibility. At α = 1 with extra knots
  the start is instead the optimum with one piece per interval (solved first the same
  way; exactly representable with more knots). The returned trajectory is never worse
  than its warm start.
* The problem's values and gradients come from one compiled kernel
  (:mod:`cloudtraj.trajectory._retime_kernels`).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.trajectory.double_s import double_s_time, rest_to_rest
from cloudtraj.trajectory.piecewise import PiecewisePolynomial

if TYPE_CHECKING:
    from cloudtraj.robot.model import Robot

__all__ = ["retime", "RetimeInfo", "RetimedTrajectory", "time_scaled", "sample_times"]

FloatArray = NDArray[np.float64]

_COARSE_ITER = 30

#: Most samples :func:`sample_times` produces.
MAX_SAMPLES = 10_000_000

# Powers of h in the Hermite data y = (q0, h v0, h² a0, q1, h v1, h² a1).
_E = np.array([0, 1, 2, 0, 1, 2], dtype=np.float64)


def _hermite_basis() -> FloatArray:
    """B (6, 6): basis function l is Σ_k B[l, k] s^k on s ∈ [0, 1] (quintic Hermite)."""
    A = np.zeros((6, 6))
    for c in range(3):
        for k in range(c, 6):
            fall = math.factorial(k) / math.factorial(k - c)
            A[c, k] = fall * (0.0 ** (k - c) if k > c else 1.0)
            A[3 + c, k] = fall
    return np.asarray(np.linalg.solve(A, np.eye(6)).T, dtype=np.float64)


_B = _hermite_basis()


def _basis_deriv(s: FloatArray, nu: int) -> FloatArray:
    """N (len(s), 6): nu-th s-derivative of the Hermite basis functions at s."""
    k = np.arange(6)
    fall = np.ones(6)
    for i in range(nu):
        fall = fall * (k - i)
    pw = np.where(k >= nu, np.maximum(k - nu, 0), 0)
    mono = np.where(k >= nu, fall * s[:, None] ** pw, 0.0)  # (P, 6): d^nu s^k
    return mono @ _B.T


def _jerk_gram() -> FloatArray:
    """G (6, 6) = ∫₀¹ N_l'''(s) N_m'''(s) ds (exact, by Gauss-Legendre with 4 nodes)."""
    x, w = np.polynomial.legendre.leggauss(4)
    s = 0.5 * (x + 1.0)
    N3 = _basis_deriv(s, 3)
    return (N3 * (0.5 * w)[:, None]).T @ N3


_G = _jerk_gram()


class Fallback(enum.StrEnum):
    """What :func:`retime` did to the optimizer's result: ``NONE`` (used as is), ``SCALED``
    (stretched to exact feasibility), ``INITIAL`` (the feasible warm start was better) or
    ``SLOWED`` (stretched until the torque limits or the user constraint held)."""

    NONE = "none"
    SCALED = "scaled"
    INITIAL = "initial"
    SLOWED = "slowed"


@dataclass(frozen=True)
class RetimeInfo:
    """What :func:`retime` did.

    Attributes
    ----------
    objective : float
        α·N·T + (1-α)·Σ_j ∫q⃛_j² dt of the returned trajectory.
    time_term : float, s
        N·T.
    jerk_term : float, rad²/s⁵
        Σ_j ∫q⃛_j² dt.
    intervals : (m-1,) float, s
        Durations between consecutive waypoints.
    waypoint_times : (m,) float, s
        Times at which the trajectory passes the waypoints (``waypoint_times[0] == 0``).
    velocities : (m, n) float, rad/s
        Velocities at the waypoints (zero at both ends).
    accelerations : (m, n) float, rad/s²
        Accelerations at the waypoints (zero at both ends).
    initial_intervals : (m-1,) float, s
        The intervals of the feasible warm start.
    method : str
        ``"double-s"`` (exact time-optimal rest-to-rest) or ``"hermite"`` (optimized).
    knots : int
        Pieces per waypoint interval (1 = no extra knots).
    iterations : int
        SLSQP iterations (0 for double-s).
    evaluations : int
        Objective/constraint evaluations.
    converged : bool
        SLSQP reported success (True for double-s).
    message : str
        SLSQP's message.
    fallback : Fallback
        ``NONE``, ``SCALED`` (stretched to exact feasibility), ``INITIAL`` (the warm start
        was better) or ``SLOWED`` (stretched until the torque limits or the user
        constraint held); a StrEnum, equal to "none", "scaled", "initial", "slowed".
    """

    objective: float
    time_term: float
    jerk_term: float
    intervals: FloatArray
    waypoint_times: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    initial_intervals: FloatArray
    method: str
    knots: int
    iterations: int
    evaluations: int
    converged: bool
    message: str
    fallback: Fallback


class RetimedTrajectory(PiecewisePolynomial):
    """A :class:`PiecewisePolynomial` returned by :func:`retime`, with its ``info``."""

    info: RetimeInfo


def time_scaled(traj: PiecewisePolynomial, lam: float) -> PiecewisePolynomial:
    """The same path ``lam`` times slower: ``q'(t) = q(t/λ)``, λ > 0.

    Velocity, acceleration and jerk scale by 1/λ, 1/λ², 1/λ³.
    """
    k = np.arange(traj.coeffs.shape[-1])
    return PiecewisePolynomial._from_arrays(traj.breaks * lam, traj.coeffs / lam**k)


def _peak_ratio(traj: PiecewisePolynomial, lim: FloatArray) -> tuple[float, float]:
    """(max peak/limit, uniform time scale that makes it feasible)."""
    pk = traj.peaks()
    r = np.stack([pk.qd, pk.qdd, pk.qddd]) / lim
    s = max(float(np.max(r[0])), float(np.sqrt(np.max(r[1]))), float(np.cbrt(np.max(r[2]))))
    return float(np.max(r)), s


def _make_feasible(
    traj: PiecewisePolynomial, lim: FloatArray, only_up: bool
) -> tuple[PiecewisePolynomial, float]:
    """Scale in time so that every exact peak is ≤ its limit in float; (traj, λ)."""
    worst, s = _peak_ratio(traj, lim)
    if s <= 0.0:
        return traj, 1.0
    if only_up and worst <= 1.0:
        return traj, 1.0
    lam = s
    for _ in range(60):
        out = time_scaled(traj, lam)
        if _peak_ratio(out, lim)[0] <= 1.0:
            return out, lam
        lam *= 1.0 + 4e-12
    raise NoPlanError("retime: could not scale the trajectory to exact feasibility")


def sample_times(traj: PiecewisePolynomial, dt: Any, name: str = "dt") -> FloatArray:
    """Uniform sample times ``0, dt, …`` up to and including the end, (K,) float, s.

    Raises
    ------
    InputError
        ``dt`` not a positive finite number, or more than :data:`MAX_SAMPLES` samples.
    """
    try:
        d = float(dt)
    except (TypeError, ValueError) as exc:
        raise InputError("must be a positive number of seconds", field=name, value=dt) from exc
    if not (math.isfinite(d) and d > 0.0):
        raise InputError("must be a positive finite number of seconds", field=name, value=dt)
    T = float(np.max(traj.duration))
    k = int(math.ceil(T / d - 1e-9)) + 1
    if k > MAX_SAMPLES:
        raise InputError(
            f"would give {k:,} samples over {T:.6g} s; at most {MAX_SAMPLES:,} allowed",
            field=name,
            value=dt,
        )
    t = np.arange(k) * d
    t[-1] = min(t[-1], T)
    if t[-1] < T:
        t = np.append(t, T)
    return np.asarray(t, dtype=np.float64)


class _Hermite:
    """The decision-variable layout and the analytic values/gradients of the problem."""

    def __init__(self, q: FloatArray, lim: FloatArray, P: int, S: int, alpha: float) -> None:
        m, n = q.shape
        self.q, self.lim, self.P, self.m, self.n = q, lim, P, m, n
        k = m - 1
        self.k = k
        K = k * P
        self.K = K
        self.alpha = alpha
        base = np.zeros((K + 1, n, 3))
        base[::P, :, 0] = q
        free = np.zeros((K + 1, n, 3), dtype=bool)
        free[1:K, :, 1:] = True  # interior knots: free velocity and acceleration
        extra = np.ones(K + 1, dtype=bool)
        extra[::P] = False
        free[extra, :, 0] = True  # extra knots: free position too
        span = np.ptp(q, axis=0)
        qscale = np.where(span > 0.0, span, 1.0)
        scale = np.stack([np.broadcast_to(qscale, (n,)), lim[0], lim[1]], axis=-1)
        self.base, self.free = base, free
        self.free_flat = np.flatnonzero(free)
        self.scale_free = np.broadcast_to(scale, (K + 1, n, 3))[free]
        nfree = int(free.sum())
        self.nz = k + nfree
        varidx = np.full((K + 1, n, 3), -1, dtype=np.intp)
        varidx[free] = k + np.arange(nfree)
        self.varidx = varidx
        self.interval_of_piece = np.repeat(np.arange(k), P)
        s = np.linspace(0.0, 1.0, S)
        self.N = [_basis_deriv(s, nu) for nu in (0, 1, 2, 3)]  # each (S, 6)
        self.Nall = np.stack(self.N[1:])  # (3, S, 6)
        self.NT = np.ascontiguousarray(self.Nall.transpose(0, 2, 1))[:, None]  # (3, 1, 6, S)
        self.E_nu = (_E[None, :] - np.arange(1.0, 4.0)[:, None])[:, None, :]  # (3, 1, 6)
        self.inv_lim = (1.0 / lim)[:, None, :]  # (3, 1, n)
        self.lim_inv = np.ascontiguousarray(1.0 / lim)  # (3, n)
        self.scale_all = np.ascontiguousarray(np.broadcast_to(scale, (K + 1, n, 3)))
        self.nu_idx = np.arange(3)[:, None, None]
        self.S = S
        # Static Jacobian structure: rows (nu, K, s, n), state entries (K, n, l).
        pk = np.arange(K)[:, None, None]
        jn = np.arange(n)[None, :, None]
        ll = np.arange(6)[None, None, :]
        knot = pk + (ll >= 3)
        comp = ll % 3
        var = varidx[knot, jn, comp]  # (K, n, 6)
        self.var_kn = var
        ok = var >= 0
        self.state_sel = ok
        self.state_cols = var[ok]
        self.scale_by_state = np.zeros((K, n, 6))
        sc_all = np.broadcast_to(scale, (K + 1, n, 3))
        self.scale_by_state = sc_all[knot, jn, comp]
        # One constraint per (derivative, piece, joint): the sample of largest |value|.
        nrow = 3 * K * n
        self.nrow = nrow
        rows = np.arange(nrow).reshape(3, K, n)
        rr = np.broadcast_to(rows[..., None], (3, K, n, 6))
        vv = np.broadcast_to(var[None], (3, K, n, 6))
        sel = vv >= 0
        self.jac_sel = sel
        self.jac_rows = rr[sel]
        self.jac_cols = vv[sel]
        self.row_piece = np.broadcast_to(np.arange(K)[None, :, None], (3, K, n)).ravel()
        self.cache: dict[bytes, Any] = {}
        self.n_eval = 0

    # -- layout
    def states(self, z: FloatArray) -> FloatArray:
        st = self.base.copy()
        st.reshape(-1)[self.free_flat] = z[self.k :] * self.scale_free
        return st

    def pack(self, T: FloatArray, st: FloatArray) -> FloatArray:
        return np.concatenate([np.log(T), st[self.free] / self.scale_free])

    def piece_h(self, z: FloatArray) -> FloatArray:
        return np.repeat(np.exp(z[: self.k]) / self.P, self.P)

    def to_pp(self, z: FloatArray) -> PiecewisePolynomial:
        h = self.piece_h(z)
        st = self.states(z)
        x = np.concatenate([st[:-1], st[1:]], axis=-1)  # (K, n, 6)
        y = x * h[:, None, None] ** _E
        c = (y @ _B) / h[:, None, None] ** np.arange(6)
        breaks = np.concatenate([[0.0], np.cumsum(h)])
        return PiecewisePolynomial._from_arrays(breaks, c)

    # -- values and derivatives
    def evaluate(self, z: FloatArray) -> Any:
        """(f, grad, c, jac, J, 1 - c, -jac) at z from the compiled kernel, cached by z."""
        key = z.tobytes()
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        self.n_eval += 1
        from cloudtraj.trajectory._retime_kernels import hermite_eval

        c = np.empty(self.nrow)
        jac = np.empty((self.nrow, self.nz))
        grad = np.empty(self.nz)
        f, J = hermite_eval(
            np.ascontiguousarray(z, dtype=np.float64), self.k, self.P, self.base,
            self.varidx, self.scale_all, self.Nall, _G, _E, self.lim_inv, self.alpha,
            c, jac, grad,
        )  # fmt: skip
        out = (float(f), grad, c, jac, float(J), 1.0 - c, -jac)
        if len(self.cache) >= 4:  # SLSQP asks for f, grad, g, jac at one point in turn
            self.cache.pop(next(iter(self.cache)))
        self.cache[key] = out
        return out

    def evaluate_numpy(self, z: FloatArray) -> Any:
        """The same as :meth:`evaluate` in numpy (the kernel's reference)."""
        k, n = self.k, self.n
        h = self.piece_h(z)
        st = self.states(z)
        x = np.concatenate([st[:-1], st[1:]], axis=-1)  # (K, n, 6)
        # Constraint values: |q^(nu)|/lim at the sample of largest magnitude, (3, K, n).
        hp = h[None, :, None] ** self.E_nu  # (3, K, 6): h^(e_l - nu)
        hp1 = self.E_nu * h[None, :, None] ** (self.E_nu - 1.0)
        xh = x[None] * hp[:, :, None, :]  # (3, K, n, 6)
        vals = xh @ self.NT  # (3, K, n, S)
        arg = np.argmax(np.abs(vals), axis=-1)  # (3, K, n)
        v = np.take_along_axis(vals, arg[..., None], axis=-1)[..., 0]
        sg = np.where(v >= 0.0, 1.0, -1.0) * self.inv_lim  # d(|v|/lim)/dv
        Ns = self.Nall[self.nu_idx, arg]  # (3, K, n, 6)
        c = np.abs(v) * self.inv_lim
        dval_dx = sg[..., None] * Ns * hp[:, :, None, :]
        dval_dh = sg * np.sum(Ns * hp1[:, :, None, :] * x[None], axis=-1)
        dval_dx = dval_dx * self.scale_by_state[None]
        c = c.ravel()
        jac = np.zeros((self.nrow, self.nz))
        jac[self.jac_rows, self.jac_cols] = dval_dx[self.jac_sel]
        jac[np.arange(self.nrow), self.interval_of_piece[self.row_piece]] = (
            dval_dh.ravel() * (h[self.row_piece])
        )
        # Objective: alpha N T + (1 - alpha) Σ ∫ jerk².
        T = np.exp(z[:k])
        a = self.alpha
        y = x * h[:, None, None] ** _E
        Gy = y @ _G
        yGy = np.sum(y * Gy, axis=-1)  # (K, n)
        h5 = h ** (-5.0)
        J = float(np.sum(h5[:, None] * yGy))
        f = a * n * float(np.sum(T)) + (1.0 - a) * J
        dJ_dx = 2.0 * h5[:, None, None] * Gy * h[:, None, None] ** _E
        dJ_dh = np.sum(
            -5.0 * h[:, None] ** (-6.0) * yGy
            + 2.0 * h5[:, None] * np.sum(Gy * _E * h[:, None, None] ** (_E - 1.0) * x, axis=-1),
            axis=-1,
        )  # (K,)
        grad = np.zeros(self.nz)
        w = (dJ_dx * self.scale_by_state)[self.state_sel]
        grad += (1.0 - a) * np.bincount(self.state_cols, weights=w, minlength=self.nz)
        grad[:k] += (1.0 - a) * np.bincount(self.interval_of_piece, weights=dJ_dh * h, minlength=k)
        grad[:k] += a * n * T
        return (f, grad, c, jac, J)


def _mean_speed_start(q: FloatArray, lim: FloatArray, T: FloatArray) -> FloatArray:
    """Waypoint states (m, n, 3) of the heuristic warm start: v from mean speeds, a = 0."""
    m, n = q.shape
    st = np.zeros((m, n, 3))
    st[:, :, 0] = q
    if m > 2:
        d = np.diff(q, axis=0)
        sp = d / T[:, None]
        left, right = sp[:-1], sp[1:]
        same = np.sign(left) * np.sign(right) > 0.0
        mag = np.minimum(np.abs(left), np.abs(right))
        st[1:-1, :, 1] = np.where(same, np.sign(left) * mag, 0.0)
    return st


def _validate(
    waypoints: Any, vmax: Any, amax: Any, jmax: Any, alpha: Any, robot: Robot | None
) -> tuple[FloatArray, FloatArray, float]:
    if isinstance(waypoints, PiecewisePolynomial):
        if waypoints.batch_shape:
            raise InputError(
                "a PiecewisePolynomial path must have batch shape ()", field="waypoints"
            )
        waypoints = waypoints(waypoints.breaks)
    q = as_float_array(waypoints, "waypoints", shape=(None, None))
    m, n = q.shape
    if n < 1:
        raise InputError("waypoints must have at least one joint", field="waypoints")
    if m < 2 or not np.any(q != q[0]):
        raise InputError(
            f"need at least 2 distinct waypoints (start and goal), got {m} row(s) and "
            f"{len(np.unique(q, axis=0))} distinct",
            field="waypoints",
        )
    lims = []
    for name, value in (("vmax", vmax), ("amax", amax), ("jmax", jmax)):
        arr = as_float_array(value, name, shape=(n,))
        if np.any(arr <= 0.0):
            raise InputError(f"{name} must be positive", field=name, value=value)
        lims.append(arr)
    try:
        a = float(alpha)
    except (TypeError, ValueError) as exc:
        raise InputError("alpha must be a number in [0, 1]", field="alpha", value=alpha) from exc
    if not 0.0 <= a <= 1.0:  # also rejects NaN
        raise InputError("alpha must be in [0, 1]", field="alpha", value=alpha)
    if robot is not None:
        if robot.n_joints != n:
            raise InputError(
                f"waypoints have {n} joints, the robot {robot.n_joints}", field="waypoints"
            )
        inside = np.asarray(robot.within_bounds(q))
        if not np.all(inside):
            i = int(np.argmin(inside))
            raise InputError(
                f"waypoint {i} is outside the robot's joint bounds "
                f"[{robot.limits.lower.tolist()}, {robot.limits.upper.tolist()}]",
                field=f"waypoints[{i}]",
                value=q[i].tolist(),
            )
    return q, np.stack(lims), a


def _default_knots(m: int, alpha: float) -> int:
    """Pieces per interval when not given: 2.

    One extra knot per interval lets each joint's jerk switch sign mid-interval (close to
    the bang-bang shape): on random 6-joint paths at α = 1 it shortens the motion by
    12-20 % against one quintic per interval (median within 2 % of Ruckig chained through
    the same waypoint velocities), for 2-3 times the compute; a third piece gains
    under 1 % more at 2.5 times the compute again (``benchmarks/bench_retime.py``).
    """
    return 2


def retime(
    waypoints: ArrayLike | PiecewisePolynomial,
    vmax: ArrayLike,
    amax: ArrayLike,
    jmax: ArrayLike,
    alpha: float = 1.0,
    *,
    knots: int | None = None,
    samples: int = 16,
    duration: float | None = None,
    robot: Robot | None = None,
    constraint: Callable[[PiecewisePolynomial], ArrayLike] | None = None,
    w0: ArrayLike | None = None,
    tol: float = 1e-6,
    max_iter: int | None = None,
) -> RetimedTrajectory:
    """Jerk-limited time-jerk optimal trajectory through waypoints, at rest at both ends.

    Parameters
    ----------
    waypoints : (m, n) float, rad, or PiecewisePolynomial
        Joint positions to pass in order (a path's values at its breaks are taken);
        at least two distinct.
    vmax, amax, jmax : (n,) float, rad/s, rad/s², rad/s³
        Positive finite limits (symmetric).
    alpha : float
        Weight in [0, 1] of eq. 6.2; 1 = minimum time.
    knots : int, optional
        Pieces per waypoint interval (≥ 1; > 1 adds free knots that let a segment
        approach the bang-bang jerk shape). Default 2 (see :func:`_default_knots`).
    samples : int
        Constraint samples per piece in the optimizer (≥ 3); exact peaks are checked after.
    duration : float, s, optional
        Fix the total duration and minimise the jerk integral only (alpha is ignored);
        it must be long enough for the limits (else it is stretched and ``fallback`` says
        ``"scaled"``).
    robot : Robot, optional
        Waypoints must be inside its joint bounds; its finite torque limits are checked
        at 1 ms samples and the trajectory is slowed (uniformly) until they hold.
    constraint : callable, optional
        ``constraint(traj) -> g`` with g ≤ 0 feasible; the trajectory is slowed
        (uniformly in time, bisection to 1e-9) until it holds.
    w0 : (m-1,) float, s, optional
        Initial interval durations (positive) for the warm start.
    tol : float
        SLSQP ``ftol`` (objective normalised by its warm-start value).
    max_iter : int, optional
        SLSQP iteration limit; default 50 at α = 1 (on random 6-joint paths the median
        time is then within 0.5 % of 100 iterations' and 1.5 % under 30's), else 200.

    Returns
    -------
    RetimedTrajectory
        A :class:`PiecewisePolynomial` (batch shape ()) through the waypoints with
        ``info`` (:class:`RetimeInfo`).

    Raises
    ------
    InputError
        NaN or inf, bad shapes, fewer than 2 distinct waypoints, non-positive limits,
        α outside [0, 1], waypoints outside the robot's bounds, bad options.
    NoPlanError
        The torque limits or the constraint fail even 28x slower.
    """
    q, lim, a = _validate(waypoints, vmax, amax, jmax, alpha, robot)
    m, n = q.shape
    repeat = np.concatenate([[False], np.all(q[1:] == q[:-1], axis=1)])
    if np.any(repeat):  # a waypoint repeated in a row is passed once: solve without it
        keep = ~repeat
        w_keep = None
        if w0 is not None:
            w_all = as_float_array(w0, "w0", shape=(m - 1,))
            w_keep = w_all[keep[1:]]
        sub = retime(
            q[keep], lim[0], lim[1], lim[2], alpha, knots=knots, samples=samples,
            duration=duration, robot=robot, constraint=constraint, w0=w_keep, tol=tol,
            max_iter=max_iter,
        )  # fmt: skip
        idx = np.cumsum(keep) - 1  # original waypoint -> kept waypoint
        si = sub.info
        wt = si.waypoint_times[idx]
        sub.info = replace(
            si,
            intervals=np.diff(wt),
            waypoint_times=wt,
            velocities=si.velocities[idx],
            accelerations=si.accelerations[idx],
            initial_intervals=np.diff(
                np.concatenate([[0.0], np.cumsum(si.initial_intervals)])[idx]
            ),
        )
        return sub
    P = _default_knots(m, a) if knots is None else knots
    if not (isinstance(P, int | np.integer) and P >= 1):
        raise InputError("knots must be a positive integer", field="knots", value=knots)
    P = int(P)
    if not (isinstance(samples, int | np.integer) and samples >= 3):
        raise InputError("samples must be an integer >= 3", field="samples", value=samples)
    coarse_iter = _COARSE_ITER
    if max_iter is None:
        max_iter = 30 if a == 1.0 and duration is None else 200
    if not (isinstance(max_iter, int | np.integer) and max_iter >= 1):
        raise InputError("max_iter must be a positive integer", field="max_iter", value=max_iter)
    if not (float(tol) > 0.0):
        raise InputError("tol must be positive", field="tol", value=tol)
    if constraint is not None and not callable(constraint):
        raise InputError("constraint must be callable", field="constraint")
    D: float | None = None
    if duration is not None:
        D = float(as_float_array(duration, "duration", shape=()))
        if D <= 0.0:
            raise InputError("duration must be positive", field="duration", value=duration)
        a = 0.0
    w_user = None
    if w0 is not None:
        w_user = as_float_array(w0, "w0", shape=(m - 1,))
        if np.any(w_user <= 0.0):
            raise InputError("w0 must be positive", field="w0", value=w0)

    dq = np.abs(np.diff(q, axis=0))
    t_seg = np.max(double_s_time(dq, lim[0], lim[1], lim[2]), axis=1)
    floor = 1e-3 * float(np.max(t_seg))
    t_seg = np.maximum(t_seg, floor)

    if m == 2 and a == 1.0 and D is None:
        traj: PiecewisePolynomial = rest_to_rest(q[0], q[1], lim[0], lim[1], lim[2])
        traj, lam = _make_feasible(traj, lim, only_up=True)
        T = float(traj.duration)
        return _finish(
            traj, q, lim, a, np.array([T]), np.array([0.0, T]), np.zeros((2, n)),
            np.zeros((2, n)), np.array([T]), "double-s", 1, 0, 0, True, "exact",
            Fallback.NONE if lam == 1.0 else Fallback.SCALED, robot, constraint,
        )  # fmt: skip

    prob = _Hermite(q, lim, P, int(samples), a)
    starts: list[tuple[str, FloatArray, FloatArray | None]] = []
    for T0 in [w_user] if w_user is not None else [t_seg]:
        starts.append(("mean-speed", T0, _mean_speed_start(q, lim, T0)))
        starts.append(("bspline", T0, None))
    if P > 1 and a == 1.0 and D is None and w_user is None:
        # The single-quintic optimum, exactly representable with extra knots: a start
        # that the finer problem only improves (it alone avoids the finer problem's
        # poor local optima on long straight runs).
        coarse = retime(q, lim[0], lim[1], lim[2], 1.0, knots=1, samples=samples,
                        max_iter=coarse_iter)  # fmt: skip
        ci = coarse.info
        starts = [("coarse", ci.intervals, np.stack([q, ci.velocities, ci.accelerations], -1))]
    best = None
    for _, T0, wst in starts:
        z0 = _start_vector(prob, q, T0, wst)
        z0 = _feasible_z(prob, z0, lim, D)
        f0 = prob.evaluate(z0)[0]
        if best is None or f0 < best[0]:
            best = (f0, z0)
    assert best is not None
    f0, z0 = best
    fscale = f0 if f0 > 0.0 else 1.0
    k = m - 1
    bounds = [(zi - math.log(50.0), zi + math.log(50.0)) for zi in z0[:k]]
    bounds += [(None, None)] * (prob.nz - k)  # knot v, a: held by the sample constraints
    cons: list[dict[str, Any]] = [
        {
            "type": "ineq",
            "fun": lambda z: prob.evaluate(z)[5],
            "jac": lambda z: prob.evaluate(z)[6],
        }
    ]
    if D is not None:
        cons.append(
            {
                "type": "eq",
                "fun": lambda z: np.array([(np.sum(np.exp(z[:k])) - D) / D]),
                "jac": lambda z: (np.exp(z[:k]) / D)[None, :] @ np.eye(k, prob.nz),
            }
        )
    res = minimize(
        lambda z: prob.evaluate(z)[0] / fscale,
        z0,
        jac=lambda z: prob.evaluate(z)[1] / fscale,
        method="SLSQP",
        bounds=bounds,
        constraints=cons,
        options={"maxiter": int(max_iter), "ftol": float(tol)},
    )
    z = np.asarray(res.x, dtype=np.float64)
    fallback = Fallback.NONE
    init_pp = prob.to_pp(z0)
    if not np.all(np.isfinite(z)):
        traj, z, fallback = init_pp, z0, Fallback.INITIAL
    else:
        raw = prob.to_pp(z)
        if D is not None:  # the equality holds to SLSQP's tolerance: make it exact
            raw = time_scaled(raw, D / float(raw.duration))
        traj, lam = _make_feasible(raw, lim, only_up=True)
        if lam != 1.0:
            fallback = Fallback.SCALED
        if _objective(traj, a, D) > _objective(init_pp, a, D):
            traj, z, fallback = init_pp, z0, Fallback.INITIAL
    lam_tot = float(traj.duration) / float(prob.to_pp(z).duration)
    st = prob.states(z)[:: prob.P]
    Tint = np.exp(z[:k]) * lam_tot
    st[:, :, 1] /= lam_tot
    st[:, :, 2] /= lam_tot**2
    wt = np.concatenate([[0.0], np.cumsum(Tint)])
    return _finish(
        traj, q, lim, a, Tint, wt, st[:, :, 1], st[:, :, 2], np.exp(z0[:k]), "hermite", P,
        int(getattr(res, "nit", 0)), prob.n_eval, bool(res.success), str(res.message),
        fallback, robot, constraint,
    )  # fmt: skip


def _objective(traj: PiecewisePolynomial, a: float, D: float | None) -> float:
    J = float(np.sum(traj.jerk_integral()))
    if D is not None:
        return J + 1e6 * max(0.0, float(traj.duration) - D)
    return a * traj.n_joints * float(traj.duration) + (1.0 - a) * J


def _start_vector(
    prob: _Hermite, q: FloatArray, T0: FloatArray, wst: FloatArray | None
) -> FloatArray:
    """Decision vector of a warm start: waypoint states ``wst`` (m, n, 3) or the B-spline."""
    P = prob.P
    K = prob.K
    st = np.zeros((K + 1, prob.n, 3))
    if wst is None:
        from cloudtraj.trajectory.bspline import QuinticBSpline

        spl = QuinticBSpline.from_intervals(q, T0)
        h = np.repeat(T0 / P, P)
        t = np.concatenate([[0.0], np.cumsum(h)])
        t[-1] = float(spl.duration)
        s = spl.sample(t)
        st[:, :, 0], st[:, :, 1], st[:, :, 2] = s.q, s.qd, s.qdd
        st[::P, :, 0] = q
        st[0, :, 1:] = 0.0
        st[-1, :, 1:] = 0.0
    else:
        st[::P] = wst
        if P > 1:  # extra knots on the per-interval Hermite through the waypoint states
            for i in range(q.shape[0] - 1):
                x = np.concatenate([wst[i], wst[i + 1]], axis=-1)  # (n, 6)
                y = x * T0[i] ** _E
                for p in range(1, P):
                    sp = np.array([p / P])
                    for nu in range(3):
                        st[i * P + p, :, nu] = (_basis_deriv(sp, nu) @ y.T)[0] / T0[i] ** nu
    return prob.pack(np.asarray(T0, dtype=np.float64), st)


def _feasible_z(prob: _Hermite, z: FloatArray, lim: FloatArray, D: float | None) -> FloatArray:
    """Rescale a decision vector in time to exact feasibility (or to duration D)."""
    pp = prob.to_pp(z)
    _, s = _peak_ratio(pp, lim)
    lam = s * (1.0 + 1e-9)
    if D is not None:
        lam = max(lam, D / float(pp.duration))
    st = prob.states(z)
    st[:, :, 1] /= lam
    st[:, :, 2] /= lam**2
    T = np.exp(z[: prob.k]) * lam
    return prob.pack(T, st)


def _finish(
    traj: PiecewisePolynomial,
    q: FloatArray,
    lim: FloatArray,
    a: float,
    intervals: FloatArray,
    wt: FloatArray,
    vel: FloatArray,
    acc: FloatArray,
    init: FloatArray,
    method: str,
    P: int,
    nit: int,
    nev: int,
    conv: bool,
    msg: str,
    fallback: Fallback,
    robot: Robot | None,
    constraint: Callable[[PiecewisePolynomial], ArrayLike] | None,
) -> RetimedTrajectory:
    """Slow down for torque / user constraint if needed; wrap with the info."""
    checks: list[Callable[[PiecewisePolynomial], bool]] = []
    if robot is not None and np.any(np.isfinite(robot.limits.torque)):
        tau_lim = robot.limits.torque

        def torque_ok(tr: PiecewisePolynomial) -> bool:
            t = sample_times(tr, 1e-3)
            s = tr.sample(t)
            tau = robot.inverse_dynamics(s.q, s.qd, s.qdd)
            return bool(np.all(np.abs(tau) <= tau_lim))

        checks.append(torque_ok)
    if constraint is not None:
        user = constraint

        def user_ok(tr: PiecewisePolynomial) -> bool:
            g = np.asarray(user(tr), dtype=np.float64)
            return bool(np.all(g <= 1e-9))

        checks.append(user_ok)
    lam = 1.0
    if checks and not all(c(traj) for c in checks):
        lo, hi = 1.0, None
        for i in range(1, 16):
            cand = 1.25**i
            if all(c(time_scaled(traj, cand)) for c in checks):
                hi = cand
                break
            lo = cand
        if hi is None:
            raise NoPlanError(
                "retime: the torque limits or the constraint are violated even 28x slower"
            )
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if all(c(time_scaled(traj, mid)) for c in checks):
                hi = mid
            else:
                lo = mid
            if hi - lo < 1e-10 * hi:
                break
        lam = hi
        traj = time_scaled(traj, lam)
        fallback = Fallback.SLOWED
    J = float(np.sum(traj.jerk_integral()))
    n = q.shape[1]
    tt = n * float(traj.duration)
    out = RetimedTrajectory.__new__(RetimedTrajectory)
    out._set(traj.breaks, traj.coeffs)
    out.info = RetimeInfo(
        objective=a * tt + (1.0 - a) * J,
        time_term=tt,
        jerk_term=J,
        intervals=intervals * lam,
        waypoint_times=wt * lam,
        velocities=vel / lam,
        accelerations=acc / lam**2,
        initial_intervals=init,
        method=method,
        knots=P,
        iterations=nit,
        evaluations=nev,
        converged=conv,
        message=msg,
        fallback=fallback,
    )
    return out
