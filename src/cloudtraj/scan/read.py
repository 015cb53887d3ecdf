"""Reading scans: every format, chunk by chunk, voxelized as it is read.

A scan of a whole cell may hold tens of millions of points, far past the
:data:`~cloudtraj.geometry.pointcloud.MAX_CLOUD_POINTS` bound of the clouds a cell file
samples. It is never held whole: the formats that can be read in pieces (binary PLY,
NPY, LAS/LAZ) go through in chunks of :data:`CHUNK_POINTS` points, each cropped and
folded into a :class:`VoxelGrid` (occupied voxel keys, point counts and coordinate sums)
before the next is read. The others (ascii PLY, PCD, XYZ/TXT/CSV, E57) are read whole.
Either way the points a read would hold at once are counted from the file's header
first and refused, before anything is allocated, when they would take more than
``max_bytes`` (8 bytes per coordinate).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import InputError
from cloudtraj.geometry.pointcloud.sniff import check_kind

__all__ = [
    "CHUNK_POINTS",
    "DEFAULT_MAX_BYTES",
    "SCAN_SUFFIXES",
    "LasLayout",
    "ScanPoint",
    "VoxelGrid",
    "las_layout",
    "read_points_in",
    "read_voxels",
    "scan_point_count",
]

#: the suffixes ``cloudtraj scan`` reads
SCAN_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy", ".e57", ".las", ".laz")
#: points read at a time from a streamable format
CHUNK_POINTS = 2_000_000
#: default bound on the memory of the points read at once, bytes (2 GiB)
DEFAULT_MAX_BYTES = 2 * 1024**3
#: voxel keys pack three signed 21-bit integers into one int64
_KEY_BITS = 21
_KEY_HALF = 1 << (_KEY_BITS - 1)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ScanPoint:
    """One point of a scan file, for the messages: ``file``, its ``index`` in the file
    (from 0), its ``raw`` coordinates in file units and its ``distance`` from the cell
    frame's origin along the farthest axis, m (after the scale and the transform)."""

    file: str
    index: int
    raw: tuple[float, ...]
    distance: float


@dataclass(frozen=True)
class VoxelGrid:
    """The occupied voxels of a scan, in the scan's frame after its scale.

    keys : (V,) int64, sorted — the packed integer voxel coordinates (see :meth:`key_of`)
    counts : (V,) int64 — scan points in each voxel
    centroids : (V, 3) float, m — mean of each voxel's points
    size : float, m — the voxel edge
    n_points : int — points read (after the crop)
    n_cropped : int — points outside the crop box, dropped while reading
    lo, hi : (3,) float, m — extent of the points read (after the crop)
    farthest : the point read (after the crop) farthest from the origin along an axis
    """

    keys: NDArray[np.int64]
    counts: NDArray[np.int64]
    centroids: F64
    size: float
    n_points: int
    n_cropped: int
    lo: F64
    hi: F64
    farthest: ScanPoint | None = None

    def centres(self) -> F64:
        """(V, 3) float, m — the voxel centres; every scan point lies within
        ``sqrt(3) / 2 * size`` of its voxel's centre."""
        return (_unpack(self.keys).astype(np.float64) + 0.5) * self.size

    def key_of(self, points: F64) -> NDArray[np.int64]:
        """(N,) int64 — the packed voxel key of each of ``points`` (N, 3), m."""
        return _pack(np.floor(np.asarray(points, dtype=np.float64) / self.size).astype(np.int64))

    def index_of(self, points: F64) -> NDArray[np.int64]:
        """(N,) int64 — the index of each point's voxel, or -1 where it holds no scan point."""
        k = self.key_of(points)
        i = np.searchsorted(self.keys, k)
        i = np.minimum(i, len(self.keys) - 1)
        return np.where(self.keys[i] == k, i, -1).astype(np.int64)


