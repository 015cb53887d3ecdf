"""The result of a plan: a value of its request, status, trajectory, metrics, verification
and search; its JSON, its files (:meth:`PlanResult.save`, :meth:`PlanResult.load`).

``plan.json`` holds the summary that round 1 wrote (status, figures, via-points, ...) and,
since round 2, the request, the exact polynomial (breakpoints and coefficients as JSON
numbers, which are ``repr`` floats and so read back to the bit) and what the summary
cannot say exactly (non-finite figures, the Pareto front's candidates). ``trajectory.csv``
beside it is the trajectory sampled at the options' ``output_dt``.
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj._joint_csv import read_trajectory_csv, to_csv
from cloudtraj.errors import InputError
from cloudtraj.planning.request import PlanRequest
from cloudtraj.status import Status
from cloudtraj.trajectory.piecewise import PiecewisePolynomial, Samples

__all__ = [
    "PlanMetrics",
    "PlanResult",
    "PlanStatus",
    "PlanVerification",
    "SearchInfo",
    "read_plan_files",
    "read_plan_json",
]

Array = NDArray[np.float64]

PlanStatus = Status  # the name of round 1; one vocabulary now (cloudtraj.status)

#: The version of ``plan.json``: 2 adds the request and the exact polynomial.
PLAN_FORMAT = 2


def _clean(x: Any) -> Any:
    """JSON-ready values: arrays as lists, non-finite floats as null, enums as values."""
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, np.floating | float):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _exact(a: Any) -> Any:
    """Floats for JSON, exactly: finite ones as numbers (``repr``, which reads back to
    the bit), the others as the strings "nan", "inf", "-inf"."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0:
        v = float(arr)
        return v if math.isfinite(v) else repr(v)
    return [_exact(v) for v in arr]


def _float_of(v: Any, file: str, name: str) -> float:
    if isinstance(v, str) and v in ("nan", "inf", "-inf"):
        return float(v)
    if v is None:  # the summary writes a non-finite figure as null
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError("expected a number", file=file, field=name, value=v)
    return float(v)


def _array_of(v: Any, file: str, name: str) -> Array:
    """The float array of nested JSON lists (exact; "nan"/"inf" strings and null read)."""
    if isinstance(v, list):
        rows = [_array_of(x, file, name) for x in v]
        if not rows:
            return np.zeros(0)
        if len({r.shape for r in rows}) != 1:
            raise InputError("expected a rectangular array of numbers", file=file, field=name)
        return np.stack(rows)
    return np.asarray(_float_of(v, file, name))


# ---------------------------------------------------------------------------- the parts


def _readonly(a: Any) -> Array:
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class PlanMetrics:
    """The figures of a plan. Units: s, m, rad; ratios are peak / limit per joint.

    execution_time_s : float, s — the trajectory's duration.
    jerk_integral : float, rad²/s⁵ — the exact ∫ q⃛² dt summed over the joints.
    objective : float — eq. 6.2 of the two, weighted by the request's alpha.
    segment_times_s : (p + 1,) float, s — the intervals between via-points.
    via_points_q : (p, n) float, rad — the via-points' joint configurations.
    via_points_xyz : (p, 3) float, m — the lead point at each via-point (cell frame).
    tcp_path_length_m : float, m — the TCP's path length (on the 1 ms samples).
    min_clearance_m : float, m — the least clearance of the 1 ms verification.
    velocity_ratio, acceleration_ratio, torque_ratio : (n,) float — peak / limit (the
        torque's: the peak of the 1 ms samples' envelope,
        :func:`~cloudtraj.trajectory.envelope.sample_envelope`, a bound between them).

    Arrays are read-only.
    """

    execution_time_s: float
    jerk_integral: float
    objective: float
    segment_times_s: Array
    via_points_q: Array
    via_points_xyz: Array
    tcp_path_length_m: float
    min_clearance_m: float
    velocity_ratio: Array
    acceleration_ratio: Array
    torque_ratio: Array

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            object.__setattr__(
                self, f.name, _readonly(v) if isinstance(v, np.ndarray) else float(v)
            )

    def non_finite(self, names: tuple[str, ...] | None = None) -> list[str]:
        """The names of the figures (of ``names``, default all) that hold NaN or inf, in
        field order."""
        return [
            f.name
            for f in fields(self)
            if (names is None or f.name in names) and not np.all(np.isfinite(getattr(self, f.name)))
        ]


