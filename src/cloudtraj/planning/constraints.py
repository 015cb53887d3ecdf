"""The constraints of a transfer, one class each, shared by the search and the verification.

A :class:`Constraint` has a name, a unit, and two faces:

* :meth:`Constraint.search`: the batched, normalized violation the GA ranks by
  (pymoo's rule: g > 0 is violated), one column of
  :meth:`~cloudtraj.planning.problem.PlanProblem.evaluate`'s ``G``, from a
  :class:`SearchBatch` (a value with no reference to the problem: the decoded population
  and what its constraints share, exact derivative peaks, samples on each candidate's own
  grid of step ``dt``, TCP positions on them, each computed once on first use);
* :meth:`Constraint.verify`: the exact check of one trajectory on the dense (1 ms)
  samples of :func:`~cloudtraj.planning.verify.verify`, from a :class:`Sampled`, giving a
  :class:`Check` (the :class:`Violation` found, and the constraint's measure).

Each constraint owns its parameters (its limits, the robot whose dynamics it uses, the
cell whose bodies and margin it checks). So the search and the final check judge each
limit by the same object and cannot drift apart, and adding a constraint is adding one
class (as TOPP-RA's ``constraint`` package keeps one class per constraint behind a common
interface, each computing its own part from the shared path and grid), passed to
``plan(..., constraints=[...])``: its column follows the library's own, and
:func:`check_extra` refuses, before any search, an object that is not a constraint, one
whose parameters do not fit the robot, or a second constraint of the same name.

The search's constraints, in the order of ``G``'s columns (:func:`search_constraints`):

0. :class:`Reach`: 1 per via-point with no IK solution within the position bounds;
1. :class:`PositionBounds`: on samples, max over joints and time of the excess over the
   bound / span;
2. :class:`Velocity` (eq. 6.3): exact peak / limit - 1;  3. :class:`Acceleration` (eq.
   6.4), exact;  (:class:`Jerk`, exact, only when given a limit: off by default);
4. :class:`Torque` (eq. 6.5), on samples, through inverse dynamics with the tool and
   payload;
5. :class:`Collision` (eq. 6.6 and the precise phase, swept between samples; see
   :class:`~cloudtraj.planning.swept.SweptCollision`): the fraction of samples in contact
   plus the missing swept clearance / 0.05 m;
6. ... the extra constraints, in their order.

Verification fails closed: a NaN or inf in a quantity a constraint judges is a violation
of its own, ``"non-finite"``, that names the quantity and where it is
(:meth:`Sampled.non_finite`), never a silent pass (``nan > limit`` is False).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj.errors import InputError

if TYPE_CHECKING:
    from cloudtraj.planning.cell_protocol import PlanningCell
    from cloudtraj.planning.decoded import Decoded
    from cloudtraj.planning.swept import SweptCollision
    from cloudtraj.robot.model import Robot
    from cloudtraj.trajectory.piecewise import GridSamples, Peaks, PiecewisePolynomial

__all__ = [
    "ConstraintName",
    "Violation",
    "Check",
    "SearchBatch",
    "Sampled",
    "Constraint",
    "Reach",
    "PositionBounds",
    "Velocity",
    "Acceleration",
    "Jerk",
    "Torque",
    "Collision",
    "check_extra",
    "search_constraints",
    "search_names",
    "search_verdicts",
    "verification_constraints",
]

Array = NDArray[np.float64]


class ConstraintName(StrEnum):
    """What a constraint or a :class:`Violation` is about (its ``constraint`` field)."""

    REACH = "reach"
    POSITION = "position"
    VELOCITY = "velocity"
    ACCELERATION = "acceleration"
    JERK = "jerk"
    TORQUE = "torque"
    COLLISION = "collision"
    NON_FINITE = "non-finite"  #: a NaN or inf where a number is judged


@dataclass(frozen=True)
class Violation:
    """One failed constraint: what, where (time s, joint 1-based or pair), value and limit,
    in ``unit``."""

    constraint: str  #: a ConstraintName, or the name of a constraint from outside
    time_s: float
    where: str
    value: float
    limit: float
    unit: str = ""

    @property
    def ratio(self) -> float:
        return self.value / self.limit if self.limit else float("inf")

    @property
    def severity(self) -> float:
        """How far over its limit, relative to it (1 at the limit; inf for a non-finite
        value): what ranks violations worst first. A collision's is 1 + (margin -
        clearance) / margin."""
        if self.constraint == ConstraintName.NON_FINITE or not self.limit:
            return float("inf")
        if self.constraint == ConstraintName.COLLISION:  # a clearance below the margin
            return 1.0 + (self.limit - self.value) / self.limit
        return abs(self.value) / self.limit

    def message(self) -> str:
        if self.constraint == ConstraintName.NON_FINITE:
            at = "" if not np.isfinite(self.time_s) else f" at t = {self.time_s:.3f} s"
            return (
                f"non-finite {self.where}{at}: {self.value} (NaN or inf cannot be verified, "
                "so the plan is not feasible)"
            )
        if self.constraint == ConstraintName.COLLISION:
            return (
                f"collision at t = {self.time_s:.3f} s: {self.where}, clearance "
                f"{self.value:.4f} m < margin {self.limit:.4f} m"
            )
        unit = self.unit
        return (
            f"{self.constraint} at t = {self.time_s:.3f} s, {self.where}: |{self.value:.4g}| "
            f"{unit} exceeds {self.limit:.4g} {unit} ({100 * (self.ratio - 1):.2f} % over)"
        )


@dataclass(frozen=True)
class Check:
    """One constraint's verdict on dense samples.

    violations : the violations found (empty: it holds)
    measure : the constraint's figure, as its class says: for a joint limit the peak
        |value| / limit per joint (n,), NaN where unknown; for the position bounds the
        largest excess over them per joint (n,), rad (negative inside); for the collision
        the least clearance (), m, NaN where unknown
    """

    name: str
    violations: tuple[Violation, ...]
    measure: Array

    @property
    def passed(self) -> bool:
        return not self.violations


class SearchBatch:
    """A decoded population as its constraints' search violations see it: a value, with
    no reference back to the problem that decoded it.

    It declares what constraints may read: the decoded candidates (:attr:`decoded`,
    :attr:`traj`), the exact peaks of their derivatives (:meth:`peak`, all the orders the
    constraints ask for in one pass), their samples on each candidate's own grid of step
    :attr:`dt` (:attr:`samples`, so a candidate's values do not depend on the rest of the
    batch) and the TCP positions on them (:attr:`tcp`), each computed once on first use
    (the batches of :meth:`opened` share them); a ``near`` candidate, decoded; and which
    candidates the costly constraints test (:attr:`open`).

    Parameters
    ----------
    decoded : Decoded — the population (pop candidates)
    dt : float, s — the step of :attr:`samples`
    tcp_of : callable q (..., n) -> TCP positions (..., 3), m, cell frame
    near : Decoded of one candidate close to those of the batch, or None (see
        :meth:`PlanProblem.evaluate`); ``near_key`` identifies it (its bytes)
    peak_orders : the derivative orders of :meth:`peak`'s one pass
    """

    def __init__(
        self,
        decoded: Decoded,
        dt: float,
        tcp_of: Callable[[Array], Array],
        near: Decoded | None = None,
        near_key: bytes = b"",
        peak_orders: Sequence[int] = (1, 2),
    ) -> None:
        self.decoded = decoded
        self.dt = float(dt)
        self.near = near
        self.near_key = near_key
        self.pop = len(decoded.w)
        self._tcp_of = tcp_of
        self._open: NDArray[np.bool_] = np.ones(self.pop, dtype=bool)
        self._orders = tuple(sorted(set(peak_orders)))
        self._cache: dict[object, object] = {}

    @property
    def open(self) -> NDArray[np.bool_]:
        """(pop,) bool: the candidates the costly constraints test (all, unless
        :meth:`opened` said otherwise)."""
        return self._open

    def opened(self, open_: NDArray[np.bool_]) -> SearchBatch:
        """The same batch (sharing what it has computed) with ``open`` (pop,) bool."""
        other = copy.copy(self)
        other._open = np.asarray(open_, dtype=bool)
        return other

    @property
    def traj(self) -> PiecewisePolynomial:
        """The candidates' trajectories, batch (pop,)."""
        return self.decoded.traj

    def peak(self, nu: int) -> Array:
        """Exact ``max_t |q^(nu)|`` (pop, n), rad/s^nu
        (:meth:`PiecewisePolynomial.derivative_peaks`)."""
        key = ("peak", nu)
        if key not in self._cache:
            orders = self._orders if nu in self._orders else (nu,)
            for k, v in zip(orders, self.traj.derivative_peaks(orders), strict=True):
                self._cache["peak", k] = v
        out: Array = self._cache[key]  # type: ignore[assignment]
        return out

    @property
    def samples(self) -> GridSamples:
        """q, qd, qdd (sum K, n) of each candidate on its own grid of step <= dt."""
        if "samples" not in self._cache:
            self._cache["samples"] = self.traj.sample_grids(self.dt)
        out: GridSamples = self._cache["samples"]  # type: ignore[assignment]
        return out

    @property
    def tcp(self) -> Array:
        """TCP positions (sum K, 3), m, cell frame, on :attr:`samples`."""
        if "tcp" not in self._cache:
            self._cache["tcp"] = np.asarray(self._tcp_of(self.samples.q), dtype=np.float64)
        out: Array = self._cache["tcp"]  # type: ignore[assignment]
        return out

    def per_candidate_max(self, values: Array) -> Array:
        """The largest of per-sample ``values`` (sum K,) over each candidate's samples of
        :attr:`samples`: (pop,)."""
        out: Array = np.maximum.reduceat(values, self.samples.offsets[:-1])
        return out


