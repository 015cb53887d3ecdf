"""The workcell: robot with its base pose, tool, machines, stations and collision settings.

Examples
--------
>>> from cloudtraj import Workcell
>>> cell = Workcell.demo()
>>> q = cell.station_q("M1")            # IK of the M1 station, elbow up, tool down
>>> rep = cell.check(q[None])           # collision and clearance of that configuration
"""

from __future__ import annotations

import contextlib
import logging
import os
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from numpy.typing import NDArray

from cloudtraj._fields import MAX_COORD_M, MAX_INERTIA, MAX_MASS_KG
from cloudtraj._io import field_path, packaged_file, read_yaml, validate_model
from cloudtraj._names import did_you_mean
from cloudtraj.errors import InputError, UnitsWarning
from cloudtraj.geometry.pointcloud.cloud import MM_EXTENT_WARN_M
from cloudtraj.robot.model import Robot

if TYPE_CHECKING:
    from cloudtraj.workcell.multi import MultiCell
    from cloudtraj.workcell.process import Part, StationProcess

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

#: The finest ``collision.spacing`` a cell file may ask for, m. Finer sampling multiplies
#: the points of every body and machine (1e-4 m would give 10^5 times the points of the
#: default 0.03 m and never finish); the loader refuses it (the schema keeps its own bound).
MIN_SPACING_M = 0.002
# MAX_COORD_M (every geometry point and station lies within it of the cell origin along
# each axis, m), MAX_MASS_KG and MAX_INERTIA (the tool's mass, kg, and inertia entries,
# kg m^2) are the schema's bounds, from cloudtraj._fields.
#: Bound of the angles of a pose, degrees (any angle is expressible within +-360).
MAX_ANGLE_DEG = 3600.0
#: A cloud or mesh file whose largest bounding-box side (after ``scale``) exceeds this, m,
#: is refused as being in millimetres (the error suggests ``scale: 0.001``); the same bound
#: as PointCloud's millimetre warning.
MM_EXTENT_M = MM_EXTENT_WARN_M


