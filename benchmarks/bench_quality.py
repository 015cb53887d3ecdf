"""Plan quality: cloudtraj's ``plan()`` against the pipeline a MoveIt user would pick instead.

Run: ``python benchmarks/bench_quality.py [--quick] [--sections main,alpha1,seeds]
[--seeds 1] [--processes N] [--long-seeds 1]``. Demo cell, station pairs M1->M2, M2->M3,
M3->M4, M4->M1. Sections:

main
    For each pair and alpha in {0.25, 0.5, 0.75} (``--quick``: 0.75 only), side by side:

    - cloudtraj ``plan(cell, a, b, profile=P, alpha=alpha, seed=s)`` with default options,
      P = "bspline" (the default) and "sextic-via";
    - OMPL RRT-Connect + ``simplifySolution`` + TOPP-RA (velocity, acceleration, torque);
    - OMPL + ``cloudtraj.retime`` (the same simplified waypoints).

    Columns: execution time T (s), jerk integral J = sum_j int q'''_j^2 dt (rad^2/s^5),
    the eq. 6.2 objective alpha*N*T + (1-alpha)*J (N = 6 joints), planning wall time (s),
    feasibility at the 1 ms verification (``cloudtraj.planning.verify.verify``; the first
    violation is printed for a failure), and T / T_topp: the plan's time over TOPP-RA's
    time-optimal retiming (v, a, torque) of the plan's own path.
alpha1
    ``plan(..., alpha=1.0)`` (B-spline and sextic) time over TOPP-RA's time-optimal time
    on the plan's own path. Target <= 1.15.
seeds
    B-spline, alpha = 0.75: seeds 1-5 with default options against the best known
    objective of the task: the best of long runs ``PlanOptions(pop_size=96,
    generations=600, refine_iterations=1500)`` over ``--long-seeds`` seeds and of the
    default seeds themselves (``--quick``: seed 1, long run 64 x 300, refine 800).

OMPL pipeline details. State space: ``RealVectorStateSpace(6)`` with the robot's joint
bounds. Validity: cloudtraj's own check ``cell.check(q[None]).collision[0]`` (precise
phase, margin = ``cell.margin``). Motion validation: OMPL's discrete validator at a
resolution of 0.01 rad (``setStateValidityCheckingResolution(0.01 / maximum extent)``, the
extent being the L2 diagonal of the joint box). Planner ``RRTConnect`` (default range),
``solve(1.0)`` (1 s time limit), then ``simplifySolution()``. Seeding: OMPL's RNG seed is
process-global and can only be set before its first use, so every OMPL run happens in a
forked child process that calls ``ompl.util.RNG.setSeed(seed)`` first; each run is
repeated once to check that the waypoints are reproduced bit for bit.

TOPP-RA: ``toppra.SplineInterpolator`` (cubic, ``bc_type="clamped"``) through the
waypoints over the cumulative L2 joint distance; ``JointVelocityConstraint``,
``JointAccelerationConstraint``, ``JointTorqueConstraint`` (inverse dynamics =
``cell.robot.inverse_dynamics``, torque limits ``cell.robot.limits.torque``, no friction);
algorithm ``TOPPRA`` with its default grid and its default parametrizer (a cubic spline in
time through the grid points), from rest to rest. Its jerk integral is exact: the third
derivative of that cubic spline (piecewise constant), squared and integrated. TOPP-RA
imposes the limits at its grid points only; the 1 ms verification says whether they hold in
between, and whether the spline through the waypoints (not the straight segments OMPL
checked) is collision-free.

``cloudtraj.retime``: jmax = 10 x the acceleration limits (rad/s^3, a stated choice), a
torque constraint (|tau| / limit - 1 <= 0 per joint, on 200 samples uniform in time) passed
as ``constraint``; time and jerk exact from the quintic B-spline, verified at 1 ms. The
B-spline passes through the waypoints but not along OMPL's straight segments.

The plan's own path for T / T_topp: the plan's trajectory sampled at 2,000 instants,
re-sampled at 80 points evenly spaced in cumulative L2 joint distance, cubic spline
(clamped) over that distance, TOPP-RA as above.

Timings are wall-clock on a shared machine; the load average is printed at the start and
at the end (wall times are inflated when the load exceeds the core count).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

PAIRS = [("M1", "M2"), ("M2", "M3"), ("M3", "M4"), ("M4", "M1")]  # --pairs may narrow it
N_JOINTS = 6
OMPL_TIME_LIMIT = 1.0  # s
OMPL_RESOLUTION = 0.01  # rad, L2 in joint space
JERK_FACTOR = 10.0  # jmax = 10 * amax for cloudtraj.retime


def load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def say(*a: Any) -> None:
    print(*a, flush=True)


def objective(alpha: float, T: float, J: float) -> float:
    """Eq. 6.2: alpha * N * T + (1 - alpha) * J."""
    return alpha * N_JOINTS * T + (1.0 - alpha) * J


@dataclass
class Row:
    pair: str
    alpha: float
    method: str
    T: float
    J: float
    wall: float
    feasible: bool
    note: str = ""
    t_over_topp: float = float("nan")
    obj: float = field(init=False)

    def __post_init__(self) -> None:
        self.obj = objective(self.alpha, self.T, self.J)

    def line(self) -> str:
        feas = "yes" if self.feasible else "NO"
        r = "" if math.isnan(self.t_over_topp) else f"{self.t_over_topp:6.2f}"
        return (
            f"{self.pair:<7} {self.alpha:4.2f} {self.method:<16} {self.T:7.3f} {self.J:11.2f} "
            f"{self.obj:10.3f} {self.wall:8.2f} {feas:>4} {r:>6}  {self.note}"
        )


HEADER = (
    f"{'pair':<7} {'a':>4} {'method':<16} {'T s':>7} {'J rad2/s5':>11} {'eq6.2':>10} "
    f"{'wall s':>8} {'feas':>4} {'T/Ttop':>6}  note"
)


# ------------------------------------------------------------------------------ OMPL
def _ompl_child(conn: Any, cell: Any, qa: np.ndarray, qb: np.ndarray, seed: int) -> None:
    """Run in a forked child: seed OMPL's global RNG, RRT-Connect, simplify, send waypoints."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.RNG.setSeed(seed)
    ou.setLogLevel(ou.LOG_ERROR)
    lim = cell.robot.limits
    n = cell.robot.n_joints
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for j in range(n):
        bounds.setLow(j, float(lim.lower[j]))
        bounds.setHigh(j, float(lim.upper[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    calls = [0]

    def valid(s: Any) -> bool:
        calls[0] += 1
        q = np.array([s[j] for j in range(n)])
        return not bool(cell.check(q[None], names=False).collision[0])

    ss.setStateValidityChecker(valid)
    space.setup()
    ss.getSpaceInformation().setStateValidityCheckingResolution(
        OMPL_RESOLUTION / space.getMaximumExtent()
    )
    st, gl = space.allocState(), space.allocState()
    for j in range(n):
        st[j], gl[j] = float(qa[j]), float(qb[j])
    ss.setStartAndGoalStates(st, gl)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    t0 = time.perf_counter()
    solved = bool(ss.solve(OMPL_TIME_LIMIT))
    exact = solved and bool(ss.haveExactSolutionPath())
    t_solve = time.perf_counter() - t0
    W = None
    if exact:
        raw = ss.getSolutionPath().getStateCount()
        ss.simplifySolution()
        p = ss.getSolutionPath()
        W = np.array([[p.getState(i)[j] for j in range(n)] for i in range(p.getStateCount())])
    else:
        raw = 0
    wall = time.perf_counter() - t0
    conn.send({"W": W, "wall": wall, "solve": t_solve, "raw": raw, "calls": calls[0]})
    conn.close()
    os._exit(0)  # skip nanobind's leak report at interpreter exit


def ompl_path(cell: Any, qa: np.ndarray, qb: np.ndarray, seed: int) -> dict[str, Any]:
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_ompl_child, args=(child, cell, qa, qb, seed))
    p.start()
    child.close()
    out = parent.recv()
    p.join()
    return out


# ---------------------------------------------------------------------------- TOPP-RA
def toppra_retime(cell: Any, s: np.ndarray, W: np.ndarray) -> tuple[Any, float]:
    """TOPP-RA (v, a, torque) on the clamped cubic spline through W over s. (traj, wall)."""
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    robot = cell.robot
    lim = robot.limits
    t0 = time.perf_counter()
    path = toppra.SplineInterpolator(s, W, bc_type="clamped")
    cons = [
        constraint.JointVelocityConstraint(np.stack([-lim.velocity, lim.velocity], axis=1)),
        constraint.JointAccelerationConstraint(
            np.stack([-lim.acceleration, lim.acceleration], axis=1)
        ),
        constraint.JointTorqueConstraint(
            lambda q, qd, qdd: robot.inverse_dynamics(q, qd, qdd),
            np.stack([-lim.torque, lim.torque], axis=1),
            np.zeros(robot.n_joints),
        ),
    ]
    inst = algo.TOPPRA(cons, path)
    traj = inst.compute_trajectory(0.0, 0.0)
    return traj, time.perf_counter() - t0


def toppra_jerk(traj: Any) -> float:
    """Exact sum_j int q'''^2 dt of TOPP-RA's cubic-spline trajectory."""
    c = traj.cspl.c  # (4, m, n): cubic coefficient first
    h = np.diff(traj.cspl.x)
    return float(np.sum((6.0 * c[0]) ** 2 * h[:, None]))


def verify_samples(cell: Any, T: float, fn: Any) -> Any:
    from cloudtraj.planning.verify import verify

    t = np.linspace(0.0, T, int(np.ceil(T / 1e-3)) + 1)
    q, qd, qdd = fn(t)
    return verify(cell, t, q, qd, qdd)


def ver_note(ver: Any) -> str:
    """Clearance when feasible; else every violated kind, worst first, then the first one."""
    if ver.feasible:
        return f"clear {1e3 * ver.min_clearance_m:.1f} mm"
    kinds = ", ".join(dict.fromkeys(v.constraint for v in ver.violations))
    coll = "" if ver.collision_free else " COLLISION"
    return f"fails: {kinds}{coll}; {ver.violations[0].message()[:80]}"


def own_path_topp_time(cell: Any, traj: Any) -> float:
    """TOPP-RA's time-optimal time (v, a, torque) on a trajectory's own geometric path."""
    T = float(traj.duration)
    t = np.linspace(0.0, T, 2000)
    q = np.asarray(traj.sample(t).q)
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(d) > 1e-12])
    q, d = q[keep], d[keep]
    ds = np.linspace(0.0, d[-1], 80)
    W = np.stack([np.interp(ds, d, q[:, j]) for j in range(q.shape[1])], axis=1)
    try:
        tr, _ = toppra_retime(cell, ds, W)
    except Exception:  # noqa: BLE001 - report as NaN
        return float("nan")
    return float("nan") if tr is None else float(tr.duration)


