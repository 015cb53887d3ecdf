"""The point cloud value object: an immutable set of 3-D points in metres.

A :class:`PointCloud` copies its points on construction and exposes them read-only. Its
constructors sample primitives and meshes (:mod:`cloudtraj.geometry.pointcloud.sampling`)
and read files (:mod:`cloudtraj.geometry.pointcloud.io`); :meth:`PointCloud.save` writes
them.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._validate import as_transform, positive_float
from cloudtraj.errors import InputError, UnitsWarning
from cloudtraj.geometry.pointcloud import sampling

if TYPE_CHECKING:  # pragma: no cover
    from trimesh.parent import Geometry

__all__ = ["PointCloud", "MM_EXTENT_WARN_M"]

#: A cloud whose largest bounding-box side exceeds this (m) triggers a UnitsWarning.
MM_EXTENT_WARN_M = 50.0


class PointCloud:
    """An immutable set of 3-D points in metres.

    Parameters
    ----------
    points : (N, 3) array_like of float, m
        The points; copied. Must be non-empty and finite.
    source : str, optional
        The file the points came from (used in error messages).

    Warns
    -----
    UnitsWarning
        If the largest side of the bounding box exceeds 50 m (looks like millimetres).
    """

    __slots__ = ("_points", "_source", "_hull")

    def __init__(self, points: ArrayLike, *, source: str | os.PathLike[str] | None = None) -> None:
        src = None if source is None else str(source)
        try:
            arr = np.array(points, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise InputError("points must be numeric (N, 3)", file=src) from exc
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise InputError(f"points must have shape (N, 3), got {arr.shape}", file=src)
        if arr.shape[0] == 0:
            raise InputError("point cloud is empty (no points)", file=src)
        finite = np.isfinite(arr).all(axis=1)
        if not finite.all():
            bad = int(np.count_nonzero(~finite))
            first = int(np.argmin(finite))
            raise InputError(
                f"point cloud contains NaN or inf in {bad} point(s), first at index {first}",
                file=src,
            )
        arr.setflags(write=False)
        self._points = arr
        self._source = src
        self._hull: NDArray[np.float64] | None = None
        extent = float(np.max(arr.max(axis=0) - arr.min(axis=0)))
        if extent > MM_EXTENT_WARN_M:
            where = f"{src}: " if src else ""
            warnings.warn(
                f"{where}point cloud extent is {extent:.1f} m (> {MM_EXTENT_WARN_M:g} m); "
                "coordinates look like millimetres, cloudtraj expects metres",
                UnitsWarning,
                stacklevel=2,
            )

    @classmethod
    def _trusted(cls, points: NDArray[np.float64], source: str | None = None) -> PointCloud:
        """Wrap already validated points without copying or re-checking."""
        obj = cls.__new__(cls)
        arr = np.ascontiguousarray(points, dtype=np.float64)
        if arr is points and arr.flags.writeable:
            arr = arr.copy()
        arr.setflags(write=False)
        obj._points = arr
        obj._source = source
        obj._hull = None
        return obj

    # ------------------------------------------------------------------ basics
    @property
    def points(self) -> NDArray[np.float64]:
        """(N, 3) float, m: the points (read-only)."""
        return self._points

    @property
    def source(self) -> str | None:
        """The file the cloud was loaded from, if any."""
        return self._source

    @property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 3) float, m: axis-aligned bounding box, ``[min, max]``."""
        return np.stack([self._points.min(axis=0), self._points.max(axis=0)])

    def __len__(self) -> int:
        return int(self._points.shape[0])

    def __repr__(self) -> str:
        lo, hi = self.bounds
        return (
            f"PointCloud({len(self)} points, bounds min={np.round(lo, 4).tolist()} "
            f"max={np.round(hi, 4).tolist()})"
        )

    # --------------------------------------------------------------- operations
    def transform(self, T: ArrayLike) -> PointCloud:
        """Return the cloud moved by the rigid transform ``T``.

        Parameters
        ----------
        T : (4, 4) array_like of float
            Homogeneous transform (rotation and translation in m).
        """
        M = as_transform(T, "T")
        return PointCloud._trusted(sampling.transform_points(self._points, M), self._source)

    @staticmethod
    def concatenate(clouds: Iterable[PointCloud]) -> PointCloud:
        """Concatenate clouds into one.

        Parameters
        ----------
        clouds : iterable of PointCloud
            At least one cloud.
        """
        items = list(clouds)
        if not items:
            raise InputError("concatenate needs at least one PointCloud")
        for i, c in enumerate(items):
            if not isinstance(c, PointCloud):
                raise InputError(f"concatenate: item {i} is not a PointCloud", value=type(c))
        return PointCloud._trusted(np.concatenate([c._points for c in items]))

    def voxel_downsample(self, spacing: float) -> PointCloud:
        """Keep one point per occupied cubic voxel of side ``spacing``.

        The kept point is the first input point falling in the voxel (deterministic, a
        real input point). Every input point is within one voxel diagonal
        (``sqrt(3) * spacing``) of a kept point.

        Parameters
        ----------
        spacing : float, m
            Voxel side.
        """
        h = positive_float(spacing, "spacing")
        keys = np.floor((self._points - self._points.min(axis=0)) / h).astype(np.int64)
        dims = keys.max(axis=0) + 1
        if float(np.prod(dims.astype(np.float64))) < 2.0**62:
            flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
            _, first = np.unique(flat, return_index=True)
        else:  # pragma: no cover - absurd spacing/extent ratio
            _, first = np.unique(keys, axis=0, return_index=True)
        first.sort()
        return PointCloud._trusted(self._points[first], self._source)

    def convex_hull_vertices(self) -> NDArray[np.float64]:
        """Vertices of the convex hull, a subset of the points.

        Degenerate clouds (planar, collinear, a single point) fall back to the 2-D hull
        in their plane, the two end points of the line, or the point itself. In every
        case the axis-aligned box of any rigidly moved copy of the returned vertices
        equals that of the moved full cloud.

        Returns
        -------
        (H, 3) float, m
        """
        if self._hull is None:
            self._hull = _hull_vertices(self._points)
            self._hull.setflags(write=False)
        return self._hull

    # -------------------------------------------------------------- primitives

    # -------------------------------------------------------------- primitives
    @staticmethod
    def box(size: ArrayLike, spacing: float, pose: ArrayLike | None = None) -> PointCloud:
        """Sample the surface of a box centred on its frame origin
        (:func:`~cloudtraj.geometry.pointcloud.sampling.box_points`).

        Each of the 6 faces is sampled on a regular grid (edges included) whose step is
        at most ``spacing`` along each axis.

        Parameters
        ----------
        size : (3,) array_like of float, m
            Side lengths along x, y, z (> 0).
        spacing : float, m
            Maximum grid step.
        pose : (4, 4) array_like of float, optional
            Transform from the box frame to the output frame.
        """
        return PointCloud._trusted(sampling.box_points(size, spacing, pose))

    @staticmethod
    def cylinder(
        radius: float,
        length: float,
        spacing: float,
        pose: ArrayLike | None = None,
        axis: Literal["x", "y", "z"] = "z",
    ) -> PointCloud:
        """Sample the surface of a closed cylinder, mantle and both caps
        (:func:`~cloudtraj.geometry.pointcloud.sampling.cylinder_points`).

        The cylinder is centred on its frame origin and spans ``[-length/2, length/2]``
        along ``axis``. Rings are at most ``spacing`` apart and points on a ring at most
        ``spacing`` apart (arc length); the caps are sampled on concentric rings.

        Parameters
        ----------
        radius : float, m
        length : float, m
        spacing : float, m
        pose : (4, 4) array_like of float, optional
            Transform from the cylinder frame to the output frame.
        axis : {'x', 'y', 'z'}
            Cylinder axis in its own frame.
        """
        return PointCloud._trusted(sampling.cylinder_points(radius, length, spacing, pose, axis))

    @staticmethod
    def sphere(radius: float, spacing: float, pose: ArrayLike | None = None) -> PointCloud:
        """Sample a sphere surface with a Fibonacci lattice of about ``spacing`` step
        (:func:`~cloudtraj.geometry.pointcloud.sampling.sphere_points`).

        Parameters
        ----------
        radius : float, m
        spacing : float, m
        pose : (4, 4) array_like of float, optional
        """
        return PointCloud._trusted(sampling.sphere_points(radius, spacing, pose))

    # ------------------------------------------------------- covering of samplers
    @staticmethod
    def box_covering(size: ArrayLike, spacing: float) -> tuple[float, float]:
        """How far the true surface of a :meth:`box` may lie from its samples, ``(linear,
        planar)`` m; :func:`~cloudtraj.geometry.pointcloud.sampling.box_covering`."""
        return sampling.box_covering(size, spacing)

    @staticmethod
    def cylinder_covering(radius: float, length: float, spacing: float) -> tuple[float, float]:
        """How far the true surface of a :meth:`cylinder` may lie from its samples,
        ``(linear, planar)`` m;
        :func:`~cloudtraj.geometry.pointcloud.sampling.cylinder_covering`."""
        return sampling.cylinder_covering(radius, length, spacing)

    @staticmethod
    def from_mesh(mesh: str | os.PathLike[str] | Geometry, spacing: float) -> PointCloud:
        """Sample a triangle mesh surface so that every surface point is within ``spacing``
        of a sample (:func:`~cloudtraj.geometry.pointcloud.sampling.mesh_points`).

        Parameters
        ----------
        mesh : str, os.PathLike or trimesh.Trimesh
            A mesh file (.stl, .obj, .ply) or a loaded mesh (coordinates in m); another
            trimesh geometry (a scene, a point set) is refused.
        spacing : float, m
        """
        h = positive_float(spacing, "spacing")
        src: str | None = None
        if isinstance(mesh, str | os.PathLike):
            from cloudtraj.geometry.pointcloud import io

            src = str(mesh)
            mesh = io.load_mesh(Path(mesh))
        return PointCloud(sampling.mesh_points(mesh, h, src), source=src)

    # --------------------------------------------------------------------- I/O
    @classmethod
    def load(cls, path: str | os.PathLike[str], *, spacing: float | None = None) -> PointCloud:
        """Load a point cloud (or sample a mesh) from a file; format from the suffix
        (:func:`cloudtraj.geometry.pointcloud.io.load`).

        Parameters
        ----------
        path : str or os.PathLike
            ``.ply`` (binary or ascii; with faces it is a mesh), ``.pcd`` (ascii, binary,
            binary_compressed), ``.xyz``/``.txt``/``.csv`` (x y z per line, comma or
            whitespace separated, optional header row, extra columns ignored),
            ``.npy`` ((N, 3) array), ``.stl``/``.obj`` (mesh).
        spacing : float, m, optional
            Sampling spacing for meshes (required for mesh files).

        Raises
        ------
        InputError
            Unknown suffix, unreadable content, empty cloud, NaN/inf, mesh without
            ``spacing``.
        """
        from cloudtraj.geometry.pointcloud import io

        return io.load(path, spacing=spacing)

    def save(self, path: str | os.PathLike[str], *, binary: bool = True) -> None:
        """Write the cloud; format from the suffix, written atomically
        (:func:`cloudtraj.geometry.pointcloud.io.save`).

        Parameters
        ----------
        path : str or os.PathLike
            ``.ply``, ``.pcd``, ``.xyz``, ``.txt``, ``.csv`` or ``.npy``.
        binary : bool
            Binary (default) or ascii encoding for ``.ply`` and ``.pcd``.
        """
        from cloudtraj.geometry.pointcloud import io

        io.save(self, path, binary=binary)


