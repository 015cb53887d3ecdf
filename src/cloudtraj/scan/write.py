"""Writing a segmented scan as a cell: ``cell.yaml``, one cloud per object, a preview.

The folder is built beside its destination and moved into place whole, so a failure
leaves nothing half-written. Layout::

    DIR/cell.yaml          the cell: robot, tool, one machine per object, no stations yet
    DIR/objects/<name>.ply each object's voxel centres, cell frame, m
    DIR/removed/floor.ply, robot.ply, outliers.ply   what was taken out, for inspection
    DIR/preview.html       the self-contained preview page
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import CloudtrajError, InputError, printable
from cloudtraj.scan.segment import FLOOR, OUTLIER, ROBOT, Segmentation

__all__ = ["MARKER", "ROBOT_FILE", "CellHeader", "cell_yaml", "load_back", "write_scan_cell"]

#: the first line of a cell file written by ``cloudtraj scan`` (an existing folder whose
#: cell.yaml starts so may be replaced)
MARKER = "# Cell file written by `cloudtraj scan`"
#: the copy of a ``--robot`` file in the cell folder (a cell file's paths stay inside it)
ROBOT_FILE = "robot.yaml"


def _save_points(path: Path, pts: NDArray[np.float64]) -> None:
    head = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\n"
        "property double x\nproperty double y\nproperty double z\nend_header\n"
    ).encode()
    with open(path, "wb") as f:
        f.write(head)
        f.write(np.ascontiguousarray(pts, dtype="<f8").tobytes())


def _fmt(v: Sequence[float] | NDArray[np.float64]) -> str:
    return "[" + ", ".join(f"{float(x):.3f}" for x in v) + "]"


def _scalar(value: str) -> str:
    """``value`` as one line of YAML, quoted by the YAML writer where it must be (a name
    such as ``true``, ``null``, ``5`` or ``-``), valid in block and in flow context."""
    import yaml

    kw: dict[str, Any] = {"default_flow_style": True, "width": float("inf")}
    text = yaml.safe_dump([value], **kw)
    if "\n" in text.rstrip("\n"):  # a folded scalar: the double-quoted style is one line
        text = yaml.safe_dump([value], default_style='"', **kw)
    return text.strip()[1:-1]


@dataclass(frozen=True, kw_only=True)
class CellHeader:
    """What the written cell file states besides the objects.

    name : the cell's name. robot_ref : its ``robot`` mapping. tool : its ``tool`` mapping.
    spacing, margin : m, its ``collision`` settings. sources : the scan files; scale : their
    metres per unit. base_in_scan : (6,) the base pose in the scan's frame, m and deg.
    q_scan_deg : (n,) deg, the robot's configuration during the scan.
    robot_yaml : the content of a robot file, written as ``robot.yaml`` in the cell folder
    (``robot_ref`` then names it: every path of a cell file stays inside its folder).
    naming : lines saying how the objects were named (``--like``), written as comments.
    warnings : lines written as ``# WARNING:`` comments.
    """

    name: str
    robot_ref: dict[str, Any]
    tool: dict[str, Any] | None
    spacing: float
    margin: float
    sources: Sequence[str]
    scale: float
    base_in_scan: Sequence[float]
    q_scan_deg: Sequence[float]
    robot_yaml: bytes | None = None
    naming: Sequence[str] = ()
    warnings: Sequence[str] = ()


def cell_yaml(seg: Segmentation, head: CellHeader) -> str:
    """The text of ``cell.yaml`` (YAML with the objects' boxes as comments)."""
    import yaml

    name, robot_ref, tool, sources = head.name, head.robot_ref, head.tool, head.sources
    scale, base_in_scan, q_scan_deg = head.scale, head.base_in_scan, head.q_scan_deg
    spacing, margin = head.spacing, head.margin

    cover = math.sqrt(3.0) / 2.0 * seg.grid.size
    lines = [
        f"{MARKER} from {printable(', '.join(sources))} (scale {scale:g}).",
        "# The cell frame is the robot's base frame: the base stood at xyz "
        f"{_fmt(base_in_scan[:3])} m, rpy {_fmt(base_in_scan[3:])} deg in the scan's frame,",
        f"# scanned at q = {_fmt(q_scan_deg)} deg. Objects are named by size (M1 has the most",
        "# scanned voxels), walls and fences found as vertical planes `wall_<k>` and `fence_<k>`,",
        "# `clutter` gathers the small clusters; rename them here (and their files), with",
        "# `cloudtraj scan --names` or after an existing cell's machines with `--like`.",
        f"# Each cloud holds voxel centres (edge {seg.grid.size:g} m):",
        f"# the scanned surface lies within `covering` ({cover:.4f} m) of them.",
    ]
    lines += [printable(f"# WARNING: {t}") for t in head.warnings]
    lines += [printable(f"# {t}" if k == 0 else f"#   {t}") for k, t in enumerate(head.naming)]
    lines += ["# What each step took out:"]
    lines += [
        printable(f"#   {s.name}: {s.points:,} points ({s.voxels:,} voxels): {s.why}")
        for s in seg.steps
    ]
    body: dict[str, Any] = {"name": name, "robot": robot_ref}
    if tool is not None:
        body["tool"] = tool
    lines.append(
        yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=float("inf")).rstrip()
    )
    lines.append("machines:")
    if not seg.objects:
        lines[-1] = "machines: []"
    for o in seg.objects:
        size = o.hi - o.lo
        lines.append(
            printable(
                f"  # {o.name}: {o.n_points:,} points, box {_fmt(o.lo)} .. {_fmt(o.hi)} m "
                f"(size {_fmt(size)} m)"
            )
        )
        for k, (plo, phi, pn) in enumerate(o.parts):
            lines.append(
                f"  #   part {k + 1}: {pn:,} points, box {_fmt(plo)} .. {_fmt(phi)} m "
                f"(size {_fmt(phi - plo)} m)"
            )
        lines.append(f"  - name: {_scalar(o.name)}")
        path = _scalar(f"objects/{o.name}.ply")
        lines.append(f"    geometry: [{{cloud: {{path: {path}, covering: {cover:.6f}}}}}]")
    lines += [
        "# No stations yet: add the pick and place poses of the robot here, e.g. (the TCP",
        "# 5 cm above each object's box, tool down: teach the real poses)",
    ]
    machines = [o for o in seg.objects if o.name != "clutter" and not o.is_wall]
    for o in machines or seg.objects[:1]:
        top = [float((o.lo[0] + o.hi[0]) / 2), float((o.lo[1] + o.hi[1]) / 2), float(o.hi[2])]
        top[2] += 0.05
        lines.append(
            printable(
                f"#   - {{name: {_scalar(o.name)}, machine: {_scalar(o.name)}, tcp: {{xyz: "
                f"{_fmt(top)}, rpy_deg: [0, 180, 0]}}, approach: [0, 0, 0.05]}}"
            )
        )
    if not seg.objects:
        lines.append(
            "#   - {name: S1, machine: M1, tcp: {xyz: [x, y, z], rpy_deg: [0, 180, 0]}, "
            "approach: [0, 0, 0.05]}"
        )
    lines += [
        "stations: []",
        yaml.safe_dump(
            {"collision": {"spacing": float(spacing), "margin": float(margin)}},
            sort_keys=False,
        ).rstrip(),
        "",
    ]
    return "\n".join(lines)


