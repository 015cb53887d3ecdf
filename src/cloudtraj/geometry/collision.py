"""Batched collision checking of moving point-cloud bodies against static obstacles.

Two phases, both vectorised over configurations in one compiled (numba) kernel:

* **Broad phase** (the chapter's eq. 6.6): body *k* and machine *j* collide when their
  axis-aligned bounding boxes overlap along x AND y AND z,
  ``overlap_x = (M_min - margin <= R_max) and (M_max + margin >= R_min)`` (target box
  grown by ``margin``). The box of a rigidly moved cloud equals the box of its moved
  convex-hull vertices, so only those are transformed.
* **Precise phase**: minimum point-to-point distance, by branch and bound. Each target
  (an obstacle in the world frame, or a body used as the second member of a self pair,
  in its own frame) carries a grid of *exact* node distances to its points (nodes
  ``resolution`` apart, covering its box grown by ``max_distance`` and a little more) and
  its points bucketed per grid cell. Each source body is split into clusters (bounding
  spheres). For a point or sphere centre ``q`` with nearest node ``g``,
  ``d(g) - |q - g| <= d(q) <= d(g) + |q - g|`` (distance is 1-Lipschitz), which bounds
  whole clusters from below and points from above; points that may be closer than
  ``margin + tolerance`` get exact distances from the bucketed points.

Guarantees of :meth:`CollisionModel.check` with ``precise=True`` (``d*`` is the true
minimum point-to-point distance over the checked pairs, ``tol`` is
:attr:`CollisionModel.tolerance` = ``sqrt(3) * resolution`` plus 2 micrometres):

* ``collision[i] == (d* < margin)`` exactly: a collision is never missed nor invented;
* if ``d* < margin + tol`` then ``clearance_m[i] == d*`` (exact, float64);
* otherwise ``min(d*, max_distance) <= clearance_m[i] <= min(d*, max_distance) + tol``;
  clearance is capped at ``max_distance`` (a value of ``max_distance`` means "at least
  about that far").
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from cloudtraj._validate import positive_float
from cloudtraj.errors import InputError
from cloudtraj.geometry.pointcloud import PointCloud

__all__ = ["CollisionModel", "CollisionReport"]

_EPS = 1e-6  # m, safety on float32 grid values (bounds are loosened by this much)
_LEAF = 24  # points per body cluster
_ORTHO_TOL = 1e-6


@dataclass(frozen=True)
class CollisionReport:
    """Result of :meth:`CollisionModel.check` for N configurations.

    Attributes
    ----------
    collision : (N,) bool
        In collision (closer than the margin). With ``precise=False`` equal to
        ``aabb_collision``.
    clearance_m : (N,) float, m
        Minimum distance over the checked pairs. Precise: point-to-point distance
        (see the module docstring for its tolerance and the ``max_distance`` cap).
        Broad only: minimum Euclidean separation of the (un-grown) boxes, 0 when they
        overlap. ``inf`` when the model checks no pair at all.
    pair : (N, 2) int
        The closest (or colliding) pair: ``(body index, target code)``, where a target
        code ``< n_obstacles`` is an obstacle index and ``n_obstacles + b`` is body ``b``
        (self pair). ``-1`` when there is no checked pair.
    aabb_collision : (N,) bool
        Eq. 6.6 alone on boxes grown by the margin, for any checked pair.
    precise : bool
        Whether the precise phase ran.
    body_names, obstacle_names : tuple of str
        For :meth:`pair_names`.
    """

    collision: NDArray[np.bool_]
    clearance_m: NDArray[np.float64]
    pair: NDArray[np.int64]
    aabb_collision: NDArray[np.bool_]
    precise: bool
    body_names: tuple[str, ...]
    obstacle_names: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.collision.shape[0])

    def pair_names(self, i: int) -> tuple[str, str]:
        """Names of the closest (or colliding) pair of configuration ``i``.

        Returns ``("", "")`` when no pair is checked.
        """
        n = len(self)
        if not -n <= int(i) < n:
            raise InputError(f"configuration index out of range 0..{n - 1}", value=i)
        a, t = (int(v) for v in self.pair[i])
        if a < 0:
            return ("", "")
        no = len(self.obstacle_names)
        other = self.obstacle_names[t] if t < no else self.body_names[t - no]
        return (self.body_names[a], other)


def _named_clouds(items: Any, what: str) -> list[tuple[str, PointCloud]]:
    if isinstance(items, str | bytes) or not isinstance(items, Sequence):
        raise InputError(f"{what} must be a sequence of (name, PointCloud)", value=type(items))
    out = []
    for i, item in enumerate(items):
        if not (isinstance(item, tuple | list) and len(item) == 2):
            raise InputError(f"{what}[{i}] must be a (name, PointCloud) pair", value=item)
        name, cloud = item
        if not isinstance(cloud, PointCloud):
            raise InputError(f"{what}[{i}] cloud must be a PointCloud", value=type(cloud))
        out.append((str(name), cloud))
    return out


def _index_pairs(items: Any, what: str, n0: int, n1: int) -> list[tuple[int, int]]:
    if isinstance(items, str | bytes) or not isinstance(items, Sequence | np.ndarray):
        raise InputError(f"{what} must be a sequence of index pairs", value=items)
    out: list[tuple[int, int]] = []
    for i, pr in enumerate(items):
        try:
            a, b = (int(v) for v in pr)
            ok = all(float(v) == int(v) for v in pr)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{what}[{i}] must be a pair of integers", value=pr) from exc
        if not ok or not (0 <= a < n0 and 0 <= b < n1):
            raise InputError(f"{what}[{i}] index out of range (0..{n0 - 1}, 0..{n1 - 1})", value=pr)
        out.append((a, b))
    if len(set(out)) != len(out):
        raise InputError(f"{what} contains duplicate pairs", value=items)
    return out


def _clusters(pts: NDArray[np.float64], leaf: int) -> tuple[NDArray[np.int64], list[int]]:
    """Split points by recursive median cuts; returns the permutation and range bounds."""
    order: list[NDArray[np.int64]] = []
    bounds = [0]
    stack = [np.arange(len(pts))]
    while stack:
        idx = stack.pop()
        if len(idx) <= leaf:
            order.append(idx)
            bounds.append(bounds[-1] + len(idx))
            continue
        sub = pts[idx]
        axis = int(np.argmax(sub.max(axis=0) - sub.min(axis=0)))
        srt = idx[np.argsort(sub[:, axis], kind="stable")]
        mid = len(srt) // 2
        stack.append(srt[mid:])
        stack.append(srt[:mid])
    return np.concatenate(order), bounds


class _Target:
    """Distance grid and bucketed points of one point set in its own frame."""

    def __init__(self, pts: NDArray[np.float64], h: float, pad: float) -> None:
        lo = pts.min(axis=0)
        hi = pts.max(axis=0)
        self.box = np.stack([lo, hi])
        origin = lo - pad
        dims = np.ceil((hi + pad - origin) / h).astype(np.int64) + 1
        self.origin = origin
        self.dims = dims
        tree = cKDTree(pts)
        axes = [origin[i] + h * np.arange(dims[i]) for i in range(3)]
        n = int(np.prod(dims))
        grid = np.empty(n, dtype=np.float32)
        ny, nz = int(dims[1]), int(dims[2])
        step = max(1, 400_000 // (ny * nz))
        gy, gz = np.meshgrid(axes[1], axes[2], indexing="ij")
        for i0 in range(0, int(dims[0]), step):
            xs = axes[0][i0 : i0 + step]
            nodes = np.empty((len(xs), ny * nz, 3))
            nodes[:, :, 0] = xs[:, None]
            nodes[:, :, 1] = gy.ravel()[None]
            nodes[:, :, 2] = gz.ravel()[None]
            d, _ = tree.query(nodes.reshape(-1, 3), distance_upper_bound=pad)
            grid[i0 * ny * nz : (i0 + len(xs)) * ny * nz] = np.minimum(d, pad)
        self.grid = grid
        cell = np.floor((pts - origin) / h + 0.5).astype(np.int64)
        flat = (cell[:, 0] * ny + cell[:, 1]) * nz + cell[:, 2]
        srt = np.argsort(flat, kind="stable")
        self.points = np.ascontiguousarray(pts[srt])
        counts = np.bincount(flat, minlength=n)
        start = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(counts, out=start[1:])
        self.start = start


class CollisionModel:
    """Static obstacles and moving bodies, precomputed for fast batched queries.

    Parameters
    ----------
    obstacles : sequence of (str, PointCloud)
        Static point sets in the world frame (machines), m.
    bodies : sequence of (str, PointCloud)
        Moving point sets, each in its own body frame (robot links, tool), m.
    self_pairs : sequence of (int, int)
        Body-index pairs checked against each other.
    obstacle_pairs : sequence of (int, int), optional
        ``(body, obstacle)`` pairs to check; default all combinations.
    margin : float, m
        Clearance margin: closer than this counts as collision (>= 0).
    resolution : float, m, optional
        Distance-grid node spacing; default 0.02 m. Sets the clearance tolerance
        ``sqrt(3) * resolution`` and the exact band ``margin + tolerance``.
    max_distance : float, m
        Clearance is computed up to this distance and capped there; sets the grid
        padding (memory ~ (box + 2 * max_distance)^3 / resolution^3 floats per target).

    Notes
    -----
    Building costs roughly one KD-tree query per grid node (about a second per
    million nodes); the model is then reused for any number of queries.
    """

    def __init__(
        self,
        obstacles: Sequence[tuple[str, PointCloud]],
        bodies: Sequence[tuple[str, PointCloud]],
        self_pairs: Sequence[tuple[int, int]] = (),
        obstacle_pairs: Sequence[tuple[int, int]] | None = None,
        margin: float = 0.0,
        resolution: float | None = None,
        *,
        max_distance: float = 0.25,
    ) -> None:
        obs = _named_clouds(obstacles, "obstacles")
        bods = _named_clouds(bodies, "bodies")
        if not bods:
            raise InputError("bodies must hold at least one (name, PointCloud)")
        nb, no = len(bods), len(obs)
        margin_f = _nonneg(margin, "margin")
        h = 0.02 if resolution is None else _positive(resolution, "resolution")
        maxd = _positive(max_distance, "max_distance")
        sp = _index_pairs(self_pairs, "self_pairs", nb, nb)
        for a, b in sp:
            if a == b:
                raise InputError("self_pairs must pair two different bodies", value=(a, b))
        if len({tuple(sorted(p)) for p in sp}) != len(sp):
            raise InputError("self_pairs contains the same pair twice", value=self_pairs)
        if obstacle_pairs is None:
            op = [(b, j) for b in range(nb) for j in range(no)]
        else:
            op = _index_pairs(obstacle_pairs, "obstacle_pairs", nb, max(no, 0))
        self.body_names = tuple(n for n, _ in bods)
        self.obstacle_names = tuple(n for n, _ in obs)
        self.margin = margin_f
        self.resolution = h
        self.max_distance = maxd
        #: clearance tolerance, m (see module docstring)
        self.tolerance = math.sqrt(3.0) * h + 2 * _EPS
        self.exact_band = margin_f + self.tolerance
        pad = max(maxd, self.exact_band) + 2 * h
        self._pad = pad

        # --- broad phase: hull vertices per body, boxes per obstacle
        hulls = [c.convex_hull_vertices() for _, c in bods]
        self._hull = np.ascontiguousarray(np.concatenate(hulls))
        self._hull_off = np.cumsum([0] + [len(v) for v in hulls]).astype(np.int64)
        self._obs_box = (
            np.stack([c.bounds for _, c in obs]) if no else np.zeros((0, 2, 3))
        ).astype(np.float64)

        # --- targets: obstacles, then bodies that are the larger member of a self pair
        pairs: list[tuple[int, int, int, int, int]] = []  # src, tgt, tgt_body, code_a, code_b
        tgt_clouds: list[NDArray[np.float64]] = [c.points for _, c in obs]
        body_tgt: dict[int, int] = {}
        for b, j in op:
            pairs.append((b, j, -1, b, j))
        for a, b in sp:
            src, tgt = (a, b) if len(bods[a][1]) <= len(bods[b][1]) else (b, a)
            if tgt not in body_tgt:
                body_tgt[tgt] = len(tgt_clouds)
                tgt_clouds.append(bods[tgt][1].points)
            pairs.append((src, body_tgt[tgt], tgt, a, no + b))
        self._pairs = np.array(pairs, dtype=np.int64).reshape(-1, 5)

        targets = [_Target(p, h, pad) for p in tgt_clouds]
        nt = len(targets)
        self._t_origin = np.array([t.origin for t in targets]).reshape(nt, 3)
        self._t_dims = np.array([t.dims for t in targets], dtype=np.int64).reshape(nt, 3)
        self._t_box = np.array([t.box for t in targets]).reshape(nt, 2, 3)
        gsz = [len(t.grid) for t in targets]
        self._t_goff = np.cumsum([0] + gsz).astype(np.int64)
        self._grid = np.concatenate([t.grid for t in targets]) if nt else np.zeros(0, np.float32)
        self._t_soff = np.cumsum([0] + [len(t.start) for t in targets]).astype(np.int64)
        self._start = np.concatenate([t.start for t in targets]) if nt else np.zeros(0, np.int32)
        self._t_poff = np.cumsum([0] + [len(t.points) for t in targets]).astype(np.int64)
        self._tpts = np.concatenate([t.points for t in targets]) if nt else np.zeros((0, 3))

        # --- sources: clusters of every body
        src_bodies = sorted({int(p[0]) for p in pairs})
        pts_all: list[NDArray[np.float64]] = []
        cl_lo: list[int] = []
        cl_hi: list[int] = []
        cl_c: list[NDArray[np.float64]] = []
        cl_r: list[float] = []
        cl_rep: list[NDArray[np.float64]] = []
        cl_off = [0] * (nb + 1)
        base = 0
        for b in range(nb):
            if b in src_bodies:
                P = bods[b][1].points
                perm, bnd = _clusters(P, _LEAF)
                Q = P[perm]
                pts_all.append(Q)
                for s, e in zip(bnd[:-1], bnd[1:], strict=True):
                    blk = Q[s:e]
                    c = blk.mean(axis=0)
                    dist = np.linalg.norm(blk - c, axis=1)
                    cl_c.append(c)
                    cl_r.append(float(dist.max()) * (1 + 1e-5) + 1e-9)
                    cl_rep.append(blk[int(np.argmin(dist))])
                    cl_lo.append(base + s)
                    cl_hi.append(base + e)
                base += len(Q)
            cl_off[b + 1] = len(cl_c)
        self._spts = np.concatenate(pts_all) if pts_all else np.zeros((0, 3))
        self._cl_c = np.array(cl_c).reshape(-1, 3)
        self._cl_r = np.array(cl_r, dtype=np.float64)
        self._cl_rep = np.array(cl_rep).reshape(-1, 3)
        self._cl_lo = np.array(cl_lo, dtype=np.int64)
        self._cl_hi = np.array(cl_hi, dtype=np.int64)
        self._cl_off = np.array(cl_off, dtype=np.int64)

    # ----------------------------------------------------------------- queries
    @property
    def n_bodies(self) -> int:
        """Number of moving bodies B."""
        return len(self.body_names)

    @property
    def n_obstacles(self) -> int:
        """Number of static obstacles."""
        return len(self.obstacle_names)

    @property
    def checked_pairs(self) -> list[tuple[str, str]]:
        """Names of all checked pairs (obstacle pairs, then self pairs)."""
        out = []
        no = self.n_obstacles
        for p in self._pairs:
            a, t = int(p[3]), int(p[4])
            other = self.obstacle_names[t] if t < no else self.body_names[t - no]
            out.append((self.body_names[a], other))
        return out

    def check(
        self,
        poses: ArrayLike,
        precise: bool = True,
        exact: bool = True,
        at_least: ArrayLike | None = None,
    ) -> CollisionReport:
        """Check N configurations.

        Parameters
        ----------
        poses : (N, B, 4, 4) array_like of float
            World pose of every body (rigid transforms; translation in m), in the order
            of ``bodies``. A single configuration (B, 4, 4) is accepted as N = 1.
        precise : bool
            Run the precise (point distance) phase after the broad phase.
        exact : bool
            With False, the precise phase stops at the first point pair found closer than
            the margin: ``collision`` is unchanged, but for colliding configurations
            ``clearance_m`` is only an upper bound (< margin) and ``pair`` the first pair
            found. Non-colliding configurations are unaffected. For searches, where a
            colliding candidate needs a verdict, not its exact depth.
        at_least : (N,) float, m, optional
            Per configuration, a distance (>= margin) above which the exact clearance is not
            needed: clusters and points provably farther are skipped. ``clearance_m`` stays
            exact (as documented) where it is below ``at_least``; elsewhere it is an upper
            bound that is >= ``at_least``. ``collision`` is unchanged.

        Returns
        -------
        CollisionReport
        """
        try:
            T = np.asarray(poses, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError("poses must be a numeric (N, B, 4, 4) array") from exc
        if T.ndim == 3:
            T = T[None]
        nb = self.n_bodies
        if T.ndim != 4 or T.shape[1:] != (nb, 4, 4):
            raise InputError(f"poses must have shape (N, {nb}, 4, 4), got {T.shape}")
        T = np.ascontiguousarray(T)
        bad = _first_bad_pose(T, _ORTHO_TOL)
        if bad >= 0:
            i, b = divmod(int(bad), nb)
            raise InputError(
                "poses must be finite rigid transforms (orthonormal rotation, last row "
                f"[0, 0, 0, 1]); configuration {i}, body {b} is not",
                field=f"poses[{i}][{b}]",
            )
        n = T.shape[0]
        if at_least is None:
            query = np.full(n, np.inf)
        else:
            query = np.ascontiguousarray(np.broadcast_to(np.asarray(at_least, float), (n,)))
            if np.any(~(query >= self.margin)):
                raise InputError("at_least must be >= the margin everywhere", field="at_least")
        coll = np.zeros(n, dtype=np.bool_)
        aabb = np.zeros(n, dtype=np.bool_)
        clear = np.full(n, np.inf)
        pair = np.full((n, 2), -1, dtype=np.int64)
        if len(self._pairs):
            args = (
                bool(precise), not bool(exact), self._hull, self._hull_off, self._obs_box,
                self._pairs, self.margin, self.resolution, self.tolerance, self.exact_band,
                self.max_distance,
                self._t_origin, self._t_dims, self._t_box, self._t_goff, self._grid,
                self._t_soff, self._start, self._t_poff, self._tpts,
                self._spts, self._cl_c, self._cl_r, self._cl_rep, self._cl_lo, self._cl_hi,
                self._cl_off,
            )  # fmt: skip
            threads = _threads()
            if threads > 1 and n >= 4096:
                # The kernel releases the GIL; configurations are independent, so chunks
                # run on several cores and give the same bits as one call.
                from concurrent.futures import ThreadPoolExecutor

                cuts = np.linspace(0, n, threads + 1).astype(np.int64)
                with ThreadPoolExecutor(threads) as pool:
                    futs = [
                        pool.submit(
                            _kernel,
                            T[a:b],
                            query[a:b],
                            *args,
                            coll[a:b],
                            aabb[a:b],
                            clear[a:b],
                            pair[a:b],
                        )  # fmt: skip
                        for a, b in zip(cuts[:-1], cuts[1:], strict=True)
                    ]
                    for f in futs:
                        f.result()
            else:
                _kernel(T, query, *args, coll, aabb, clear, pair)
        for arr in (coll, aabb, clear, pair):
            arr.setflags(write=False)
        return CollisionReport(
            collision=coll,
            clearance_m=clear,
            pair=pair,
            aabb_collision=aabb,
            precise=bool(precise),
            body_names=self.body_names,
            obstacle_names=self.obstacle_names,
        )


def _threads() -> int:
    """Threads for large checks: CLOUDTRAJ_THREADS, else the usable cores (at most 8)."""
    env = os.environ.get("CLOUDTRAJ_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            return 1
    try:
        return max(1, min(8, len(os.sched_getaffinity(0))))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, min(8, os.cpu_count() or 1))


_positive = positive_float


def _nonneg(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number >= 0 (m)", value=value) from exc
    if not math.isfinite(v) or v < 0:
        raise InputError(f"{name} must be a finite number >= 0 (m)", value=value)
    return v


# --------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _first_bad_pose(T: NDArray[np.float64], tol: float) -> int:  # pragma: no cover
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
def _bounds_at(
    qx: float,
    qy: float,
    qz: float,
    t: int,
    origin: NDArray[np.float64],
    dims: NDArray[np.int64],
    box: NDArray[np.float64],
    goff: NDArray[np.int64],
    grid: NDArray[np.float32],
    h: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Lower and upper bound of the distance from q to target t's points (target frame)."""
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
    dg = float(grid[goff[t] + (ix * dims[t, 1] + iy) * dims[t, 2] + iz])
    ex = qx - (origin[t, 0] + ix * h)
    ey = qy - (origin[t, 1] + iy * h)
    ez = qz - (origin[t, 2] + iz * h)
    e = math.sqrt(ex * ex + ey * ey + ez * ez)
    lb = max(dg - e - 1e-6, boxd)
    return lb, dg + e + 1e-6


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
    ny, nz = dims[t, 1], dims[t, 2]
    s0 = soff[t]
    p0 = poff[t]
    for ix in range(lo[0], hi[0] + 1):
        for iy in range(lo[1], hi[1] + 1):
            base = (ix * ny + iy) * nz
            a = start[s0 + base + lo[2]]
            b = start[s0 + base + hi[2] + 1]
            for j in range(p0 + a, p0 + b):
                dx = tpts[j, 0] - qx
                dy = tpts[j, 1] - qy
                dz = tpts[j, 2] - qz
                d2 = dx * dx + dy * dy + dz * dz
                if d2 < best2:
                    best2 = d2
                    found = True
    return math.sqrt(best2) if found else np.inf


