"""Cells of several robots that share their machines.

A :class:`MultiCell` holds one single-robot :class:`~cloudtraj.workcell.cell.Workcell` per
robot (an *arm*: the robot, its base pose, its tool, its own stations, and every machine of
the cell), and one more collision model for what no arm sees alone: each robot's bodies
(links and tool) against every other robot's bodies and base, **at the same instant**.

That model is the same :class:`~cloudtraj.geometry.collision.CollisionModel` as an arm's, so
robot-robot checks carry the same guarantees as robot-machine ones: exact clearance within
the tolerance band of the margin, sampling inflation for the true surfaces, and sweeps and
:meth:`~cloudtraj.geometry.collision.CollisionModel.pair_steps` that make a check of samples
sound for the motion between them. Its bodies are every arm's bodies, in arm order (names
``"<robot>/<body>"``); the pairs are those of two different robots only (each arm's own
pairs, machines and self-collision, stay with the arm).

Examples
--------
>>> from cloudtraj import Workcell
>>> cell = Workcell.demo("twin")
>>> cell.robot_names
('R1', 'R2')
>>> q = {r: cell.arm(r).home()[None] for r in cell.robot_names}
>>> rep = cell.check(q)             # machines, self and robot-robot, at the same instant
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._io import packaged_file, read_yaml
from cloudtraj._names import did_you_mean
from cloudtraj.errors import InputError
from cloudtraj.workcell.cell import (
    Machine,
    Station,
    Workcell,
    _base_pose,
    _check_tool,
    _load_machines,
    _load_robot,
    _load_stations,
    _load_tool,
    _read_spec,
)

if TYPE_CHECKING:
    from cloudtraj.geometry.collision import CollisionModel

Array = NDArray[np.float64]

__all__ = ["MultiCell", "MultiCheck", "load_cell"]


@dataclass(frozen=True)
class MultiCheck:
    """Collision of a batch of simultaneous configurations of every robot.

    collision : (N,) bool — any robot against a machine, itself, or another robot.
    clearance_m : (N,) float, m — the least clearance over all those pairs.
    cross_clearance_m : (N,) float, m — the least over robot-robot pairs alone
        (``robot_clearance_m`` is the same array).
    pairs : N entries, each None or the names of the closest colliding pair
        (``"R1/forearm"`` style for robot bodies, machine names as they are).
    machine_clearance_m, self_clearance_m : (N,) float, m — the least over every robot's
        pairs with the machines, and over every robot's own pairs (its bodies, tool and
        base), apart.
    """

    collision: NDArray[np.bool_]
    clearance_m: Array
    cross_clearance_m: Array
    pairs: list[tuple[str, str] | None]
    machine_clearance_m: Array | None = None
    self_clearance_m: Array | None = None

    @property
    def robot_clearance_m(self) -> Array:
        """(N,) float, m: the least clearance over the robot-robot pairs."""
        return self.cross_clearance_m


class MultiCell:
    """A workcell of several robots sharing its machines. Build with :meth:`from_yaml` or
    ``Workcell.demo("twin")``.

    Attributes
    ----------
    name : str
    arms : dict of Workcell by robot name — each robot with its base, tool, own stations and
        all the machines (its checks: machines, base and self-collision).
    machines : list of Machine — shared, in the cell frame; ``Machine.capacity`` robots may
        work at a machine's stations at a time.
    margin, spacing : float, m — as in :class:`~cloudtraj.workcell.cell.Workcell`.
    """

    def __init__(
        self,
        *,
        name: str,
        arms: Mapping[str, Workcell],
        machines: Sequence[Machine],
        margin: float,
        spacing: float,
        resolution: float | None = None,
        source: str = "",
    ) -> None:
        if len(arms) < 1:
            raise InputError("a cell needs at least one robot", field="robots")
        self.name = name
        self.arms: dict[str, Workcell] = dict(arms)
        self.machines = list(machines)
        self.margin = float(margin)
        self.spacing = float(spacing)
        self.resolution = float(resolution) if resolution else self.spacing
        self.source = source

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_yaml(
        cls, path: str | os.PathLike[str], *, validate: bool = True, allow_outside: bool = False
    ) -> MultiCell:
        """Load a cell file with ``robots`` (see :mod:`cloudtraj.workcell.schema`).

        Raises
        ------
        InputError
            Any error of :meth:`Workcell.from_yaml`, and: two robots of one name, a station
            without its ``robot`` or naming an unknown one, robot bases that overlap.
        """

        spec, file, folder = _read_spec(path)
        if spec.robots is None:
            raise InputError(
                "this file describes a cell of one robot; load it with Workcell.from_yaml "
                "(or cloudtraj.load_cell, which reads both)",
                file=file,
                field="robots",
            )
        if "robot" in spec.model_fields_set:
            raise InputError(
                "give either 'robot' (one robot) or 'robots' (several), not both",
                file=file,
                field="robot",
            )
        sp = spec.collision.spacing
        names = [r.name for r in spec.robots]
        for i, nm in enumerate(names):
            if nm in names[:i]:
                raise InputError(
                    f"robot names must be unique; '{nm}' is also robots[{names.index(nm)}]",
                    file=file,
                    field=f"robots[{i}].name",
                    value=nm,
                )
        owned: dict[str, list[int]] = {nm: [] for nm in names}
        if spec.part is not None:
            raise InputError(
                "pick and place (a 'part' and station processes) is planned in cells of "
                "one robot; describe this one with 'robot'",
                file=file,
                field="part",
            )
        for i, st in enumerate(spec.stations):
            if st.process is not None:
                raise InputError(
                    "pick and place (station processes) is planned in cells of one robot; "
                    "describe this one with 'robot'",
                    file=file,
                    field=f"stations[{i}].process",
                )
            if st.robot is None:
                raise InputError(
                    f"a cell of several robots names the robot of every station; give "
                    f"robot: one of {', '.join(names)}",
                    file=file,
                    field=f"stations[{i}].robot",
                )
            if st.robot not in owned:
                raise InputError(
                    f"names robot '{st.robot}', which is not defined; the robots are "
                    f"{', '.join(names)}",
                    file=file,
                    field=f"stations[{i}].robot",
                    value=st.robot,
                )
            owned[st.robot].append(i)
        for i, nm in enumerate(names):
            if not owned[nm]:
                raise InputError(
                    f"robot '{nm}' has no station; give it at least one (a station with "
                    f"robot: {nm})",
                    file=file,
                    field=f"robots[{i}]",
                    value=nm,
                )
        bases = [_base_pose(r.base, file, f"robots[{i}].base") for i, r in enumerate(spec.robots)]
        tools = []
        for i, r in enumerate(spec.robots):
            t, where = (r.tool, f"robots[{i}].tool") if r.tool is not None else (spec.tool, "tool")
            if t is None:
                raise InputError(
                    "required field is missing (or give the cell a shared 'tool')",
                    file=file,
                    field=f"robots[{i}].tool",
                )
            _check_tool(t, file, where)
            tools.append((t, where))
        machines = _load_machines(spec, sp, folder, file, allow_outside)
        arms: dict[str, Workcell] = {}
        for i, r in enumerate(spec.robots):
            robot = _load_robot(r, folder, file, f"robots[{i}]", allow_outside)
            t, where = tools[i]
            tool = _load_tool(t, sp, folder, file, where, allow_outside)
            try:
                arm = Workcell(
                    name=f"{spec.name} / {r.name}",
                    robot=robot,
                    base=bases[i],
                    tool=tool,
                    machines=machines,
                    stations=_load_stations(spec, owned[r.name], file),
                    spacing=sp,
                    margin=spec.collision.margin,
                    source=file,
                    resolution=spec.collision.resolution,
                    allowed_contacts=spec.collision.allowed_contacts,
                    check_contacts=spec.collision.check_contacts,
                )
            except InputError as exc:  # a taught station, named by its index in the file
                raise InputError(
                    f"robot {r.name}: {exc.reason}",
                    file=file,
                    field=_station_field(exc.field, owned[r.name]),
                    value=exc.value,
                ) from None
            arms[r.name] = arm
        cell = cls(
            name=spec.name,
            arms=arms,
            machines=machines,
            margin=spec.collision.margin,
            spacing=sp,
            resolution=spec.collision.resolution,
            source=file,
        )
        cell._check_bases(file)
        if validate:
            for rname, arm in cell.arms.items():
                try:
                    arm.validate(file)
                except InputError as exc:  # name the station by its index in the file
                    raise InputError(
                        f"robot {rname}: {exc.reason}",
                        file=file,
                        field=_station_field(exc.field, owned[rname]),
                    ) from None
        return cell

    @classmethod
    def demo(cls, name: str = "twin") -> MultiCell:
        """A built-in multi-robot cell: ``"twin"``, the demo cell with a second IRB 6640
        that shares machine M2 with the first."""
        if name != "twin":
            raise InputError("unknown built-in multi-robot cell; expected 'twin'", value=name)
        with packaged_file("workcell", "twin_cell.yaml") as path:
            return cls.from_yaml(path)

    def _check_bases(self, file: str | None) -> None:
        """Refuse robot bases whose geometry overlaps (closer than the margin)."""
        from scipy.spatial import cKDTree

        names = self.robot_names
        clouds = []
        for r in names:
            arm = self.arms[r]
            c = arm.link_clouds[0]
            clouds.append(None if c is None else c.transform(arm.base).points)
        for j in range(len(names)):
            for i in range(j):
                a, b = clouds[i], clouds[j]
                if a is None or b is None:  # a robot without base geometry: its origin
                    pi, pj = (self.arms[names[k]].base[:3, 3] for k in (i, j))
                    d = float(np.linalg.norm(pi - pj))
                else:
                    d = float(cKDTree(a).query(b, k=1)[0].min())
                if d < self.margin:
                    raise InputError(
                        f"robot {names[j]}'s base overlaps robot {names[i]}'s: their bases "
                        f"come {d:.3f} m apart (< margin {self.margin:.3f} m); move one",
                        file=file,
                        field=f"robots[{j}].base",
                    )

    # ------------------------------------------------------------------ robots
    @property
    def robot_names(self) -> tuple[str, ...]:
        return tuple(self.arms)

    def arm(self, robot: str) -> Workcell:
        """The single-robot view of ``robot``: its robot, base, tool, stations, the machines."""
        if robot not in self.arms:
            raise InputError(
                f"no robot named '{robot}'{did_you_mean(robot, self.arms)}; the cell has "
                f"{', '.join(self.arms)}",
                field="robot",
                value=robot,
            )
        return self.arms[robot]

    @property
    def stations(self) -> dict[str, Station]:
        """Every station of the cell, by name (each belongs to one robot)."""
        return {n: s for arm in self.arms.values() for n, s in arm.stations.items()}

    def robot_of(self, station: str) -> str:
        """The robot that works at ``station``."""
        for r, arm in self.arms.items():
            if station in arm.stations:
                return r
        raise InputError(
            f"no station named '{station}'{did_you_mean(station, self.stations)}; the cell "
            f"has {', '.join(self.stations)}",
            field="station",
            value=station,
        )

    def capacity(self, machine: str | None) -> int:
        """How many robots may work at ``machine``'s stations at a time (no machine: any)."""
        for m in self.machines:
            if m.name == machine:
                return m.capacity
        return len(self.arms)

    # ------------------------------------------------------------------ collision
    @cached_property
    def body_slices(self) -> dict[str, slice]:
        """Per robot, its bodies' columns in :attr:`cross_model` and :meth:`body_poses`."""
        out, k = {}, 0
        for r, arm in self.arms.items():
            nb = len(arm.body_frames)
            out[r] = slice(k, k + nb)
            k += nb
        return out

    @cached_property
    def cross_model(self) -> CollisionModel:
        """The robot-robot :class:`~cloudtraj.geometry.collision.CollisionModel`, built once.

        Bodies: every arm's bodies (``Workcell.body_frames`` order), arm after arm. Obstacles:
        every robot's base, in the cell frame. Pairs: each body against each body and base of
        every *other* robot. Coverings as in the arms' models (true-surface distances).
        """
        from cloudtraj.geometry.cache import cached_collision_model

        bodies: list[tuple[str, Any]] = []
        cover: list[tuple[float, float]] = []
        owner: list[int] = []
        obstacles: list[tuple[str, Any]] = []
        obs_cover: list[tuple[float, float]] = []
        obs_owner: list[int] = []
        for a, (r, arm) in enumerate(self.arms.items()):
            n = arm.robot.n_joints
            for k in arm.body_frames:
                if k <= n:
                    bodies.append((f"{r}/{arm.robot.link_names[k]}", arm.link_clouds[k]))
                    cover.append(arm.link_covering[k])
                else:
                    bodies.append((f"{r}/{arm.tool.name}", arm.tool.cloud))
                    cover.append(arm.tool.covering)
                owner.append(a)
            if arm.link_clouds[0] is not None:
                obstacles.append(
                    (f"{r}/{arm.robot.link_names[0]}", arm.link_clouds[0].transform(arm.base))
                )
                obs_cover.append(arm.link_covering[0])
                obs_owner.append(a)
        self_pairs = [
            (i, j) for i in range(len(bodies)) for j in range(i + 1, len(bodies))
            if owner[i] != owner[j]
        ]  # fmt: skip
        obstacle_pairs = [
            (i, o) for i in range(len(bodies)) for o in range(len(obstacles))
            if owner[i] != obs_owner[o]
        ]  # fmt: skip
        return cached_collision_model(
            obstacles,
            bodies,
            self_pairs=self_pairs,
            obstacle_pairs=obstacle_pairs,
            margin=self.margin,
            resolution=self.resolution,
            body_covering=cover,
            obstacle_covering=obs_cover,
        )

    @cached_property
    def cross_pairs(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The :attr:`cross_model`'s checked pairs as indices: ``(a, b)`` (P,) each, body
        ``a`` against body ``b >= 0``, or against obstacle (base) ``-1 - b`` where ``b < 0``."""
        model = self.cross_model
        body = {n: i for i, n in enumerate(model.body_names)}
        obs = {n: i for i, n in enumerate(model.obstacle_names)}
        pairs = model.checked_pairs
        a = np.array([body[x] for x, _ in pairs], dtype=np.int64)
        b = np.array([body[y] if y in body else -1 - obs[y] for _, y in pairs], dtype=np.int64)
        return a, b

    @cached_property
    def _spheres(self) -> tuple[Array, Array]:
        """Bounding spheres (centre, radius): of every body in its frame (B, 4), of every
        obstacle (base) in the cell frame (O, 4), m."""

        def sphere(pts: Array) -> Array:
            c = 0.5 * (pts.min(0) + pts.max(0))
            return np.append(c, np.sqrt(((pts - c) ** 2).sum(1).max()))

        bodies, obstacles = [], []
        for arm in self.arms.values():
            n = arm.robot.n_joints
            for k in arm.body_frames:
                cloud = arm.link_clouds[k] if k <= n else arm.tool.cloud
                bodies.append(sphere(cloud.points))
            if arm.link_clouds[0] is not None:
                obstacles.append(sphere(arm.link_clouds[0].transform(arm.base).points))
        return np.array(bodies).reshape(-1, 4), np.array(obstacles).reshape(-1, 4)

    def cross_sweeps(self, poses: Array, per_motion: int) -> tuple[Array, Array]:
        """Sweeps and cheap lower bounds for :attr:`cross_model` queries along motions.

        Parameters
        ----------
        poses : (M K, B, 4, 4) float — M motions of ``per_motion`` = K samples each, one
            after the other (:meth:`body_poses` columns).

        Returns
        -------
        sweep : (M K, P) float, m
            Per sample and checked pair, half the larger of its two bodies' steps to the
            samples before and after it (same motion), summed over the two bodies. A body's
            step bounds how far any of its points moves (cell frame): ``|dR c + dt| + r
            ||dR||_2`` with (c, r) its bounding sphere. Two points of two bodies change their
            distance by at most the sum of their steps, so a sample checked with this sweep
            covers the motion to the midpoints of its neighbours.
        bound : (M K,) float, m
            A lower bound of the swept clearance (less the pairs' inflation): the least gap
            of the pairs' bounding spheres less the sweep. Samples with ``bound >= margin +
            tolerance`` are clear without a check.
        """
        from cloudtraj.workcell._cross_kernels import cross_sweeps

        sph, osph = self._spheres
        a, b = self.cross_pairs
        T = np.ascontiguousarray(poses, dtype=np.float64)
        sweep = np.empty((T.shape[0], len(a)))
        bound = np.empty(T.shape[0])
        infl = np.ascontiguousarray(self.cross_model.pair_inflation)
        cross_sweeps(T, int(per_motion), sph, osph, a, b, infl, sweep, bound)
        return sweep, bound

    def _joints(self, q: Mapping[str, Any] | Sequence[Any]) -> list[Array]:
        """Per robot (in :attr:`robot_names` order), its (N, n) configurations."""
        if isinstance(q, Mapping):
            missing = [r for r in self.arms if r not in q]
            extra = [r for r in q if r not in self.arms]
            if missing or extra:
                raise InputError(
                    f"give the configurations of every robot ({', '.join(self.arms)}); "
                    + (f"missing {', '.join(missing)}" if missing else f"unknown {extra[0]}"),
                    field="q",
                )
            qs = [q[r] for r in self.arms]
        else:
            qs = list(q)
            if len(qs) != len(self.arms):
                raise InputError(f"give {len(self.arms)} configuration arrays", field="q")
        out = []
        for r, qa in zip(self.arms, qs, strict=True):
            a = np.asarray(qa, dtype=np.float64)
            n = self.arms[r].robot.n_joints
            if a.ndim != 2 or a.shape[1] != n:
                raise InputError(f"q of {r} must have shape (N, {n}), got {a.shape}", field="q")
            out.append(a)
        if len({len(a) for a in out}) != 1:
            raise InputError("every robot needs the same number N of configurations", field="q")
        return out

    def body_poses(self, q: Mapping[str, Any] | Sequence[Any]) -> Array:
        """Poses (N, B, 4, 4) of every robot's collision bodies in the cell frame, in the
        column order of :attr:`cross_model`; ``q`` per robot (N, n) rad."""
        qs = self._joints(q)
        return np.concatenate(
            [arm.body_poses(qa) for arm, qa in zip(self.arms.values(), qs, strict=True)], axis=1
        )

    def check(self, q: Mapping[str, Any] | Sequence[Any], precise: bool = True) -> MultiCheck:
        """Collision and clearance of N simultaneous configurations: every robot against the
        machines, its base and itself, and against every other robot.

        Parameters
        ----------
        q : mapping robot name -> (N, n) float, rad (or a sequence in :attr:`robot_names`
            order)
        precise : bool — False: eq. 6.6's boxes alone.
        """
        qs = self._joints(q)
        reps = []
        kinds = []
        for arm, qa in zip(self.arms.values(), qs, strict=True):
            reps.append(arm.check_frames(arm.robot.link_frames(qa, arm.base), precise))
            ck = arm.check(qa, precise, names=False)
            assert ck.machine_clearance_m is not None and ck.self_clearance_m is not None
            kinds.append((ck.machine_clearance_m, ck.self_clearance_m))
        poses = self.body_poses(qs)
        reps.append(self.cross_model.check(poses, precise=precise))
        clear_all = np.stack([np.asarray(r.clearance_m) for r in reps])  # (arms + 1, N)
        coll = np.logical_or.reduce([np.asarray(r.collision) for r in reps])
        who = np.argmin(clear_all, axis=0)
        pairs: list[tuple[str, str] | None] = [None] * len(coll)
        names = list(self.arms)
        for i in np.flatnonzero(coll):  # the closest colliding pair, named in the cell
            k = int(who[i])
            if not reps[k].collision[i]:  # the least clearance is not below the margin there
                k = next(j for j, r in enumerate(reps) if r.collision[i])
            a, b = reps[k].pair_names(int(i))
            if k < len(names):
                r = names[k]
                pairs[int(i)] = (f"{r}/{a}", b if b in self._machine_names else f"{r}/{b}")
            else:
                pairs[int(i)] = (a, b)
        return MultiCheck(
            coll,
            clear_all.min(axis=0),
            np.asarray(reps[-1].clearance_m),
            pairs,
            machine_clearance_m=np.min([k[0] for k in kinds], axis=0),
            self_clearance_m=np.min([k[1] for k in kinds], axis=0),
        )

    @cached_property
    def _machine_names(self) -> frozenset[str]:
        return frozenset(m.name for m in self.machines)

    def __repr__(self) -> str:
        arms = ", ".join(f"{r}: {a.robot.name}" for r, a in self.arms.items())
        return f"MultiCell({self.name!r}: {arms}; {len(self.machines)} machines)"


def _station_field(field: str | None, indices: list[int]) -> str:
    """``stations[k]...`` of an arm's own station list as the cell file's index."""
    if field and field.startswith("stations[") and "]" in field:
        k = int(field[len("stations[") : field.index("]")])
        if 0 <= k < len(indices):
            return f"stations[{indices[k]}]" + field[field.index("]") + 1 :]
    return field or "stations"


def load_cell(
    path: str | os.PathLike[str], *, validate: bool = True, allow_outside: bool = False
) -> Workcell | MultiCell:
    """Load a cell file of one robot (a :class:`Workcell`) or several (a :class:`MultiCell`)."""
    data = read_yaml(path)
    if isinstance(data, dict) and "robots" in data:
        return MultiCell.from_yaml(path, validate=validate, allow_outside=allow_outside)
    return Workcell.from_yaml(path, validate=validate, allow_outside=allow_outside)
