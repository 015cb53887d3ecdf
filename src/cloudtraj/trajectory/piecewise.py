"""Batched piecewise polynomials: the common representation of every trajectory profile.

A :class:`PiecewisePolynomial` holds a *batch* of joint trajectories that share the
number of segments, joints and the polynomial degree. A population of 1000 candidate
trajectories of 6 joints is one object with ``batch_shape == (1000,)``; a single
trajectory has ``batch_shape == ()``. Every operation (sampling, derivatives, exact jerk
integral, exact peaks) is vectorised over the batch, the segments and the joints.

Time is in seconds (s); joint positions are in rad (or m for prismatic joints), so
velocities are rad/s, accelerations rad/s², jerks rad/s³.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._validate import as_float_array
from cloudtraj.errors import InputError

__all__ = ["PiecewisePolynomial", "Samples", "Peaks", "GridSamples"]

FloatArray = NDArray[np.float64]

# Relative size below which a leading polynomial coefficient is treated as zero
# (on the segment normalised to [0, 1]); the root is then found on the lower degree.
_LEAD_EPS = 1e-10


class Samples(NamedTuple):
    """Sampled trajectory. Each field is ``(..., K, n_joints)`` float.

    Attributes
    ----------
    q : (..., K, n) float, rad
    qd : (..., K, n) float, rad/s
    qdd : (..., K, n) float, rad/s²
    qddd : (..., K, n) float, rad/s³
    """

    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    qddd: FloatArray


class Peaks(NamedTuple):
    """Exact peak magnitudes. Each field is ``(..., n_joints)`` float, or
    ``(..., S, n_joints)`` per segment.

    Attributes
    ----------
    qd : float, rad/s
        max |q̇|.
    qdd : float, rad/s²
        max |q̈|.
    qddd : float, rad/s³
        max |q⃛|.
    """

    qd: FloatArray
    qdd: FloatArray
    qddd: FloatArray


class GridSamples(NamedTuple):
    """A batch sampled on per-member grids (:meth:`PiecewisePolynomial.sample_grids`),
    the members' samples stored one after the other (members in C order of the batch).

    Attributes
    ----------
    counts : (B,) int — K_b, the samples of member b
    offsets : (B + 1,) int — member b's samples are rows ``offsets[b]:offsets[b + 1]``
    q : (sum K, n) float, rad
    qd : (sum K, n) float, rad/s
    qdd : (sum K, n) float, rad/s²
    """

    counts: NDArray[np.int64]
    offsets: NDArray[np.int64]
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray


def _falling(k: np.ndarray, nu: int) -> np.ndarray:
    """k (k-1) ... (k-nu+1) as float (the factor of d^nu/dτ^nu τ^k)."""
    out = np.ones_like(k, dtype=np.float64)
    for i in range(nu):
        out = out * (k - i)
    return out


def _deriv_coeffs(coeffs: FloatArray, nu: int) -> FloatArray:
    """Ascending power-basis coefficients of the nu-th derivative (last axis)."""
    d = coeffs.shape[-1] - 1
    if nu <= 0:
        return coeffs
    if nu > d:
        return np.zeros(coeffs.shape[:-1] + (1,))
    k = np.arange(nu, d + 1)
    return coeffs[..., nu:] * _falling(k, nu)


def _horner(c: FloatArray, x: FloatArray) -> FloatArray:
    """Evaluate ascending coefficients ``c`` (..., d+1) at ``x`` (broadcast to c[..., 0])."""
    out = np.broadcast_to(c[..., -1], np.broadcast_shapes(c.shape[:-1], x.shape)).copy()
    for k in range(c.shape[-1] - 2, -1, -1):
        out *= x
        out += c[..., k]
    return out


def _quadratic_candidates(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Candidate real roots (N, 2) of a s² + b s + c (a may be 0: linear / constant)."""
    n = a.shape[0]
    out = np.zeros((n, 2))
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), np.abs(c))
    quad = np.abs(a) > _LEAD_EPS * scale
    lin = ~quad & (np.abs(b) > _LEAD_EPS * scale)
    if np.any(lin):
        out[lin, 0] = -c[lin] / b[lin]
    if np.any(quad):
        aq, bq, cq = a[quad], b[quad], c[quad]
        disc = bq * bq - 4.0 * aq * cq
        sq = np.sqrt(np.maximum(disc, 0.0))
        # Stable form; when disc < 0 this gives twice the vertex -b/2a (harmless candidate).
        qv = -0.5 * (bq + np.where(bq >= 0.0, sq, -sq))
        r1 = qv / aq
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = np.where(qv != 0.0, cq / qv, r1)
        r2 = np.where(disc < 0.0, r1, r2)
        out[quad, 0] = r1
        out[quad, 1] = r2
    return out


