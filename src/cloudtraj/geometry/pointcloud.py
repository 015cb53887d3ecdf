"""Point clouds: loading, saving, primitives, mesh sampling and downsampling.

All coordinates are metres. A :class:`PointCloud` is an immutable value object:
its points are copied on construction and exposed as a read-only array.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._validate import as_float_array, positive_float
from cloudtraj.errors import InputError, UnitsWarning

__all__ = ["PointCloud", "MM_EXTENT_WARN_M", "MAX_CLOUD_POINTS"]

#: A cloud whose largest bounding-box side exceeds this (m) triggers a UnitsWarning.
MM_EXTENT_WARN_M = 50.0

#: The most points a sampled primitive or mesh may have. The samplers compute the count
#: from the size and the spacing first and refuse larger clouds before allocating anything
#: (a 1 km box at 3 cm would need 7e9 points, about 160 GB).
MAX_CLOUD_POINTS = 5_000_000


def _check_count(n: float, what: str, spacing: float, file: str | None = None) -> None:
    """Refuse a sampled cloud of ``n`` points (a float: it may be huge) above the cap."""
    if not n <= MAX_CLOUD_POINTS:  # also catches inf and NaN
        shown = f"{n:.3g}" if math.isfinite(n) else "an unbounded number of"
        raise InputError(
            f"sampling this {what} at spacing {spacing:g} m would take {shown} points, more "
            f"than the cap of {MAX_CLOUD_POINTS:,} per cloud; use a larger spacing or a "
            "smaller shape (or set scale: 0.001 for a file in millimetres)",
            file=file,
        )


_CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy")
_MESH_SUFFIXES = (".stl", ".obj", ".ply")
_EXPECTED = (
    "expected a point cloud (.ply, .pcd, .xyz, .txt, .csv, .npy) "
    "or a mesh (.stl, .obj, .ply with faces; pass spacing=)"
)


_positive = positive_float


def _pose(pose: ArrayLike | None, name: str = "pose") -> NDArray[np.float64] | None:
    if pose is None:
        return None
    T = as_float_array(pose, name, shape=(4, 4))
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(f"{name} must be a homogeneous transform with last row [0, 0, 0, 1]")
    return T


def _apply(points: NDArray[np.float64], T: NDArray[np.float64] | None) -> NDArray[np.float64]:
    if T is None:
        return points
    return points @ T[:3, :3].T + T[:3, 3]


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
        M = _pose(T, "T")
        return PointCloud._trusted(_apply(self._points, M), self._source)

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
        h = _positive(spacing, "spacing")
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
    @staticmethod
    def box(size: ArrayLike, spacing: float, pose: ArrayLike | None = None) -> PointCloud:
        """Sample the surface of a box centred on its frame origin.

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
        s = as_float_array(size, "size", shape=(3,))
        if np.any(s <= 0):
            raise InputError("box size must be positive along x, y and z (m)", value=s.tolist())
        h = _positive(spacing, "spacing")
        T = _pose(pose)
        # an upper bound of the count below, in floats (never overflows)
        n = [max(2.0, float(v) / h + 2.0) for v in s]
        _check_count(2.0 * (n[0] * n[1] + n[1] * n[2] + n[0] * n[2]), "box", h)
        axes = [np.linspace(-v / 2, v / 2, max(2, math.ceil(v / h - 1e-9) + 1)) for v in s]
        faces = []
        for a in range(3):
            b, c = [i for i in range(3) if i != a]
            gb, gc = np.meshgrid(axes[b], axes[c], indexing="ij")
            for sign in (-1.0, 1.0):
                f = np.empty((gb.size, 3))
                f[:, a] = sign * s[a] / 2
                f[:, b] = gb.ravel()
                f[:, c] = gc.ravel()
                faces.append(f)
        pts = np.unique(np.concatenate(faces), axis=0)
        return PointCloud._trusted(_apply(pts, T))

    @staticmethod
    def cylinder(
        radius: float,
        length: float,
        spacing: float,
        pose: ArrayLike | None = None,
        axis: Literal["x", "y", "z"] = "z",
    ) -> PointCloud:
        """Sample the surface of a closed cylinder (mantle and both caps).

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
        r = _positive(radius, "radius")
        L = _positive(length, "length")
        h = _positive(spacing, "spacing")
        if axis not in ("x", "y", "z"):
            raise InputError("axis must be 'x', 'y' or 'z'", value=axis)
        T = _pose(pose)
        # an upper bound of the count below: mantle rings x points per ring, plus two caps
        # of at most (rings x points per ring + 1) points
        fa, fz, fr = max(8.0, 2 * math.pi * r / h + 1), L / h + 2, r / h + 2
        _check_count(fa * fz + 2.0 * (fr * fa + 1), "cylinder", h)
        n_ang = max(8, math.ceil(2 * math.pi * r / h - 1e-9))
        ang = np.arange(n_ang) * (2 * math.pi / n_ang)
        zs = np.linspace(-L / 2, L / 2, max(2, math.ceil(L / h - 1e-9) + 1))
        mantle = np.stack(
            [
                np.tile(r * np.cos(ang), zs.size),
                np.tile(r * np.sin(ang), zs.size),
                np.repeat(zs, n_ang),
            ],
            axis=1,
        )
        rings = [np.zeros((1, 2))]
        radii = np.linspace(0.0, r, max(2, math.ceil(r / h - 1e-9) + 1))[1:-1]
        for rho in radii:
            n = max(6, math.ceil(2 * math.pi * rho / h - 1e-9))
            a = np.arange(n) * (2 * math.pi / n)
            rings.append(np.stack([rho * np.cos(a), rho * np.sin(a)], axis=1))
        disc = np.concatenate(rings)
        caps = [np.column_stack([disc, np.full(len(disc), z)]) for z in (-L / 2, L / 2)]
        pts = np.concatenate([mantle, *caps])
        perm = {"z": [0, 1, 2], "x": [2, 0, 1], "y": [1, 2, 0]}[axis]
        pts = pts[:, perm]
        return PointCloud._trusted(_apply(pts, T))

    @staticmethod
    def sphere(radius: float, spacing: float, pose: ArrayLike | None = None) -> PointCloud:
        """Sample a sphere surface with a Fibonacci lattice of about ``spacing`` step.

        Parameters
        ----------
        radius : float, m
        spacing : float, m
        pose : (4, 4) array_like of float, optional
        """
        r = _positive(radius, "radius")
        h = _positive(spacing, "spacing")
        T = _pose(pose)
        _check_count(4 * math.pi * (r / h) ** 2 / 0.8 + 12, "sphere", h)
        n = max(12, math.ceil(4 * math.pi * r * r / (0.8 * h * h)))
        i = np.arange(n) + 0.5
        z = 1 - 2 * i / n
        phi = i * math.pi * (3 - math.sqrt(5))
        rho = np.sqrt(1 - z * z)
        pts = r * np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
        return PointCloud._trusted(_apply(pts, T))

    # ------------------------------------------------------- covering of samplers
    @staticmethod
    def box_covering(size: ArrayLike, spacing: float) -> tuple[float, float]:
        """How far the true surface of a :meth:`box` may lie from its samples.

        Returns ``(linear, planar)``, m: ``linear`` is 0; ``planar`` is the largest half
        diagonal of a face's grid cell, so every surface point ``y`` has a sample ``s``
        within it *in the same face (or edge)*, hence ``s - y`` is perpendicular to any
        normal of the surface at ``y``. Used by
        :class:`cloudtraj.geometry.collision.CollisionModel` to inflate distances.
        """
        s = as_float_array(size, "size", shape=(3,))
        h = _positive(spacing, "spacing")
        steps = sorted(v / (max(2, math.ceil(v / h - 1e-9) + 1) - 1) for v in s)
        return 0.0, _up(0.5 * math.hypot(steps[1], steps[2]))

    @staticmethod
    def cylinder_covering(radius: float, length: float, spacing: float) -> tuple[float, float]:
        """How far the true surface of a :meth:`cylinder` may lie from its samples.

        The mantle samples are the vertices of an inscribed prism (``n`` sides) whose
        rectangular faces they cover as a grid, and the cap samples lie in the caps' planes.
        Returns ``(linear, planar)``, m: ``linear`` is the prism's largest gap to the
        cylinder, ``r (1 - cos(pi / n))``; ``planar`` the largest in-plane distance from a
        point of a prism face or cap to its nearest sample there (the half diagonal of a
        mantle cell; on a cap, the worst over radii of the nearest ring's bound
        ``sqrt((rho - rho_k)^2 + 4 rho rho_k sin^2(pi / (2 n_k)))``, evaluated on a fine
        grid of radii plus its step).
        """
        r = _positive(radius, "radius")
        L = _positive(length, "length")
        h = _positive(spacing, "spacing")
        n_ang = max(8, math.ceil(2 * math.pi * r / h - 1e-9))
        chord = 2 * r * math.sin(math.pi / n_ang)
        dz = L / (max(2, math.ceil(L / h - 1e-9) + 1) - 1)
        mantle = 0.5 * math.hypot(chord, dz)
        radii = np.linspace(0.0, r, max(2, math.ceil(r / h - 1e-9) + 1))
        counts = [1] + [max(6, math.ceil(2 * math.pi * rho / h - 1e-9)) for rho in radii[1:-1]]
        counts.append(n_ang)  # the rim is the mantle's end ring
        rho = np.linspace(0.0, r, 4001)
        best = np.full(rho.shape, np.inf)
        for rk, nk in zip(radii, counts, strict=True):
            half = math.sin(math.pi / (2 * nk)) if rk > 0 else 0.0
            w = np.sqrt((rho - rk) ** 2 + 4 * rho * rk * half * half)
            np.minimum(best, w, out=best)
        cap = float(best.max()) + 2 * r / 4000  # the minimum of 1-Lipschitz-ish bounds
        return _up(r * (1 - math.cos(math.pi / n_ang))), _up(max(mantle, cap))

    @staticmethod
    def from_mesh(mesh: Any, spacing: float) -> PointCloud:
        """Sample a triangle mesh surface so that no surface point is far from a sample.

        Every triangle is bisected along its longest edge until all edges are at most
        ``0.6 * spacing`` (every surface point is then within ``0.35 * spacing`` of a
        vertex); the vertices (including all mesh vertices) are then thinned greedily
        so that kept points are at least ``0.65 * spacing`` apart. Result: every point
        of the surface is within ``spacing`` of a sample. Deterministic.

        Parameters
        ----------
        mesh : str, os.PathLike or trimesh.Trimesh
            A mesh file (.stl, .obj, .ply) or a loaded mesh (coordinates in m).
        spacing : float, m
        """
        h = _positive(spacing, "spacing")
        src: str | None = None
        if isinstance(mesh, str | os.PathLike):
            src = str(mesh)
            mesh = _load_mesh(Path(mesh))
        import trimesh

        if not isinstance(mesh, trimesh.Trimesh):
            raise InputError("from_mesh expects a path or a trimesh.Trimesh", value=type(mesh))
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        if len(faces) == 0 or len(verts) == 0:
            raise InputError("mesh has no faces", file=src)
        if not np.isfinite(verts).all():
            raise InputError("mesh vertices contain NaN or inf", file=src)
        if faces.min() < 0 or faces.max() >= len(verts):
            raise InputError("mesh faces index missing vertices", file=src)
        tris = verts[faces]
        _check_mesh_work(tris, 0.6 * h, h, src)
        samples = np.concatenate([verts, _subdivide_vertices(tris, 0.6 * h)])
        kept = _greedy_thin(np.ascontiguousarray(samples), 0.65 * h)
        return PointCloud(samples[kept], source=src)

    # --------------------------------------------------------------------- I/O
    @classmethod
    def load(cls, path: str | os.PathLike[str], *, spacing: float | None = None) -> PointCloud:
        """Load a point cloud (or sample a mesh) from a file; format from the suffix.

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
        p = Path(path)
        suffix = p.suffix.lower()
        name = str(p)
        if suffix not in _CLOUD_SUFFIXES + _MESH_SUFFIXES:
            raise InputError(f"unknown file suffix {suffix!r}; {_EXPECTED}", file=name)
        if not p.is_file():
            raise InputError(f"file not found; {_EXPECTED}", file=name)
        if suffix in (".stl", ".obj"):
            if spacing is None:
                raise InputError("is a mesh; pass spacing= (m) to sample its surface", file=name)
            return cls.from_mesh(p, spacing)
        try:
            if suffix == ".ply":
                pts = _read_ply(p, spacing)
                if isinstance(pts, PointCloud):
                    return pts
            elif suffix == ".pcd":
                pts = _read_pcd(p)
            elif suffix == ".npy":
                pts = _read_npy(p)
            else:
                pts = _read_text(p)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - any parser failure is bad input
            raise InputError(
                f"cannot read {suffix} content ({type(exc).__name__}: {exc}); {_EXPECTED}",
                file=name,
            ) from exc
        return cls(pts, source=name)

    def save(self, path: str | os.PathLike[str], *, binary: bool = True) -> None:
        """Write the cloud; format from the suffix, written atomically.

        The data go to a temporary file in the same folder, which then replaces
        ``path`` (``os.replace``), so a reader never sees a half-written file. The file
        gets the permissions of a plain ``open(path, "w")``: 0o666 less the user's umask.

        Parameters
        ----------
        path : str or os.PathLike
            ``.ply``, ``.pcd``, ``.xyz``, ``.txt``, ``.csv`` or ``.npy``.
        binary : bool
            Binary (default) or ascii encoding for ``.ply`` and ``.pcd``.
        """
        p = Path(path)
        suffix = p.suffix.lower()
        if suffix not in _CLOUD_SUFFIXES:
            raise InputError(
                f"cannot save to suffix {suffix!r}; expected .ply, .pcd, .xyz, .txt, .csv, .npy",
                file=str(p),
            )
        folder = p.parent if str(p.parent) else Path(".")
        if not folder.is_dir():
            raise InputError("folder does not exist", file=str(p))
        from typing import BinaryIO, cast

        from cloudtraj._io import atomic_open

        with atomic_open(p, "wb") as f:
            pts = self._points
            if suffix == ".ply":
                _write_ply(f, pts, binary)
            elif suffix == ".pcd":
                import pypcd4

                enc = pypcd4.Encoding.BINARY if binary else pypcd4.Encoding.ASCII
                pc = pypcd4.PointCloud.from_points(pts, ("x", "y", "z"), (np.float64,) * 3)
                if binary:
                    pc.save(cast("BinaryIO", f), encoding=enc)
                else:
                    f.write(_pcd_ascii(pts))
            elif suffix == ".npy":
                np.save(f, np.asarray(pts))
            else:
                if suffix == ".csv":
                    f.write(b"x,y,z\n")
                np.savetxt(f, pts, fmt="%.17g", delimiter="," if suffix == ".csv" else " ")