#: The figures that hold one number per joint.
_PER_JOINT = ("velocity_ratio", "acceleration_ratio", "torque_ratio")

#: The figures a feasible plan must have finite (else it fails closed).
_VERDICT_FIGURES = (
    "execution_time_s",
    "jerk_integral",
    "objective",
    "min_clearance_m",
    "velocity_ratio",
    "acceleration_ratio",
    "torque_ratio",
)


@dataclass(frozen=True)
class PlanVerification:
    """The dense (``options.verify_dt``, 1 ms) verification's verdict on the trajectory.

    feasible : bool — every limit holds, no collision, every via-point within reach.
    collision_free : bool — no collision at the verification's samples.
    violations : tuple of str — what fails, where and by how much (empty when feasible).
    """

    feasible: bool
    collision_free: bool
    violations: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class SearchInfo:
    """How the search went (diagnostics, apart from what the plan is).

    evaluations : int — candidates evaluated (the warm start's included).
    generations : int — generations run (fewer than asked when interrupted).
    wall_time_s : float, s — the plan's wall time.
    front : (M, 2) float or None — the Pareto front (time s, jerk), with ``pareto``.
    front_x : (M, n_var) float or None — the front's candidates.
    method : str — the search that ran: "local", "global", or "local, then global ..."
        where the local search found no feasible candidate ("" when not recorded).
    stop_reason : str — why the (last) search stopped: "stagnation", "converged",
        "evaluation budget", "time limit", "generations", "interrupted" ("" when not
        recorded).
    """

    evaluations: int
    generations: int
    wall_time_s: float
    front: Array | None = None
    front_x: Array | None = None
    method: str = ""
    stop_reason: str = ""


# ---------------------------------------------------------------------------- the result


