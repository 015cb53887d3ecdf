"""The compiled (numba) kernels of the collision model and the tables they take.

The model's precomputed arrays are packed, by concept, in NamedTuples of arrays
(:class:`Tables`: :class:`Hulls`, :class:`Pairs`, :class:`Limits`, :class:`Targets`,
:class:`Sources`), a query in a :class:`Request` and its answer in an :class:`Answer`.
Numba passes a tuple as a struct; :func:`check` unpacks its tables once, on entry, and
takes them as plain tuples from the model (see there for why both), so the packing costs
nothing (measured against the former 36 positional arguments: the same rates, and 5
rather than 12 microseconds a call to dispatch). What the kernels compute, and the
guarantees, are in :mod:`cloudtraj.geometry.collision`; the tables are built by
:mod:`.build`. Lengths below: B bodies, O obstacles, P checked pairs, M relative motions,
T targets (the obstacles, then the bodies that are the second member of a self pair).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Answer",
    "Hulls",
    "Limits",
    "Pairs",
    "Request",
    "Sources",
    "Tables",
    "Targets",
    "check",
    "distance_grid",
    "first_bad_pose",
    "pair_deltas",
    "pair_steps",
    "plain",
]

#: grid values are uint8 steps of ``pad / LEVELS``; LEVELS means "at least pad"
LEVELS = 255


class Hulls(NamedTuple):
    """The broad phase's tables."""

    #: (V, 3) float, m: the convex-hull vertices of every body in its own frame, body b's
    #: at rows ``offsets[b]:offsets[b + 1]``
    vertices: NDArray[np.float64]
    #: (B + 1,) int
    offsets: NDArray[np.int64]
    #: (B, 2, 3) float, m: each body's box in its own frame, (centre, half extent)
    local_box: NDArray[np.float64]
    #: (O, 2, 3) float, m: each obstacle's world box, (min corner, max corner)
    obstacle_box: NDArray[np.float64]


class Pairs(NamedTuple):
    """The checked pairs (obstacle pairs, then self pairs)."""

    #: (P, 5) int: source body, target, target body (-1 for an obstacle), and the pair's
    #: report codes (body index, target code; see ``CollisionReport.pair``)
    table: NDArray[np.int64]
    #: (P,) float, m: what each pair's point distance is lowered by (``pair_inflation``)
    inflation: NDArray[np.float64]
    #: (M, 2) int: the distinct relative motions, (source body, target body or -1)
    motions: NDArray[np.int64]
    #: (P,) int: the relative motion of each pair (row of ``motions``)
    motion: NDArray[np.int64]


class Limits(NamedTuple):
    """The scalars of the precise phase's thresholds, all m."""

    #: closer than this is a collision
    margin: float
    #: the grid's node spacing
    resolution: float
    #: the clearance tolerance, ``sqrt(3) * resolution`` plus 2 micrometres
    tolerance: float
    #: ``margin + tolerance``: below it a clearance is exact
    exact_band: float
    #: the cap of the clearance
    max_distance: float
    #: the grid's value step, ``pad / LEVELS``
    quantum: float


class Targets(NamedTuple):
    """Distance grids and bucketed points of the T targets, each in its own frame,
    concatenated (target t's part of an array at ``*_offset[t]:*_offset[t + 1]``)."""

    #: (T, 3) float, m: the grid's first node
    origin: NDArray[np.float64]
    #: (T, 3) int: the grid's node counts (nx, ny, nz)
    dims: NDArray[np.int64]
    #: (T, 2, 3) float, m: the points' box (min corner, max corner)
    box: NDArray[np.float64]
    #: (T + 1,) int
    grid_offset: NDArray[np.int64]
    #: (sum nx ny nz,) uint8: node distances in steps of ``Limits.quantum``, x-major
    grid: NDArray[np.uint8]
    #: (T + 1,) int
    start_offset: NDArray[np.int64]
    #: (sum (nx ny + 1),) int32: column (ix, iy) holds points start[c]..start[c + 1]
    start: NDArray[np.int32]
    #: (T + 1,) int
    point_offset: NDArray[np.int64]
    #: (n, 4) float: x, y, z (m) and the z index of the point's node, in node order
    points: NDArray[np.float64]