def _check_mesh_work(tris: NDArray[np.float64], max_edge: float, h: float, src: str | None) -> None:
    """Refuse a mesh whose sampling would exceed the point cap, before subdividing.

    Bisection to edges <= ``max_edge`` leaves about ``4 area / max_edge^2`` triangles per
    triangle (at least one, and at least ``2 L / max_edge`` for a sliver of longest edge L);
    the thinned cloud keeps about one point per ``(0.65 h)^2`` of area.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.linalg.norm(tris - np.roll(tris, 1, axis=1), axis=2)
        area = 0.5 * np.linalg.norm(
            np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1
        )
        leaves = np.maximum(
            1.0, np.maximum(4.0 * area / max_edge**2, 2.0 * e.max(axis=1) / max_edge)
        )
        raw = 3.0 * float(leaves.sum())
        kept = float(area.sum()) / (0.65 * h) ** 2
    _check_count(kept, "mesh", h, src)
    # the subdivision holds every leaf's three vertices before thinning: allow 4x the cap
    if not raw <= 4.0 * MAX_CLOUD_POINTS:
        raise InputError(
            f"sampling this mesh at spacing {h:g} m would subdivide it into {raw:.3g} vertices "
            f"before thinning, more than {4 * MAX_CLOUD_POINTS:,} (4x the cap of points per "
            "cloud); use a larger spacing or a coarser mesh (or set scale: 0.001 for a file in "
            "millimetres)",
            file=src,
        )


# ---------------------------------------------------------------------- readers
def _header_lines(p: Path, end: bytes, limit: int = 200) -> tuple[list[str], int]:
    """The header lines of a PLY/PCD file up to the line starting with ``end``, and the
    byte offset of the data after it."""
    lines: list[str] = []
    offset = 0
    with open(p, "rb") as f:
        for raw in f:
            offset += len(raw)
            line = raw.decode("ascii", errors="replace").strip()
            lines.append(line)
            if line.startswith(end.decode()):
                return lines, offset
            if len(lines) >= limit:
                break
    raise InputError(
        f"header has no '{end.decode()}' line within its first {limit} lines", file=str(p)
    )


_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


def _ply_header(p: Path) -> tuple[list[tuple[str, int, int | None]], str, int]:
    """PLY header: elements (name, count, row bytes or None with list properties), the
    format and the data offset."""
    lines, offset = _header_lines(p, b"end_header")
    if not lines or lines[0] != "ply":
        raise InputError("not a PLY file (no 'ply' magic line)", file=str(p))
    fmt = ""
    elements: list[tuple[str, int, int | None]] = []
    for line in lines[1:]:
        w = line.split()
        if not w:
            continue
        try:
            if w[0] == "format":
                fmt = w[1]
            elif w[0] == "element":
                elements.append((w[1], int(w[2]), 0))
            elif w[0] == "property" and elements:
                name, count, size = elements[-1]
                if w[1] == "list" or size is None:
                    elements[-1] = (name, count, None)
                else:
                    elements[-1] = (name, count, size + _PLY_SIZES[w[1]])
        except (IndexError, ValueError, KeyError):
            raise InputError(f"bad PLY header line {line[:60]!r}", file=str(p)) from None
    if any(c < 0 for _, c, _ in elements):
        raise InputError("PLY header has a negative element count", file=str(p))
    return elements, fmt, offset


def _check_ply(p: Path) -> int | None:
    """Check a PLY file's body against its header; return the header's vertex count."""
    elements, fmt, offset = _ply_header(p)
    nvert = next((c for n, c, _ in elements if n == "vertex"), None)
    body = p.stat().st_size - offset
    if fmt == "ascii":
        with open(p, "rb") as f:
            f.seek(offset)
            rows = sum(1 for ln in f if ln.strip())
        want = sum(c for _, c, _ in elements)
        if rows != want:
            declared = ", ".join(f"{c} {n}" for n, c, _ in elements)
            raise InputError(
                f"PLY header declares {want} data rows ({declared}) but the file holds {rows}",
                file=str(p),
            )
    elif all(size is not None for _, _, size in elements):
        want = sum(c * (size or 0) for _, c, size in elements)
        if body != want:
            raise InputError(
                f"PLY header declares {want} bytes of data, the file holds {body} "
                "(truncated or wrong counts)",
                file=str(p),
            )
    return nvert


def _up(v: float) -> float:
    """A covering radius rounded up (m): a relative 1e-9 and 1 nm."""
    return float(v) * (1 + 1e-9) + 1e-9


def _read_ply(p: Path, spacing: float | None) -> NDArray[np.float64] | PointCloud:
    import trimesh

    nvert = _check_ply(p)
    obj = trimesh.load(str(p), process=False)
    if isinstance(obj, trimesh.Trimesh) and len(obj.faces) > 0:
        if spacing is None:
            raise InputError(
                "PLY file has faces (a mesh); pass spacing= (m) to sample its surface",
                file=str(p),
            )
        return PointCloud.from_mesh(obj, spacing)
    verts = getattr(obj, "vertices", None)
    if verts is None:
        raise InputError(f"PLY file holds no vertices; {_EXPECTED}", file=str(p))
    if nvert is not None and len(verts) != nvert:
        raise InputError(
            f"PLY header declares {nvert} vertices but {len(verts)} were read", file=str(p)
        )
    return np.asarray(verts, dtype=np.float64)


def _check_pcd(p: Path) -> None:
    """Check a PCD file's body against its header (POINTS, WIDTH x HEIGHT, data size)."""
    import struct

    lines, offset = _header_lines(p, b"DATA")
    head: dict[str, list[str]] = {}
    for line in lines:
        w = line.split()
        if w and not w[0].startswith("#"):
            head[w[0].upper()] = w[1:]
    try:
        points = int(head["POINTS"][0]) if "POINTS" in head else None
        width, height = int(head["WIDTH"][0]), int(head.get("HEIGHT", ["1"])[0])
        sizes = [int(v) for v in head["SIZE"]]
        counts = [int(v) for v in head.get("COUNT", ["1"] * len(sizes))]
        data = head["DATA"][0].lower()
    except (KeyError, IndexError, ValueError):
        raise InputError(
            "PCD header lacks a valid WIDTH, HEIGHT, SIZE or DATA line", file=str(p)
        ) from None
    if points is None:
        points = width * height
    if width * height != points or points < 0:
        raise InputError(
            f"PCD header says POINTS {points} but WIDTH x HEIGHT = {width} x {height}",
            file=str(p),
        )
    row = sum(s * c for s, c in zip(sizes, counts, strict=False))
    body = p.stat().st_size - offset
    if data == "ascii":
        with open(p, "rb") as f:
            f.seek(offset)
            rows = sum(1 for ln in f if ln.strip())
        if rows != points:
            raise InputError(
                f"PCD header says POINTS {points} but the file holds {rows} data rows",
                file=str(p),
            )
    elif data == "binary":
        if body != points * row:
            raise InputError(
                f"PCD header says POINTS {points} ({points * row} bytes of data) but the "
                f"file holds {body} bytes (truncated or wrong count)",
                file=str(p),
            )
    elif data == "binary_compressed":
        with open(p, "rb") as f:
            f.seek(offset)
            sz = f.read(8)
        if len(sz) < 8:
            raise InputError("PCD compressed data is truncated (no size words)", file=str(p))
        packed, unpacked = struct.unpack("<II", sz)
        if unpacked != points * row or body - 8 < packed:
            raise InputError(
                f"PCD header says POINTS {points} ({points * row} bytes) but the compressed "
                f"block holds {unpacked} bytes in {body - 8} of {packed} (truncated or wrong "
                "count)",
                file=str(p),
            )
    else:
        raise InputError(
            f"PCD DATA {data!r} is not ascii, binary or binary_compressed", file=str(p)
        )


