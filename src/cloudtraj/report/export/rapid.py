"""ABB RAPID: a module that the IRC5 / OmniCore controller runs with the planned timing.

The joint trajectory (sampled finely, e.g. at 1 ms) is reduced to few ``jointtarget`` s
such that joint-linear motion between them, at the planned times, stays within a joint
tolerance of the plan (:func:`reduce_targets`, a Douglas–Peucker reduction in joint space
followed by a merge pass). Each timed ``MoveAbsJ`` carries ``\\T:=`` the planned time
between its two targets; the zone of each intermediate target is the largest standard
zone whose corner path keeps the joints within the rest of the tolerance
(:func:`choose_zones`), or ``fine`` when none does. The tool's ``tooldata`` and
``loaddata`` come from the cell's tool in ABB's units (mm, kg, quaternion ``[q1..q4]``
with q1 the scalar part, kg·m² about the principal axes).

A whole cycle is one module: one procedure per leg (each first moves to its start
untimed, so it also runs alone) and a main procedure that calls the legs in order, with
an optional ``WaitTime \\InPos`` dwell after each.

Inputs are SI (s, rad, m, kg); degrees and millimetres appear only in the file.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj._joint_csv import FloatArray, PathLike, check_tq
from cloudtraj.errors import InputError
from cloudtraj.report.export._common import RAPID_MAX_IDENT, _rapid_ident

__all__ = [
    "RapidOptions",
    "RapidLeg",
    "RapidExport",
    "ToolLike",
    "ZONES",
    "to_rapid",
    "to_rapid_cycle",
    "reduce_targets",
    "choose_zones",
    "corner_radii",
    "SMALL_ZONES",
    "tooldata",
    "loaddata",
    "quaternion",
    "thin_indices",
]

log = logging.getLogger(__name__)

#: Standard zonedata of RAPID: name -> (pzone_tcp, pzone_ori), mm.
ZONES: dict[str, tuple[float, float]] = {
    "z0": (0.3, 0.3),
    "z1": (1.0, 1.0),
    "z5": (5.0, 8.0),
    "z10": (10.0, 15.0),
    "z15": (15.0, 23.0),
    "z20": (20.0, 30.0),
    "z30": (30.0, 45.0),
    "z40": (40.0, 60.0),
    "z50": (50.0, 75.0),
}

#: Zones smaller than z0, declared in the module when used: name -> radius, mm.
SMALL_ZONES: dict[str, float] = {"zCt020": 0.2, "zCt010": 0.1, "zCt005": 0.05}

# Value RAPID uses for an unused external axis.
_EXTAX_UNUSED = "9E+09"
# Decimals of the joint values (degrees) and of the move times (s) in the file.
_DEG_DECIMALS = 4
_TIME_DECIMALS = 4
# Fractions of a side of a corner at which the TCP distance is evaluated (zone choice):
# 0, then geometric from 1e-7 to 1 (ratio 1.2, so a crossing is overestimated by <= 20 %).
_ZONE_U = np.concatenate([[0.0], np.geomspace(1e-7, 1.0, 90)])
# RAPID reserved words that cannot name a module, procedure or data.
_RESERVED = {
    w.lower()
    for w in (
        "ALIAS AND BACKWARD CASE CONNECT CONST DEFAULT DIV DO ELSE ELSEIF ENDFOR ENDFUNC "
        "ENDIF ENDMODULE ENDPROC ENDRECORD ENDTEST ENDTRAP ENDWHILE ERROR EXIT FALSE FOR "
        "FROM FUNC GOTO IF INOUT LOCAL MOD MODULE NOSTEPIN NOT NOVIEW OR PERS PROC RAISE "
        "READONLY RECORD RETRY RETURN STEP SYSMODULE TEST THEN TO TRAP TRUE TRYNEXT UNDO "
        "VAR VIEWONLY WHILE WITH XOR"
    ).split()
}


class ToolLike(Protocol):
    """What the export needs of a tool: TCP (4, 4) m in the flange frame, mass kg,
    centre of mass (3,) m in the flange frame, inertia (3, 3) kg m² about the centre of
    mass (flange axes), and a name."""

    @property
    def name(self) -> str: ...
    @property
    def tcp(self) -> Any: ...
    @property
    def mass(self) -> float: ...
    @property
    def com(self) -> Any: ...
    @property
    def inertia(self) -> Any: ...


@dataclass(frozen=True, kw_only=True)
class RapidOptions:
    """How the RAPID module is written.

    Attributes
    ----------
    module : str
        Module name (a RAPID identifier, at most 32 characters).
    proc : str
        Name of the main procedure (one leg: the procedure that moves it; a cycle: the
        procedure that calls the legs).
    tool : str or None
        Name of the generated ``tooldata`` (and ``loaddata`` ``ld<tool>``) when a tool is
        given; default ``t`` + the tool's name. Without a tool the moves use ``tool0``.
    zone : str
        ``"auto"``: per target, the largest standard zone that keeps the joints within the
        tolerance (needs ``tcp_fk``), else ``fine``; or a zone name used for every
        intermediate target (``fine``, ``z1``, a zonedata declared elsewhere, ...). The
        last target of each leg is always ``fine``.
    speed : str
        Speed data of the timed moves. With ``\\T`` the controller takes the time from
        ``\\T``, so this matters only where ``\\T`` cannot be met.
    approach_speed : str
        Speed data of the untimed move to each leg's start.
    tol_deg : float, deg
        Joint tolerance: no joint of the executed joint-linear path (with its corner
        zones) leaves the planned trajectory by more than this at the planned times. Half
        goes to the target reduction, half to the zones (all of it to the reduction when
        the zone is not ``"auto"``).
    spacing_s : float or None, s
        Largest time between two targets (more targets where the tolerance alone would
        allow longer moves); None: no cap.
    dwell_s : float, s
        A cycle's dwell after each leg: ``WaitTime \\InPos, dwell_s;`` (0: none).
    tload : bool
        Pass ``\\TLoad:=`` the tool's loaddata on every move (RobotWare 6 and later), so
        that the controller's dynamic model uses the load the plan was made with.
    """

    module: str = "CloudtrajPlan"
    proc: str = "main"
    tool: str | None = None
    zone: str = "auto"
    speed: str = "v1000"
    approach_speed: str = "v100"
    tol_deg: float = 0.1
    spacing_s: float | None = None
    dwell_s: float = 0.0
    tload: bool = True

    def check(self) -> None:
        """Raise :class:`InputError` naming the first bad option."""
        for name in ("module", "proc", "speed", "approach_speed"):
            _ident(getattr(self, name), name)
        if self.tool is not None:
            _ident(self.tool, "tool")
        if self.zone != "auto":
            _ident(self.zone, "zone")
        if not _positive(self.tol_deg):
            raise InputError(
                "must be a positive number of degrees", field="tol_deg", value=self.tol_deg
            )
        if self.spacing_s is not None and not _positive(self.spacing_s):
            raise InputError(
                "must be a positive number of seconds or None",
                field="spacing_s",
                value=self.spacing_s,
            )
        if not (_positive(self.dwell_s) or self.dwell_s == 0):
            raise InputError("must be >= 0 s", field="dwell_s", value=self.dwell_s)
        if not isinstance(self.tload, bool):
            raise InputError("must be True or False", field="tload", value=self.tload)


@dataclass(frozen=True)
class RapidLeg:
    """One leg of a cycle: a procedure name and its sampled joint trajectory.

    ``t`` (K,) s strictly increasing, K >= 2; ``q`` (K, 6) rad.
    """

    name: str
    t: ArrayLike
    q: ArrayLike


@dataclass(frozen=True)
class RapidExport:
    """What was written. Per leg: the kept sample indices, the zones of the timed moves
    and the largest joint deviation (deg) of joint-linear motion from the samples."""

    path: str
    targets: list[NDArray[np.intp]] = field(repr=False)
    zones: list[list[str]] = field(repr=False)
    max_deviation_deg: list[float]
    samples: list[int]

    @property
    def n_targets(self) -> int:
        return int(sum(len(k) for k in self.targets))


def _positive(x: Any) -> bool:
    return bool(
        isinstance(x, (int, float, np.floating))
        and not isinstance(x, bool)
        and math.isfinite(x)
        and x > 0
    )


def _ident(value: Any, name: str) -> str:
    out = _rapid_ident(value, name)
    if out.lower() in _RESERVED:
        raise InputError("is a RAPID reserved word", field=name, value=value)
    return out


# --------------------------------------------------------------------------- reduction


def thin_indices(k: int, max_points: int) -> NDArray[np.intp]:
    """Indices of at most ``max_points`` of ``k`` samples, evenly spread, first and last kept."""
    if k <= max_points:
        return np.arange(k, dtype=np.intp)
    return np.round(np.linspace(0.0, k - 1.0, max_points)).astype(np.intp)


def _seg_dev(t: FloatArray, q: FloatArray, i: int, j: int) -> tuple[float, int]:
    """Largest joint deviation of samples i < k < j from the time-linear chord i -> j."""
    if j - i < 2:
        return 0.0, i
    u = (t[i + 1 : j] - t[i]) / (t[j] - t[i])
    lin = q[i] + u[:, None] * (q[j] - q[i])
    err = np.abs(q[i + 1 : j] - lin).max(axis=1)
    k = int(np.argmax(err))
    return float(err[k]), i + 1 + k


def _refine(t: FloatArray, q: FloatArray, keep: NDArray[np.bool_], tol: float) -> None:
    """Douglas–Peucker: split every kept segment at its worst sample until within tol."""
    idx = np.flatnonzero(keep)
    stack = list(zip(idx[:-1].tolist(), idx[1:].tolist(), strict=True))
    while stack:
        i, j = stack.pop()
        dev, k = _seg_dev(t, q, i, j)
        if dev > tol:
            keep[k] = True
            stack += [(i, k), (k, j)]


def _greedy(t: FloatArray, q: FloatArray, tol: float) -> list[int]:
    """From each target, the furthest sample whose chord holds (exponential then binary
    search, each chosen chord checked against all the samples it spans)."""
    k = t.shape[0]
    out = [0]
    i = 0
    while i < k - 1:
        good, step = i + 1, 1
        bad = k
        while good + step < k:
            if _seg_dev(t, q, i, good + step)[0] <= tol:
                good += step
                step *= 2
            else:
                bad = good + step
                break
        else:
            if _seg_dev(t, q, i, k - 1)[0] <= tol:
                good = k - 1
            else:
                bad = k - 1
        while bad - good > 1:
            mid = (good + bad) // 2
            if _seg_dev(t, q, i, mid)[0] <= tol:
                good = mid
            else:
                bad = mid
        out.append(good)
        i = good
    return out


def reduce_targets(
    t: ArrayLike, q: ArrayLike, tol: float, *, spacing: float | None = None
) -> NDArray[np.intp]:
    """Few samples such that time-linear interpolation between them stays within ``tol``.

    Two reductions in joint space (max-norm over the joints, the chord parametrised by
    time), the one with fewer targets kept: greedy furthest reach (from each target, the
    furthest sample whose chord holds, found by exponential and binary search), and
    Douglas–Peucker followed by a merge pass that drops each target whose neighbours'
    chord still holds. Then, with ``spacing``, extra targets so that no two are more than
    ``spacing`` apart (followed by a second Douglas–Peucker pass). Not a proven minimum,
    but every segment is checked against every sample it spans.

    Parameters
    ----------
    t : (K,) float, s
        Strictly increasing.
    q : (K, n) float, rad
    tol : float, rad
        Largest allowed ``|q_k - lerp(t_k)|`` for every sample k and joint.
    spacing : float, s, optional
        Largest time between two kept samples (approximately: the nearest sample).

    Returns
    -------
    (M,) int
        Sorted sample indices, the first and the last included.
    """
    tt, qq, _ = check_tq(t, q, min_points=2)
    if not _positive(tol):
        raise InputError("tol must be a positive number of radians", value=tol)
    k = tt.shape[0]
    # Two candidates, the fewer targets win: greedy furthest reach, and Douglas–Peucker
    # followed by a merge pass.
    greedy = _greedy(tt, qq, tol)
    keep = np.zeros(k, dtype=bool)
    keep[[0, -1]] = True
    _refine(tt, qq, keep, tol)
    idx = np.flatnonzero(keep).tolist()
    out = [idx[0]]
    for m in range(1, len(idx) - 1):
        if _seg_dev(tt, qq, out[-1], idx[m + 1])[0] > tol:
            out.append(idx[m])
    out.append(idx[-1])
    if len(greedy) < len(out):
        out = greedy
    keep[:] = False
    keep[out] = True
    if spacing is not None:
        if not _positive(spacing):
            raise InputError("spacing must be a positive number of seconds", value=spacing)
        kept = np.flatnonzero(keep)
        for i, j in zip(kept[:-1], kept[1:], strict=True):
            n = int(np.ceil((tt[j] - tt[i]) / spacing - 1e-9))
            if n > 1:
                cuts = tt[i] + (tt[j] - tt[i]) * np.arange(1, n) / n
                keep[np.clip(np.searchsorted(tt, cuts), i + 1, j - 1)] = True
        _refine(tt, qq, keep, tol)
    return np.flatnonzero(keep).astype(np.intp)


def corner_radii(
    q: ArrayLike, tcp_fk: Callable[[FloatArray], FloatArray], tol: float
) -> FloatArray:
    """The largest zone radius (mm) at each intermediate target that keeps joints within tol.

    A corner path at target k starts where the TCP enters the sphere of radius r around
    the TCP at target k, and ends where it leaves it. Assuming that the blended joint path
    stays within the joint-space box spanned by the entry point, the corner and the exit
    point, its deviation from the joint-linear path is at most the joint distance
    (max-norm) from the corner to the entry and exit points. That distance is at most
    ``tol`` on a side when the TCP reaches distance r within the first ``tol / span`` of
    the side (span: the side's largest joint change): r is the largest TCP distance from
    the corner at the sampled fractions u <= tol / span (0, then geometric from 1e-7 to 1,
    ratio 1.2), and the smaller of the two sides. Sampling can only underestimate r.

    Parameters
    ----------
    q : (M, 6) float, rad
        The targets, in order.
    tcp_fk : callable
        ``(N, 6) rad -> (N, 3) m``: TCP positions (any fixed frame).
    tol : float, rad
        Allowed joint deviation of a corner path.

    Returns
    -------
    (M - 2,) float, mm
    """
    qq = np.asarray(q, dtype=np.float64)
    m = qq.shape[0]
    if m < 3:
        return np.zeros(0)
    u = _ZONE_U
    corner = qq[1:-1]  # (C, 6)
    sides = np.stack([qq[:-2], qq[2:]], axis=1) - corner[:, None, :]  # (C, 2, 6)
    pts = corner[:, None, None, :] + u[None, None, :, None] * sides[:, :, None, :]
    tcp = np.asarray(tcp_fk(pts.reshape(-1, qq.shape[1])), dtype=np.float64)
    tcp = tcp.reshape(m - 2, 2, u.shape[0], 3) * 1000.0  # mm
    dist = np.linalg.norm(tcp - tcp[:, :, :1, :], axis=-1)  # (C, 2, S)
    span = np.abs(sides).max(axis=-1)  # (C, 2) rad
    allowed = u[None, None, :] * span[:, :, None] <= tol  # (C, 2, S)
    r_side = np.where(allowed, dist, 0.0).max(axis=-1)  # (C, 2)
    return np.asarray(r_side.min(axis=1), dtype=np.float64)


def choose_zones(
    q: ArrayLike,
    tcp_fk: Callable[[FloatArray], FloatArray],
    tol: float,
    zones: dict[str, tuple[float, float]] | None = None,
) -> list[str]:
    """The zone of each intermediate target: the largest that keeps the joints within tol.

    A zone fits a target when its radius ``max(pzone_tcp, pzone_ori)`` is at most the
    target's :func:`corner_radii`; ``fine`` when none fits.

    Parameters
    ----------
    q : (M, 6) float, rad
        The targets, in order.
    tcp_fk : callable
        ``(N, 6) rad -> (N, 3) m``: TCP positions (any fixed frame).
    tol : float, rad
        Allowed joint deviation of a corner path.
    zones : dict, optional
        name -> (pzone_tcp, pzone_ori) in mm; default :data:`ZONES` plus the small zones
        of :data:`SMALL_ZONES` (declared in the module when used).

    Returns
    -------
    list of str
        M - 2 zone names, for targets 1 .. M - 2.
    """
    table = sorted(
        (zones or {**ZONES, **{k: (r, r) for k, r in SMALL_ZONES.items()}}).items(),
        key=lambda kv: max(kv[1]),
    )
    out = []
    for r in corner_radii(q, tcp_fk, tol):
        best = "fine"
        for name, (p_tcp, p_ori) in table:
            if max(p_tcp, p_ori) <= r:
                best = name
        out.append(best)
    return out


def _small_zone(name: str) -> str:
    r = SMALL_ZONES[name]
    return (
        f"    CONST zonedata {name}:=[FALSE,{_num(r, 3)},{_num(r, 3)},{_num(r, 3)},"
        f"{_num(r / 10, 4)},{_num(r, 3)},{_num(r / 10, 4)}];"
    )


# --------------------------------------------------------------------------- tool data


def quaternion(rot: ArrayLike) -> FloatArray:
    """The unit quaternion ``[q1, q2, q3, q4]`` (q1 scalar, q1 >= 0) of a rotation (3, 3)."""
    r = np.asarray(rot, dtype=np.float64)
    tr = np.trace(r)
    cands = np.array(
        [
            [1 + tr, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]],
            [
                r[2, 1] - r[1, 2],
                1 + r[0, 0] - r[1, 1] - r[2, 2],
                r[0, 1] + r[1, 0],
                r[0, 2] + r[2, 0],
            ],
            [
                r[0, 2] - r[2, 0],
                r[0, 1] + r[1, 0],
                1 - r[0, 0] + r[1, 1] - r[2, 2],
                r[1, 2] + r[2, 1],
            ],
            [
                r[1, 0] - r[0, 1],
                r[0, 2] + r[2, 0],
                r[1, 2] + r[2, 1],
                1 - r[0, 0] - r[1, 1] + r[2, 2],
            ],
        ]
    )
    k = int(np.argmax(np.diag(cands)))
    qv = cands[k] / np.linalg.norm(cands[k])
    return qv if qv[0] >= 0 else -qv


def _num(x: float, decimals: int = 4) -> str:
    s = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _load_fields(tool: ToolLike) -> str:
    """``mass,[cog mm],[aom],ix,iy,iz`` of a tool: principal axes of its inertia."""
    mass = float(tool.mass)
    if not (math.isfinite(mass) and mass >= 0):
        raise InputError("must be a finite mass >= 0 kg", field="tool.mass", value=mass)
    com = np.asarray(tool.com, dtype=np.float64).reshape(3)
    inertia = np.asarray(tool.inertia, dtype=np.float64).reshape(3, 3)
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
        raise InputError("contains NaN or inf", field="tool.com/inertia")
    inertia = 0.5 * (inertia + inertia.T)
    moments, axes = np.linalg.eigh(inertia)
    if np.allclose(inertia, np.diag(np.diag(inertia)), atol=1e-12):
        moments, axes = np.diag(inertia).copy(), np.eye(3)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    if np.any(moments < -1e-9):
        raise InputError("is not positive semi-definite", field="tool.inertia", value=moments)
    # The controller rejects a zero mass on a held tool; 1 g is tool0's own load.
    mass_s = _num(max(mass, 0.001), 3)
    cog = ",".join(_num(v * 1000.0, 2) for v in com)
    aom = ",".join(_num(v, 6) for v in quaternion(axes))
    mom = ",".join(_num(max(v, 0.0), 4) for v in moments)
    return f"{mass_s},[{cog}],[{aom}],{mom}"


def tooldata(tool: ToolLike, name: str) -> str:
    """``TASK PERS tooldata`` of a robot-held tool: TCP in mm and quaternion, load."""
    tcp = np.asarray(tool.tcp, dtype=np.float64).reshape(4, 4)
    pos = ",".join(_num(v * 1000.0, 2) for v in tcp[:3, 3])
    rot = ",".join(_num(v, 6) for v in quaternion(tcp[:3, :3]))
    return f"TASK PERS tooldata {name}:=[TRUE,[[{pos}],[{rot}]],[{_load_fields(tool)}]];"


def loaddata(tool: ToolLike, name: str) -> str:
    """``TASK PERS loaddata`` of the tool's whole load (gripper plus what it carries)."""
    return f"TASK PERS loaddata {name}:=[{_load_fields(tool)}];"


# --------------------------------------------------------------------------- writer


def _deg(x: float) -> str:
    s = f"{x:.{_DEG_DECIMALS}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def to_rapid(
    path: PathLike,
    t: ArrayLike,
    q: ArrayLike,
    *,
    options: RapidOptions | None = None,
    tool: ToolLike | None = None,
    tcp_fk: Callable[[FloatArray], FloatArray] | None = None,
) -> RapidExport:
    """Write one leg as a RAPID module: targets, tool data and ``PROC options.proc``.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mod`` file (written atomically).
    t : (K,) float, s
        Sample times, strictly increasing, K >= 2; fine (1 ms) so that the tolerance is
        checked between targets (see :func:`cloudtraj.report.export.resample`).
    q : (K, 6) float, rad
    options : RapidOptions, optional
    tool : ToolLike, optional
        The cell's tool; its ``tooldata`` and ``loaddata`` are declared and used.
    tcp_fk : callable, optional
        ``(N, 6) rad -> (N, 3) m``; needed for ``zone="auto"``.

    Returns
    -------
    RapidExport

    Raises
    ------
    InputError
        Bad arrays, options or tool data.
    """
    opts = options or RapidOptions()
    return to_rapid_cycle(
        path, [RapidLeg(opts.proc, t, q)], options=opts, tool=tool, tcp_fk=tcp_fk, main=False
    )


