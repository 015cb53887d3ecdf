"""``cloudtraj.plan``: one transfer between two stations (or joint configurations)."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import CloudtrajError, InputError, NoPlanError
from cloudtraj.planning.optimize import (
    Progress,
    genetic_search,
    pattern_search,
    scaled_front,
    time_scale,
)
from cloudtraj.planning.parallel import SharedEvaluation, usable_processes
from cloudtraj.planning.problem import CONSTRAINTS, PlanProblem, n_via_for
from cloudtraj.planning.result import PlanResult, PlanStatus
from cloudtraj.planning.verify import verify_profile

Array = NDArray[np.float64]
log = logging.getLogger(__name__)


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
    """

    pop_size: int = 48
    generations: int = 150
    dt: float = 0.025
    path_step: float = 0.02
    via_space: str = "auto"
    lead: str = "wrist"
    via_margin: float = 0.6
    w_min: float = 0.1
    w_max: float | None = None
    refine_iterations: int = 300
    verify_dt: float = 0.001
    output_dt: float = 0.01
    precise: bool = True
    collision: bool = True
    orientation: str = "slerp"

    def __post_init__(self) -> None:
        for name in ("pop_size", "generations"):
            if getattr(self, name) < 1:
                raise InputError("must be >= 1", field=name, value=getattr(self, name))
        for name in ("dt", "path_step", "verify_dt", "output_dt", "w_min", "via_margin"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and np.isfinite(v)):
                raise InputError("must be a finite number > 0", field=name, value=v)
        if self.via_space not in ("auto", "cartesian", "joint"):
            raise InputError(
                "must be auto, cartesian or joint", field="via_space", value=self.via_space
            )
        if self.orientation not in ("slerp", "joint"):
            raise InputError("must be slerp or joint", field="orientation", value=self.orientation)
        if self.lead not in ("wrist", "flange", "tcp"):
            raise InputError("must be wrist, flange or tcp", field="lead", value=self.lead)

    def resolved_via_space(self, profile: str) -> str:
        """``via_space`` for a profile: "auto" is "joint" for the B-spline, else
        "cartesian" (the chapter's lead-point via-point)."""
        if self.via_space != "auto":
            return self.via_space
        return "joint" if profile == "bspline" else "cartesian"


def _endpoint(cell: Any, what: Any, role: str) -> tuple[Array, str]:
    if isinstance(what, str):
        if what not in cell.stations:
            raise InputError(
                f"no station named '{what}'; the cell has {', '.join(cell.stations)}",
                field=role,
                value=what,
            )
        if not cell.station_reachable(what):
            raise NoPlanError(f"the {role} station '{what}' is out of the robot's reach")
        return cell.station_q(what), what
    q = np.asarray(what, dtype=float)
    if q.shape != (cell.robot.n_joints,) or not np.all(np.isfinite(q)):
        raise InputError(
            f"must be a station name or {cell.robot.n_joints} joint angles (rad)",
            field=role,
            value=what,
        )
    if not cell.robot.within_bounds(q):
        raise NoPlanError(f"the {role} configuration is outside the joint position bounds")
    return q, "q=" + ",".join(f"{v:.4f}" for v in q)


