"""The solvers: pymoo's GA (feasibility first) or NSGA-II, then a local pattern search.

The population is evaluated as one batch per generation through :class:`PlanProblem`.
Randomness is pymoo's, seeded by ``seed``; the result is bit-for-bit reproducible.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from cloudtraj.planning.constraints import ConstraintName
from cloudtraj.planning.problem import PlanProblem

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

#: why a search stopped (``Search.reason``)
STOP_STAGNATION = "stagnation"
STOP_CONVERGED = "converged"
STOP_BUDGET = "evaluation budget"
STOP_TIME = "time limit"
STOP_INTERRUPT = "interrupted"
STOP_GENERATIONS = "generations"

#: Called once a generation with (generation, n_generations, best objective, feasible yet).
Progress = Callable[[int, int, float, bool], None]


@dataclass(frozen=True)
class Search:
    """What a search found: ``x`` (n_var,) the best candidate; ``front`` (M, n_var) the
    Pareto front's candidates (with ``pareto``, else None); ``generations`` run;
    ``interrupted`` when Ctrl-C stopped it (``dataclasses.replace`` records a later stop);
    ``reason`` why it stopped (see :data:`STOP_STAGNATION` and the others); ``evaluations``
    the candidates it evaluated; ``method`` which search ran ("local", "global", ...)."""

    x: Array
    front: Array | None
    generations: int
    interrupted: bool
    reason: str = "generations"
    evaluations: int = 0
    method: str = ""


def _violation(G: Array) -> Array:
    """Total constraint violation per candidate: G (..., n_constr) -> (...)."""
    return cast(Array, np.maximum(G, 0.0).sum(axis=-1))


def better(F: Array, G: Array) -> int:
    """Index of the best candidate under feasibility first: least violation, then least F."""
    cv = _violation(G)
    order = np.lexsort((F, cv))
    return int(order[0])


def _pymoo_problem(problem: PlanProblem, n_obj: int) -> Any:
    from pymoo.core.problem import Problem

    class _P(Problem):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__(
                n_var=problem.n_var,
                n_obj=n_obj,
                n_ieq_constr=problem.n_constr,
                xl=problem.xl,
                xu=problem.xu,
            )

        def _evaluate(self, X: Array, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            r = problem.evaluate(X)
            out["F"] = r["F"][:, None] if n_obj == 1 else np.stack([r["time"], r["jerk"]], axis=1)
            out["G"] = r["G"]

    return _P()


def _objective(problem: PlanProblem, F: Array) -> Array:
    """Eq. 6.2 of pymoo's stored objectives: F (M, 1) is it already, F (M, 2) is (time, jerk)."""
    return F[:, 0] if F.shape[1] == 1 else problem.objective(F[:, 0], F[:, 1])