class Sampled:
    """One trajectory's dense samples as its constraints' verification sees them.

    Parameters
    ----------
    cell : PlanningCell
    t : (K,) float, s
    q, qd, qdd : (K, n) float — rad, rad/s, rad/s²
    qddd : (K, n) float, rad/s³, or None (then taken from ``traj`` where needed)
    traj : the unbatched trajectory, or None — its exact :meth:`peaks` are checked too
    tol : relative (and, for positions, absolute) tolerance of every limit
    """

    def __init__(
        self,
        cell: PlanningCell,
        t: Array,
        q: Array,
        qd: Array,
        qdd: Array,
        qddd: Array | None = None,
        traj: PiecewisePolynomial | None = None,
        tol: float = 1e-9,
    ) -> None:
        self.cell = cell
        self.t, self.q, self.qd, self.qdd, self._qddd = t, q, qd, qdd, qddd
        self.traj = traj
        self.tol = tol

    @property
    def robot(self) -> Robot:
        return self.cell.robot

    @cached_property
    def qddd(self) -> Array:
        """Jerk samples (K, n), rad/s³: given, else the trajectory's at t."""
        if self._qddd is not None:
            return self._qddd
        if self.traj is None:
            raise InputError("the jerk constraint needs jerk samples or the trajectory")
        return np.asarray(self.traj(self.t, 3), dtype=np.float64)

    @cached_property
    def tcp(self) -> Array:
        """TCP positions (K, 3), m, cell frame, at the samples."""
        return np.asarray(self.cell.tcp_positions(self.q), dtype=np.float64)

    @cached_property
    def exact_peaks(self) -> Peaks | None:
        """The trajectory's exact :meth:`~PiecewisePolynomial.peaks`, once (None: no
        trajectory was given, only samples)."""
        return None if self.traj is None else self.traj.peaks()

    def time_at(self, k: int) -> float:
        return float(self.t[k]) if 0 <= k < self.t.size else float("nan")

    def non_finite(self, what: str, vals: Array, per_sample: bool = False) -> list[Violation]:
        """The first NaN/inf of ``vals`` as a ``"non-finite"`` violation (empty list if there
        is none): vals (K, n) per sample and joint, (K,) per sample (``per_sample``) or (n,)
        per joint; ``where`` names the quantity, the sample and joint, and how many more."""
        bad = ~np.isfinite(vals)
        if not bad.any():
            return []
        idx = np.unravel_index(int(np.argmax(bad)), vals.shape)
        v = float(vals[idx])
        if vals.ndim == 2:
            k, j = int(idx[0]), int(idx[1])
            where, tk = f"{what} (sample {k}, joint {j + 1})", self.time_at(k)
        elif per_sample:
            k = int(idx[0])
            where, tk = f"{what} (sample {k})", (float("nan") if what == "t" else self.time_at(k))
        else:
            where, tk = f"{what} (joint {int(idx[0]) + 1})", float("nan")
        count = int(bad.sum())
        if count > 1:
            where += f" and {count - 1} more"
        return [Violation(ConstraintName.NON_FINITE, tk, where, v, float("nan"))]

    def worst(
        self, name: str, unit: str, vals: Array, limit: Array
    ) -> tuple[Array, list[Violation]]:
        """Peak ``|vals| / limit`` per joint (n,) over samples (K, n), and the violation at
        the worst sample if it exceeds 1 + tol (or the non-finite one; the peak is then NaN
        where unknown)."""
        ratio = np.abs(vals) / limit
        bad = self.non_finite(f"{name} ratio", ratio)
        if bad:
            return np.max(ratio, axis=0), bad  # NaN where unknown: reported as such
        peak = ratio.max(axis=0)
        if peak.max() > 1.0 + self.tol:
            k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            v = Violation(
                name, float(self.t[k]), f"joint {j + 1}", float(abs(vals[k, j])),
                float(limit[j]), unit,
            )  # fmt: skip
            return peak, [v]
        return peak, []