@numba.njit(cache=True, nogil=True)
def _kernel(
    T, query, precise, early, hull, hull_off, obs_box, pairs, margin, h, tol, band, maxd,
    t_origin, t_dims, t_box, t_goff, grid, t_soff, start, t_poff, tpts,
    spts, cl_c, cl_r, cl_rep, cl_lo, cl_hi, cl_off,
    out_coll, out_aabb, out_clear, out_pair,
):  # pragma: no cover - compiled  # fmt: skip
    n, nb = T.shape[0], T.shape[1]
    npair = pairs.shape[0]
    blo = np.empty((nb, 3))
    bhi = np.empty((nb, 3))
    pdist = np.empty(npair)
    max_cl = 0
    for b in range(nb):
        max_cl = max(max_cl, cl_off[b + 1] - cl_off[b])
    lbk = np.empty(max(max_cl, 1))
    R = np.empty((3, 3))
    tv = np.empty(3)
    for i in range(n):
        # ---- broad phase: world boxes of every body from its hull vertices
        for b in range(nb):
            M = T[i, b]
            for a in range(3):
                r0, r1, r2 = M[a, 0], M[a, 1], M[a, 2]
                lo = np.inf
                hi = -np.inf
                for v in range(hull_off[b], hull_off[b + 1]):
                    x = r0 * hull[v, 0] + r1 * hull[v, 1] + r2 * hull[v, 2]
                    lo = min(lo, x)
                    hi = max(hi, x)
                blo[b, a] = lo + M[a, 3]
                bhi[b, a] = hi + M[a, 3]
        any_aabb = False
        best_box = np.inf
        best_box_p = -1
        for p in range(npair):
            s = pairs[p, 0]
            tb = pairs[p, 2]
            ov = True
            d2 = 0.0
            for a in range(3):
                if tb < 0:
                    olo = obs_box[pairs[p, 1], 0, a]
                    ohi = obs_box[pairs[p, 1], 1, a]
                else:
                    olo = blo[tb, a]
                    ohi = bhi[tb, a]
                if not (olo - margin <= bhi[s, a] and ohi + margin >= blo[s, a]):
                    ov = False
                g = max(olo - bhi[s, a], blo[s, a] - ohi, 0.0)
                d2 += g * g
            pdist[p] = math.sqrt(d2)
            if ov:
                any_aabb = True
            if pdist[p] < best_box:
                best_box = pdist[p]
                best_box_p = p
        out_aabb[i] = any_aabb
        if not precise:
            out_coll[i] = any_aabb
            out_clear[i] = best_box
            out_pair[i, 0] = pairs[best_box_p, 3]
            out_pair[i, 1] = pairs[best_box_p, 4]
            continue
        # ---- precise phase: branch and bound over pairs in order of box distance
        order = np.argsort(pdist)
        c = np.inf
        cp = -1
        for oi in range(npair):
            if early and c < margin:
                break
            p = order[oi]
            if c < band:
                thr = c
            else:
                thr = max(band, min(c, maxd) - tol)
            thr = min(thr, query[i])
            if pdist[p] - 1e-9 >= thr:
                break
            s = pairs[p, 0]
            t = pairs[p, 1]
            tb = pairs[p, 2]
            # transform source body frame -> target frame
            Ms = T[i, s]
            if tb < 0:
                for r in range(3):
                    for k in range(3):
                        R[r, k] = Ms[r, k]
                    tv[r] = Ms[r, 3]
            else:
                Mt = T[i, tb]
                for r in range(3):
                    for k in range(3):
                        R[r, k] = Mt[0, r] * Ms[0, k] + Mt[1, r] * Ms[1, k] + Mt[2, r] * Ms[2, k]
                    tv[r] = (
                        Mt[0, r] * (Ms[0, 3] - Mt[0, 3])
                        + Mt[1, r] * (Ms[1, 3] - Mt[1, 3])
                        + Mt[2, r] * (Ms[2, 3] - Mt[2, 3])
                    )
            k0 = cl_off[s]
            k1 = cl_off[s + 1]
            # pass 1: cluster lower bounds, representative-point upper bounds
            for k in range(k0, k1):
                x = R[0, 0] * cl_c[k, 0] + R[0, 1] * cl_c[k, 1] + R[0, 2] * cl_c[k, 2] + tv[0]
                y = R[1, 0] * cl_c[k, 0] + R[1, 1] * cl_c[k, 1] + R[1, 2] * cl_c[k, 2] + tv[1]
                z = R[2, 0] * cl_c[k, 0] + R[2, 1] * cl_c[k, 1] + R[2, 2] * cl_c[k, 2] + tv[2]
                lb, _ = _bounds_at(x, y, z, t, t_origin, t_dims, t_box, t_goff, grid, h)
                lbk[k - k0] = lb - cl_r[k]
                x = R[0, 0] * cl_rep[k, 0] + R[0, 1] * cl_rep[k, 1] + R[0, 2] * cl_rep[k, 2]
                y = R[1, 0] * cl_rep[k, 0] + R[1, 1] * cl_rep[k, 1] + R[1, 2] * cl_rep[k, 2]
                z = R[2, 0] * cl_rep[k, 0] + R[2, 1] * cl_rep[k, 1] + R[2, 2] * cl_rep[k, 2]
                _, ub = _bounds_at(
                    x + tv[0], y + tv[1], z + tv[2], t, t_origin, t_dims, t_box, t_goff, grid, h
                )
                if ub < c:
                    c = ub
                    cp = p
            # pass 2: points of clusters that may hold the minimum
            for k in range(k0, k1):
                if early and c < margin:
                    break
                if c < band:
                    thr = c
                else:
                    thr = max(band, min(c, maxd) - tol)
                thr = min(thr, query[i])
                if lbk[k - k0] >= thr:
                    continue
                for j in range(cl_lo[k], cl_hi[k]):
                    px, py, pz = spts[j, 0], spts[j, 1], spts[j, 2]
                    x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + tv[0]
                    y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + tv[1]
                    z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + tv[2]
                    lb, ub = _bounds_at(x, y, z, t, t_origin, t_dims, t_box, t_goff, grid, h)
                    if ub < c:
                        c = ub
                        cp = p
                    rad = min(band, c, query[i])
                    if lb < rad:
                        d = _nearest_within(
                            x, y, z, rad, t, t_origin, t_dims, h, t_soff, start, t_poff, tpts
                        )
                        if d < c:
                            c = d
                            cp = p
        out_clear[i] = min(c, maxd)
        out_coll[i] = c < margin
        if cp < 0:
            cp = best_box_p
        out_pair[i, 0] = pairs[cp, 3]
        out_pair[i, 1] = pairs[cp, 4]