def genetic_search(
    problem: PlanProblem,
    *,
    pop_size: int,
    generations: int,
    seed: int,
    pareto: bool = False,
    progress: Progress | None = None,
    seeds: Array | None = None,
    deadline: float | None = None,
) -> Search:
    """Run the GA (or NSGA-II when ``pareto``) with an ask/tell loop; Ctrl-C stops it early,
    and so does ``deadline`` (a :func:`time.perf_counter` instant) after a generation.

    The first population holds ``seeds`` (k, n_var) (clipped to the bounds; a warm start,
    e.g. a simpler profile's plan), then the problem's own structured
    :meth:`~PlanProblem.seeds`, then uniform random candidates, ``pop_size`` in all.
    """
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.algorithms.soo.nonconvex.ga import GA
    from pymoo.core.population import Population
    from pymoo.termination import get_termination

    pm = _pymoo_problem(problem, 2 if pareto else 1)
    # Seed the population with the straight joint-space candidate so that the search starts
    # from a known point as well as from random ones.
    rng = np.random.default_rng(seed)
    X0 = rng.uniform(problem.xl, problem.xu, (pop_size, problem.n_var))
    start = problem.seeds()
    if seeds is not None:
        start = np.vstack([np.clip(seeds, problem.xl, problem.xu), start])
    start = start[:pop_size]
    X0[: len(start)] = start
    sampling = Population.new("X", X0)
    algo = (NSGA2 if pareto else GA)(
        pop_size=pop_size, sampling=sampling, eliminate_duplicates=True
    )
    algo.setup(pm, termination=get_termination("n_gen", generations), seed=seed, verbose=False)
    import time

    gen = 0
    interrupted = False
    reason = STOP_GENERATIONS
    e0 = problem.evaluations
    try:
        while algo.has_next():
            if gen and deadline is not None and time.perf_counter() >= deadline:
                reason = STOP_TIME
                break
            pop = algo.ask()
            algo.evaluator.eval(pm, pop)
            algo.tell(infills=pop)
            gen += 1
            if progress is not None:
                opt = algo.opt
                f = float(np.min(_objective(problem, opt.get("F")))) if len(opt) else float("nan")
                feas = bool(np.any(opt.get("feas"))) if len(opt) else False
                progress(gen, generations, f, feas)
    except KeyboardInterrupt:
        if gen == 0:  # not one generation evaluated: there is no best candidate to return
            raise
        interrupted = True
        reason = STOP_INTERRUPT
        log.warning("interrupted after %d generations; returning the best so far", gen)
    evals = problem.evaluations - e0
    pop = algo.pop if algo.pop is not None else algo.opt
    opt = algo.opt
    # pymoo keeps each individual's F and G; the evaluation does not depend on the batch, so
    # they are what a new evaluation would give.
    if pareto:
        mask = np.asarray(opt.get("feas")).reshape(-1)
        front = opt.get("X")[mask] if np.any(mask) else opt.get("X")
        best = pop.get("X")[better(_objective(problem, pop.get("F")), pop.get("G"))]
        return Search(best, front, gen, interrupted, reason, evals)
    X = np.vstack([opt.get("X"), pop.get("X")])
    F = np.concatenate([opt.get("F")[:, 0], pop.get("F")[:, 0]])
    G = np.vstack([opt.get("G"), pop.get("G")])
    return Search(X[better(F, G)], None, gen, interrupted, reason, evals)


def pattern_search(
    problem: PlanProblem,
    x: Array,
    *,
    iterations: int = 40,
    step: float = 0.05,
    deadline: float | None = None,
) -> Array:
    """Deterministic compass search with pattern moves from ``x``, feasibility first.

    Each iteration polls, as one batch, the 2 n_var points ``x +- step * (xu - xl) e_k``
    and, after a successful iteration, the pattern moves ``x + m d`` (m = 1, 2, 4) along the
    last move d (Hooke and Jeeves: a valley followed for several steps is then crossed in
    one); it moves to the best improving point and halves the step when none improves.
    It stops early at ``deadline`` (a :func:`time.perf_counter` instant).
    """
    import time

    span = problem.xu - problem.xl
    r = problem.evaluate(x[None])
    fx, gx = r["F"][0], r["G"][0]
    h = step
    eye = np.eye(problem.n_var)
    move = np.zeros(problem.n_var)
    reach = np.array([[1.0], [2.0], [4.0]])
    for _ in range(iterations):
        if deadline is not None and time.perf_counter() >= deadline:
            break
        polls = [x + h * span * eye, x - h * span * eye]
        if np.any(move):
            polls.append(x + reach * move)
        cand = np.clip(np.concatenate(polls), problem.xl, problem.xu)
        rc = problem.evaluate(cand, near=x)  # most polls keep x's timing: see PlanProblem
        k = better(rc["F"], rc["G"])
        cv_new, cv_old = _violation(rc["G"][k]), _violation(gx)
        if cv_new < cv_old or (cv_new == cv_old and rc["F"][k] < fx):
            move = cand[k] - x
            x, fx, gx = cand[k], rc["F"][k], rc["G"][k]
        else:
            move = np.zeros(problem.n_var)
            h *= 0.5
            if h < 1e-4:
                break
    return x