def load_back(written: Path, shown: Path, seg: Segmentation, head: CellHeader) -> None:
    """Load a cell file just written (``written``, in the folder being built) with the cell
    loader, and check that it holds what was meant: the name, the objects in order with
    their voxel counts, the robot.

    Raises
    ------
    CloudtrajError
        An internal error naming the file (as ``shown``, where it was to be written) and
        what did not load or differs: the writer has a bug, never the input.
    """
    import dataclasses

    from cloudtraj.robot.model import Robot
    from cloudtraj.workcell.cell import Workcell

    def fail(why: str) -> CloudtrajError:
        why = printable(why.replace(str(written.parent), str(shown.parent)))
        return CloudtrajError(
            f"internal error: the cell file {printable(str(shown))} that scan wrote does not "
            f"load back ({why}); nothing was written"
        )

    try:
        cell = Workcell.from_yaml(written)
    except CloudtrajError as exc:
        raise fail(str(exc)) from None
    got = [(m.name, len(m.cloud) if m.cloud is not None else 0) for m in cell.machines]
    want = [(o.name, len(o.voxels)) for o in seg.objects]
    if got != want:
        raise fail(f"machines {got[:8]} where the scan has objects {want[:8]}")
    if cell.name != head.name:
        raise fail(f"the name {cell.name!r} where {head.name!r} was written")
    model = str(head.robot_ref.get("model"))
    robot = Robot.irb6640() if head.robot_yaml is None else Robot.from_yaml(written.parent / model)
    # the loaded robot carries the tool's payload and names its file as the loader found it
    if dataclasses.replace(cell.robot, payload=robot.payload, source=robot.source) != robot:
        raise fail(f"its robot differs from the robot {model!r} scanned")


def write_scan_cell(
    seg: Segmentation,
    out: str | os.PathLike[str],
    head: CellHeader,
    robot_points: NDArray[np.float64] | None = None,
) -> Path:
    """Write the cell folder ``out`` (see the module docstring); returns ``out/cell.yaml``.

    ``out`` must not exist, be empty, or hold an earlier ``cloudtraj scan`` cell (it is then
    replaced whole). ``robot_points`` (k, 3) m: the robot's surface at the scan pose, drawn
    in the preview.
    """
    from cloudtraj.scan.preview import preview_html

    dest = Path(out)
    if dest.exists():
        old = dest / "cell.yaml"
        if not dest.is_dir() or (
            any(dest.iterdir())
            and not (old.is_file() and old.read_text(errors="replace").startswith(MARKER))
        ):
            raise InputError(
                "exists and is not an earlier `cloudtraj scan` folder; give a new --out",
                field="--out",
                value=str(dest),
            )
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        (tmp / "objects").mkdir()
        (tmp / "removed").mkdir()
        centres = seg.grid.centres()
        for o in seg.objects:
            _save_points(tmp / "objects" / f"{o.name}.ply", centres[o.voxels])
        for kind, fname in ((FLOOR, "floor"), (ROBOT, "robot"), (OUTLIER, "outliers")):
            _save_points(tmp / "removed" / f"{fname}.ply", centres[seg.removed(kind)])
        if head.robot_yaml is not None:
            (tmp / ROBOT_FILE).write_bytes(head.robot_yaml)
        text = cell_yaml(seg, head)
        (tmp / "cell.yaml").write_text(text, encoding="utf-8")
        (tmp / "preview.html").write_text(
            preview_html(seg, title=head.name, robot_points=robot_points), encoding="utf-8"
        )
        load_back(tmp / "cell.yaml", dest / "cell.yaml", seg, head)
        if dest.exists():
            trash = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old.", dir=dest.parent))
            os.replace(dest, trash / dest.name)
            os.replace(tmp, dest)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(tmp, dest)
    except BaseException:
        with contextlib.suppress(OSError):
            shutil.rmtree(tmp)
        raise
    return dest / "cell.yaml"
