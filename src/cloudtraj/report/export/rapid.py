"""ABB RAPID: a module that the IRC5 / OmniCore controller runs with the planned timing.

The joint trajectory (sampled finely, e.g. at 1 ms) is reduced to few ``jointtarget`` s
such that joint-linear motion between them, at the planned times, stays within a joint
tolerance of the plan (:func:`reduce_targets`, a Douglas–Peucker reduction in joint space
followed by a merge pass). Each timed ``MoveAbsJ`` carries ``\\T:=`` the planned time
between its two targets; the zone of each intermediate target is the largest standard
zone whose corner path keeps the joints within the rest of the tolerance
(:func:`choose_zones`); where none does, the smallest declared zone (never a ``fine``
stop inside timed motion unless the plan is at rest there). The stated deviation
(:attr:`RapidExport.max_deviation_deg`) counts the corner paths
(:func:`corner_deviation`). Speeds and zones are RAPID's predefined data or declared
(:data:`SPEEDS`, :data:`ZONES`, :data:`SMALL_ZONES`); anything else is refused. The
tool's ``tooldata`` and ``loaddata`` come from the cell's tool in ABB's units (mm, kg,
quaternion ``[q1..q4]`` with q1 the scalar part, kg·m² about the principal axes).

Stations (:class:`RapidStation`) are ``robtarget`` s with the ``confdata`` of the planned
configuration, in a ``wobjdata`` per machine, so that a touch-up on the robot moves them;
a leg's last move is a timed ``MoveJ`` to its goal's robtarget (one function writes a
station's moves: :func:`_station_move`). The program's world (``world``): a single
robot's base frame, or the cell's frame for a MultiMove task, whose work objects are then
shared (``PERS``) by every task and whose robot base frame the module states for
calibration. A robtarget is the TCP in its work object's frame either way.

A whole cycle is one module: one procedure per leg and a main procedure that moves
untimed to the first leg's start, then calls the legs in order (each starting where the
one before ended: legs that do not join are refused), with an optional
``WaitTime \\InPos`` dwell after each.

Inputs are SI (s, rad, m, kg); degrees and millimetres appear only in the file.
"""

from __future__ import annotations

import logging
import math
import os
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj._joint_csv import FloatArray, PathLike, check_tq
from cloudtraj._rapid_names import RESERVED
from cloudtraj.errors import DeviationError, InputError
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
    "SPEEDS",
    "RapidStation",
    "rapid_station",
    "corner_deviation",
    "robtarget",
    "wobjdata",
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
    "z60": (60.0, 90.0),
    "z80": (80.0, 120.0),
    "z100": (100.0, 150.0),
    "z150": (150.0, 225.0),
    "z200": (200.0, 300.0),
}

#: Zones smaller than z0, declared in the module when used: name -> radius, mm.
SMALL_ZONES: dict[str, float] = {
    "zCt020": 0.2,
    "zCt010": 0.1,
    "zCt005": 0.05,
    "zCt002": 0.02,
    "zCt001": 0.01,
}

#: The predefined speeddata of RAPID (TCP speed, mm/s; ``vmax`` the robot's maximum).
SPEEDS: frozenset[str] = frozenset(
    ["vmax"]
    + [
        f"v{v}"
        for v in (5, 10, 20, 30, 40, 50, 60, 80, 100, 150, 200, 300, 400, 500, 600, 800, 1000)
        + (1500, 2000, 2500, 3000, 4000, 5000, 6000, 7000)
    ]
)

# Value RAPID uses for an unused external axis.
_EXTAX_UNUSED = "9E+09"
# A stated deviation above the tolerance by more than the file's joint resolution is too
# large (deg).
_DEV_SLACK_DEG = 1e-4
# Decimals of the joint values (degrees) and of the move times (s) in the file.
_DEG_DECIMALS = 4
_TIME_DECIMALS = 4
# Fractions of a side of a corner at which the TCP distance is evaluated (zone choice):
# 0, then geometric from 1e-7 to 1 (ratio 1.2, so a crossing is overestimated by <= 20 %).
_ZONE_U = np.concatenate([[0.0], np.geomspace(1e-7, 1.0, 90)])
# RAPID reserved words that cannot name a module, procedure or data.
_RESERVED = RESERVED


class _MassLike(Protocol):
    """A named body's load: ``mass`` kg, ``com`` (3,) m and ``inertia`` (3, 3) kg m² about
    the centre of mass, both in the flange frame (flange axes)."""

    @property
    def name(self) -> str: ...
    @property
    def mass(self) -> float: ...
    @property
    def com(self) -> Any: ...
    @property
    def inertia(self) -> Any: ...


class ToolLike(_MassLike, Protocol):
    """What the export needs of a tool: its load (:class:`_MassLike`) and its TCP (4, 4) m
    in the flange frame."""

    @property
    def tcp(self) -> Any: ...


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
        goes to the target reduction, half to the zones' corner paths (all of it to the
        reduction with ``fine``). A program whose stated deviation (targets plus corner
        paths) exceeds it is refused unless ``allow_deviation``.
    spacing_s : float or None, s
        Largest time between two targets (more targets where the tolerance alone would
        allow longer moves); None: no cap.
    dwell_s : float, s
        A cycle's dwell after each leg: ``WaitTime \\InPos, dwell_s;`` (0: none).
    tload : bool
        Pass ``\\TLoad:=`` the tool's loaddata on every move (RobotWare 6 and later), so
        that the controller's dynamic model uses the load the plan was made with.
    allow_deviation : bool
        Write a program whose stated joint deviation exceeds ``tol_deg`` (a warning says
        so, in the module too); default False: such a program is refused
        (:class:`~cloudtraj.errors.DeviationError`) and nothing is written.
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
    allow_deviation: bool = False

    def check(self) -> None:
        """Raise :class:`InputError` naming the first bad option: speeds and zones must be
        RAPID's predefined data (:data:`SPEEDS`, :data:`ZONES`, ``fine``) or the small zones
        this module declares (:data:`SMALL_ZONES`), so that the module links."""
        for name in ("module", "proc", "speed", "approach_speed"):
            _ident(getattr(self, name), name)
        for name in ("speed", "approach_speed"):
            v = getattr(self, name)
            if v not in SPEEDS:
                raise InputError(
                    "is not a predefined speeddata; expected one of v5, v10, ..., v1000, "
                    "v1500, ..., v7000 or vmax (mm/s)",
                    field=name,
                    value=v,
                )
        if self.tool is not None:
            _ident(self.tool, "tool")
        if self.zone != "auto" and self.zone != "fine" and self.zone not in ZONES:
            if self.zone not in SMALL_ZONES:
                raise InputError(
                    "is not a predefined zonedata; expected 'auto', fine, z0, z1, z5, z10, "
                    "z15, z20, z30, z40, z50, z60, z80, z100, z150, z200, or one of the "
                    f"declared small zones {', '.join(SMALL_ZONES)}",
                    field="zone",
                    value=self.zone,
                )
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
        if not isinstance(self.allow_deviation, bool):
            raise InputError(
                "must be True or False", field="allow_deviation", value=self.allow_deviation
            )