def to_rapid_cycle(
    path: PathLike,
    legs: Sequence[RapidLeg],
    *,
    options: RapidOptions | None = None,
    tool: ToolLike | None = None,
    tcp_fk: Callable[[FloatArray], FloatArray] | None = None,
    main: bool = True,
    main_body: Sequence[str] | None = None,
    declarations: Sequence[str] = (),
) -> RapidExport:
    """Write a whole cycle as one RAPID module: a procedure per leg and a main procedure.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mod`` file (written atomically).
    legs : list of RapidLeg
        In cycle order; their names are the procedure names.
    options, tool, tcp_fk
        As :func:`to_rapid`.
    main : bool
        Write ``PROC options.proc`` calling the legs (with the dwell); False writes the
        legs only (one leg named ``options.proc`` is then the whole program).
    main_body : list of str, optional
        The statements of ``PROC options.proc`` instead of the plain calls (multi-robot
        programs: synchronisation and planned waits around the leg calls).
    declarations : list of str
        Module-level declarations written before the targets (``PERS tasks``, ``VAR
        syncident``).

    Returns
    -------
    RapidExport

    Raises
    ------
    InputError
        Bad arrays, options, leg names (duplicate, not identifiers, reserved) or tool data.
    """
    from cloudtraj import __version__

    opts = options or RapidOptions()
    if not isinstance(opts, RapidOptions):
        raise InputError("options must be a RapidOptions", value=type(opts).__name__)
    opts.check()
    if isinstance(legs, (str, bytes)) or not isinstance(legs, Sequence) or not legs:
        raise InputError("legs must be a non-empty list of RapidLeg")
    if opts.zone == "auto" and tcp_fk is None:
        raise InputError(
            "zone 'auto' needs tcp_fk (the TCP position of a configuration); "
            "give a cell, or a zone name such as 'fine' or 'z1'",
            field="zone",
        )
    names = [opts.module.lower()] + ([opts.proc.lower()] if main else [])
    checked = []
    for i, leg in enumerate(legs):
        if not isinstance(leg, RapidLeg):
            raise InputError("must be a RapidLeg", field=f"legs[{i}]", value=type(leg).__name__)
        name = _ident(leg.name, f"legs[{i}].name")
        if name.lower() in names:
            raise InputError(
                "names must be unique (RAPID ignores case): module, main procedure and legs",
                field=f"legs[{i}].name",
                value=name,
            )
        names.append(name.lower())
        tt, qq, _ = check_tq(leg.t, leg.q, n=6, min_points=2)
        checked.append((name, tt, qq))
    tool_name = "tool0"
    load_name = None
    head: list[str] = []
    if tool is not None:
        base = "".join(c for c in str(tool.name) if c.isalnum()) or "Tool"
        default = ("t" + base[:1].upper() + base[1:])[:RAPID_MAX_IDENT]
        tool_name = _ident(opts.tool or default, "tool")
        load_name = _ident((tool_name[: RAPID_MAX_IDENT - 5] + "_load"), "loaddata name")
        for nm in (tool_name, load_name):
            if nm.lower() in names:
                raise InputError("clashes with a module or procedure name", field="tool", value=nm)
        head += [
            "    ! The cell's tool: TCP in mm and quaternion [q1..q4] in the flange frame;",
            "    ! load: mass kg, centre of mass mm, principal axes (quaternion), moments kg m2.",
            f"    {tooldata(tool, tool_name)}",
            f"    {loaddata(tool, load_name)}",
        ]
    elif opts.tool is not None:
        tool_name = opts.tool
    tol = math.radians(opts.tol_deg)
    auto = opts.zone == "auto"
    tol_red = tol / 2 if auto else tol
    tload = f"\\TLoad:={load_name}" if (load_name is not None and opts.tload) else ""

    decl: list[str] = []
    procs: list[str] = []
    kept, zones_out, devs = [], [], []
    extax = ",".join([_EXTAX_UNUSED] * 6)
    for li, (name, tt, qq) in enumerate(checked):
        idx = reduce_targets(tt, qq, tol_red, spacing=opts.spacing_s)
        tk, qk = tt[idx], qq[idx]
        qdeg = np.round(np.degrees(qk), _DEG_DECIMALS)
        if auto and tcp_fk is not None:
            zones = choose_zones(np.radians(qdeg), tcp_fk, tol - tol_red)
        else:
            zones = [opts.zone] * (len(idx) - 2)
        zones = zones + ["fine"]
        # Times rounded cumulatively, so the move times add up to the planned duration.
        tr = np.round(tk - tk[0], _TIME_DECIMALS)
        qfile = np.radians(qdeg)
        lin = np.stack([np.interp(tt, tk, qfile[:, j]) for j in range(6)], axis=1)
        dev = float(np.degrees(np.abs(lin - qq).max()))
        kept.append(idx)
        zones_out.append(zones)
        devs.append(dev)
        width = max(3, len(str(len(idx))))
        tnames = [f"j{li + 1}_{i:0{width}d}" for i in range(len(idx))]
        decl.append(
            f"    ! {name}: {len(idx)} targets from {tt.shape[0]} samples, "
            f"{float(tt[-1] - tt[0]):.4f} s; joint-linear deviation {dev:.4f} deg."
        )
        for tn, row in zip(tnames, qdeg, strict=True):
            decl.append(
                f"    CONST jointtarget {tn}:=[[{','.join(_deg(v) for v in row)}],[{extax}]];"
            )
        procs += [
            "",
            f"    PROC {name}()",
            "        ! To the start, untimed; then the planned trajectory.",
            f"        MoveAbsJ {tnames[0]}\\NoEOffs, {opts.approach_speed}, fine, "
            f"{tool_name}{tload};",
        ]
        for i in range(1, len(idx)):
            dt = float(tr[i] - tr[i - 1])
            procs.append(
                f"        MoveAbsJ {tnames[i]}\\NoEOffs, {opts.speed}\\T:={dt:.{_TIME_DECIMALS}f}, "
                f"{zones[i - 1]}, {tool_name}{tload};"
            )
        procs.append("    ENDPROC")
    if main and main_body is not None:
        procs += ["", f"    PROC {opts.proc}()", *(f"        {ln}" for ln in main_body)]
        procs.append("    ENDPROC")
    elif main:
        procs += ["", f"    PROC {opts.proc}()"]
        for name, _, _ in checked:
            procs.append(f"        {name};")
            if opts.dwell_s > 0:
                procs.append(f"        WaitTime \\InPos, {opts.dwell_s:.3f};")
        procs.append("    ENDPROC")
    used = sorted({z for zs in zones_out for z in zs if z in SMALL_ZONES}, reverse=True)
    if used:
        head += ["    ! Zones smaller than z0 (mm, deg), for tight joint tolerances."]
        head += [_small_zone(z) for z in used]
    total = sum(float(tt[-1] - tt[0]) for _, tt, _ in checked)
    lines = [
        f"MODULE {opts.module}",
        f"    ! Generated by cloudtraj {__version__}. Joint values in degrees.",
        f"    ! {len(checked)} leg(s), {total:.4f} s of timed motion; joint tolerance "
        f"{opts.tol_deg:g} deg (targets {math.degrees(tol_red):g}, zones "
        f"{math.degrees(tol - tol_red):g}).",
        "    ! Each timed MoveAbsJ takes \\T:= the planned time between its two targets, s.",
        "    ! Check the motion in RobotStudio (reduced speed) before running it on the robot.",
        *head,
        *(f"    {d}" for d in declarations),
        "",
        *decl,
        *procs,
        "ENDMODULE",
        "",
    ]
    atomic_write_text(path, "\n".join(lines))
    log.debug("wrote RAPID module %s: %d legs", os.fspath(path), len(checked))
    return RapidExport(
        os.fspath(path), kept, zones_out, devs, [tt.shape[0] for _, tt, _ in checked]
    )