class Constraint(ABC):
    """One constraint of a transfer (see the module): it owns its parameters (limits,
    margin, the bodies it judges), reads only the :class:`SearchBatch` or the
    :class:`Sampled` it is given, and returns its own column of G (:meth:`search`) and,
    separately, its exact check on the dense samples (:meth:`verify`).

    Class attributes: ``name`` (unique in a problem); ``unit`` of its values (in
    :class:`Violation`); ``prefilter``: exact and cheap, so that, with ``cheap_first``, a
    candidate that violates it spares the ``costly`` constraints (which then report a
    violation of 1 for it); ``costly``: tested only on the candidates that pass every
    prefilter; ``search_only``: judged by the search alone (its column at the plan's own
    candidate is the verdict, :meth:`search_message` its words; :class:`Reach`).
    """

    name: ClassVar[str]  #: a ConstraintName for the library's own; unique in a problem
    unit: ClassVar[str]
    prefilter: ClassVar[bool] = False
    costly: ClassVar[bool] = False
    search_only: ClassVar[bool] = False
    #: the derivative order whose exact peak the search uses, if any (see SearchBatch.peak)
    peak_order: ClassVar[int | None] = None

    @abstractmethod
    def search(self, batch: SearchBatch) -> Array:
        """Normalized violation (pop,) of each candidate: > 0 violated, <= 0 satisfied."""

    def search_outputs(self, batch: SearchBatch) -> tuple[Array, Mapping[str, Array]]:
        """:meth:`search`'s column (pop,) and the per-candidate figures (pop,) it yields on
        the way, by name (the collision's ``"clearance"``); by default none."""
        return self.search(batch), {}

    @abstractmethod
    def verify(self, s: Sampled) -> Check:
        """The exact check of one trajectory on its dense samples."""

    def search_message(self, value: float) -> str:
        """Words for a violated search-only verdict ``value`` (> 0)."""
        return f"{self.name}: violated by {value:.4g} in the search"

    def fit(self, robot: Robot) -> None:
        """Raise an :class:`~cloudtraj.errors.InputError` if the constraint's parameters do
        not fit ``robot`` (a limit per joint of another joint count, ...); called when a
        request is built, before any search. By default nothing to check."""
        return None

    def parameters(self) -> Mapping[str, object]:
        """What the constraint's judgement depends on, for the request's key (numbers,
        strings, arrays, and sequences or mappings of them). By default its attributes."""
        return dict(vars(self))

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