@dataclass(frozen=True)
class RapidStation:
    """A station as the module writes it: a ``robtarget`` in its machine's ``wobjdata``.

    ``name``: of the robtarget (``p`` + name when written); ``wobj``: of the work object
    (``wobj`` + the machine's name), None for the world frame (``wobj0``); ``frame``
    (4, 4): the machine's frame in the cell frame, m (the work object's user frame is that
    frame in the program's world: see ``world`` of :func:`to_rapid_cycle`); ``conf``: ABB
    confdata ``[cf1, cf4, cf6, cfx]`` of the planned configuration there
    (:func:`cloudtraj.robot.confdata.confdata`). The TCP pose is the forward kinematics
    of the leg's planned end (start) configuration (``tcp_pose``). ``joints``: taught as
    joint angles (``q_deg``): written as the ``jointtarget`` of the planned configuration,
    reached by ``MoveAbsJ``, as taught."""

    name: str
    wobj: str | None
    frame: ArrayLike
    conf: tuple[int, int, int, int]
    joints: bool = False


def rapid_station(cell: Any, name: str, q: ArrayLike, *, pick: bool = False) -> RapidStation | None:
    """The :class:`RapidStation` of a cell's station ``name`` reached in configuration q
    (6,) rad: its machine's work object (the machine's pose in the cell frame) and the
    confdata of q (the station's own, as the file gave it, where q lies within
    :data:`~cloudtraj.robot.confdata.EDGE_TOL_DEG` of a quadrant's edge and either side
    names it); a station taught as joint angles is a jointtarget. None when the cell has
    no station of that name.

    A station with a process (pick and place) is two robtargets: its stand-off, where the
    transfers end and start (named ``name_above``), and with ``pick`` its taught pick
    point (``name``); both are reached by Cartesian moves, so neither is a jointtarget."""
    import re

    from cloudtraj.robot.confdata import confdata, edge_confs

    if name not in getattr(cell, "stations", {}):
        return None
    st = cell.stations[name]
    m = next((m for m in cell.machines if m.name == st.machine), None)
    qa = np.asarray(q, dtype=np.float64)
    conf = tuple(int(v) for v in confdata(cell.robot, qa))
    own = getattr(st, "conf", None)
    if own is not None and None not in own and tuple(own) in edge_confs(cell.robot, qa):
        conf = tuple(int(v) for v in own)
    joints = str(getattr(st, "taught", "")).startswith("q_deg")
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if name in getattr(cell, "processes", {}):
        joints = False
        ident = ident if pick else f"{ident}_above"
    if m is None or getattr(m, "pose", None) is None:
        return RapidStation(ident, None, np.eye(4), conf, joints)  # type: ignore[arg-type]
    return RapidStation(ident, "wobj" + _name_part(m.name), np.asarray(m.pose), conf, joints)  # type: ignore[arg-type]


def _name_part(name: str, width: int = RAPID_MAX_IDENT - 4) -> str:
    """A user's name as the tail of a RAPID identifier: the name itself where it is one
    (letters, digits and '_', at most ``width`` characters); else its head made one, and
    six hex digits of its SHA-256, so that two names that differ only in characters
    RAPID cannot hold, or beyond ``width``, never share a work object."""
    import hashlib
    import re

    clean = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if clean == name and len(name) <= width:
        return name
    digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:6]
    return f"{clean[: width - 7]}_{digest}"


@dataclass(frozen=True)
class RapidLeg:
    """One leg of a cycle: a procedure name and its sampled joint trajectory.

    ``t`` (K,) s strictly increasing, K >= 2; ``q`` (K, 6) rad. ``start`` / ``goal``: the
    stations at its ends (robtargets the technician can touch up), or None (jointtargets).
    """

    name: str
    t: ArrayLike
    q: ArrayLike
    start: RapidStation | None = None
    goal: RapidStation | None = None


@dataclass(frozen=True)
class RapidStep:
    """One station of a pick-and-place cycle as the module runs it (its procedure): a
    ``MoveL`` from the stand-off down to the pick point, the gripper's output and its
    confirmation, the payload (``GripLoad``), the dwell, a ``MoveL`` back up.

    Attributes
    ----------
    name : str — the procedure's name
    pick : RapidStation — the pick point (the station's taught pose: ``p`` + its name)
    standoff : RapidStation — the stand-off, where the approach starts (``p`` + name
        ``_above``)
    retract_end : RapidStation — where the retract ends (the stand-off's station when
        the retract is as long as the approach)
    q_standoff, q_pick, q_end : (6,) float, rad — the planned joints at the approach's
        start, at the pick point, at the retract's end (the robtargets' confdata and
        poses are theirs)
    approach_s, retract_s : float, s — the lines' planned durations (``\\T``)
    action : {"grip", "release"} or None — None: no gripper I/O, the load unchanged
    do, di : str or None — the output that commands the gripper (1 grips, 0 releases),
        the input that confirms it (1 closed, 0 open; None: no confirmation is waited for)
    timeout_s : float, s — the longest wait for ``di``
    dwell_s : float, s — the wait after the action (``WaitTime \\InPos``)
    """

    name: str
    pick: RapidStation
    standoff: RapidStation
    retract_end: RapidStation
    q_standoff: ArrayLike
    q_pick: ArrayLike
    q_end: ArrayLike
    approach_s: float
    retract_s: float
    action: str | None = None
    do: str | None = None
    di: str | None = None
    timeout_s: float = 2.0
    dwell_s: float = 0.0


@dataclass(frozen=True)
class RapidExport:
    """What was written. Per leg: the kept sample indices, the zones of the timed moves
    and the largest joint deviation (deg) of joint-linear motion from the samples."""

    path: str
    targets: list[NDArray[np.intp]] = field(repr=False)
    zones: list[list[str]] = field(repr=False)
    #: per leg, the stated bound of the executed path's joint deviation from the plan:
    #: the targets' joint-linear deviation plus the largest corner path's (deg)
    max_deviation_deg: list[float]
    samples: list[int]
    #: per leg, the largest joint deviation of a zone's corner path from the joint-linear
    #: path (deg), counted in ``max_deviation_deg``
    corner_deviation_deg: list[float] = field(default_factory=list)
    #: the module's text (what was written, or would be with ``write=False``)
    text: str = field(default="", repr=False)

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


def comment_text(text: object) -> str:
    """``text`` made safe for a RAPID ``!`` comment: a line break (or any other control or
    line-separator character) in a user's name would end the comment and start code."""
    import unicodedata

    return "".join(
        "?" if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp") else c for c in str(text)
    )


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


# Fractions of a side at which the TCP's distance from the corner is sampled to find where
# a zone's corner path starts: geometric from 1e-7 to 0.5 (ratio about 1.02; the start is
# overestimated by at most 2 %); a zone never reaches past half a move (the controller
# shrinks it there).
_ENTRY_U = np.geomspace(1e-7, 0.5, 800)