# --------------------------------------------------------------------------- cloudtraj
_PLANS: dict[tuple[Any, ...], Any] = {}


def run_plan(
    cell: Any,
    a: str,
    b: str,
    profile: str,
    alpha: float,
    seed: int,
    processes: int | None,
    opts: Any = None,
    key: str = "default",
) -> Any:
    from cloudtraj import plan

    k = (a, b, profile, alpha, seed, key)
    if k not in _PLANS:
        _PLANS[k] = plan(
            cell, a, b, profile=profile, alpha=alpha, seed=seed, options=opts, processes=processes
        )
    return _PLANS[k]


def plan_row(cell: Any, pair: str, alpha: float, res: Any, method: str) -> Row:
    note = "" if res.feasible else "; ".join(res.violations[:1])[:90]
    T = float(res.execution_time_s)
    J = float(res.jerk_integral)
    if abs(objective(alpha, T, J) - float(res.objective)) > 1e-6 * max(1.0, abs(res.objective)):
        note += f" [res.objective {res.objective:.4f} differs]"
    r = Row(pair, alpha, method, T, J, float(res.wall_time_s), bool(res.feasible), note)
    r.t_over_topp = T / own_path_topp_time(cell, res.trajectory)
    return r


# -------------------------------------------------------------------------- sections
def section_main(
    cell: Any, alphas: list[float], seeds: list[int], processes: int | None
) -> list[Row]:
    from cloudtraj import retime

    lim = cell.robot.limits
    robot = cell.robot
    jmax = JERK_FACTOR * lim.acceleration

    def torque_margin(spline: Any) -> np.ndarray:
        t = np.linspace(0.0, float(spline.duration), 200)
        s = spline.sample(t)
        tau = robot.inverse_dynamics(s.q, s.qd, s.qdd)
        return np.max(np.abs(tau) / lim.torque, axis=0) - 1.0

    rows: list[Row] = []
    say("\n== main: cloudtraj plan() vs OMPL RRT-Connect pipelines ==")
    say(HEADER)
    for a, b in PAIRS:
        pair = f"{a}-{b}"
        qa, qb = cell.station_q(a), cell.station_q(b)
        for seed in seeds:
            om = ompl_path(cell, qa, qb, seed)
            again = ompl_path(cell, qa, qb, seed)
            same = (om["W"] is None and again["W"] is None) or (
                om["W"] is not None
                and again["W"] is not None
                and om["W"].shape == again["W"].shape
                and bool(np.array_equal(om["W"], again["W"]))
            )
            W = om["W"]
            got = "no exact solution" if W is None else f"{om['raw']} -> {len(W)} waypoints"
            say(
                f"# {pair} seed {seed}: OMPL {got}, solve {om['solve']:.2f} s, "
                f"solve+simplify {om['wall']:.2f} s, "
                f"{om['calls']} validity checks; same seed reproduced: {'yes' if same else 'NO'}"
            )
            topp = None
            if W is not None:
                s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
                try:
                    tr, tw = toppra_retime(cell, s, W)
                except Exception as exc:  # noqa: BLE001 - report, do not crash
                    tr, tw = None, 0.0
                    say(f"# TOPP-RA error: {type(exc).__name__}: {exc}")
                if tr is not None:
                    T = float(tr.duration)
                    ver = verify_samples(cell, T, lambda t, tr=tr: (tr(t), tr(t, 1), tr(t, 2)))
                    topp = (T, toppra_jerk(tr), om["wall"] + tw, ver)
            for alpha in alphas:
                for profile, label in (
                    ("bspline", "cloudtraj bspl"),
                    ("sextic-via", "cloudtraj sext"),
                ):
                    res = run_plan(cell, a, b, profile, alpha, seed, processes)
                    r = plan_row(cell, pair, alpha, res, f"{label} s{seed}")
                    rows.append(r)
                    say(r.line())
                if topp is None:
                    r = Row(pair, alpha, f"ompl+toppra s{seed}", *(float("nan"),) * 3, False)
                    r.note = "no OMPL path or TOPP-RA failed"
                else:
                    T, J, wall, ver = topp
                    r = Row(pair, alpha, f"ompl+toppra s{seed}", T, J, wall, ver.feasible)
                    r.note = ver_note(ver)
                    r.t_over_topp = 1.0
                rows.append(r)
                say(r.line())
                if W is None:
                    r = Row(pair, alpha, f"ompl+retime s{seed}", *(float("nan"),) * 3, False)
                    r.note = "no OMPL path"
                else:
                    t0 = time.perf_counter()
                    try:
                        sp = retime(
                            W, lim.velocity, lim.acceleration, jmax, alpha, constraint=torque_margin
                        )
                    except Exception as exc:  # noqa: BLE001 - report, do not crash
                        sp = None
                        err = f"{type(exc).__name__}: {exc}"
                    rw = time.perf_counter() - t0
                    if sp is None:
                        r = Row(pair, alpha, f"ompl+retime s{seed}", *(float("nan"),) * 3, False)
                        r.note = err[:90]
                    else:
                        T = float(sp.duration)

                        def fn(t: np.ndarray, sp: Any = sp) -> tuple[Any, Any, Any]:
                            x = sp.sample(t)
                            return x.q, x.qd, x.qdd

                        ver = verify_samples(cell, T, fn)
                        r = Row(
                            pair,
                            alpha,
                            f"ompl+retime s{seed}",
                            T,
                            float(sp.info.jerk_term),
                            om["wall"] + rw,
                            ver.feasible,
                            ver_note(ver),
                        )
                        r.t_over_topp = T / own_path_topp_time(cell, sp)
                rows.append(r)
                say(r.line())
    return rows


