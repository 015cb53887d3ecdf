"""Segmenting a voxelized scan: outliers, the floor, the robot, walls, then objects.

Every step works on the occupied voxels of :class:`~cloudtraj.scan.read.VoxelGrid`, in the
cell frame (the robot's base frame), and labels each voxel with its fate, in this order:

1. statistical outliers are set apart and counted (kept as obstacles with
   ``keep_outliers``);
2. the floor plane is found (RANSAC on the voxels), and the robot's voxels inside its
   padded bodies at the scan configuration are removed;
3. the walls, fences and panels, large vertical planes among the voxels standing above
   the floor (:mod:`cloudtraj.scan.planes`), each become an object of their own before
   any clustering, so that a machine a few centimetres from a fence stays apart;
4. the floor is decided point by point in the voxels near it (a second pass over their
   points): the plane refitted on the points, the noise from its own residuals; a point
   within the floor tolerance is floor unless it stands at the foot of a standing
   surface (:class:`FloorPoints`). A voxel of floor and object points stays an object's;
5. what is left is clustered by single linkage at ``gap``: machines ``M1``, ``M2``, ... by
   size; small clusters are floor (thin sheets on it), outliers (scattered noise) or
   gathered into one ``clutter`` object, never dropped.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import InputError, printable
from cloudtraj.scan.planes import Wall, find_walls, in_slab
from cloudtraj.scan.read import VoxelGrid, _pack, _unpack

if TYPE_CHECKING:  # pragma: no cover
    from cloudtraj.robot.model import Robot

__all__ = ["FLOOR", "OUTLIER", "ROBOT", "ScanObject", "ScanOptions", "Segmentation", "segment"]

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: voxel labels below 0: the removed kinds (objects are labelled 0, 1, ...)
FLOOR, ROBOT, OUTLIER = -1, -2, -3
_KIND = {FLOOR: "floor", ROBOT: "robot", OUTLIER: "outlier"}


@dataclass(frozen=True, kw_only=True)
class ScanOptions:
    """The parameters of :func:`segment`, all lengths in metres.

    voxel : the voxel edge of the down-sampling (default: half the cell spacing).
    outlier_neighbours, outlier_std : the statistical filter: a voxel whose mean distance
        to its ``outlier_neighbours`` nearest voxels exceeds the mean of that distance by
        ``outlier_std`` standard deviations is an outlier; so is a voxel that touches no
        other (of its 26 neighbours), and, where the median voxel holds 3 points or more, a
        voxel of a single point touching one other at most, or lying off the plane of its
        10 nearest voxels by more than three times their spread and half a voxel.
    keep_outliers : keep the outliers as obstacles (they join the clusters).
    floor_tolerance : a point within this distance of the floor plane (or below it) is
        floor, unless it stands at the foot of a standing surface (see ``foot_sigmas``).
    floor_noise_sigmas : the floor's noise, in standard deviations of the floor points'
        distances to the plane (1.4826 MAD): a point higher above the plane is above the
        noise (at most ``floor_tolerance``).
    foot_sigmas : a point near the floor is a standing surface's foot, and kept, when a
        point above the noise in the column of a voxel standing on the floor lies within
        this many standard deviations of it horizontally (at least 2 mm).
    floor_z : the floor height, m, when known; None finds it by RANSAC.
    floor_max_tilt_deg : the largest angle between the floor's normal and the cell's z.
    ransac_iterations, seed : of the plane search (deterministic for a seed).
    robot_padding : the robot's own voxels within this distance of its bodies (and of
        the tool's) at the scan configuration are removed.
    gap : voxels closer than this belong to one object (single linkage, exact; at least
        3.5 voxels).
    min_object_voxels : smaller clusters are gathered into the ``clutter`` object, but
        for those that are thin sheets on the floor (their top within twice the floor
        tolerance: floor) and those of fewer than ``clutter_min_voxels`` voxels or
        ``clutter_min_points`` points (scattered noise: outliers).
    walls : find the vertical planes (walls, fences, panels) before the machines
        (:mod:`cloudtraj.scan.planes`), each its own object.
    plane_tolerance : a voxel within this distance of a plane is on it.
    plane_min_length, plane_min_height : the least extent along and up a wall face.
    plane_max_thickness : faces closer than this, parallel and overlapping, are one wall.
    plane_max_tilt_deg : the largest angle between a wall face's normal and the horizontal.
    plane_gap : a wall face is connected on a grid of this edge.
    plane_iterations : RANSAC tries per plane.
    wall_min_height : a wall object this high above the floor is ``wall_<k>``, a lower one
        ``fence_<k>``.
    """

    voxel: float = 0.015
    outlier_neighbours: int = 8
    outlier_std: float = 3.0
    keep_outliers: bool = False
    floor_tolerance: float = 0.02
    floor_z: float | None = None
    floor_max_tilt_deg: float = 10.0
    ransac_iterations: int = 200
    seed: int = 0
    robot_padding: float = 0.05
    gap: float = 0.15
    min_object_voxels: int = 30
    floor_noise_sigmas: float = 4.0
    foot_sigmas: float = 6.0
    clutter_min_voxels: int = 3
    clutter_min_points: int = 10
    walls: bool = True
    plane_tolerance: float = 0.01
    plane_min_length: float = 2.0
    plane_min_height: float = 1.5
    plane_max_thickness: float = 0.3
    plane_max_tilt_deg: float = 15.0
    plane_gap: float = 0.1
    plane_iterations: int = 200
    wall_min_height: float = 2.5

    def __post_init__(self) -> None:
        for name in (
            "voxel", "floor_tolerance", "gap", "outlier_std", "floor_noise_sigmas",
            "foot_sigmas", "plane_tolerance", "plane_min_length", "plane_min_height",
            "plane_max_thickness", "plane_max_tilt_deg", "plane_gap", "wall_min_height",
        ):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError("must be a positive finite number", field=name, value=v)
        if not (math.isfinite(self.robot_padding) and self.robot_padding >= 0):
            raise InputError("must be >= 0 m", field="robot_padding", value=self.robot_padding)
        if self.gap < 3.5 * self.voxel:
            raise InputError(
                f"must be at least 3.5 voxels ({3.5 * self.voxel:.4g} m): neighbouring voxels "
                "of one surface must lie within the gap",
                field="gap",
                value=self.gap,
            )
        if self.floor_z is not None and not math.isfinite(self.floor_z):
            raise InputError("must be a finite height, m", field="floor_z", value=self.floor_z)
        for name, lo in (
            ("outlier_neighbours", 1), ("ransac_iterations", 1), ("plane_iterations", 1),
            ("clutter_min_voxels", 1), ("clutter_min_points", 1),
        ):  # fmt: skip
            if int(getattr(self, name)) < lo:
                raise InputError(f"must be >= {lo}", field=name, value=getattr(self, name))


@dataclass(frozen=True)
class ScanObject:
    """One object found in the scan.

    name : str — ``M1``, ``M2``, ... by size (most voxels first), ``wall_<k>`` or
        ``fence_<k>`` (see :mod:`cloudtraj.scan.planes`), or ``clutter``.
    voxels : (k,) int64 — indices into the grid's voxels.
    lo, hi : (3,) float, m — bounding box of its voxels' centroids (the scanned surface;
        of a voxel near the floor, the centroid of its points that are not floor).
    n_points : int — its scan points (those of its voxels that are not floor).
    parts : of ``clutter``, each small cluster's (lo (3,), hi (3,), points).
    """

    name: str
    voxels: NDArray[np.int64]
    lo: F64
    hi: F64
    n_points: int
    parts: tuple[tuple[F64, F64, int], ...] = ()

    @property
    def is_wall(self) -> bool:
        """A wall or fence found as a vertical plane."""
        return self.name.startswith(("wall_", "fence_")) and self.name.split("_")[-1].isdigit()


#: a second pass over the scan: the points of some voxels (sorted indices into the grid),
#: all within ``h`` m above the plane (4,) (or below it), as (points (m, 3) m, their
#: voxels (m,)); see :func:`cloudtraj.scan.read.read_points_in` (its ``below``)
PointSource = Callable[[NDArray[np.int64], F64, float], tuple[F64, NDArray[np.int64]]]

#: the layer above the floor's noise whose points mark the feet of standing surfaces, m
_ANCHOR_LAYER = 0.05
#: the least noise taken (a noise-free scan), m, and the least foot radius, m
_MIN_NOISE = 2e-4
_MIN_FOOT_RADIUS = 0.002


@dataclass(frozen=True)
class FloorPoints:
    """The floor decided point by point in the voxels near the floor plane.

    plane : (4,) float — the floor ``n . x + d = 0``, refitted on the points near it.
    sigma : m — the scan's noise: 1.4826 MAD of those points' distances to the plane.
    tolerance : m — a point within it above the plane, or below the plane, may be floor.
    above : m — a point higher than this above the plane is above the floor's noise.
    radius : m — a point is at a foot when an anchor lies within this, horizontally.
    voxels : (k,) int64, sorted — the grid voxels whose points were decided one by one.
    anchors : (a, 2) float, m — x, y of the anchors: points above the noise (by up to
        5 cm) in the columns of the voxels standing on the floor (walls apart).
    """

    plane: F64
    sigma: float
    tolerance: float
    above: float
    radius: float
    voxels: NDArray[np.int64]
    anchors: F64

    def is_floor(self, points: F64) -> NDArray[np.bool_]:
        """(N,) whether each of ``points`` (N, 3), m, in the voxels decided, is floor:
        within the tolerance above the plane (or below it) and not at a foot (an anchor
        within ``radius`` horizontally, the point no lower than the noise below)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d = pts @ self.plane[:3] + self.plane[3]
        out = d <= self.tolerance
        cand = np.flatnonzero(out & (d >= -self.above))
        if len(self.anchors) and len(cand):
            from scipy.spatial import cKDTree

            dist, _ = cKDTree(self.anchors).query(pts[cand, :2], distance_upper_bound=self.radius)
            out[cand[dist <= self.radius]] = False
        return out