def _per_joint(limit: ArrayLike, field: str, unit: str) -> Array:
    """A limit per joint (n,) as a read-only float array, each > 0 (inf: unlimited)."""
    lim = np.array(limit, dtype=np.float64)
    if lim.ndim != 1 or np.any(lim <= 0):  # (a NaN limit is verified as non-finite)
        raise InputError(f"must be one number > 0 per joint ({unit})", field=field, value=limit)
    lim.flags.writeable = False
    return lim


def _fits(lim: Array, robot: Robot, field: str) -> None:
    n = robot.n_joints
    if lim.ndim == 1 and lim.shape != (n,):
        raise InputError(
            f"must be one number or {n} (one per joint)", field=field, value=lim.tolist()
        )


class Reach(Constraint):
    """Every via-point has an IK solution within the position bounds (search only).

    Search: the number of unreachable via-points (the decoding puts them on the straight
    joint-space line, so the candidate still has a trajectory). Verification: a sampled
    trajectory is a joint-space motion, reached by construction; nothing to check (the
    search's verdict on the plan's own candidate stands, :func:`search_verdicts`).
    """

    name = ConstraintName.REACH
    unit = "via-points"
    prefilter = True
    search_only = True

    def search(self, batch: SearchBatch) -> Array:
        out: Array = (~batch.decoded.reach_ok).sum(axis=1).astype(float)
        return out

    def verify(self, s: Sampled) -> Check:
        return Check(self.name, (), np.zeros(0))

    def search_message(self, value: float) -> str:
        return f"reach: {int(value)} via-point(s) out of reach"