class Sources(NamedTuple):
    """Sphere trees over the points of the bodies that are the first member of a pair."""

    #: (n, 3) float, m: the points, in tree order (each node's points contiguous)
    points: NDArray[np.float64]
    #: (m, 4) float, m: each node's sphere (centre, radius)
    spheres: NDArray[np.float64]
    #: (m, 4) int: first point, end point, left child, right child (-1 at leaves)
    nodes: NDArray[np.int64]
    #: (B,) int: each body's root node (-1 if not a source)
    root: NDArray[np.int64]


class Tables(NamedTuple):
    """Everything a built model holds but its names."""

    hulls: Hulls
    pairs: Pairs
    limits: Limits
    targets: Targets
    sources: Sources


class Request(NamedTuple):
    """One call's query (see ``Query``): R checked configurations."""

    #: (R,) int: the configurations of the poses checked, in report order
    rows: NDArray[np.int64]
    #: (R,) float, m: above this the exact clearance is not needed
    at_least: NDArray[np.float64]
    #: (N, C) or (1, C) float, m: the sweep, column ``sweep_col[p]`` for pair p
    sweep: NDArray[np.float64]
    #: 1, or 0 for a single row shared by every configuration
    sweep_row: int
    #: (P,) int
    sweep_col: NDArray[np.int64]
    #: the broad phase's boxes from the hull vertices (else from the local boxes)
    exact_boxes: bool
    #: run the precise phase
    precise: bool
    #: stop at the first contact closer than the margin
    early: bool


class Answer(NamedTuple):
    """Where a call writes its R answers (see ``CollisionReport``)."""

    collision: NDArray[np.bool_]
    aabb: NDArray[np.bool_]
    clearance: NDArray[np.float64]
    pair: NDArray[np.int64]


def plain(tables: Tables) -> tuple[tuple[float | NDArray[np.generic], ...], ...]:
    """``tables`` as nested plain tuples, for :func:`check` (see there)."""
    return tuple(tuple(t) for t in tables)


@numba.njit(cache=True)
def first_bad_pose(T: NDArray[np.float64], tol: float) -> int:  # pragma: no cover
    """Flat index ``i * B + b`` of the first pose of T (N, B, 4, 4) that is not a finite
    rigid transform (orthonormal to ``tol``, determinant > 0, last row [0, 0, 0, 1]), or -1."""
    n, nb = T.shape[0], T.shape[1]
    for i in range(n):
        for b in range(nb):
            M = T[i, b]
            for r in range(4):
                for c in range(4):
                    if not np.isfinite(M[r, c]):
                        return i * nb + b
            if M[3, 0] != 0.0 or M[3, 1] != 0.0 or M[3, 2] != 0.0 or M[3, 3] != 1.0:
                return i * nb + b
            for r in range(3):
                for c in range(r, 3):
                    s = M[0, r] * M[0, c] + M[1, r] * M[1, c] + M[2, r] * M[2, c]
                    want = 1.0 if r == c else 0.0
                    if abs(s - want) > tol:
                        return i * nb + b
            det = (
                M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
                - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
                + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])
            )
            if det < 0:
                return i * nb + b
    return -1


@numba.njit(cache=True, inline="always")
def _relative_pose(T, k, s, tb, R, tt):  # pragma: no cover - compiled
    """R (3, 3), tt (3,) = the pose of body s in body tb's frame (the world's for tb < 0)
    at configuration k of T."""
    if tb < 0:
        for a in range(3):
            for b in range(3):
                R[a, b] = T[k, s, a, b]
            tt[a] = T[k, s, a, 3]
    else:
        for a in range(3):
            for b in range(3):
                R[a, b] = (
                    T[k, tb, 0, a] * T[k, s, 0, b]
                    + T[k, tb, 1, a] * T[k, s, 1, b]
                    + T[k, tb, 2, a] * T[k, s, 2, b]
                )
            tt[a] = (
                T[k, tb, 0, a] * (T[k, s, 0, 3] - T[k, tb, 0, 3])
                + T[k, tb, 1, a] * (T[k, s, 1, 3] - T[k, tb, 1, 3])
                + T[k, tb, 2, a] * (T[k, s, 2, 3] - T[k, tb, 2, 3])
            )