def _pack(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    if ijk.size and (ijk.min() < -_KEY_HALF or ijk.max() >= _KEY_HALF):
        raise InputError(
            f"the scan spans more than {2 * _KEY_HALF:,} voxels along an axis; "
            "check --scale (a millimetre scan needs 0.001) or use a larger --voxel"
        )
    u = (ijk + _KEY_HALF).astype(np.int64)
    return (u[:, 0] << (2 * _KEY_BITS)) | (u[:, 1] << _KEY_BITS) | u[:, 2]


def _unpack(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    mask = (1 << _KEY_BITS) - 1
    return np.stack(
        [(keys >> (2 * _KEY_BITS)) & mask, (keys >> _KEY_BITS) & mask, keys & mask], axis=1
    ) - np.int64(_KEY_HALF)


def scan_point_count(path: str | os.PathLike[str]) -> tuple[int, bool]:
    """The number of points a scan file declares, and whether it is read in chunks.

    Read from the header alone (a text file: estimated from its size, 12 bytes a point
    at the least), so that an oversized scan is refused before it is read.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    name = str(p)
    if suffix not in SCAN_SUFFIXES:
        raise InputError(
            f"unknown scan suffix {suffix!r}; expected one of {', '.join(SCAN_SUFFIXES)}",
            file=name,
        )
    if not p.is_file():
        raise InputError("scan file not found", file=name)
    if p.stat().st_size == 0:
        raise InputError("the scan file is empty", file=name)
    check_kind(p)  # not what its suffix says: refused before a library reads it
    if suffix == ".npy":
        arr = _npy(p)
        return int(arr.shape[0]), True
    if suffix == ".ply":
        layout = _ply_layout(p)
        return layout[0], layout[1] is not None
    if suffix in (".las", ".laz"):
        return _las_count(p), True
    if suffix == ".e57":
        return _e57_count(p), False
    if suffix == ".pcd":
        return _pcd_count(p), False
    return max(1, p.stat().st_size // 12), False


def read_voxels(
    paths: list[str | os.PathLike[str]] | list[Path],
    voxel: float,
    *,
    scale: float = 1.0,
    transform: F64 | None = None,
    crop: F64 | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    progress: object = None,
) -> VoxelGrid:
    """Read scans into one :class:`VoxelGrid`.

    Parameters
    ----------
    paths : list of path
        Scan files (:data:`SCAN_SUFFIXES`), all in the same frame and unit.
    voxel : float, m
        The voxel edge.
    scale : float
        Metres per file unit (0.001 for a millimetre scan).
    transform : (4, 4) float, optional
        Applied to the scaled points before voxelization (the scan frame to the cell frame).
    crop : (2, 3) float, m, optional
        Keep only points within this box (min row, max row), in the transformed frame.
    max_bytes : int
        Bound on the memory of the points held at once (8 bytes a coordinate).
    progress : callable, optional
        Called as ``progress(points_read, points_total)`` after each chunk.

    Raises
    ------
    InputError
        An unreadable, empty or truncated file (naming it), or one over ``max_bytes``.
    """
    if not (np.isfinite(voxel) and voxel > 0):
        raise InputError("must be a positive number of metres", field="voxel", value=voxel)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError("must be a positive number (metres per file unit)", field="scale")
    counts = [scan_point_count(p) for p in paths]
    total = sum(c for c, _ in counts)
    for p, (c, chunked) in zip(paths, counts, strict=True):
        held = min(c, CHUNK_POINTS) if chunked else c
        if held * 24 > max_bytes:
            raise InputError(
                f"holds {c:,} points: reading it whole would take {held * 24 / 2**30:.2f} GiB, "
                f"over the bound of {max_bytes / 2**30:.2f} GiB (--max-memory); convert it to "
                "binary PLY, NPY or LAS, which are read in chunks",
                file=str(p),
            )
    keys_acc: list[NDArray[np.int64]] = []
    cnt_acc: list[NDArray[np.int64]] = []
    sum_acc: list[F64] = []
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    n_read = n_cropped = 0
    bound = _KEY_HALF * float(voxel)  # the reach of the voxel keys, m
    far: ScanPoint | None = None
    for p in paths:
        got = 0
        for chunk in _chunks(Path(p)):
            raw = np.asarray(chunk, dtype=np.float64).reshape(-1, 3)
            pts = raw * scale
            if not np.all(np.isfinite(pts)):
                i = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
                raise InputError(
                    f"point {got + i:,} (counting from 0) is {_xyz(raw[i])}: every "
                    "coordinate must be a finite number", file=str(p), field=f"points[{got + i}]",
                )  # fmt: skip
            if transform is not None:
                pts = pts @ transform[:3, :3].T + transform[:3, 3]
            inside = None
            if crop is not None:
                inside = np.all((pts >= crop[0]) & (pts <= crop[1]), axis=1)
            reach = np.max(np.abs(pts), axis=1) if len(pts) else np.zeros(0)
            if inside is not None:
                reach = np.where(inside, reach, 0.0)
            if len(reach):
                i = int(np.argmax(reach))
                if far is None or reach[i] > far.distance:
                    far = ScanPoint(str(p), got + i, tuple(raw[i].tolist()), float(reach[i]))
                if reach[i] >= bound:
                    raise InputError(
                        f"point {got + i:,} (counting from 0) is {_xyz(raw[i])} in file units, "
                        f"{_xyz(pts[i])} m in the robot base frame (after --scale and --base): "
                        f"{reach[i]:,.6g} m from the base along an axis, past the bound of "
                        f"{bound:,.6g} m (2^20 voxels of {voxel:g} m); a stray return? crop it "
                        "(--crop) or remove it", file=str(p), field=f"points[{got + i}]",
                    )  # fmt: skip
            got += len(pts)
            if inside is not None:
                n_cropped += int(len(pts) - inside.sum())
                pts = pts[inside]
            n_read += len(pts)
            if len(pts):
                lo = np.minimum(lo, pts.min(axis=0))
                hi = np.maximum(hi, pts.max(axis=0))
                fk, fc, fs = _fold(pts, voxel)
                keys_acc.append(fk)
                cnt_acc.append(fc)
                sum_acc.append(fs)
            if callable(progress):
                progress(n_read + n_cropped, total)
        if got == 0:
            raise InputError("the scan holds no points", file=str(p), field="points")
    if n_read == 0:
        raise InputError("no scan point lies within the crop box", field="crop")
    keys, inv = np.unique(np.concatenate(keys_acc), return_inverse=True)
    cnt = np.bincount(inv, weights=np.concatenate(cnt_acc)).astype(np.int64)
    sums = np.concatenate(sum_acc)
    cen = np.stack([np.bincount(inv, weights=sums[:, j]) for j in range(3)], axis=1)
    return VoxelGrid(
        keys, cnt, cen / cnt[:, None], float(voxel), n_read, n_cropped, lo, hi, farthest=far
    )


def read_points_in(
    paths: list[str | os.PathLike[str]] | list[Path],
    grid: VoxelGrid,
    voxels: NDArray[np.int64],
    *,
    scale: float = 1.0,
    transform: F64 | None = None,
    crop: F64 | None = None,
    below: tuple[F64, float] | None = None,
) -> tuple[F64, NDArray[np.int64]]:
    """The scan points of some voxels, read again: a second pass over files that
    :func:`read_voxels` read into ``grid`` with the same ``scale``, ``transform`` and
    ``crop`` (so that each point falls in the voxel it was counted in).

    voxels : (k,) int64, sorted — indices into the grid's voxels.
    below : (plane (4,), h), optional — the voxels lie within ``h`` m above the plane
        ``n . x + d = 0`` (or below it): points higher are passed over without a look-up.

    Returns (points (m, 3) float, m, cell frame; their voxels (m,) int64, indices into
    the grid), in file order.
    """
    want = grid.keys[np.asarray(voxels, dtype=np.int64)]
    pts_acc: list[F64] = []
    vox_acc: list[NDArray[np.int64]] = []
    if len(want) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    for p in paths:
        for chunk in _chunks(Path(p)):
            pts = np.asarray(chunk, dtype=np.float64).reshape(-1, 3) * scale
            if transform is not None:
                pts = pts @ transform[:3, :3].T + transform[:3, 3]
            if crop is not None:
                pts = pts[np.all((pts >= crop[0]) & (pts <= crop[1]), axis=1)]
            if below is not None:
                pts = pts[pts @ below[0][:3] + below[0][3] <= below[1]]
            k = grid.key_of(pts)
            at = np.minimum(np.searchsorted(want, k), len(want) - 1)
            hit = want[at] == k
            pts_acc.append(pts[hit])
            vox_acc.append(np.asarray(voxels, dtype=np.int64)[at[hit]])
    return np.concatenate(pts_acc), np.concatenate(vox_acc)


def _xyz(v: F64) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in v) + ")"


def _fold(pts: F64, voxel: float) -> tuple[NDArray[np.int64], NDArray[np.int64], F64]:
    """Voxel keys, counts and coordinate sums of one chunk."""
    keys = _pack(np.floor(pts / voxel).astype(np.int64))
    k, inv, c = np.unique(keys, return_inverse=True, return_counts=True)
    s = np.stack([np.bincount(inv, weights=pts[:, j], minlength=len(k)) for j in range(3)], 1)
    return k.astype(np.int64), c.astype(np.int64), s.astype(np.float64)


# ---------------------------------------------------------------- the formats
def _chunks(p: Path) -> Iterator[F64]:
    suffix = p.suffix.lower()
    if suffix == ".npy":
        arr = _npy(p)
        for i in range(0, len(arr), CHUNK_POINTS):
            yield np.asarray(arr[i : i + CHUNK_POINTS, :3], dtype=np.float64)
        return
    if suffix == ".ply":
        n, dtype, offset = _ply_layout(p)
        if dtype is not None:
            mm = np.memmap(p, dtype=dtype, mode="r", offset=offset, shape=(n,))
            for i in range(0, n, CHUNK_POINTS):
                part = mm[i : i + CHUNK_POINTS]
                yield np.stack([part["x"], part["y"], part["z"]], axis=1).astype(np.float64)
            return
    if suffix in (".las", ".laz"):
        yield from _las_chunks(p)
        return
    if suffix == ".e57":
        yield _e57_points(p)
        return
    from cloudtraj.geometry.pointcloud import PointCloud

    yield PointCloud.load(p).points


def _npy(p: Path) -> np.ndarray:
    try:
        arr = np.load(p, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"cannot read the .npy file ({exc})", file=str(p)) from None
    if arr.ndim != 2 or arr.shape[1] < 3 or arr.dtype.kind not in "fiu":
        raise InputError(
            f"expected a numeric (N, 3) array, got {arr.dtype} {arr.shape}", file=str(p)
        )
    if arr.shape[0] == 0:
        raise InputError("the scan holds no points", file=str(p), field="shape")
    offset = int(getattr(arr, "offset", 0))
    size = p.stat().st_size
    if size != offset + arr.nbytes:
        raise InputError(
            f"the header's shape {arr.shape} takes {arr.nbytes:,} bytes but the file holds "
            f"{size - offset:,} after its header: the rows past the shape would be lost",
            file=str(p), field="shape",
        )  # fmt: skip
    return arr


_PLY_TYPES = {
    "char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1", "short": "i2", "ushort": "u2",
    "int16": "i2", "uint16": "u2", "int": "i4", "uint": "u4", "int32": "i4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


def _ply_layout(p: Path) -> tuple[int, np.dtype | None, int]:
    """(vertex count, structured dtype of a vertex row or None, data offset) of a PLY
    file; the dtype is None where the file is not streamable (ascii, faces first, lists)."""
    with open(p, "rb") as f:
        head = f.read(65536)
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise InputError("not a PLY file (no 'ply' magic or no end_header)", file=str(p))
    nl = head.find(b"\n", end)
    offset = nl + 1 if nl >= 0 else len(head)
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str]] | None]] = []
    seen: list[set[str]] = [set()]  # the property names of each element
    for raw in head[:end].decode("ascii", "replace").splitlines():
        w = raw.split()
        if not w:
            continue
        if w[0] == "format" and len(w) > 1:
            fmt = w[1]
        elif w[0] == "element" and len(w) > 2:
            if any(e[0] == w[1] for e in elements):
                raise InputError(
                    f"the PLY header declares element {w[1][:40]!r} twice",
                    file=str(p), field=f"element {w[1][:40]}",
                )  # fmt: skip
            try:
                elements.append((w[1], int(w[2]), []))
            except ValueError:
                raise InputError(f"bad PLY header line {raw[:60]!r}", file=str(p)) from None
            seen.append(set())
        elif w[0] == "property" and elements:
            props = elements[-1][2]
            if w[-1] in seen[-1]:
                raise InputError(
                    f"the PLY header declares property {w[-1][:40]!r} of element "
                    f"{elements[-1][0][:40]!r} twice",
                    file=str(p), field=f"element {elements[-1][0][:40]}.property {w[-1][:40]}",
                )  # fmt: skip
            seen[-1].add(w[-1])
            if w[1] == "list" or props is None or len(w) < 3 or w[1] not in _PLY_TYPES:
                elements[-1] = (elements[-1][0], elements[-1][1], None)
            else:
                props.append((w[2], _PLY_TYPES[w[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(
            "the PLY header's format is not ascii, binary_little_endian or binary_big_endian",
            file=str(p), field="format", value=fmt[:40],
        )  # fmt: skip
    vert = next((e for e in elements if e[0] == "vertex"), None)
    if vert is None or vert[1] <= 0:
        raise InputError("the PLY file declares no vertices", file=str(p), field="element vertex")
    streamable = (
        fmt in ("binary_little_endian", "binary_big_endian")
        and elements[0][0] == "vertex"
        and vert[2] is not None
        and {"x", "y", "z"} <= {n for n, _ in vert[2]}
    )
    if not streamable:
        return vert[1], None, offset
    assert vert[2] is not None
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(n, order + t) for n, t in vert[2]])
    need = offset + vert[1] * dtype.itemsize
    size = p.stat().st_size
    if size < need or (len(elements) == 1 and size != need):
        # with the vertices alone, more bytes are vertices the count leaves out
        held, extra = divmod(size - offset, dtype.itemsize)
        raise InputError(
            f"the PLY header declares {vert[1]:,} vertices ({need - offset:,} bytes) but the "
            f"file holds {size - offset:,} bytes of data ({held:,} vertices"
            + (f" and {extra} bytes" if extra else "")
            + ("): it is truncated, or its count inflated" if size < need
               else "): its count is deflated, the vertices past it would be lost"),
            file=str(p), field="element vertex",
        )  # fmt: skip
    return vert[1], dtype, offset


def _pcd_count(p: Path) -> int:
    with open(p, "rb") as f:
        head = f.read(4096).decode("ascii", "replace")
    for line in head.splitlines():
        w = line.split()
        if len(w) == 2 and w[0] == "POINTS":
            try:
                return int(w[1])
            except ValueError:
                break
    raise InputError("not a PCD file (no POINTS line in its header)", file=str(p))


#: the least record length of each LAS point format (0-10), bytes
_LAS_RECORD = {0: 20, 1: 28, 2: 26, 3: 34, 4: 57, 5: 63, 6: 30, 7: 36, 8: 38, 9: 59, 10: 67}
#: the public header's least size by LAS minor version, bytes
_LAS_HEADER = {0: 227, 1: 227, 2: 227, 3: 235, 4: 375}


@dataclass(frozen=True)
class LasLayout:
    """What a LAS/LAZ file's public header declares, checked against the file.

    count : points declared. compressed : LAZ. offset : the first point record, bytes.
    record : bytes per point record. end : where the point records end (the first
    extended VLR, or the file's end), bytes.
    """

    count: int
    compressed: bool
    offset: int
    record: int
    end: int


def las_layout(p: Path) -> LasLayout:
    """The layout of a LAS/LAZ file from its public header, every field a reader relies
    on checked against the file before laspy sees it.

    Checked: the signature and version (1.0-1.4), the header size, the compression
    against the suffix (a .las file holds uncompressed points, a .laz file LAZ), the
    offset of the points (within the file, after the header and the VLRs, each of which is
    walked), the point format and record length, the scales (finite, non-zero), and the point count:
    in a LAS file, the point records must fill the bytes between the offset and the end
    exactly (fewer is a cut file or an inflated count, more a deflated one whose extra
    points would be lost); in a LAZ file, the chunk table must lie within the file and,
    with chunks of a fixed size, hold as many chunks as the count fills.

    Raises
    ------
    InputError
        Naming the file, the header field, what it declares and what the file holds.
    """
    import struct

    name = str(p)
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(375)

    def bad(msg: str, fld: str) -> InputError:
        return InputError(msg, file=name, field=fld)

    if not head.startswith(b"LASF"):
        raise bad("not a LAS file (no 'LASF' signature)", "file_signature")
    if len(head) < 227:
        raise bad(
            f"the file holds {size:,} bytes, fewer than a LAS public header (227 bytes): it "
            "is cut", "header_size",
        )  # fmt: skip
    major, minor = head[24], head[25]
    if major != 1 or minor > 4:
        raise bad(f"LAS version {major}.{minor} is not 1.0 to 1.4", "version")
    hsize, offset, nvlr = struct.unpack_from("<HII", head, 94)
    fmt_id, record, legacy = struct.unpack_from("<BHI", head, 104)
    if not _LAS_HEADER[minor] <= hsize <= min(size, 4096):
        raise bad(
            f"header size {hsize:,} bytes: a LAS {major}.{minor} header takes "
            f"{_LAS_HEADER[minor]} bytes at least, within the file's {size:,}", "header_size",
        )  # fmt: skip
    if len(head) < _LAS_HEADER[minor]:
        raise bad(f"the LAS {major}.{minor} header is cut at {len(head)} bytes", "header_size")
    if not hsize <= offset <= size:
        raise bad(
            f"the points start at byte {offset:,}, outside the file ({size:,} bytes) or "
            f"inside its {hsize}-byte header", "offset_to_point_data",
        )  # fmt: skip
    if nvlr * 54 > offset - hsize:
        raise bad(
            f"declares {nvlr:,} VLRs of 54 bytes at least, which do not fit the "
            f"{offset - hsize:,} bytes between the header and the points",
            "number_of_vlrs",
        )  # fmt: skip
    compressed = bool(fmt_id & 0xC0)
    base = fmt_id & 0x3F
    suffix = p.suffix.lower()
    if suffix in (".las", ".laz") and compressed != (suffix == ".laz"):
        raise bad(
            f"is not a {suffix[1:].upper()} file: its points are "
            + ("LAZ-compressed (name it .laz)" if compressed else "not compressed (name it .las)")
            + f"; point format id {fmt_id}", "point_format",
        )  # fmt: skip
    if base not in _LAS_RECORD:
        raise bad(f"point format {base} is not one of LAS's 0 to 10", "point_format")
    if record < _LAS_RECORD[base]:
        raise bad(
            f"point records of {record} bytes are shorter than point format {base}'s "
            f"{_LAS_RECORD[base]}", "point_data_record_length",
        )  # fmt: skip
    scales = struct.unpack_from("<3d", head, 131)
    offsets = struct.unpack_from("<3d", head, 155)
    if not all(np.isfinite(v) and v != 0 for v in scales) or not all(
        np.isfinite(v) for v in offsets
    ):
        raise bad(
            f"scales {scales} and offsets {offsets}: expected finite numbers, the scales "
            "non-zero", "scales",
        )  # fmt: skip
    count, end = legacy, size
    if minor >= 3:
        (wave,) = struct.unpack_from("<Q", head, 227)
        if offset < wave < end:
            end = wave
    if minor >= 4:
        first_evlr, n_evlr, count = struct.unpack_from("<QIQ", head, 235)
        if legacy not in (0, count):
            raise bad(
                f"the legacy point count {legacy:,} disagrees with the point count {count:,}",
                "legacy_point_count",
            )  # fmt: skip
        if n_evlr:
            if not offset <= first_evlr <= size - 60 * n_evlr:
                raise bad(
                    f"{n_evlr:,} extended VLRs starting at byte {first_evlr:,} do not fit "
                    f"between the points (byte {offset:,}) and the file's end ({size:,})",
                    "start_of_first_evlr",
                )  # fmt: skip
            end = min(end, first_evlr)
    vlrs = _las_vlrs(p, hsize, nvlr, offset)
    if count <= 0:
        raise bad("the scan holds no points (the header declares 0)", "point_count")
    if not compressed:
        area = end - offset
        held, extra = divmod(area, record)
        if area != count * record:
            more = f"{held:,} records of {record} bytes" + (
                f" and {extra} bytes that are no whole record" if extra else ""
            )
            why = (
                "it is cut short or its count is inflated"
                if area < count * record
                else "its count is deflated: the points past it would be lost"
            )
            raise bad(
                f"the header declares {count:,} points ({count * record:,} bytes) but the "
                f"file holds {more} ({area:,} bytes): {why}", "point_count",
            )  # fmt: skip
        return LasLayout(count, False, offset, record, end)
    laszip = vlrs.get((b"laszip encoded", 22204))
    if laszip is None or len(laszip) < 16:
        raise bad("a compressed point format without the LASzip VLR", "point_format")
    (chunk,) = struct.unpack_from("<I", laszip, 12)
    with open(p, "rb") as f:
        f.seek(offset)
        ptr = f.read(8)
        (table,) = struct.unpack("<q", ptr) if len(ptr) == 8 else (-2,)
        if not offset + 8 <= table <= end - 8:
            raise bad(
                f"the LAZ chunk table's offset ({table:,}) lies outside the points "
                f"(bytes {offset + 8:,} to {end:,}): the file is cut short", "point_count",
            )  # fmt: skip
        f.seek(table)
        _, n_chunks = struct.unpack("<II", f.read(8))
    if chunk != 0xFFFFFFFF and chunk > 0:
        want = -(-count // chunk)
        if n_chunks != want:
            raise bad(
                f"the header declares {count:,} points, {want:,} chunk(s) of {chunk:,}, but "
                f"the file holds {n_chunks:,} chunk(s): its count is "
                f"{'inflated' if n_chunks < want else 'deflated'}", "point_count",
            )  # fmt: skip
    return LasLayout(count, True, offset, record, end)


def _las_vlrs(p: Path, start: int, n: int, end: int) -> dict[tuple[bytes, int], bytes]:
    """The VLRs of a LAS file (user id, record id) -> data, each header walked and checked
    to end before the points (``end``); laspy trusts their lengths."""
    import struct

    out: dict[tuple[bytes, int], bytes] = {}
    with open(p, "rb") as f:
        f.seek(start)
        pos = start
        for i in range(n):
            h = f.read(54)
            if len(h) < 54 or pos + 54 > end:
                raise InputError(
                    f"VLR {i} of {n} starts at byte {pos:,}, past the points' offset {end:,}",
                    file=str(p), field="number_of_vlrs",
                )  # fmt: skip
            user = h[2:18].rstrip(b"\0")
            rid, length = struct.unpack_from("<HH", h, 18)
            pos += 54 + length
            if pos > end:
                raise InputError(
                    f"VLR {i} ({length:,} bytes) runs past the points' offset {end:,}",
                    file=str(p), field="number_of_vlrs",
                )  # fmt: skip
            data = f.read(length) if user == b"laszip encoded" else b""
            if length and not data:
                f.seek(pos)
            out[(user, rid)] = data
    return out


def _las_count(p: Path) -> int:
    return las_layout(p).count


def _las_chunks(p: Path) -> Iterator[F64]:
    import laspy

    lay = las_layout(p)
    got = 0
    try:
        with laspy.open(p) as f:
            if int(f.header.point_count) != lay.count:  # pragma: no cover - laspy's reading
                raise InputError(
                    f"laspy reads a count of {int(f.header.point_count):,} points, the header "
                    f"declares {lay.count:,}", file=str(p), field="point_count",
                )  # fmt: skip
            for pts in f.chunk_iterator(CHUNK_POINTS):
                got += len(pts)
                yield np.stack([pts.x, pts.y, pts.z], axis=1).astype(np.float64)
    except (laspy.errors.LaspyException, OSError, ValueError, RuntimeError) as exc:
        if isinstance(exc, InputError):
            raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"cannot read the LAS points ({first}) after {got:,} of the {lay.count:,} declared: "
            "the file is cut short, damaged, or its point count inflated",
            file=str(p), field="point_count",
        ) from None  # fmt: skip
    if got != lay.count:
        raise InputError(
            f"the header declares {lay.count:,} points but {got:,} were read",
            file=str(p), field="point_count",
        )  # fmt: skip


def _e57_error(exc: BaseException) -> str:
    """libE57Format's error as one line: its first (the rest is its debug dump: source
    files, line numbers, function names)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0][:200] if lines else type(exc).__name__


def _e57_check(p: Path) -> None:
    """Check an E57 file's header against the file before libE57 reads it: the
    signature, the physical length (the file's size: a cut file is named as such), the
    page size (1024) and where the XML section lies."""
    import struct

    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(48)
    if len(head) < 48 or not head.startswith(b"ASTM-E57"):
        raise InputError(
            f"not an E57 file: {size:,} bytes, no 48-byte header starting 'ASTM-E57'",
            file=str(p), field="header",
        )  # fmt: skip
    _, _, length, xml_at, xml_len, page = struct.unpack_from("<IIQQQQ", head, 8)
    if length != size:
        raise InputError(
            f"the header declares {length:,} bytes but the file holds {size:,}"
            + (": it is cut short" if size < length else ""),
            file=str(p), field="filePhysicalLength",
        )  # fmt: skip
    if page != 1024:
        raise InputError(
            f"page size {page:,}: E57 files have pages of 1024 bytes", file=str(p), field="pageSize"
        )
    if not (48 <= xml_at < size and 0 < xml_len <= size):
        raise InputError(
            f"the XML section ({xml_len:,} bytes at byte {xml_at:,}) lies outside the file "
            f"({size:,} bytes)", file=str(p), field="xmlPhysicalOffset",
        )  # fmt: skip


def _e57_open(p: Path):  # type: ignore[no-untyped-def]
    import pye57

    _e57_check(p)
    try:
        return pye57.E57(str(p))
    except Exception as exc:  # libE57Format raises its own untyped errors  # noqa: BLE001
        raise InputError(f"cannot read the E57 file: {_e57_error(exc)}", file=str(p)) from None


def _e57_count(p: Path) -> int:
    e = _e57_open(p)
    try:
        try:
            n = sum(int(e.get_header(i).point_count) for i in range(e.scan_count))
        except Exception as exc:  # noqa: BLE001 - as above
            raise InputError(
                f"cannot read the E57 scan headers: {_e57_error(exc)}", file=str(p),
                field="data3D",
            ) from None  # fmt: skip
    finally:
        e.close()
    if n <= 0:
        raise InputError("the scan holds no points", file=str(p), field="data3D")
    return n


def _e57_points(p: Path) -> F64:
    """Every scan of an E57 file, each moved by its own pose into the file's frame."""
    e = _e57_open(p)
    try:
        parts = []
        for i in range(e.scan_count):
            where = f"data3D[{i}]"
            try:
                want = int(e.get_header(i).point_count)
                d = e.read_scan(i, ignore_missing_fields=True, transform=True)
            except Exception as exc:  # noqa: BLE001 - as above
                raise InputError(
                    f"cannot read scan {i} of the E57 file: {_e57_error(exc)}",
                    file=str(p), field=where,
                ) from None  # fmt: skip
            axes = ("cartesianX", "cartesianY", "cartesianZ")
            if not all(k in d for k in axes):
                raise InputError(
                    "holds no cartesianX, cartesianY, cartesianZ (only cartesian points "
                    "are read; convert spherical ones)", file=str(p), field=where,
                )  # fmt: skip
            xyz = np.stack([d[k] for k in axes], 1).astype(np.float64)
            if len(xyz) != want:
                raise InputError(
                    f"declares {want:,} points but {len(xyz):,} were read",
                    file=str(p), field=f"{where}.points",
                )  # fmt: skip
            parts.append(xyz)
    finally:
        e.close()
    return np.concatenate(parts) if parts else np.zeros((0, 3))