class PositionBounds(Constraint):
    """Joint positions within [lower, upper] (rad or m); infinite bounds mean unbounded.

    Search: on the samples of each candidate's grid, the largest excess over a bound
    divided by the bound's span (negative inside). Verification: every sample within the
    bounds to ``tol``; the measure is each joint's largest excess, rad.

    Parameters
    ----------
    lower, upper : (n,) float — the bounds (a robot's ``limits.lower``, ``limits.upper``)
    """

    name = ConstraintName.POSITION
    unit = "rad"

    def __init__(self, lower: ArrayLike, upper: ArrayLike) -> None:
        lo, hi = np.array(lower, dtype=np.float64), np.array(upper, dtype=np.float64)
        if lo.ndim != 1 or lo.shape != hi.shape or np.any(lo > hi):
            raise InputError(
                "lower and upper must be (n,) bounds with lower <= upper", field="position"
            )
        lo.flags.writeable = hi.flags.writeable = False
        self.lower, self.upper = lo, hi

    @classmethod
    def of(cls, robot: Robot) -> PositionBounds:
        """The robot's position bounds."""
        return cls(robot.limits.lower, robot.limits.upper)

    def fit(self, robot: Robot) -> None:
        _fits(self.lower, robot, "position")

    def search(self, batch: SearchBatch) -> Array:
        from cloudtraj.planning._kernels import bound_excess

        s = batch.samples
        out = np.empty(batch.pop)
        bound_excess(s.q, self.lower, self.upper, s.offsets, out)
        return out

    def verify(self, s: Sampled) -> Check:
        q = s.q
        above = q - self.upper
        below = self.lower - q
        exc = np.maximum(above, below)
        # infinite bounds are legitimate (not limited); a NaN bound leaves the margin NaN
        viols = s.non_finite("position limit", np.where(np.isnan(exc), np.nan, 0.0))
        if not viols and exc.max() > s.tol:
            k, j = np.unravel_index(int(np.argmax(exc)), exc.shape)
            bound = self.upper[j] if above[k, j] > below[k, j] else self.lower[j]
            viols.append(
                Violation(
                    self.name,
                    float(s.t[k]),
                    f"joint {j + 1}",
                    float(q[k, j]),
                    float(bound),
                    self.unit,
                )  # fmt: skip
            )
        return Check(self.name, tuple(viols), exc.max(axis=0))

    def __repr__(self) -> str:
        return f"PositionBounds({self.lower.tolist()}, {self.upper.tolist()})"


class _DerivativeLimit(Constraint):
    """``|q_j^(order)| <= limit_j``: exact in the search (peak / limit - 1, from the
    polynomial's exact peaks); verified on the dense samples and, when the trajectory is
    given, on its exact peaks too. The measure is the peak ratio per joint (n,).

    Parameters
    ----------
    limit : (n,) float, > 0, in ``unit`` (inf: that joint unlimited)
    """

    peak_order: ClassVar[int]  # the derivative: 1 velocity, 2 acceleration, 3 jerk
    prefilter = True

    def __init__(self, limit: ArrayLike) -> None:
        self._limit = _per_joint(limit, str(self.name), self.unit)

    def limit(self, robot: Robot | None = None) -> Array:
        """The limit per joint (n,), in ``unit`` (``robot``: checked to fit it)."""
        if robot is not None:
            self.fit(robot)
        return self._limit

    def fit(self, robot: Robot) -> None:
        _fits(self._limit, robot, str(self.name))

    def parameters(self) -> Mapping[str, object]:
        return {"limit": self._limit}

    def search(self, batch: SearchBatch) -> Array:
        ratio: Array = np.max(batch.peak(self.peak_order) / self._limit, axis=-1)
        return ratio - 1.0

    def _samples(self, s: Sampled) -> Array:
        # (qddd only when asked for: it may have to be computed from the trajectory)
        return s.qd if self.peak_order == 1 else s.qdd if self.peak_order == 2 else s.qddd

    def _verify_limit(self, s: Sampled) -> Array:
        return self._limit

    def verify(self, s: Sampled) -> Check:
        L = self._verify_limit(s)
        ratio, viols = s.worst(self.name, self.unit, self._samples(s), L)
        pk = s.exact_peaks
        if pk is not None:
            field = ("qd", "qdd", "qddd")[self.peak_order - 1]
            peak = np.asarray(getattr(pk, field), dtype=np.float64)
            r = peak / L
            bad = s.non_finite(f"exact {self.name} peak ratio", r)
            if bad:
                viols += bad
            elif r.max() > 1 + s.tol and not any(v.constraint == self.name for v in viols):
                jj = int(np.argmax(r))
                viols.append(
                    Violation(
                        self.name,
                        float("nan"),
                        f"joint {jj + 1}",
                        float(r[jj] * L[jj]),
                        float(L[jj]),
                        self.unit,
                    )  # fmt: skip
                )
            ratio = np.maximum(ratio, r)  # propagates NaN: an unknown peak stays unknown
        return Check(self.name, tuple(viols), ratio)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._limit.tolist()})"


class Velocity(_DerivativeLimit):
    """Joint velocity limits (eq. 6.3), rad/s (a robot's: :meth:`of`)."""

    name = ConstraintName.VELOCITY
    unit = "rad/s"
    peak_order = 1

    @classmethod
    def of(cls, robot: Robot) -> Velocity:
        return cls(robot.limits.velocity)