def section_alpha1(cell: Any, seeds: list[int], processes: int | None) -> list[Row]:
    rows: list[Row] = []
    say("\n== alpha = 1: plan time over TOPP-RA time-optimal on the plan's own path ==")
    say(HEADER)
    for a, b in PAIRS:
        for seed in seeds:
            for profile, label in (("bspline", "cloudtraj bspl"), ("sextic-via", "cloudtraj sext")):
                res = run_plan(cell, a, b, profile, 1.0, seed, processes)
                r = plan_row(cell, f"{a}-{b}", 1.0, res, f"{label} s{seed}")
                rows.append(r)
                say(r.line())
    return rows


def section_seeds(
    cell: Any, quick: bool, processes: int | None, long_seeds: list[int]
) -> dict[str, tuple[float, list[float], list[float]]]:
    from cloudtraj import PlanOptions

    alpha = 0.75
    seeds = [1] if quick else [1, 2, 3, 4, 5]
    long_opts = (
        PlanOptions(pop_size=64, generations=300, refine_iterations=800)
        if quick
        else PlanOptions(pop_size=96, generations=600, refine_iterations=1500)
    )
    desc = (
        f"pop_size={long_opts.pop_size}, generations={long_opts.generations}, "
        f"refine_iterations={long_opts.refine_iterations}, seeds {long_seeds}"
    )
    say(
        f"\n== seeds: B-spline, alpha = {alpha}, default seeds {seeds} vs best known "
        f"(best of the long runs [{desc}] and of the default seeds) =="
    )
    out: dict[str, tuple[float, list[float], list[float]]] = {}
    for a, b in PAIRS:
        pair = f"{a}-{b}"
        objs, feas = [], []
        for s in seeds:
            res = run_plan(cell, a, b, "bspline", alpha, s, processes)
            objs.append(float(res.objective) if res.feasible else float("inf"))
            feas.append(res.feasible)
            say(
                f"{pair} seed {s}: objective {res.objective:.4f} feasible {res.feasible} "
                f"wall {res.wall_time_s:.1f} s"
            )
        longs = []
        for s in long_seeds:
            res = run_plan(cell, a, b, "bspline", alpha, s, processes, long_opts, "long")
            longs.append(float(res.objective) if res.feasible else float("inf"))
            say(
                f"{pair} long run seed {s}: objective {res.objective:.4f} feasible "
                f"{res.feasible} wall {res.wall_time_s:.1f} s"
            )
        best = min(objs + longs)
        out[pair] = (best, objs, longs)
        gaps = " ".join(f"{100 * (o / best - 1):+.2f}%" for o in objs)
        src = "a long run" if min(longs) <= min(objs) else "a default seed"
        say(f"{pair}: best known {best:.4f} (from {src}); seeds 1-{len(seeds)} over it: {gaps}")
    return out