# ----------------------------------------------------------------- geometry aux
def _hull_vertices(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.spatial import ConvexHull, QhullError

    uniq = np.unique(pts, axis=0)
    if len(uniq) == 1:
        return uniq.copy()
    if len(uniq) >= 4:
        try:
            hull = ConvexHull(uniq)
            order: NDArray[np.intp] = np.sort(hull.vertices)
            return uniq[order].copy()
        except (QhullError, ValueError):
            pass
    centred = uniq - uniq.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(float(sv[0]), 1e-300)
    if len(uniq) >= 3 and sv[1] > 1e-9 * scale:
        uv = centred @ vt[:2].T
        try:
            hull2 = ConvexHull(uv)
            idx: NDArray[np.intp] = hull2.vertices
            # keep every point that is extreme along x, y or z as well (robustness)
            extra = np.concatenate([np.argmin(uniq, axis=0), np.argmax(uniq, axis=0)])
            keep: NDArray[np.intp] = np.unique(np.concatenate([idx, extra]))
            return uniq[keep].copy()
        except (QhullError, ValueError):
            pass
    t = centred @ vt[0]
    ends = np.unique([int(np.argmin(t)), int(np.argmax(t))])
    extra = np.concatenate([np.argmin(uniq, axis=0), np.argmax(uniq, axis=0)])
    keep_ends: NDArray[np.intp] = np.unique(np.concatenate([ends, extra]))
    return uniq[keep_ends].copy()