@dataclass(frozen=True, eq=False)
class PlanResult:
    """One planned transfer: ``{request, status, message, trajectory, metrics,
    verification, search}``.

    ``trajectory`` is the joint-space profile (``sample(t)`` gives q, q', q'', q''').
    ``status`` is FEASIBLE only if the dense verification passed and the search was not
    interrupted; INFEASIBLE with ``verification.violations`` saying what fails;
    INTERRUPTED for the best candidate when Ctrl-C stopped the search. ``message`` says
    it for a human.

    Round 1's flat attributes stay, read-only, derived from the parts: ``feasible``,
    ``collision_free``, ``violations``, ``profile``, ``alpha``, ``start``, ``goal``,
    ``seed``, ``lead``, ``cell`` (the cell's name), ``output_dt``, each of
    :class:`PlanMetrics`' figures, and ``evaluations``, ``generations``,
    ``wall_time_s``, ``front``, ``front_x``.

    A value: nothing changes after construction. Fails closed: a FEASIBLE result whose
    time, jerk, objective, clearance or peak ratios hold NaN or inf is refused
    (:class:`~cloudtraj.errors.InputError`); :meth:`judged` builds the result that
    follows from the parts instead (INFEASIBLE, with one violation per such figure).
    """

    request: PlanRequest
    status: Status
    message: str
    trajectory: PiecewisePolynomial
    metrics: PlanMetrics
    verification: PlanVerification
    search: SearchInfo

    def __post_init__(self) -> None:
        status = self.status
        if not isinstance(status, Status) or not status.planned:
            raise InputError(
                "a plan result is feasible, infeasible or interrupted (nothing to plan "
                "raises NoPlanError)",
                field="status",
                value=getattr(status, "value", status),
            )
        if status is Status.FEASIBLE and not self.verification.feasible:
            raise InputError("a feasible result needs a feasible verification", field="status")
        # what plan.json reads back must agree with itself (read_plan_json checks these)
        viol = self.verification.violations
        if status is Status.FEASIBLE and viol:
            raise InputError("a feasible result lists no violation", field="verification")
        if status is Status.INFEASIBLE and not viol:
            raise InputError("an infeasible result names what fails", field="verification")
        if status is Status.INTERRUPTED and self.verification.feasible:
            raise InputError(
                "an interrupted result is not verified feasible (its search did not finish)",
                field="verification",
            )
        bad = self.metrics.non_finite(_VERDICT_FIGURES) if status is Status.FEASIBLE else []
        if bad:
            raise InputError(
                f"a feasible result needs finite figures; non-finite {', '.join(bad)} "
                "(PlanResult.judged makes it infeasible)",
                field="metrics",
            )

    @classmethod
    def judged(
        cls,
        request: PlanRequest,
        status: Status | str,
        message: str,
        trajectory: PiecewisePolynomial,
        metrics: PlanMetrics,
        verification: PlanVerification,
        search: SearchInfo,
    ) -> PlanResult:
        """The result of these parts, failing closed: asked FEASIBLE with a NaN or inf
        verdict figure, it is INFEASIBLE, its verification not feasible, one violation
        ``"non-finite <figure> (NaN or inf)"`` per such figure first."""
        st = Status(status)
        bad = metrics.non_finite(_VERDICT_FIGURES) if st is Status.FEASIBLE else []
        if bad:
            viol = tuple(f"non-finite {name} (NaN or inf)" for name in bad)
            viol += verification.violations
            verification = replace(verification, feasible=False, violations=viol)
            message = "not feasible: " + "; ".join(viol[:3])
            st = Status.INFEASIBLE
        return cls(request, st, message, trajectory, metrics, verification, search)

    # ------------------------------------------------------------------ round 1's names
    @property
    def feasible(self) -> bool:
        """True when the status is FEASIBLE."""
        return self.status is Status.FEASIBLE

    @property
    def collision_free(self) -> bool:
        return self.verification.collision_free

    @property
    def violations(self) -> list[str]:
        return list(self.verification.violations)

    @property
    def profile(self) -> str:
        return self.request.profile

    @property
    def alpha(self) -> float:
        return self.request.alpha

    @property
    def seed(self) -> int:
        return self.request.seed

    @property
    def start(self) -> str:
        """The start station's name, or ``"q=..."`` for joint angles."""
        return self.request.start_name

    @property
    def goal(self) -> str:
        return self.request.goal_name

    @property
    def cell(self) -> str:
        """The cell's name (the cell itself is ``request.cell``)."""
        return self.request.cell_name

    @property
    def lead(self) -> str:
        return self.request.options.lead

    @property
    def output_dt(self) -> float:
        return self.request.options.output_dt

    @property
    def execution_time_s(self) -> float:
        return self.metrics.execution_time_s

    @property
    def jerk_integral(self) -> float:
        return self.metrics.jerk_integral

    @property
    def objective(self) -> float:
        return self.metrics.objective

    @property
    def segment_times_s(self) -> Array:
        return self.metrics.segment_times_s

    @property
    def via_points_q(self) -> Array:
        return self.metrics.via_points_q

    @property
    def via_points_xyz(self) -> Array:
        return self.metrics.via_points_xyz

    @property
    def tcp_path_length_m(self) -> float:
        return self.metrics.tcp_path_length_m

    @property
    def min_clearance_m(self) -> float:
        return self.metrics.min_clearance_m

    @property
    def velocity_ratio(self) -> Array:
        return self.metrics.velocity_ratio

    @property
    def acceleration_ratio(self) -> Array:
        return self.metrics.acceleration_ratio

    @property
    def torque_ratio(self) -> Array:
        return self.metrics.torque_ratio

    @property
    def evaluations(self) -> int:
        return self.search.evaluations

    @property
    def generations(self) -> int:
        return self.search.generations

    @property
    def wall_time_s(self) -> float:
        return self.search.wall_time_s

    @property
    def front(self) -> Array | None:
        return self.search.front

    @property
    def front_x(self) -> Array | None:
        return self.search.front_x

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """The summary (round 1's fields): JSON-ready, non-finite figures as null."""
        d = {
            "status": self.status,
            "message": self.message,
            "cell": self.cell,
            "start": self.start,
            "goal": self.goal,
            "profile": self.profile,
            "alpha": self.alpha,
            "lead_point": self.lead,
            "execution_time_s": self.execution_time_s,
            "jerk_integral": self.jerk_integral,
            "objective": self.objective,
            "via_points_xyz": self.via_points_xyz,
            "via_points_q": self.via_points_q,
            "segment_times_s": self.segment_times_s,
            "peak_ratios": {
                "velocity": self.velocity_ratio,
                "acceleration": self.acceleration_ratio,
                "torque": self.torque_ratio,
            },
            "min_clearance_m": self.min_clearance_m,
            "collision_free": self.collision_free,
            "feasible": self.feasible,
            "violations": self.violations,
            "tcp_path_length_m": self.tcp_path_length_m,
            "evaluations": self.evaluations,
            "generations": self.generations,
            "search_method": self.search.method,
            "stop_reason": self.search.stop_reason,
            "wall_time_s": self.wall_time_s,
            "seed": self.seed,
        }
        if self.front is not None:
            d["pareto_front"] = [{"execution_time_s": t, "jerk_integral": j} for t, j in self.front]
        return _clean(d)  # type: ignore[no-any-return]

    def to_record(self) -> dict[str, Any]:
        """What ``plan.json`` holds: :meth:`to_dict`, and the request, the exact polynomial
        and what the summary cannot say exactly; :meth:`from_dict` reads it back."""
        d = self.to_dict()
        d["format"] = PLAN_FORMAT
        d["request"] = self.request.to_dict()
        d["verification"] = {"feasible": self.verification.feasible}
        traj = self.trajectory
        d["trajectory"] = {
            "kind": "piecewise-polynomial",
            "breaks": _exact(traj.breaks),
            "coeffs": _exact(traj.coeffs),
        }
        if self.front_x is not None:
            d["pareto_front_x"] = _exact(self.front_x)
        odd = {
            f.name: _exact(getattr(self.metrics, f.name))
            for f in fields(self.metrics)
            if f.name in self.metrics.non_finite()
        }
        if odd:
            d["non_finite"] = odd
        return d

    def to_json(self) -> str:
        """:meth:`to_dict` as indented JSON."""
        return json.dumps(self.to_dict(), indent=2)

    # ------------------------------------------------------------------ files
    def sampled(self, dt: float | None = None) -> tuple[Array, Samples]:
        """(t (K,) s, Samples) of the trajectory at step ``dt`` (default: ``output_dt``):
        K = ceil(T / dt) + 1 evenly spaced times from 0 to the duration T."""
        step = self.output_dt if dt is None else dt
        T = float(self.trajectory.duration)
        t = np.linspace(0.0, T, int(np.ceil(T / step)) + 1)
        return t, self.trajectory.sample(t)

    def save(
        self, directory: str | Path, *, extra: Mapping[str, Any] | None = None
    ) -> tuple[Path, Path]:
        """Write ``trajectory.csv`` then ``plan.json`` into ``directory`` (each atomically,
        so a ``plan.json`` there means both are complete).

        ``extra`` : further top-level fields of ``plan.json`` (a batch's key), JSON-ready;
        they must not reuse the result's own names.

        Returns
        -------
        (plan.json, trajectory.csv) paths.
        """
        record = self.to_record()
        clash = sorted(set(extra or {}) & set(record))
        if clash:
            raise InputError("names a field of the plan itself", field="extra", value=clash)
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        t, s = self.sampled()
        to_csv(out / "trajectory.csv", t, s.q, s.qd, s.qdd, s.qddd)
        text = json.dumps({**record, **(extra or {})}, indent=2, allow_nan=False)
        atomic_write_text(out / "plan.json", text + "\n")
        return out / "plan.json", out / "trajectory.csv"

    @classmethod
    def load(cls, path: str | Path, cell: Any = None) -> PlanResult:
        """Read a plan saved by :meth:`save`: a folder, or its ``plan.json``.

        The trajectory is the saved polynomial (it samples to the same bits), the
        figures those saved. With ``cell`` (the plan's own), ``request.cell`` is it;
        without, ``request.cell`` is None.

        Raises
        ------
        InputError
            As :func:`read_plan_json`; a plan.json written before plans kept their
            polynomial (``cloudtraj export`` still reads its trajectory.csv); a
            malformed request or polynomial; a ``cell`` that is not the plan's.
        """
        p = Path(path)
        file = p / "plan.json" if p.is_dir() else p
        return cls.from_dict(read_plan_json(file), cell, file=str(file))

    @classmethod
    def from_dict(
        cls, record: Mapping[str, Any], cell: Any = None, *, file: str | None = None
    ) -> PlanResult:
        """The result of a :meth:`to_record` (as ``plan.json`` holds it); see :meth:`load`."""
        where = file or "plan.json"
        if "trajectory" not in record or "request" not in record:
            raise InputError(
                "holds no polynomial (written before cloudtraj kept it): it cannot be "
                "loaded as a plan; 'cloudtraj export' still reads its trajectory.csv",
                file=file,
                field="trajectory",
            )
        req = record["request"]
        if not isinstance(req, Mapping):
            raise InputError("expected an object", file=file, field="request")
        request = PlanRequest.from_dict(req, cell, file=file)
        tr = record["trajectory"]
        if not isinstance(tr, Mapping):
            raise InputError("expected an object", file=file, field="trajectory")
        breaks = _array_of(tr.get("breaks"), where, "trajectory.breaks")
        coeffs = _array_of(tr.get("coeffs"), where, "trajectory.coeffs")
        try:
            traj = PiecewisePolynomial(breaks, coeffs)
        except InputError as exc:
            raise InputError(
                exc.reason, file=file, field=f"trajectory.{exc.field or 'coeffs'}"
            ) from None
        if traj.batch_shape != () or traj.n_joints != len(request.q_start):
            raise InputError(
                f"expected one trajectory of {len(request.q_start)} joints (as "
                f"request.q_start), got batch "
                f"{traj.batch_shape} of {traj.n_joints}",
                file=file,
                field="trajectory.coeffs",
            )
        _check_polynomial(traj, request, file)
        odd = record.get("non_finite") or {}
        if not isinstance(odd, Mapping):
            raise InputError("expected an object", file=file, field="non_finite")
        ratios = record.get("peak_ratios")
        if not isinstance(ratios, Mapping):
            raise InputError("expected an object", file=file, field="peak_ratios")
        n = len(request.q_start)
        shape = {"via_points_q": (-1, n), "via_points_xyz": (-1, 3)}
        source = {
            "velocity_ratio": ("peak_ratios.velocity", ratios.get("velocity")),
            "acceleration_ratio": ("peak_ratios.acceleration", ratios.get("acceleration")),
            "torque_ratio": ("peak_ratios.torque", ratios.get("torque")),
        }
        values: dict[str, Any] = {}
        for f in fields(PlanMetrics):
            name, raw = source.get(f.name, (f.name, record.get(f.name)))
            if f.name in odd:
                name, raw = f"non_finite.{f.name}", odd[f.name]
            if f.type in ("float", float):
                values[f.name] = _float_of(raw, where, name)
                continue
            if not isinstance(raw, list):
                raise InputError("expected a list of numbers", file=file, field=name)
            arr = _array_of(raw, where, name)
            if f.name in shape:
                width = shape[f.name][1]
                if arr.size and (arr.ndim != 2 or arr.shape[1] != width):
                    raise InputError(
                        f"expected rows of {width} numbers (one per "
                        f"{'joint' if f.name == 'via_points_q' else 'coordinate'}), got an "
                        f"array of shape {arr.shape}",
                        file=file,
                        field=name,
                    )
                arr = arr.reshape(shape[f.name])
            elif f.name in _PER_JOINT and arr.shape != (n,):
                raise InputError(
                    f"expected {n} numbers (one per joint), got shape {arr.shape}",
                    file=file,
                    field=name,
                )
            values[f.name] = arr
        metrics = PlanMetrics(**values)
        if metrics.execution_time_s != float(traj.duration):
            raise InputError(
                f"says {metrics.execution_time_s!r} s but the polynomial lasts "
                f"{float(traj.duration)!r} s",
                file=file,
                field="execution_time_s",
            )
        _check_via_points(metrics, traj, request, file)
        _check_copies(record, req, file)
        try:
            status = Status(str(record.get("status")))
        except ValueError:
            raise InputError(
                "expected feasible, infeasible or interrupted",
                file=file,
                field="status",
                value=record.get("status"),
            ) from None
        ver = record.get("verification")
        viol = record.get("violations")
        if (
            not isinstance(ver, Mapping)
            or not isinstance(ver.get("feasible"), bool)
            or not isinstance(record.get("collision_free"), bool)
            or not isinstance(viol, list)
            or not all(isinstance(v, str) for v in viol)
        ):
            raise InputError(
                "expected verification.feasible, collision_free and violations (strings)",
                file=file,
                field="verification",
            )
        verification = PlanVerification(ver["feasible"], record["collision_free"], tuple(viol))
        front = record.get("pareto_front")
        front_arr = None
        if front is not None:
            if not isinstance(front, list) or not all(isinstance(r, Mapping) for r in front):
                raise InputError("expected a list of objects", file=file, field="pareto_front")
            front_arr = _array_of(
                [[r.get("execution_time_s"), r.get("jerk_integral")] for r in front],
                where,
                "pareto_front",
            ).reshape(-1, 2)
        fx = record.get("pareto_front_x")
        search = SearchInfo(
            evaluations=_int_of(record.get("evaluations"), where, "evaluations"),
            generations=_int_of(record.get("generations"), where, "generations"),
            wall_time_s=_float_of(record.get("wall_time_s"), where, "wall_time_s"),
            front=front_arr,
            front_x=None if fx is None else _array_of(fx, where, "pareto_front_x"),
            method=_str_of(record.get("search_method", ""), where, "search_method"),
            stop_reason=_str_of(record.get("stop_reason", ""), where, "stop_reason"),
        )
        message = record.get("message")
        if not isinstance(message, str):
            raise InputError("expected a string", file=file, field="message")
        return cls.judged(request, status, message, traj, metrics, verification, search)