def _read_pcd(p: Path) -> NDArray[np.float64]:
    import pypcd4

    _check_pcd(p)
    pc = pypcd4.PointCloud.from_path(p)
    fields = tuple(pc.fields)
    if not all(k in fields for k in ("x", "y", "z")):
        raise InputError(f"PCD file lacks x, y, z fields (has {fields})", file=str(p))
    return np.asarray(pc.numpy(("x", "y", "z")), dtype=np.float64)


def _read_npy(p: Path) -> NDArray[np.float64]:
    arr = np.load(p, allow_pickle=False)
    if arr.dtype.names:
        if not all(k in arr.dtype.names for k in ("x", "y", "z")):
            raise InputError("structured .npy lacks x, y, z fields", file=str(p))
        arr = np.stack([arr["x"], arr["y"], arr["z"]], axis=-1)
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f".npy must hold an (N, 3) array, got shape {arr.shape}", file=str(p))
    return arr


def _read_text(p: Path) -> NDArray[np.float64]:
    with open(p, "rb") as f:
        head = f.read(65536)
    if b"\x00" in head:
        raise InputError("binary content in a text point file (x y z per line)", file=str(p))
    lines = head.decode("utf-8", errors="replace").splitlines()
    lines = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError("point cloud is empty (no points)", file=str(p))
    first = lines[0]
    delim = "," if "," in first or (len(lines) > 1 and "," in lines[1]) else None

    def numeric(line: str) -> bool:
        parts = line.split(delim) if delim else line.split()
        try:
            [float(v) for v in parts[:3]]
        except ValueError:
            return False
        return len(parts) >= 3

    skip = 0 if numeric(first) else 1
    if skip and len(lines) > 1 and not numeric(lines[1]):
        raise InputError(
            "text point file must hold x y z per line (comma or whitespace separated, "
            "optional header row)",
            file=str(p),
        )
    try:
        arr = np.loadtxt(
            p, delimiter=delim, skiprows=skip, usecols=(0, 1, 2), comments="#", ndmin=2
        )
    except ValueError as exc:
        raise InputError(f"text point file must hold x y z per line ({exc})", file=str(p)) from exc
    return arr