@numba.njit(cache=True, inline="always")
def _displacement_bound(R1, t1, R0, t0, cx, cy, cz, r):  # pragma: no cover - compiled
    """Upper bound of |(R1 x + t1) - (R0 x + t0)| over the points x of the sphere (c, r):
    |(R1 - R0) c + t1 - t0| + r ||R1 - R0||_2, the norm as ||R1 - R0||_F / sqrt(2) (exact
    for the difference of two rotations, and accurate for small turns, unlike the trace
    form)."""
    f2 = 0.0
    d2 = 0.0
    for a in range(3):
        e0 = R1[a, 0] - R0[a, 0]
        e1 = R1[a, 1] - R0[a, 1]
        e2 = R1[a, 2] - R0[a, 2]
        f2 += e0 * e0 + e1 * e1 + e2 * e2
        e = e0 * cx + e1 * cy + e2 * cz + (t1[a] - t0[a])
        d2 += e * e
    return math.sqrt(d2) + r * math.sqrt(0.5 * f2) + 1e-9


@numba.njit(cache=True, nogil=True)
def pair_steps(T, keys, nd_sph, root, out):  # pragma: no cover - compiled
    """Fill ``out`` (N - 1, M) with the displacement bound of each relative motion
    ``keys`` (M, 2) (source body, target body or -1) between consecutive configurations of
    T (N, B, 4, 4), over the source's root sphere (``Sources.spheres``, ``Sources.root``)."""
    n = T.shape[0]
    nk = keys.shape[0]
    R = np.empty((2, nk, 3, 3))  # the source's pose in the target frame, at k - 1 and k
    tt = np.empty((2, nk, 3))
    for k in range(n):
        cur = k & 1
        for p in range(nk):
            s = keys[p, 0]
            _relative_pose(T, k, s, keys[p, 1], R[cur, p], tt[cur, p])
            if k == 0:
                continue
            prev = 1 - cur
            nd = root[s]
            out[k - 1, p] = _displacement_bound(
                R[cur, p], tt[cur, p], R[prev, p], tt[prev, p],
                nd_sph[nd, 0], nd_sph[nd, 1], nd_sph[nd, 2], nd_sph[nd, 3],
            )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def pair_deltas(Ta, ra, Tb, rows, keys, nd_sph, root, out):  # pragma: no cover - compiled
    """Fill ``out`` (R, M) with the displacement bound of each relative motion between
    configuration ``rows[e]`` of Tb and configuration ``ra[e]`` of Ta (as :func:`pair_steps`)."""
    K = Ta.shape[0]
    nk = keys.shape[0]
    Ra = np.empty((K, nk, 3, 3))  # the reference's relative poses, once
    ta = np.empty((K, nk, 3))
    for k in range(K):
        for p in range(nk):
            _relative_pose(Ta, k, keys[p, 0], keys[p, 1], Ra[k, p], ta[k, p])
    R = np.empty((3, 3))
    tt = np.empty(3)
    for e in range(len(rows)):
        k = ra[e]
        for p in range(nk):
            s = keys[p, 0]
            _relative_pose(Tb, rows[e], s, keys[p, 1], R, tt)
            nd = root[s]
            out[e, p] = _displacement_bound(
                R, tt, Ra[k, p], ta[k, p],
                nd_sph[nd, 0], nd_sph[nd, 1], nd_sph[nd, 2], nd_sph[nd, 3],
            )  # fmt: skip