class Acceleration(_DerivativeLimit):
    """Joint acceleration limits (eq. 6.4), rad/s² (a robot's: :meth:`of`)."""

    name = ConstraintName.ACCELERATION
    unit = "rad/s^2"
    peak_order = 2

    @classmethod
    def of(cls, robot: Robot) -> Acceleration:
        return cls(robot.limits.acceleration)


class Jerk(_DerivativeLimit):
    """Joint jerk limits, rad/s³ (optional: the robot models carry none, so it is imposed
    only when given a limit, ``PlanOptions.jerk_limit`` or ``PlanProblem(jerk_limit=)``).

    Parameters
    ----------
    limit : float or (n,) float, rad/s³, > 0 (inf: not limited)
    """

    name = ConstraintName.JERK
    unit = "rad/s^3"
    peak_order = 3

    def __init__(self, limit: ArrayLike) -> None:
        lim = np.array(limit, dtype=np.float64)
        if lim.ndim > 1 or not np.all(lim > 0):  # False for NaN too
            raise InputError(
                "must be a number or one number per joint, > 0 (rad/s^3)",
                field="jerk_limit",
                value=limit,
            )
        lim.flags.writeable = False
        self._limit = lim

    def fit(self, robot: Robot) -> None:
        _fits(self._limit, robot, "jerk_limit")

    def limit(self, robot: Robot | None = None) -> Array:
        if robot is None:
            return self._limit
        self.fit(robot)
        return np.broadcast_to(self._limit, (robot.n_joints,))

    def _verify_limit(self, s: Sampled) -> Array:
        return np.broadcast_to(self._limit, (s.q.shape[1],))

    def __repr__(self) -> str:
        return f"Jerk({self._limit.tolist()})"


class Torque(Constraint):
    """Joint torque limits (eq. 6.5), N m, through inverse dynamics with the tool and
    payload (eq. 6.1).

    Search: on each candidate's grid samples, peak |tau| / limit - 1. Verification: on
    the dense samples, their envelope, not the samples
    (:func:`~cloudtraj.trajectory.envelope.sample_envelope`: each sample raised by the
    torque's largest change between neighbouring samples, an upper bound of |tau|
    between the samples), so that a plan at its limit keeps it between the samples too;
    the same rule as :func:`~cloudtraj.trajectory.retime.retime`'s torque limits, and the
    one :func:`~cloudtraj.planning.optimize.torque_scale` times a plan to. The measure is
    the peak envelope ratio per joint (n,). The search keeps the raw samples: its grid is
    coarse (tens of ms), where the envelope's assumption on the torque's rate is not met
    and its margin (the largest change between grid samples) would steer the search to
    slower paths (the α = 1 demo plans 1-7 % slower) without making anything safe; the
    final timing and the verification are where the rule holds.

    Parameters
    ----------
    robot : Robot — its dynamics (with the tool's load as payload) and, by default, its
        torque limits
    limit : (n,) float, N m, optional — other limits than the robot's
    """

    name = ConstraintName.TORQUE
    unit = "N m"

    def __init__(self, robot: Robot, limit: ArrayLike | None = None) -> None:
        self.robot = robot
        self._limit = _per_joint(
            robot.limits.torque if limit is None else limit, "torque", self.unit
        )

    def fit(self, robot: Robot) -> None:
        _fits(self._limit, robot, "torque")

    def parameters(self) -> Mapping[str, object]:
        return {"robot": self.robot, "limit": self._limit}

    def torques(self, q: Array, qd: Array, qdd: Array) -> Array:
        """Joint torques (K, n), N m, of states (K, n) (eq. 6.1)."""
        return self.robot.inverse_dynamics(q, qd, qdd)

    def search(self, batch: SearchBatch) -> Array:
        from cloudtraj.planning._kernels import peak_ratios

        s = batch.samples
        out = np.empty(batch.pop)
        peak_ratios(self.torques(s.q, s.qd, s.qdd), self._limit, s.offsets, out)
        return out - 1.0

    def verify(self, s: Sampled) -> Check:
        from cloudtraj.trajectory.envelope import sample_envelope

        L = self._limit
        tau = self.torques(s.q, s.qd, s.qdd)
        viols = s.non_finite("torque", tau)
        if viols:
            ratio = np.max(np.abs(tau) / L, axis=0)  # NaN on the joints concerned
        else:
            ratio, viols = s.worst(self.name, self.unit, sample_envelope(tau), L)
        return Check(self.name, tuple(viols), ratio)