def _load_mesh(p: Path) -> Any:
    import trimesh

    if not p.is_file():
        raise InputError("mesh file not found", file=str(p))
    try:
        mesh = trimesh.load(str(p), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read mesh ({type(exc).__name__}: {exc})", file=str(p)) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError("file holds no triangle mesh", file=str(p))
    return mesh


# ---------------------------------------------------------------------- writers
def _write_ply(f: Any, pts: NDArray[np.float64], binary: bool) -> None:
    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\ncomment cloudtraj point cloud, metres\n"
        f"element vertex {len(pts)}\nproperty double x\nproperty double y\n"
        "property double z\nend_header\n"
    )
    f.write(header.encode("ascii"))
    if binary:
        f.write(np.ascontiguousarray(pts, dtype="<f8").tobytes())
    else:
        np.savetxt(f, pts, fmt="%.17g")


def _pcd_ascii(pts: NDArray[np.float64]) -> bytes:
    import io

    header = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n"
    )
    buf = io.BytesIO()
    buf.write(header.encode("ascii"))
    np.savetxt(buf, pts, fmt="%.17g")
    return buf.getvalue()


# ----------------------------------------------------------------- geometry aux
def _hull_vertices(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    from scipy.spatial import ConvexHull, QhullError

    uniq = np.unique(pts, axis=0)
    if len(uniq) == 1:
        return uniq.copy()
    if len(uniq) >= 4:
        try:
            hull = ConvexHull(uniq)
            return uniq[np.sort(hull.vertices)].copy()
        except (QhullError, ValueError):
            pass
    centred = uniq - uniq.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(float(sv[0]), 1e-300)
    if len(uniq) >= 3 and sv[1] > 1e-9 * scale:
        uv = centred @ vt[:2].T
        try:
            hull2 = ConvexHull(uv)
            idx = hull2.vertices
            # keep every point that is extreme along x, y or z as well (robustness)
            extra = np.concatenate([np.argmin(uniq, axis=0), np.argmax(uniq, axis=0)])
            return uniq[np.unique(np.concatenate([idx, extra]))].copy()
        except (QhullError, ValueError):
            pass
    t = centred @ vt[0]
    idx = np.unique([int(np.argmin(t)), int(np.argmax(t))])
    extra = np.concatenate([np.argmin(uniq, axis=0), np.argmax(uniq, axis=0)])
    return uniq[np.unique(np.concatenate([idx, extra]))].copy()


def _subdivide_vertices(tris: NDArray[np.float64], max_edge: float) -> NDArray[np.float64]:
    """Bisect triangles along their longest edge until every edge is <= max_edge.

    Returns the vertices of all resulting triangles (with duplicates).
    """
    done: list[NDArray[np.float64]] = []
    work = tris
    while len(work):
        e0 = np.linalg.norm(work[:, 1] - work[:, 2], axis=1)
        e1 = np.linalg.norm(work[:, 2] - work[:, 0], axis=1)
        e2 = np.linalg.norm(work[:, 0] - work[:, 1], axis=1)
        el = np.stack([e0, e1, e2], axis=1)
        big = el.max(axis=1) > max_edge
        done.append(work[~big].reshape(-1, 3))
        work = work[big]
        if not len(work):
            break
        k = np.argmax(el[big], axis=1)  # edge opposite vertex k is longest
        n = len(work)
        r = np.arange(n)
        a = work[r, k]
        b = work[r, (k + 1) % 3]
        c = work[r, (k + 2) % 3]
        m = 0.5 * (b + c)
        work = np.concatenate([np.stack([a, b, m], axis=1), np.stack([a, m, c], axis=1)])
    return np.concatenate(done) if done else np.empty((0, 3))


@numba.njit(cache=True)
def _greedy_thin_kernel(
    pts: NDArray[np.float64],
    order: NDArray[np.int64],
    cell: NDArray[np.int64],
    ukeys: NDArray[np.int64],
    radius: float,
    dims: NDArray[np.int64],
) -> NDArray[np.bool_]:  # pragma: no cover - compiled
    n = pts.shape[0]
    nk = ukeys.shape[0]
    # kept points per cell as linked lists
    head = np.full(nk, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    kept = np.zeros(n, np.bool_)
    r2 = radius * radius
    for i in range(n):
        ix, iy, iz = cell[i, 0], cell[i, 1], cell[i, 2]
        ok = True
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    jx, jy, jz = ix + dx, iy + dy, iz + dz
                    if jx < 0 or jy < 0 or jz < 0 or jx >= dims[0] or jy >= dims[1]:
                        continue
                    if jz >= dims[2]:
                        continue
                    key = (jx * dims[1] + jy) * dims[2] + jz
                    pos = np.searchsorted(ukeys, key)
                    if pos >= nk or ukeys[pos] != key:
                        continue
                    j = head[pos]
                    while j >= 0:
                        d0 = pts[i, 0] - pts[j, 0]
                        d1 = pts[i, 1] - pts[j, 1]
                        d2 = pts[i, 2] - pts[j, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2:
                            ok = False
                            break
                        j = nxt[j]
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            kept[i] = True
            pos = order[i]
            nxt[i] = head[pos]
            head[pos] = i
    return kept


def _greedy_thin(pts: NDArray[np.float64], radius: float) -> NDArray[np.int64]:
    """Indices of a greedy subset with pairwise distance >= radius covering all points.

    Every input point is within ``radius`` of a kept point. Points are visited in
    input order (deterministic).
    """
    lo = pts.min(axis=0)
    cell = np.floor((pts - lo) / radius).astype(np.int64)
    dims = cell.max(axis=0) + 1
    keys = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    ukeys, inv = np.unique(keys, return_inverse=True)
    kept = _greedy_thin_kernel(pts, inv.astype(np.int64), cell, ukeys, radius, dims)
    return np.flatnonzero(kept)