#: How far a saved polynomial may be from its request's ends, and from rest there (rad,
#: rad/s, rad/s²), and its pieces from one another where they join (rad, rad/s, rad/s²,
#: relative to 1 or the value's size). The planner's polynomials keep them to 1e-13.
END_TOL = 1e-6


def _piece_ends(traj: PiecewisePolynomial, nu: int) -> tuple[Array, Array]:
    """The ``nu``-th derivative of every piece at its start and at its end: two
    (S, n) arrays (rad/s^nu), from the coefficients (each piece in its local time)."""
    c = np.asarray(traj.coeffs, dtype=np.float64)
    h = np.diff(np.asarray(traj.breaks, dtype=np.float64))
    k = np.arange(c.shape[-1])
    fac = np.array([math.prod(range(kk - nu + 1, kk + 1)) if kk >= nu else 0 for kk in k])
    with np.errstate(all="ignore"):
        pw = np.where(k >= nu, h[:, None] ** np.maximum(k - nu, 0), 0.0)
        end = (c * fac * pw[:, None, :]).sum(-1)
    return c[..., nu] * math.factorial(nu), end


def _check_via_points(
    metrics: PlanMetrics, traj: PiecewisePolynomial, request: PlanRequest, file: str | None
) -> None:
    """The via-points and segment times agree with the profile and the polynomial: as many
    via-points as the profile has (quintic 0, quintic-via and sextic-via 1, bspline
    ``request.n_via``), one segment more than via-points, the segments summing to the
    duration, and each via-point on the polynomial at the end of its segment (within
    :data:`END_TOL` rad)."""
    from cloudtraj.planning.modes import Profile

    w = np.asarray(metrics.segment_times_s, dtype=np.float64)
    via = np.asarray(metrics.via_points_q, dtype=np.float64)
    xyz = np.asarray(metrics.via_points_xyz, dtype=np.float64)
    profile = Profile(request.profile)
    want = {Profile.QUINTIC: 0, Profile.BSPLINE: request.n_via}.get(profile, 1)
    if len(via) != want:
        raise InputError(
            f"holds {len(via)} via-point(s); a {profile.value} plan has {want}",
            file=file,
            field="via_points_q",
        )
    if len(xyz) != len(via):
        raise InputError(
            f"holds {len(xyz)} point(s) for {len(via)} via-point(s) in via_points_q",
            file=file,
            field="via_points_xyz",
        )
    if w.shape != (len(via) + 1,):
        raise InputError(
            f"holds {w.size} time(s) for {len(via)} via-point(s); expected {len(via) + 1}",
            file=file,
            field="segment_times_s",
        )
    total = float(traj.duration)
    if not math.isclose(float(w.sum()), total, rel_tol=1e-9, abs_tol=1e-12):
        raise InputError(
            f"sum to {float(w.sum())!r} s but the polynomial lasts {total!r} s",
            file=file,
            field="segment_times_s",
        )
    if len(via):
        q = traj.sample(np.cumsum(w)[:-1]).q
        gap = np.abs(q - via)
        k, j = np.unravel_index(int(np.argmax(gap)), gap.shape)
        if gap[k, j] > END_TOL:
            raise InputError(
                f"via-point {k} is {via[k, j]!r} rad at joint {j + 1}, but the polynomial "
                f"passes {float(q[k, j])!r} rad there (at t = {float(np.cumsum(w)[k]):.6g} s): "
                f"off by {float(gap[k, j]):.6g} rad (tolerance {END_TOL:g})",
                file=file,
                field=f"via_points_q[{k}][{j}]",
            )