def pose_matrix(xyz: Any, rpy_deg: Any = (0.0, 0.0, 0.0)) -> Array:
    """A (4, 4) pose from a translation (m) and fixed-axis roll, pitch, yaw (degrees)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def robot_clouds(robot: Robot, spacing: float) -> list[Any]:
    """Point clouds (n + 1) of the shapes of a robot's base and links sampled at ``spacing``
    m, each in its own link frame (None for a link without shapes)."""
    from cloudtraj.geometry.pointcloud import PointCloud

    out = []
    for shapes in robot.shapes:
        parts = []
        for sh in shapes:
            if sh.kind == "box":
                parts.append(PointCloud.box(sh.size, spacing, sh.pose))
            elif sh.kind == "cylinder":
                parts.append(
                    PointCloud.cylinder(sh.size[0], sh.size[1], spacing, sh.pose, axis="z")
                )
            else:
                import trimesh

                mesh = trimesh.load(sh.path, force="mesh")
                mesh.apply_scale(sh.scale)
                parts.append(PointCloud.from_mesh(mesh, spacing).transform(sh.pose))
        out.append(PointCloud.concatenate(parts) if parts else None)
    return out


def station_list(names: Any) -> str:
    """The station names for a message, or a word that there are none yet."""
    names = list(names)
    return ", ".join(names) if names else "no stations yet (add them under 'stations:')"


@dataclass(frozen=True)
class Tool:
    """The end-of-arm tool. ``tcp`` (4, 4) is the TCP in the flange frame; ``cloud`` is in
    the flange frame; ``mass`` kg, ``com`` (3,) m and ``inertia`` (3, 3) kg m^2 about the
    com, in the flange frame (gripper plus payload)."""

    name: str
    tcp: Array
    mass: float
    com: Array
    inertia: Array
    cloud: Any  # PointCloud
    #: how far the true surface may lie from ``cloud``: (linear, planar), m (see
    #: :class:`~cloudtraj.geometry.collision.CollisionModel`)
    covering: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class Machine:
    """A static machine of the cell; ``cloud`` is in the cell frame."""

    name: str
    cloud: Any  # PointCloud
    covering: tuple[float, float] = (0.0, 0.0)  # as Tool.covering
    #: robots that may work at its stations at a time (multi-robot cycles wait for it)
    capacity: int = 1
    #: its box and cylinder parts as triangle meshes in the cell frame, for drawing:
    #: (vertices (V, 3) m, triangles (T, 3) int) each; mesh files and scans are not here
    solids: tuple[tuple[Array, NDArray[np.intp]], ...] = field(
        default=(), compare=False, repr=False
    )
    #: whether every part is a box or a cylinder (then ``solids`` show all of it)
    primitive: bool = False
    #: (4, 4) the machine's frame in the cell frame (its ``pose``; the RAPID work object)
    pose: Array | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Station:
    """A pick or place pose, taught as a TCP pose (with or without an arm configuration) or
    as joint angles.

    Attributes
    ----------
    name : str
    machine : str or None
    tcp : (4, 4) float — where the robot plans to: the TCP pose in the cell frame, approach
        offset included.
    pick : (4, 4) float or None — the taught TCP pose (without the approach offset); None
        until the cell settles the station.
    q_taught : (n,) float, rad, or None — the configuration at ``pick``: the file's
        ``q_deg``, or the IK solution in the file's ``conf`` / ``branch``; None when only a
        TCP pose was given (the configuration is then the default one, see
        :meth:`Workcell.station_q`).
    conf : (4,) int or None — the flags the file gave (``cf1, cf4, cf6, cfx``, None where
        free); a settled station with ``q_taught`` holds its full confdata.
    approach : (3,) float, m — the approach offset (cell frame).
    """

    name: str
    machine: str | None
    tcp: Array
    pick: Array | None = None
    q_taught: Array | None = None
    conf: tuple[int | None, ...] | None = None
    approach: Array | None = None
    #: the file's q_deg (degrees) until the cell settles the station
    q_deg: tuple[float, ...] | None = None
    #: how the station was taught: ``tcp``, ``tcp + conf``, ``tcp + branch``, ``q_deg`` or
    #: ``q_deg + tcp``
    taught: str = "tcp"

    def __repr__(self) -> str:
        from scipy.spatial.transform import Rotation

        T = np.asarray(self.tcp)
        xyz = ", ".join(f"{v * 1000:.1f}" for v in T[:3, 3])
        rpy = ", ".join(f"{v:.1f}" for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz", True))
        out = f"Station({self.name!r}, machine {self.machine}, TCP ({xyz}) mm, rpy ({rpy}) deg"
        if self.q_taught is not None:
            q = ", ".join(f"{v:.2f}" for v in np.degrees(self.q_taught))
            out += f", taught q ({q}) deg"
        if self.conf is not None:
            out += ", conf [" + ",".join("*" if v is None else str(v) for v in self.conf) + "]"
        return out + f", taught as {self.taught})"


@dataclass(frozen=True)
class CellCheck:
    """Collision of a batch of configurations.

    collision : (N,) bool
    clearance_m : (N,) float, m — minimum distance over every checked pair (robot and tool
        vs machines and base, and the robot's own bodies against each other, see
        :attr:`Workcell.contacts`), to the true surfaces of sampled shapes (a lower bound of
        it where exact, see :attr:`Workcell.collision_model`).
    aabb_collision : (N,) bool — eq. 6.6 alone on the margin-grown boxes.
    pairs : list of N entries, each ``None`` or the names of the closest colliding pair.
    machine_clearance_m : (N,) float, m — the least over the robot's and tool's pairs with
        the machines alone (``inf`` without machines); ``machine_pairs`` its pair.
    self_clearance_m : (N,) float, m — the least over the robot's own pairs (its bodies,
        the tool, the base) alone; ``self_pairs`` its pair.
    machine_pairs, self_pairs : list of N (str, str), the pair of each (``("", "")``: none).
    (The four are None from ``check(..., by_kind=False)``.)
    """

    collision: Array
    clearance_m: Array
    aabb_collision: Array
    pairs: list[tuple[str, str] | None]
    machine_clearance_m: Array | None = None
    self_clearance_m: Array | None = None
    machine_pairs: list[tuple[str, str]] | None = None
    self_pairs: list[tuple[str, str]] | None = None


class Workcell:
    """A robot cell. Build with :meth:`from_yaml` or :meth:`demo`.

    Attributes
    ----------
    name : str
    robot : Robot — carries the tool's mass as its payload, and gravity turned into its
        base frame (wall and ceiling mounts).
    base : (4, 4) float — the robot base in the cell frame.
    tool : Tool
    machines : list of Machine
    stations : dict of Station by name
    spacing : float, m — cloud spacing of every sampled geometry.
    margin : float, m — clearance margin; closer than this is a collision.
    """

    def __init__(
        self,
        *,
        name: str,
        robot: Robot,
        base: Array,
        tool: Tool,
        machines: list[Machine],
        stations: dict[str, Station],
        spacing: float,
        margin: float,
        source: str = "",
        resolution: float | None = None,
        allowed_contacts: Any = (),
        check_contacts: Any = (),
        model_allowed_contacts: Any = None,
        part: Part | None = None,
        processes: dict[str, StationProcess] | None = None,
        tool_split: tuple[Any, Any, str] | None = None,
        tool_point_mass: bool = False,
    ) -> None:
        from cloudtraj.robot.dynamics import gravity_in_base

        self.name = name
        self.base = np.asarray(base, dtype=np.float64)
        # gravity points down the cell's z; the robot's dynamics take it in its base frame
        self.robot = robot.with_payload(tool.mass, tool.com, tool.inertia).with_gravity(
            gravity_in_base(self.base)
        )
        self.tool = tool
        self.machines = machines
        self.source = source
        self.stations = {k: self._settle(i, st) for i, (k, st) in enumerate(stations.items())}
        #: the part the gripper carries (None: no pick and place)
        self.part = part
        #: the stations' processes by station name, their directions resolved
        self.processes: dict[str, StationProcess] = {}
        for name, pr in (processes or {}).items():
            self._set_process(name, pr)
        #: the tool's clouds apart (flange frame): its other parts, its fingers with the
        #: part, and that body's name (None: not split, no contact allowance)
        self.tool_split = tool_split
        #: the cell file said the tool's ``inertia: point_mass`` (zero moments, stated)
        self.tool_point_mass = bool(tool_point_mass)
        self.spacing = float(spacing)
        self.margin = float(margin)
        self.resolution = float(resolution) if resolution else self.spacing
        #: the cell file's overrides of the allowed-contact matrix (see :attr:`contacts`)
        self.allowed_override = self._contact_names(allowed_contacts, "allowed_contacts")
        self.check_override = self._contact_names(check_contacts, "check_contacts")
        #: pairs the robot model allows (default: the robot's data, ``Robot.allowed_contacts``:
        #: its robot file's ``allowed_contacts`` or its SRDF's ``disable_collisions``)
        if model_allowed_contacts is None:
            model_allowed_contacts = [(a, b) for a, b, *_ in robot.allowed_contacts]
        self.model_allowed = tuple((str(a), str(b)) for a, b in model_allowed_contacts)
        both = {tuple(sorted(p)) for p in self.allowed_override} & {
            tuple(sorted(p)) for p in self.check_override
        }
        if both:
            a, b = sorted(both)[0]
            raise InputError(
                f"the pair [{a}, {b}] is both allowed and checked",
                file=source or None,
                field="collision.check_contacts",
            )

    # ------------------------------------------------------------------ loading
    @overload
    @classmethod
    def demo(cls) -> Workcell: ...
    @overload
    @classmethod
    def demo(cls, name: Literal["default"]) -> Workcell: ...
    @overload
    @classmethod
    def demo(cls, name: Literal["twin"]) -> MultiCell: ...
    @classmethod
    def demo(cls, name: str = "default") -> Workcell | MultiCell:
        """A built-in cell: ``"default"``, the reconstruction of the chapter's four-machine
        cell; ``"twin"``, that cell with a second IRB 6640 sharing machine M2 (a
        :class:`~cloudtraj.workcell.multi.MultiCell`)."""
        if name == "twin":
            from cloudtraj.workcell.multi import MultiCell

            return MultiCell.demo("twin")
        if name != "default":
            raise InputError(
                "unknown built-in cell; expected 'default' or 'twin'", field="name", value=name
            )
        with packaged_file("workcell", "demo_cell.yaml") as path:
            return cls.from_yaml(path)

    @classmethod
    def from_yaml(
        cls,
        path: str | os.PathLike[str],
        *,
        validate: bool = True,
        allow_outside: bool = False,
    ) -> Workcell:
        """Load and check a cell file.

        Parameters
        ----------
        path : str or os.PathLike
            The cell YAML file.
        validate : bool
            Check that every station is reachable and collision-free.
        allow_outside : bool
            Accept file paths (robot model, meshes, clouds) outside the cell file's folder,
            absolute or ``../``. By default they are refused: relative paths are taken from
            the cell file's folder and must stay in it.

        Raises
        ------
        InputError
            A wrong field (named with its path), an unreadable geometry file, a file outside
            the cell's folder, too fine a spacing or too many points, a station the robot
            cannot reach, or a station where the robot is already in collision.
        """

        spec, file, folder = _read_spec(path)
        sp = spec.collision.spacing
        if spec.robots is not None:
            raise InputError(
                "this file describes a cell of several robots ('robots'); load it with "
                "cloudtraj.load_cell or MultiCell.from_yaml",
                file=file,
                field="robots",
            )
        if spec.tool is None:
            raise InputError("required field is missing", file=file, field="tool")
        # the cheap checks first: poses and the tool's numbers, then files and sampling
        base = _base_pose(spec.robot.base, file, "robot.base")
        _check_tool(spec.tool, file, "tool")
        from cloudtraj.workcell.process import load_part, load_processes

        part = None if spec.part is None else load_part(spec.part, file)
        processes = load_processes(spec, file, spec.tool)
        robot = _load_robot(spec.robot, folder, file, "robot", allow_outside)
        tool = _load_tool(spec.tool, sp, folder, file, "tool", allow_outside, spec.part)
        split = None
        if processes:
            split = _tool_split(spec.tool, spec.part, sp, folder, file, allow_outside)
        machines = _load_machines(spec, sp, folder, file, allow_outside)
        for i, st in enumerate(spec.stations):
            if st.robot is not None:
                raise InputError(
                    "names a robot, but the cell has one robot ('robot'); remove 'robot' "
                    "or describe the robots under 'robots'",
                    file=file,
                    field=f"stations[{i}].robot",
                )
        stations = _load_stations(spec, range(len(spec.stations)), file)
        cell = cls(
            name=spec.name,
            robot=robot,
            base=base,
            tool=tool,
            machines=machines,
            stations=stations,
            spacing=sp,
            margin=spec.collision.margin,
            source=file,
            resolution=spec.collision.resolution,
            allowed_contacts=spec.collision.allowed_contacts,
            check_contacts=spec.collision.check_contacts,
            part=part,
            processes=processes,
            tool_split=split,
            tool_point_mass=bool(spec.tool.point_mass),
        )
        if validate:
            with _at(file, "stations"):
                cell.validate(file)
        return cell

    def validate(self, file: str | None = None) -> None:
        """Every station is reachable and collision-free; raise InputError naming it if not."""
        names = list(self.stations)
        for i, name in enumerate(names):
            ok = self.station_reachable(name)
            if not ok:
                p = self.stations[name].tcp[:3, 3]
                raise InputError(
                    f"station '{name}' at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach "
                    f"of {self.robot.name} within its joint bounds",
                    file=file,
                    field=f"stations[{i}].tcp",
                )
        if not names:
            return  # a cell without stations yet (just scanned) has nothing to check
        qs = np.stack([self.station_q(n) for n in names])
        rep = self.check(qs)
        for i, name in enumerate(names):
            if rep.collision[i]:
                a, b = rep.pairs[i] or ("?", "?")
                raise InputError(
                    f"at station '{name}' the robot is already in collision: {a} vs {b}, "
                    f"clearance {rep.clearance_m[i]:.3f} m < margin {self.margin:.3f} m",
                    file=file,
                    field=f"stations[{i}]",
                )

    # ------------------------------------------------------------------ frames
    @cached_property
    def wrist_offset(self) -> Array:
        """The wrist centre (joint 5's origin) in the flange frame, (3,) m.

        Constant for a spherical wrist; the chapter's "lead point" is the wrist centre.
        """
        F = self.robot.link_frames(np.zeros(self.robot.n_joints))
        return (np.linalg.inv(F[-1]) @ np.append(F[5, :3, 3], 1.0))[:3]

    def flange_from_tcp(self, T_tcp: Any) -> Array:
        """Flange poses in the robot base frame for TCP poses in the cell frame: (..., 4, 4)."""
        T = np.asarray(T_tcp, dtype=np.float64)
        return np.linalg.inv(self.base) @ T @ np.linalg.inv(self.tool.tcp)

    def flange_from_lead(self, lead_xyz: Any, R_flange: Any, lead: str = "wrist") -> Array:
        """Flange poses (..., 4, 4), base frame, that put the lead point at ``lead_xyz``.

        Parameters
        ----------
        lead_xyz : (..., 3) float, m, robot base frame
        R_flange : (..., 3, 3) float, flange orientation in the base frame
        lead : ``"wrist"`` (wrist centre, the chapter's reading), ``"flange"`` or ``"tcp"``.
        """
        p = np.asarray(lead_xyz, dtype=np.float64)
        R = np.broadcast_to(np.asarray(R_flange, dtype=np.float64), p.shape[:-1] + (3, 3))
        off = {"wrist": self.wrist_offset, "flange": np.zeros(3), "tcp": self.tool.tcp[:3, 3]}
        if lead not in off:
            raise InputError("lead must be 'wrist', 'flange' or 'tcp'", field="lead", value=lead)
        T = np.zeros(p.shape[:-1] + (4, 4))
        T[..., :3, :3] = R
        T[..., :3, 3] = p - np.einsum("...ij,j->...i", R, off[lead])
        T[..., 3, 3] = 1.0
        return T

    def lead_point(self, q: Any, lead: str = "wrist") -> Array:
        """Lead point positions (..., 3), m, in the robot base frame, for q (..., n)."""
        F = self.robot.link_frames(q)
        if lead == "wrist":
            return F[..., 5, :3, 3]
        if lead == "flange":
            return F[..., -1, :3, 3]
        return (F[..., -1, :, :] @ self.tool.tcp)[..., :3, 3]

    def tcp_positions(self, q: Any) -> Array:
        """TCP positions (..., 3), m, in the cell frame."""
        F = self.robot.link_frames(q, self.base)
        return (F[..., -1, :, :] @ self.tool.tcp)[..., :3, 3]

    def home(self, azimuth: float = 0.0) -> Array:
        """A reference configuration: elbow up, wrist not flipped, tool pointing down."""
        q = np.zeros(self.robot.n_joints)
        q[0] = np.clip(azimuth, self.robot.limits.lower[0], self.robot.limits.upper[0])
        q[4] = np.pi / 2
        return q

    def _station_ref(self, name: str) -> Array:
        return self._ref_for(self.station(name).tcp)

    def _ref_for(self, T_tcp: Array) -> Array:
        T = self.flange_from_tcp(T_tcp)
        return self.home(float(np.arctan2(T[1, 3], T[0, 3])))

    def _settle(self, i: int, st: Station) -> Station:
        """A station as loaded (``stations[i]`` of the cell) with its taught configuration
        resolved and checked: ``q_deg`` within the joint limits and agreeing with ``tcp``
        (1 mm, 0.1 degree) when both are given; ``conf`` reachable at the pose."""
        from dataclasses import replace

        from cloudtraj.robot.confdata import (
            EDGE_TOL_DEG,
            conf_matches,
            conf_text,
            confdata,
            edge_confs,
        )

        file = self.source or None
        field = f"stations[{i}]"
        approach = np.zeros(3) if st.approach is None else np.asarray(st.approach, float)
        robot = self.robot
        n = robot.n_joints
        lo, hi = np.degrees(robot.limits.lower), np.degrees(robot.limits.upper)
        pick = None if st.pick is None else np.asarray(st.pick, dtype=np.float64)
        if pick is None and st.q_deg is None:  # a Station built in code: tcp, approach included
            pick = np.asarray(st.tcp, dtype=np.float64).copy()
            pick[:3, 3] -= approach
        q_taught = None
        if st.q_deg is not None:
            qd = np.asarray(st.q_deg, dtype=np.float64)
            if qd.shape != (n,):
                raise InputError(
                    f"gives {qd.size} joint angles; {robot.name} has {n} joints",
                    file=file,
                    field=f"{field}.q_deg",
                    value=list(st.q_deg),
                )
            out = np.flatnonzero((qd < lo - 1e-9) | (qd > hi + 1e-9))
            if out.size:
                j = int(out[0])
                raise InputError(
                    f"joint {j + 1} at {qd[j]:g} deg is outside its limits "
                    f"[{lo[j]:.1f}, {hi[j]:.1f}] deg",
                    file=file,
                    field=f"{field}.q_deg",
                    value=list(st.q_deg),
                )
            q_taught = np.radians(qd)
            T_fk = self.base @ robot.fk(q_taught) @ self.tool.tcp
            if pick is not None:
                d_mm = float(np.linalg.norm(T_fk[:3, 3] - pick[:3, 3])) * 1000.0
                R = T_fk[:3, :3].T @ pick[:3, :3]
                ang = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))
                if d_mm > 1.0 or ang > 0.1:
                    p = T_fk[:3, 3] * 1000.0
                    raise InputError(
                        f"q_deg puts the TCP at ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm, "
                        f"{d_mm:.1f} mm and {ang:.2f} deg from the station's tcp; they must "
                        "agree within 1 mm and 0.1 deg (give one of them, or correct it)",
                        file=file,
                        field=f"{field}.q_deg",
                        value=list(st.q_deg),
                    )
            pick = T_fk
        assert pick is not None  # a tcp or q_deg, by the schema
        want = st.conf
        if q_taught is None and want is not None and any(v is not None for v in want):
            sols = robot.ik(self.flange_from_tcp(pick))
            cand = sols.q[sols.valid]
            which = "branch" if "branch" in st.taught else "conf"
            names = ("cf1", "cf4", "cf6", "cfx")
            given = ", ".join(f"{k}={v}" for k, v in zip(names, want, strict=True) if v is not None)
            if cand.shape[0] == 0:
                p = pick[:3, 3]
                raise InputError(
                    f"station at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach of "
                    f"{robot.name} within its joint bounds",
                    file=file,
                    field=f"{field}.tcp",
                )
            cd = confdata(robot, cand)
            # cf1, cf4, cf6 on either side of a quadrant's edge (within EDGE_TOL_DEG)
            ok = conf_matches(robot, cand, want)
            if not ok.any():
                reach = sorted({conf_text(c) for c in cd.tolist()})
                raise InputError(
                    f"the pose cannot be reached in the configuration {given}; within the "
                    f"joint limits it is reached in [cf1,cf4,cf6,cfx] = {', '.join(reach)}",
                    file=file,
                    field=f"{field}.{which}",
                )
            ref = self._ref_for(pick)
            good = cand[ok]
            q_taught = good[int(np.argmin(np.linalg.norm(good - ref, axis=1)))]
        conf = st.conf
        if q_taught is not None:
            full = tuple(int(v) for v in confdata(robot, q_taught))
            by_conf = "conf" in st.taught or "branch" in st.taught  # a TCP pose with flags
            flags = st.conf if st.conf is not None and by_conf else (None,) * 4
            # the file's flags where it gave them (either side of an edge reaches the pose)
            conf = tuple(f if g is None else int(g) for f, g in zip(full, flags, strict=True))
            sides = edge_confs(robot, q_taught)
            if len(sides) > 1 and by_conf:
                import warnings

                deg = np.degrees(q_taught)
                axes = ", ".join(
                    f"axis {j + 1} at {deg[j]:.4f} deg"
                    for j in (0, 3, 5)
                    if len({c[(0, 3, 5).index(j)] for c in sides}) > 1
                )
                where = f"{file}: " if file else ""
                warnings.warn(
                    f"{where}{field} ({st.name}): {axes}, within {EDGE_TOL_DEG:g} deg of a "
                    f"quadrant's edge: [cf1,cf4,cf6,cfx] = "
                    f"{', '.join(conf_text(c) for c in sides[:-1])} and {conf_text(sides[-1])} "
                    f"name the same configuration; the program uses {conf_text(conf)}",
                    stacklevel=2,
                )
        tcp = pick.copy()
        tcp[:3, 3] += approach
        if not np.all(np.abs(tcp[:3, 3]) <= MAX_COORD_M):
            raise InputError(
                f"the station (tcp + approach) must lie within {MAX_COORD_M:g} m of the "
                "cell origin along each axis",
                file=file,
                field=field,
                value=tcp[:3, 3].tolist(),
            )
        return replace(
            st, tcp=tcp, pick=pick, q_taught=q_taught, conf=conf, approach=approach, q_deg=None
        )

    def _set_process(self, name: str, pr: StationProcess) -> None:
        """Attach a process to a settled station: its direction resolved (``tool_z``: the
        TCP's z axis at the pick point), the station's stand-off (``tcp``) at
        ``approach_m`` before the pick point."""
        from dataclasses import replace

        st = self.station(name)
        assert st.pick is not None  # settled
        d = np.asarray(st.pick[:3, 2] if pr.direction is None else pr.direction, float)
        d = d / np.linalg.norm(d)
        pr = replace(pr, direction=d)
        off: Array = -pr.approach_m * d
        tcp = np.array(st.pick, dtype=np.float64)
        tcp[:3, 3] += off
        self.stations[name] = replace(st, tcp=tcp, approach=off)
        self.processes[name] = pr

    def holding(self) -> Workcell:
        """This cell with the robot carrying the tool and the part (:attr:`part`): its
        payload the two as one rigid load
        (:func:`~cloudtraj.workcell.process.combined_load`); the rest shared (the same
        collision models). The legs after a grip are planned in it.

        Raises
        ------
        InputError
            The cell declares no part.
        """
        import copy

        from cloudtraj.workcell.process import Load, combined_load

        if self.part is None:
            raise InputError("the cell declares no part to hold", file=self.source or None,
                             field="part")  # fmt: skip
        _ = self.collision_model, self.contacts  # built once, shared by the copy
        ld = combined_load(Load(self.tool.mass, self.tool.com, self.tool.inertia), self.part.load)
        out = copy.copy(self)
        out.robot = self.robot.with_payload(ld.mass, ld.com, ld.inertia)
        return out

    def station(self, name: str) -> Station:
        if name not in self.stations:
            raise InputError(
                f"no station named '{name}'{did_you_mean(name, self.stations)}; the cell has "
                f"{station_list(self.stations)}",
                field="station",
                value=name,
            )
        return self.stations[name]

    def station_reachable(self, name: str) -> bool:
        T = self.flange_from_tcp(self.station(name).tcp)
        return bool(self.robot.ik(T).valid.any())

    def station_q(self, name: str, q_ref: Any = None) -> Array:
        """Joint configuration (n,) rad at a station (approach offset included): the IK
        solution nearest ``q_ref``; by default nearest the taught configuration (the
        taught one itself when there is no approach offset), or for a station taught as a
        TCP pose alone, elbow up, tool down, facing the station."""
        st = self.station(name)
        if q_ref is None and st.q_taught is not None:
            if st.approach is None or not np.any(st.approach):
                return np.array(st.q_taught, dtype=np.float64)
            q_ref = st.q_taught
        ref = self._station_ref(name) if q_ref is None else np.asarray(q_ref, dtype=float)
        return self.robot.ik_nearest(self.flange_from_tcp(st.tcp), ref)

    def station_table(self) -> list[dict[str, Any]]:
        """The stations as people read them: per station its name, machine, TCP position
        (mm) and fixed-axis roll, pitch, yaw (degrees) in the cell frame (approach
        included), joint angles (degrees) and ABB confdata ``[cf1, cf4, cf6, cfx]`` of the
        configuration the robot plans to, and how it was taught."""
        from scipy.spatial.transform import Rotation

        from cloudtraj.robot.confdata import confdata

        rows = []
        for name, st in self.stations.items():
            q = self.station_q(name)
            rows.append(
                {
                    "name": name,
                    "machine": st.machine or "",
                    "xyz_mm": (st.tcp[:3, 3] * 1000.0).tolist(),
                    "rpy_deg": Rotation.from_matrix(st.tcp[:3, :3]).as_euler("xyz", True).tolist(),
                    "q_deg": np.degrees(q).tolist(),
                    "conf": [int(v) for v in confdata(self.robot, q)],
                    "taught": st.taught,
                    "approach_mm": (
                        np.zeros(3) if st.approach is None else st.approach * 1000.0
                    ).tolist(),
                }
            )
        return rows

    # ------------------------------------------------------------------ collision
    @cached_property
    def link_clouds(self) -> list[Any]:
        """Point clouds of the robot's base and links (n + 1), each in its own link frame."""
        return robot_clouds(self.robot, self.spacing)

    @cached_property
    def link_covering(self) -> list[tuple[float, float]]:
        """Per link cloud (n + 1), how far the true surface of its shapes may lie from its
        points, ``(linear, planar)`` m (see
        :class:`~cloudtraj.geometry.collision.CollisionModel`): the largest over its
        shapes (a mesh: within the spacing of a sample)."""
        from cloudtraj.geometry.pointcloud import PointCloud

        out = []
        for shapes in self.robot.shapes:
            covers = [(0.0, 0.0)]
            for sh in shapes:
                if sh.kind == "box":
                    covers.append(PointCloud.box_covering(sh.size, self.spacing))
                elif sh.kind == "cylinder":
                    covers.append(
                        PointCloud.cylinder_covering(sh.size[0], sh.size[1], self.spacing)
                    )
                else:
                    covers.append((self.spacing, 0.0))
            out.append(_max_cover(covers))
        return out

    @cached_property
    def body_frames(self) -> list[int]:
        """Index into ``robot.link_frames`` of each collision body: the links with
        geometry (1..n), then the flange for the tool."""
        n = self.robot.n_joints
        idx = [k for k in range(1, n + 1) if self.link_clouds[k] is not None]
        return idx + ([n + 1] if self.tool.cloud is not None else [])

    def _contact_names(self, pairs: Any, what: str) -> tuple[tuple[str, str], ...]:
        """Validated name pairs of a ``collision.<what>`` override."""
        names = [
            nm for k, nm in enumerate(self.robot.link_names) if k < len(self.robot.shapes)
            and self.robot.shapes[k]
        ]  # fmt: skip
        if self.tool.cloud is not None:
            names.append(self.tool.name)
        out = []
        for i, pr in enumerate(pairs or ()):
            field = f"collision.{what}[{i}]"
            pr = tuple(pr) if isinstance(pr, list | tuple) else (pr,)
            if len(pr) != 2:
                raise InputError(
                    "must be a pair of body names [a, b]", file=self.source or None, field=field,
                    value=list(pr),
                )  # fmt: skip
            for nm in pr:
                if nm not in names:
                    raise InputError(
                        f"names '{nm}', which is not a body with geometry; the bodies are "
                        f"{', '.join(names)}",
                        file=self.source or None,
                        field=field,
                    )
            if pr[0] == pr[1]:
                raise InputError(
                    f"pairs '{pr[0]}' with itself; give two different bodies",
                    file=self.source or None,
                    field=field,
                )
            out.append((str(pr[0]), str(pr[1])))
        return tuple(out)

    @cached_property
    def contacts(self) -> Any:
        """The robot's allowed-contact matrix (a :class:`~cloudtraj.workcell.acm.ContactMatrix`),
        derived once per robot, tool and margin by
        :func:`~cloudtraj.workcell.acm.allowed_contacts` (2,000 configurations, seed 0;
        stored in the on-disk cache, :func:`~cloudtraj.workcell.acm.cached_allowed_contacts`),
        with the robot model's own allowed pairs (robot data, ``Robot.allowed_contacts``:
        its robot file's ``allowed_contacts``, the IRB 6640's forearm and flange, or an
        SRDF's ``disable_collisions``), then overridden by the cell file:
        ``collision.allowed_contacts`` pairs are not checked, ``collision.check_contacts``
        pairs are checked even if adjacent or always in contact.

        Where the robot's data and the sampling disagree (a pair the data allows that the
        samples find in contact in fewer than 95 % of the configurations, or a pair the
        samples find always in contact that the data does not list), the matrix's
        ``disagreements`` say so (and the log, at INFO); the data's pairs are allowed all
        the same."""
        from dataclasses import replace

        from cloudtraj.workcell.acm import cached_allowed_contacts

        cm = cached_allowed_contacts(
            self.robot,
            self.link_clouds,
            self.tool.name,
            self.tool.cloud,
            self.margin,
            seed=0,
            link_covering=self.link_covering,
            tool_covering=self.tool.covering,
        )
        allowed = dict(cm.allowed)
        reasons: dict[tuple[str, ...], str] = {}
        for a, b, reason in self.robot.allowed_contacts:
            reasons[tuple(sorted((a, b)))] = reason
        data = set()
        for a, b in self.model_allowed:
            if a in cm.names and b in cm.names:
                key = cm.key(a, b)
                data.add(key)
                text = reasons.get(tuple(sorted((a, b))), "")
                allowed[key] = "robot model" + (f": {text}" if text else "")
        disagree = []
        if self.robot.allowed_contacts:
            src = self.robot.source or self.robot.name
            for key in sorted(data):
                got = cm.allowed.get(key, "")
                if not got:
                    f = cm.contact_fraction.get(key)
                    share = "under 95 %" if f is None else f"{f:.0%}"
                    disagree.append(
                        f"{src} allows {key[0]}-{key[1]}, but the samples find it in contact "
                        f"in {share} of {cm.n_samples} configurations (sampling would check it)"
                    )
            links = set(self.robot.link_names)
            for key, reason in cm.allowed.items():
                if reason.startswith("always") and key not in data and set(key) <= links:
                    disagree.append(
                        f"the samples find {key[0]}-{key[1]} always in contact, but {src} "
                        "does not list it (it is allowed by the sampling)"
                    )
        for msg in disagree:
            log.info("allowed contacts: %s", msg)
        for a, b in self.allowed_override:
            allowed[cm.key(a, b)] = "cell file (collision.allowed_contacts)"
        for a, b in self.check_override:
            allowed.pop(cm.key(a, b), None)
        nb = len(cm.names)
        every = [(cm.names[i], cm.names[j]) for i in range(nb) for j in range(i + 1, nb)]
        checked = tuple(p for p in every if p not in allowed)
        return replace(
            cm,
            allowed=allowed,
            checked=checked,
            never=tuple(p for p in cm.never if p in checked),
            disagreements=tuple(disagree),
        )

    @cached_property
    def collision_model(self) -> Any:
        """The cell's :class:`~cloudtraj.geometry.collision.CollisionModel`, built once.

        Bodies: links 1..n that have geometry, then the tool. Obstacles: the machines, then
        the robot's base. Pairs: every body vs every machine, then every pair of the robot's
        own bodies (base, links, tool) that :attr:`contacts` checks: the base as an
        obstacle, the others as self pairs (every pair but the adjacent ones and those
        always in contact, unless the cell file says otherwise).

        Distances are to the true surfaces of sampled primitives and meshes: each pair's
        point distance is lowered by the sampling's covering radii (``pair_inflation``,
        from :attr:`link_covering`, ``Tool.covering`` and ``Machine.covering``), so a
        clearance is a lower bound of the true surface distance, at most the inflation
        below it; clouds loaded from scan files are their own surface and add nothing.
        """
        from cloudtraj.geometry.cache import cached_collision_model

        a, kw = self._collision_inputs
        return cached_collision_model(*a, **kw)  # from the on-disk cache if stored there

    @cached_property
    def _collision_inputs(self) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """The arguments of :attr:`collision_model`'s ``CollisionModel(...)``."""
        n = self.robot.n_joints
        clouds = self.link_clouds
        frames = self.body_frames
        bodies = [
            (self.robot.link_names[k], clouds[k]) if k <= n else (self.tool.name, self.tool.cloud)
            for k in frames
        ]
        index = {name: b for b, (name, _) in enumerate(bodies)}
        obstacles = [(m.name, m.cloud) for m in self.machines]
        base = self.robot.link_names[0]
        base_idx = None
        if clouds[0] is not None:
            base_idx = len(obstacles)
            obstacles.append((base, clouds[0].transform(self.base)))
        checked = set(self.contacts.checked)
        pairs = []
        for b, (name, _) in enumerate(bodies):
            for o in range(len(self.machines)):
                pairs.append((b, o))
            if base_idx is not None and (base, name) in checked:
                pairs.append((b, base_idx))
        self_pairs = [(index[a], index[b]) for a, b in self.contacts.checked if a != base]
        cover = self.link_covering
        body_cover = [cover[k] if k <= n else self.tool.covering for k in frames]
        obstacle_cover = [m.covering for m in self.machines]
        if base_idx is not None:
            obstacle_cover.append(cover[0])
        kw = {
            "self_pairs": self_pairs,
            "obstacle_pairs": pairs,
            "margin": self.margin,
            "resolution": self.resolution,
            "body_covering": body_cover,
            "obstacle_covering": obstacle_cover,
        }
        return (obstacles, bodies), kw

    @cached_property
    def _point_distances(self) -> Any:
        from cloudtraj.geometry.exact import PointDistances

        (obstacles, bodies), kw = self._collision_inputs
        return PointDistances(
            obstacles, bodies, kw["self_pairs"], kw["obstacle_pairs"], kw["margin"],
            kw["body_covering"], kw["obstacle_covering"],
        )  # fmt: skip

    def exact_clearance(self, q: Any, upper: Any) -> Array:
        """Clearances of configurations computed from the clouds themselves (KD-trees of
        the machines', the base's and the bodies' points; not the collision model's grids),
        the same quantity as :meth:`check`'s ``clearance_m``.

        Parameters
        ----------
        q : (R, n) float, rad
        upper : (R,) float, m
            Only clearances below it are computed exactly; the others come back as it.

        Returns
        -------
        (R,) float, m — ``min(upper, exact clearance)``. The KD-trees are built on the first
        call and kept.
        """
        qa = np.asarray(q, dtype=np.float64).reshape(-1, self.robot.n_joints)
        up = np.broadcast_to(np.asarray(upper, dtype=np.float64), (len(qa),))
        poses = self.robot.link_frames(qa, self.base, which=self.body_frames)
        return self._point_distances.clearance(poses, up)  # type: ignore[no-any-return]

    def body_poses(self, q: Any) -> Array:
        """Poses (..., B, 4, 4) of the collision bodies (links, then tool) in the cell frame."""
        return self.robot.link_frames(q, self.base, which=self.body_frames)

    def check(
        self,
        q: Any,
        precise: bool = True,
        *,
        exact: bool = True,
        names: bool = True,
        by_kind: bool = True,
    ) -> CellCheck:
        """Collision and clearance of configurations.

        Parameters
        ----------
        q : (N, n) float, rad
        precise : bool
            False gives eq. 6.6 alone (axis-aligned boxes of the clouds, grown by the margin).
        exact : bool
            False lets the precise phase stop at the first contact closer than the margin
            (verdicts unchanged; clearance of colliding configurations only bounded).
        names : bool
            Fill ``pairs`` with the names of each colliding pair (False: all None).
        by_kind : bool
            Also the clearance against the machines and of the robot's own bodies apart
            (``machine_clearance_m``, ``self_clearance_m`` and their pairs: two more
            queries, each over its pairs alone).

        Returns
        -------
        CellCheck
        """
        qa = np.asarray(q, dtype=np.float64)
        if qa.ndim != 2 or qa.shape[1] != self.robot.n_joints:
            raise InputError(f"q must have shape (N, {self.robot.n_joints}), got {qa.shape}")
        from cloudtraj.geometry.collision import Query

        frames = self.robot.link_frames(qa, self.base)
        rep = self.check_frames(frames, precise, exact)
        pairs: list[tuple[str, str] | None] = [None] * len(qa)
        if names:
            for i in np.flatnonzero(rep.collision):
                pairs[i] = rep.pair_names(int(i))
        if not by_kind:
            return CellCheck(rep.collision, rep.clearance_m, rep.aabb_collision, pairs)
        model = self.collision_model
        machines = {m.name for m in self.machines}
        on = np.array([b in machines for _, b in model.checked_pairs], dtype=bool)
        T = frames[:, self.body_frames]
        kinds = []
        for mask in (on, ~on):
            r = model.query(T, Query(precise=precise, exact=exact, pairs=mask))
            kinds.append((r.clearance_m, [r.pair_names(i) for i in range(len(r))]))
        return CellCheck(
            rep.collision,
            rep.clearance_m,
            rep.aabb_collision,
            pairs,
            machine_clearance_m=kinds[0][0],
            self_clearance_m=kinds[1][0],
            machine_pairs=kinds[0][1],
            self_pairs=kinds[1][1],
        )

    def check_frames(
        self, frames: Array, precise: bool = True, exact: bool = True, at_least: Any = None
    ) -> Any:
        """Like :meth:`check` on precomputed ``robot.link_frames(q, base)`` (N, n + 2, 4, 4);
        returns the geometry layer's CollisionReport (no pair names). ``at_least``: see
        :class:`cloudtraj.geometry.collision.Query`."""
        from cloudtraj.geometry.collision import Query

        return self.collision_model.query(
            frames[:, self.body_frames], Query(precise=precise, exact=exact, at_least=at_least)
        )

    def __repr__(self) -> str:
        return (
            f"Workcell({self.name!r}: {self.robot.name}, {len(self.machines)} machines, "
            f"stations {list(self.stations)})"
        )


def _read_spec(path: str | os.PathLike[str]) -> tuple[Any, str, Path]:
    """A cell file read and validated (:class:`~cloudtraj.workcell.schema.CellSpec`), its
    name and its folder; booleans and too fine a ``collision.spacing`` are refused."""
    from cloudtraj.workcell.schema import CellSpec

    file = str(path)
    data = read_yaml(path)
    _no_booleans(data, file)
    spec = validate_model(CellSpec, data, file=file)
    sp = spec.collision.spacing
    if not sp >= MIN_SPACING_M:
        raise InputError(
            f"must be >= {MIN_SPACING_M:g} m (finer sampling would take too many points)",
            file=file,
            field="collision.spacing",
            value=sp,
        )
    return spec, file, Path(path).resolve().parent


def _base_pose(pose: Any, file: str, field: str) -> Array:
    """The (4, 4) base pose of a robot in the cell frame, checked finite and in range."""
    base = _finite_pose(pose, file, field)
    if not np.all(np.abs(base[:3, 3]) <= MAX_COORD_M):
        raise InputError(
            f"must lie within {MAX_COORD_M:g} m of the cell origin along each axis",
            file=file,
            field=f"{field}.xyz",
            value=list(pose.xyz),
        )
    return base


def _check_tool(t: Any, file: str, field: str) -> None:
    """The tool's TCP pose and mass properties are finite and physically bounded."""
    _finite_pose(t.tcp, file, f"{field}.tcp")
    for k, v, hi, unit in (
        ("mass", [t.mass], MAX_MASS_KG, "kg"),
        ("com", t.com, 100.0, "m"),
        (
            "inertia",
            t.inertia if isinstance(t.inertia, list | tuple) else [],
            MAX_INERTIA,
            "kg m^2",
        ),
    ):
        a = np.asarray(v, dtype=float)
        if not np.all(np.abs(a) <= hi):  # also refuses NaN
            raise InputError(
                f"must be finite, within {hi:g} {unit} in magnitude",
                file=file,
                field=f"{field}.{k}",
                value=v if k != "mass" else t.mass,
            )


def _load_robot(r: Any, folder: Path, file: str, field: str, allow_outside: bool) -> Robot:
    """The robot of a ``RobotRef``/``ArmSpec``: URDF, built-in model or robot YAML, with
    the ``disable_collisions`` of its SRDF (if ``srdf`` is given) as allowed contacts."""
    links: list[str] = []
    if r.urdf is not None:
        from cloudtraj.robot.srdf import urdf_link_names

        urdf = _resolve(folder, r.urdf, file, f"{field}.urdf", allow_outside)
        _check_urdf(urdf, file, f"{field}.urdf")
        with _at(file, f"{field}.urdf", nest=True):
            robot = Robot.from_urdf(urdf)
            links = urdf_link_names(urdf)
    elif r.model in (None, "irb6640", "irb6640-235"):
        robot = Robot.irb6640()
    else:
        model = _resolve(folder, r.model, file, f"{field}.model", allow_outside)
        with _at(file, f"{field}.model", nest=True):
            robot = Robot.from_yaml(model)
    srdf = getattr(r, "srdf", None)
    if srdf is not None:
        from cloudtraj.robot.srdf import with_srdf

        path = _resolve(folder, srdf, file, f"{field}.srdf", allow_outside)
        robot = with_srdf(robot, path, links)  # its errors name the SRDF and its entry
    return robot


def _load_tool(
    t: Any, spacing: float, folder: Path, file: str, field: str, out: bool, part: Any = None
) -> Tool:
    """The tool of a ``ToolSpec``, its geometry sampled at ``spacing`` (flange frame), with
    the geometry of the ``part`` it carries (a ``WorkpieceSpec``, optional) after its own."""
    with _at(file, f"{field}.geometry"):
        cloud, cover = (
            _geometry(t.geometry, spacing, folder, file, f"{field}.geometry", out)
            if t.geometry
            else (None, (0.0, 0.0))
        )
    if part is not None and part.geometry:
        from cloudtraj.geometry.pointcloud import PointCloud

        with _at(file, "part.geometry"):
            pc, pcover = _geometry(part.geometry, spacing, folder, file, "part.geometry", out)
        cloud = pc if cloud is None else PointCloud.concatenate([cloud, pc])
        cover = _max_cover([cover, pcover])
    if t.mass > 0 and t.inertia is None and not getattr(t, "point_mass", False):
        warnings.warn(
            f"{file}: field '{field}.inertia': the tool '{t.name}' has a mass of {t.mass:g} kg "
            "but no inertia: it is planned with zero moments of inertia about its centre of "
            "mass, which understates the wrist torques; give 'inertia' (3x3, kg m^2)",
            UserWarning,
            stacklevel=2,
        )
    return Tool(
        name=t.name,
        tcp=pose_matrix(t.tcp.xyz, t.tcp.rpy_deg),
        mass=t.mass,
        com=np.asarray(t.com),
        inertia=np.zeros((3, 3))
        if not isinstance(t.inertia, list | tuple)
        else np.asarray(t.inertia),
        cloud=cloud,
        covering=cover,
    )


def _tool_split(
    t: Any, part: Any, spacing: float, folder: Path, file: str, out: bool
) -> tuple[Any, Any, str] | None:
    """The tool's clouds apart, flange frame: its parts but the ``fingers``, and the
    fingers with the part's geometry (the body the contact allowance concerns), with that
    body's name; None when either is empty (nothing to allow, or nothing else)."""
    from cloudtraj.geometry.pointcloud import PointCloud

    fingers = set(t.fingers)
    rest = [g for g in t.geometry if g.name not in fingers]
    touch = [g for g in t.geometry if g.name in fingers]
    clouds = []
    if touch:
        clouds.append(_geometry(touch, spacing, folder, file, "tool.geometry", out)[0])
    if part is not None and part.geometry:
        clouds.append(_geometry(part.geometry, spacing, folder, file, "part.geometry", out)[0])
    if not rest or not clouds:
        return None
    rest_cloud = _geometry(rest, spacing, folder, file, "tool.geometry", out)[0]
    names = [g.name for g in touch] + ([part.name] if part is not None and part.geometry else [])
    return rest_cloud, PointCloud.concatenate(clouds), f"{t.name}[{'+'.join(names)}]"


def _load_machines(spec: Any, sp: float, folder: Path, file: str, out: bool) -> list[Machine]:
    """The machines of a cell file, sampled at ``sp`` and placed in the cell frame."""
    machines = []
    for i, m in enumerate(spec.machines):
        with _at(file, f"machines[{i}].geometry"):
            local, cover = _geometry(m.geometry, sp, folder, file, f"machines[{i}].geometry", out)
        with _at(file, f"machines[{i}].pose"):
            P = _finite_pose(m.pose, file, f"machines[{i}].pose")
            placed = local.transform(P)
        _check_coords(placed, file, f"machines[{i}]")
        solids = tuple(_solid(part, P) for part in m.geometry if part.box or part.cylinder)
        primitive = len(solids) == len(m.geometry)
        machines.append(Machine(m.name, placed, cover, m.capacity, solids, primitive, P))
    return machines


def _solid(part: Any, T: Array, segments: int = 24) -> tuple[Array, NDArray[np.intp]]:
    """A box or cylinder part as a closed triangle mesh in the frame ``T`` places it in:
    vertices (V, 3) m, triangles (T, 3) indices (outward winding not guaranteed)."""
    if part.box is not None:
        P = T @ pose_matrix(part.box.pose.xyz, part.box.pose.rpy_deg)
        h = 0.5 * np.asarray(part.box.size, dtype=np.float64)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h
        tris = np.array(
            [
                [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
            ],
            dtype=np.intp,
        )  # fmt: skip
        local = corners
    else:
        c = part.cylinder
        P = T @ pose_matrix(c.pose.xyz, c.pose.rpy_deg)
        a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
        ring = np.stack([c.radius * np.cos(a), c.radius * np.sin(a)], axis=1)
        lo = np.column_stack([ring, np.full(segments, -0.5 * c.length)])
        hi = np.column_stack([ring, np.full(segments, 0.5 * c.length)])
        local = np.vstack([lo, hi, [[0, 0, -0.5 * c.length], [0, 0, 0.5 * c.length]]])
        # the cylinder's axis is z; 'x' or 'y' turn it
        perm = {"z": [0, 1, 2], "x": [2, 0, 1], "y": [1, 2, 0]}[str(c.axis)]
        local = local[:, perm]
        k = np.arange(segments)
        k1 = (k + 1) % segments
        sides = np.concatenate(
            [np.stack([k, k1, k1 + segments], 1), np.stack([k, k1 + segments, k + segments], 1)]
        )
        bottom = np.stack([np.full(segments, 2 * segments), k1, k], 1)
        top = np.stack([np.full(segments, 2 * segments + 1), k + segments, k1 + segments], 1)
        tris = np.concatenate([sides, bottom, top]).astype(np.intp)
    verts = local @ P[:3, :3].T + P[:3, 3]
    return verts, tris


def _load_stations(spec: Any, indices: Any, file: str) -> dict[str, Station]:
    """The stations ``spec.stations[i]`` for i in ``indices``, approach offsets applied."""
    stations = {}
    mnames = [m.name for m in spec.machines]
    for i in indices:
        s = spec.stations[i]
        if s.machine is not None and s.machine not in mnames:
            raise InputError(
                f"names machine '{s.machine}', which is not defined; the machines are "
                f"{', '.join(mnames) or 'none'}",
                file=file,
                field=f"stations[{i}].machine",
            )
        pick = None if s.tcp is None else _finite_pose(s.tcp, file, f"stations[{i}].tcp")
        conf: tuple[int | None, ...] | None = None
        if s.conf is not None:
            conf = (s.conf.cf1, s.conf.cf4, s.conf.cf6, s.conf.cfx)
        elif s.branch is not None:
            from cloudtraj.robot.confdata import cfx_from_words

            b = s.branch
            conf = (None, None, None, cfx_from_words(b.axis1, b.lower_arm, b.axis5))
        stations[s.name] = Station(
            s.name,
            s.machine,
            np.full((4, 4), np.nan) if pick is None else pick,
            pick=pick,
            conf=conf,
            approach=np.asarray(s.approach, dtype=np.float64),
            q_deg=None if s.q_deg is None else tuple(s.q_deg),
            taught=" + ".join(
                k for k in ("q_deg", "tcp", "conf", "branch") if getattr(s, k) is not None
            ),
        )
    return stations


def _check_urdf(path: Path, file: str, field: str = "robot.urdf") -> None:
    """An XML file whose root is <robot>, before pinocchio (whose XML errors go to stderr);
    the message names where, never what the file holds."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line = exc.position[0] if exc.position else "?"
        raise InputError(
            f"{path} is not valid XML (line {line}), so not a URDF",
            file=file,
            field=field,
        ) from None
    if root.tag != "robot":
        raise InputError(
            f"{path} is XML but not a URDF (its root element is not <robot>)",
            file=file,
            field=field,
        )


def _no_booleans(data: Any, file: str, loc: tuple[Any, ...] = ()) -> None:
    """A cell file has no yes/no fields: a boolean (YAML's true, yes, on, ...) is a typo
    that the schema would take as the number 1 or 0; refuse it, naming the field."""
    if isinstance(data, bool):
        raise InputError(
            "expected a number or text, got a boolean (YAML reads true/false/yes/no/on/off "
            "as booleans)",
            file=file,
            field=field_path(loc),
            value=data,
        )
    if isinstance(data, dict):
        for k, v in data.items():
            _no_booleans(v, file, (*loc, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            _no_booleans(v, file, (*loc, i))


@contextlib.contextmanager
def _at(file: str, field: str, nest: bool = False) -> Iterator[None]:
    """Give an InputError raised inside (by a lower layer, which knows neither the cell
    file nor the field) the cell file and ``field``; errors that name them pass as they
    are, unless ``nest``: then the inner error (naming another file) becomes the reason."""
    try:
        yield
    except InputError as exc:
        if nest and exc.file != file:
            raise InputError(str(exc), file=file, field=field) from None
        if exc.file is not None and exc.field is not None:
            raise
        inner = exc.field if exc.file is None and exc.field else None
        where = f"{field}.{inner}" if inner else field
        reason = exc.reason if exc.file is None else f"{exc.file}: {exc.reason}"
        raise InputError(reason, file=file, field=where, value=exc.value) from None


def _finite_pose(pose: Any, file: str, field: str) -> Array:
    """The (4, 4) matrix of a PoseSpec, refusing non-finite or overflowing values."""
    with np.errstate(all="ignore"):
        for k in ("xyz", "rpy_deg"):
            v = np.asarray(getattr(pose, k), dtype=float)
            if not np.all(np.isfinite(v)):
                raise InputError(
                    "must be finite", file=file, field=f"{field}.{k}", value=v.tolist()
                )
        if not np.all(np.abs(pose.rpy_deg) <= MAX_ANGLE_DEG):
            raise InputError(
                f"angles must lie within +-{MAX_ANGLE_DEG:g} degrees",
                file=file,
                field=f"{field}.rpy_deg",
                value=list(pose.rpy_deg),
            )
        if not np.all(np.abs(pose.xyz) <= MAX_COORD_M):
            raise InputError(
                f"must lie within {MAX_COORD_M:g} m of the origin along each axis",
                file=file,
                field=f"{field}.xyz",
                value=list(pose.xyz),
            )
        return pose_matrix(pose.xyz, pose.rpy_deg)


def _check_coords(cloud: Any, file: str, field: str) -> None:
    lo, hi = cloud.bounds
    far = float(max(np.max(np.abs(lo)), np.max(np.abs(hi))))
    if not far <= MAX_COORD_M:
        raise InputError(
            f"geometry reaches {far:.3g} m from the origin; every point must lie within "
            f"{MAX_COORD_M:g} m along each axis (a file in millimetres? set scale: 0.001)",
            file=file,
            field=field,
        )


def _resolve(folder: Path, name: str, file: str, field: str, allow_outside: bool = False) -> Path:
    """The path of a file named in a cell file: relative paths are taken from the cell
    file's folder; a path outside that folder (absolute, ``../`` or through a symbolic
    link) is refused unless ``allow_outside``. Nothing is read here."""
    p = Path(name)
    p = p if p.is_absolute() else folder / p
    if not allow_outside:
        try:
            inside = p.resolve().is_relative_to(folder)
        except (OSError, RuntimeError):
            inside = False
        if not inside:
            raise InputError(
                f"is outside the cell file's folder {folder}; paths in a cell file are taken "
                "from its folder and must stay in it (pass --allow-outside, or "
                "allow_outside=True to Workcell.from_yaml, to allow it)",
                file=file,
                field=field,
                value=name,
            )
    if not p.is_file():
        raise InputError("file not found", file=file, field=field, value=str(p))
    return p


def _geometry(
    parts: Any,
    spacing: float,
    folder: Path,
    file: str,
    field: str,
    allow_outside: bool = False,
) -> tuple[Any, tuple[float, float]]:
    """Sample a list of PartSpec into one PointCloud in the owner's frame, with its
    covering (linear, planar), m: the largest over the parts (a scanned cloud: 0).

    Raises InputError naming ``file`` and the part's field for a non-finite pose, a part
    whose sampling would exceed :data:`~cloudtraj.geometry.pointcloud.MAX_CLOUD_POINTS`,
    a file outside the cell's folder, or a cloud or mesh whose extent (after its
    ``scale``) exceeds :data:`MM_EXTENT_M` (in millimetres: the message suggests
    ``scale: 0.001``).
    """
    from cloudtraj.geometry.pointcloud import MAX_CLOUD_POINTS, PointCloud

    clouds = []
    covers = [(0.0, 0.0)]
    for i, part in enumerate(parts):
        where = f"{field}[{i}]"
        if part.box is not None:
            P = _finite_pose(part.box.pose, file, where + ".box.pose")
            with _at(file, where + ".box"):
                clouds.append(PointCloud.box(part.box.size, spacing, P))
                covers.append(PointCloud.box_covering(part.box.size, spacing))
        elif part.cylinder is not None:
            c = part.cylinder
            P = _finite_pose(c.pose, file, where + ".cylinder.pose")
            with _at(file, where + ".cylinder"):
                clouds.append(PointCloud.cylinder(c.radius, c.length, spacing, P, axis=c.axis))
                covers.append(PointCloud.cylinder_covering(c.radius, c.length, spacing))
        else:
            fs = part.mesh if part.mesh is not None else part.cloud
            assert fs is not None  # guaranteed by the schema
            kind = ".mesh" if part.mesh else ".cloud"
            path = _resolve(folder, fs.path, file, where + kind, allow_outside)
            P = _finite_pose(fs.pose, file, where + kind + ".pose")
            if not (np.isfinite(fs.scale) and fs.scale > 0):
                raise InputError(
                    "must be a positive finite number", file=file, field=where + kind + ".scale"
                )
            try:
                # sample meshes at `spacing` in metres, i.e. spacing / scale in file units;
                # judge the units after scaling, not on the raw file
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UnitsWarning)
                    cl = PointCloud.load(path, spacing=spacing / fs.scale)
            except InputError as exc:
                raise InputError(exc.reason, file=file, field=where, value=str(path)) from None
            lo, hi = cl.bounds
            extent = float(np.max(hi - lo)) * fs.scale
            if not extent <= MM_EXTENT_M:
                raise InputError(
                    f"{path} spans {extent:.4g} m (> {MM_EXTENT_M:g} m): it looks like "
                    "millimetres, cloudtraj expects metres; set scale: 0.001 on this part",
                    file=file,
                    field=where + kind,
                )
            S = np.diag([fs.scale, fs.scale, fs.scale, 1.0])
            cl = cl.transform(P @ S)
            if fs.scale != 1.0:
                cl = PointCloud(cl.points, source=str(path))
            clouds.append(cl)
            if part.mesh is not None:  # within `spacing` of a sample (PointCloud.from_mesh)
                covers.append((spacing, 0.0))
                if fs.covering:
                    raise InputError(
                        "applies to clouds only (a mesh is sampled at the spacing)",
                        file=file,
                        field=where + kind + ".covering",
                    )
            else:  # a cloud: as measured, within its stated covering (scaled like it)
                covers.append((fs.covering, 0.0))
        total = sum(len(c) for c in clouds)
        if total > MAX_CLOUD_POINTS:
            raise InputError(
                f"the parts up to this one sample to {total:,} points, more than the cap of "
                f"{MAX_CLOUD_POINTS:,} per cloud; use a larger collision.spacing",
                file=file,
                field=where,
            )
    out = PointCloud.concatenate(clouds)
    _check_coords(out, file, field)
    return out, _max_cover(covers)


def _max_cover(covers: list[tuple[float, float]]) -> tuple[float, float]:
    return (max(c[0] for c in covers), max(c[1] for c in covers))