class Collision(Constraint):
    """Clear of the machines and of the robot itself by the cell's margin (eq. 6.6 and the
    precise phase), m.

    Search (costly): :class:`~cloudtraj.planning.swept.SweptCollision` on the path; a
    candidate spared by the prefilters gets 1, and with ``imposed=False`` every candidate
    gets -1 (the chapter's "original trajectory", planned blind to the machines); its
    :meth:`search_outputs` give the swept clearances too.
    Verification: exact clearances at every dense sample of the cell's bodies, whatever
    ``imposed``; where the cell can (``exact_clearance``, a
    :class:`~cloudtraj.workcell.cell.Workcell`), the samples of :func:`recheck_rows` (the
    tight ones, a spread, the least) are recomputed from the clouds with KD-trees,
    independently of the model's grids, and the smaller clearance is taken. The measure is
    the least clearance, m.

    Parameters
    ----------
    swept : SweptCollision, the search's test (None only with ``imposed=False``)
    imposed : bool — impose it in the search at all
    cell : PlanningCell — the cell whose bodies and margin the verification checks
        (default: the swept test's)
    """

    name = ConstraintName.COLLISION
    unit = "m clearance"
    costly = True

    def __init__(
        self,
        swept: SweptCollision | None,
        imposed: bool = True,
        cell: PlanningCell | None = None,
    ) -> None:
        if imposed and swept is None:
            raise InputError("an imposed collision constraint needs its swept test")
        if cell is None and swept is None:
            raise InputError("a collision constraint needs its cell (or its swept test)")
        self.swept = swept
        self.imposed = imposed
        self.cell: PlanningCell = cell if cell is not None else swept.cell  # type: ignore[union-attr]

    def parameters(self) -> Mapping[str, object]:
        return {"imposed": self.imposed}

    def search(self, batch: SearchBatch) -> Array:
        return self.search_outputs(batch)[0]

    def search_outputs(self, batch: SearchBatch) -> tuple[Array, Mapping[str, Array]]:
        clearance = np.full(batch.pop, np.nan)
        if not self.imposed or self.swept is None:
            return np.full(batch.pop, -1.0), {"clearance": clearance}
        g = np.ones(batch.pop)
        todo = batch.open
        if todo.any():
            d = batch.decoded
            sub = d.traj if todo.all() else d.traj[todo]
            # (point distances only: the boxes of eq. 6.6 alone decide by another rule)
            near = None
            if batch.near is not None and self.swept.precise:
                near = self.swept.near_samples(batch.near_key, batch.near)
            clearance[todo], g[todo] = self.swept.evaluate(d.q_via[todo], sub, near)
        return g, {"clearance": clearance}

    def verify(self, s: Sampled) -> Check:
        rep = self.cell.check(s.q, precise=True)
        clear = np.asarray(rep.clearance_m, dtype=np.float64).copy()
        viols = s.non_finite("clearance", clear.reshape(-1), per_sample=True)
        collision = np.asarray(rep.collision, dtype=bool).copy()
        pairs = list(rep.pairs)
        exact = getattr(self.cell, "exact_clearance", None)
        if exact is not None and len(clear) and np.all(np.isfinite(clear)):
            # a second opinion from the clouds themselves (KD-trees), not the model's grids
            rows = recheck_rows(clear, float(self.cell.margin))
            ref = np.asarray(exact(s.q[rows], clear[rows]), dtype=np.float64)
            lower = ref < clear[rows]
            clear[rows] = np.minimum(clear[rows], ref)
            for r in rows[lower & (ref < self.cell.margin)]:
                if not collision[r]:
                    collision[r] = True
                    pairs[r] = ("(exact check)", "a machine or the robot itself")
        if collision.any():
            # the worst contact (least clearance), not the first
            kc = int(np.argmin(np.where(collision, clear, np.inf)))
            a, b = pairs[kc] or ("?", "?")
            viols.append(
                Violation(
                    self.name,
                    float(s.t[kc]),
                    f"{a} vs {b}",
                    float(clear[kc]),
                    float(self.cell.margin),
                    self.unit,
                )  # fmt: skip
            )
        least = np.float64(np.nan) if not np.all(np.isfinite(clear)) else clear.min()
        return Check(self.name, tuple(viols), np.asarray(least, dtype=np.float64))

    def __repr__(self) -> str:
        return f"Collision(imposed={self.imposed})"


#: The samples a verification rechecks from the clouds: the tight ones (clearance within
#: this band of the margin, m), at most RECHECK_TIGHT of them evenly spread, and at most
#: RECHECK_SPREAD more spread over the whole motion; the least clearance always.
RECHECK_BAND = 0.05
RECHECK_TIGHT, RECHECK_SPREAD = 48, 32