def _envelope_within(g: Array, dyn: Array, x: float, L: Array) -> bool:
    """Every sample's torque envelope of ``g + dyn x`` (K, n), N m, within ``L`` (n,)."""
    from cloudtraj.trajectory.envelope import sample_envelope

    return bool(np.all(sample_envelope(g + dyn * x) <= L))


def torque_scale(problem: PlanProblem, x: Array, dt: float, iterations: int = 4) -> float:
    """The least uniform time scale ``s`` at which candidate ``x`` meets its torque limits
    on the samples of the dense verification (step ``dt``, s), exactly, under the
    verification's between-samples rule (the envelope of
    :func:`~cloudtraj.trajectory.envelope.sample_envelope`, as :class:`Torque` checks it).

    Scaling every interval by s keeps the path and gives ``q_s(t) = q(t / s)``, so at a
    point of the path the velocity is divided by s and the acceleration by s²; inverse
    dynamics (eq. 6.1) then splits into a part that does not depend on s (gravity and the
    position-dependent balancer, ``tau(q, 0, 0)``) and one that scales as 1 / s²
    (inertia, Coriolis and centrifugal terms): ``tau_s = g + d x`` with ``x = 1 / s²``.
    Each sample's envelope is a maximum of sums of ``|g + d x|`` terms and of the largest
    ``|Δg + Δd x|`` nearby: convex in x, and the set of x where every envelope is within
    its limit is an interval that holds 0 when gravity alone is within the limits (else
    ``inf``: no speed is slow enough). Its upper end lies below the samples' own bound
    ``min x_max`` of ``|g + d x| <= tau_max`` (the envelope is never below the sample) and
    is found by bisection on x to 1e-13, from the feasible side; the least s is
    ``1 / sqrt(x)``. The verification samples the scaled trajectory at
    ``ceil(s T / dt) + 1`` points, which depends on s: the computation is repeated on the
    grid of the s found until that grid no longer changes.
    """
    from cloudtraj.trajectory.envelope import sample_envelope

    d = problem.decode(x[None]).traj[0]
    T = float(d.duration)
    robot = problem.robot
    L = robot.limits.torque
    s = 1.0
    K_prev = -1
    for _ in range(iterations):
        K = int(np.ceil(s * T / dt)) + 1 if np.isfinite(s) and s > 0 else 2
        if K == K_prev:
            break
        K_prev = K
        t = np.linspace(0.0, T, K)
        smp = d.sample(t)
        g = robot.inverse_dynamics(smp.q, np.zeros_like(smp.q), np.zeros_like(smp.q))
        dyn = robot.inverse_dynamics(smp.q, smp.qd, smp.qdd) - g
        if np.any(sample_envelope(g) > L):
            return float("inf")
        with np.errstate(divide="ignore", invalid="ignore"):
            x_max = np.where(dyn > 0, (L - g) / dyn, np.where(dyn < 0, (-L - g) / dyn, np.inf))
        hi = float(np.min(x_max))
        if not np.isfinite(hi):
            s = 0.0
            continue

        lo = 0.0
        if _envelope_within(g, dyn, hi, L):
            lo = hi
        else:
            while hi - lo > 1e-13 * hi:
                mid = 0.5 * (lo + hi)
                if _envelope_within(g, dyn, mid, L):
                    lo = mid
                else:
                    hi = mid
        s = float("inf") if lo <= 0.0 else 1.0 / np.sqrt(lo)
    return float(s)


