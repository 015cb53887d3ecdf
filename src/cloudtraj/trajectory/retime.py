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
* **More waypoints, α = 1**: given the velocity and acceleration at every waypoint, the
  fastest motion between two waypoints is Ruckig's exact time-optimal jerk-limited
  segment (:mod:`cloudtraj.trajectory._retime_chain`); the chain of those segments is
  shortened by a deterministic pattern search over the interior waypoint states (each
  joint's state at a waypoint changes two segment times only; joints that set neither
  segment's duration are skipped). It is a local search, so it runs from several starts
  and keeps the shortest: the best of rest at every waypoint (double-S per segment),
  mean speeds and the whole motion's double-S; the quintic B-spline's states; a turning
  start (a joint that turns back at a waypoint passes it braking at full acceleration);
  and two velocity-direction starts from a fixed seed. Without ruckig installed, the
  Hermite solve below is used instead.
* **α < 1 or a fixed duration**: every waypoint interval is split into ``knots`` equal
  pieces; each piece is a quintic Hermite polynomial between the states ``(q, q̇, q̈)``
  of its two knots, so the trajectory is C² (jerk may jump at a knot). The decision
  variables are the interval durations (as logarithms), the velocities and accelerations
  at the interior waypoints and the full states of the extra knots. SLSQP solves the
  problem with analytic gradients from one compiled kernel
  (:mod:`cloudtraj.trajectory._retime_kernels`); the limits are imposed at ``samples``
  points per piece and the result is then checked at the exact peaks and, if a peak
  exceeds its limit, stretched uniformly in time (velocity, acceleration and jerk scale
  by 1/λ, 1/λ², 1/λ³) until every exact peak holds. Its starts: the heuristic
  (mean-speed velocities, or the C⁴ quintic B-spline), the α = 1 answer, and (with
  ``knots > 1``) the answer of the same solve with one piece per interval, solved first.
* **Never worse than what it knows**: the answer is the best, by the requested
  objective, of the solve and every feasible candidate it has: the α = 1 answer, the
  one-piece Hermite solve (when ``knots > 1``) and double-S rest to rest on every
  interval, each first slowed uniformly to its best objective (λ ≥ 1 keeps the limits;
  ``α N λT + (1-α) J/λ⁵`` is least at ``λ⁶ = 5(1-α)J/(αNT)``). ``info.chosen`` says which
  won, ``info.status``/``info.reason`` whether the solve converged and why not. So the
  α < 1 answer never scores worse than the α = 1 answer under its own objective.
* **α = 1 is the fastest**: an α < 1 candidate shorter than the α = 1 answer is
  stretched to its duration before it is scored (λ ≥ 1 keeps the limits), so no α < 1
  answer is shorter than what ``retime(..., alpha=1)`` returns for the same task.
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

from cloudtraj._limits import (
    MAX_JOINT_LIMIT,
    MAX_JOINT_RAD,
    MAX_RETIME_KNOTS,
    MAX_RETIME_PIECES,
    MIN_JOINT_LIMIT,
)
from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.trajectory.double_s import double_s_time, rest_to_rest
from cloudtraj.trajectory.piecewise import PiecewisePolynomial

if TYPE_CHECKING:
    from cloudtraj.robot.model import Robot

__all__ = ["retime", "RetimeInfo", "RetimedTrajectory", "time_scaled", "sample_times"]

FloatArray = NDArray[np.float64]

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
        The optimizer's message (SLSQP's, or the pattern search's).
    fallback : Fallback
        ``NONE``, ``SCALED`` (stretched to exact feasibility), ``INITIAL`` (the warm start
        was better) or ``SLOWED`` (stretched until the torque limits or the user
        constraint held); a StrEnum, equal to "none", "scaled", "initial", "slowed".
    status : str
        ``"exact"`` (closed form), ``"converged"`` or ``"not converged"``: the verdict of
        this call's solve (SLSQP for α < 1, the pattern search at α = 1), whichever
        candidate was returned.
    reason : str
        Why the solve did not converge (empty when it did).
    chosen : str
        The candidate returned, the best by the objective: ``"solve"``, ``"ruckig chain"``
        (α = 1), ``"alpha=1"`` (the α = 1 answer), ``"1-piece"`` (one quintic per
        interval), ``"double-s per segment"`` (rest at every waypoint) or ``"double-s"``
        (two waypoints, exact).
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
    status: str = "converged"
    reason: str = ""
    chosen: str = "solve"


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
    lam = s * (1.0 + 8e-12)  # the peaks of the scaled trajectory move by ulps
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
    if robot is None:
        far = np.argwhere(~(np.abs(q) <= MAX_JOINT_RAD))
        if len(far):
            i, j = (int(v) for v in far[0])
            raise InputError(
                f"joint angles must lie within +-{MAX_JOINT_RAD:g} rad (or the robot's "
                "bounds, when a robot is given)",
                field=f"waypoints[{i}][{j}]",
                value=float(q[i, j]),
            )
    lims = []
    for name, value in (("vmax", vmax), ("amax", amax), ("jmax", jmax)):
        arr = as_float_array(value, name, shape=(n,))
        if np.any(arr <= 0.0):
            raise InputError(f"{name} must be positive", field=name, value=value)
        if np.any(arr < MIN_JOINT_LIMIT) or np.any(arr > MAX_JOINT_LIMIT):
            raise InputError(
                f"{name} must lie in [{MIN_JOINT_LIMIT:g}, {MAX_JOINT_LIMIT:g}] per joint "
                "(rad/s, rad/s^2, rad/s^3)",
                field=name,
                value=arr.tolist(),
            )
        lims.append(arr)
    if isinstance(alpha, str | bytes | bool | np.bool_):
        raise InputError("alpha must be a number in [0, 1]", field="alpha", value=alpha)
    try:
        a = float(alpha)
    except (TypeError, ValueError) as exc:
        raise InputError("alpha must be a number in [0, 1]", field="alpha", value=alpha) from exc
    if not 0.0 <= a <= 1.0:  # also rejects NaN
        raise InputError("alpha must be in [0, 1]", field="alpha", value=alpha)
    if robot is not None:
        if robot.n_joints != n:
            raise InputError(
                f"waypoints have {n} joints, the robot {robot.n_joints}; expected one "
                "column per robot joint",
                field="waypoints",
            )
        tau = np.asarray(robot.limits.torque, dtype=np.float64)
        if not np.all(tau > 0.0):  # zero, negative or NaN
            j = int(np.argmin(tau > 0.0))
            raise InputError(
                f"joint {j + 1} torque limit must be > 0 (inf = not limited)",
                field=f"robot.limits.torque[{j}]",
                value=float(tau[j]),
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


#: SLSQP's default iteration limit of each Hermite solve (α < 1 or a fixed duration).
#: The solve with ``knots`` pieces starts from the one-piece solve's answer too, so few
#: iterations suffice: on 16 random 6-joint paths of 5 waypoints, 50 iterations against
#: 200 (and no such start) give objectives within 0.02 % (median; at most 0.1 %) at
#: α = 0.999 and equal ones at α = 0.9 and 0.5, for about half the compute.
_MAX_ITER = 50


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
        at least two distinct; within the robot's bounds, or +-100 rad without a robot.
    vmax, amax, jmax : (n,) float, rad/s, rad/s², rad/s³
        Limits (symmetric) in [1e-3, 1e6].
    alpha : float
        Weight in [0, 1] of eq. 6.2; 1 = minimum time.
    knots : int, optional
        Pieces per waypoint interval of the Hermite solve (α < 1 or ``duration``; 1..16;
        > 1 adds free knots that let a segment approach the bang-bang jerk shape).
        Default 2 (see :func:`_default_knots`); intervals x knots is at most 200 (the
        optimizer's size). α = 1 uses the Ruckig chain (exact bang-bang segments) and
        ignores it.
    samples : int
        Constraint samples per piece in the optimizer (≥ 3); exact peaks are checked after.
    duration : float, s, optional
        Fix the total duration and minimise the jerk integral only (alpha is ignored);
        it must be long enough for the limits (else it is stretched and ``fallback`` says
        ``"scaled"``).
    robot : Robot, optional
        Waypoints must be inside its joint bounds; its finite torque limits must hold on
        the envelope of 1 ms samples (:func:`~cloudtraj.trajectory.envelope.sample_envelope`,
        a bound between the samples too). At α = 1 they are a constraint of the solve
        (the segments that need it are slowed one by one); the α < 1 candidates are
        slowed uniformly until they hold before they are compared.
    constraint : callable, optional
        ``constraint(traj) -> g`` with g ≤ 0 feasible; the trajectory is slowed
        (uniformly in time, bisection to 1e-9) until it holds.
    w0 : (m-1,) float, s, optional
        Initial interval durations (positive) for the Hermite solve's warm start.
    tol : float
        SLSQP ``ftol`` (objective normalised by its warm-start value).
    max_iter : int, optional
        SLSQP iteration limit of each Hermite solve; default :data:`_MAX_ITER` (30 for
        the Hermite fallback at α = 1 without ruckig).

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
    if not (isinstance(P, int | np.integer) and 1 <= P <= MAX_RETIME_KNOTS):
        raise InputError(
            f"knots must be an integer in [1, {MAX_RETIME_KNOTS}]", field="knots", value=knots
        )
    P = int(P)
    if (m - 1) * P > MAX_RETIME_PIECES:  # refused before the optimizer allocates anything
        raise InputError(
            f"{m - 1} waypoint intervals x {P} knots = {(m - 1) * P} pieces; at most "
            f"{MAX_RETIME_PIECES} (fewer waypoints or knots)",
            field="knots" if knots is not None else "waypoints",
            value=knots if knots is not None else m,
        )
    if not (isinstance(samples, int | np.integer) and samples >= 3):
        raise InputError("samples must be an integer >= 3", field="samples", value=samples)
    if max_iter is None:
        max_iter = 30 if a == 1.0 and duration is None else _MAX_ITER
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
        return _finish(_double_s_cand(q, lim), q, lim, a, _checks(robot, constraint))

    checks = _checks(robot, constraint)
    best = _solve(
        q, lim, a, P, int(samples), D, w_user, int(max_iter), float(tol), t_seg, robot, checks
    )
    return _finish(best, q, lim, a, checks)


def _double_s_cand(q: FloatArray, lim: FloatArray) -> _Cand:
    """Two waypoints: the exact synchronized time-optimal double-S."""
    traj, lam = _make_feasible(rest_to_rest(q[0], q[1], lim[0], lim[1], lim[2]), lim, True)
    T = float(traj.duration)
    z = np.zeros((2, q.shape[1]))
    fb = Fallback.NONE if lam == 1.0 else Fallback.SCALED
    return _Cand("double-s", traj, np.array([0.0, T]), z, z.copy(), np.array([T]), "double-s",
                 1, 0, 0, True, "exact", fb)  # fmt: skip


@dataclass(frozen=True)
class _Cand:
    """One feasible trajectory through the waypoints and how it was found."""

    name: str
    traj: PiecewisePolynomial
    wt: FloatArray  # (m,) waypoint times
    vel: FloatArray  # (m, n)
    acc: FloatArray  # (m, n)
    init: FloatArray  # (m-1,) intervals of the start
    method: str
    P: int
    nit: int
    nev: int
    conv: bool
    msg: str
    fallback: Fallback

    def stretched(self, lam: float) -> _Cand:
        if lam == 1.0:
            return self
        return replace(
            self,
            traj=time_scaled(self.traj, lam),
            wt=self.wt * lam,
            vel=self.vel / lam,
            acc=self.acc / lam**2,
        )


def _best_stretch(c: _Cand, a: float, D: float | None, T_min: float = 0.0) -> _Cand:
    """The candidate slowed uniformly (λ ≥ 1 keeps every limit) to its best objective, and
    to at least ``T_min`` s.

    With a fixed duration D: stretched to D. Otherwise ``α·N·λT + (1-α)·J/λ⁵`` is least at
    ``λ = (5(1-α)J / (α N T))^(1/6)``, and on ``λ ≥ T_min / T`` (the objective is convex
    in λ) at the larger of the two."""
    T = float(c.traj.duration)
    if D is not None:
        return c.stretched(D / T) if T < D else c
    lam = 1.0
    if 0.0 < a < 1.0:
        J = float(np.sum(c.traj.jerk_integral()))
        n = c.traj.n_joints
        lam = (5.0 * (1.0 - a) * J / (a * n * T)) ** (1.0 / 6.0)
    lam = max(lam, T_min / T)
    return c.stretched(lam) if lam > 1.0 else c


def _solve(
    q: FloatArray,
    lim: FloatArray,
    a: float,
    P: int,
    samples: int,
    D: float | None,
    w_user: FloatArray | None,
    max_iter: int,
    tol: float,
    t_seg: FloatArray,
    robot: Robot | None,
    checks: list[Callable[[PiecewisePolynomial], bool]],
) -> _Cand:
    """The best, by the objective, of the solve and every feasible start it knows.

    α = 1 (no fixed duration): the Ruckig chain with its waypoint states improved
    (:mod:`cloudtraj.trajectory._retime_chain`; with a robot, its segments slowed one by
    one until the torque limits hold), else the Hermite solve. α < 1 or a fixed duration:
    the Hermite solve started from the heuristic starts and from the α = 1 answer;
    compared with the α = 1 answer, the one-piece Hermite solve (``knots > 1``) and
    double-S rest to rest on every interval, each first slowed until the torque limits
    and the constraint hold, then to its best objective."""
    m = q.shape[0]
    if a == 1.0 and D is None:
        if m == 2:
            return _double_s_cand(q, lim)
        chain = _chain_cand(q, lim, t_seg, robot)
        if chain is not None:
            return chain
        return _hermite_cand(q, lim, 1.0, P, samples, None, w_user, max_iter, tol, t_seg, None)
    fast = _solve(q, lim, 1.0, P, samples, None, None, 30, tol, t_seg, robot, checks)
    if P > 1:  # one quintic per interval first (few variables), then P from it too
        one = _hermite_cand(q, lim, a, 1, samples, D, w_user, max_iter, tol, t_seg, fast)
        one = replace(one, name="1-piece")
        main = _hermite_cand(q, lim, a, P, samples, D, w_user, max_iter, tol, t_seg, fast, (one,))
        cands = [main, one]
    else:
        cands = [_hermite_cand(q, lim, a, P, samples, D, w_user, max_iter, tol, t_seg, fast)]
    cands.append(replace(fast, name="alpha=1"))
    cands.append(_stops_cand(q, lim))
    if checks:
        cands = [_slowed(c, checks) for c in cands]
    # No α < 1 answer is faster than the α = 1 answer (what retime(α=1) returns, ``fast``
    # slowed as _finish would): a faster candidate is stretched to its duration.
    T_min = (
        0.0 if D is not None else float(next(c for c in cands if c.name == "alpha=1").traj.duration)
    )
    scored = [_best_stretch(c, a, D, T_min) for c in cands]
    objs = [_objective(c.traj, a, D) for c in scored]
    best = scored[int(np.argmin(objs))]
    if best is not scored[0]:  # report the solve's own verdict with the winner
        s0 = cands[0]
        best = replace(best, nit=s0.nit, nev=s0.nev, conv=s0.conv, msg=s0.msg, init=s0.init)
    return best


def _checks(
    robot: Robot | None, constraint: Callable[[PiecewisePolynomial], ArrayLike] | None
) -> list[Callable[[PiecewisePolynomial], bool]]:
    """The sampled checks a returned trajectory must pass: the robot's torque limits (the
    1 ms samples' envelope, :func:`~cloudtraj.trajectory.envelope.sample_envelope`, a
    bound between the samples too) and the user constraint (g ≤ 1e-9)."""
    checks: list[Callable[[PiecewisePolynomial], bool]] = []
    if robot is not None and np.any(np.isfinite(robot.limits.torque)):
        rb = robot

        def torque_ok(tr: PiecewisePolynomial) -> bool:
            return bool(np.max(_torque_ratio(tr, rb)) <= 1.0)

        checks.append(torque_ok)
    if constraint is not None:
        user = constraint

        def user_ok(tr: PiecewisePolynomial) -> bool:
            g = np.asarray(user(tr), dtype=np.float64)
            return bool(np.all(g <= 1e-9))

        checks.append(user_ok)
    return checks


def _torque_ratio(tr: PiecewisePolynomial, robot: Robot) -> FloatArray:
    """Per 1 ms sample (K,): the largest torque envelope / limit over the joints."""
    from cloudtraj.trajectory.envelope import sample_envelope

    t = sample_times(tr, 1e-3)
    s = tr.sample(t)
    tau = robot.inverse_dynamics(s.q, s.qd, s.qdd)
    env = sample_envelope(tau)
    return np.asarray(np.max(env / robot.limits.torque, axis=1), dtype=np.float64)


def _slow_factor(
    traj: PiecewisePolynomial, checks: list[Callable[[PiecewisePolynomial], bool]]
) -> float:
    """Least uniform slow-down λ ≥ 1 (bisection to 1e-10) after which every check holds."""
    if all(ok(traj) for ok in checks):
        return 1.0
    lo, hi = 1.0, None
    for i in range(1, 16):
        cand = 1.25**i
        if all(ok(time_scaled(traj, cand)) for ok in checks):
            hi = cand
            break
        lo = cand
    if hi is None:
        raise NoPlanError(
            "retime: the torque limits or the constraint are violated even 28x slower"
        )
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if all(ok(time_scaled(traj, mid)) for ok in checks):
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-10 * hi:
            break
    return hi


def _slowed(c: _Cand, checks: list[Callable[[PiecewisePolynomial], bool]]) -> _Cand:
    lam = _slow_factor(c.traj, checks)
    return c if lam == 1.0 else replace(c.stretched(lam), fallback=Fallback.SLOWED)


def _stops_cand(q: FloatArray, lim: FloatArray) -> _Cand:
    """Double-S rest to rest on every interval (stop at every waypoint)."""
    m, n = q.shape
    br: list[FloatArray] = []
    cs: list[FloatArray] = []
    t0 = 0.0
    wt = [0.0]
    for i in range(m - 1):
        seg = rest_to_rest(q[i], q[i + 1], lim[0], lim[1], lim[2])
        b = seg.breaks + t0
        br.append(b[:-1] if i < m - 2 else b)
        cs.append(seg.coeffs)
        t0 = float(b[-1])
        wt.append(t0)
    traj = PiecewisePolynomial._from_arrays(np.concatenate(br), np.concatenate(cs))
    # Exact to an ulp (also where the shifted breaks move a peak): checked whole.
    traj, lam = _make_feasible(traj, lim, True)
    wt = [t * lam for t in wt]
    z = np.zeros((m, n))
    w = np.diff(np.asarray(wt))
    return _Cand("double-s per segment", traj, np.asarray(wt), z, z.copy(), w, "double-s", 1,
                 0, 0, True, "exact", Fallback.NONE)  # fmt: skip


def _whole_motion_start(q: FloatArray, lim: FloatArray) -> FloatArray:
    """Waypoint states (m, n, 2) of the straight motion from the first waypoint to the
    last, ``q0 + s(t) d`` with ``d = q[-1] - q[0]`` and s the time-optimal rest-to-rest
    double-S on [0, 1] under the tightest of the joints' limits over |d_j|, read at the
    s of each waypoint's progress along d (exact for waypoints on that line; a guess that
    moves the joints together otherwise)."""
    m, n = q.shape
    X = np.zeros((m, n, 2))
    d = q[-1] - q[0]
    dd = float(d @ d)
    moving = np.abs(d) > 0.0
    if dd == 0.0:
        return X
    ls = [
        np.array([float(np.min(lim[k][moving] / np.abs(d[moving])))]) * (1.0 - 1e-9)
        for k in range(3)
    ]
    prof = rest_to_rest(np.zeros(1), np.ones(1), ls[0], ls[1], ls[2])
    t = np.linspace(0.0, float(prof.duration), 2001)
    sv = np.maximum.accumulate(prof(t)[:, 0])
    want = np.clip((q[1:-1] - q[0]) @ d / dd, 0.0, 1.0)
    ti = np.interp(want, sv, t)
    X[1:-1, :, 0] = prof(ti, 1)[:, :1] * d
    X[1:-1, :, 1] = prof(ti, 2)[:, :1] * d
    return X


def _quintic_start(q: FloatArray, lim: FloatArray, t_seg: FloatArray) -> FloatArray:
    """Waypoint states (m, n, 2) of the C⁴ quintic B-spline through the waypoints on the
    intervals ``t_seg``, slowed uniformly until its exact peaks meet the limits."""
    from cloudtraj.trajectory.bspline import QuinticBSpline

    spl = QuinticBSpline.from_intervals(q, t_seg)
    _, s = _peak_ratio(spl, lim)
    lam = max(s, 1e-12) * (1.0 + 1e-9)
    t = np.concatenate([[0.0], np.cumsum(t_seg)])
    t[-1] = float(spl.duration)
    smp = spl.sample(t)
    X = np.stack([smp.qd / lam, smp.qdd / lam**2], axis=-1)
    X[0] = 0.0
    X[-1] = 0.0
    return np.asarray(X, dtype=np.float64)


def _more_starts(
    q: FloatArray, lim: FloatArray, ch: Any, mean: FloatArray, extra: list[FloatArray]
) -> list[FloatArray]:
    """The α = 1 search's further starts (m, n, 2) each, made safe for the chain (a joint's
    state a waypoint cannot both reach and leave is set to rest):

    * ``extra`` (the caller's: the quintic B-spline's states, :func:`_quintic_start`);
    * *turning*: mean-speed velocities, and at a waypoint where a joint turns back its
      full acceleration towards the way back (the fastest reversal passes the waypoint
      braking, not at rest);
    * :data:`_N_DIRECTIONS` velocity-direction starts from a fixed seed (deterministic):
      each interior joint state forwards, backwards or at rest at a random fraction of its
      limit, a turning joint braking at a random fraction of its acceleration limit."""
    m, n = q.shape
    d = np.diff(q, axis=0)
    left = d[:-1]
    turn = np.sign(left) * np.sign(d[1:]) < 0.0  # (m-2, n)
    back = -np.sign(left) * lim[1]
    out = [np.asarray(X, dtype=np.float64).copy() for X in extra]
    X = mean.copy()
    X[1:-1, :, 1] = np.where(turn, back, 0.0)
    out.append(X)
    rng = np.random.default_rng(20260101)
    for _ in range(_N_DIRECTIONS):
        X = mean.copy()
        sgn = rng.choice(np.array([-1.0, 0.0, 1.0]), size=(m - 2, n))
        X[1:-1, :, 0] = sgn * rng.uniform(0.05, 0.6, (m - 2, n)) * lim[0]
        X[1:-1, :, 1] = np.where(turn, back * rng.uniform(0.0, 1.0, (m - 2, n)), 0.0)
        out.append(X)
    for X in out:
        X[0] = 0.0
        X[-1] = 0.0
        for i in range(1, m - 1):
            for j in range(n):
                if not ch.safe_joint(i, j, X[i, j, 0], X[i, j, 1]):
                    X[i, j, 1] = 0.0
                    if not ch.safe_joint(i, j, X[i, j, 0], 0.0):
                        X[i, j, 0] = 0.0
    return out


#: Random velocity-direction starts of the α = 1 search (:func:`_more_starts`).
_N_DIRECTIONS = 2

#: The step floor (fraction of the limits) of the α = 1 search's first pass over its
#: starts; the shortest is then searched on to :data:`~._retime_chain.TOL`. On 24 random
#: 6-joint paths and Yu's Task 4, 1e-1 against 3e-2: totals within 0.05 %, Yu 7.690 s
#: against 7.693 s, for 74 % of the Ruckig calls (5 waypoints: 1,557 against 2,092).
_COARSE = 1e-1


def _chain_cand(
    q: FloatArray,
    lim: FloatArray,
    t_seg: FloatArray,
    robot: Robot | None = None,
    extra_starts: list[FloatArray] | None = None,
) -> _Cand | None:
    """Ruckig chained through improved waypoint states (None without ruckig).

    The pattern search runs coarsely (steps down to :data:`_COARSE` of the limits) from
    the best of rest (double-S at every waypoint), mean speeds and the whole-motion start,
    and from every start of :func:`_more_starts` (``extra_starts``, the quintic B-spline's
    states, a turning start, random velocity directions); the shortest is searched on to
    :data:`~cloudtraj.trajectory._retime_chain.TOL`.

    With a robot whose torque limits are finite, the torque is a constraint of the solve:
    every segment whose 1 ms torque envelope exceeds a limit gets its own kinematic
    limits lowered as a slow-down by λ_i (V/λ, A/λ², J/λ³; the dynamic torque falls as
    1/λ²) and the waypoint states are improved again under the new limits, up to 12
    rounds; the other segments keep their speed."""
    try:
        from cloudtraj.trajectory._retime_chain import TOL, Chain

        ch = Chain(q, lim)
    except ImportError:
        return None
    extra_starts = [] if extra_starts is None else extra_starts
    m, n = q.shape
    starts = [np.zeros((m, n, 2)), _mean_speed_start(q, lim, t_seg)[:, :, 1:]]
    if m > 2:
        starts.append(_whole_motion_start(q, lim))
    totals = [float(np.sum(ch.times(X))) for X in starts]
    X0 = starts[int(np.argmin(totals))]
    if not np.isfinite(min(totals)):
        return None
    budget = 400 * n * max(m - 2, 1)
    if m > 2:  # every start searched coarsely, the shortest one then to TOL
        X, T, conv, sweeps = ch.improve_states(X0, max_calls=budget, tol=_COARSE)
        more = [*extra_starts, _quintic_start(q, lim, t_seg)]
        for Xs in _more_starts(q, lim, ch, starts[1], more):
            Xk, Tk, _, sk = ch.improve_states(Xs, max_calls=budget, tol=_COARSE)
            sweeps += sk
            if float(np.sum(Tk)) < float(np.sum(T)) * (1.0 - 1e-12):
                X, T, X0 = Xk, Tk, Xs
    else:
        X = X0
    X, T, conv, sw = ch.improve_states(X, max_calls=budget)
    sweeps += sw
    raw, wt = ch.to_pp(X)
    torque = robot is not None and bool(np.any(np.isfinite(robot.limits.torque)))
    rounds = 0
    while torque and rounds < 12:
        assert robot is not None
        ratio = _torque_ratio(raw, robot)
        tk = sample_times(raw, 1e-3)
        seg = np.clip(np.searchsorted(wt, tk, side="right") - 1, 0, m - 2)
        per = np.zeros(m - 1)
        np.maximum.at(per, seg, ratio)
        if np.max(per) <= 1.0:
            break
        rounds += 1
        old = ch.slow.copy()
        lam = old * np.where(per > 1.0, np.sqrt(per) * (1.0 + 2e-3), 1.0)
        ch.set_slow(lam)
        ends = np.concatenate([[lam[0]], np.maximum(lam[:-1], lam[1:]), [lam[-1]]])
        ends_old = np.concatenate([[old[0]], np.maximum(old[:-1], old[1:]), [old[-1]]])
        r = (ends / ends_old)[:, None] * (1.0 + 1e-9)  # strictly inside the new limits
        X = X.copy()
        X[:, :, 0] /= r
        X[:, :, 1] /= r**2
        X, T, conv, sw = ch.improve_states(X, max_calls=budget)
        sweeps += sw
        raw, wt = ch.to_pp(X)
    traj, lam_f = _make_feasible(raw, lim, only_up=True)
    msg = (
        f"pattern search converged (steps below {TOL:g} of the limits)"
        if conv
        else "pattern search stopped at its evaluation budget"
    )
    if rounds:
        msg += f"; {rounds} torque rounds, segments slowed by {np.round(ch.slow, 4).tolist()}"
    return _Cand("ruckig chain", traj, wt * lam_f, X[:, :, 0] / lam_f, X[:, :, 1] / lam_f**2,
                 ch.times(X0), "ruckig-chain", 1, sweeps, ch.calls, conv, msg,
                 Fallback.NONE if lam_f == 1.0 else Fallback.SCALED)  # fmt: skip


def _hermite_cand(
    q: FloatArray,
    lim: FloatArray,
    a: float,
    P: int,
    samples: int,
    D: float | None,
    w_user: FloatArray | None,
    max_iter: int,
    tol: float,
    t_seg: FloatArray,
    fast: _Cand | None,
    more: tuple[_Cand, ...] = (),
) -> _Cand:
    """SLSQP on the piecewise quintic Hermite problem from the best of its starts: the
    heuristics (mean speeds, the B-spline; not when ``more`` is given), ``fast`` and
    ``more`` (the waypoint states and intervals of other answers)."""
    m, n = q.shape
    prob = _Hermite(q, lim, P, samples, a)
    starts: list[tuple[str, FloatArray, FloatArray | None]] = []
    if not more:  # the heuristics (else the solve the ``more`` came from had them)
        T0 = w_user if w_user is not None else t_seg
        starts.append(("mean-speed", T0, _mean_speed_start(q, lim, T0)))
        starts.append(("bspline", T0, None))
    for c in (fast, *more) if fast is not None else more:
        starts.append((c.name, np.diff(c.wt), np.stack([q, c.vel, c.acc], -1)))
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
    return _Cand("solve", traj, wt, st[:, :, 1], st[:, :, 2], np.exp(z0[:k]), "hermite", P,
                 int(getattr(res, "nit", 0)), prob.n_eval, bool(res.success), str(res.message),
                 fallback)  # fmt: skip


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
    c: _Cand,
    q: FloatArray,
    lim: FloatArray,
    a: float,
    checks: list[Callable[[PiecewisePolynomial], bool]],
) -> RetimedTrajectory:
    """Slow down (uniformly) for any check still failing; wrap with the info."""
    traj, fallback = c.traj, c.fallback
    lam = _slow_factor(traj, checks) if checks else 1.0
    if lam != 1.0:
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
        intervals=np.diff(c.wt) * lam,
        waypoint_times=c.wt * lam,
        velocities=c.vel / lam,
        accelerations=c.acc / lam**2,
        initial_intervals=c.init,
        method=c.method,
        knots=c.P,
        iterations=c.nit,
        evaluations=c.nev,
        converged=c.conv,
        message=c.msg,
        fallback=fallback,
        status="exact" if c.msg == "exact" else ("converged" if c.conv else "not converged"),
        reason="" if c.conv else c.msg,
        chosen=c.name,
    )
    return out