@numba.njit(cache=True, inline="always")
def _bounds_at(
    qx: float,
    qy: float,
    qz: float,
    t: int,
    origin: NDArray[np.float64],
    dims: NDArray[np.int64],
    box: NDArray[np.float64],
    goff: NDArray[np.int64],
    grid: NDArray[np.uint8],
    h: float,
    qt: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Lower and upper bound of the distance from q to target t's points (target frame).

    A grid value v is the node's distance rounded down to a multiple of ``qt`` (the true
    distance lies in [v qt, (v + 1) qt)); the top value means "at least the padding" and
    gives no upper bound (inf)."""
    gx = max(box[t, 0, 0] - qx, qx - box[t, 1, 0], 0.0)
    gy = max(box[t, 0, 1] - qy, qy - box[t, 1, 1], 0.0)
    gz = max(box[t, 0, 2] - qz, qz - box[t, 1, 2], 0.0)
    boxd = math.sqrt(gx * gx + gy * gy + gz * gz)
    fx = (qx - origin[t, 0]) / h
    fy = (qy - origin[t, 1]) / h
    fz = (qz - origin[t, 2]) / h
    ix = int(math.floor(fx + 0.5))
    iy = int(math.floor(fy + 0.5))
    iz = int(math.floor(fz + 0.5))
    if ix < 0 or iy < 0 or iz < 0 or ix >= dims[t, 0] or iy >= dims[t, 1] or iz >= dims[t, 2]:
        return boxd, np.inf
    v = grid[goff[t] + (ix * dims[t, 1] + iy) * dims[t, 2] + iz]
    dg = float(v) * qt
    ex = qx - (origin[t, 0] + ix * h)
    ey = qy - (origin[t, 1] + iy * h)
    ez = qz - (origin[t, 2] + iz * h)
    e = math.sqrt(ex * ex + ey * ey + ez * ez)
    lb = max(dg - e - 1e-6, boxd)
    return lb, (dg + qt + e + 1e-6) if v < LEVELS else np.inf


@numba.njit(cache=True)
def _corner_lb(
    qx: float,
    qy: float,
    qz: float,
    t: int,
    origin: NDArray[np.float64],
    dims: NDArray[np.int64],
    goff: NDArray[np.int64],
    grid: NDArray[np.uint8],
    h: float,
    qt: float,
) -> float:  # pragma: no cover - compiled
    """Lower bound of the distance from q to target t's points (target frame) from the 8
    grid nodes around q: max over them of (node distance - |q - node|), each a bound as
    distance is 1-Lipschitz. Tighter than the nearest node's alone (a node on the far side
    of q from the points loses little), and -inf outside the grid. Tried on the leaves and
    points of the precise phase that the nearest node does not clear, before the leaf is
    opened or the point searched exactly (``_nearest_within``): it spares about half of
    those searches. Kept out of line: inlined, it slowed the whole kernel."""
    fx = (qx - origin[t, 0]) / h
    fy = (qy - origin[t, 1]) / h
    fz = (qz - origin[t, 2]) / h
    ix = int(math.floor(fx))
    iy = int(math.floor(fy))
    iz = int(math.floor(fz))
    ny, nz = dims[t, 1], dims[t, 2]
    if ix < 0 or iy < 0 or iz < 0 or ix + 1 >= dims[t, 0] or iy + 1 >= ny or iz + 1 >= nz:
        return -np.inf
    best = -np.inf
    for a in range(2):
        ex = qx - (origin[t, 0] + (ix + a) * h)
        for b in range(2):
            ey = qy - (origin[t, 1] + (iy + b) * h)
            row = goff[t] + ((ix + a) * ny + iy + b) * nz + iz
            for c in range(2):
                ez = qz - (origin[t, 2] + (iz + c) * h)
                v = float(grid[row + c]) * qt - math.sqrt(ex * ex + ey * ey + ez * ez)
                best = max(best, v)
    return best - 1e-6


@numba.njit(cache=True, inline="always")
def _centre(
    nd: int, R: NDArray[np.float64], tv: NDArray[np.float64], nd_sph: NDArray[np.float64]
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Centre of tree node nd's sphere moved by (R, tv)."""
    cx, cy, cz = nd_sph[nd, 0], nd_sph[nd, 1], nd_sph[nd, 2]
    return (
        R[0, 0] * cx + R[0, 1] * cy + R[0, 2] * cz + tv[0],
        R[1, 0] * cx + R[1, 1] * cy + R[1, 2] * cz + tv[1],
        R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * cz + tv[2],
    )


@numba.njit(cache=True, inline="always")
def _node_lb(
    nd: int,
    R: NDArray[np.float64],
    tv: NDArray[np.float64],
    t: int,
    nd_sph: NDArray[np.float64],
    origin: NDArray[np.float64],
    dims: NDArray[np.int64],
    box: NDArray[np.float64],
    goff: NDArray[np.int64],
    grid: NDArray[np.uint8],
    h: float,
    qt: float,
) -> float:  # pragma: no cover - compiled
    """Lower bound of the distance from tree node nd's points (moved by R, tv) to target t."""
    x, y, z = _centre(nd, R, tv, nd_sph)
    lb, _ = _bounds_at(x, y, z, t, origin, dims, box, goff, grid, h, qt)
    return lb - nd_sph[nd, 3]