@dataclass(frozen=True)
class Step:
    """One step of the segmentation: what it removed (or set apart) and why."""

    name: str
    voxels: int
    points: int
    why: str


@dataclass(frozen=True)
class Segmentation:
    """The result of :func:`segment`.

    grid : the voxel grid (cell frame).
    labels : (V,) int64 — per voxel, the index of its object in ``objects`` or a removed
        kind: :data:`FLOOR`, :data:`ROBOT`, :data:`OUTLIER` (an outlier kept as an obstacle
        carries its object's index).
    objects : list of ScanObject, the ``clutter`` object last when there is one.
    floor : (4,) float — the floor plane ``n . x + d = 0`` (unit normal up).
    steps : list of Step, in order.
    floor_points : the per-point floor rule of the voxels near the floor (a voxel of
        floor and object points carries its object's label; :meth:`fate` applies the rule).
    counts : (V,) int64 — per voxel, its points that are not floor.
    """

    grid: VoxelGrid
    labels: NDArray[np.int64]
    objects: list[ScanObject]
    floor: F64
    steps: list[Step] = field(default_factory=list)
    floor_points: FloorPoints | None = None
    counts: NDArray[np.int64] | None = None

    def removed(self, kind: int) -> NDArray[np.int64]:
        """Indices of the voxels of one removed kind (FLOOR, ROBOT, OUTLIER)."""
        return np.flatnonzero(self.labels == kind)

    def fate(self, points: F64) -> NDArray[np.int64]:
        """(N,) int64 — the label of the voxel of each of ``points`` (N, 3), m, cell frame;
        -9 where the point falls in no scanned voxel. A point of a voxel near the floor
        is :data:`FLOOR` where the per-point rule says so (:class:`FloorPoints`)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        i = self.grid.index_of(pts)
        lab = np.where(i >= 0, self.labels[np.maximum(i, 0)], -9)
        fp = self.floor_points
        if fp is not None and len(fp.voxels):
            at = np.minimum(np.searchsorted(fp.voxels, i), len(fp.voxels) - 1)
            sel = np.flatnonzero((i >= 0) & (fp.voxels[at] == i) & (lab >= 0))
            lab[sel[fp.is_floor(pts[sel])]] = FLOOR
        return lab


def segment(
    grid: VoxelGrid,
    *,
    robot: Robot | None = None,
    q_scan: F64 | None = None,
    tool_points: F64 | None = None,
    tool_covering: float = 0.0,
    options: ScanOptions | None = None,
    points: PointSource | None = None,
) -> Segmentation:
    """Segment a voxelized scan (cell frame: the robot base at the origin, z up).

    Parameters
    ----------
    grid : VoxelGrid
    robot : Robot, optional
        The robot standing in the scan, base at the cell origin; its voxels are removed.
    q_scan : (n,) float, rad
        The robot's configuration during the scan (default all zero).
    tool_points : (m, 3) float, m, optional
        Sample points of the tool's surface in the flange frame, covering its true surface
        within ``tool_covering`` m.
    options : ScanOptions
    points : PointSource, optional
        The points of the voxels near the floor, read again, for the floor decided point
        by point; without it each voxel's centroid stands for its points.

    Raises
    ------
    InputError
        No floor plane found (saying what was tried and how to give the floor height).
    """
    opt = options or ScanOptions(voxel=grid.size)
    from scipy.spatial import cKDTree

    cen = grid.centroids
    V = len(cen)
    labels = np.full(V, -100, dtype=np.int64)  # -100: not yet decided
    steps: list[Step] = []

    def record(name: str, mask: NDArray[np.bool_], why: str) -> None:
        steps.append(Step(name, int(mask.sum()), int(grid.counts[mask].sum()), why))

    # 1. statistical outliers: far from their neighbours, or alone in space
    tree = cKDTree(cen)
    outlier = np.zeros(V, dtype=bool)
    if V > opt.outlier_neighbours + 1:
        d, _ = tree.query(cen, k=opt.outlier_neighbours + 1)
        md = d[:, 1:].mean(axis=1)
        outlier = md > md.mean() + opt.outlier_std * md.std()
    ijk = _unpack(grid.keys)
    adj = _adjacent_pairs(ijk)
    touching = np.bincount(adj.ravel(), minlength=V)
    outlier |= touching == 0
    if np.median(grid.counts) >= 3:  # a dense scan: a lone point with one neighbour at most
        outlier |= (grid.counts <= 1) & (touching <= 1)
        # or a lone point off the surface of its nearest voxels (a stray return beside a
        # machine, which the gap would join to it)
        lone = np.flatnonzero((grid.counts <= 1) & ~outlier)
        if len(lone) and V > 11:
            _, nb = tree.query(cen[lone], k=11)
            q = cen[nb[:, 1:]]
            mu = q.mean(axis=1)
            lam, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", q - mu[:, None], q - mu[:, None]))
            off = np.abs(np.einsum("ni,ni->n", cen[lone] - mu, vec[:, :, 0]))
            spread = np.sqrt(np.maximum(lam[:, 0], 0.0) / 10.0)
            outlier[lone[off > 3.0 * spread + 0.5 * grid.size]] = True
    if not opt.keep_outliers:
        labels[outlier] = OUTLIER

    # 2. the floor plane (on the voxels; refitted on the points below), 3. the robot
    plane = _floor_plane(cen[labels == -100], opt)
    rob = np.zeros(V, dtype=bool)
    if robot is not None:
        rob = ((labels == -100) | outlier) & _near_robot(
            cen, robot, q_scan, tool_points, tool_covering, opt.robot_padding
        )
        rob_out = rob & (labels == OUTLIER)  # outliers near the robot stay outliers
        rob &= labels == -100
        labels[rob] = ROBOT
        rob |= rob_out

    # 4. the walls: vertical planes among the standing voxels (none of whose points can lie
    # within the floor tolerance)
    centres = grid.centres()
    h = 0.5 * grid.size * float(np.abs(plane[:3]).sum())  # a voxel's half-reach along n
    dcen = centres @ plane[:3] + plane[3]
    low = (labels == -100) & (dcen - h <= opt.floor_tolerance)
    standing = np.flatnonzero((labels == -100) & ~low)
    walls = find_walls(cen[standing], opt, grid.size) if opt.walls else []
    wall_of = np.full(V, -1, dtype=np.int64)
    for k, w in enumerate(walls):
        wall_of[standing[w.voxels]] = k

    # 5. the floor, point by point in the low voxels (and the low outliers, which a point
    # at the foot of a standing surface takes back)
    low_out = (labels == OUTLIER) & ~rob & (dcen - h <= opt.floor_tolerance)
    fp, n_floor, kept_cen, at_foot = _floor_points(
        grid, cen, plane, labels, low | low_out, wall_of, dcen, h, opt, points
    )
    back = low_out & at_foot
    labels[back] = -100
    outlier &= ~back
    low = low | back
    n_floor[low_out & ~back] = 0
    plane = fp.plane
    floor = low & (n_floor >= grid.counts)
    labels[floor] = FLOOR
    counts = grid.counts - n_floor  # each voxel's points that are not floor
    cen_kept = cen.copy()
    mixed = low & ~floor & (n_floor > 0)
    cen_kept[mixed] = kept_cen[mixed]
    floor_why = (
        f"within {opt.floor_tolerance:g} m of the floor plane (z = {-plane[3] / plane[2]:.4f} m "
        f"at the origin, fitted to the points; their noise {1000 * fp.sigma:.2f} mm, 1.4826 "
        f"MAD), decided point by point: kept where it stands within {1000 * fp.radius:.1f} mm "
        f"of the foot of a standing surface (a point over {1000 * fp.above:.1f} mm above the "
        "plane, the floor's noise, in the column of a voxel standing on the floor)"
    )

    # 6. each wall takes the voxels left within its slab (its top and ends, its low voxels)
    for k, w in enumerate(walls):
        free = np.flatnonzero(labels == -100)
        free = free[wall_of[free] < 0]
        wall_of[free[in_slab(w, cen_kept[free], opt.plane_tolerance, 2 * grid.size)]] = k
    # 7. clusters
    rest = np.flatnonzero((labels == -100) & (wall_of < 0))
    if opt.keep_outliers:
        rest = np.union1d(rest, np.flatnonzero(outlier & (labels == -100) & (wall_of < 0)))
    objects, sheets, scattered = _clusters(
        cen_kept, grid, rest, opt, labels, counts, plane, walls, wall_of
    )
    steps.append(
        Step(
            "floor",
            int(floor.sum()) + int(sheets.sum()),
            int(n_floor.sum()) + int(counts[sheets].sum()),
            floor_why
            + (
                f"; and {int(counts[sheets].sum()):,} points of small thin sheets on it (tops "
                f"within {2 * opt.floor_tolerance:g} m)"
                if sheets.any()
                else ""
            ),
        )
    )
    record(
        "robot",
        labels == ROBOT,
        f"inside the robot's bodies at the scan pose + {opt.robot_padding:g} m",
    )
    if opt.keep_outliers:
        record("outliers (kept)", outlier, "statistical outliers, kept as obstacles")
    else:
        record(
            "outliers",
            outlier,
            f"mean distance to the {opt.outlier_neighbours} nearest voxels over mean + "
            f"{opt.outlier_std:g} sigma, no voxel touching it, or a lone scan point touching "
            "one voxel at most in a dense scan (but for those at the foot of a standing "
            "surface)",
        )
    if scattered.any():
        steps.append(
            Step(
                "scattered",
                int(scattered.sum()),
                int(counts[scattered].sum()),
                f"clusters of fewer than {opt.clutter_min_voxels} voxels or "
                f"{opt.clutter_min_points} points, alone in space (scattered noise)",
            )
        )
    return Segmentation(grid, labels, objects, plane, steps, fp, counts)


def _floor_points(
    grid: VoxelGrid,
    cen: F64,
    plane: F64,
    labels: NDArray[np.int64],
    low: NDArray[np.bool_],
    wall_of: NDArray[np.int64],
    dcen: F64,
    h: float,
    opt: ScanOptions,
    points: PointSource | None,
) -> tuple[FloorPoints, NDArray[np.int64], F64, NDArray[np.bool_]]:
    """The floor decided point by point in the ``low`` voxels: (the rule, each voxel's
    floor points, each voxel's centroid of its other points, whether a voxel holds a point
    at the foot of a standing surface)."""
    V = len(cen)
    tol = opt.floor_tolerance
    layer = (labels == -100) & (wall_of < 0) & (dcen - h <= tol + _ANCHOR_LAYER)
    read = np.flatnonzero(low | layer)
    if points is not None:
        reach = float((dcen[read] + h).max()) + 1e-6 if len(read) else 0.0
        P, pv = points(read, plane, reach)
        w = np.ones(len(P))
    else:  # the voxels' centroids stand for their points
        P, pv, w = cen[read], read, grid.counts[read].astype(np.float64)
    d = P @ plane[:3] + plane[3]
    near = np.abs(d) <= tol
    if near.sum() >= 3:  # refit the plane to the points near it, then their noise
        dn = d[near]
        s0 = 1.4826 * float(np.median(np.abs(dn - np.median(dn))))
        sel = near & (np.abs(d - np.median(dn)) <= max(3.0 * s0, 1e-4))
        if sel.sum() >= 3:
            q = P[sel]
            c = q.mean(axis=0)
            _, _, vt = np.linalg.svd(q - c, full_matrices=False)
            n2 = vt[2] if vt[2][2] > 0 else -vt[2]
            plane = np.append(n2, -float(n2 @ c))
            d = P @ plane[:3] + plane[3]
    dn = d[np.abs(d) <= tol]
    sigma = 1.4826 * float(np.median(np.abs(dn - np.median(dn)))) if len(dn) else 0.0
    sigma = max(sigma, _MIN_NOISE)
    above = min(opt.floor_noise_sigmas * sigma, tol)
    radius = max(opt.foot_sigmas * sigma, _MIN_FOOT_RADIUS)
    # the columns of the voxels standing on the floor (their lowest layer, walls apart)
    ijk = _unpack(grid.keys)
    stand = np.flatnonzero((labels == -100) & ~low & (wall_of < 0) & (dcen <= tol + _ANCHOR_LAYER))
    cols = np.unique((ijk[stand, 0] << 22) + ijk[stand, 1])
    rv = read  # the voxels read, their column in a standing one or beside it
    near_col = np.zeros(len(rv), dtype=bool)
    if len(cols):
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                c = ((ijk[rv, 0] + di) << 22) + ijk[rv, 1] + dj
                at = np.minimum(np.searchsorted(cols, c), len(cols) - 1)
                near_col |= cols[at] == c
    col_ok = np.zeros(V, dtype=bool)
    col_ok[rv[near_col]] = True
    in_col = col_ok[pv]
    anchor = in_col & (d > above) & (d <= above + _ANCHOR_LAYER) & (labels[pv] == -100)
    fp = FloorPoints(plane, sigma, tol, above, radius, np.flatnonzero(low), P[anchor, :2].copy())
    in_low = low[pv]
    # fp.is_floor, with the foot test (the one KD-tree query) kept for the outliers
    foot = np.zeros(len(P), dtype=bool)
    if len(fp.anchors):
        from scipy.spatial import cKDTree

        q = np.flatnonzero(in_low & (d >= -above) & (d <= tol))
        dist, _ = cKDTree(fp.anchors).query(P[q, :2], distance_upper_bound=radius)
        foot[q[dist <= radius]] = True
    is_floor = in_low & (d <= tol) & ~foot
    at_foot = np.bincount(pv[foot], minlength=V) > 0
    n_floor = np.rint(np.bincount(pv[is_floor], weights=w[is_floor], minlength=V)).astype(np.int64)
    keep = in_low & ~is_floor
    wk = np.bincount(pv[keep], weights=w[keep], minlength=V)
    kept = np.stack(
        [np.bincount(pv[keep], weights=w[keep] * P[keep, j], minlength=V) for j in range(3)], 1
    )
    kept_cen = np.where(wk[:, None] > 0, kept / np.maximum(wk, 1e-300)[:, None], cen)
    return fp, n_floor, kept_cen, at_foot


def _floor_plane(pts: F64, opt: ScanOptions) -> F64:
    """The floor ``(nx, ny, nz, d)``: the plane with most voxels within the tolerance whose
    normal is within ``floor_max_tilt_deg`` of z, the lowest of near-equals."""
    if opt.floor_z is not None:
        return np.array([0.0, 0.0, 1.0, -float(opt.floor_z)])
    if len(pts) < 3:
        raise InputError("too few points to find a floor; give --floor-z", field="floor")
    rng = np.random.default_rng(opt.seed)
    cos_tilt = math.cos(math.radians(opt.floor_max_tilt_deg))
    # candidates from the lower part of the scan: a floor is under everything else
    z = pts[:, 2]
    low = pts[z <= np.quantile(z, 0.5)]
    # inliers counted on a fixed sample of at most 100,000 voxels (the plane is then
    # refined on all of them)
    sample = pts[rng.choice(len(pts), 100_000, replace=False)] if len(pts) > 100_000 else pts
    best: tuple[int, F64] | None = None
    for _ in range(opt.ransac_iterations):
        a, b, c = low[rng.choice(len(low), 3, replace=False)]
        n = np.cross(b - a, c - a)
        nn = float(np.linalg.norm(n))
        if nn < 1e-12:
            continue
        n = n / nn
        if n[2] < 0:
            n = -n
        if n[2] < cos_tilt:
            continue
        d = -float(n @ a)
        inl = int(np.count_nonzero(np.abs(sample @ n + d) <= opt.floor_tolerance))
        if best is None or inl > best[0]:
            best = (inl, np.append(n, d))
    if best is None or best[0] < max(50, 0.05 * len(sample)):
        found = "no candidate plane" if best is None else f"{best[0]:,} sampled voxels on the best"
        raise InputError(
            f"no floor plane found: {opt.ransac_iterations} RANSAC tries for a plane within "
            f"{opt.floor_max_tilt_deg:g} deg of horizontal holding 5 % of the voxels gave "
            f"{found} (of {len(sample):,}); give the floor height with --floor-z Z (m, robot "
            "base frame) or raise --floor-tolerance",
            field="floor",
        )
    # refine: least squares on the inliers
    n, d = best[1][:3], best[1][3]
    inl = pts[np.abs(pts @ n + d) <= opt.floor_tolerance]
    c = inl.mean(axis=0)
    _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
    n2 = vt[2] if vt[2][2] > 0 else -vt[2]
    return np.append(n2, -float(n2 @ c))


def _near_robot(
    pts: F64,
    robot: Robot,
    q: F64 | None,
    tool_points: F64 | None,
    tool_covering: float,
    pad: float,
) -> NDArray[np.bool_]:
    """Points within ``pad`` of (or inside) the robot's bodies and tool at ``q``."""
    n = robot.n_joints
    qq = np.zeros(n) if q is None else np.asarray(q, dtype=np.float64)
    frames = robot.link_frames(qq)  # (n + 2, 4, 4): base, links, flange
    hit = np.zeros(len(pts), dtype=bool)
    for k, shapes in enumerate(robot.shapes):
        for sh in shapes:
            T = frames[k] @ np.asarray(sh.pose)
            # only the points within the shape's bounding sphere (+ pad) need its distance
            r = _bounding_radius(sh)
            near = np.flatnonzero(np.sum((pts - T[:3, 3]) ** 2, axis=1) <= (r + pad) ** 2)
            local = (pts[near] - T[:3, 3]) @ T[:3, :3]  # into the shape's frame
            if sh.kind == "box":
                half = np.asarray(sh.size) / 2
                q_ = np.abs(local) - half
                sd = np.linalg.norm(np.maximum(q_, 0), axis=1) + np.minimum(q_.max(axis=1), 0)
            elif sh.kind == "cylinder":
                r, length = sh.size[0], sh.size[1]
                dr = np.hypot(local[:, 0], local[:, 1]) - r
                dz = np.abs(local[:, 2]) - length / 2
                w = np.stack([dr, dz], 1)
                sd = np.linalg.norm(np.maximum(w, 0), axis=1) + np.minimum(w.max(axis=1), 0)
            else:
                sd = _mesh_distance(sh, local)
            hit[near[sd <= pad]] = True
    if tool_points is not None and len(tool_points):
        from scipy.spatial import cKDTree

        F = frames[n + 1]
        world = tool_points @ F[:3, :3].T + F[:3, 3]
        d, _ = cKDTree(world).query(pts, distance_upper_bound=pad + tool_covering + 1e-9)
        hit |= np.isfinite(d)
    return hit