#: the top-level fields that repeat the request's: (field, the request's key path)
_COPIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("start", ("start_name",)),
    ("goal", ("goal_name",)),
    ("cell", ("cell",)),
    ("profile", ("profile",)),
    ("alpha", ("alpha",)),
    ("lead_point", ("options", "lead")),
)


def _check_copies(record: Mapping[str, Any], req: Mapping[str, Any], file: str | None) -> None:
    """The top-level fields that repeat the request (start, goal, cell, profile, alpha,
    lead_point) say what it says: the request is what a command reads, so a hand-edited
    copy would print one plan and export another."""
    for name, path in _COPIES:
        want: Any = req
        for key in path:
            want = want.get(key) if isinstance(want, Mapping) else None
        got = record.get(name)
        if got != want or type(got) is not type(want):
            raise InputError(
                f"says {got!r} but request.{'.'.join(path)} says {want!r}",
                file=file,
                field=name,
            )


def _check_polynomial(traj: PiecewisePolynomial, request: PlanRequest, file: str | None) -> None:
    """A saved polynomial checked against itself and its request: it starts at
    ``request.q_start`` and ends at ``request.q_goal`` (within :data:`END_TOL` rad), at
    rest at both ends, and its pieces join with q, q' and q'' continuous.

    Raises
    ------
    InputError
        Naming the field (``trajectory.coeffs``, ``trajectory.breaks``), the joint, the
        gap and the tolerance.
    """
    what = ("q", "velocity", "acceleration")
    unit = ("rad", "rad/s", "rad/s²")
    for nu in range(3):
        first, last = _piece_ends(traj, nu)
        ends = {"start": (first[0], "request.q_start"), "end": (last[-1], "request.q_goal")}
        for side, (val, ref) in ends.items():
            want = np.asarray(
                getattr(request, ref.split(".")[1]) if nu == 0 else np.zeros_like(val)
            )
            with np.errstate(all="ignore"):
                gap = np.abs(val - want)
            bad = np.flatnonzero(~(gap <= END_TOL))
            if bad.size:
                j = int(bad[0])
                goal = f"{ref} ({float(want[j])!r} rad)" if nu == 0 else "rest (0)"
                raise InputError(
                    f"the polynomial's {what[nu]} at its {side} is {float(val[j])!r} {unit[nu]} "
                    f"at joint {j + 1}, not {goal}: off by {float(gap[j]):.6g} {unit[nu]} "
                    f"(tolerance {END_TOL:g}); the polynomial was edited or is not this plan's",
                    file=file,
                    field="trajectory.coeffs" if nu or side == "start" else "trajectory",
                )
        if first.shape[0] < 2:
            continue
        with np.errstate(all="ignore"):
            gap = np.abs(last[:-1] - first[1:])
            tol = END_TOL * np.maximum(1.0, np.abs(first[1:]))
        where = np.argwhere(~(gap <= tol))
        if where.size:
            s, j = (int(v) for v in where[0])
            raise InputError(
                f"pieces {s} and {s + 1} do not join: their {what[nu]} at joint {j + 1} differs "
                f"by {float(gap[s, j]):.6g} {unit[nu]} at t = {float(traj.breaks[s + 1])!r} s "
                f"(tolerance {END_TOL:g})",
                file=file,
                field=f"trajectory.coeffs[{s + 1}]",
            )