def plan(
    cell: Any,
    start: Any,
    goal: Any,
    *,
    profile: str = "bspline",
    n_via: int = 4,
    alpha: float = 0.5,
    seed: int = 0,
    pareto: bool = False,
    options: PlanOptions | None = None,
    progress: Progress | None = None,
    processes: int | None = None,
) -> PlanResult:
    """Plan one transfer by genetic search of the via-points and the timing (eq. 6.2-6.6).

    Parameters
    ----------
    cell : Workcell
    start, goal : str (a station name) or (n,) float joint angles, rad
    profile : "quintic" | "quintic-via" | "sextic-via" | "bspline"
    n_via : via-points of the B-spline (the others have 0 or 1)
    alpha : eq. 6.2's weight of time in [0, 1]
    seed : the seed of the search; the same inputs and seed give the same plan, to the bit
    pareto : run NSGA-II on (time, jerk) and return the front in ``result.front``; the plan
        returned is the front's best under ``alpha``
    options : PlanOptions
    progress : optional callback (generation, n_generations, best objective, feasible)
    processes : processes sharing each population's evaluation (forked, Linux only); by
        default the cores allowed (``CLOUDTRAJ_THREADS``, else the CPU affinity), 1 inside
        daemonic processes such as Dask's workers. The plan is the same to the bit.

    Returns
    -------
    PlanResult — ``feasible`` only if the dense 1 ms verification passes; otherwise
        ``status`` is INFEASIBLE and ``violations`` says what fails, where, by how much.

    Raises
    ------
    InputError
        Bad arguments (unknown station or profile, alpha outside [0, 1], ...).
    NoPlanError
        The start or goal is unreachable or in collision.
    """
    opts = options or PlanOptions()
    t_wall = time.perf_counter()
    if not (isinstance(alpha, int | float) and 0.0 <= alpha <= 1.0):  # False for NaN too
        raise InputError(
            "alpha must lie in [0, 1] (0: smoothest, 1: fastest)", field="alpha", value=alpha
        )
    n_via_for(profile, n_via)
    q0, s_name = _endpoint(cell, start, "start")
    q1, g_name = _endpoint(cell, goal, "goal")
    if np.array_equal(q0, q1):
        raise InputError(
            f"the goal is the start ({g_name}): a transfer needs two different configurations",
            field="goal",
            value=goal if isinstance(goal, str) else None,
        )
    ends = cell.check(np.stack([q0, q1]))
    for k, (role, name) in enumerate((("start", s_name), ("goal", g_name))):
        if ends.collision[k]:
            a, b = ends.pairs[k] or ("?", "?")
            raise NoPlanError(
                f"the {role} '{name}' is in collision: {a} vs {b}, "
                f"clearance {ends.clearance_m[k]:.3f} m"
            )
    # via-point box around the lead points of the start, the goal and the joint-space line
    s = np.linspace(0, 1, 11)[:, None]
    line = cell.lead_point(q0 + s * (q1 - q0), opts.lead)
    box = np.stack([line.min(0) - opts.via_margin, line.max(0) + opts.via_margin])
    box[0, 2] = max(box[0, 2], 0.2)
    lim = cell.robot.limits
    dq = np.abs(q1 - q0)
    T_ref = float(
        np.max(np.maximum(1.875 * dq / lim.velocity, np.sqrt(5.7735 * dq / lim.acceleration)))
    )
    p = n_via_for(profile, n_via)
    w_max = opts.w_max or max(8.0 * max(T_ref, 0.5) / (p + 1), 4 * opts.w_min)
    problem = PlanProblem(
        cell,
        q0,
        q1,
        profile=profile,
        n_via=n_via,
        alpha=alpha,
        dt=opts.dt,
        lead=opts.lead,
        via_box=box,
        w_bounds=(opts.w_min, w_max),
        precise=opts.precise,
        collision=opts.collision,
        orientation=opts.orientation,
        path_step=opts.path_step,
        via_space=opts.resolved_via_space(profile),
    )
    sub = None
    if profile == "bspline":
        sub = PlanProblem(
            cell, q0, q1, profile="sextic-via", n_via=1, alpha=alpha, dt=opts.dt,
            lead=opts.lead, via_box=box, w_bounds=(opts.w_min, w_max * (p + 1) / 2),
            precise=opts.precise, collision=opts.collision, orientation=opts.orientation,
            path_step=opts.path_step,
        )  # fmt: skip
    shared = [problem] if sub is None else [problem, sub]
    with SharedEvaluation(shared, usable_processes(processes)):
        if sub is not None:
            # Warm start: the sextic through one via-point, searched as a plan of its own
            # would be (same options and seed), gives a smooth, collision-free path. In
            # joint space a quintic B-spline through points of it at its times reproduces
            # it closely (about 1e-4 rad) at a slightly lower jerk, so the B-spline starts
            # from the sextic's plan and, elitist from there, ends no worse than it.
            pre = genetic_search(
                sub, pop_size=opts.pop_size, generations=opts.generations, seed=seed
            )
            if pre.interrupted:  # Ctrl-C in the warm start stops the plan: nothing to return
                raise KeyboardInterrupt
            xs = pre.x
            if opts.refine_iterations:
                xs = pattern_search(sub, xs, iterations=opts.refine_iterations)
            xs = time_scale(sub, xs, opts.verify_dt)
            problem.extra_seeds = problem.seed_from_path(sub.decode(xs[None]).traj[0])[None]
            problem.evaluations += sub.evaluations
        search = genetic_search(
            problem,
            pop_size=opts.pop_size,
            generations=opts.generations,
            seed=seed,
            pareto=pareto,
            progress=progress,
        )
        x = search.x
        front = None
        if search.front is not None:
            search_front_x, front = scaled_front(problem, search.front)
        else:
            search_front_x = None
        if opts.refine_iterations and not search.interrupted:
            try:
                x = pattern_search(problem, x, iterations=opts.refine_iterations)
            except KeyboardInterrupt:
                search.interrupted = True
        if not search.interrupted:
            x = time_scale(problem, x, opts.verify_dt)
    return _finish(
        cell,
        problem,
        x,
        s_name,
        g_name,
        seed,
        search.interrupted,
        search.generations,
        t_wall,
        opts,
        front,
        search_front_x,
    )