def _zone_radius(name: str) -> float:
    if name in ZONES:
        return max(ZONES[name])
    if name in SMALL_ZONES:
        return SMALL_ZONES[name]
    return 0.0  # fine


def corner_deviation(
    q: ArrayLike, zones: Sequence[str], tcp_fk: Callable[[FloatArray], FloatArray] | None
) -> FloatArray:
    """A bound of each corner path's joint deviation from the joint-linear path, rad.

    The corner path at target k starts where the TCP comes within the zone's radius
    (``max(pzone_tcp, pzone_ori)``) of target k and ends where it leaves it, at most half
    of each side. Whatever the controller's blend, it stays within the joint-space box of
    its entry point, the corner and its exit point (a convex blend), as does the
    joint-linear path it replaces; so no joint of it is further from the joint-linear path
    at any instant than the box's widest side. That width is returned (0 at ``fine``).

    Parameters
    ----------
    q : (M, 6) float, rad — the targets in order
    zones : M - 2 zone names, of targets 1 .. M - 2
    tcp_fk : ``(N, 6) rad -> (N, 3) m``; None: every side's half is taken (the largest
        corner a zone may have)

    Returns
    -------
    (M - 2,) float, rad
    """
    qq = np.asarray(q, dtype=np.float64)
    m = qq.shape[0]
    out = np.zeros(max(m - 2, 0))
    for k in range(1, m - 1):
        r = _zone_radius(zones[k - 1])
        if r <= 0.0:
            continue
        ends = []
        for nb in (qq[k - 1], qq[k + 1]):
            side = nb - qq[k]
            u_hit = 0.5
            if tcp_fk is not None:
                pts = qq[k] + _ENTRY_U[:, None] * side[None, :]
                tcp = np.asarray(tcp_fk(np.vstack([qq[k][None], pts])), dtype=np.float64)
                d = np.linalg.norm(tcp[1:] - tcp[0], axis=1) * 1000.0
                hit = np.flatnonzero(d >= r)
                if hit.size:
                    u_hit = float(_ENTRY_U[hit[0]])
            ends.append(qq[k] + u_hit * side)
        box = np.stack([ends[0], qq[k], ends[1]])
        out[k - 1] = float((box.max(axis=0) - box.min(axis=0)).max())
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
    return _loaddata_fields(tool.mass, tool.com, tool.inertia, "tool")