def time_scale(problem: PlanProblem, x: Array, dt: float = 0.001) -> Array:
    """Optimal uniform time scaling of candidate ``x`` along its own joint-space path.

    Scaling every interval by ``s`` keeps the path (so its collision verdict, which the
    search decides on the path alone) and maps the time to ``s T`` and the jerk integral to
    ``J / s^5``: eq. 6.2 is least at ``s* = ((1 - α) 5 J / (α N T))^(1/6)``. Velocity and
    acceleration need ``s >= r_v`` and ``s >= sqrt(r_a)`` (their exact peak ratios), and
    torque ``s >= s_tau`` (:func:`torque_scale`, exact on the 1 ms verification's samples),
    so that the scaled plan passes that verification exactly, whatever α (α = 1: the
    fastest uniform scaling of the path). A relative safety of 1e-7 absorbs rounding. The
    scaled candidate replaces ``x`` unless the search's constraints call it more violated.
    """
    r = problem.evaluate(x[None])
    T, J = float(r["time"][0]), float(r["jerk"][0])
    d = problem.decode(x[None])
    pk = d.traj.peaks()
    lim = problem.robot.limits
    s_v = float(np.max(pk.qd / lim.velocity))
    s_a = float(np.sqrt(np.max(pk.qdd / lim.acceleration)))
    a = problem.alpha
    s_opt = np.inf if a == 0 else ((1 - a) * 5 * J / (a * problem.n * T)) ** (1 / 6)
    n_w = problem.p + 1
    w = x[-n_w:]
    s_hi = float(np.min(problem.xu[-n_w:] / w))
    s_lo = float(np.max(problem.xl[-n_w:] / w))
    s_lim = max(s_v, s_a)
    scale = float(np.clip(max(s_opt, s_lim), s_lo, s_hi))
    torque_exact = False
    for _ in range(3):  # the torque's scale is computed on the grid of the scale tried
        y = x.copy()
        y[-n_w:] = w * scale
        s_tau = torque_scale(problem, y, dt)
        if s_tau <= 1.0:
            torque_exact = True
            break
        if not np.isfinite(s_tau):
            break
        scale = float(np.clip(scale * s_tau * (1 + 1e-7), s_lo, s_hi))
    y = x.copy()
    y[-n_w:] = w * scale
    ry = problem.evaluate(y[None])
    # The search's torque column is the envelope of the candidate's coarse grid samples,
    # stricter than the verification's 1 ms envelope; where torque_scale has made the
    # torque hold on the verification's samples, that column is left out of the
    # comparison (the other columns the scaling changes, velocity and acceleration, are
    # exact peaks): a scale set by the exact torque bound is kept even where it looks
    # worse to the search.
    keep = np.ones(r["G"].shape[-1], dtype=bool)
    if torque_exact and ConstraintName.TORQUE in problem.constraint_names:
        keep[problem.column(ConstraintName.TORQUE)] = False
    return y if _violation(ry["G"][0][keep]) <= _violation(r["G"][0][keep]) else x


def non_dominated(F: Array) -> NDArray[np.int64]:
    """Indices of the non-dominated rows of F (M, 2), sorted by the first objective."""
    order = np.lexsort((F[:, 1], F[:, 0]))
    keep = []
    best = np.inf
    for i in order:
        if F[i, 1] < best:
            keep.append(i)
            best = F[i, 1]
    return np.asarray(keep, dtype=np.int64)