def _bounding_radius(sh: Any) -> float:
    """Radius of a sphere about a link shape's origin holding the whole shape, m."""
    if sh.kind == "box":
        return 0.5 * float(np.linalg.norm(sh.size))
    if sh.kind == "cylinder":
        return math.hypot(sh.size[0], sh.size[1] / 2)
    return math.inf  # a mesh: every point is checked


def _mesh_distance(sh: Any, local: F64) -> F64:
    """Signed distance (inside < 0) of points to a mesh link shape, in its frame."""
    import trimesh

    mesh: Any = trimesh.load(sh.path, force="mesh")
    mesh.apply_scale(sh.scale)
    _, dist, _ = trimesh.proximity.closest_point(mesh, local)
    if mesh.is_watertight:
        dist = np.where(mesh.contains(local), -dist, dist)
    return np.asarray(dist, dtype=np.float64)


_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)]
)  # half of the 26 neighbours: each adjacent pair is found once


def _adjacent_pairs(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    """(P, 2) index pairs of 26-adjacent cells among the integer cells ``ijk`` (m, 3)."""
    keys = _pack(ijk)
    order = np.argsort(keys, kind="stable")
    sk = keys[order]
    out = []
    for off in _OFFSETS:
        k = _pack(ijk + off)
        at = np.minimum(np.searchsorted(sk, k), len(sk) - 1)
        hit = sk[at] == k
        out.append(np.stack([np.flatnonzero(hit), order[at[hit]]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


def _components(n: int, pairs: NDArray[np.int64]) -> NDArray[np.int64]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), (n, n))
    return connected_components(g, directed=False)[1].astype(np.int64)


def _gap_clusters(pts: F64, ijk: NDArray[np.int64], gap: float) -> NDArray[np.int64]:
    """Cluster labels (m,) of voxel points ``pts`` (m, 3) with voxel cells ``ijk``: single
    linkage at ``gap``, exactly (two points closer than ``gap`` share a cluster, and
    clusters are the transitive closure of that).

    26-adjacent voxels are joined first (their points are closer than 2 sqrt(3) voxels,
    which the gap exceeds), giving fragments. Fragments are then merged where two of
    their points are closer than the gap: such points lie in one coarse cell of edge
    ``gap`` or in two adjacent ones, so only fragments meeting in a coarse cell pair are
    candidates, each checked on the points of those two cells with a KD-tree.
    """
    from scipy.spatial import cKDTree

    m = len(pts)
    frag = _components(m, _adjacent_pairs(ijk))
    ckeys, cell = np.unique(_pack(np.floor(pts / gap).astype(np.int64)), return_inverse=True)
    n_cells = len(ckeys)
    # groups: the points of one fragment in one coarse cell
    groups, grp = np.unique(frag * n_cells + cell, return_inverse=True)
    g_frag, g_cell = groups // n_cells, groups % n_cells
    by_cell = np.argsort(g_cell, kind="stable")
    gstart = np.searchsorted(g_cell[by_cell], np.arange(n_cells + 1))
    members = np.argsort(grp, kind="stable")
    pstart = np.searchsorted(grp[members], np.arange(len(groups) + 1))
    parent = np.arange(int(frag.max()) + 1)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = int(parent[a])
        return a

    cell_pairs = np.concatenate(
        [np.repeat(np.arange(n_cells)[:, None], 2, axis=1), _adjacent_pairs(_unpack(ckeys))]
    )
    multi = np.diff(gstart) > 0
    for ca, cb in cell_pairs[multi[cell_pairs[:, 0]] & multi[cell_pairs[:, 1]]]:
        ga = by_cell[gstart[ca] : gstart[ca + 1]]
        gb = by_cell[gstart[cb] : gstart[cb + 1]]
        if ca == cb and len(ga) < 2:
            continue
        for x in ga:
            for y in gb:
                if (ca == cb and x >= y) or g_frag[x] == g_frag[y]:
                    continue
                rx, ry = find(int(g_frag[x])), find(int(g_frag[y]))
                if rx == ry:
                    continue
                px = pts[members[pstart[x] : pstart[x + 1]]]
                py = pts[members[pstart[y] : pstart[y + 1]]]
                d, _ = cKDTree(py).query(px, distance_upper_bound=gap)
                if np.any(d < gap):
                    parent[rx] = ry
    roots = np.array([find(f) for f in range(len(parent))], dtype=np.int64)
    return roots[frag]


def _clusters(
    cen: F64,
    grid: VoxelGrid,
    idx: NDArray[np.int64],
    opt: ScanOptions,
    labels: NDArray[np.int64],
    counts: NDArray[np.int64],
    plane: F64,
    walls: list[Wall],
    wall_of: NDArray[np.int64],
) -> tuple[list[ScanObject], NDArray[np.bool_], NDArray[np.bool_]]:
    """The objects: clusters of the voxels ``idx`` (voxels closer than ``gap`` are one
    object, single linkage) named ``M1``... by size, then the walls and fences, then the
    small clusters gathered into ``clutter`` (each with its own box). Small clusters that
    are thin sheets on the floor are floor, those of a few voxels or points alone are
    scattered noise: returned as two masks (V,). Writes the labels."""
    V = len(cen)
    sheets = np.zeros(V, dtype=bool)
    scattered = np.zeros(V, dtype=bool)
    groups: list[tuple[str, NDArray[np.int64], tuple[tuple[F64, F64, int], ...]]] = []
    big: list[int] = []
    small: list[int] = []
    comp = np.zeros(0, dtype=np.int64)
    if len(idx):
        comp_raw = _gap_clusters(cen[idx], _unpack(grid.keys[idx]), opt.gap)
        _, comp = np.unique(comp_raw, return_inverse=True)
        ncomp = int(comp.max()) + 1
        sizes = np.bincount(comp, minlength=ncomp)
        # by size, most voxels first; ties by the lowest voxel key (deterministic)
        first = np.full(ncomp, np.iinfo(np.int64).max)
        np.minimum.at(first, comp, grid.keys[idx])
        order = np.lexsort((first, -sizes))
        big = [int(c) for c in order if sizes[c] >= opt.min_object_voxels]
        small = [int(c) for c in order if sizes[c] < opt.min_object_voxels]
        groups += [(f"M{j + 1}", idx[comp == c], ()) for j, c in enumerate(big)]
    # the walls and fences, each numbered by size
    wl = [np.flatnonzero(wall_of == k) for k in range(len(walls))]
    top = [float((cen[v] @ plane[:3] + plane[3]).max()) if len(v) else 0.0 for v in wl]
    order_w = sorted(range(len(walls)), key=lambda k: (-len(wl[k]), k))
    n_kind = {"wall": 0, "fence": 0}
    for k in order_w:
        kind = "wall" if top[k] >= opt.wall_min_height else "fence"
        n_kind[kind] += 1
        groups.append((f"{kind}_{n_kind[kind]}", wl[k], ()))
    # the small clusters: thin sheets on the floor, scattered noise, or clutter
    parts = []
    for c in small:
        vox = idx[comp == c]
        d = cen[vox] @ plane[:3] + plane[3]
        n_pts = int(counts[vox].sum())
        if d.max() <= 2 * opt.floor_tolerance:
            sheets[vox] = True
        elif not opt.keep_outliers and (
            len(vox) < opt.clutter_min_voxels or n_pts < opt.clutter_min_points
        ):
            scattered[vox] = True
        else:
            parts.append(vox)
    labels[sheets] = FLOOR
    labels[scattered] = OUTLIER
    if parts:
        boxes = tuple((cen[v].min(axis=0), cen[v].max(axis=0), int(counts[v].sum())) for v in parts)
        groups.append(("clutter", np.concatenate(parts), boxes))
    objects: list[ScanObject] = []
    for j, (name, vox, boxes) in enumerate(groups):
        labels[vox] = j
        pc = cen[vox]
        objects.append(
            ScanObject(
                name, np.sort(vox), pc.min(axis=0), pc.max(axis=0), int(counts[vox].sum()), boxes
            )
        )
    log.info(
        "scan: %d objects, %d walls (%d small clusters in clutter)",
        len(big), len(walls), len(parts),
    )  # fmt: skip
    return objects, sheets, scattered


def renamed(seg: Segmentation, names: dict[str, str], file: str | None = None) -> Segmentation:
    """The segmentation with objects renamed by ``names`` (old name -> new name).

    Raises InputError naming ``file`` for a name that is no object, a new name given
    twice or already taken, or one that is not a valid name.
    """
    import dataclasses
    import re

    have = [o.name for o in seg.objects]
    for old, new in names.items():
        if old not in have:
            raise InputError(
                f"names object '{printable(old)}', which the scan does not have; it has "
                f"{', '.join(have) or 'none'}",
                file=file,
                field=old,
            )
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", str(new)):
            raise InputError(
                "a name is 1-64 letters, digits, '_', '.' or '-'", file=file, field=old, value=new
            )
    final = [names.get(n, n) for n in have]
    dup = sorted({n for n in final if final.count(n) > 1})
    if dup:
        raise InputError(
            f"two objects would be named '{printable(dup[0])}'", file=file, field=dup[0]
        )
    objects = [dataclasses.replace(o, name=nm) for nm, o in zip(final, seg.objects, strict=True)]
    return dataclasses.replace(seg, objects=objects)


def kind_name(label: int) -> str:
    """``floor``, ``robot`` or ``outlier`` for a removed label."""
    return _KIND[label]
