"""Export joint trajectories to files that engineers load on the robot or in other tools.

- :func:`to_rapid`: an ABB RAPID module (``.mod``) that RobotStudio / the IRC5 controller
  loads, moving through ``jointtarget`` s with timed ``MoveAbsJ`` instructions;
- :func:`to_ros_yaml`: a ROS 2 ``trajectory_msgs/msg/JointTrajectory`` as YAML;
- :func:`to_csv` / :func:`read_joint_csv`: a plain CSV of time and joint values.

Inputs are plain arrays in SI units: ``t`` in s, ``q`` in rad, ``qd`` in rad/s, ``qdd`` in
rad/s², ``qddd`` in rad/s³. RAPID takes degrees; the conversion happens on output only.
Every file is written atomically.
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_open, atomic_write_text
from cloudtraj.errors import InputError

__all__ = [
    "to_rapid",
    "to_ros_yaml",
    "to_csv",
    "read_joint_csv",
    "read_trajectory_csv",
    "thin_indices",
    "RAPID_MAX_IDENT",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
PathLike = str | os.PathLike[str]

#: Longest identifier RAPID accepts.
RAPID_MAX_IDENT = 32
_RAPID_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
# Value RAPID uses for an unused external axis.
_RAPID_EXTAX_UNUSED = "9E+09"
# Column-name prefixes of the CSV blocks, in file order.
_BLOCKS = ("q", "qd", "qdd", "qddd")


# --------------------------------------------------------------------------- validation


def _vector(value: Any, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape (K,)") from exc
    if arr.ndim != 1:
        raise InputError(f"{name} must have shape (K,), got {arr.shape}")
    return arr


def _matrix(value: Any, name: str, k: int, n: int | None) -> FloatArray:
    want = f"({k}, {'n' if n is None else n})"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape {want}") from exc
    if arr.ndim != 2 or arr.shape[0] != k or (n is not None and arr.shape[1] != n):
        raise InputError(f"{name} must have shape {want} (K from t), got {arr.shape}")
    if arr.shape[1] == 0:
        raise InputError(f"{name} must have at least one joint column, got {arr.shape}")
    return arr


def _finite(arr: FloatArray, name: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"[{idx[0]}]" if len(idx) == 1 else f"[{idx[0]}, {idx[1]}]"
        raise InputError(f"{name} contains NaN or inf at {name}{where}")


def _check_tq(
    t: Any,
    q: Any,
    blocks: Sequence[tuple[str, Any]] = (),
    *,
    n: int | None = None,
    min_points: int = 1,
) -> tuple[FloatArray, FloatArray, list[FloatArray | None]]:
    """Validate ``t`` (K,) strictly increasing, ``q`` (K, n) and optional (K, n) blocks."""
    tt = _vector(t, "t")
    if tt.shape[0] < min_points:
        raise InputError(f"t needs at least {min_points} sample(s), got {tt.shape[0]}")
    _finite(tt, "t")
    steps = np.diff(tt)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f"t must be strictly increasing: t[{k}] = {float(tt[k])!r} <= "
            f"t[{k - 1}] = {float(tt[k - 1])!r}"
        )
    qq = _matrix(q, "q", tt.shape[0], n)
    _finite(qq, "q")
    out: list[FloatArray | None] = []
    for name, value in blocks:
        if value is None:
            out.append(None)
            continue
        arr = _matrix(value, name, tt.shape[0], qq.shape[1])
        _finite(arr, name)
        out.append(arr)
    return tt, qq, out


def _joint_names(value: Any, n: int, *, required: bool) -> list[str] | None:
    if value is None:
        if required:
            raise InputError(f"joint_names is required ({n} names)")
        return None
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise InputError(f"joint_names must be a list of {n} str", value=value)
    names = list(value)
    if len(names) != n or not all(isinstance(x, str) and x for x in names):
        raise InputError(f"joint_names must hold {n} non-empty str (one per joint)", value=value)
    if len(set(names)) != n:
        raise InputError("joint_names must be unique", value=value)
    bad = [x for x in names if any(c in x for c in ",\n\r")]
    if bad:
        raise InputError("joint names must not contain ',' or line breaks", value=bad[0])
    return names


def _rapid_ident(value: Any, name: str) -> str:
    if (
        not isinstance(value, str)
        or len(value) > RAPID_MAX_IDENT
        or not _RAPID_IDENT.fullmatch(value)
    ):
        raise InputError(
            f"{name} must be a RAPID identifier: a letter then letters, digits or '_', "
            f"at most {RAPID_MAX_IDENT} characters",
            value=value,
        )
    return value


# --------------------------------------------------------------------------- RAPID


def thin_indices(k: int, max_points: int) -> NDArray[np.intp]:
    """Indices of at most ``max_points`` of ``k`` samples, evenly spread, first and last kept."""
    if k <= max_points:
        return np.arange(k, dtype=np.intp)
    return np.round(np.linspace(0.0, k - 1.0, max_points)).astype(np.intp)


def _deg(x: float) -> str:
    s = f"{x:.6f}"
    return "0.000000" if s == "-0.000000" else s


def to_rapid(
    path: PathLike,
    t: ArrayLike,
    q: ArrayLike,
    *,
    module: str = "CloudtrajPlan",
    proc: str = "main",
    tool: str = "tool0",
    zone: str = "z10",
    speed: str | None = None,
    approach_speed: str = "v100",
    max_points: int = 200,
) -> None:
    """Write a RAPID module that moves the robot through the joint trajectory.

    The module declares one ``CONST jointtarget`` per kept sample (joint values in
    degrees, external axes 9E+09), and ``PROC <proc>()`` that first moves to the start
    point untimed (``approach_speed``, ``fine``), then runs ``MoveAbsJ`` to each next
    target with ``\\T:=`` the segment time in s, zone ``zone``, and ``fine`` at the last
    target.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mod`` file (written atomically).
    t : (K,) float, s
        Sample times, strictly increasing, K >= 2.
    q : (K, 6) float, rad
        Joint positions.
    module, proc : str
        Module and procedure names (RAPID identifiers, at most 32 characters).
    tool : str
        Tool data name (``tool0``: the flange).
    zone : str
        Zone data of the intermediate targets (``z10``, ``z1``, ``fine``, ...).
    speed : str, optional
        Speed data of the timed moves; default ``v1000``. With ``\\T`` the controller
        uses the segment time, so this is only a placeholder.
    approach_speed : str
        Speed data of the untimed move to the first target.
    max_points : int
        At most this many targets (>= 2): a longer trajectory is thinned evenly in index,
        keeping the first and the last sample; segment times follow the kept samples.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, ``t`` not increasing, fewer than 2 samples, or a name that
        is not a RAPID identifier.
    """
    from cloudtraj import __version__

    tt, qq, _ = _check_tq(t, q, n=6, min_points=2)
    module = _rapid_ident(module, "module")
    proc = _rapid_ident(proc, "proc")
    tool = _rapid_ident(tool, "tool")
    zone = _rapid_ident(zone, "zone")
    speed = _rapid_ident("v1000" if speed is None else speed, "speed")
    approach_speed = _rapid_ident(approach_speed, "approach_speed")
    if isinstance(max_points, bool) or not isinstance(max_points, int) or max_points < 2:
        raise InputError("max_points must be an int >= 2", value=max_points)

    keep = thin_indices(tt.shape[0], max_points)
    tk, qk = tt[keep], np.degrees(qq[keep])
    n = len(keep)
    width = max(4, len(str(n)))
    names = [f"jt{i + 1:0{width}d}" for i in range(n)]
    duration = float(tk[-1] - tk[0])
    extax = ",".join([_RAPID_EXTAX_UNUSED] * 6)
    thinned = "" if n == tt.shape[0] else f" (thinned from {tt.shape[0]} samples)"

    lines = [
        f"MODULE {module}",
        f"    ! Generated by cloudtraj {__version__}.",
        f"    ! Joint trajectory: {n} targets{thinned}, duration {duration:.4f} s.",
        "    ! Joint values in degrees. Each timed MoveAbsJ takes \\T:= its segment time in s.",
        "    ! Check the motion in RobotStudio (reduced speed) before running it on the robot.",
        "",
    ]
    for name, row in zip(names, qk, strict=True):
        lines.append(
            f"    CONST jointtarget {name}:=[[{','.join(_deg(v) for v in row)}],[{extax}]];"
        )
    lines += [
        "",
        f"    PROC {proc}()",
        "        ! Move to the start point (untimed).",
        f"        MoveAbsJ {names[0]}\\NoEOffs, {approach_speed}, fine, {tool};",
        f"        ! Timed trajectory: {n - 1} segments, {duration:.4f} s.",
    ]
    for i in range(1, n):
        dt = float(tk[i] - tk[i - 1])
        z = "fine" if i == n - 1 else zone
        lines.append(f"        MoveAbsJ {names[i]}\\NoEOffs, {speed}\\T:={dt:.6g}, {z}, {tool};")
    lines += ["    ENDPROC", "ENDMODULE", ""]
    atomic_write_text(path, "\n".join(lines))
    log.debug("wrote RAPID module %s: %d targets, %.3f s", os.fspath(path), n, duration)


# --------------------------------------------------------------------------- ROS


def _duration(sec: float) -> dict[str, int]:
    """A ROS 2 builtin_interfaces/Duration from seconds (nanosec in [0, 1e9))."""
    whole = math.floor(sec)
    nanos = round((sec - whole) * 1e9)
    if nanos >= 1_000_000_000:
        whole, nanos = whole + 1, nanos - 1_000_000_000
    return {"sec": int(whole), "nanosec": int(nanos)}


def to_ros_yaml(
    path: PathLike,
    t: ArrayLike,
    q: ArrayLike,
    qd: ArrayLike | None = None,
    qdd: ArrayLike | None = None,
    *,
    joint_names: Sequence[str],
    frame_id: str = "base_link",
) -> None:
    """Write a ROS 2 ``trajectory_msgs/msg/JointTrajectory`` as YAML.

    The document has ``header`` (``stamp`` zero, ``frame_id``), ``joint_names`` and
    ``points``: each with ``positions`` (rad), ``velocities`` (rad/s), ``accelerations``
    (rad/s²) (empty lists when not given), ``effort: []`` and ``time_from_start``
    ``{sec, nanosec}``. Load it with ``yaml.safe_load`` (``ros2 topic pub`` accepts the
    same mapping).

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.yaml`` file (written atomically).
    t : (K,) float, s
        Time from start, >= 0, strictly increasing.
    q : (K, n) float, rad
    qd : (K, n) float, rad/s, optional
    qdd : (K, n) float, rad/s², optional
    joint_names : list of str
        n unique joint names, in the column order of ``q``.
    frame_id : str
        ``header.frame_id``.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, negative or non-increasing ``t``, bad ``joint_names``.
    """
    import yaml

    tt, qq, (vd, vdd) = _check_tq(t, q, [("qd", qd), ("qdd", qdd)])
    names = _joint_names(joint_names, qq.shape[1], required=True)
    if tt[0] < 0:
        raise InputError(f"t must be >= 0 (time from start), got t[0] = {float(tt[0])!r}")
    if not isinstance(frame_id, str):
        raise InputError("frame_id must be a str", value=frame_id)

    points = []
    for k in range(tt.shape[0]):
        points.append(
            {
                "positions": qq[k].tolist(),
                "velocities": [] if vd is None else vd[k].tolist(),
                "accelerations": [] if vdd is None else vdd[k].tolist(),
                "effort": [],
                "time_from_start": _duration(float(tt[k])),
            }
        )
    doc = {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "joint_names": names,
        "points": points,
    }
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=1000)
    atomic_write_text(
        path, "# trajectory_msgs/msg/JointTrajectory, generated by cloudtraj\n" + text
    )
    log.debug("wrote ROS trajectory %s: %d points", os.fspath(path), tt.shape[0])


# --------------------------------------------------------------------------- CSV


def to_csv(
    path: PathLike,
    t: ArrayLike,
    q: ArrayLike,
    qd: ArrayLike | None = None,
    qdd: ArrayLike | None = None,
    qddd: ArrayLike | None = None,
    *,
    joint_names: Sequence[str] | None = None,
) -> None:
    """Write a joint trajectory as CSV: ``t,q1..qn[,qd1..qdn][,qdd1..][,qddd1..]``.

    Values are written with ``%.9g``; units are s, rad, rad/s, rad/s², rad/s³. Only the
    given blocks get columns. With ``joint_names``, a first comment line
    ``# joint_names: a,b,...`` records them (the column names stay ``q1..qn``);
    :func:`read_joint_csv` skips ``#`` lines.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.csv`` file (written atomically).
    t : (K,) float, s
        Strictly increasing.
    q : (K, n) float, rad
    qd, qdd, qddd : (K, n) float, rad/s, rad/s², rad/s³, optional
    joint_names : list of str, optional
        n unique names without commas.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, non-increasing ``t``, bad ``joint_names``.
    """
    tt, qq, blocks = _check_tq(t, q, [("qd", qd), ("qdd", qdd), ("qddd", qddd)])
    n = qq.shape[1]
    names = _joint_names(joint_names, n, required=False)
    header = ["t"] + [f"q{j + 1}" for j in range(n)]
    cols = [tt[:, None], qq]
    for prefix, arr in zip(("qd", "qdd", "qddd"), blocks, strict=True):
        if arr is not None:
            header += [f"{prefix}{j + 1}" for j in range(n)]
            cols.append(arr)
    table = np.concatenate(cols, axis=1)
    buf = io.StringIO()
    if names is not None:
        buf.write("# joint_names: " + ",".join(names) + "\n")
    buf.write(",".join(header) + "\n")
    np.savetxt(buf, table, fmt="%.9g", delimiter=",")
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(buf.getvalue())
    log.debug("wrote CSV %s: %d rows, %d columns", os.fspath(path), *table.shape)


def _parse_float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read_joint_csv(path: PathLike) -> tuple[FloatArray, FloatArray]:
    """Read a joint trajectory CSV: times and joint positions.

    Accepted layouts: a header row naming a ``t`` (or ``time``) column and ``q1 .. qn``
    columns (any other columns, e.g. ``qd1``, are ignored; n is the longest run
    ``q1, q2, ...``); or no header, every column numeric, read as ``t, q1 .. qn``. Blank
    lines and lines starting with ``#`` are skipped. The delimiter is ``,`` (``;`` or a tab
    when the first row has no comma).

    See :func:`read_trajectory_csv` for the velocity and acceleration columns as well.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    t : (K,) float, s
        Strictly increasing.
    q : (K, n) float, rad

    Raises
    ------
    InputError
        Naming the file and the line/column: missing file, no ``t`` or ``q1`` column, a
        row with the wrong number of columns, a non-numeric or non-finite value, a time
        that does not increase, or no data rows.
    """
    blocks = _read_csv(path)
    return blocks["t"], blocks["q"]


def read_trajectory_csv(path: PathLike) -> dict[str, FloatArray]:
    """Read a joint trajectory CSV with every derivative block it holds.

    Same layouts and checks as :func:`read_joint_csv`; in addition the header's
    ``qd1..qdn``, ``qdd1..qdn``, ``qddd1..qdddn`` runs (as written by :func:`to_csv`) are
    read and checked, and must have as many columns as ``q``.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    dict
        ``"t"`` : (K,) float, s; ``"q"`` : (K, n) float, rad; and those present of
        ``"qd"`` (rad/s), ``"qdd"`` (rad/s²), ``"qddd"`` (rad/s³), each (K, n).

    Raises
    ------
    InputError
        As :func:`read_joint_csv`, or a derivative block with a different number of
        columns than ``q``.
    """
    return _read_csv(path)


def _read_csv(path: PathLike) -> dict[str, FloatArray]:
    """Parse and check a trajectory CSV; return its t and q/qd/qdd/qddd blocks."""
    p = Path(path)
    file = str(p)
    if not p.is_file():
        raise InputError("file not found", file=file)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", file=file) from exc

    rows = [
        (no, line)
        for no, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise InputError("no data rows: expected a header 't,q1,...' and numeric rows", file=file)
    first_no, first = rows[0]
    delim = ","
    if "," not in first:
        delim = ";" if ";" in first else ("\t" if "\t" in first else ",")
    cells = [c.strip() for c in first.split(delim)]

    if all(_parse_float(c) is not None for c in cells):
        # Headerless: t, q1..qn.
        if len(cells) < 2:
            raise InputError(
                f"expected at least 2 columns (t, q1, ...), got {len(cells)}",
                file=file,
                field=f"line {first_no}",
            )
        columns = ["t"] + [f"q{j}" for j in range(1, len(cells))]
        t_col = 0
        runs = {"q": list(range(1, len(cells)))}
        data_rows = rows
    else:
        columns = cells
        lower = [c.lower() for c in cells]
        if len(set(lower)) != len(lower):
            dup = next(c for c in lower if lower.count(c) > 1)
            raise InputError(
                f"duplicate column {dup!r} in the header", file=file, field=f"line {first_no}"
            )
        t_col = next((lower.index(c) for c in ("t", "time") if c in lower), -1)
        if t_col < 0:
            raise InputError(
                "header has no 't' column (expected 't,q1,...,qn')",
                file=file,
                field=f"line {first_no}",
                value=first.strip(),
            )
        runs = {}
        for prefix in _BLOCKS:
            cols: list[int] = []
            while f"{prefix}{len(cols) + 1}" in lower:
                cols.append(lower.index(f"{prefix}{len(cols) + 1}"))
            if cols:
                runs[prefix] = cols
        if "q" not in runs:
            raise InputError(
                "header has no 'q1' column (expected 't,q1,...,qn')",
                file=file,
                field=f"line {first_no}",
                value=first.strip(),
            )
        data_rows = rows[1:]
        if not data_rows:
            raise InputError("no data rows after the header", file=file)

    ncol = len(columns)
    for prefix, cols in runs.items():
        if len(cols) != len(runs["q"]):
            raise InputError(
                f"header has {len(cols)} '{prefix}' columns but {len(runs['q'])} 'q' columns",
                file=file,
                field=f"line {first_no}",
            )
    wanted = [t_col] + [c for cols in runs.values() for c in cols]
    out = np.empty((len(data_rows), len(wanted)), dtype=np.float64)
    for r, (no, line) in enumerate(data_rows):
        parts = line.split(delim)
        if len(parts) != ncol:
            raise InputError(
                f"has {len(parts)} columns, expected {ncol} like the first row",
                file=file,
                field=f"line {no}",
            )
        for c, col in enumerate(wanted):
            raw = parts[col].strip()
            val = _parse_float(raw)
            if val is None:
                raise InputError(
                    "expected a number",
                    file=file,
                    field=f"line {no}, column {columns[col]}",
                    value=raw,
                )
            if not math.isfinite(val):
                raise InputError(
                    "expected a finite number",
                    file=file,
                    field=f"line {no}, column {columns[col]}",
                    value=raw,
                )
            out[r, c] = val
    t = out[:, 0]
    steps = np.diff(t)
    if np.any(steps <= 0):
        r = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f"t must be strictly increasing: {float(t[r])!r} is not greater than "
            f"{float(t[r - 1])!r} on line {data_rows[r - 1][0]}",
            file=file,
            field=f"line {data_rows[r][0]}, column {columns[t_col]}",
        )
    n = len(runs["q"])
    blocks = {"t": t}
    for i, prefix in enumerate(runs):
        blocks[prefix] = out[:, 1 + i * n : 1 + (i + 1) * n]
    return blocks