def _loaddata_fields(mass_kg: float, com: ArrayLike, inertia_: ArrayLike, what: str) -> str:
    """``mass,[cog mm],[aom],ix,iy,iz`` of a load: ``mass_kg`` kg, ``com`` (3,) m and
    ``inertia_`` (3, 3) kg m² about it, both in the frame the loaddata is read in; the
    moments about its principal axes (``aom`` their orientation in that frame). ``what``:
    the field named by an error (``tool``, ``part``)."""
    mass = float(mass_kg)
    if not (math.isfinite(mass) and mass >= 0):
        raise InputError("must be a finite mass >= 0 kg", field=f"{what}.mass", value=mass)
    com = np.asarray(com, dtype=np.float64).reshape(3)
    inertia = np.asarray(inertia_, dtype=np.float64).reshape(3, 3)
    if not (np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
        raise InputError("contains NaN or inf", field=f"{what}.com/inertia")
    inertia = 0.5 * (inertia + inertia.T)
    moments, axes = np.linalg.eigh(inertia)
    if np.allclose(inertia, np.diag(np.diag(inertia)), atol=1e-12):
        moments, axes = np.diag(inertia).copy(), np.eye(3)
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    if np.any(moments < -1e-9):
        raise InputError("is not positive semi-definite", field=f"{what}.inertia", value=moments)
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


class PayloadLike(_MassLike, Protocol):
    """What the export needs of a carried part (:class:`~cloudtraj.workcell.process.Part`):
    its load (:class:`_MassLike`); ``point_mass``: the cell file said
    ``inertia: point_mass``."""

    @property
    def point_mass(self) -> bool: ...


def payload_in_tool(part: PayloadLike, tcp: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The centre of mass (3,) m and the inertia (3, 3) kg m² about it of a part held by a
    tool whose TCP is ``tcp`` (4, 4) m in the flange frame, in the TOOL frame: ``c' =
    R^T (c - p)``, ``I' = R^T I R`` (R, p the TCP's rotation and position).

    ABB's RAPID reference (loaddata, ``cog`` and ``aom``): the centre of gravity and the
    axes of moment of a *payload* are defined in the tool coordinate system (of a robot-
    held tool), those of a *tool* (``tooldata.tload``) in the wrist coordinate system
    (the flange, tool0). The loaddata of ``GripLoad`` is a payload's.
    """
    T = np.asarray(tcp, dtype=np.float64).reshape(4, 4)
    R, p = T[:3, :3], T[:3, 3]
    com = R.T @ (np.asarray(part.com, dtype=np.float64).reshape(3) - p)
    inertia = R.T @ np.asarray(part.inertia, dtype=np.float64).reshape(3, 3) @ R
    return com, inertia


def payload_loaddata(part: PayloadLike, tcp: ArrayLike, name: str) -> str:
    """``TASK PERS loaddata`` of a part for ``GripLoad``: its mass, and its centre of
    gravity and principal axes in the tool frame (:func:`payload_in_tool`), mm, kg m²."""
    com, inertia = payload_in_tool(part, tcp)
    return f"TASK PERS loaddata {name}:=[{_loaddata_fields(part.mass, com, inertia, 'part')}];"


def _pose_fields(T: Any) -> str:
    """``[x,y,z],[q1,q2,q3,q4]`` of a pose (4, 4) in mm and a unit quaternion."""
    Ta = np.asarray(T, dtype=np.float64)
    pos = ",".join(_num(v * 1000.0, 3) for v in Ta[:3, 3])
    rot = ",".join(_num(v, 8) for v in quaternion(Ta[:3, :3]))
    return f"[{pos}],[{rot}]"


def wobjdata(name: str, frame: ArrayLike, *, shared: bool = False) -> str:
    """A fixed work object (not robot-held, fixed user frame) whose user frame is ``frame``
    (4, 4) in the world frame, m; its object frame is the user frame. Redefining it on the
    robot moves every robtarget in it. ``TASK PERS`` (this task's own), or with ``shared``
    ``PERS``: one object for every task of the controller that declares it (MultiMove)."""
    storage = "PERS" if shared else "TASK PERS"
    value = f'[FALSE,TRUE,"",[{_pose_fields(frame)}],[[0,0,0],[1,0,0,0]]]'
    return f"{storage} wobjdata {name}:={value};"


def robtarget(name: str, pose: ArrayLike, conf: Sequence[int]) -> str:
    """``CONST robtarget``: the TCP pose (4, 4) in its work object's frame, m, and the arm's
    configuration ``[cf1, cf4, cf6, cfx]``; external axes unused."""
    cf = ",".join(str(int(v)) for v in conf)
    ext = ",".join([_EXTAX_UNUSED] * 6)
    return f"CONST robtarget {name}:=[{_pose_fields(pose)},[{cf}],[{ext}]];"


# --------------------------------------------------------------------------- writer


def _deg(x: float) -> str:
    s = f"{x:.{_DEG_DECIMALS}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


#: The frames a module's world can be: the robot's base frame (one robot), or the cell's
#: frame (every task of a MultiMove controller, each robot's base frame calibrated in it).
WORLDS = ("base", "cell")


def to_rapid(
    path: PathLike,
    t: ArrayLike,
    q: ArrayLike,
    *,
    options: RapidOptions | None = None,
    tool: ToolLike | None = None,
    tcp_fk: Callable[[FloatArray], FloatArray] | None = None,
    tcp_pose: Callable[[FloatArray], FloatArray] | None = None,
    start: RapidStation | None = None,
    goal: RapidStation | None = None,
    base: ArrayLike | None = None,
    world: str = "base",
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
    tcp_pose : callable, optional
        ``(N, 6) rad -> (N, 4, 4) m``: TCP poses in the robot base frame; needed for
        stations (robtargets).
    start, goal : RapidStation, optional
        The stations at the leg's ends.
    base, world
        As :func:`to_rapid_cycle`.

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
        path,
        [RapidLeg(opts.proc, t, q, start, goal)],
        options=opts,
        tool=tool,
        tcp_fk=tcp_fk,
        tcp_pose=tcp_pose,
        main=False,
        base=base,
        world=world,
    )


class _Data:
    """The module's data that the procedures' moves use: work objects and station targets.

    ``world_T`` (4, 4): the program's world frame in the cell frame; ``base`` (4, 4): the
    robot's base frame in the cell frame; ``tcp_pose``: TCP poses in the base frame. A
    station's robtarget is its TCP pose in its work object's object frame, which the
    controller puts at ``uframe`` in the world: ``inv(frame) @ base @ tcp_pose(q)`` with
    ``frame`` the machine's frame in the cell frame, whatever the world."""

    def __init__(
        self,
        world_T: FloatArray,
        base: FloatArray,
        tcp_pose: Callable[[FloatArray], FloatArray] | None,
        reserved: set[str],
    ) -> None:
        self.world_T, self.base, self.tcp_pose = world_T, base, tcp_pose
        self.reserved = reserved
        #: by lower-case name: (name, user frame in the world (4, 4) m)
        self.wobjs: dict[str, tuple[str, FloatArray]] = {}
        #: station targets by lower-case name: (their declaration, their wobj)
        self.targets: dict[str, tuple[str, str]] = {}

    def wobj(self, st: RapidStation, where: str) -> tuple[str, FloatArray]:
        """The work object (name, frame in the cell frame) of a station: its machine's, or
        ``wobj0`` (the world)."""
        if st.wobj is None:
            return "wobj0", self.world_T
        wname = _ident(st.wobj[:RAPID_MAX_IDENT], f"{where}.wobj")
        frame = np.asarray(st.frame, dtype=np.float64).reshape(4, 4)
        uframe = np.linalg.inv(self.world_T) @ frame
        if wname.lower() in self.wobjs and not np.allclose(self.wobjs[wname.lower()][1], uframe):
            raise InputError("one work object, two frames", field=f"{where}.wobj")
        self.wobjs[wname.lower()] = (wname, uframe)
        return wname, frame

    def declare(self, name: str, line_of: Callable[[str], str], wobj: str, where: str) -> str:
        """Declare a station's target ``name`` (its line from ``line_of(name)``), renamed
        ``name_<k>`` when a different target already holds the name."""
        line = line_of(name)
        if name.lower() in self.targets and self.targets[name.lower()][0] != line:
            name = _ident(f"{name[:27]}_{len(self.targets) + 1}", f"{where}.name")
            line = line_of(name)
        if name.lower() in self.reserved and name.lower() not in self.targets:
            raise InputError("clashes with a module or procedure name", field=where, value=name)
        self.targets[name.lower()] = (line, wobj)
        return name

    def robtarget(self, st: RapidStation, q_end: FloatArray, where: str) -> tuple[str, str]:
        """The robtarget (name, wobj) of a station reached in configuration ``q_end`` (6,)
        rad (as the file writes it: rounded to its decimals)."""
        assert self.tcp_pose is not None  # checked by the caller
        wname, frame = self.wobj(st, where)
        q_file = np.radians(np.round(np.degrees(q_end), _DEG_DECIMALS))
        T = np.asarray(self.tcp_pose(q_file[None]), dtype=np.float64).reshape(4, 4)
        pose = np.linalg.inv(frame) @ self.base @ T
        pname = _ident(("p" + st.name)[:RAPID_MAX_IDENT], f"{where}.name")
        pname = self.declare(pname, lambda n: robtarget(n, pose, st.conf), wname, where)
        return pname, wname

    def jointtarget(self, st: RapidStation, q_end: FloatArray, where: str) -> str:
        """The jointtarget name of a station taught as joints, reached in ``q_end`` (6,) rad."""
        row = np.round(np.degrees(q_end), _DEG_DECIMALS)
        extax = ",".join([_EXTAX_UNUSED] * 6)
        # "j" + a name that starts with a digit would read as a leg's target (j1_002)
        jname = _ident(("j" + ("_" if st.name[:1].isdigit() else "") + st.name)[:32], where)

        def line(n: str) -> str:
            return f"CONST jointtarget {n}:=[[{','.join(_deg(v) for v in row)}],[{extax}]];"

        return self.declare(jname, line, "", where)


def _station_move(
    data: _Data,
    st: RapidStation,
    q_end: FloatArray,
    *,
    speed: str,
    tool: str,
    tload: str,
    where: str,
    note: str,
) -> list[str]:
    """The statements that take the robot to station ``st`` in configuration ``q_end``
    (6,) rad: a ``MoveJ`` (joint interpolation, as the plan) to its robtarget in its work
    object, ``fine``. ``speed``: the speeddata (with ``\\T:=`` when timed); ``note``: the
    comment after it. A station taught as joints: ``MoveAbsJ`` to its jointtarget."""
    if st.joints:
        jn = data.jointtarget(st, q_end, where)
        return [f"MoveAbsJ {jn}\\NoEOffs, {speed}, fine, {tool}{tload};  ! {note}, as taught"]
    pn, wn = data.robtarget(st, q_end, where)
    return [f"MoveJ {pn}, {speed}, fine, {tool}\\WObj:={wn}{tload};  ! {note}"]


#: The longest text TPWrite shows (ABB: a string of at most 80 characters).
_TPWRITE_MAX = 80


def _station_block(
    data: _Data,
    step: RapidStep,
    *,
    speed: str,
    tool: str,
    load_after: str | None,
    where: str,
) -> list[str]:
    """The statements of a station's procedure (:class:`RapidStep`), with its ERROR
    handler, indented for the inside of its ``PROC``: ``MoveL`` to the pick point in \\T,
    ``SetDO``, ``WaitDI`` with ``\\MaxTime``, ``GripLoad load_after`` (None: no change of
    the load), the dwell, ``MoveL`` back to the retract's end in \\T.

    The wait for the confirmation is the one place the robot could move on without it:
    ``WaitDI`` without ``\\TimeFlag`` raises ``ERR_WAIT_MAXTIME`` when the time runs out,
    and the handler writes on the FlexPendant, stops the program (``Stop``) and, when the
    operator starts it again, waits again (``RETRY``); any other error (or too many
    retries, the system parameter No Of Retry) goes up (``RAISE``) and stops the program.
    No motion follows the ``WaitDI`` until the input is confirmed."""
    ind = " " * 8
    pn, wn = data.robtarget(step.pick, np.asarray(step.q_pick, dtype=np.float64), where)
    sn, ws = data.robtarget(
        step.retract_end, np.asarray(step.q_end, dtype=np.float64), f"{where}.retract"
    )
    label = comment_text(step.pick.name)
    out = [
        f"{ind}! {label}: straight down to the pick point, the planned line (\\T, s).",
        f"{ind}MoveL {pn}, {speed}\\T:={step.approach_s:.{_TIME_DECIMALS}f}, fine, "
        f"{tool}\\WObj:={wn};",
    ]
    handler: list[str] = []
    if step.action is not None and step.do is not None:
        value = 1 if step.action == "grip" else 0
        out.append(f"{ind}SetDO {step.do}, {value};  ! {step.action}")
        if step.di is not None:
            out.append(
                f"{ind}WaitDI {step.di}, {value}\\MaxTime:={step.timeout_s:g};  "
                "! the gripper's confirmation; none in time: the ERROR handler stops"
            )
            msg = f"{step.pick.name}: no {step.di} = {value} in {step.timeout_s:g} s"
            # a RAPID string holds no '"' or '\\' undoubled: the message keeps plain text
            msg = re.sub(r"[^A-Za-z0-9_ .,;:=()-]", "?", msg)[: _TPWRITE_MAX - 30]
            msg += "; check gripper, restart"
            handler = [
                "    ERROR",
                f"{ind}! no confirmation in time: stop; on restart wait again (never move on)",
                f"{ind}IF ERRNO = ERR_WAIT_MAXTIME THEN",
                f'{ind}    TPWrite "{msg}";',
                f"{ind}    Stop;",
                f"{ind}    RETRY;",
                f"{ind}ENDIF",
                f"{ind}RAISE;",
            ]
        else:
            out.append(f"{ind}! no confirmation input (process.di): the dwell only")
    if load_after is not None:
        what = "the part held" if load_after != "load0" else "the gripper empty"
        out.append(f"{ind}GripLoad {load_after};  ! {what}")
    if step.dwell_s > 0:
        out.append(f"{ind}WaitTime \\InPos, {step.dwell_s:.3f};")
    out.append(
        f"{ind}MoveL {sn}, {speed}\\T:={step.retract_s:.{_TIME_DECIMALS}f}, fine, "
        f"{tool}\\WObj:={ws};  ! back up"
    )
    return out + handler


def to_rapid_cycle(
    path: PathLike,
    legs: Sequence[RapidLeg],
    *,
    options: RapidOptions | None = None,
    tool: ToolLike | None = None,
    tcp_fk: Callable[[FloatArray], FloatArray] | None = None,
    tcp_pose: Callable[[FloatArray], FloatArray] | None = None,
    main: bool = True,
    main_body: Sequence[str] | None = None,
    declarations: Sequence[str] = (),
    join_tol: float = 1e-6,
    base: ArrayLike | None = None,
    world: str = "base",
    write: bool = True,
    simulation_only: Sequence[str] = (),
    steps: Sequence[RapidStep] = (),
    payload: PayloadLike | None = None,
    tool_point_mass: bool = False,
) -> RapidExport:
    """Write a whole cycle as one RAPID module: a procedure per leg and a main procedure.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.mod`` file (written atomically).
    legs : list of RapidLeg
        In cycle order; their names are the procedure names.
    options, tool, tcp_fk, tcp_pose
        As :func:`to_rapid`.
    main : bool
        Write ``PROC options.proc``: the untimed move to the first leg's start, then the
        legs in order (with the dwell); False writes the legs only, each with its move to
        its start (one leg named ``options.proc`` is then the whole program).
    main_body : list of str, optional
        The statements of ``PROC options.proc`` after the move to the start, instead of
        the plain calls (multi-robot programs: synchronisation around the leg calls).
    join_tol : float, rad
        With ``main``, each leg must start where the one before it ends (every joint
        within this); a cycle whose legs do not join is refused.
    declarations : list of str
        Module-level declarations written before the targets (``PERS tasks``, ``VAR
        syncident``).
    base : (4, 4) float, m, optional
        The robot's base frame in the cell frame (default: the identity). The stations'
        frames (:attr:`RapidStation.frame`) are in the cell frame.
    world : {"base", "cell"}
        The program's world frame: ``"base"`` (one robot; its base frame left at the
        world, as delivered): the work objects' user frames are the machines' frames in
        the robot base frame, ``TASK PERS``. ``"cell"`` (a MultiMove task): the cell's
        frame, each robot's base frame calibrated in it (the module states the pose to
        calibrate); the user frames are the machines' frames in the cell, one ``PERS``
        work object per machine that every task declaring it shares. The robtargets are
        the same either way (a TCP pose in its work object).
    write : bool
        False: check and render only (:attr:`RapidExport.text`), nothing written.
    simulation_only : list of str
        Why the motion is not safe to run (a plan that failed its check): given, the
        module opens with these lines in capitals, marked for simulation only, and every
        procedure starts with ``EXIT;``, so that the program ends before its first move
        until someone deletes those lines on purpose.
    steps : list of RapidStep
        A pick-and-place cycle: one per station, ``len(legs) + 1`` of them; the main
        procedure runs ``steps[0], legs[0], steps[1], ..., steps[-1]`` (each leg from the
        end of the step before it to the start of the step after it: refused otherwise)
        after an untimed move to ``steps[0]``'s stand-off. The payload is set by
        ``GripLoad`` (``options.tload`` must be False: the two exclude each other).
    payload : PayloadLike, optional
        The part a ``grip`` step holds: its ``loaddata`` (mass, and its centre of gravity
        and axes in the tool frame) is declared and set by ``GripLoad`` after each grip,
        ``load0`` after each release. Needed when a step grips.
    tool_point_mass : bool
        The tool's inertia was stated ``point_mass`` (the module says so).

    Returns
    -------
    RapidExport

    Raises
    ------
    InputError
        Bad arrays, options, leg names (duplicate, not identifiers, reserved), tool data,
        legs that do not join, steps that do not fit the legs, a signal name that is
        another name of the module or both an output and an input.
    """
    from cloudtraj import __version__

    opts = options or RapidOptions()
    if not isinstance(opts, RapidOptions):
        raise InputError("options must be a RapidOptions", value=type(opts).__name__)
    opts.check()
    if world not in WORLDS:
        raise InputError("must be 'base' or 'cell'", field="world", value=world)
    base_T = np.eye(4) if base is None else np.asarray(base, dtype=np.float64).reshape(4, 4)
    if not np.all(np.isfinite(base_T)):
        raise InputError("contains NaN or inf", field="base")
    if isinstance(legs, (str, bytes)) or not isinstance(legs, Sequence) or not legs:
        raise InputError("legs must be a non-empty list of RapidLeg")
    if opts.zone == "auto" and tcp_fk is None:
        raise InputError(
            "zone 'auto' needs tcp_fk (the TCP position of a configuration); "
            "give a cell, or a zone name such as 'fine' or 'z1'",
            field="zone",
        )
    names = [opts.module.lower()] + ([opts.proc.lower()] if main else [])
    checked: list[tuple[str, FloatArray, FloatArray]] = []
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
        if main and checked and not steps:
            gap = float(np.abs(qq[0] - checked[-1][2][-1]).max())
            if gap > join_tol:
                raise InputError(
                    f"leg {i + 1} ({name}) does not start where leg {i} ({checked[-1][0]}) "
                    f"ends: a joint differs by {math.degrees(gap):.3f} deg; the legs of a "
                    "cycle must join (plan the missing leg between them)",
                    field=f"legs[{i}]",
                )
        if (leg.start is not None or leg.goal is not None) and tcp_pose is None:
            raise InputError(
                "stations (robtargets) need tcp_pose (the TCP pose of a configuration)",
                field=f"legs[{i}]",
            )
        checked.append((name, tt, qq))
    step_names = _check_steps(steps, checked, names, main, opts, payload, join_tol)
    tool_name = "tool0"
    load_name = None
    part_load = None
    head: list[str] = []
    if tool is not None:
        tname = "".join(c for c in str(tool.name) if c.isalnum()) or "Tool"
        default = ("t" + tname[:1].upper() + tname[1:])[:RAPID_MAX_IDENT]
        tool_name = _ident(opts.tool or default, "tool")
        load_name = _ident((tool_name[: RAPID_MAX_IDENT - 5] + "_load"), "loaddata name")
        for nm in (tool_name, load_name):
            if nm.lower() in names:
                raise InputError("clashes with a module or procedure name", field="tool", value=nm)
        head += [
            "    ! The cell's tool: TCP in mm and quaternion [q1..q4] in the flange frame;",
            "    ! load: mass kg, centre of mass mm, principal axes (quaternion), moments kg m2.",
            f"    {tooldata(tool, tool_name)}",
        ]
        if tool_point_mass:
            head.append(
                "    ! The tool's inertia is 'point_mass' in the cell file: zero moments of "
                "inertia (its mass at its centre of gravity)."
            )
        if steps:  # the tool's load is in its tooldata; the part's is set by GripLoad
            load_name = None
        else:
            head.append(f"    {loaddata(tool, load_name)}")
    elif opts.tool is not None:
        tool_name = opts.tool
    if steps and payload is not None and any(st.action == "grip" for st in steps):
        if tool is None:
            raise InputError("a grip needs the tool (its TCP frames the part's load)",
                             field="tool")  # fmt: skip
        pname = "".join(c for c in str(payload.name) if c.isalnum()) or "Part"
        part_load = _ident(("load" + pname[:1].upper() + pname[1:])[:RAPID_MAX_IDENT], "part")
        if part_load.lower() in names or part_load.lower() in (tool_name.lower(), "load0"):
            part_load = _ident(f"load{len(names)}_part", "part")
        names.append(part_load.lower())
        head += [
            "    ! The part, set by GripLoad after each grip (load0 after each release): mass "
            "kg, centre of",
            "    ! gravity mm and principal axes (quaternion) in the TOOL frame, moments kg m2 "
            "(ABB: a payload's cog",
            "    ! and aom are in the tool coordinate system, a tool's load in the wrist's).",
            f"    {payload_loaddata(payload, tool.tcp, part_load)}",
        ]
        if payload.point_mass:
            head.append(
                f"    ! {comment_text(payload.name)}: its inertia is 'point_mass' in the cell "
                "file: zero moments of inertia (its mass at its centre of gravity)."
            )
    tol = math.radians(opts.tol_deg)
    auto = opts.zone == "auto"
    # half to the targets, half to the zones' corners (all to the targets at fine points)
    tol_red = tol if opts.zone == "fine" else tol / 2
    tload = f"\\TLoad:={load_name}" if (load_name is not None and opts.tload) else ""
    if tload:
        head.append(
            "    ! The moves carry \\TLoad (the tool's load): the controller needs the system "
            "parameter ModalPayLoadMode = 0 (the default, 1, is GripLoad's)."
        )
    elif steps:
        head.append(
            "    ! No \\TLoad: the payload is set by GripLoad, which needs the system parameter "
            "ModalPayLoadMode = 1 (the default; with 0, GripLoad is not allowed)."
        )

    decl: list[str] = []
    procs: list[str] = []
    # a plan that failed its check: every procedure ends the program before it moves
    stop = (
        ["        EXIT;  ! SIMULATION ONLY: THE PLAN FAILED ITS CHECK"] if simulation_only else []
    )
    kept, zones_out, devs, corners = [], [], [], []
    extax = ",".join([_EXTAX_UNUSED] * 6)
    world_T = base_T if world == "base" else np.eye(4)
    data = _Data(world_T, base_T, tcp_pose, set(names))

    def to_start(li: int) -> list[str]:
        """The untimed move to leg li's start (its station, or its first jointtarget); of
        a pick-and-place cycle, to the first station's stand-off."""
        if steps:
            st0 = steps[0]
            return _station_move(
                data, st0.standoff, np.asarray(st0.q_standoff, dtype=np.float64),
                speed=opts.approach_speed, tool=tool_name, tload=tload, where="steps[0]",
                note=f"to {comment_text(st0.standoff.name)}, untimed",
            )  # fmt: skip
        name, tt, qq = checked[li]
        leg = legs[li]
        if leg.start is not None:
            note = f"to {comment_text(leg.start.name)}, untimed"
            return _station_move(
                data, leg.start, qq[0], speed=opts.approach_speed, tool=tool_name,
                tload=tload, where=f"legs[{li}].start", note=note,
            )  # fmt: skip
        return [
            f"MoveAbsJ j{li + 1}_{0:0{widths[li]}d}\\NoEOffs, {opts.approach_speed}, fine, "
            f"{tool_name}{tload};  ! to the start, untimed"
        ]

    widths = []
    for li, (name, tt, qq) in enumerate(checked):
        idx = reduce_targets(tt, qq, tol_red, spacing=opts.spacing_s)
        tk, qk = tt[idx], qq[idx]
        qdeg = np.round(np.degrees(qk), _DEG_DECIMALS)
        if auto and tcp_fk is not None:
            # each side of a corner within half the zones' share: the corner's box within it
            zones = choose_zones(np.radians(qdeg), tcp_fk, (tol - tol_red) / 2)
            # no stop inside timed motion: the smallest zone where none fits, unless the
            # plan itself is at rest there
            for k, z in enumerate(zones):
                if z == "fine" and not _at_rest(tt, qq, int(idx[k + 1])):
                    zones[k] = min(SMALL_ZONES, key=lambda n: SMALL_ZONES[n])
        else:
            zones = [opts.zone] * (len(idx) - 2)
        corner = corner_deviation(np.radians(qdeg), zones, tcp_fk)
        zones = zones + ["fine"]
        # Times rounded cumulatively, so the move times add up to the planned duration.
        tr = np.round(tk - tk[0], _TIME_DECIMALS)
        qfile = np.radians(qdeg)
        lin = np.stack([np.interp(tt, tk, qfile[:, j]) for j in range(6)], axis=1)
        dev_lin = float(np.degrees(np.abs(lin - qq).max()))
        c_deg = float(np.degrees(corner.max())) if corner.size else 0.0
        dev = dev_lin + c_deg
        kept.append(idx)
        zones_out.append(zones)
        devs.append(dev)
        corners.append(c_deg)
        width = max(3, len(str(len(idx))))
        widths.append(width)
        tnames = [f"j{li + 1}_{i:0{width}d}" for i in range(len(idx))]
        decl.append(
            f"    ! {comment_text(name)}: {len(idx)} targets from {tt.shape[0]} samples, "
            f"{float(tt[-1] - tt[0]):.4f} s; joint deviation at most {dev:.4f} deg "
            f"(joint-linear {dev_lin:.4f}, corner paths {c_deg:.4f})."
        )
        goal = legs[li].goal
        for k, (tn, row) in enumerate(zip(tnames, qdeg, strict=True)):
            if k == len(tnames) - 1 and goal is not None:
                continue  # the goal is the station's target
            if k == 0 and (legs[li].start is not None or (main and li > 0)):
                continue  # the start: its station's target, or where the leg before ended
            decl.append(
                f"    CONST jointtarget {tn}:=[[{','.join(_deg(v) for v in row)}],[{extax}]];"
            )
        procs += ["", f"    PROC {name}()", *stop]
        if not main:
            procs += [f"        {ln}" for ln in to_start(li)]
        procs.append("        ! The planned trajectory: timed joint motion (\\T, s).")
        for i in range(1, len(idx)):
            dt = float(tr[i] - tr[i - 1])
            timed = f"{opts.speed}\\T:={dt:.{_TIME_DECIMALS}f}"
            if i == len(idx) - 1 and goal is not None:
                moves = _station_move(
                    data, goal, qq[-1], speed=timed, tool=tool_name, tload=tload,
                    where=f"legs[{li}].goal", note=f"at {comment_text(goal.name)}",
                )  # fmt: skip
                procs += [f"        {ln}" for ln in moves]
                continue
            procs.append(
                f"        MoveAbsJ {tnames[i]}\\NoEOffs, {timed}, {zones[i - 1]}, "
                f"{tool_name}{tload};"
            )
        procs.append("    ENDPROC")
    held = False
    for k, st in enumerate(steps):
        after = held if st.action is None else st.action == "grip"
        change = None if after == held else (part_load if after else "load0")
        held = after
        dur = st.approach_s + st.retract_s
        decl.append(
            f"    ! {comment_text(step_names[k])}: {comment_text(st.pick.name)}, "
            f"{st.action or 'no gripper action'}; lines {dur:.4f} s, "
            f"dwell {st.dwell_s:.3f} s" + (f", wait for {st.di} <= {st.timeout_s:g} s."
                                           if st.di and st.action else ".")
        )  # fmt: skip
        procs += ["", f"    PROC {step_names[k]}()", *stop]
        procs += _station_block(
            data, st, speed=opts.speed, tool=tool_name, load_after=change,
            where=f"steps[{k}]",
        )  # fmt: skip
        procs.append("    ENDPROC")
    if main:
        procs += ["", f"    PROC {opts.proc}()", *stop, *(f"        {ln}" for ln in to_start(0))]
        if steps and main_body is None:
            procs.append("        GripLoad load0;  ! the cycle starts with the gripper empty")
            for k, sname in enumerate(step_names):
                procs.append(f"        {sname};")
                if k < len(checked):
                    procs.append(f"        {checked[k][0]};")
        elif main_body is not None:
            procs += [f"        {ln}" for ln in main_body]
        else:
            for name, _, _ in checked:
                procs.append(f"        {name};")
                if opts.dwell_s > 0:
                    procs.append(f"        WaitTime \\InPos, {opts.dwell_s:.3f};")
        procs.append("    ENDPROC")
    worst = int(np.argmax(devs))
    if devs[worst] > opts.tol_deg + _DEV_SLACK_DEG:
        what = (
            f"zone {opts.zone} gives a joint deviation of {devs[worst]:.4f} deg (leg "
            f"{checked[worst][0]}: joint-linear {devs[worst] - corners[worst]:.4f}, corner "
            f"paths {corners[worst]:.4f}), above the tolerance tol_deg {opts.tol_deg:g} deg"
        )
        if not opts.allow_deviation:
            raise DeviationError(
                f"{what}; use zone 'auto' or a smaller zone, a larger tol_deg, or "
                "allow_deviation to write it anyway",
                zone=opts.zone,
                deviation_deg=devs[worst],
                tol_deg=opts.tol_deg,
                leg=checked[worst][0],
            )
        warnings.warn(f"{os.fspath(path)}: {what}; written (allow_deviation)", stacklevel=2)
        head += [f"    ! WARNING: {what}; written as asked (allow_deviation)."]
    if world == "base":
        head += [
            "    ! World frame: this robot's base frame (its base frame left at the world, as "
            "delivered); the work objects' user frames are in it."
        ]
    else:
        head += [
            "    ! World frame: the cell's, shared by every task (MultiMove). Calibrate this "
            "task's robot base frame in the world to",
            f"    !   {_pose_fields(base_T)}  (mm, quaternion [q1..q4]);",
            "    ! the work objects' user frames are in the world, one per machine, shared "
            "(PERS) by every task that declares it.",
        ]
    if data.wobjs:
        head += [
            "    ! Work objects, one per machine (user frame in the world, mm): redefine one "
            "on the robot and its stations move with it."
        ]
        shared = world == "cell"
        head += [f"    {wobjdata(n, f, shared=shared)}" for n, f in data.wobjs.values()]
    if data.targets:
        head += [
            "    ! Stations: TCP in their machine's work object (mm, quaternion) and the arm's "
            "configuration [cf1,cf4,cf6,cfx] of the plan; those taught as joints: jointtargets."
        ]
        head += [f"    {line}" for line, _ in data.targets.values()]
    outs = sorted({st.do for st in steps if st.do and st.action}, key=str.lower)
    ins = sorted({st.di for st in steps if st.di and st.action}, key=str.lower)
    if outs or ins:
        clash = {n.lower() for n in data.targets} | {n.lower() for n in data.wobjs} | {
            n.lower() for n in (*names, tool_name, load_name or "") if n
        }  # fmt: skip
        for k, st in enumerate(steps):
            for role, sig in (("do", st.do), ("di", st.di)):
                if sig and st.action and sig.lower() in clash:
                    raise InputError(
                        "names a signal as another name of the module (a target, work "
                        "object, tool, load or procedure): rename the signal",
                        field=f"steps[{k}].{role}",
                        value=sig,
                    )
        head += [
            "    ! I/O signals (the controller's I/O configuration must define them): "
            + ", ".join([*(f"{n} (digital output: 1 grips, 0 releases)" for n in outs),
                         *(f"{n} (digital input: 1 closed, 0 open)" for n in ins)]) + "."
        ]  # fmt: skip
    used = sorted({z for zs in zones_out for z in zs if z in SMALL_ZONES}, reverse=True)
    if used:
        head += ["    ! Zones smaller than z0 (mm, deg), for tight joint tolerances."]
        head += [_small_zone(z) for z in used]
    total = sum(float(tt[-1] - tt[0]) for _, tt, _ in checked)
    banner = [
        "    ! " + comment_text(ln)
        for ln in (
            "FOR SIMULATION ONLY: NOT SAFE TO RUN ON A ROBOT.",
            *simulation_only,
            "EVERY PROCEDURE STARTS WITH EXIT: THE PROGRAM ENDS BEFORE ITS FIRST MOVE.",
        )
    ]
    lines = [
        f"MODULE {opts.module}",
        *(banner if simulation_only else []),
        f"    ! Generated by cloudtraj {__version__}. Joint values in degrees.",
        f"    ! {len(checked)} leg(s), {total:.4f} s of timed motion; joint tolerance "
        f"{opts.tol_deg:g} deg (targets {math.degrees(tol_red):g}, zones "
        f"{math.degrees(tol - tol_red):g}).",
        "    ! Each timed move takes \\T:= the planned time between its two targets, s.",
        "    ! Check the motion in RobotStudio (reduced speed) before running it on the robot.",
        *head,
        *(f"    {d}" for d in declarations),
        "",
        *decl,
        *procs,
        "ENDMODULE",
        "",
    ]
    text = "\n".join(lines)
    if write:
        atomic_write_text(path, text)
        log.debug("wrote RAPID module %s: %d legs", os.fspath(path), len(checked))
    return RapidExport(
        os.fspath(path),
        kept,
        zones_out,
        devs,
        [tt.shape[0] for _, tt, _ in checked],
        corners,
        text=text,
    )


def _check_steps(
    steps: Sequence[RapidStep],
    checked: Sequence[tuple[str, FloatArray, FloatArray]],
    names: list[str],
    main: bool,
    opts: RapidOptions,
    payload: PayloadLike | None,
    join_tol: float,
) -> list[str]:
    """The procedure names of a pick-and-place cycle's steps (unique, added to
    ``names``), after checking that the steps fit the legs: one more step than legs, in a
    main procedure, without ``\\TLoad``, each leg from the end of its step to the start
    of the next, a payload where a step grips, an output and an input of different names.
    """
    if not steps:
        return []
    if not main:
        raise InputError("a pick-and-place cycle's steps need the main procedure", field="main")
    if opts.tload:
        raise InputError(
            "a pick-and-place cycle sets the payload by GripLoad (ModalPayLoadMode = 1), "
            "which excludes \\TLoad: give tload=False",
            field="tload",
        )
    if len(steps) != len(checked) + 1:
        raise InputError(
            f"expected one step per station, {len(checked) + 1} for {len(checked)} legs",
            field="steps",
            value=len(steps),
        )
    out: list[str] = []
    outputs: set[str] = set()
    inputs: set[str] = set()
    for k, st in enumerate(steps):
        if not isinstance(st, RapidStep):
            raise InputError("must be a RapidStep", field=f"steps[{k}]", value=type(st).__name__)
        name = _ident(st.name, f"steps[{k}].name")
        if name.lower() in names:
            name = _ident(f"{name[:26]}_{k + 1}", f"steps[{k}].name")
        if name.lower() in names:
            raise InputError("names must be unique (RAPID ignores case)", field=f"steps[{k}].name",
                             value=st.name)  # fmt: skip
        names.append(name.lower())
        out.append(name)
        if st.action not in (None, "grip", "release"):
            raise InputError("must be grip, release or None", field=f"steps[{k}].action",
                             value=st.action)  # fmt: skip
        if st.action == "grip" and payload is None:
            raise InputError("a grip needs the payload (the part's load)", field="payload")
        if st.action is not None:
            if st.do is None:
                raise InputError("a grip or release needs its output", field=f"steps[{k}].do")
            outputs.add(_ident(st.do, f"steps[{k}].do").lower())
            if st.di is not None:
                inputs.add(_ident(st.di, f"steps[{k}].di").lower())
        for what, v in (("approach_s", st.approach_s), ("retract_s", st.retract_s)):
            if not _positive(v):
                raise InputError("must be a positive duration, s", field=f"steps[{k}].{what}",
                                 value=v)  # fmt: skip
        if not (_positive(st.dwell_s) or st.dwell_s == 0) or not _positive(st.timeout_s):
            raise InputError("dwell must be >= 0 s, timeout > 0 s", field=f"steps[{k}]")
        qs = [np.asarray(v, dtype=np.float64).reshape(-1) for v in
              (st.q_standoff, st.q_pick, st.q_end)]  # fmt: skip
        if any(v.shape != (6,) or not np.all(np.isfinite(v)) for v in qs):
            raise InputError("joints must be 6 finite angles (rad)", field=f"steps[{k}]")
    both = sorted(outputs & inputs)
    if both:
        raise InputError("is both an output (do) and an input (di)", field="steps",
                         value=both[0])  # fmt: skip
    for i, (name, _, qq) in enumerate(checked):
        for end, q_leg, q_step, other in (
            ("start", qq[0], steps[i].q_end, f"the end of step {i} ({out[i]})"),
            ("end", qq[-1], steps[i + 1].q_standoff, f"the start of step {i + 1} ({out[i + 1]})"),
        ):
            gap = float(np.abs(q_leg - np.asarray(q_step, dtype=np.float64)).max())
            if gap > join_tol:
                raise InputError(
                    f"leg {i} ({name}) does not {end} at {other}: a joint differs by "
                    f"{math.degrees(gap):.3f} deg",
                    field=f"legs[{i}]",
                )
    return out


def _at_rest(t: FloatArray, q: FloatArray, k: int, eps: float = 1e-4) -> bool:
    """The planned joints at rest at sample k (every joint slower than ``eps`` rad/s)."""
    lo, hi = max(k - 1, 0), min(k + 1, t.shape[0] - 1)
    v = np.abs(q[hi] - q[lo]) / max(float(t[hi] - t[lo]), 1e-12)
    return bool(v.max() < eps)