@numba.njit(cache=True)
def _nearest_within(
    qx: float,
    qy: float,
    qz: float,
    radius: float,
    t: int,
    origin: NDArray[np.float64],
    dims: NDArray[np.int64],
    h: float,
    soff: NDArray[np.int64],
    start: NDArray[np.int32],
    poff: NDArray[np.int64],
    tpts: NDArray[np.float64],
) -> float:  # pragma: no cover - compiled
    """Exact distance from q to the nearest target point if closer than radius, else inf."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    q = (qx, qy, qz)
    for a in range(3):
        lo[a] = max(int(math.floor((q[a] - radius - origin[t, a]) / h + 0.5)), 0)
        hi[a] = min(int(math.floor((q[a] + radius - origin[t, a]) / h + 0.5)), dims[t, a] - 1)
        if lo[a] > hi[a]:
            return np.inf
    best2 = radius * radius
    found = False
    ny = dims[t, 1]
    s0 = soff[t]
    p0 = poff[t]
    zlo = float(lo[2])
    zhi = float(hi[2])
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            # the column's points, in bucket (z cell) order: those of cells lo..hi in z
            a = p0 + start[s0 + ix * ny + iy]
            b = p0 + start[s0 + ix * ny + iy + 1]
            while a < b and tpts[a, 3] < zlo:
                if b - a > 8:  # long column (a wall along z): bisect to the first cell
                    u, w = a, b
                    while u < w:
                        mid = (u + w) // 2
                        if tpts[mid, 3] < zlo:
                            u = mid + 1
                        else:
                            w = mid
                    a = u
                    break
                a += 1
            for j in range(a, b):
                if tpts[j, 3] > zhi:
                    break
                dx = tpts[j, 0] - qx
                dy = tpts[j, 1] - qy
                dz = tpts[j, 2] - qz
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best2:
                    best2 = d2
                    found = True
    return math.sqrt(best2) if found else np.inf


@numba.njit(cache=True, inline="always")
def _threshold(c, band, maxd, tol, at_least):  # pragma: no cover - compiled
    """The distance a pair, tree node or point must be provably beyond to be skipped,
    given the best clearance ``c`` found so far (inf before any): ``c`` itself inside the
    exact band ``band`` (what is below it must be exact), else the tolerance ``tol`` below
    ``c`` capped at ``maxd`` (the maximum distance), but never below the band; and never
    above ``at_least``. All m (see :class:`Limits`)."""
    if c < band:
        thr = c
    else:
        thr = max(band, min(c, maxd) - tol)
    return min(thr, at_least)


@numba.njit(cache=True, inline="always")
def _pair_sweep(sweep, sweep_row, sweep_col, inflation, ti, p):  # pragma: no cover - compiled
    """What pair p's point distance is lowered by at configuration ti: its sweep (see
    :class:`Request`) plus its inflation, m."""
    return sweep[ti * sweep_row, sweep_col[p]] + inflation[p]


@numba.njit(cache=True, inline="always")
def _world_boxes(T, ti, exact, vertices, offsets, local_box, blo, bhi):  # pragma: no cover
    """blo, bhi (B, 3) = the world box of every body at configuration ti of T: from its
    hull vertices (exact, eq. 6.6) or, with ``exact`` False, from its box in its own frame
    (a superset, 8 times cheaper or more); the arrays are those of :class:`Hulls`."""
    for b in range(T.shape[1]):
        M = T[ti, b]
        if not exact:
            for a in range(3):
                cw = M[a, 3]
                ew = 0.0
                for k in range(3):
                    cw += M[a, k] * local_box[b, 0, k]
                    ew += abs(M[a, k]) * local_box[b, 1, k]
                blo[b, a] = cw - ew
                bhi[b, a] = cw + ew
            continue
        for a in range(3):
            r0, r1, r2 = M[a, 0], M[a, 1], M[a, 2]
            lo = np.inf
            hi = -np.inf
            for v in range(offsets[b], offsets[b + 1]):
                x = r0 * vertices[v, 0] + r1 * vertices[v, 1] + r2 * vertices[v, 2]
                lo = min(lo, x)
                hi = max(hi, x)
            blo[b, a] = lo + M[a, 3]
            bhi[b, a] = hi + M[a, 3]


@numba.njit(cache=True, nogil=True)
def check(T, req, tables, out):  # pragma: no cover - compiled
    """Answer :class:`Request` ``req`` on poses T (N, B, 4, 4) with the model's
    :class:`Tables`, into :class:`Answer` ``out`` (entry i for configuration
    ``req.rows[i]``): the broad phase for every pair, then (``req.precise``) branch and bound
    over the pairs in order of box distance (see :mod:`cloudtraj.geometry.collision`).

    ``req``, ``tables`` and ``out`` may also be plain tuples of the same fields in the same
    order (:func:`plain`), which is what the model passes: numba types a plain tuple in C
    but a NamedTuple in Python, some 15 microseconds a call for these. So the fields are
    unpacked by position, here, once: an array read from a tuple inside the loops would
    also cost a reference count up and down each time (that made the precise phase 20 %
    slower), so the helpers take arrays."""
    rows, at_least_all, sweep, sw_row, sw_col, exact_boxes, precise, early = req
    hulls, pairs, limits, targets, sources = tables
    vertices, offsets, local_box, obs_box = hulls
    table, infl, _, _ = pairs
    margin, h, tol, band, maxd, qt = limits
    t_origin, t_dims, t_box, t_goff, grid, t_soff, start, t_poff, tpts = targets
    spts, nd_sph, nd_tab, root = sources
    out_coll, out_aabb, out_clear, out_pair = out

    n, nb = len(rows), T.shape[1]
    npair = table.shape[0]
    blo = np.empty((nb, 3))
    bhi = np.empty((nb, 3))
    pdist = np.empty(npair)
    order = np.empty(npair, np.int64)
    stk = np.empty(128, np.int64)  # tree depth is about log2(points / leaf) + 1
    stk_lb = np.empty(128)
    R = np.empty((3, 3))
    tv = np.empty(3)
    for i in range(n):
        ti = rows[i]  # configuration ti of T (and row ti of sweep) -> answer entry i
        at_least = at_least_all[i]
        # ---- broad phase (eq. 6.6)
        _world_boxes(T, ti, exact_boxes, vertices, offsets, local_box, blo, bhi)
        any_aabb = False
        best_box = np.inf
        best_box_p = -1
        for p in range(npair):
            s = table[p, 0]
            tb = table[p, 2]
            sw = _pair_sweep(sweep, sw_row, sw_col, infl, ti, p)
            grow = margin + sw
            ov = True
            d2 = 0.0
            for a in range(3):
                if tb < 0:
                    olo = obs_box[table[p, 1], 0, a]
                    ohi = obs_box[table[p, 1], 1, a]
                else:
                    olo = blo[tb, a]
                    ohi = bhi[tb, a]
                if not (olo - grow <= bhi[s, a] and ohi + grow >= blo[s, a]):
                    ov = False
                g = max(olo - bhi[s, a], blo[s, a] - ohi, 0.0)
                d2 += g * g
            pdist[p] = math.sqrt(d2) - sw
            if ov:
                any_aabb = True
            if pdist[p] < best_box:
                best_box = pdist[p]
                best_box_p = p
        out_aabb[i] = any_aabb
        if not precise:
            out_coll[i] = any_aabb
            out_clear[i] = best_box
            out_pair[i, 0] = table[best_box_p, 3]
            out_pair[i, 1] = table[best_box_p, 4]
            continue
        # ---- precise phase: branch and bound over pairs in order of box distance
        # only pairs that the first threshold admits, sorted by insertion (few of them)
        thr0 = _threshold(np.inf, band, maxd, tol, at_least)
        m_ord = 0
        for p in range(npair):
            if pdist[p] - 1e-9 < thr0:
                j = m_ord
                while j > 0 and pdist[order[j - 1]] > pdist[p]:
                    order[j] = order[j - 1]
                    j -= 1
                order[j] = p
                m_ord += 1
        c = np.inf
        cp = -1
        for oi in range(m_ord):
            if early and c < margin:
                break
            p = order[oi]
            if pdist[p] - 1e-9 >= _threshold(c, band, maxd, tol, at_least):
                break
            s = table[p, 0]
            t = table[p, 1]
            sw = _pair_sweep(sweep, sw_row, sw_col, infl, ti, p)
            _relative_pose(T, ti, s, table[p, 2], R, tv)  # source frame -> target frame
            # best-first descent of the source body's sphere tree: a node whose lower bound
            # is at least the current threshold is skipped; leaves check their points
            nd = root[s]
            stk[0] = nd
            stk_lb[0] = (
                _node_lb(nd, R, tv, t, nd_sph, t_origin, t_dims, t_box, t_goff, grid, h, qt) - sw
            )
            top = 1
            while top > 0:
                if early and c < margin:
                    break
                top -= 1
                nd = stk[top]
                thr = _threshold(c, band, maxd, tol, at_least)
                if stk_lb[top] >= thr:
                    continue
                left = nd_tab[nd, 2]
                if left < 0:
                    x, y, z = _centre(nd, R, tv, nd_sph)
                    lb8 = _corner_lb(x, y, z, t, t_origin, t_dims, t_goff, grid, h, qt)
                    if lb8 - nd_sph[nd, 3] - sw >= thr:
                        continue
                if left >= 0:
                    right = nd_tab[nd, 3]
                    lb_l = (
                        _node_lb(
                            left, R, tv, t, nd_sph, t_origin, t_dims, t_box, t_goff, grid, h, qt
                        )
                        - sw
                    )
                    lb_r = (
                        _node_lb(
                            right, R, tv, t, nd_sph, t_origin, t_dims, t_box, t_goff, grid, h, qt
                        )
                        - sw
                    )
                    # the nearer child is popped first
                    if lb_l <= lb_r:
                        stk[top], stk_lb[top] = right, lb_r
                        stk[top + 1], stk_lb[top + 1] = left, lb_l
                    else:
                        stk[top], stk_lb[top] = left, lb_l
                        stk[top + 1], stk_lb[top + 1] = right, lb_r
                    top += 2
                    continue
                for j in range(nd_tab[nd, 0], nd_tab[nd, 1]):
                    px, py, pz = spts[j, 0], spts[j, 1], spts[j, 2]
                    x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + tv[0]
                    y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + tv[1]
                    z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + tv[2]
                    lb, ub = _bounds_at(x, y, z, t, t_origin, t_dims, t_box, t_goff, grid, h, qt)
                    if ub - sw < c:
                        c = ub - sw
                        cp = p
                    rad = min(band, c, at_least)
                    if lb - sw < rad:
                        lb = max(lb, _corner_lb(x, y, z, t, t_origin, t_dims, t_goff, grid, h, qt))
                    if lb - sw < rad:
                        d = (
                            _nearest_within(
                                x, y, z, rad + sw, t, t_origin, t_dims, h, t_soff, start, t_poff,
                                tpts,
                            )
                            - sw
                        )  # fmt: skip
                        if d < c:
                            c = d
                            cp = p
        out_clear[i] = min(c, maxd)
        out_coll[i] = c < margin
        if cp < 0:
            cp = best_box_p
        out_pair[i, 0] = table[cp, 3]
        out_pair[i, 1] = table[cp, 4]


@numba.njit(cache=True, nogil=True)
def distance_grid(pts, origin, dims, h, pad, levels, grid):  # pragma: no cover - compiled
    """Fill ``grid`` (nx * ny * nz,) uint8 with ``min(floor(d / (pad / levels)), levels)``,
    d the exact distance from each node ``origin + h * (i, j, k)`` to the nearest of ``pts``
    (n, 3), computed as ``sqrt((dx^2 + dy^2) + dz^2)`` like a KD-tree query, and ``levels``
    where d >= pad.

    Exact and separable along z: per slab of nodes at one y, every point within ``pad``
    in y gives, for each x line within ``pad``, a parabola ``(z - pz)^2 + dx^2 + dy^2``
    (points in z order; at equal pz only the lowest is kept); the lower envelope of a line's
    parabolas (Felzenszwalb and Huttenlocher's) is the squared distance at its nodes.
    Work ~ points * (2 pad / h)^2 instead of a nearest-point search per node; each node
    also tries its envelope neighbours, so a tie decided by rounding cannot change it.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    n = pts.shape[0]
    order = np.argsort(pts[:, 2], kind="mergesort")
    px = pts[order, 0].copy()
    py = pts[order, 1].copy()
    pz = pts[order, 2].copy()
    pad2 = pad * pad
    quantum = pad / levels
    cnt = np.zeros(nx + 2, np.int64)
    rng_lo = np.empty(n, np.int64)
    rng_hi = np.empty(n, np.int64)
    s_pos = np.empty(1)
    s_b = np.empty(1)
    gz = np.empty(nz)
    for k in range(nz):
        gz[k] = origin[2] + h * k
    env_v = np.empty(1, np.int64)
    env_z = np.empty(2)
    sel = np.empty(n, np.int64)
    for iy in range(ny):
        gy = origin[1] + h * iy
        m = 0
        for j in range(n):
            dy = gy - py[j]
            if dy * dy < pad2:
                sel[m] = j
                m += 1
        row0 = iy * nz
        if m == 0:
            for ix in range(nx):
                base = ix * ny * nz + row0
                for k in range(nz):
                    grid[base + k] = levels
            continue
        # seeds per line ix: a difference array over each point's range of lines
        cnt[:] = 0
        for jj in range(m):
            j = sel[jj]
            dy = gy - py[j]
            rx = math.sqrt(max(pad2 - dy * dy, 0.0))
            lo = max(int(math.floor((px[j] - rx - origin[0]) / h)), 0)
            hi = min(int(math.ceil((px[j] + rx - origin[0]) / h)), nx - 1)
            rng_lo[jj] = lo
            rng_hi[jj] = hi
            if lo <= hi:
                cnt[lo + 1] += 1
                cnt[hi + 2] -= 1
        for ix in range(nx):
            cnt[ix + 1] += cnt[ix]
        for ix in range(nx):
            cnt[ix + 1] += cnt[ix]
        tot = cnt[nx]
        if len(s_pos) < tot:
            s_pos = np.empty(tot)
            s_b = np.empty(tot)
        wp = cnt[:nx].copy()
        for jj in range(m):
            j = sel[jj]
            dy = gy - py[j]
            dy2 = dy * dy
            zj = pz[j]
            xj = px[j]
            for ix in range(rng_lo[jj], rng_hi[jj] + 1):
                dx = (origin[0] + h * ix) - xj
                b = dx * dx + dy2
                if b < pad2:
                    w = wp[ix]
                    if w > cnt[ix] and s_pos[w - 1] == zj:
                        if b < s_b[w - 1]:
                            s_b[w - 1] = b
                    else:
                        s_pos[w] = zj
                        s_b[w] = b
                        wp[ix] = w + 1
        if len(env_v) < tot + 1:
            env_v = np.empty(tot + 1, np.int64)
            env_z = np.empty(tot + 2)
        for ix in range(nx):
            base = ix * ny * nz + row0
            a = cnt[ix]
            e = wp[ix]
            if e == a:
                for k in range(nz):
                    grid[base + k] = levels
                continue
            # lower envelope of parabolas (z - s)^2 + b over the seeds a..e (s increasing)
            kk = 0
            env_v[0] = a
            env_z[0] = -np.inf
            env_z[1] = np.inf
            for q in range(a + 1, e):
                fq = s_b[q] + s_pos[q] * s_pos[q]
                v = env_v[kk]
                s = (fq - (s_b[v] + s_pos[v] * s_pos[v])) / (2.0 * (s_pos[q] - s_pos[v]))
                while s <= env_z[kk]:
                    kk -= 1
                    v = env_v[kk]
                    s = (fq - (s_b[v] + s_pos[v] * s_pos[v])) / (2.0 * (s_pos[q] - s_pos[v]))
                kk += 1
                env_v[kk] = q
                env_z[kk] = s
                env_z[kk + 1] = np.inf
            top = kk
            kk = 0
            for k in range(nz):
                z = gz[k]
                while env_z[kk + 1] < z:
                    kk += 1
                # the envelope's neighbours too: guards against ties decided by rounding
                best = np.inf
                for c in range(max(kk - 1, 0), min(kk + 1, top) + 1):
                    v = env_v[c]
                    dz = z - s_pos[v]
                    d2 = s_b[v] + dz * dz
                    if d2 < best:
                        best = d2
                if best < pad2:
                    st = math.floor(math.sqrt(best) / quantum)
                    grid[base + k] = min(st, levels)
                else:
                    grid[base + k] = levels
