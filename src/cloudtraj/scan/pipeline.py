"""``scan_to_cell``: the whole way from scan files to a cell folder, as ``cloudtraj scan``
runs it (read, checks, segment, rename, write), with the time of each step."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._io import yaml_input_error
from cloudtraj.errors import InputError, printable
from cloudtraj.scan.read import (
    DEFAULT_MAX_BYTES,
    read_points_in,
    read_voxels,
    scan_point_count,
)
from cloudtraj.scan.segment import ScanOptions, Segmentation, renamed, segment
from cloudtraj.scan.write import ROBOT_FILE, CellHeader, write_scan_cell

__all__ = ["ScanReport", "like_boxes", "like_names", "read_names", "scan_to_cell"]

#: a scan spanning more than this (m, after its scale) is taken for one in millimetres
MAX_SCAN_EXTENT_M = 200.0
#: the fewest scan points (after the crop) a cell is made of
MIN_SCAN_POINTS = 1000


@dataclass(frozen=True)
class ScanReport:
    """What :func:`scan_to_cell` did: the cell file written, the segmentation, the wall
    time of each step, s, and how the objects were named (``like``)."""

    cell_file: Path
    segmentation: Segmentation
    seconds: dict[str, float] = field(default_factory=dict)
    #: how the objects were named after ``like``'s machines (one line each)
    naming: list[str] = field(default_factory=list)
    #: what the user should know about the cell written (e.g. that it has no objects)
    warnings: list[str] = field(default_factory=list)


#: the robot names ``scan`` takes as the built-in robot (as the cell loader does)
BUILTIN_NAMES = ("irb6640", "irb6640-235")


def default_name(scan: str | os.PathLike[str]) -> str:
    """The name of a scanned cell: ``scan of <file name>``, its characters that are not
    printable escaped (a newline in a file name stays out of titles and messages), at most
    200 characters."""
    text = f"scan of {printable(Path(str(scan)).name)}"
    return text if len(text) <= 200 else text[:197] + "..."


def read_names(path: str | os.PathLike[str]) -> dict[str, str]:
    """A ``--names`` file: a YAML mapping of object names to new names (``M1: press``).

    Each name is taken as written: ``M1: true`` renames M1 to ``true`` (not to the boolean
    YAML would make of it), ``M1: 010`` to ``010``; the cell file's writer quotes it.

    Raises InputError naming the file for anything else (a list, a mapping as a name), or
    for an object named twice.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise InputError("names file not found", file=str(p))
    try:
        root = yaml.compose(p.read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise yaml_input_error(exc, p) from None
    except UnicodeDecodeError:
        raise InputError("cannot read: not UTF-8 text", file=str(p)) from None
    if not isinstance(root, yaml.MappingNode) or not root.value:
        raise InputError(
            "expected a mapping of object names to new names, e.g. 'M1: press'", file=str(p)
        )
    out: dict[str, str] = {}
    for k, v in root.value:
        if not isinstance(k, yaml.ScalarNode):
            raise InputError("expected an object name (M1, ...) as a key", file=str(p))
        key = str(k.value)
        if key in out:
            raise InputError(f"names object '{printable(key)}' twice", file=str(p), field=key)
        if not isinstance(v, yaml.ScalarNode):
            raise InputError(
                "expected a name (1-64 letters, digits, '_', '.' or '-'), got a "
                f"{'list' if isinstance(v, yaml.SequenceNode) else 'mapping'}",
                file=str(p), field=key,
            )  # fmt: skip
        out[key] = str(v.value)
    return out


def like_boxes(path: str | os.PathLike[str]) -> list[tuple[str, NDArray[np.float64]]]:
    """The machines of an existing cell file as (name, (2, 3) bounding box, m, in its
    robot's base frame: the frame of a scanned cell).

    Raises InputError naming the file (and ``--like``) for a file that does not load, or a
    cell without machines.
    """
    from cloudtraj.workcell.cell import Workcell

    p = Path(path)
    if not p.is_file():
        raise InputError("cell file not found", file=str(p), field="--like")
    cell = Workcell.from_yaml(p)
    inv = np.linalg.inv(cell.base)
    out = []
    for m in cell.machines:
        if m.cloud is None or not len(m.cloud):
            continue
        q = np.asarray(m.cloud.points, dtype=np.float64) @ inv[:3, :3].T + inv[:3, 3]
        out.append((m.name, np.stack([q.min(axis=0), q.max(axis=0)])))
    if not out:
        raise InputError("has no machines to name the scan's objects after", file=str(p),
                         field="--like")  # fmt: skip
    return out


def _iou(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    inter = float(np.prod(np.maximum(np.minimum(a[1], b[1]) - np.maximum(a[0], b[0]), 0.0)))
    union = float(np.prod(a[1] - a[0]) + np.prod(b[1] - b[0])) - inter
    return inter / union if union > 0 else 0.0


def like_names(
    seg: Segmentation, boxes: list[tuple[str, NDArray[np.float64]]], pad: float
) -> tuple[dict[str, str], list[str]]:
    """Names after an existing cell's machines (``boxes``, from :func:`like_boxes`): each
    object but ``clutter`` takes the name of the machine whose box it overlaps most
    (bounding-box IoU, each box grown by ``pad`` m on every side so that a flat wall has a
    volume), one machine to one object, the largest overlap first. An object that overlaps
    none keeps its name, or takes the next free ``M<k>`` where a machine's name took it.

    Returns (old name -> new name for every object renamed, one line per object saying
    why).
    """
    objs = [o for o in seg.objects if o.name != "clutter"]
    g = np.array([-pad, pad])[:, None]
    pairs = []
    for i, o in enumerate(objs):
        ob = np.stack([o.lo, o.hi]) + g
        for j, (_, bx) in enumerate(boxes):
            v = _iou(ob, bx + g)
            if v > 0:
                pairs.append((-v, i, j))
    pairs.sort()
    got: dict[int, tuple[int, float]] = {}
    used: set[int] = set()
    for v, i, j in pairs:
        if i not in got and j not in used:
            got[i] = (j, -v)
            used.add(j)
    taken = {boxes[j][0] for j, _ in got.values()}
    final = {}
    free = 1
    why = []
    for i, o in enumerate(objs):
        if i in got:
            j, v = got[i]
            final[o.name] = boxes[j][0]
            why.append(f"{o.name} -> {boxes[j][0]} (box IoU {v:.2f})")
            continue
        new = o.name
        if new in taken:
            while f"M{free}" in taken or any(f"M{free}" == p.name for p in objs[i + 1 :]):
                free += 1
            new = f"M{free}"
            taken.add(new)
        else:
            taken.add(new)
        if new != o.name:
            final[o.name] = new
        why.append(f"{o.name} -> {new} (overlaps no machine)")
    return {k: v for k, v in final.items() if k != v}, why


def _tool_spec(tool_cell: str | None) -> tuple[dict[str, Any], Any]:
    """(the ``tool`` mapping for the written cell file, the Tool) of a cell file, or of the
    built-in demo cell."""
    from cloudtraj._io import packaged_file, read_yaml
    from cloudtraj.workcell.cell import Workcell

    if tool_cell is None:
        with packaged_file("workcell", "demo_cell.yaml") as f:
            raw = read_yaml(f)
        return raw["tool"], Workcell.demo().tool
    raw = read_yaml(tool_cell)
    if not isinstance(raw, dict) or not isinstance(raw.get("tool"), dict):
        raise InputError("has no 'tool' to take", file=str(tool_cell), field="tool")
    for i, part in enumerate(raw["tool"].get("geometry", []) or []):
        if isinstance(part, dict) and ("mesh" in part or "cloud" in part):
            raise InputError(
                "a tool with mesh or cloud files cannot be copied into the scan's cell; "
                "describe it with boxes and cylinders, or edit the written cell.yaml",
                file=str(tool_cell),
                field=f"tool.geometry[{i}]",
            )
    return raw["tool"], Workcell.from_yaml(tool_cell).tool


def scan_to_cell(
    scans: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    base: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    robot_model: str = "irb6640",
    tool_cell: str | None = None,
    q_scan_deg: Sequence[float] | None = None,
    crop: NDArray[np.float64] | None = None,
    options: ScanOptions | None = None,
    names_file: str | None = None,
    like: str | None = None,
    spacing: float = 0.03,
    margin: float = 0.02,
    name: str | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    progress: Callable[[str, int, int], None] | None = None,
) -> ScanReport:
    """Read scans, segment them and write a cell folder (see :mod:`cloudtraj.scan`).

    Parameters
    ----------
    scans : paths of PLY, PCD, XYZ/TXT/CSV, NPY, E57 or LAS/LAZ files, in one frame
    out : the cell folder to write
    scale : metres per scan unit (0.001 for millimetres)
    base : (6,) the robot base pose in the scan's frame: x, y, z m; roll, pitch, yaw deg
    robot_model : a built-in robot name or a robot YAML file
    tool_cell : a cell file whose tool is taken (default: the demo cell's gripper)
    q_scan_deg : (n,) deg, the robot's configuration during the scan (default zero)
    crop : (2, 3) m, optional, a box in the robot base frame; points outside are dropped
    options : ScanOptions (default: voxel = spacing / 2)
    names_file : a YAML mapping renaming objects (after ``like``: its keys are those names)
    like : a cell file: each object is named after its machine whose box it overlaps most
    spacing, margin : m, the written cell's collision settings
    max_bytes : bound on the memory of the points read at once
    progress : called as ``progress(step, done, total)``

    Raises
    ------
    InputError
        Every bad input, before anything is written: unreadable or empty scans, a scan
        whose extent suggests millimetres, a base pose outside the scan, no floor, a bad
        names file.
    """
    from cloudtraj.robot.model import Robot
    from cloudtraj.workcell.cell import pose_matrix

    t0 = time.perf_counter()
    secs: dict[str, float] = {}
    b = np.asarray(base, dtype=np.float64)
    if b.shape != (6,) or not np.all(np.isfinite(b)):
        raise InputError("expected 6 finite numbers X,Y,Z,ROLL,PITCH,YAW", field="--base")
    for s in scans:  # each file's header, before anything slower: a bad file is refused at once
        scan_point_count(s)
    robot_yaml: bytes | None = None
    if robot_model in BUILTIN_NAMES:
        robot = Robot.irb6640()
    else:
        robot = Robot.from_yaml(robot_model)
        # copied into the cell folder: a cell file's paths stay inside its folder (the
        # robot file is self-contained: a DH table and shapes, no other file)
        robot_yaml = Path(robot_model).read_bytes()
    n = robot.n_joints
    qd = np.zeros(n) if q_scan_deg is None else np.asarray(q_scan_deg, dtype=np.float64)
    if qd.shape != (n,) or not np.all(np.isfinite(qd)):
        raise InputError(f"expected {n} finite joint angles, deg", field="--scan-q-deg")
    q = np.radians(qd)
    lo_q, hi_q = robot.limits.lower, robot.limits.upper
    if np.any(q < lo_q - 1e-9) or np.any(q > hi_q + 1e-9):
        j = int(np.flatnonzero((q < lo_q - 1e-9) | (q > hi_q + 1e-9))[0])
        raise InputError(
            f"joint {j + 1} at {qd[j]:g} deg is outside its range "
            f"[{math.degrees(lo_q[j]):.1f}, {math.degrees(hi_q[j]):.1f}] deg",
            field="--scan-q-deg",
        )
    opt = options or ScanOptions(voxel=spacing / 2)
    names = read_names(names_file) if names_file else None
    boxes = like_boxes(like) if like else None
    tool_raw, tool = _tool_spec(tool_cell)
    T_scan_base = pose_matrix(b[:3], b[3:])
    T = np.asarray(np.linalg.inv(T_scan_base), dtype=np.float64)  # scan -> cell (base) frame

    def report(step: str) -> Callable[[int, int], None]:
        return lambda done, total: progress(step, done, total) if progress else None

    grid = read_voxels(
        list(scans), opt.voxel, scale=scale, transform=T, crop=crop, max_bytes=max_bytes,
        progress=report("read"),
    )  # fmt: skip
    secs["read and voxelize"] = time.perf_counter() - t0
    extent = float(np.max(grid.hi - grid.lo))
    src = ", ".join(str(s) for s in scans)
    if grid.n_points < MIN_SCAN_POINTS:
        raise InputError(
            f"holds {grid.n_points:,} points{' inside the crop box' if crop is not None else ''}"
            f": too few for a cell (at least {MIN_SCAN_POINTS:,}); is it the whole scan?",
            file=src,
        )
    if extent > MAX_SCAN_EXTENT_M:
        far = grid.farthest
        where = ""
        if far is not None:
            raw = ", ".join(f"{v:.6g}" for v in far.raw)
            where = (
                f"; or it holds stray points: its farthest, point {far.index:,} (from 0) of "
                f"this file at ({raw}) in file units, lies {far.distance:,.6g} m from "
                "the robot base along an axis (crop it with --crop, or remove it)"
            )
        raise InputError(
            f"the scan spans {extent:,.4g} m (> {MAX_SCAN_EXTENT_M:g} m) at scale {scale:g}: it "
            f"looks like millimetres ({'give --scale 0.001' if scale == 1 else 'check --scale'})"
            f"{where}",
            file=src if far is None else far.file,
        )
    # the base must stand within the scan's extent (in the base frame the base is the origin)
    slack = 0.5
    if np.any(grid.lo[:2] > slack) or np.any(grid.hi[:2] < -slack):
        raise InputError(
            f"the robot base lies outside the scan: in the base frame the scan spans x "
            f"{grid.lo[0]:.3f}..{grid.hi[0]:.3f}, y {grid.lo[1]:.3f}..{grid.hi[1]:.3f} m, which "
            "does not contain the base (0, 0); check --base (metres and degrees, in the scan's "
            "frame) and --scale",
            field="--base",
            value=b.tolist(),
        )
    t1 = time.perf_counter()

    def points(
        voxels: NDArray[np.int64], plane: NDArray[np.float64], h: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return read_points_in(
            list(scans), grid, voxels, scale=scale, transform=T, crop=crop, below=(plane, h)
        )

    seg = segment(
        grid, robot=robot, q_scan=q, tool_points=tool.cloud.points if tool.cloud is not None
        else None, tool_covering=tool.covering[0], options=opt, points=points,
    )  # fmt: skip
    secs["segment"] = time.perf_counter() - t1
    naming: list[str] = []
    if boxes is not None:
        new, naming = like_names(seg, boxes, 0.5 * opt.voxel + 0.02)
        seg = renamed(seg, new, like)
        naming = [f"named after the machines of {printable(str(like))}:"] + naming
    if names:
        seg = renamed(seg, names, names_file)
    warns = []
    if not [o for o in seg.objects if o.name != "clutter"]:
        kept = sum(o.n_points for o in seg.objects)
        warns.append(
            f"nothing stands on the floor: of {grid.n_points:,} points {kept:,} are in objects "
            "(clutter at most), the rest floor, robot or outliers; the cell has no machine "
            "(a scan of the floor alone, or of one plane?)"
        )
    t2 = time.perf_counter()
    robot_ref: dict[str, Any] = {"model": robot_model, "base": {"xyz": [0.0, 0.0, 0.0]}}
    if robot_yaml is not None:
        robot_ref["model"] = ROBOT_FILE
    frames = robot.link_frames(q)
    from cloudtraj.workcell.cell import robot_clouds

    pts = []
    for k, cl in enumerate(robot_clouds(robot, spacing)):
        if cl is not None:
            pts.append(cl.points @ frames[k][:3, :3].T + frames[k][:3, 3])
    head = CellHeader(
        name=name or default_name(scans[0]), robot_ref=robot_ref, tool=tool_raw,
        spacing=spacing, margin=margin, sources=[str(s) for s in scans], scale=scale,
        base_in_scan=b.tolist(), q_scan_deg=qd.tolist(), robot_yaml=robot_yaml, naming=naming,
        warnings=warns,
    )  # fmt: skip
    cell_file = write_scan_cell(seg, out, head, np.concatenate(pts) if pts else None)
    secs["write"] = time.perf_counter() - t2
    secs["total"] = time.perf_counter() - t0
    return ScanReport(cell_file, seg, secs, naming, warns)