def _cubic_candidates(g: FloatArray) -> FloatArray:
    """Candidate real roots (N, 3) of ascending cubics ``g`` (N, 4), normalised."""
    d0, c1, b2, a3 = g[:, 0], g[:, 1], g[:, 2], g[:, 3]
    n = g.shape[0]
    out = np.zeros((n, 3))
    scale = np.max(np.abs(g), axis=1)
    cub = np.abs(a3) > 1e-8 * scale
    low = ~cub
    if np.any(low):
        out[low, :2] = _quadratic_candidates(b2[low], c1[low], d0[low])
    if np.any(cub):
        a = a3[cub]
        bb, cc, dd = b2[cub] / a, c1[cub] / a, d0[cub] / a
        shift = bb / 3.0
        p = cc - bb * shift
        q = 2.0 * shift**3 - shift * cc + dd
        delta = (0.5 * q) ** 2 + (p / 3.0) ** 3
        one = delta > 0.0
        roots = np.empty((bb.shape[0], 3))
        # One real root (and a complex pair whose real part is a harmless candidate).
        if np.any(one):
            qo, po = q[one], p[one]
            sd = np.sqrt(delta[one])
            u = np.cbrt(-0.5 * qo - np.where(qo >= 0.0, sd, -sd))
            with np.errstate(divide="ignore", invalid="ignore"):
                y = np.where(u != 0.0, u - po / (3.0 * u), 0.0)
            roots[one, 0] = y
            roots[one, 1] = -0.5 * y
            roots[one, 2] = -0.5 * y
        three = ~one
        if np.any(three):
            pt, qt = p[three], q[three]
            m = np.sqrt(np.maximum(-pt / 3.0, 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                arg = np.where(m > 0.0, -0.5 * qt / np.maximum(m, 1e-300) ** 3, 0.0)
            phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
            for k in range(3):
                roots[three, k] = 2.0 * m * np.cos(phi - 2.0 * np.pi * k / 3.0)
        out[cub] = roots - shift[:, None]
    return out


def _root_candidates(g: FloatArray) -> FloatArray:
    """Candidate real roots of ascending polynomials ``g`` (N, r+1) on s ∈ [0, 1].

    Returns (N, r) values; every real root in [0, 1] is among them (to rounding),
    extra entries are harmless candidates (real parts of complex roots, zeros).
    Coefficients are expected normalised (max |g| = 1 per row, or all zero).
    """
    n, r1 = g.shape
    r = r1 - 1
    if r <= 0:
        return np.zeros((n, 0))
    if r == 1:
        out = np.zeros((n, 1))
        ok = np.abs(g[:, 1]) > _LEAD_EPS * np.max(np.abs(g), axis=1)
        out[ok, 0] = -g[ok, 0] / g[ok, 1]
        return out
    if r == 2:
        return _quadratic_candidates(g[:, 2], g[:, 1], g[:, 0])
    if r == 3:
        return _cubic_candidates(g)
    out = np.zeros((n, r))
    ok = np.abs(g[:, r]) > _LEAD_EPS * np.max(np.abs(g), axis=1)
    if np.any(ok):
        gk = g[ok]
        comp = np.zeros((gk.shape[0], r, r))
        comp[:, 0, :] = -gk[:, r - 1 :: -1] / gk[:, r : r + 1]
        idx = np.arange(r - 1)
        comp[:, idx + 1, idx] = 1.0
        out[ok] = np.linalg.eigvals(comp).real
    if np.any(~ok):
        out[~ok, : r - 1] = _root_candidates(g[~ok, :r])
    return out


def _polish(g: FloatArray, s: FloatArray, iters: int = 2) -> FloatArray:
    """A few guarded Newton steps on g (N, r+1) from s (N, C), kept in [0, 1]."""
    if g.shape[1] < 2 or s.shape[1] == 0:
        return s
    dg = _deriv_coeffs(g, 1)
    s = np.clip(s, 0.0, 1.0)
    val = np.abs(_horner(g[:, None, :], s))
    for _ in range(iters):
        d = _horner(dg[:, None, :], s)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(d != 0.0, _horner(g[:, None, :], s) / d, 0.0)
        s_new = np.clip(s - step, 0.0, 1.0)
        val_new = np.abs(_horner(g[:, None, :], s_new))
        better = val_new < val
        s = np.where(better, s_new, s)
        val = np.where(better, val_new, val)
    return s


class PiecewisePolynomial:
    """A batch of piecewise polynomial joint trajectories in the local power basis.

    On segment ``s`` (``breaks[..., s] <= t <= breaks[..., s+1]``) joint ``j`` follows
    ``q_j(t) = Σ_k coeffs[..., s, j, k] τ^k`` with local time ``τ = t - breaks[..., s]``.

    Parameters
    ----------
    breaks : (..., S+1) float, s
        Absolute segment boundaries, strictly increasing, ``breaks[..., 0] == 0``.
    coeffs : (..., S, n_joints, deg+1) float
        Ascending power-basis coefficients in local time; ``coeffs[..., k]`` has unit
        rad/s^k. The batch shapes of ``breaks`` and ``coeffs`` are broadcast together.

    Notes
    -----
    Evaluation times are clipped to ``[0, duration]``: before the start the trajectory
    holds its start state, after the end its end state (its derivatives are then those
    of the end point of the last segment, not zero, unless the profile is at rest).
    """

    #: Names of array attributes whose leading axes are the batch axes (for indexing).
    _batch_attrs: tuple[str, ...] = ("breaks", "coeffs")

    breaks: FloatArray
    coeffs: FloatArray

    def __init__(self, breaks: ArrayLike, coeffs: ArrayLike) -> None:
        b = as_float_array(breaks, "breaks", min_ndim=1)
        c = as_float_array(coeffs, "coeffs", min_ndim=3)
        if b.shape[-1] < 2:
            raise InputError("breaks must have at least 2 entries (one segment)", field="breaks")
        if c.shape[-3] != b.shape[-1] - 1:
            raise InputError(
                f"coeffs must have shape (..., S, n_joints, deg+1) with S = len(breaks)-1 = "
                f"{b.shape[-1] - 1}, got {c.shape}",
                field="coeffs",
            )
        try:
            batch = np.broadcast_shapes(b.shape[:-1], c.shape[:-3])
        except ValueError as exc:
            raise InputError(
                f"batch shapes of breaks {b.shape[:-1]} and coeffs {c.shape[:-3]} do not broadcast"
            ) from exc
        if np.any(b[..., 0] != 0.0):
            raise InputError("breaks[..., 0] must be 0", field="breaks")
        if np.any(np.diff(b, axis=-1) <= 0.0):
            raise InputError("breaks must be strictly increasing", field="breaks")
        self._set(
            np.ascontiguousarray(np.broadcast_to(b, batch + b.shape[-1:])),
            np.ascontiguousarray(np.broadcast_to(c, batch + c.shape[-3:])),
        )

    def _set(self, breaks: FloatArray, coeffs: FloatArray) -> None:
        """Store already validated arrays (no copy, no checks)."""
        self.breaks = breaks
        self.coeffs = coeffs

    @classmethod
    def _from_arrays(cls, breaks: FloatArray, coeffs: FloatArray) -> PiecewisePolynomial:
        """Build a plain PiecewisePolynomial from trusted arrays without validation."""
        obj = PiecewisePolynomial.__new__(PiecewisePolynomial)
        obj._set(breaks, coeffs)
        return obj

    # ------------------------------------------------------------------ shape info
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading batch shape ``...`` (``()`` for a single trajectory)."""
        return self.breaks.shape[:-1]

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return int(self.coeffs.shape[-2])

    @property
    def degree(self) -> int:
        """Polynomial degree of every segment."""
        return int(self.coeffs.shape[-1] - 1)

    @property
    def n_segments(self) -> int:
        """Number of segments S."""
        return int(self.coeffs.shape[-3])

    @property
    def duration(self) -> FloatArray:
        """Total duration, (...,) float, s."""
        return self.breaks[..., -1]

    @property
    def segment_times(self) -> FloatArray:
        """Segment durations, (..., S) float, s."""
        return np.diff(self.breaks, axis=-1)

    def __len__(self) -> int:
        if not self.batch_shape:
            raise TypeError("len() of a trajectory with empty batch shape")
        return self.batch_shape[0]

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_shape={self.batch_shape}, n_joints={self.n_joints}, "
            f"degree={self.degree}, n_segments={self.n_segments})"
        )

    def __getitem__(self, key: Any) -> Self:
        """Index the batch axes (any numpy index); returns the same class."""
        batch = self.batch_shape
        if not batch:
            raise IndexError("cannot index a trajectory with empty batch shape")
        flat = np.arange(math.prod(batch)).reshape(batch)[key]
        new = type(self).__new__(type(self))
        nb = len(batch)
        for name in self._batch_attrs:
            arr = getattr(self, name)
            setattr(new, name, arr.reshape((-1,) + arr.shape[nb:])[flat])
        return new

    # ------------------------------------------------------------------ evaluation
    def _prepare_t(self, t: ArrayLike) -> tuple[FloatArray, bool]:
        """Broadcast t to (..., K), clipped to [0, duration]; flag for scalar t."""
        tt = as_float_array(t, "t")
        batch = self.batch_shape
        scalar = tt.ndim == 0
        if scalar:
            tt = tt[None]
        if tt.ndim == 1:
            tt = np.broadcast_to(tt, batch + tt.shape)
        elif tt.ndim == len(batch) + 1:
            try:
                tt = np.broadcast_to(tt, batch + tt.shape[-1:])
            except ValueError as exc:
                raise InputError(
                    f"t must have shape (K,) or batch_shape + (K,) = {batch} + (K,), "
                    f"got {tt.shape}",
                    field="t",
                ) from exc
        else:
            raise InputError(
                f"t must have shape (K,) or batch_shape + (K,) = {batch} + (K,), got {tt.shape}",
                field="t",
            )
        tt = np.clip(tt, 0.0, self.duration[..., None])
        return tt, scalar

    def _eval(self, t: ArrayLike, nus: tuple[int, ...]) -> tuple[list[FloatArray], bool]:
        """Derivatives ``nus`` at t, each (..., K, n); flag for scalar t."""
        tt, scalar = self._prepare_t(t)
        batch = self.batch_shape
        S, n, d1 = self.coeffs.shape[-3:]
        inner = self.breaks[..., 1:-1]
        if inner.shape[-1] == 0:
            idx = np.zeros(tt.shape, dtype=np.intp)
        else:
            idx = np.sum(tt[..., :, None] >= inner[..., None, :], axis=-1)
        tau = tt - np.take_along_axis(self.breaks, idx, axis=-1)  # (..., K)
        nb = math.prod(batch)
        flat = idx.reshape(nb, -1) + (S * np.arange(nb))[:, None]
        cg = np.take(self.coeffs.reshape(nb * S, n, d1), flat, axis=0)  # (nb, K, n, d+1)
        # Derivative basis matrix: phi[..., p, i] = d^nu_i/dτ^nu_i τ^p.
        powers = tau.reshape(nb, -1)[..., None] ** np.arange(d1)  # (nb, K, d+1)
        # It is linear in the powers: phi = powers @ M, M[q, p, i] = p!/(p-nu_i)! [q = p-nu_i].
        M = np.zeros((d1, d1, len(nus)))
        for i, nu in enumerate(nus):
            for p in range(nu, d1):
                M[p - nu, p, i] = _falling(np.array(float(p)), nu)
        phi = (powers @ M.reshape(d1, -1)).reshape(powers.shape + (len(nus),))
        out = cg @ phi  # (nb, K, n, len(nus))
        K = tt.shape[-1]
        return [out[..., i].reshape(batch + (K, n)) for i in range(len(nus))], scalar

    def sample(self, t: ArrayLike) -> Samples:
        """Positions and derivatives up to jerk at times ``t``.

        Parameters
        ----------
        t : (K,) or (..., K) float, s
            Sample times, shared by all batch members (1-D) or per member
            (``batch_shape + (K,)``). Clipped to ``[0, duration]``.

        Returns
        -------
        Samples
            ``q, qd, qdd, qddd``, each (..., K, n_joints) float in rad, rad/s, rad/s², rad/s³.
        """
        vals, scalar = self._eval(t, (0, 1, 2, 3))
        if scalar:
            vals = [v[..., 0, :] for v in vals]
        return Samples(*vals)

    def __call__(self, t: ArrayLike, nu: int = 0) -> FloatArray:
        """Evaluate the ``nu``-th time derivative at ``t``.

        Parameters
        ----------
        t : scalar, (K,) or (..., K) float, s
            Times (see :meth:`sample`).
        nu : int
            Derivative order (0 = position), ≥ 0.

        Returns
        -------
        (..., K, n_joints) float, or (..., n_joints) for scalar ``t``; unit rad/s^nu.
        """
        if not isinstance(nu, int | np.integer) or nu < 0:
            raise InputError("nu must be a non-negative integer", field="nu", value=nu)
        vals, scalar = self._eval(t, (int(nu),))
        return vals[0][..., 0, :] if scalar else vals[0]

    def derivative(self, nu: int = 1) -> PiecewisePolynomial:
        """The ``nu``-th time derivative as a new (plain) PiecewisePolynomial."""
        if not isinstance(nu, int | np.integer) or nu < 0:
            raise InputError("nu must be a non-negative integer", field="nu", value=nu)
        return PiecewisePolynomial._from_arrays(self.breaks, _deriv_coeffs(self.coeffs, int(nu)))

    def t_grid(self, dt: float) -> FloatArray:
        """Per-member uniform sample times with spacing ≤ ``dt``.

        Parameters
        ----------
        dt : float, s
            Maximum spacing, > 0.

        Returns
        -------
        (..., K) float, s
            ``linspace(0, duration, K)`` per member, K = ceil(max(duration)/dt) + 1.
        """
        dtv = float(as_float_array(dt, "dt", shape=()))
        if dtv <= 0.0:
            raise InputError("dt must be positive", field="dt", value=dt)
        k = int(math.ceil(float(np.max(self.duration)) / dtv)) + 1
        return self.duration[..., None] * np.linspace(0.0, 1.0, max(k, 2))

    # ------------------------------------------------------------------ exact integrals
    def jerk_integral(self) -> FloatArray:
        """Exact ∫₀^T q⃛_j(t)² dt per joint, (..., n_joints) float, rad²/s⁵.

        The squared jerk polynomial of every segment is integrated in closed form:
        with jerk coefficients p_i, ∫₀^h (Σ p_i τ^i)² dτ = Σ_ij p_i p_j h^(i+j+1)/(i+j+1).
        """
        p = _deriv_coeffs(self.coeffs, 3)  # (..., S, n, r)
        r = p.shape[-1]
        ij = np.arange(r)[:, None] + np.arange(r)[None, :] + 1
        h = self.segment_times[..., None, None]
        hmat = h**ij / ij  # (..., S, r, r)
        return np.einsum("...sni,...sij,...snj->...n", p, hmat, p)

    def peaks(self, per_segment: bool = False) -> Peaks:
        """Exact peak magnitudes of velocity, acceleration and jerk.

        For each derivative f = q^(ν), ν = 1, 2, 3, max |f| on a segment is attained at a
        segment end or at a real root of f' inside it. The roots are found in closed form
        (degree ≤ 3) or from batched companion matrices (degree ≥ 4), on the segment
        normalised to [0, 1], polished by guarded Newton steps; all of it vectorised.

        Parameters
        ----------
        per_segment : bool
            Return per-segment peaks (..., S, n_joints) instead of (..., n_joints).

        Returns
        -------
        Peaks
            ``qd`` rad/s, ``qdd`` rad/s², ``qddd`` rad/s³, each (..., n_joints) float
            (or (..., S, n_joints)).
        """
        h = self.segment_times[..., None]  # (..., S, 1)
        out = []
        for nu in (1, 2, 3):
            f = _deriv_coeffs(self.coeffs, nu)  # (..., S, n, r+1)
            g = _deriv_coeffs(f, 1)  # (..., S, n, r)
            # Normalise to s = τ/h ∈ [0, 1].
            hk = h[..., None] ** np.arange(g.shape[-1])
            gs = g * hk
            gmax = np.max(np.abs(gs), axis=-1, keepdims=True)
            gs = gs / np.where(gmax > 0.0, gmax, 1.0)
            shape = gs.shape[:-1]
            g2 = gs.reshape(-1, gs.shape[-1])
            cand = np.clip(_root_candidates(g2), 0.0, 1.0)
            if g2.shape[-1] >= 4:  # roots of degree >= 3: polish (closed forms are exact)
                cand = _polish(g2, cand)
            cand = cand.reshape(shape + (cand.shape[-1],))
            s = np.concatenate(
                [np.zeros(shape + (1,)), np.ones(shape + (1,)), cand], axis=-1
            )  # (..., S, n, C)
            vals = np.abs(_horner(f[..., None, :], s * h[..., None]))
            peak = np.max(vals, axis=-1)
            out.append(peak if per_segment else np.max(peak, axis=-2))
        return Peaks(*out)

    # ------------------------------------------------------------------ compiled batch kernels
    def _flat(self) -> tuple[FloatArray, FloatArray]:
        """coeffs (B, S, n, d + 1) and breaks (B, S + 1), contiguous, batch flattened."""
        coeffs = np.ascontiguousarray(self.coeffs).reshape((-1,) + self.coeffs.shape[-3:])
        breaks = np.ascontiguousarray(self.breaks).reshape(-1, self.breaks.shape[-1])
        return coeffs, breaks

    def sample_grids(self, dt: float) -> GridSamples:
        """Each member sampled on its own uniform grid, by a compiled kernel.

        Member b gets ``K_b = ceil(T_b / dt) + 1`` samples at ``t_k = k T_b / (K_b - 1)``,
        so that its samples do not depend on the other members (unlike :meth:`t_grid`,
        whose K is the longest member's). The values are :meth:`sample`'s at those times
        (to rounding: a Horner scheme per sample).

        Parameters
        ----------
        dt : float, s — the largest step, > 0

        Returns
        -------
        GridSamples — q, qd, qdd (sum K, n) and the counts and offsets of the members
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise InputError("dt must be a finite number > 0 (s)", field="dt", value=dt)
        from cloudtraj.trajectory._kernels import grid_samples

        coeffs, breaks = self._flat()
        K = np.ceil(breaks[:, -1] / dt).astype(np.int64) + 1
        offs = np.zeros(len(K) + 1, dtype=np.int64)
        np.cumsum(K, out=offs[1:])
        q, qd, qdd = (np.empty((int(offs[-1]), self.n_joints)) for _ in range(3))
        grid_samples(coeffs, breaks, K, offs, q, qd, qdd)
        return GridSamples(K, offs, q, qd, qdd)

    def derivative_peaks(self, nus: tuple[int, ...] = (1, 2)) -> FloatArray:
        """Exact peak magnitudes ``max_t |q_j^(nu)(t)|`` by a compiled kernel.

        The same quantity as :meth:`peaks` (to about 1e-12 relative), by another method:
        each segment's derivative, normalised to [0, 1], is maximised at its ends and at
        the sign changes of its own derivative, found bottom up along the derivatives by
        bracketed regula falsi (no companion matrices). It is the planner's hot path.

        Parameters
        ----------
        nus : tuple of int, each >= 1 — derivative orders (1: velocity, 2: acceleration,
            3: jerk); an order above the degree gives 0

        Returns
        -------
        (len(nus), ..., n) float, rad/s^nu
        """
        if not nus or any(not isinstance(v, int | np.integer) or v < 1 for v in nus):
            raise InputError("nus must be derivative orders >= 1", field="nus", value=nus)
        from cloudtraj.trajectory._kernels import derivative_peaks

        coeffs, breaks = self._flat()
        out = np.empty((len(nus), len(coeffs), self.n_joints))
        derivative_peaks(coeffs, breaks, np.asarray(nus, dtype=np.int64), out)
        return out.reshape((len(nus),) + self.batch_shape + (self.n_joints,))

    def positions_at_fractions(self, members: ArrayLike, u: ArrayLike) -> FloatArray:
        """Positions at fractions of the members' motions, by a compiled kernel.

        A fraction, unlike a time, does not change when a motion is traversed faster: at
        the same u, a uniformly time-scaled member is at the same configuration.

        Parameters
        ----------
        members : (R,) int — the member (flat index into the batch) of each request
        u : (R,) float — its fraction of the motion, clipped to [0, 1] (time ``u T``)

        Returns
        -------
        (R, n) float, rad
        """
        from cloudtraj.trajectory._kernels import fraction_positions

        coeffs, breaks = self._flat()
        m = np.ascontiguousarray(members, dtype=np.int64)
        uu = np.ascontiguousarray(u, dtype=np.float64)
        if m.shape != uu.shape or m.ndim != 1:
            raise InputError(
                f"members and u must have the same shape (R,), got {m.shape} and {uu.shape}",
                field="u",
            )
        if len(m) and (m.min() < 0 or m.max() >= len(coeffs)):
            raise InputError(f"members must index the batch of {len(coeffs)}", field="members")
        q = np.empty((len(uu), self.n_joints))
        fraction_positions(coeffs, breaks, m, uu, q)
        return q