def recheck_rows(clear: Array, margin: float) -> NDArray[np.int64]:
    """The sample indices (sorted, unique) :class:`Collision`'s verification recomputes
    from the clouds, given the model's clearances (K,) m and the margin, m."""
    k = len(clear)
    tight = np.flatnonzero(clear < margin + RECHECK_BAND)
    if len(tight) > RECHECK_TIGHT:
        tight = tight[np.linspace(0, len(tight) - 1, RECHECK_TIGHT).astype(np.int64)]
    spread = np.linspace(0, k - 1, min(RECHECK_SPREAD, k)).astype(np.int64)
    return np.unique(np.concatenate([tight, spread, [int(np.argmin(clear))]])).astype(np.int64)


def search_constraints(
    collision: Collision,
    jerk_limit: ArrayLike | None = None,
    extra: Sequence[Constraint] = (),
) -> list[Constraint]:
    """The search's constraints in the order of ``G``'s columns (see the module): reach,
    position, velocity, acceleration, jerk (only with a ``jerk_limit``), torque, collision
    (the robot's limits: the collision test's cell's robot), then the ``extra`` ones, in
    their order."""
    robot = collision.cell.robot
    jerk: list[Constraint] = [] if jerk_limit is None else [Jerk(jerk_limit)]
    own = [
        Reach(), PositionBounds.of(robot), Velocity.of(robot), Acceleration.of(robot), *jerk,
        Torque(robot), collision,
    ]  # fmt: skip
    return [*own, *extra]


def search_names(jerk_limit: object = None) -> tuple[str, ...]:
    """The names of :func:`search_constraints`' own constraints (without extras)."""
    jerk = () if jerk_limit is None else (ConstraintName.JERK,)
    return (
        ConstraintName.REACH, ConstraintName.POSITION, ConstraintName.VELOCITY,
        ConstraintName.ACCELERATION, *jerk, ConstraintName.TORQUE, ConstraintName.COLLISION,
    )  # fmt: skip


def check_extra(
    extra: Sequence[object], robot: Robot, taken: Sequence[str], field: str = "constraints"
) -> tuple[Constraint, ...]:
    """The extra constraints of a plan, checked: each a :class:`Constraint` (an unknown one
    is refused), fitting ``robot`` (:meth:`Constraint.fit`), and each name unique among
    them and the ``taken`` names (the problem's own constraints).

    Raises
    ------
    InputError
        Naming ``field[i]``: not a Constraint, parameters that do not fit the robot, or a
        name already taken.
    """
    if isinstance(extra, str | bytes) or not isinstance(extra, Sequence):
        raise InputError(
            "must be a sequence of Constraint objects", field=field, value=type(extra).__name__
        )
    seen = list(taken)
    for i, c in enumerate(extra):
        where = f"{field}[{i}]"
        if not isinstance(c, Constraint):
            raise InputError(
                "unknown constraint: expected a Constraint object "
                "(cloudtraj.planning.constraints.Constraint, with search() and verify())",
                field=where,
                value=c if isinstance(c, str | int | float) else type(c).__name__,
            )
        name = getattr(c, "name", None)
        if not isinstance(name, str) or not name:
            raise InputError("a constraint needs a name (a non-empty str)", field=where)
        if name in seen:
            raise InputError(
                f"two constraints named '{name}': each constraint of a plan needs its own "
                f"name (taken: {', '.join(map(str, seen))})",
                field=where,
                value=name,
            )
        try:
            c.fit(robot)
        except InputError as exc:
            raise InputError(
                f"{type(c).__name__}: {exc.reason}", field=f"{where}.{exc.field or 'parameters'}",
                value=exc.value,
            ) from None  # fmt: skip
        seen.append(name)
    return tuple(extra)  # type: ignore[arg-type]  # each checked above


def verification_constraints(
    cell: PlanningCell, jerk_limit: ArrayLike | None = None
) -> list[Constraint]:
    """The constraints :func:`~cloudtraj.planning.verify.verify` checks by default on
    ``cell``: position, velocity, acceleration, (jerk with a limit), torque and collision."""
    robot = cell.robot
    jerk: list[Constraint] = [] if jerk_limit is None else [Jerk(jerk_limit)]
    return [
        PositionBounds.of(robot), Velocity.of(robot), Acceleration.of(robot), *jerk,
        Torque(robot), Collision(None, imposed=False, cell=cell),
    ]  # fmt: skip


def search_verdicts(constraints: Sequence[Constraint], g: Array) -> list[str]:
    """The violations of the search-only constraints (:attr:`Constraint.search_only`,
    reach) at one candidate, from its row ``g`` (n_constr,) of G (the columns in the order
    of ``constraints``): the words of each violated one."""
    return [
        c.search_message(float(v))
        for c, v in zip(constraints, g, strict=True)
        if c.search_only and v > 0
    ]
