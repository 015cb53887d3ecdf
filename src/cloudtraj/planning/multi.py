"""Coordinated planning of several robots in one cell: ``plan_cell``.

Each robot has one transfer (a :class:`Task`). The robots are planned **jointly**: the
decision vector is every robot's own vector (its via-points and intervals, as
:class:`~cloudtraj.planning.problem.PlanProblem` decodes them) followed by one start delay
per robot, and the search imposes every robot's own constraints (reach, limits, torque,
machines and self-collision, by path) plus one more: **robot against robot at the same
instant**.

A robot that waits holds its start configuration for its delay: waiting is part of its plan
and of the cycle time. The objective is eq. 6.2 with the cell's makespan for the time,
``alpha * N * makespan + (1 - alpha) * sum of every robot's jerk integral`` (``N`` the
joints of all robots, so that one robot gives eq. 6.2 itself).

Robot-robot collision is decided on a common clock. Each candidate's makespan is sampled
at ``cross_dt`` or finer; between consecutive samples every pair's relative motion is
bounded by :meth:`~cloudtraj.geometry.collision.CollisionModel.pair_steps`, and each sample
is checked with half the larger of its two steps as sweep, so that the motion between
samples is covered (as the single-robot search does along its path). The final check does
the same at ``verify_dt`` (1 ms), with exact distances.

The search:

1. every robot alone, by :func:`~cloudtraj.planning.api.plan` (machines and itself);
2. the robots together with the delays given: if no two collide, that is the plan's seed;
3. a delay search on those paths: per ordering of the robots, the least delays (a grid of
   ``delay_step``) that clear every robot-robot pair; the best is a second seed;
4. the genetic search of the joint vector (via-points, intervals and delays) from those
   seeds, then the dense verification of every robot and of every pair of robots.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._capped import clearance_text
from cloudtraj._names import did_you_mean
from cloudtraj.errors import InputError
from cloudtraj.planning.api import plan, problems_for
from cloudtraj.planning.constraints import search_verdicts
from cloudtraj.planning.parallel import usable_processes
from cloudtraj.planning.problem import PlanProblem
from cloudtraj.planning.request import PlanOptions
from cloudtraj.planning.result import PlanResult
from cloudtraj.planning.verify import Verification, verify_profile
from cloudtraj.status import Status
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.workcell.multi import MultiCell

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

__all__ = ["CellPlan", "RobotPlan", "Task", "plan_cell", "FAST_OPTIONS"]

#: The search settings ``plan_cell`` uses by default: a smaller GA than a single plan's,
#: since the joint search refines the robots' plans again.
FAST_OPTIONS = PlanOptions(pop_size=16, generations=15, refine_iterations=30)


@dataclass(frozen=True)
class Task:
    """One robot's transfer: from ``start`` to ``goal`` (station names of that robot, or
    (n,) joint angles, rad), not before ``delay_s`` (s) after the cell's start. With
    ``fixed_delay`` the delay is kept as given; otherwise the planner may add waiting."""

    robot: str
    start: Any
    goal: Any
    delay_s: float = 0.0
    fixed_delay: bool = False


@dataclass(frozen=True)
class RobotPlan:
    """One robot's part of a :class:`CellPlan`.

    ``trajectory`` is its motion (starting at its own t = 0); it waits ``delay_s`` s at its
    start first, so in cell time it moves during ``[delay_s, delay_s + execution_time_s]``
    and holds its goal after. ``verification`` is the dense check of the robot alone
    (limits, torque, machines, itself).
    """

    robot: str
    start: str
    goal: str
    delay_s: float
    execution_time_s: float
    jerk_integral: float
    trajectory: PiecewisePolynomial
    verification: Verification
    alone: PlanResult

    @property
    def end_s(self) -> float:
        """When it reaches its goal, cell time (s)."""
        return self.delay_s + self.execution_time_s

    def sample(self, t: Any) -> Any:
        """Its state at cell times ``t`` (K,) s: ``Samples`` of (K, n) (waits included)."""
        return self.trajectory.sample(np.asarray(t, dtype=float) - self.delay_s)


@dataclass(frozen=True)
class CellPlan:
    """A coordinated plan of several robots. Units: s, rad, m.

    status : FEASIBLE only if every robot's dense verification passes and no two robots come
        closer than the margin at any 1 ms sample, swept over the motion between samples.
    makespan_s : when the last robot arrives (the cell's cycle time of these transfers).
    cross_clearance_m : the least robot-robot clearance at the verification's 1 ms
        samples, exact up to the cross model's ``max_distance`` (0.25 m by default),
        which it does not exceed (:func:`sampled_clearance`); ``cross_time_s`` is when.
    cross_swept_clearance_m : the verdict's swept clearance, a lower bound of the motion
        between the samples (the feasibility check's figure: < margin is a collision).
    independent_collides : whether the robots, each planned alone and started at their
        tasks' delays, would collide with each other.
    """

    status: Status
    message: str
    alpha: float
    makespan_s: float
    jerk_integral: float
    objective: float
    robots: tuple[RobotPlan, ...]
    cross_clearance_m: float
    cross_swept_clearance_m: float
    cross_pair: tuple[str, str] | None
    cross_time_s: float
    independent_collides: bool
    independent_cross_clearance_m: float
    violations: tuple[str, ...]
    evaluations: int
    wall_time_s: float
    seed: int
    cell: str = ""
    timings: dict[str, float] = field(default_factory=dict)
    #: candidates the joint search evaluated (robot-robot checks included)
    joint_evaluations: int = 0
    #: the cap of the robot-robot distance query (the cross model's max_distance, m):
    #: ``cross_clearance_m`` at it means at least that much
    cross_cap_m: float = float("inf")

    @property
    def feasible(self) -> bool:
        return self.status is Status.FEASIBLE

    def robot(self, name: str) -> RobotPlan:
        for r in self.robots:
            if r.robot == name:
                return r
        raise InputError(f"no robot named '{name}' in this plan", field="robot", value=name)

    def as_cycle(self) -> Any:
        """The plan as a :class:`~cloudtraj.planning.multi_cycle.CellCycle` of one leg per
        robot (its wait before it), for the outputs shared with cycles."""
        from cloudtraj.planning.multi_cycle import CellCycle, Leg

        legs = tuple(
            sorted(
                (
                    Leg(
                        robot=r.robot,
                        index=0,
                        start=r.start,
                        goal=r.goal,
                        start_s=r.delay_s,
                        wait_s=r.delay_s,
                        wait_reason="gives way to another robot" if r.delay_s > 0 else "",
                        execution_time_s=r.execution_time_s,
                        jerk_integral=r.jerk_integral,
                        trajectory=r.trajectory,
                        result=r.alone,
                    )
                    for r in self.robots
                ),
                key=lambda g: (g.start_s, g.robot),
            )
        )
        return CellCycle(
            status=self.status,
            message=self.message,
            cycle_time_s=self.makespan_s,
            jerk_integral=self.jerk_integral,
            legs=legs,
            cross_clearance_m=self.cross_clearance_m,
            cross_time_s=self.cross_time_s,
            cross_swept_clearance_m=self.cross_swept_clearance_m,
            violations=self.violations,
            rounds=0,
            wall_time_s=self.wall_time_s,
            seed=self.seed,
            cell=self.cell,
            cross_cap_m=self.cross_cap_m,
        )

    def to_dict(self) -> dict[str, Any]:
        """A JSON record: that of :meth:`as_cycle` (kind ``cell_plan``), with the objective
        and the robots' clearance when each is planned alone."""
        d: dict[str, Any] = self.as_cycle().to_dict()
        d.update(
            kind="cell_plan",
            objective=self.objective,
            alpha=self.alpha,
            independent_collides=self.independent_collides,
            independent_robot_robot_clearance_m=float(self.independent_cross_clearance_m),
            robot_robot_swept_clearance_m=float(self.cross_swept_clearance_m),
        )
        return d

    def sample(self, dt: float = 0.01) -> tuple[Array, dict[str, Array]]:
        """Cell times (K,) from 0 to the makespan and each robot's q (K, n) rad at them."""
        K = max(int(np.ceil(self.makespan_s / dt)) + 1, 2)
        t = np.linspace(0.0, self.makespan_s, K)
        return t, {r.robot: r.sample(t).q for r in self.robots}

    def summary(self) -> str:
        lines = [
            f"{self.status.value}: makespan {self.makespan_s:.3f} s, jerk {self.jerk_integral:.4g}"
            f" rad^2/s^5, robot-robot clearance "
            f"{clearance_text(self.cross_clearance_m, self.cross_cap_m, 3)}",
        ]
        for r in self.robots:
            lines.append(
                f"  {r.robot}: {r.start} -> {r.goal}, waits {r.delay_s:.3f} s, moves "
                f"{r.execution_time_s:.3f} s, jerk {r.jerk_integral:.4g}"
            )
        return "\n".join(lines + [f"  violation: {v}" for v in self.violations[:5]])


# ----------------------------------------------------------------------------- problem
class JointProblem:
    """The joint search problem: every robot's decision vector, then one delay per robot.

    It has the interface :func:`~cloudtraj.planning.optimize.genetic_search` uses
    (``n_var``, ``n_constr``, ``xl``, ``xu``, ``evaluate``, ``seeds``, ``objective``).
    ``G`` holds every robot's own columns (its ``constraint_names``, robot after robot) and last
    the robot-robot column: ``max(0, margin - least swept clearance)`` plus the fraction of
    samples in collision (so that a search sees both the depth and the extent).
    """

    def __init__(
        self,
        cell: MultiCell,
        problems: Sequence[PlanProblem],
        robots: Sequence[str],
        delay_bounds: Array,
        *,
        alpha: float,
        cross_dt: float,
    ) -> None:
        self.cell = cell
        self.problems = list(problems)
        self.robots = list(robots)
        self.arms = [cell.arm(r) for r in robots]
        self.m = len(problems)
        self.alpha = float(alpha)
        self.cross_dt = float(cross_dt)
        self.n = sum(p.n for p in problems)
        self.cuts = np.cumsum([0] + [p.n_var for p in problems])
        db = np.asarray(delay_bounds, dtype=float).reshape(self.m, 2)
        self.xl = np.concatenate([*(p.xl for p in problems), db[:, 0]])
        self.xu = np.concatenate([*(p.xu for p in problems), db[:, 1]])
        self.n_var = self.xl.size
        #: each robot's first column in G (its own constraints, then the next robot's)
        self.g_cuts = np.cumsum([0] + [p.n_constr for p in problems])
        self.n_constr = int(self.g_cuts[-1]) + 1
        self.evaluations = 0
        self.extra_seeds = np.zeros((0, self.n_var))
        # the cross model's columns of the task robots (in the order of the cell's arms)
        order = {r: i for i, r in enumerate(cell.robot_names)}
        if sorted(order[r] for r in robots) != list(range(len(cell.robot_names))):
            raise InputError(
                "plan_cell needs one task for every robot of the cell "
                f"({', '.join(cell.robot_names)})",
                field="tasks",
            )
        self._order = [robots.index(r) for r in cell.robot_names]

    def split(self, X: Array) -> tuple[list[Array], Array]:
        """Per robot its (pop, n_var_i) block, and the delays (pop, m)."""
        X = np.atleast_2d(X)
        return [X[:, a:b] for a, b in itertools.pairwise(self.cuts)], X[:, self.cuts[-1] :]

    def objective(self, time: Array, jerk: Array) -> Array:
        """Eq. 6.2 over the cell: alpha N makespan + (1 - alpha) summed jerk."""
        return self.alpha * self.n * time + (1.0 - self.alpha) * jerk

    def trajectories(self, X: Array) -> list[PiecewisePolynomial]:
        parts, _ = self.split(X)
        return [p.decode(x).traj for p, x in zip(self.problems, parts, strict=True)]

    def cross(
        self, trajs: Sequence[PiecewisePolynomial], delays: Array, dt: float, exact: bool = False
    ) -> dict[str, Array]:
        """:func:`cross_check` of candidates: ``trajs`` and ``delays`` (pop, m) in task order."""
        order = self._order
        return cross_check(self.cell, [trajs[j] for j in order], delays[:, order], dt, exact)

    def evaluate(self, X: Array) -> dict[str, Array]:
        """F (pop,), G (pop, 6 m + 1), ``time`` (makespan) and ``jerk`` (summed), for X."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        self.evaluations += len(X)
        parts, delays = self.split(X)
        G = np.zeros((len(X), self.n_constr))
        jerk = np.zeros(len(X))
        trajs = []
        for i, (p, x) in enumerate(zip(self.problems, parts, strict=True)):
            r = p.evaluate(x)
            G[:, self.g_cuts[i] : self.g_cuts[i + 1]] = r["G"]
            jerk += r["jerk"]
            trajs.append(p.decode(x).traj)
        c = self.cross(trajs, delays, self.cross_dt)
        margin = self.cell.margin
        G[:, -1] = np.maximum(margin - c["clearance"], 0.0) + c["fraction"]
        return {
            "F": self.objective(c["makespan"], jerk),
            "G": G,
            "time": c["makespan"],
            "jerk": jerk,
            "clearance": c["clearance"],
        }

    def seeds(self) -> Array:
        return np.clip(self.extra_seeds, self.xl, self.xu)


def cross_check(
    cell: MultiCell,
    trajs: Sequence[PiecewisePolynomial],
    delays: Any,
    dt: float,
    exact: bool = False,
) -> dict[str, Array]:
    """Robot-robot check of timed motions on a common clock, sound between samples.

    Parameters
    ----------
    cell : MultiCell
    trajs : one trajectory per robot, in ``cell.robot_names`` order, each batched (pop,) or
        single (the same for every candidate)
    delays : (pop, m) float, s — each robot waits this long at its start before moving
    dt : s — the largest sample step; each candidate's makespan is sampled evenly
    exact : clearances exact below the margin too (else a colliding sample's is a bound)

    Returns
    -------
    dict of (pop,) arrays: ``makespan`` (s), ``clearance`` the least swept clearance (m,
    every robot-robot pair, sweeps from :meth:`MultiCell.cross_sweeps`: a bound of the
    motion between samples; < margin is a collision), ``fraction`` of samples in collision,
    ``time`` of the least clearance (s), and ``pair`` (pop, 2) its body and target codes
    (as ``CollisionReport.pair``).
    """
    D = np.atleast_2d(np.asarray(delays, dtype=np.float64))
    pop = len(D)
    if D.shape[1] != len(cell.arms) or len(trajs) != len(cell.arms):
        raise InputError(
            f"give one trajectory and one delay per robot ({len(cell.arms)})", field="delays"
        )
    M, tt, q = _cell_samples(trajs, D, dt)
    clear, coll, pair = swept_samples(cell, q, exact)
    k = np.argmin(clear, axis=1)
    return {
        "makespan": M,
        "clearance": clear[np.arange(pop), k],
        "fraction": coll.mean(axis=1),
        "time": tt[np.arange(pop), k],
        "pair": pair[np.arange(pop), k],
    }


def _cell_samples(
    trajs: Sequence[PiecewisePolynomial], D: Array, dt: float
) -> tuple[Array, Array, list[Array]]:
    """The common clock of :func:`cross_check`: makespans M (pop,), times tt (pop, K)
    (each makespan sampled evenly, step <= dt) and per robot its q (pop, K, n)."""
    pop = len(D)
    batched = []
    for t in trajs:
        if t.batch_shape != (pop,):
            one = t if t.batch_shape == () else t[0]
            t = PiecewisePolynomial(
                np.broadcast_to(one.breaks, (pop, *one.breaks.shape)),
                np.broadcast_to(one.coeffs, (pop, *one.coeffs.shape)),
            )
        batched.append(t)
    dur = np.stack([t.duration for t in batched], axis=1)
    M = (D + dur).max(axis=1)
    K = max(int(np.ceil(M.max() / dt)) + 1, 2)
    tt = np.linspace(0.0, 1.0, K)[None, :] * M[:, None]  # (pop, K)
    q = [t.sample(tt - D[:, j : j + 1]).q for j, t in enumerate(batched)]
    return M, tt, q


def sampled_clearance(
    cell: MultiCell, trajs: Sequence[PiecewisePolynomial], delays: Any, dt: float
) -> tuple[float, float]:
    """The least robot-robot clearance at the samples of :func:`cross_check` (one
    candidate: ``delays`` (m,)), exactly: the collision model's point distance at every
    sample, not swept and not the bounding spheres' bound (exact up to the model's
    ``max_distance``, where it is capped). Samples are checked in the order of their
    spheres' lower bound, and those whose bound is no less than the least found so far
    are skipped, which cannot change the minimum.

    Returns
    -------
    (clearance m, its time s on the cell's clock)
    """
    D = np.atleast_2d(np.asarray(delays, dtype=np.float64))[:1]
    _, tt, q = _cell_samples(trajs, D, dt)
    return least_sampled_clearance(cell, tt[0], [qa[0] for qa in q])


def least_sampled_clearance(cell: MultiCell, t: Array, q: Sequence[Array]) -> tuple[float, float]:
    """The least robot-robot clearance at given samples, exactly (as
    :func:`sampled_clearance`: the collision model's point distance at every sample, up to
    its ``max_distance``; not the swept bound).

    Parameters
    ----------
    t : (K,) float, s — the samples' cell times.
    q : per robot (``cell.robot_names`` order), its configurations (K, n) rad.

    Returns
    -------
    (clearance m, its time s)
    """
    from cloudtraj.geometry.collision import Query

    tt = np.asarray(t, dtype=np.float64)[None, :]
    model = cell.cross_model
    # each robot's body poses (1, K, B_r, 4, 4), joined along the bodies
    arms = zip(cell.arms.values(), q, strict=True)
    poses = [arm.body_poses(np.asarray(qa, dtype=np.float64)[None]) for arm, qa in arms]
    K = tt.shape[1]
    P = np.ascontiguousarray(np.concatenate(poses, axis=2).reshape(K, -1, 4, 4))
    _, bound = cell.cross_sweeps(P, K)  # below the swept clearance, so below the sample's
    order = np.argsort(bound, kind="stable")
    best, at = np.inf, 0
    chunk = 64
    for a in range(0, K, chunk):
        rows = order[a : a + chunk]
        rows = rows[bound[rows] < best]
        if not len(rows):
            break
        rep = model.query(P, Query(exact=True, validate=False, rows=rows))
        k = int(np.argmin(rep.clearance_m))
        if rep.clearance_m[k] < best:
            best, at = float(rep.clearance_m[k]), int(rows[k])
    return best, float(tt[0, at])


def swept_samples(
    cell: MultiCell, q: Sequence[Array], exact: bool = False
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int64]]:
    """Robot-robot check of sampled motions, swept so that it covers them between samples.

    Parameters
    ----------
    q : per robot (``cell.robot_names`` order), its configurations (pop, K, n) rad: pop
        motions of K samples on a common clock (the samples of all robots simultaneous)
    exact : as in :func:`cross_check`

    Returns
    -------
    clearance (pop, K) m (swept), collision (pop, K) bool, pair (pop, K, 2) int codes
    """
    from cloudtraj.geometry.collision import Query

    model = cell.cross_model
    pop, K = q[0].shape[:2]
    poses = [arm.body_poses(qa) for arm, qa in zip(cell.arms.values(), q, strict=True)]
    P = np.ascontiguousarray(np.concatenate(poses, axis=2).reshape(pop * K, -1, 4, 4))
    # Sweeps: a point pair's distance changes by at most the two bodies' steps, so each
    # sample is checked with half the larger step on either side (the motion between
    # samples covered). Samples whose bounding spheres are provably apart by more than
    # the margin (with sweep, inflation and tolerance) skip the kernel.
    sweep, bound = cell.cross_sweeps(P, K)
    rows = np.flatnonzero(bound < model.margin + model.tolerance)
    rep = model.query(P, Query(sweep=sweep, validate=False, exact=exact, rows=rows))
    clear = np.minimum(bound, model.max_distance)
    clear[rows] = rep.clearance_m
    coll = np.zeros(pop * K, dtype=np.bool_)
    coll[rows] = rep.collision
    pair = np.full((pop * K, 2), -1, dtype=np.int64)
    pair[rows] = rep.pair
    return clear.reshape(pop, K), coll.reshape(pop, K), pair.reshape(pop, K, 2)


# ----------------------------------------------------------------------------- planning
def _x_of(problem: PlanProblem, res: PlanResult) -> Array:
    """The decision vector of a single robot's plan (its via-points and intervals)."""
    via = res.via_points_q if problem.via_space == "joint" else res.via_points_xyz
    return np.concatenate([np.ravel(via), res.segment_times_s])


def _tasks(cell: MultiCell, tasks: Sequence[Task | Mapping[str, Any]]) -> list[Task]:
    out = []
    seen: set[str] = set()
    for i, t in enumerate(tasks):
        if isinstance(t, Mapping):
            extra = set(t) - {"robot", "start", "goal", "delay_s", "fixed_delay"}
            if extra:
                raise InputError(
                    f"unknown key '{sorted(extra)[0]}'; a task has robot, start, goal, delay_s",
                    field=f"tasks[{i}]",
                )
            try:
                t = Task(**t)
            except TypeError:
                raise InputError(
                    "a task needs robot, start and goal", field=f"tasks[{i}]"
                ) from None
        if not isinstance(t, Task):
            raise InputError("expected a Task or a mapping", field=f"tasks[{i}]")
        if t.robot not in cell.arms:
            raise InputError(
                f"names robot '{t.robot}'{did_you_mean(t.robot, cell.robot_names)}; the cell "
                f"has {', '.join(cell.robot_names)}",
                field=f"tasks[{i}].robot",
                value=t.robot,
            )
        if t.robot in seen:
            raise InputError(
                f"robot {t.robot} has two tasks; plan_cell takes one transfer per robot "
                "(cycles: plan_cell_cycle)",
                field=f"tasks[{i}].robot",
            )
        seen.add(t.robot)
        for role in ("start", "goal"):
            v = getattr(t, role)
            if isinstance(v, str) and v not in cell.arm(t.robot).stations:
                owner = cell.stations.get(v)
                hint = f"; it is robot {cell.robot_of(v)}'s station" if owner is not None else ""
                raise InputError(
                    f"robot {t.robot} has no station '{v}'{hint}"
                    f"{did_you_mean(v, cell.arm(t.robot).stations)}; its stations are "
                    f"{', '.join(cell.arm(t.robot).stations)}",
                    field=f"tasks[{i}].{role}",
                    value=v,
                )
        d = t.delay_s
        if not (isinstance(d, int | float) and np.isfinite(d) and 0.0 <= d <= 3600.0):
            raise InputError(
                "must be a finite number of seconds in [0, 3600]",
                field=f"tasks[{i}].delay_s",
                value=d,
            )
        out.append(t)
    if not out:
        raise InputError("give at least one task", field="tasks")
    missing = [r for r in cell.robot_names if r not in seen]
    if missing:
        raise InputError(
            f"no task for robot {', '.join(missing)}: give every robot a task (a robot that "
            "stays put: start == goal is not a transfer; leave it out of the cell or give it "
            "a transfer)",
            field="tasks",
        )
    return out


def plan_cell(
    cell: MultiCell,
    tasks: Sequence[Task | Mapping[str, Any]],
    *,
    profile: str = "sextic-via",
    n_via: int = 4,
    alpha: float = 0.5,
    seed: int = 0,
    options: PlanOptions | None = None,
    joint_generations: int = 10,
    cross_dt: float = 0.01,
    delay_step: float = 0.05,
    processes: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> CellPlan:
    """Plan one transfer per robot jointly, so that no two robots collide at any time.

    Parameters
    ----------
    cell : MultiCell
    tasks : one :class:`Task` (or mapping of its fields) per robot of the cell
    profile, n_via, alpha : as in :func:`~cloudtraj.planning.api.plan`, for every robot
    seed : the search's seed; the same inputs and seed give the same plan, to the bit
    options : PlanOptions of each robot's own search (default :data:`FAST_OPTIONS`); the
        joint search uses its ``pop_size`` and ``verify_dt``
    joint_generations : generations of the joint genetic search (0: the seeds alone); with
        ``options.search == "local"`` the joint CMA-ES evaluates at most ``pop_size`` x
        that many candidates
    cross_dt : s, the robot-robot sample step of the search (swept between samples)
    delay_step : s, the grid of the delay search
    processes : as in :func:`~cloudtraj.planning.api.plan`, for each robot's own search
    progress : optional callback ``(step, done, total)``, told as each of the five steps
        starts (every robot alone, together, the least waits, the joint search, the 1 ms
        verification)

    Returns
    -------
    CellPlan

    Raises
    ------
    InputError
        An unknown robot or station, a station of another robot, two tasks for one robot,
        a robot without a task, a bad delay or option.
    NoPlanError
        A start or goal is unreachable or in collision (with a machine or the robot itself).
    """
    from cloudtraj.planning.optimize import genetic_search, local_search

    t_wall = time.perf_counter()
    if not isinstance(cell, MultiCell):
        raise InputError("plan_cell takes a MultiCell (a cell file with 'robots')", field="cell")
    tl = _tasks(cell, tasks)
    for name, v, least in (("cross_dt", cross_dt, 1e-4), ("delay_step", delay_step, 1e-3)):
        if not (isinstance(v, int | float) and np.isfinite(v) and least <= v <= 1.0):
            raise InputError(f"must be a number in [{least:g}, 1] s", field=name, value=v)
    if not (isinstance(joint_generations, int) and 0 <= joint_generations <= 10_000):
        raise InputError(
            "must be an integer in 0..10000", field="joint_generations", value=joint_generations
        )
    opts = options or FAST_OPTIONS
    timings: dict[str, float] = {}
    tell = progress or (lambda step, done, total: None)

    # 1. every robot alone (in parallel processes when allowed: the same plans, to the bit)
    tell("every robot alone", 0, 5)
    kw = {"profile": profile, "n_via": n_via, "alpha": alpha, "seed": seed, "options": opts}
    alone = _plan_alone(cell, tl, kw, usable_processes(processes))
    problems: list[PlanProblem] = []
    names: list[tuple[str, str]] = []
    for t, res in zip(tl, alone, strict=True):
        req = res.request
        problem, _ = problems_for(
            cell.arm(t.robot), req.q_start, req.q_goal, profile, n_via, alpha, opts
        )
        problems.append(problem)
        names.append((req.start_name, req.goal_name))
    timings["alone_s"] = time.perf_counter() - t_wall

    # 2. together at the given delays
    tell("together, at the given delays", 1, 5)
    given = np.array([t.delay_s for t in tl])
    horizon = float(sum(r.execution_time_s for r in alone)) + float(given.max())
    lo = given.copy()
    hi = np.where([t.fixed_delay for t in tl], given, np.maximum(given, horizon))
    hi = np.maximum(hi, lo + 1e-9)
    joint = JointProblem(
        cell, problems, [t.robot for t in tl], np.stack([lo, hi], 1), alpha=alpha,
        cross_dt=cross_dt,
    )  # fmt: skip
    x_alone = np.concatenate([*(_x_of(p, r) for p, r in zip(problems, alone, strict=True)), given])
    e0 = joint.evaluate(x_alone[None])
    indep_clear = float(e0["clearance"][0])
    indep_collides = bool(e0["G"][0, -1] > 0)
    seeds = [x_alone]

    # 3. the least waits that clear the robots on those paths
    tell("the least waits that clear them", 2, 5)
    t1 = time.perf_counter()
    if indep_collides:
        best = _delay_search(joint, x_alone, tl, delay_step, horizon)
        if best is not None:
            seeds.insert(0, best)
    timings["delays_s"] = time.perf_counter() - t1

    # 4. the joint search from those seeds
    tell("the joint search", 3, 5)
    t2 = time.perf_counter()
    joint.extra_seeds = np.stack(seeds)
    x = seeds[0]
    if joint_generations and opts.search == "local":
        # CMA-ES from the seeds, as many candidates as the GA would evaluate at most
        search = local_search(
            joint,  # type: ignore[arg-type]  # the search's interface, not a PlanProblem
            seed=seed,
            max_evaluations=opts.pop_size * joint_generations,
            timing=False,
        )
        x = _best(joint, np.stack([search.x, *seeds]))
    elif joint_generations:
        search = genetic_search(
            joint,  # type: ignore[arg-type]  # the search's interface, not a PlanProblem
            pop_size=opts.pop_size,
            generations=joint_generations,
            seed=seed,
        )
        x = _best(joint, np.stack([search.x, *seeds]))
    timings["joint_s"] = time.perf_counter() - t2
    t3 = time.perf_counter()
    tell("the 1 ms verification", 4, 5)
    out = _finish(cell, joint, x, tl, names, alone, indep_collides, indep_clear, opts, seed)
    timings["verify_s"] = time.perf_counter() - t3
    return CellPlan(**{**out, "wall_time_s": time.perf_counter() - t_wall, "timings": timings})


_ALONE: tuple[MultiCell, list[Task], dict[str, Any]] | None = None


def _alone_one(i: int) -> PlanResult:
    assert _ALONE is not None
    cell, tasks, kw = _ALONE
    t = tasks[i]
    return plan(cell.arm(t.robot), t.start, t.goal, processes=1, **kw)


def _plan_alone(
    cell: MultiCell, tasks: list[Task], kw: dict[str, Any], processes: int
) -> list[PlanResult]:
    """Each task's robot planned alone (machines and itself), robots in parallel forked
    processes when ``processes > 1``; each plan is the same to the bit either way."""
    global _ALONE
    if processes <= 1 or len(tasks) == 1:
        return [plan(cell.arm(t.robot), t.start, t.goal, processes=1, **kw) for t in tasks]
    import multiprocessing
    import os

    import cloudtraj._interrupt as _interrupt

    _ALONE = (cell, tasks, kw)
    try:
        ctx = multiprocessing.get_context("fork")
        # the workers die with this process and hold none of its streams
        with ctx.Pool(
            min(processes, len(tasks)),
            initializer=_interrupt.child_started,
            initargs=(os.getpid(),),
        ) as pool:
            return pool.map(_alone_one, range(len(tasks)), chunksize=1)
    finally:
        _ALONE = None


def _best(joint: JointProblem, X: Array) -> Array:
    """The best of candidates X (k, n_var) by feasibility first, then the objective."""
    from cloudtraj.planning.optimize import better

    r = joint.evaluate(X)
    return X[better(r["F"], r["G"])]


def _delay_search(
    joint: JointProblem, x: Array, tasks: Sequence[Task], step: float, horizon: float
) -> Array | None:
    """On the robots' own paths, the delays of least makespan that clear every robot-robot
    pair: for each order of the robots (at most 6 orders), each robot in turn gets the
    least delay on a ``step`` grid (from its task's) that clears it of those before it
    (those after it wait out of the way, at the horizon). None if no order clears.

    Only the robot-robot check depends on the delays, so the paths are decoded once and
    the grid is scanned in ascending chunks, stopping at the first that clears.
    """
    m = joint.m
    nd = joint.cuts[-1]
    trajs = joint.trajectories(x[None])
    grid = np.arange(0.0, horizon + step, step)
    chunk = 16
    best, best_M = None, np.inf
    for order in list(itertools.permutations(range(m)))[:6]:
        cand = x.copy()
        ok = True
        placed = [order[0]]
        for j in order[1:]:
            if tasks[j].fixed_delay:
                placed.append(j)
                continue
            found = None
            for a in range(0, len(grid), chunk):
                D = np.repeat(cand[None, nd:], len(grid[a : a + chunk]), 0)
                for k in range(m):
                    if k not in placed and k != j:
                        D[:, k] = joint.xu[nd + k]
                D[:, j] = np.clip(
                    cand[nd + j] + grid[a : a + chunk], joint.xl[nd + j], joint.xu[nd + j]
                )
                c = joint.cross(trajs, D, joint.cross_dt)
                hit = np.flatnonzero(c["clearance"] >= joint.cell.margin)
                if len(hit):
                    found = float(D[hit[0], j])
                    break
            if found is None:
                ok = False
                break
            cand[nd + j] = found
            placed.append(j)
        if not ok:
            continue
        c = joint.cross(trajs, cand[None, nd:], joint.cross_dt)
        if c["clearance"][0] >= joint.cell.margin and c["makespan"][0] < best_M:
            best, best_M = cand, float(c["makespan"][0])
    return best


def _finish(
    cell: MultiCell,
    joint: JointProblem,
    x: Array,
    tasks: Sequence[Task],
    names: Sequence[tuple[str, str]],
    alone: Sequence[PlanResult],
    indep_collides: bool,
    indep_clear: float,
    opts: PlanOptions,
    seed: int,
) -> dict[str, Any]:
    """Verify the chosen candidate densely and assemble the CellPlan's fields."""
    parts, delays = joint.split(x[None])
    r = joint.evaluate(x[None])
    robots = []
    viol: list[str] = []
    trajs = []
    for i, (p, xi) in enumerate(zip(joint.problems, parts, strict=True)):
        traj = p.decode(xi).traj
        trajs.append(traj)
        one = traj[0]
        # the robot's own constraint objects, as for one robot alone (jerk limit included)
        ver, _ = verify_profile(
            cell.arm(tasks[i].robot), one, opts.verify_dt, constraints=p.constraints
        )
        g = p.evaluate(xi)["G"][0]
        viol += [f"{tasks[i].robot}: {m}" for m in search_verdicts(p.constraints, g)]
        viol += [f"{tasks[i].robot}: {v.message()}" for v in ver.violations]
        robots.append(
            RobotPlan(
                robot=tasks[i].robot,
                start=names[i][0],
                goal=names[i][1],
                delay_s=float(delays[0, i]),
                execution_time_s=float(one.duration),
                jerk_integral=float(one.jerk_integral().sum()),
                trajectory=one,
                verification=ver,
                alone=alone[i],
            )
        )
    c = joint.cross(trajs, delays, opts.verify_dt, exact=True)
    swept_clear = float(c["clearance"][0])  # the verdict's: a bound of the motion
    cross_clear, cross_t = sampled_clearance(cell, trajs, delays[0], opts.verify_dt)
    pair = None
    if swept_clear < cell.margin:
        pair = _pair_names(cell, c["pair"][0])
        viol.append(
            f"robot-robot collision at t = {float(c['time'][0]):.3f} s: {pair[0]} vs {pair[1]}"
            f", swept clearance {swept_clear:.4f} m < margin {cell.margin:.4f} m"
        )
    feasible = not viol
    status = Status.FEASIBLE if feasible else Status.INFEASIBLE
    msg = (
        "feasible: every robot within its limits and clear of the machines, itself and the "
        "other robots at 1 ms sampling (robot-robot swept between samples)"
        if feasible
        else "; ".join(viol[:3])
    )
    return {
        "status": status,
        "message": msg,
        "alpha": joint.alpha,
        "makespan_s": float(r["time"][0]),
        "jerk_integral": float(r["jerk"][0]),
        "objective": float(r["F"][0]),
        "robots": tuple(robots),
        "cross_clearance_m": cross_clear,
        "cross_swept_clearance_m": swept_clear,
        "cross_cap_m": float(cell.cross_model.max_distance),
        "cross_pair": pair,
        "cross_time_s": cross_t,
        "independent_collides": indep_collides,
        "independent_cross_clearance_m": indep_clear,
        "violations": tuple(viol),
        "evaluations": joint.evaluations + sum(p.evaluations for p in joint.problems),
        "joint_evaluations": joint.evaluations,
        "seed": seed,
        "cell": cell.name,
    }


def _pair_names(cell: MultiCell, codes: Array) -> tuple[str, str]:
    model = cell.cross_model
    a, b = int(codes[0]), int(codes[1])
    nb = model.n_bodies
    na = model.body_names[a] if 0 <= a < nb else "?"
    if b < 0:
        return na, "?"
    no = model.n_obstacles
    return na, (model.obstacle_names[b] if b < no else model.body_names[b - no])
