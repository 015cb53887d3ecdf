"""Vertical planes of a scan: walls, fences and panels, found before the machines.

A wall standing a few centimetres behind a machine is closer than any clustering gap, so
it would join the machine. The planes are therefore found first, on the voxels left after
the outliers, the floor and the robot, and each becomes an object of its own:

1. each voxel's normal from its nearest voxels (principal components); the voxels whose
   normal is within ``plane_max_tilt_deg`` of horizontal are candidates;
2. RANSAC over the candidates: a candidate and its normal give a vertical plane; the plane
   with most candidates within ``plane_tolerance`` (and of a normal within 25 degrees of
   it) wins, and is refitted by least squares on them;
3. its inliers split into sheets (connected in the plane, on a grid of ``plane_gap``); a
   sheet at least ``plane_min_length`` long and ``plane_min_height`` high is a wall face;
   the search repeats on the candidates left until no plane holds enough voxels;
4. faces that are parallel, at most ``plane_max_thickness`` apart and overlap along the
   plane are one wall (the two faces of a fence panel); each wall then takes every voxel
   left within its slab (between its faces and ``plane_tolerance`` beyond them, within its
   extent along the plane and up to its top, a voxel beyond, down to the floor): its top,
   its ends and its foot.

A wall at least ``wall_min_height`` high is named ``wall_<k>``, a lower one ``fence_<k>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Wall", "find_walls", "in_slab", "normals"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Wall:
    """A vertical plane object.

    normal : (2,) float — its horizontal unit normal (x, y).
    offsets : (2,) float, m — the span of its faces along the normal (``normal . xy``).
    u_range, z_range : (2,) float, m — its extent along the plane (``(-ny, nx) . xy``) and
        in height.
    voxels : (k,) int64 — indices into the points given to :func:`find_walls`.
    faces : int — the faces found (1 for a wall scanned from one side).
    """

    normal: F64
    offsets: F64
    u_range: F64
    z_range: F64
    voxels: NDArray[np.int64]
    faces: int


def normals(pts: F64, k: int = 10) -> F64:
    """(m, 3) unit normals of points ``pts`` (m, 3): the least principal axis of each point
    and its ``k - 1`` nearest neighbours."""
    from scipy.spatial import cKDTree

    m = len(pts)
    if m < 3:
        return np.tile([0.0, 0.0, 1.0], (m, 1))
    k = min(k, m)
    _, nb = cKDTree(pts).query(pts, k=k)
    out = np.empty((m, 3))
    step = 200_000  # bounded memory: (step, k, 3)
    for s in range(0, m, step):
        q = pts[nb[s : s + step]]
        q = q - q.mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", q, q)
        _, vec = np.linalg.eigh(cov)
        out[s : s + step] = vec[:, :, 0]
    return out


def _sheets(u: F64, z: F64, gap: float) -> NDArray[np.int64]:
    """Labels (m,) of the points (u, z) of one plane connected on a grid of ``gap``
    (8-neighbours)."""
    from scipy import ndimage

    iu = np.floor((u - u.min()) / gap).astype(np.int64)
    iz = np.floor((z - z.min()) / gap).astype(np.int64)
    img = np.zeros((int(iu.max()) + 1, int(iz.max()) + 1), dtype=bool)
    img[iu, iz] = True
    lab, _ = ndimage.label(img, structure=np.ones((3, 3), dtype=bool))
    return np.asarray(lab[iu, iz], dtype=np.int64) - 1


def find_walls(pts: F64, opt: Any, voxel: float) -> list[Wall]:
    """The walls among voxel points ``pts`` (m, 3), m, cell frame (z up, the floor and
    the robot already removed); ``opt`` is the :class:`~cloudtraj.scan.segment.ScanOptions`.
    Deterministic for ``opt.seed``."""
    m = len(pts)
    if m < 10:
        return []
    nrm = normals(pts)
    sin_tilt = math.sin(math.radians(opt.plane_max_tilt_deg))
    cand = np.flatnonzero(np.abs(nrm[:, 2]) <= sin_tilt)
    rng = np.random.default_rng(opt.seed + 1)
    tol = opt.plane_tolerance
    # a wall of the least size, a third of it scanned, holds at least this many voxels
    least = max(20, int(0.3 * opt.plane_min_length * opt.plane_min_height / voxel**2))
    cos_n = math.cos(math.radians(25.0))
    faces: list[tuple[F64, float, NDArray[np.int64]]] = []
    left = cand.copy()
    for _ in range(50):  # at most 50 plane searches
        if len(left) < least:
            break
        xy = pts[left, :2]
        nh = nrm[left, :2]
        nlen = np.maximum(np.hypot(nh[:, 0], nh[:, 1]), 1e-12)
        sample = left if len(left) <= 50_000 else np.sort(rng.choice(left, 50_000, replace=False))
        s_xy, s_n = pts[sample, :2], nrm[sample, :2]
        s_len = np.maximum(np.hypot(s_n[:, 0], s_n[:, 1]), 1e-12)
        best: tuple[int, F64, float] | None = None
        for i in rng.choice(len(left), min(opt.plane_iterations, len(left)), replace=False):
            n = nh[i] / nlen[i]
            o = float(n @ xy[i])
            inl = (np.abs(s_xy @ n - o) <= tol) & (np.abs(s_n @ n) >= cos_n * s_len)
            c = int(np.count_nonzero(inl))
            if best is None or c > best[0]:
                best = (c, n, o)
        if best is None or best[0] * len(left) / len(sample) < least:
            break
        _, n, o = best
        inl = (np.abs(xy @ n - o) <= tol) & (np.abs(nh @ n) >= cos_n * nlen)
        # refit: the principal line of the inliers' xy
        c2 = xy[inl].mean(axis=0)
        _, _, vt = np.linalg.svd(xy[inl] - c2, full_matrices=False)
        n2 = vt[1] if vt[1] @ n >= 0 else -vt[1]
        o2 = float(n2 @ c2)
        inl = (np.abs(xy @ n2 - o2) <= tol) & (np.abs(nh @ n2) >= cos_n * nlen)
        idx = left[inl]
        if len(idx) < least:
            left = left[~inl]
            continue
        t = np.array([-n2[1], n2[0]])
        u, z = pts[idx, :2] @ t, pts[idx, 2]
        lab = _sheets(u, z, opt.plane_gap)
        for s in np.unique(lab):
            sel = lab == s
            us, zs = u[sel], z[sel]
            if (
                us.max() - us.min() >= opt.plane_min_length
                and zs.max() - zs.min() >= opt.plane_min_height
            ):
                faces.append((n2, o2, np.sort(idx[sel])))
        left = left[~inl]
    if not faces:
        return []
    # faces into walls: parallel, within the thickness, overlapping along the plane
    groups: list[list[int]] = []
    ext = []
    for n, _o, idx in faces:
        t = np.array([-n[1], n[0]])
        u = pts[idx, :2] @ t
        ext.append((float(u.min()), float(u.max())))
    for f, (n, o, _) in enumerate(faces):
        for g in groups:
            n0, o0, _ = faces[g[0]]
            same = float(n @ n0)
            if abs(same) < math.cos(math.radians(5.0)):
                continue
            off = o if same > 0 else -o
            t0 = np.array([-n0[1], n0[0]])
            # this face's extent along the group's first face's direction
            uu = pts[faces[f][2], :2] @ t0
            lo0, hi0 = ext[g[0]]
            ov = min(hi0, float(uu.max())) - max(lo0, float(uu.min()))
            if abs(off - o0) <= opt.plane_max_thickness and ov >= 0.5 * min(
                hi0 - lo0, float(uu.max() - uu.min())
            ):
                g.append(f)
                break
        else:
            groups.append([f])
    walls = []
    for g in groups:
        n0 = faces[g[0]][0]
        t0 = np.array([-n0[1], n0[0]])
        idx = np.unique(np.concatenate([faces[f][2] for f in g]))
        p = pts[idx]
        offs = p[:, :2] @ n0
        u = p[:, :2] @ t0
        walls.append(
            Wall(
                n0,
                np.array([offs.min(), offs.max()]),
                np.array([u.min(), u.max()]),
                np.array([p[:, 2].min(), p[:, 2].max()]),
                idx,
                len(g),
            )
        )
    return walls


def in_slab(w: Wall, pts: F64, tol: float, reach: float) -> NDArray[np.bool_]:
    """(m,) whether each of ``pts`` (m, 3) lies in the slab of wall ``w``: between its faces
    and ``tol`` beyond them, within its extent along the plane and ``reach`` beyond, from
    below the floor to ``reach`` above its top."""
    t = np.array([-w.normal[1], w.normal[0]])
    o = pts[:, :2] @ w.normal
    u = pts[:, :2] @ t
    z = pts[:, 2]
    return (
        (o >= w.offsets[0] - tol)
        & (o <= w.offsets[1] + tol)
        & (u >= w.u_range[0] - reach)
        & (u <= w.u_range[1] + reach)
        & (z <= w.z_range[1] + reach)
    )
