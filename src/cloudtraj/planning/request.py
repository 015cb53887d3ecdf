"""What a plan is asked to do: :class:`PlanRequest` (cell, start, goal, profile, α, options,
seed), checked once, with a stable :meth:`~PlanRequest.key`; and its :class:`PlanOptions`.

A request is a value: frozen, validated at construction (each bad field raises one
:class:`~cloudtraj.errors.InputError` naming it), its station names resolved to joint
configurations. :func:`cloudtraj.plan` takes one; its keyword form builds one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import KW_ONLY, dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from cloudtraj._limits import MAX_SEED
from cloudtraj._validate import check_alpha
from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.planning.modes import SEARCHES, Lead, Orientation, Profile, ViaSpace, parse

if TYPE_CHECKING:
    from cloudtraj.planning.constraints import Constraint
    from cloudtraj.workcell.cell import Workcell

__all__ = [
    "PlanOptions",
    "PlanRequest",
    "cell_identity",
    "constraint_identity",
    "options_from_record",
    "options_record",
    "request_key",
]

Array = NDArray[np.float64]
#: A start or goal as the request keeps it: a station name, or joint angles (rad).
Endpoint = str | tuple[float, ...]


@dataclass(frozen=True, kw_only=True)
class PlanOptions:
    """Settings of the search. Units: s, m.

    pop_size, generations : GA population and generation count.
    dt : sample step (s) of the torque and position constraints during the search (the
        chapter used 0.1 s); the final check is always at ``verify_dt`` (1 ms).
    path_step : spacing (rad, the largest joint displacement) of the collision samples
        along the path. Collision is decided on the geometric path, not the clock: the
        samples sit at fixed fractions of the motion, each pair's clearance at a sample
        must exceed the margin by half the pair's relative displacement to the
        neighbouring samples (its sweep), and where a sample's slack is smaller than its
        sweep the motion around it is subdivided. A path traversed faster gets the same
        verdict; the final check is at ``verify_dt`` with exact distances.
    lead : the point whose via-points are searched: "wrist" (the chapter's reading),
        "flange" or "tcp".
    via_margin : how far (m) the via-point box extends beyond the lead points of the start,
        the goal and the straight joint-space path.
    w_min, w_max : bounds of each interval (s); ``w_max=None`` derives it from the limits.
    refine_iterations : iterations of the local pattern search after the GA (0: none).
        pop_size, generations and refine_iterations size the GA: with ``search="local"``
        it runs only as the fallback.
    verify_dt : the dense verification step, 1 ms.
    output_dt : the step of the written trajectory.csv.
    precise : use the precise collision phase in the search (False: eq. 6.6 boxes alone).
    orientation : the flange orientation at the via-points: "slerp" (default) interpolates
        it from the start's to the goal's along the geodesic, so the tool turns evenly;
        "joint" (lead "wrist" only) solves joints 1-3 for the wrist centre and moves the
        wrist joints 4-6 along the straight joint-space line, which leaves the wrist calmer.
    via_space : what the search varies at a via-point: "cartesian" (the chapter's: the lead
        point's xyz, the orientation set by ``orientation``) or "joint" (all joint angles,
        so the orientation and arm configuration are free too). "auto": "joint" for the
        B-spline, which then starts from the sextic's plan and reproduces it closely,
        "cartesian" for the single-via profiles.
    collision : impose the collision constraint in the search (False gives the chapter's
        "original trajectory", planned blind to the machines; the verification still checks).
    search : "local" (default): deterministic seeds (the straight line, detours, and for
        the B-spline the sextic's plan, itself searched locally), then CMA-ES on the path's
        shape at its best timing, stopped on stagnation, a few thousand candidates; the
        GA runs after it only where it finds no feasible plan (or a B-spline worse than
        the sextic it started from). "global": the GA of
        ``pop_size`` x ``generations`` (the B-spline warm-started by a whole sextic GA),
        then the pattern search of ``refine_iterations``; also used with ``pareto``.
    jerk_limit : joint jerk limit, rad/s³: one number for every joint or one per joint
        (> 0; inf: that joint unlimited), imposed in the search and the verification (a
        :class:`~cloudtraj.planning.constraints.Jerk` column of G). None (default): no
        jerk limit (the robot models carry none).
    """

    pop_size: int = 48
    generations: int = 150
    dt: float = 0.025
    path_step: float = 0.02
    via_space: ViaSpace | str = ViaSpace.AUTO
    lead: Lead | str = Lead.WRIST
    via_margin: float = 0.6
    w_min: float = 0.1
    w_max: float | None = None
    refine_iterations: int = 300
    verify_dt: float = 0.001
    output_dt: float = 0.01
    precise: bool = True
    collision: bool = True
    orientation: Orientation | str = Orientation.SLERP
    search: str = "local"
    jerk_limit: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.search not in SEARCHES:
            raise InputError(
                f"unknown search; expected one of {', '.join(SEARCHES)}",
                field="search",
                value=self.search,
            )
        for name in ("pop_size", "generations"):
            if getattr(self, name) < 1:
                raise InputError("must be >= 1", field=name, value=getattr(self, name))
        for name in ("dt", "path_step", "verify_dt", "output_dt", "w_min", "via_margin"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and np.isfinite(v)):
                raise InputError("must be a finite number > 0", field=name, value=v)
        # the string modes become their enums here, once
        object.__setattr__(self, "via_space", parse(ViaSpace, self.via_space, "via_space"))
        object.__setattr__(self, "orientation", parse(Orientation, self.orientation, "orientation"))
        object.__setattr__(self, "lead", parse(Lead, self.lead, "lead"))
        object.__setattr__(self, "jerk_limit", _jerk_limit(self.jerk_limit))

    def resolved_via_space(self, profile: str) -> ViaSpace:
        """``via_space`` for a profile: "auto" is "joint" for the B-spline, else
        "cartesian" (the chapter's lead-point via-point)."""
        if self.via_space != ViaSpace.AUTO:
            return ViaSpace(self.via_space)
        return ViaSpace.JOINT if profile == Profile.BSPLINE else ViaSpace.CARTESIAN


def _jerk_limit(value: object) -> float | tuple[float, ...] | None:
    """``PlanOptions.jerk_limit`` checked: None, a float, or a tuple of floats, each > 0."""
    if value is None:
        return None

    def number(v: object) -> float:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not float(v) > 0:
            # (the comparison is False for NaN too)
            raise InputError(
                "must be a number > 0 or one number > 0 per joint (rad/s^3)",
                field="jerk_limit",
                value=value if isinstance(value, int | float) else list(value),  # type: ignore[call-overload]
            )
        return float(v)

    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return number(value)
    if (
        isinstance(value, str | bytes)
        or not isinstance(value, Sequence | np.ndarray)
        or not len(value)
    ):
        raise InputError(
            "must be a number > 0 or one number > 0 per joint (rad/s^3)",
            field="jerk_limit",
            value=str(value),
        )
    return tuple(number(v) for v in value)


#: PlanOptions fields added after keys were first stored, with the value that leaves them
#: out of a key (and of a record): the value every request had before the field existed
#: (the GA search, no jerk limit), so that a request with it keeps its old key
_LATER_FIELDS: dict[str, object] = {"search": "global", "jerk_limit": None}


def options_record(options: PlanOptions) -> dict[str, Any]:
    """The fields of ``options`` as a JSON-ready dict (the form of keys and records): every
    field, but those of ``_LATER_FIELDS`` only when set (so that old keys stay valid)."""
    rec = dataclasses.asdict(options)
    for name, unset in _LATER_FIELDS.items():
        if rec.get(name) == unset:
            del rec[name]
    for k, v in rec.items():
        if isinstance(v, tuple):
            rec[k] = list(v)
    return rec


def options_from_record(record: Mapping[str, object]) -> PlanOptions:
    """The PlanOptions of a record of :func:`options_record` (a field it leaves out has the
    value it had before it existed, ``_LATER_FIELDS``, not today's default).

    Raises
    ------
    TypeError
        An unknown field.
    InputError
        A bad value (PlanOptions' checks).
    """
    return PlanOptions(**{**_LATER_FIELDS, **record})  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- identity


def _feed(h: Any, value: Any) -> None:
    """Hash a canonical, typed encoding of ``value`` (arrays by dtype, shape and bytes;
    dataclasses field by field, except a ``source`` path and link ``shapes``)."""
    points = getattr(value, "points", None)
    if isinstance(points, np.ndarray):  # a PointCloud: its points
        value = points
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"nd:{a.dtype.str}:{a.shape}:".encode())
        h.update(a.tobytes())
    elif value is None or isinstance(value, bool | int | float | str | np.generic):
        v = value.item() if isinstance(value, np.generic) else value
        h.update(f"{type(v).__name__}:{v!r};".encode())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        h.update(f"dc:{type(value).__name__}:".encode())
        for f in dataclasses.fields(value):
            if f.name not in ("source", "shapes"):
                _feed(h, f.name)
                _feed(h, getattr(value, f.name))
    elif isinstance(value, Mapping):
        h.update(f"map:{len(value)}:".encode())
        for k in sorted(value, key=str):
            _feed(h, str(k))
            _feed(h, value[k])
    elif isinstance(value, Sequence):
        h.update(f"seq:{len(value)}:".encode())
        for v in value:
            _feed(h, v)
    else:
        raise TypeError(f"cannot take the identity of a {type(value).__name__}")


def cell_identity(cell: Workcell) -> str:
    """The identity (hex SHA-256) of what a cell holds that a plan depends on.

    The robot (kinematics, limits, inertia, payload, gravity; its link clouds rather than
    its shape files), its base, the tool, the machines' clouds, the stations, the
    clearance margin, the sampling and the allowed contacts. Two cells that hold the same
    have the same identity, wherever their files are; a cell changed in memory (a robot
    with other limits) has another.
    """
    h = hashlib.sha256(b"cloudtraj-cell-1;")
    for name in (
        "name",
        "robot",
        "base",
        "tool",
        "machines",
        "stations",
        "spacing",
        "margin",
        "resolution",
        "allowed_override",
        "check_override",
        "model_allowed",
    ):
        if not hasattr(cell, name):  # (a missing member must not hash as None)
            raise InputError(
                f"has no '{name}': a cell's identity needs every member it is made of",
                field="cell",
                value=type(cell).__name__,
            )
        _feed(h, name)
        _feed(h, getattr(cell, name))
    _feed(h, "link_clouds")
    _feed(h, list(cell.link_clouds))
    return h.hexdigest()


def constraint_identity(constraint: Constraint) -> str:
    """The identity of an extra constraint: ``name:module.Class:sha256`` of its
    :meth:`~cloudtraj.planning.constraints.Constraint.parameters`."""
    cls = type(constraint)
    h = hashlib.sha256(b"cloudtraj-constraint-1;")
    try:
        _feed(h, constraint.parameters())
    except TypeError as exc:
        raise InputError(
            f"{cls.__name__}.parameters() must give numbers, strings, arrays, or sequences or "
            f"mappings of them ({exc})",
            field="constraints",
            value=str(constraint.name),
        ) from None
    return f"{constraint.name}:{cls.__module__}.{cls.__qualname__}:{h.hexdigest()}"


def _canonical(value: Endpoint) -> str | list[float]:
    return value if isinstance(value, str) else list(value)


def request_key(
    *,
    cell_id: str,
    start: Endpoint,
    goal: Endpoint,
    profile: str,
    alpha: float,
    n_via: int,
    seed: int,
    pareto: bool,
    options: PlanOptions,
    constraints: Sequence[str] = (),
) -> str:
    """The key (hex SHA-256) of a request, from its canonical fields and the cell's identity.

    The same as :meth:`PlanRequest.key` for the same fields, without building the request
    (no cell needed): a batch can name its jobs before it loads their cell. The canonical
    text is the JSON (sorted keys, floats as ``repr``) of ``{"job": {from, to, profile,
    alpha, seed, n_via, pareto}, "cell": cell_id, "options": options_record(options)}``
    and, only when there are extra constraints, ``"constraints": constraints`` (their
    identities, :func:`constraint_identity`): a request without them has the key it had
    before extra constraints existed.
    """
    job = {
        "from": _canonical(start),
        "to": _canonical(goal),
        "profile": profile,
        "alpha": float(alpha),
        "seed": int(seed),
        "n_via": int(n_via),
        "pareto": bool(pareto),
    }
    doc: dict[str, Any] = {"job": job, "cell": cell_id, "options": options_record(options)}
    if constraints:
        doc["constraints"] = list(constraints)
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


# ---------------------------------------------------------------------------- the request


def _frozen(q: Array) -> Array:
    out = np.array(q, dtype=np.float64)
    out.flags.writeable = False
    return out


def _label(q: Array) -> str:
    return "q=" + ",".join(f"{v:.4f}" for v in q)


@dataclass(frozen=True, eq=False)
class PlanRequest:
    """One transfer to plan, checked and resolved.

    Parameters
    ----------
    cell : Workcell
    start, goal : str (a station name) or (n,) float joint angles, rad
    profile : "quintic" | "quintic-via" | "sextic-via" | "bspline"
    alpha : eq. 6.2's weight of time in [0, 1] (0: smoothest, 1: fastest)
    n_via : via-points of the B-spline (>= 1; the other profiles have 0 or 1)
    options : PlanOptions
    seed : int in [0, 2**32 - 1], the seed of the search; the same request gives the same
        plan, to the bit
    pareto : run NSGA-II on (time, jerk); the plan is the front's best under ``alpha``
    cell_id : the cell's identity in :meth:`key`; by default :func:`cell_identity` (its
        content). A caller that names cells otherwise (a batch: the hash of the cell file)
        passes its own, and :func:`request_key` gives the same key without the cell.
    constraints : sequence of :class:`~cloudtraj.planning.constraints.Constraint` — extra
        constraints, imposed in the search (columns of G after the library's own) and
        checked in the 1 ms verification; each needs a name of its own. They enter the
        key by :func:`constraint_identity`.

    Attributes
    ----------
    q_start, q_goal : (n,) float, rad, read-only — the resolved configurations (a station's
        IK solution, or the angles given).
    start_name, goal_name : str — the station's name, or ``"q=..."`` for joint angles.
    cell_name : str — the cell's name.

    Raises
    ------
    InputError
        One bad field, named: not a cell, not a PlanOptions, a seed that is not an
        integer in range, alpha outside [0, 1], an unknown profile, too few via-points,
        an unknown station, joint angles of the wrong shape, or the goal equal to the start.
    NoPlanError
        Nothing to plan: a station out of the robot's reach, joint angles outside the
        position bounds, or a start or goal in collision.

    Notes
    -----
    A request read back with a saved plan (:meth:`from_dict`) may have no cell
    (``cell is None``); it keeps its key and every field, and planning it again needs the
    cell (:meth:`from_dict` with ``cell=``).
    """

    cell: Workcell | None
    start: Endpoint
    goal: Endpoint
    _: KW_ONLY
    profile: str = "bspline"
    alpha: float = 0.5
    n_via: int = 4
    options: PlanOptions = field(default_factory=PlanOptions)
    seed: int = 0
    pareto: bool = False
    cell_id: str | None = field(default=None, repr=False)
    constraints: tuple[Constraint, ...] = ()
    q_start: Array = field(init=False, repr=False)
    q_goal: Array = field(init=False, repr=False)
    start_name: str = field(init=False)
    goal_name: str = field(init=False)
    cell_name: str = field(init=False, repr=False)
    #: the extra constraints' identities (:func:`constraint_identity`), as the key has them
    constraint_ids: tuple[str, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        cell = self.cell
        if cell is None or not all(
            hasattr(cell, a) for a in ("stations", "robot", "check", "station_q")
        ):
            raise InputError(
                "must be a Workcell (Workcell.demo(), Workcell.from_yaml(path))",
                field="cell",
                value=type(cell).__name__,
            )
        self._check_fields()
        self._check_constraints(cell)
        q0, s_name = self._endpoint(cell, self.start, "start")
        q1, g_name = self._endpoint(cell, self.goal, "goal")
        if np.array_equal(q0, q1):
            raise InputError(
                f"the goal is the start ({g_name}): a transfer needs two different configurations",
                field="goal",
                value=self.goal if isinstance(self.goal, str) else None,
            )
        ends = cell.check(np.stack([q0, q1]))
        for k, (role, name) in enumerate((("start", s_name), ("goal", g_name))):
            if ends.collision[k]:
                a, b = ends.pairs[k] or ("?", "?")
                raise NoPlanError(
                    f"the {role} '{name}' is in collision: {a} vs {b}, "
                    f"clearance {ends.clearance_m[k]:.3f} m"
                )
        self._set(q_start=_frozen(q0), q_goal=_frozen(q1), start_name=s_name, goal_name=g_name)
        self._set(cell_name=str(getattr(cell, "name", "")))

    def _set(self, **values: Any) -> None:
        for k, v in values.items():
            object.__setattr__(self, k, v)

    def _check_fields(self) -> None:
        """The checks that need no cell, normalising each field (alpha a float, ...)."""
        if not isinstance(self.options, PlanOptions):
            raise InputError(
                "must be a PlanOptions", field="options", value=type(self.options).__name__
            )
        seed = self.seed
        if (
            isinstance(seed, bool)
            or not isinstance(seed, int | np.integer)
            or not 0 <= seed <= MAX_SEED
        ):
            raise InputError(f"must be an integer in [0, {MAX_SEED}]", field="seed", value=seed)
        if not isinstance(self.pareto, bool | np.bool_):
            raise InputError("must be True or False", field="pareto", value=self.pareto)
        a = check_alpha(self.alpha)
        n = self.n_via
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise InputError("must be an integer >= 0", field="n_via", value=n)
        from cloudtraj.planning.problem import n_via_for

        n_via_for(self.profile, int(n))  # an unknown profile, or a B-spline without via-points
        self._set(seed=int(seed), pareto=bool(self.pareto), alpha=float(a), n_via=int(n))

    def _check_constraints(self, cell: Workcell) -> None:
        """The jerk limit's joint count and the extra constraints (see
        :func:`~cloudtraj.planning.constraints.check_extra`), before any search."""
        from cloudtraj.planning.constraints import Jerk, check_extra, search_names

        jl = self.options.jerk_limit
        if jl is not None:
            try:
                Jerk(jl).fit(cell.robot)
            except InputError as exc:
                raise InputError(exc.reason, field="options.jerk_limit", value=exc.value) from None
        extra = check_extra(self.constraints, cell.robot, search_names(jl))
        self._set(constraints=extra, constraint_ids=tuple(constraint_identity(c) for c in extra))

    def _endpoint(self, cell: Workcell, what: Any, role: str) -> tuple[Array, str]:
        """(q (n,) rad, name) of a start or goal; the request keeps its canonical form."""
        if isinstance(what, str):
            if what not in cell.stations:
                from cloudtraj._names import did_you_mean
                from cloudtraj.workcell.cell import station_list

                raise InputError(
                    f"no station named '{what}'{did_you_mean(what, cell.stations)}; the cell "
                    f"has {station_list(cell.stations)}",
                    field=role,
                    value=what,
                )
            if not cell.station_reachable(what):
                raise NoPlanError(f"the {role} station '{what}' is out of the robot's reach")
            return cell.station_q(what), what
        n = cell.robot.n_joints
        try:
            q = np.asarray(what, dtype=np.float64)
        except (TypeError, ValueError):
            q = np.full(0, np.nan)
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise InputError(
                f"must be a station name or {n} joint angles (rad)", field=role, value=what
            )
        if not cell.robot.within_bounds(q):
            raise NoPlanError(f"the {role} configuration is outside the joint position bounds")
        self._set(**{role: tuple(float(v) for v in q)})
        return q, _label(q)

    # ------------------------------------------------------------------ identity
    @property
    def identity(self) -> str:
        """The cell's identity in the key: ``cell_id`` when given, else
        :func:`cell_identity` of the cell (computed once)."""
        if self.cell_id is not None:
            return self.cell_id
        cached = self.__dict__.get("_identity")
        if cached is None:  # not a field: dataclasses.replace(cell=...) computes it anew
            cached = cell_identity(cast("Workcell", self.cell))
            self._set(_identity=cached)
        return str(cached)

    def key(self) -> str:
        """A stable key (hex SHA-256) of the request: the same fields on the same cell give
        the same key, in any process; a change of any field (or of the cell) another. See
        :func:`request_key`."""
        return request_key(
            cell_id=self.identity,
            start=self.start,
            goal=self.goal,
            profile=self.profile,
            alpha=self.alpha,
            n_via=self.n_via,
            seed=self.seed,
            pareto=self.pareto,
            options=self.options,
            constraints=self.constraint_ids,
        )

    def __eq__(self, other: object) -> bool:
        """Requests are equal when their keys are."""
        if not isinstance(other, PlanRequest):
            return NotImplemented
        return self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    # ------------------------------------------------------------------ records
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record of the request: every field, the resolved configurations
        (as exact ``repr`` floats), the cell's name and identity, and the key."""
        key = self.key()
        return {
            "cell": self.cell_name,
            "cell_id": self.identity,
            "start": _canonical(self.start),
            "goal": _canonical(self.goal),
            "start_name": self.start_name,
            "goal_name": self.goal_name,
            "q_start": [float(v) for v in self.q_start],
            "q_goal": [float(v) for v in self.q_goal],
            "profile": self.profile,
            "alpha": self.alpha,
            "n_via": self.n_via,
            "seed": self.seed,
            "pareto": self.pareto,
            "options": options_record(self.options),
            **({"constraints": list(self.constraint_ids)} if self.constraint_ids else {}),
            "key": key,
        }

    @classmethod
    def from_dict(
        cls, record: Mapping[str, Any], cell: Workcell | None = None, *, file: str | None = None
    ) -> PlanRequest:
        """The request of a record written by :meth:`to_dict`, without planning anything.

        The fields are checked as at construction, but the cell's are not re-derived: the
        configurations are the record's. With ``cell``, the request holds it, and it must
        be the cell of the record (the same :func:`cell_identity`).

        Raises
        ------
        InputError
            Naming ``file`` and the field: a missing or malformed field, or a ``cell``
            that is not the record's.
        """

        def need(name: str, kind: type | tuple[type, ...]) -> Any:
            v = record.get(name)
            # a JSON true is an int to isinstance: only a bool field takes one
            if not isinstance(v, kind) or isinstance(v, bool) is not (kind is bool):
                raise InputError("missing or malformed", file=file, field=f"request.{name}")
            return v

        def endpoint(name: str) -> Endpoint:
            v = record.get(name)
            if isinstance(v, str):
                return v
            if isinstance(v, list) and v and all(isinstance(x, int | float) for x in v):
                return tuple(float(x) for x in v)
            raise InputError("missing or malformed", file=file, field=f"request.{name}")

        def joints(name: str) -> Array:
            v = record.get(name)
            q = np.asarray(v if isinstance(v, list) else [], dtype=np.float64)
            if q.ndim != 1 or not len(q) or not np.all(np.isfinite(q)):
                raise InputError("missing or malformed", file=file, field=f"request.{name}")
            return _frozen(q)

        ids = record.get("constraints", [])
        if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
            raise InputError("malformed", file=file, field="request.constraints")
        opts = need("options", dict)
        known = {f.name for f in dataclasses.fields(PlanOptions)}
        for name in opts:
            if name not in known:
                raise InputError(
                    "unknown option (not a field of PlanOptions)",
                    file=file,
                    field=f"request.options.{name}",
                )
        try:
            options = options_from_record(opts)
        except TypeError as exc:
            raise InputError(str(exc), file=file, field="request.options") from None
        except InputError as exc:
            raise InputError(
                exc.reason, file=file, field=f"request.options.{exc.field}", value=exc.value
            ) from None
        obj = cls.__new__(cls)
        obj._set(
            cell=cell,
            start=endpoint("start"),
            goal=endpoint("goal"),
            profile=need("profile", str),
            alpha=need("alpha", (int, float)),
            n_via=need("n_via", int),
            options=options,
            seed=need("seed", int),
            pareto=need("pareto", bool),
            cell_id=need("cell_id", str),
            q_start=joints("q_start"),
            q_goal=joints("q_goal"),
            start_name=need("start_name", str),
            goal_name=need("goal_name", str),
            cell_name=need("cell", str),
            constraints=(),
            constraint_ids=tuple(ids),
        )
        try:
            obj._check_fields()
        except InputError as exc:
            raise InputError(
                exc.reason, file=file, field=f"request.{exc.field}", value=exc.value
            ) from None
        if cell is not None and cell_identity(cell) != obj.identity:
            raise InputError(
                f"the plan was made on another cell than the one given ({obj.cell_name!r}, "
                "or the same cell changed since)",
                file=file,
                field="cell",
            )
        return obj