# ---------------------------------------------------------------------------- summary
def summary(rows: list[Row], a1: list[Row], seeds: dict[str, Any] | None) -> None:
    say("\n== final table ==")
    say(HEADER)
    for r in rows + a1:
        say(r.line())
    say("\n== targets ==")
    main = [r for r in rows if r.alpha < 1.0]
    if main:
        worst, misses, excl, n = -float("inf"), 0, 0, 0
        worst_all, misses_all = -float("inf"), 0
        bs_worst, bs_miss = -float("inf"), 0
        for pair in dict.fromkeys(r.pair for r in main):
            for alpha in sorted({r.alpha for r in main}):
                g = [r for r in main if r.pair == pair and r.alpha == alpha]
                ours = [r for r in g if r.method.startswith("cloudtraj bspl")]
                sext = [r for r in g if r.method.startswith("cloudtraj sext")]
                theirs = [r for r in g if r.method.startswith("ompl")]
                for o in ours:
                    for t in theirs:
                        if not math.isnan(t.obj):
                            m = (o.obj / t.obj - 1) if o.feasible else float("inf")
                            worst_all = max(worst_all, m)
                            misses_all += m > 0
                        if not t.feasible:
                            excl += 1
                            continue
                        n += 1
                        m = (o.obj / t.obj - 1) if o.feasible else float("inf")
                        worst = max(worst, m)
                        misses += m > 0
                    for sx in sext:
                        m = (o.obj / sx.obj - 1) if o.feasible else float("inf")
                        bs_worst = max(bs_worst, m)
                        bs_miss += m > 0
        say(
            f"cloudtraj (B-spline) objective <= OMPL pipelines' on every pair and alpha: "
            f"{'met' if misses == 0 else 'MISSED'} ({misses} of {n} comparisons lost; worst "
            f"margin {100 * worst:+.1f} %; {excl} infeasible OMPL results excluded; counting "
            f"them too: {misses_all} lost, worst {100 * worst_all:+.1f} %)"
        )
        walls = [r.wall for r in main if r.method.startswith("cloudtraj bspl")]
        med = statistics.median(walls)
        say(
            f"median plan() wall time (B-spline, default options) <= 2 s: "
            f"{'met' if med <= 2.0 else 'MISSED'} (median {med:.2f} s over {len(walls)} plans, "
            f"range {min(walls):.2f}-{max(walls):.2f} s; load average {load()})"
        )
        say(
            f"B-spline objective <= sextic's on every pair and alpha: "
            f"{'met' if bs_miss == 0 else 'MISSED'} ({bs_miss} lost; worst margin "
            f"{100 * bs_worst:+.1f} %)"
        )
    if a1:
        bs = [r for r in a1 if r.method.startswith("cloudtraj bspl")]
        ratios = [r.t_over_topp for r in bs]
        worst = max(ratios)
        infeas = sum(not r.feasible for r in bs)
        say(
            f"alpha = 1 plan time / TOPP-RA time-optimal <= 1.15 (B-spline): "
            f"{'met' if worst <= 1.15 and infeas == 0 else 'MISSED'} (worst {worst:.2f}, "
            f"{' '.join(f'{x:.2f}' for x in ratios)}; {infeas} infeasible)"
        )
    if seeds:
        worst = max(max(o / best - 1 for o in objs) for best, objs, _ in seeds.values())
        n_seeds = max(len(objs) for _, objs, _ in seeds.values())
        from_long = sum(min(longs) <= min(objs) for _, objs, longs in seeds.values())
        caveat = (
            "; with one seed and the best known not from a long run this is trivially met"
            if n_seeds == 1 and from_long == 0
            else ""
        )
        say(
            f"seeds within 1 % of the best known objective on all {len(seeds)} pairs: "
            f"{'met' if worst <= 0.01 else 'MISSED'} (worst {100 * worst:+.2f} % over "
            f"{n_seeds} seed(s); best known from a long run on {from_long} of {len(seeds)} "
            f"pairs{caveat})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed, alpha 0.75, shorter long run")
    ap.add_argument("--sections", default="main,alpha1,seeds")
    ap.add_argument("--seeds", default="1", help="seeds of the main and alpha1 sections")
    ap.add_argument("--long-seeds", default="1", help="seeds of the long runs (seeds section)")
    ap.add_argument("--processes", type=int, default=None, help="passed to plan()")
    ap.add_argument("--pairs", default="", help="e.g. M1-M2,M4-M1 (default: all 4)")
    args = ap.parse_args()
    if args.pairs:
        PAIRS[:] = [tuple(p.split("-")) for p in args.pairs.split(",")]
    warnings.filterwarnings("ignore")
    sections = {s.strip() for s in args.sections.split(",")}
    seeds = [int(s) for s in args.seeds.split(",")]
    long_seeds = [int(s) for s in args.long_seeds.split(",")]
    if args.quick:
        seeds = seeds[:1]
    alphas = [0.75] if args.quick else [0.25, 0.5, 0.75]

    from cloudtraj import Workcell

    t0 = time.perf_counter()
    say(
        f"demo cell, pairs {', '.join(f'{a}->{b}' for a, b in PAIRS)}; {os.cpu_count()} CPUs; "
        f"load average {load()} at the start; quick={args.quick}; seeds {seeds}; alphas {alphas}"
    )
    cell = Workcell.demo()
    say(f"margin {cell.margin} m; retime jmax = {JERK_FACTOR:g} x amax")
    # warm the numba caches so the first plan's wall time is not a compile
    run_plan(cell, "M1", "M2", "quintic", 0.5, 0, args.processes)
    rows = section_main(cell, alphas, seeds, args.processes) if "main" in sections else []
    a1 = section_alpha1(cell, seeds, args.processes) if "alpha1" in sections else []
    sd = (
        section_seeds(cell, args.quick, args.processes, long_seeds) if "seeds" in sections else None
    )
    summary(rows, a1, sd)
    say(f"\ntotal {time.perf_counter() - t0:.0f} s; load average {load()} at the end")


if __name__ == "__main__":
    sys.exit(main())