def _finish(
    cell: Any,
    problem: PlanProblem,
    x: Array,
    s_name: str,
    g_name: str,
    seed: int,
    interrupted: bool,
    generations: int,
    t_wall: float,
    opts: PlanOptions,
    front: Array | None,
    front_x: Array | None,
) -> PlanResult:
    d = problem.decode(x[None])
    traj = d.traj[0]
    r = problem.evaluate(x[None])
    g = r["G"][0]
    ver, (t, smp) = verify_profile(cell, traj, opts.verify_dt)
    tcp = cell.tcp_positions(smp.q)
    path_len = float(np.linalg.norm(np.diff(tcp, axis=0), axis=1).sum())
    viol = [v.message() for v in ver.violations]
    if g[0] > 0:
        viol.insert(0, f"reach: {int(g[0])} via-point(s) out of reach")
    feasible = ver.feasible and g[0] <= 0
    if interrupted:
        status, msg = PlanStatus.INTERRUPTED, "interrupted; the best candidate so far"
    elif feasible:
        status, msg = PlanStatus.FEASIBLE, ver.summary()
    else:
        worst = CONSTRAINTS[int(np.argmax(g))]
        status = PlanStatus.INFEASIBLE
        msg = "no feasible candidate found; " + ("; ".join(viol[:3]) or f"{worst} violated")
    return PlanResult(
        status=status,
        message=msg,
        profile=problem.profile,
        alpha=problem.alpha,
        start=s_name,
        goal=g_name,
        execution_time_s=float(traj.duration),
        jerk_integral=float(r["jerk"][0]),
        objective=float(r["F"][0]),
        via_points_xyz=d.xyz[0],
        via_points_q=d.q_via[0],
        segment_times_s=d.w[0],
        velocity_ratio=ver.velocity_ratio,
        acceleration_ratio=ver.acceleration_ratio,
        torque_ratio=ver.torque_ratio,
        min_clearance_m=ver.min_clearance_m,
        collision_free=ver.collision_free,
        feasible=bool(feasible and not interrupted),
        tcp_path_length_m=path_len,
        evaluations=problem.evaluations,
        wall_time_s=time.perf_counter() - t_wall,
        seed=seed,
        trajectory=traj,
        lead=problem.lead,
        cell=getattr(cell, "name", ""),
        violations=viol,
        front=front,
        front_x=front_x,
        generations=generations,
        output_dt=opts.output_dt,
    )


__all__ = ["PlanOptions", "plan", "PlanResult", "CloudtrajError"]