def scaled_front(problem: PlanProblem, X: Array, n_scales: int = 16) -> tuple[Array, Array]:
    """Widen a time-jerk front by uniform time scaling of each of its members.

    Scaling a candidate's intervals by s keeps its path, maps time to s T and jerk to J / s^5:
    each member of an NSGA-II front spans a whole curve of trade-offs. Every member is scaled
    from its fastest kinematically admissible s (velocity and acceleration peaks) up to the
    interval bounds, all candidates are evaluated in one batch, and the feasible,
    non-dominated ones are returned.

    Returns
    -------
    X : (M, n_var) float — the new front, by increasing time
    F : (M, 2) float — (execution time s, jerk integral) of each
    """
    n_w = problem.p + 1
    d = problem.decode(X)
    pk = d.traj.peaks()
    lim = problem.robot.limits
    s_min = np.maximum(
        np.max(pk.qd / lim.velocity, axis=-1), np.sqrt(np.max(pk.qdd / lim.acceleration, axis=-1))
    )
    w = X[:, -n_w:]
    s_max = np.maximum(np.min(problem.xu[-n_w:] / w, axis=1), s_min)
    frac = np.linspace(0.0, 1.0, n_scales)
    scale = s_min[:, None] * (s_max / s_min)[:, None] ** frac[None, :]  # (M, S), geometric
    cand = np.repeat(X, n_scales, axis=0)
    cand[:, -n_w:] = (w[:, None, :] * scale[:, :, None]).reshape(-1, n_w)
    cand = np.vstack([X, np.clip(cand, problem.xl, problem.xu)])
    r = problem.evaluate(cand)
    ok = np.all(r["G"] <= 0, axis=1)
    if not ok.any():
        Fx = np.stack([r["time"], r["jerk"]], axis=1)[: len(X)]
        o = np.argsort(Fx[:, 0])
        return X[o], Fx[o]
    C, F = cand[ok], np.stack([r["time"][ok], r["jerk"][ok]], axis=1)
    keep = non_dominated(F)
    return C[keep], F[keep]


# ------------------------------------------------------------------ the local search


def scale_timing(problem: PlanProblem, X: Array) -> Array:
    """Candidates X (m, n_var) with their intervals scaled, each by its own factor, to the
    best uniform time scaling of its path under the exact velocity and acceleration peaks
    (see :func:`time_scale`; the torque is left to :func:`local_search`).

    Scaling all intervals by s keeps the path, so the collision verdict, and maps time to
    s T, jerk to J / s⁵, velocity peaks to / s and acceleration peaks to / s²: eq. 6.2 is
    least at ``s* = ((1 - α) 5 J / (α N T))^(1/6)``, the limits need ``s >= r_v`` and
    ``s >= sqrt(r_a)``. The factor is kept within the interval bounds. A relative safety
    of 1e-7 over the limits absorbs rounding.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    d = problem.decode(X)
    T, J = problem.objective_terms(d.traj)
    pk = d.traj.derivative_peaks((1, 2))
    lim = problem.robot.limits
    s_v = np.max(pk[0] / lim.velocity, axis=-1)
    s_a = np.sqrt(np.max(pk[1] / lim.acceleration, axis=-1))
    a = problem.alpha
    with np.errstate(divide="ignore", invalid="ignore"):
        s_opt = (
            np.full(len(X), np.inf)
            if a == 0
            else ((1 - a) * 5 * J / (a * problem.n * np.maximum(T, 1e-12))) ** (1 / 6)
        )
    s = np.maximum(s_opt, np.maximum(s_v, s_a) * (1 + 1e-7))
    return _scaled(problem, X, s)


def _scaled(problem: PlanProblem, X: Array, s: Array) -> Array:
    """X with each candidate's intervals times its factor s (m,), within the bounds."""
    n_w = problem.p + 1
    w = X[:, -n_w:]
    s_hi = np.min(problem.xu[-n_w:] / w, axis=1)
    s_lo = np.max(problem.xl[-n_w:] / w, axis=1)
    s = np.where(np.isfinite(s), s, s_hi)
    s = np.clip(s, s_lo, np.maximum(s_hi, s_lo))
    Y = X.copy()
    Y[:, -n_w:] = w * s[:, None]
    return np.clip(Y, problem.xl, problem.xu)


@dataclass
class _Best:
    """The incumbent of a local search, feasibility first."""

    x: Array
    f: float
    cv: float

    def offer(self, X: Array, F: Array, G: Array) -> bool:
        """Take the best of X if it beats the incumbent; True if it did."""
        k = better(F, G)
        cv = float(_violation(G[k]))
        if cv < self.cv or (cv == self.cv and F[k] < self.f):
            self.x, self.f, self.cv = X[k].copy(), float(F[k]), cv
            return True
        return False