def _str_of(v: Any, file: str, name: str) -> str:
    if not isinstance(v, str):
        raise InputError("expected a string", file=file, field=name, value=v)
    return v


def _int_of(v: Any, file: str, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputError("expected an integer", file=file, field=name, value=v)
    return v


# ---------------------------------------------------------------------------- readers


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def read_plan_json(path: str | Path) -> dict[str, Any]:
    """Read and check a ``plan.json`` written by :meth:`PlanResult.save`.

    Returns
    -------
    dict — the plan's fields.

    Raises
    ------
    InputError
        Naming the file and the field: a missing or unreadable file, not JSON, NaN or
        Infinity anywhere, not an object, a missing or wrong ``profile``,
        ``execution_time_s`` or ``status``, any field against the schema
        (:class:`~cloudtraj.planning.plan_schema.PlanFile`: the format version, types,
        signs), or fields that disagree (``feasible`` and ``status``, ...).
    """
    p = Path(path)
    file = str(p)
    if not p.is_file():
        raise InputError("file not found", file=file)
    from cloudtraj._io import json_nesting
    from cloudtraj._limits import MAX_JSON_DEPTH

    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", file=file) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=file) from None
    deep = json_nesting(text, MAX_JSON_DEPTH)
    if deep is not None:
        raise InputError(
            f"nested more than {MAX_JSON_DEPTH} deep (at line {deep[0]}); a plan nests 5 deep",
            file=file,
            field=deep[1],
        )
    try:
        meta = json.loads(text, parse_constant=_no_constant)
    except ValueError as exc:  # JSONDecodeError is a ValueError
        raise InputError(f"not a valid plan JSON: {exc}", file=file) from None
    except RecursionError:  # pragma: no cover - the nesting is bounded above
        raise InputError("nested too deep", file=file) from None
    if not isinstance(meta, dict):
        raise InputError(
            f"expected a JSON object (as 'cloudtraj plan' writes), got {type(meta).__name__}",
            file=file,
        )
    if not isinstance(meta.get("profile"), str):
        raise InputError("expected the profile's name", file=file, field="profile")
    if meta.get("status") not in [s.value for s in Status if s.planned]:
        raise InputError(
            "expected feasible, infeasible or interrupted",
            file=file,
            field="status",
            value=meta.get("status"),
        )
    T = meta.get("execution_time_s")
    if isinstance(T, bool) or not isinstance(T, int | float) or not 0 < T < 1e6:
        raise InputError(
            "expected a positive duration in seconds", file=file, field="execution_time_s", value=T
        )
    from cloudtraj._io import validate_model
    from cloudtraj.planning.plan_schema import PlanFile, consistency_error

    checked = validate_model(PlanFile, meta, file=file)
    bad = consistency_error(checked)
    if bad is not None:
        shown = meta.get(bad[0].split(".")[0])
        value = None if isinstance(shown, dict | list) else shown
        raise InputError(bad[1], file=file, field=bad[0], value=value)
    return meta


def read_plan_files(path: str | Path) -> tuple[dict[str, Any], dict[str, Array]]:
    """Read and cross-check a ``plan.json`` and the ``trajectory.csv`` beside it.

    Returns
    -------
    meta : dict — :func:`read_plan_json`'s fields.
    blocks : dict — :func:`cloudtraj.report.export.read_trajectory_csv`'s ``t`` (K,) s,
        ``q`` (K, n) rad and the derivative blocks present; at least 2 rows, ending at the
        plan's ``execution_time_s``.

    Raises
    ------
    InputError
        As :func:`read_plan_json`, a missing or bad CSV, fewer than 2 rows, or a CSV that
        does not span the plan's duration.
    """
    meta = read_plan_json(path)
    csv_path = Path(path).parent / "trajectory.csv"
    if not csv_path.is_file():
        raise InputError("the plan's trajectory.csv is missing beside it", file=str(csv_path))
    data = read_trajectory_csv(csv_path)
    t = data["t"]
    if len(t) < 2:
        raise InputError(f"holds {len(t)} row; a trajectory needs at least 2", file=str(csv_path))
    T = float(meta["execution_time_s"])
    if abs(t[0]) > 1e-9 or abs(t[-1] - T) > 1e-6 * max(1.0, T):
        raise InputError(
            f"spans {t[0]:.6g}..{t[-1]:.6g} s but plan.json says execution_time_s {T:.6g}: "
            "the two files are not of the same plan",
            file=str(csv_path),
            field="t",
        )
    return meta, data
