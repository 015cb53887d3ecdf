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
  its points bucketed per grid cell. Each source body carries a binary tree of bounding
  spheres, descended nearest child first. For a point or sphere centre ``q`` with nearest
  node ``g``, ``d(g) - |q - g| <= d(q) <= d(g) + |q - g|`` (distance is 1-Lipschitz),
  which bounds whole spheres from below and points from above. A leaf sphere or a point
  that this bound does not clear gets the best of the same bounds from the 8 nodes around
  it (tighter, as a node on the far side of q from the points loses little) before it is
  opened; points that may still be closer than ``margin + tolerance`` get exact distances
  from the bucketed points.

**Sampled surfaces.** A cloud sampled from a box, cylinder or mesh misses the true surface
between its points. Each cloud may carry its covering ``(linear, planar)``
(``body_covering``, ``obstacle_covering``; from ``PointCloud.box_covering`` and the like):
``planar`` bounds the distance from a surface point to a sample in the same face (or
edge) of a convex part, ``linear`` any other gap (a cylinder's to its inscribed prism, a
mesh's covering radius). Two parts at true distance ``d`` have samples at most
``sqrt(d^2 + P^2) + l`` apart, ``P = hypot(planar_a, planar_b)``, ``l = linear_a +
linear_b`` (from the closest points, step to a sample in the face of one, project it
onto the other, step to a sample there: both steps are perpendicular to the gap), so
``d >= sqrt((point distance - l)^2 - P^2)``. That bound is at least the margin exactly
when the point distance is at least ``margin + inflation_p`` with the constant
``inflation_p = l + sqrt(margin^2 + P^2) - margin``, and above that it grows at
least as fast as the point distance. So pair p's point distance is lowered by
``inflation_p`` everywhere (as a sweep is): the verdicts are sound for the true surfaces,
and every clearance of at least the margin is a lower bound of the true surface
distance, at most ``l + P`` below it (below the margin it ranks contacts but bounds
nothing). Being a constant shift it keeps the clearance 1-Lipschitz in the motion, so
sweeps and :meth:`CollisionModel.motion_deltas` proofs stay valid. Scanned clouds are
their own surface (covering 0).

Guarantees of :meth:`CollisionModel.check` with ``precise=True`` (``d*`` is the minimum
over the checked pairs of the point-to-point distance less the pair's inflation, ``tol`` is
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

from cloudtraj import _threads
from cloudtraj._validate import positive_float
from cloudtraj.errors import InputError
from cloudtraj.geometry.pointcloud import PointCloud

__all__ = ["CollisionModel", "CollisionReport", "inflation"]

_EPS = 1e-6  # m, safety on the grid's rounding (bounds are loosened by this much)
_LEVELS = 255  # grid values are uint8 steps of pad / _LEVELS; _LEVELS means "at least pad"
_LEAF = 16  # at most this many points per leaf of a body's sphere tree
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


def _sphere_tree(
    pts: NDArray[np.float64], leaf: int
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """Binary tree of bounding spheres over a point set, by recursive median cuts along the
    longest box side.

    Returns the permutation of the points (each node's points are contiguous), the node
    spheres (m, 4) = (centre, radius), and the node table (m, 4) int64 =
    (first point, end point, left child, right child), children -1 at leaves (at most
    ``leaf`` points). Node 0 is the root; a radius bounds the distance from its centre to
    every point of the node (rounded up).
    """
    order = np.arange(len(pts))
    spheres: list[tuple[float, float, float, float]] = []
    table: list[list[int]] = []
    stack = [(0, len(pts), -1, 0)]  # (lo, hi, parent, side)
    while stack:
        lo, hi, parent, side = stack.pop()
        node = len(table)
        if parent >= 0:
            table[parent][2 + side] = node
        idx = order[lo:hi]
        sub = pts[idx]
        c = 0.5 * (sub.min(axis=0) + sub.max(axis=0))
        r = float(np.sqrt(((sub - c) ** 2).sum(axis=1).max())) * (1 + 1e-9) + 1e-9
        spheres.append((float(c[0]), float(c[1]), float(c[2]), r))
        table.append([lo, hi, -1, -1])
        if hi - lo > leaf:
            axis = int(np.argmax(sub.max(axis=0) - sub.min(axis=0)))
            order[lo:hi] = idx[np.argsort(sub[:, axis], kind="stable")]
            mid = lo + (hi - lo) // 2
            stack.append((mid, hi, node, 1))
            stack.append((lo, mid, node, 0))
    return order, np.array(spheres).reshape(-1, 4), np.array(table, dtype=np.int64).reshape(-1, 4)


def _grid_frame(
    pts: NDArray[np.float64], h: float, pad: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Origin (3,) m and node counts (3,) of a target's grid: its box grown by ``pad``."""
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    origin = lo - pad
    dims = np.ceil((hi + pad - origin) / h).astype(np.int64) + 1
    return origin, dims


#: bytes per grid node kept by a target (the uint8 grid; the buckets cost 4 bytes a column)
GRID_BYTES_PER_NODE = 1
_MAX_GRID_ENV = "CLOUDTRAJ_MAX_GRID_BYTES"


def max_grid_bytes() -> int:
    """The bound on the distance grids' memory, bytes: ``CLOUDTRAJ_MAX_GRID_BYTES`` if set,
    else a quarter of the machine's physical memory (``os.sysconf``; 4 GiB if unknown)."""
    env = os.environ.get(_MAX_GRID_ENV, "").strip()
    if env:
        try:
            v = int(float(env))
        except ValueError:
            raise InputError(
                f"{_MAX_GRID_ENV} must be a number of bytes", field=_MAX_GRID_ENV, value=env
            ) from None
        if v <= 0:
            raise InputError(f"{_MAX_GRID_ENV} must be > 0 bytes", field=_MAX_GRID_ENV, value=env)
        return v
    try:
        total = int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        total = 16 << 30
    return max(total // 4, 1)


def _check_grid_memory(clouds: Sequence[NDArray[np.float64]], h: float, pad: float) -> None:
    """Refuse, before allocating, grids whose memory would exceed :func:`max_grid_bytes`."""
    nodes = columns = 0
    for pts in clouds:
        _, dims = _grid_frame(pts, h, pad)
        nodes += int(np.prod(dims.astype(object)))
        columns += int(dims[0]) * int(dims[1])
    need = nodes * GRID_BYTES_PER_NODE + 4 * columns
    bound = max_grid_bytes()
    if need > bound:
        whence = (
            f"set by {_MAX_GRID_ENV}"
            if os.environ.get(_MAX_GRID_ENV, "").strip()
            else "a quarter of the machine's memory"
        )
        raise InputError(
            f"the distance grids at resolution {h:g} m would hold {nodes:,} nodes, "
            f"{need:,} bytes ({need / 2**30:.2f} GiB), over the bound of {bound:,} bytes "
            f"({bound / 2**30:.2f} GiB, {whence}); coarsen collision.resolution (or "
            f"collision.spacing), or raise the bound with the environment variable "
            f"{_MAX_GRID_ENV} (bytes)",
            field="collision.resolution",
            value=h,
        )


class _Target:
    """Distance grid and bucketed points of one point set in its own frame."""

    def __init__(self, pts: NDArray[np.float64], h: float, pad: float) -> None:
        pts = np.ascontiguousarray(pts, dtype=np.float64)
        self.box = np.stack([pts.min(axis=0), pts.max(axis=0)])
        origin, dims = _grid_frame(pts, h, pad)
        self.origin = origin
        self.dims = dims
        n = int(np.prod(dims))
        grid = np.empty(n, dtype=np.uint8)
        _distance_grid(pts, origin, dims, h, pad, _LEVELS, grid)
        self.grid = grid
        self.points, self.start = _buckets(pts, origin, dims, h)


def _buckets(
    pts: NDArray[np.float64], origin: NDArray[np.float64], dims: NDArray[np.int64], h: float
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """The points bucketed by their nearest node, in node order, (n, 4): x, y, z and the z
    index of the node (as a float); and ``start`` (nx * ny + 1,) int32: column (ix, iy)
    holds points start[c]..start[c + 1], c = ix * ny + iy, in z order of their node (4
    bytes a column rather than a node: the kernel finds a z range within a column by the
    points' z index)."""
    flat = _bucket_of(pts, origin, dims, h)
    srt = np.argsort(flat, kind="stable")
    nz = int(dims[2])
    points = np.ascontiguousarray(np.c_[pts[srt], (flat[srt] % nz).astype(np.float64)])
    ncol = int(dims[0] * dims[1])
    start = np.zeros(ncol + 1, dtype=np.int32)
    np.cumsum(np.bincount(flat // nz, minlength=ncol), out=start[1:])
    return points, start


def _bucket_of(
    pts: NDArray[np.float64], origin: NDArray[np.float64], dims: NDArray[np.int64], h: float
) -> NDArray[np.int64]:
    """Flat index (n,) of the grid node nearest each point (its bucket)."""
    cell = np.floor((pts - origin) / h + 0.5).astype(np.int64)
    return (cell[:, 0] * int(dims[1]) + cell[:, 1]) * int(dims[2]) + cell[:, 2]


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
        padding (memory ~ (box + 2 * max_distance)^3 / resolution^3 bytes per target).
    body_covering, obstacle_covering : sequence of (float, float), m, optional
        Per body / obstacle, ``(linear, planar)``: how far its true surface may lie from
        its points (see the module docstring, "Sampled surfaces"); default 0 (the points
        are the surface). Sets :attr:`pair_inflation`.

    Notes
    -----
    The distance grids are built exactly (the values a KD-tree query per node gives) by a
    separable lower-envelope pass whose work grows with the points times
    ``(2 * pad / resolution)^2``: about 1 s at 2 cm and 8 s at 1 cm on one core for the
    demo cell. Grids of more than :func:`max_grid_bytes` (1 byte a node) are refused before
    anything is allocated. :attr:`memory` gives the bytes held; the model is then reused
    for any number of queries, and :func:`cloudtraj.geometry.cache.cached_collision_model`
    stores it on disk.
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
        body_covering: Sequence[tuple[float, float]] | None = None,
        obstacle_covering: Sequence[tuple[float, float]] | None = None,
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
        lo_hi = np.stack([c.bounds for _, c in bods])  # (nb, 2, 3) in the body frames
        self._local_box = np.ascontiguousarray(
            np.stack([0.5 * (lo_hi[:, 0] + lo_hi[:, 1]), 0.5 * (lo_hi[:, 1] - lo_hi[:, 0])], 1)
        )  # (nb, [centre, half extent], 3)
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
        cov_b = _covering(body_covering, nb, "body_covering")
        cov_o = _covering(obstacle_covering, no, "obstacle_covering")
        infl = []
        for a, code in self._pairs[:, 3:5]:
            other = cov_o[code] if code < no else cov_b[code - no]
            mine = cov_b[a]
            infl.append(inflation(mine, other, margin_f))
        #: (P,) float, m: what each checked pair's point distance is lowered by (see the
        #: module docstring, "Sampled surfaces"), in :attr:`checked_pairs` order
        self.pair_inflation = np.ascontiguousarray(infl, dtype=np.float64).reshape(-1)
        self.pair_inflation.setflags(write=False)
        # relative motions: one per distinct (source, target body); obstacle pairs share
        # their source body's motion in the world
        keys, which = np.unique(self._pairs[:, [0, 2]], axis=0, return_inverse=True)
        self._motions = np.ascontiguousarray(keys.reshape(-1, 2))
        #: (P,) int: the relative motion of each checked pair (see :meth:`pair_steps`)
        self.pair_motion = np.ascontiguousarray(which.ravel().astype(np.int64))

        _check_grid_memory(tgt_clouds, h, pad)
        targets = [_Target(p, h, pad) for p in tgt_clouds]
        nt = len(targets)
        self._t_origin = np.array([t.origin for t in targets]).reshape(nt, 3)
        self._t_dims = np.array([t.dims for t in targets], dtype=np.int64).reshape(nt, 3)
        self._t_box = np.array([t.box for t in targets]).reshape(nt, 2, 3)
        gsz = [len(t.grid) for t in targets]
        self._t_goff = np.cumsum([0] + gsz).astype(np.int64)
        self._grid = np.concatenate([t.grid for t in targets]) if nt else np.zeros(0, np.uint8)
        self._t_soff = np.cumsum([0] + [len(t.start) for t in targets]).astype(np.int64)
        self._start = np.concatenate([t.start for t in targets]) if nt else np.zeros(0, np.int32)
        self._t_poff = np.cumsum([0] + [len(t.points) for t in targets]).astype(np.int64)
        self._tpts = np.concatenate([t.points for t in targets]) if nt else np.zeros((0, 4))

        # --- sources: a sphere tree over the points of every source body
        src_bodies = sorted({int(p[0]) for p in pairs})
        pts_all: list[NDArray[np.float64]] = []
        spheres: list[NDArray[np.float64]] = []
        tables: list[NDArray[np.int64]] = []
        root = np.full(nb, -1, dtype=np.int64)
        n_pts = n_nodes = 0
        for b in src_bodies:
            perm, sph, tab = _sphere_tree(bods[b][1].points, _LEAF)
            pts_all.append(bods[b][1].points[perm])
            tab = tab.copy()
            tab[:, :2] += n_pts
            tab[:, 2:] = np.where(tab[:, 2:] >= 0, tab[:, 2:] + n_nodes, -1)
            spheres.append(sph)
            tables.append(tab)
            root[b] = n_nodes
            n_pts += len(perm)
            n_nodes += len(tab)
        self._spts = np.concatenate(pts_all) if pts_all else np.zeros((0, 3))
        self._nd_sph = np.concatenate(spheres) if spheres else np.zeros((0, 4))
        self._nd_tab = np.concatenate(tables) if tables else np.zeros((0, 4), np.int64)
        self._root = root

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
    def memory(self) -> dict[str, int]:
        """Bytes held by the model, by part: ``grids`` (the uint8 distance grids),
        ``buckets`` (the per-node bucket starts and the bucketed target points), ``trees``
        (the source bodies' points and sphere trees) and ``other`` (hulls, boxes, pairs)."""
        parts = {
            "grids": ("_grid",),
            "buckets": ("_start", "_tpts"),
            "trees": ("_spts", "_nd_sph", "_nd_tab"),
        }
        out = {k: sum(int(getattr(self, a).nbytes) for a in v) for k, v in parts.items()}
        named = {a for v in parts.values() for a in v}
        out["other"] = sum(
            int(v.nbytes)
            for k, v in vars(self).items()
            if isinstance(v, np.ndarray) and k not in named
        )
        return out

    @property
    def memory_bytes(self) -> int:
        """Total bytes of the model's arrays (see :attr:`memory`)."""
        return sum(self.memory.values())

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

    def _poses(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Validated, C-contiguous (N, B, 4, 4) poses."""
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
        return T

    def pair_steps(
        self, poses: ArrayLike, validate: bool = True, per_motion: bool = False
    ) -> NDArray[np.float64]:
        """How far each checked pair's bodies move relative to each other between
        consecutive configurations.

        Parameters
        ----------
        poses : (N, B, 4, 4) array_like of float
            As in :meth:`check`, consecutive along a motion.
        validate : bool
            As in :meth:`check`.
        per_motion : bool
            Return one column per relative motion (N - 1, M) instead of per pair; pair p's
            column is ``pair_motion[p]`` (pairs of one body against obstacles share one).

        Returns
        -------
        (N - 1, P) float, m
            For step k and checked pair p (source body a, target b; :attr:`checked_pairs`
            order): an upper bound of ``|M_{k+1} x - M_k x|`` over the points x of a, where
            M is a's pose in b's frame (the world frame for an obstacle). It is
            ``|M_{k+1} c - M_k c| + r * ||R_{k+1} - R_k||_2`` with (c, r) a sphere around
            a's points (the root of its sphere tree); the norm is ``2 sin(theta / 2)`` for
            the relative turn theta, computed as the Frobenius norm over sqrt(2).
            Half of a step, as ``sweep`` of :meth:`check` at both of its ends, keeps a
            point moving along the chord between its two positions clear (distance is
            1-Lipschitz); for a curved motion the chord is an approximation that improves
            as the steps shrink.
        """
        T = self._poses(poses) if validate else np.ascontiguousarray(poses, dtype=np.float64)
        out = np.zeros((max(T.shape[0] - 1, 0), len(self._motions)))
        if len(out) and len(self._motions):
            _pair_steps(T, self._motions, self._nd_sph, self._root, out)
        return out if per_motion else out[:, self.pair_motion]

    def motion_deltas(
        self,
        reference: ArrayLike,
        poses: ArrayLike,
        reference_rows: ArrayLike,
        validate: bool = True,
        per_motion: bool = False,
        rows: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """How far each checked pair's bodies are moved, relative to each other, between
        configurations of two motions.

        Parameters
        ----------
        reference : (K, B, 4, 4) array_like of float
            Poses as in :meth:`check`: the configurations of one motion.
        poses : (N, B, 4, 4) array_like of float
            Poses of others.
        reference_rows : (R,) int array_like
            The reference configuration each compared configuration is compared with (any
            pairing is allowed: the bound is of the two configurations compared).
        validate, per_motion : bool
            As in :meth:`pair_steps`.
        rows : (R,) int array_like, optional
            The configurations of ``poses`` compared (in place, as ``rows`` of
            :meth:`check`); default all N (then R = N).

        Returns
        -------
        (R, P) float, m (or (R, M) per motion)
            The bound of :meth:`pair_steps` between configuration ``rows[i]`` and reference
            configuration ``reference_rows[i]`` instead of between consecutive ones: with
            the swept clearances ``L`` of the reference, a pair is at least ``L - delta``
            apart in the other configuration (distance is 1-Lipschitz), which proves it
            clear without a check.
        """
        if validate:
            A, T = self._poses(reference), self._poses(poses)
        else:
            A = np.ascontiguousarray(reference, dtype=np.float64)
            T = np.ascontiguousarray(poses, dtype=np.float64)
        if A.shape[1:] != T.shape[1:]:
            raise InputError(f"reference {A.shape} and poses {T.shape} differ in bodies")
        if rows is None:
            idx = np.arange(len(T), dtype=np.int64)
        else:
            idx = np.ascontiguousarray(np.asarray(rows), dtype=np.int64).ravel()
            if len(idx) and not (0 <= idx.min() and idx.max() < len(T)):
                raise InputError(f"rows must lie in 0..{len(T) - 1}", field="rows")
        ref = np.ascontiguousarray(np.asarray(reference_rows), dtype=np.int64).ravel()
        if ref.shape != idx.shape or (len(ref) and not 0 <= ref.min() <= ref.max() < len(A)):
            raise InputError(
                f"reference_rows must pair each of the {len(idx)} compared configurations "
                f"with one of 0..{len(A) - 1}",
                field="reference_rows",
            )
        out = np.zeros((len(idx), len(self._motions)))
        if len(out) and len(self._motions):
            _pair_deltas(A, ref, T, idx, self._motions, self._nd_sph, self._root, out)
        return out if per_motion else out[:, self.pair_motion]

    def check(
        self,
        poses: ArrayLike,
        precise: bool = True,
        exact: bool = True,
        at_least: ArrayLike | None = None,
        sweep: ArrayLike | None = None,
        validate: bool = True,
        exact_boxes: bool = True,
        sweep_per_motion: bool = False,
        rows: ArrayLike | None = None,
    ) -> CollisionReport:
        """Check N configurations (or the ``rows`` of them).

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
            needed: tree nodes and points provably farther are skipped. ``clearance_m`` stays
            exact (as documented) where it is below ``at_least``; elsewhere it is an upper
            bound that is >= ``at_least``. ``collision`` is unchanged.
        sweep : (N, P) float >= 0, m, optional
            Per configuration and checked pair (in :attr:`checked_pairs` order), a distance
            subtracted from that pair's distance: every quantity of the report then refers
            to the *swept* distance ``min over pairs of (d_p - sweep_p)`` instead of ``d*``
            (``collision`` is ``swept < margin``, the boxes of eq. 6.6 grow by
            ``margin + sweep_p``). With :meth:`pair_steps` it makes one check of a sample
            valid for the motion around it. Default 0.
        sweep_per_motion : bool
            ``sweep`` is (N, M), one column per relative motion, as
            ``pair_steps(..., per_motion=True)``.
        validate : bool
            With False, ``poses`` are taken as rigid transforms and ``sweep`` as finite
            and >= 0 without the tests (for poses straight from ``Robot.link_frames`` and
            sweeps from :meth:`pair_steps`; the caller vouches for them).
        exact_boxes : bool
            With False (``precise=True`` only), the broad phase bounds each body by the
            world box of its box in its own frame instead of its exact world box: a
            superset, so nothing but ``aabb_collision`` changes (it then reports that
            looser test, True wherever eq. 6.6 is), at a fraction of the cost.
        rows : (R,) int array_like, optional
            Check only these configurations, in this order (without copying them out of
            ``poses`` and ``sweep``, which keep their N rows); ``at_least`` and the report
            then have R entries.

        Returns
        -------
        CollisionReport
        """
        T = self._poses(poses) if validate else np.ascontiguousarray(poses, dtype=np.float64)
        n_all = T.shape[0]
        if rows is None:
            idx = np.arange(n_all, dtype=np.int64)
        else:
            idx = np.ascontiguousarray(np.asarray(rows), dtype=np.int64).ravel()
            if len(idx) and not (0 <= idx.min() and idx.max() < n_all):
                raise InputError(f"rows must lie in 0..{n_all - 1}", field="rows")
        n = len(idx)
        if at_least is None:
            query = np.full(n, np.inf)
        else:
            query = np.ascontiguousarray(np.broadcast_to(np.asarray(at_least, float), (n,)))
            if np.any(~(query >= self.margin)):
                raise InputError("at_least must be >= the margin everywhere", field="at_least")
        boxes = bool(exact_boxes) or not precise
        npair = len(self._pairs)
        sw_col = self.pair_motion if sweep_per_motion else np.arange(npair, dtype=np.int64)
        if sweep is None:
            sw, sw_row = np.zeros((1, max(npair, 1))), 0
            sw_col = np.zeros(npair, dtype=np.int64)
        else:
            sw = np.ascontiguousarray(np.asarray(sweep, dtype=np.float64))
            ncol, what = (
                (len(self._motions), "n_motions") if sweep_per_motion else (npair, "n_pairs")
            )
            if sw.shape != (n_all, ncol):
                raise InputError(
                    f"sweep must have shape (N, {what}) = ({n_all}, {ncol}), got {sw.shape}",
                    field="sweep",
                )
            if validate and not (np.all(sw >= 0) and np.all(np.isfinite(sw))):
                raise InputError("sweep must be finite and >= 0 (m)", field="sweep")
            sw_row = 1
        coll = np.zeros(n, dtype=np.bool_)
        aabb = np.zeros(n, dtype=np.bool_)
        clear = np.full(n, np.inf)
        pair = np.full((n, 2), -1, dtype=np.int64)
        if len(self._pairs):
            args = (
                bool(precise), not bool(exact), self._hull, self._hull_off, self._obs_box,
                self._pairs, self.pair_inflation, self.margin, self.resolution,
                self.tolerance, self.exact_band,
                self.max_distance,
                self._t_origin, self._t_dims, self._t_box, self._t_goff, self._grid,
                self._t_soff, self._start, self._t_poff, self._tpts,
                self._spts, self._nd_sph, self._nd_tab, self._root,
            )  # fmt: skip
            threads = _threads.threads()
            if threads > 1 and n >= 4096:
                # The kernel releases the GIL; configurations are independent, so chunks
                # run on several cores and give the same bits as one call.
                from concurrent.futures import ThreadPoolExecutor

                cuts = np.linspace(0, n, threads + 1).astype(np.int64)
                with ThreadPoolExecutor(threads) as pool:
                    futs = [
                        pool.submit(
                            _kernel,
                            T,
                            idx[a:b],
                            query[a:b],
                            sw,
                            sw_row,
                            sw_col,
                            boxes,
                            self._local_box,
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
                _kernel(
                    T,
                    idx,
                    query,
                    sw,
                    sw_row,
                    sw_col,
                    boxes,
                    self._local_box,
                    *args,
                    coll,
                    aabb,
                    clear,
                    pair,
                )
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


_positive = positive_float


def inflation(cover_a: tuple[float, float], cover_b: tuple[float, float], margin: float) -> float:
    """What a pair's point distance is lowered by, m, for the coverings ``(linear,
    planar)`` of its two clouds and the margin (see the module docstring, "Sampled
    surfaces"): ``l + sqrt(margin^2 + P^2) - margin``."""
    lin = cover_a[0] + cover_b[0]
    return lin + math.hypot(margin, cover_a[1], cover_b[1]) - margin


def _covering(items: Any, n: int, what: str) -> list[tuple[float, float]]:
    """Validated (linear, planar) covering radii, m, one per cloud (default zeros)."""
    if items is None:
        return [(0.0, 0.0)] * n
    arr = np.asarray(items, dtype=np.float64)
    if arr.shape != (n, 2) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(
            f"{what} must be {n} pairs (linear, planar) of finite radii >= 0 (m)",
            field=what,
            value=arr.shape,
        )
    return [(float(a), float(b)) for a, b in arr]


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
def _pair_steps(T, keys, nd_sph, root, out):  # pragma: no cover - compiled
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
def _pair_deltas(Ta, ra, Tb, rows, keys, nd_sph, root, out):  # pragma: no cover - compiled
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
    return lb, (dg + qt + e + 1e-6) if v < 255 else np.inf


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


@numba.njit(cache=True, nogil=True)
def _kernel(
    T, rows, query, sweep, sw_row, sw_col, exact_boxes, local_box,
    precise, early, hull, hull_off, obs_box, pairs, infl, margin, h, tol, band, maxd,
    t_origin, t_dims, t_box, t_goff, grid, t_soff, start, t_poff, tpts,
    spts, nd_sph, nd_tab, root,
    out_coll, out_aabb, out_clear, out_pair,
):  # pragma: no cover - compiled  # fmt: skip
    n, nb = len(rows), T.shape[1]
    npair = pairs.shape[0]
    blo = np.empty((nb, 3))
    bhi = np.empty((nb, 3))
    pdist = np.empty(npair)
    order = np.empty(npair, np.int64)
    qt = (max(maxd, band) + 2 * h) / 255  # the grid's step (pad / _LEVELS, see _Target)
    stk = np.empty(128, np.int64)  # tree depth is about log2(points / leaf) + 1
    stk_lb = np.empty(128)
    R = np.empty((3, 3))
    tv = np.empty(3)
    for i in range(n):
        ti = rows[i]  # configuration ti of T (and row ti of sweep) -> report entry i
        # ---- broad phase: world boxes of every body from its hull vertices (exact, eq.
        # 6.6), or from its box in its own frame (a superset, 8 times cheaper or more)
        for b in range(nb):
            M = T[ti, b]
            if not exact_boxes:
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
            sw = sweep[ti * sw_row, sw_col[p]] + infl[p]
            grow = margin + sw
            ov = True
            d2 = 0.0
            for a in range(3):
                if tb < 0:
                    olo = obs_box[pairs[p, 1], 0, a]
                    ohi = obs_box[pairs[p, 1], 1, a]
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
            out_pair[i, 0] = pairs[best_box_p, 3]
            out_pair[i, 1] = pairs[best_box_p, 4]
            continue
        # ---- precise phase: branch and bound over pairs in order of box distance
        # only pairs that the first threshold admits, sorted by insertion (few of them)
        thr0 = min(max(band, maxd - tol), query[i])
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
            sw = sweep[ti * sw_row, sw_col[p]] + infl[p]
            # transform source body frame -> target frame
            Ms = T[ti, s]
            if tb < 0:
                for r in range(3):
                    for k in range(3):
                        R[r, k] = Ms[r, k]
                    tv[r] = Ms[r, 3]
            else:
                Mt = T[ti, tb]
                for r in range(3):
                    for k in range(3):
                        R[r, k] = Mt[0, r] * Ms[0, k] + Mt[1, r] * Ms[1, k] + Mt[2, r] * Ms[2, k]
                    tv[r] = (
                        Mt[0, r] * (Ms[0, 3] - Mt[0, 3])
                        + Mt[1, r] * (Ms[1, 3] - Mt[1, 3])
                        + Mt[2, r] * (Ms[2, 3] - Mt[2, 3])
                    )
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
                if c < band:
                    thr = c
                else:
                    thr = max(band, min(c, maxd) - tol)
                thr = min(thr, query[i])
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
                    rad = min(band, c, query[i])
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
        out_pair[i, 0] = pairs[cp, 3]
        out_pair[i, 1] = pairs[cp, 4]


@numba.njit(cache=True, nogil=True)
def _distance_grid(pts, origin, dims, h, pad, levels, grid):  # pragma: no cover - compiled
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