def _evaluate_scaled(
    problem: PlanProblem, X: Array, near: Array | None = None
) -> tuple[Array, dict[str, Array]]:
    """Evaluate X at its best timing (:func:`scale_timing`); candidates then over the
    torque limit alone are slowed by the square root of their torque ratio (the dynamic
    part of the torque scales as 1 / s²) and evaluated once more. ``near``: see
    :meth:`PlanProblem.evaluate`. (X, evaluation)."""
    Y = scale_timing(problem, X)
    r = problem.evaluate(Y, near=near)
    names = problem.constraint_names
    if "torque" in names:
        k = names.index("torque")
        G = r["G"]
        others = np.delete(G, k, axis=1)
        redo = (G[:, k] > 0) & np.all(others <= 0, axis=1)
        if redo.any():
            Z = Y[redo]
            Z = _scaled(problem, Z, np.sqrt(1.0 + G[redo, k]) * (1 + 1e-3))
            rz = problem.evaluate(Z, near=near)
            better_ = _violation(rz["G"]) < _violation(G[redo])
            idx = np.flatnonzero(redo)[better_]
            Y[idx] = Z[better_]
            for key in r:
                r[key] = r[key].copy()
                r[key][idx] = rz[key][better_]
    return Y, r


def local_search(
    problem: PlanProblem,
    *,
    seed: int,
    seeds: Array | None = None,
    max_evaluations: int = 1000,
    patience: int = 25,
    sigma: float | None = None,
    tol: float = 1e-4,
    deadline: float | None = None,
    progress: Progress | None = None,
    timing: bool = True,
) -> Search:
    """Deterministic seeds, then CMA-ES on the path's shape, each candidate at its best
    uniform timing; stops on stagnation, convergence, the budget or the deadline.

    1. The starting candidates ``seeds`` (k, n_var) (e.g. a lower-order profile's plan)
       and the problem's own :meth:`~PlanProblem.seeds` are evaluated as one batch.
    2. CMA-ES (``cma``, ask/tell: each generation is one batch) starts at the best given
       seed (else the best of all; a given seed that is infeasible while another seed is
       feasible is first moved towards that one, to the first feasible of 1/64 ... 1/2 of
       the way, one batch) with step ``sigma`` (a fraction of each variable's box;
       default 0.002 with joint-space via-points, whose moves change the jerk a lot, from
       a feasible start, 0.05 from an infeasible one, 0.08 with Cartesian via-points), in
       the box normalised to [0, 1]. Every candidate is evaluated
       at its own optimal uniform time scaling (:func:`scale_timing`; the final exact
       scaling, torque included, is :func:`time_scale`), so the search works on the
       path's shape and the intervals' proportions. Candidates rank feasibility first
       (least total violation, then eq. 6.2). Randomness is a generator seeded by
       ``seed``: the result is the same to the bit.
    3. It stops when the best has not improved by more than ``tol`` (relative) over
       ``patience`` generations ("stagnation"), when CMA-ES's own tolerances are met
       ("converged"), after ``max_evaluations`` candidates ("evaluation budget"), at
       ``deadline`` (a :func:`time.perf_counter` instant, "time limit") or on Ctrl-C
       ("interrupted", after at least the seeds were evaluated).

    ``timing=False`` evaluates the candidates as they are (for problems that are not one
    transfer's, e.g. :class:`~cloudtraj.planning.multi.JointProblem`, which need only
    ``n_var``, ``xl``, ``xu``, ``evaluations``, ``evaluate(X)`` and ``seeds()``).

    Returns
    -------
    Search — ``x`` the best candidate (at its scaled timing), ``reason`` why it stopped,
        ``evaluations`` the candidates this search evaluated.
    """
    import time

    import cma

    from cloudtraj.planning.modes import ViaSpace

    def judge(X: Array, near: Array | None) -> tuple[Array, dict[str, Array]]:
        if timing:
            return _evaluate_scaled(problem, X, near)
        return X, problem.evaluate(X)

    e0 = problem.evaluations
    start = problem.seeds()
    if seeds is not None and len(seeds):
        start = np.vstack([np.clip(seeds, problem.xl, problem.xu), start])
    X, r = judge(start, None)
    k = better(r["F"], r["G"])
    best = _Best(X[k].copy(), float(r["F"][k]), float(_violation(r["G"][k])))
    # CMA-ES starts from the best given seed (a lower-order plan that may graze the margin
    # as this profile reproduces it: feasibility first brings it back nearby), else from
    # the best of all
    k0 = (
        better(r["F"][: len(seeds)], r["G"][: len(seeds)])
        if seeds is not None and len(seeds)
        else k
    )
    x0, ok0 = X[k0], bool(np.all(r["G"][k0] <= 0))
    if not ok0 and best.cv == 0:
        # the given seed grazes a constraint (a lower-order plan at the margin, reproduced
        # to 1e-4 rad): the first feasible point towards the best feasible seed is as
        # near it, and a feasible start for small steps
        frac = np.array([1 / 64, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2])[:, None]
        Xb, rb = judge((1 - frac) * x0 + frac * best.x, None)
        best.offer(Xb, rb["F"], rb["G"])
        okb = np.all(rb["G"] <= 0, axis=1)
        if okb.any():
            x0, ok0 = Xb[int(np.argmax(okb))], True
    span = problem.xu - problem.xl
    u0 = np.clip((x0 - problem.xl) / span, 0.0, 1.0)
    if sigma is None:
        # joint-space via-points move the jerk far more per unit of box: small steps
        # around a feasible start, larger ones to find feasibility around an infeasible one
        joint = getattr(problem, "via_space", None) == ViaSpace.JOINT
        sigma = (0.002 if ok0 else 0.05) if joint else 0.08
    rng = np.random.default_rng(seed)
    n = problem.n_var
    lam = 4 + int(3 * np.log(n))
    es = cma.CMAEvolutionStrategy(
        u0,
        sigma,
        {
            "bounds": [[0.0] * n, [1.0] * n],
            "popsize": lam,
            "seed": np.nan,
            "randn": lambda m, d: rng.standard_normal((m, d)),
            "verbose": -9,
            "tolx": 1e-6,
            "tolfun": 1e-9,
            "CMA_diagonal": True if n > 12 else 0,
        },
    )
    gen, since, ref = 0, 0, best.f if best.cv == 0 else np.inf
    reason = STOP_BUDGET
    if n == 1:  # the duration alone: its best timing is the optimum (scale_timing)
        return Search(best.x, None, 0, False, STOP_CONVERGED, problem.evaluations - e0)
    try:
        while True:
            if problem.evaluations - e0 >= max_evaluations:
                reason = STOP_BUDGET
                break
            if deadline is not None and time.perf_counter() >= deadline:
                reason = STOP_TIME
                break
            if es.stop():
                reason = STOP_CONVERGED
                break
            U = np.asarray(es.ask(), dtype=float)
            Xc = problem.xl + np.clip(U, 0.0, 1.0) * span
            Y, rc = judge(Xc, best.x)
            cv = _violation(rc["G"])
            fit = np.where(cv > 0, 1e9 * (1.0 + cv), rc["F"])
            es.tell(list(U), list(fit))
            best.offer(Y, rc["F"], rc["G"])
            gen += 1
            if best.cv == 0 and best.f < ref * (1 - tol):
                ref, since = best.f, 0
            else:
                since += 1
            if progress is not None:
                progress(gen, 0, best.f, best.cv == 0)
            if since >= patience and best.cv == 0:
                reason = STOP_STAGNATION
                break
    except KeyboardInterrupt:
        reason = STOP_INTERRUPT
        log.warning("interrupted after %d generations; returning the best so far", gen)
    return Search(best.x, None, gen, reason == STOP_INTERRUPT, reason, problem.evaluations - e0)
