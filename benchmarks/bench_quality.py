"""Plan quality: cloudtraj's ``plan()`` against the pipeline a MoveIt user would pick instead.

Run: ``python benchmarks/bench_quality.py [--quick] [--sections speed,main,alpha1,seeds]
[--seeds 1] [--processes N] [--pairs M1-M2,...]``. Demo cell, station pairs M1->M2, M2->M3,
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

Every feasible plan of the run (every section) is also sampled at 0.1 ms: its peak
velocity, acceleration and torque over their limits, <= 1 when the limits hold between
the 1 ms verification's samples (issue 37, part 5); the summary counts the plans over.
speed
    The default ``plan()`` (seed 0, default options, 2 processes unless ``--processes``)
    on the 4 pairs x alpha 0.25 / 0.5 / 0.75 x B-spline and sextic: wall and CPU time
    (this process and its forked workers), evaluations, stop reason, objective against
    :data:`TODAY` (the default plan of main at cf9ca90, before the local search) and
    :data:`BEST_KNOWN`. Targets: median wall <= 1 s, worst <= 2 s; objective <= today's
    (or within 0.5 % where today's is the best known); B-spline <= sextic.
seeds
    Seeds 1-5 of the default ``plan()`` on the same 24 tasks, each against
    :data:`BEST_KNOWN`. Target: every seed within 1 %.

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
ALPHAS = (0.25, 0.5, 0.75)
PROFILES = ("bspline", "sextic-via")

#: The default plan() of main at cf9ca90 (GA 48 x 150, the B-spline after a whole sextic
#: GA, pattern search 300; seed 0, processes=1), measured 2026-12-20 19:11-19:50 UTC on the
#: shared 2-core machine (load 4-7, so the wall times are inflated; the CPU times less so):
#: (pair, alpha, profile) -> (eq. 6.2 objective, evaluations, CPU s). All feasible.
TODAY: dict[tuple[str, float, str], tuple[float, int, float]] = {}
TODAY.update(
    {
        ("M1-M2", 0.25, "bspline"): (7.196068, 23132, 36.7),
        ("M1-M2", 0.25, "sextic-via"): (7.336760, 7294, 9.5),
        ("M1-M2", 0.5, "bspline"): (12.715661, 25341, 25.6),
        ("M1-M2", 0.5, "sextic-via"): (12.239455, 7307, 9.0),
        ("M1-M2", 0.75, "bspline"): (15.012550, 26892, 30.7),
        ("M1-M2", 0.75, "sextic-via"): (15.353100, 7333, 8.8),
        ("M2-M3", 0.25, "bspline"): (6.593365, 15829, 26.9),
        ("M2-M3", 0.25, "sextic-via"): (6.594267, 7372, 10.7),
        ("M2-M3", 0.5, "bspline"): (10.980273, 15733, 26.5),
        ("M2-M3", 0.5, "sextic-via"): (10.981451, 7398, 14.6),
        ("M2-M3", 0.75, "bspline"): (13.714506, 15864, 30.2),
        ("M2-M3", 0.75, "sextic-via"): (13.715970, 7346, 12.7),
        ("M3-M4", 0.25, "bspline"): (7.927698, 15032, 37.0),
        ("M3-M4", 0.25, "sextic-via"): (7.927699, 7307, 21.6),
        ("M3-M4", 0.5, "bspline"): (13.202504, 15045, 43.6),
        ("M3-M4", 0.5, "sextic-via"): (13.202504, 7320, 18.5),
        ("M3-M4", 0.75, "bspline"): (16.490262, 15123, 35.8),
        ("M3-M4", 0.75, "sextic-via"): (16.490263, 7398, 18.0),
        ("M4-M1", 0.25, "bspline"): (11.223711, 32805, 65.2),
        ("M4-M1", 0.25, "sextic-via"): (13.997090, 7320, 31.6),
        ("M4-M1", 0.5, "bspline"): (18.016995, 32773, 90.9),
        ("M4-M1", 0.5, "sextic-via"): (23.308889, 7294, 30.0),
        ("M4-M1", 0.75, "bspline"): (23.664664, 25890, 52.8),
        ("M4-M1", 0.75, "sextic-via"): (29.116303, 7307, 18.7),
    }
)

#: The best objective known of each task (2026-12-20), the least of: TODAY ("today"); the
#: local search's default plan, seed 0 ("local s0", the first default version); and, on
#: M1-M2 and M4-M1 only (CPU time was short), long runs of the local search: 5,000
#: evaluations per profile (the B-spline's sextic warm start as many), a patience of 100
#: generations, the GA fallback as it then was, seed 0, processes=1 ("long"). M2-M3 and
#: M3-M4 had no long run: their best known is the better of the two searches' seed 0.
BEST_KNOWN: dict[tuple[str, float, str], float] = {}
BEST_KNOWN.update(
    {
        ("M1-M2", 0.25, "bspline"): 7.182478,  # long
        ("M1-M2", 0.25, "sextic-via"): 7.261424,  # long
        ("M1-M2", 0.5, "bspline"): 12.041665,  # long
        ("M1-M2", 0.5, "sextic-via"): 12.089431,  # long
        ("M1-M2", 0.75, "bspline"): 14.863249,  # long
        ("M1-M2", 0.75, "sextic-via"): 15.104371,  # long
        ("M2-M3", 0.25, "bspline"): 6.593365,  # today
        ("M2-M3", 0.25, "sextic-via"): 6.593772,  # local s0
        ("M2-M3", 0.5, "bspline"): 10.980273,  # today
        ("M2-M3", 0.5, "sextic-via"): 10.981025,  # local s0
        ("M2-M3", 0.75, "bspline"): 13.714506,  # today
        ("M2-M3", 0.75, "sextic-via"): 13.715636,  # local s0
        ("M3-M4", 0.25, "bspline"): 7.927687,  # local s0
        ("M3-M4", 0.25, "sextic-via"): 7.927687,  # local s0
        ("M3-M4", 0.5, "bspline"): 13.202504,  # local s0
        ("M3-M4", 0.5, "sextic-via"): 13.202504,  # local s0
        ("M3-M4", 0.75, "bspline"): 16.490254,  # local s0
        ("M3-M4", 0.75, "sextic-via"): 16.490254,  # local s0
        ("M4-M1", 0.25, "bspline"): 10.461468,  # long
        ("M4-M1", 0.25, "sextic-via"): 13.996053,  # long
        ("M4-M1", 0.5, "bspline"): 17.365483,  # long
        ("M4-M1", 0.5, "sextic-via"): 23.308555,  # long
        ("M4-M1", 0.75, "bspline"): 21.754591,  # long
        ("M4-M1", 0.75, "sextic-via"): 29.115086,  # long
    }
)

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
    fine: float = float("nan")  # the worst v, a, torque / limit at 0.1 ms samples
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


def fine_ratio(cell: Any, traj: Any) -> float:
    """The worst velocity, acceleration and torque (the plan's robot and load) / limit of
    a trajectory at 0.1 ms samples, its end included: <= 1 when the limits hold between
    the 1 ms verification's samples too (issue 37, part 5)."""
    T = float(traj.duration)
    t = np.append(np.arange(0.0, T, 1e-4), T)
    s = traj.sample(t)
    lim = cell.robot.limits
    tau = cell.robot.inverse_dynamics(s.q, s.qd, s.qdd)
    return max(
        float(np.max(np.abs(s.qd) / lim.velocity)),
        float(np.max(np.abs(s.qdd) / lim.acceleration)),
        float(np.max(np.abs(tau) / lim.torque)),
    )


def plan_row(cell: Any, pair: str, alpha: float, res: Any, method: str) -> Row:
    note = "" if res.feasible else "; ".join(res.violations[:1])[:90]
    T = float(res.execution_time_s)
    J = float(res.jerk_integral)
    if abs(objective(alpha, T, J) - float(res.objective)) > 1e-6 * max(1.0, abs(res.objective)):
        note += f" [res.objective {res.objective:.4f} differs]"
    r = Row(pair, alpha, method, T, J, float(res.wall_time_s), bool(res.feasible), note)
    r.t_over_topp = T / own_path_topp_time(cell, res.trajectory)
    if res.feasible:
        r.fine = fine_ratio(cell, res.trajectory)
        r.note += f"0.1 ms peak {r.fine:.4f}" + ("" if r.fine <= 1.0 else " OVER")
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


def _cpu() -> float:
    """CPU seconds of this process and its waited-for children (the forked workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed_plan(
    cell: Any, a: str, b: str, profile: str, alpha: float, seed: int, processes: int | None
) -> tuple[Any, float, float]:
    """One default plan(): (result, wall s, CPU s of this process and its workers)."""
    from cloudtraj import plan

    c0, w0 = _cpu(), time.perf_counter()
    res = plan(cell, a, b, profile=profile, alpha=alpha, seed=seed, processes=processes)
    return res, time.perf_counter() - w0, _cpu() - c0


def section_speed(cell: Any, processes: int | None) -> dict[str, Any]:
    """The default plan() on every task, timed; its objective against TODAY and BEST_KNOWN."""
    say("\n== speed: default plan() (seed 0) on 4 pairs x 3 alpha x 2 profiles ==")
    say(
        f"{'pair':<7} {'a':>4} {'profile':<10} {'eq6.2':>9} {'today':>9} {'vs today':>8} "
        f"{'best':>9} {'vs best':>8} {'wall s':>7} {'cpu s':>6} {'evals':>6} stop"
    )
    rows = []
    for a, b in PAIRS:
        pair = f"{a}-{b}"
        for alpha in ALPHAS:
            for profile in PROFILES:
                res, wall, cpu = timed_plan(cell, a, b, profile, alpha, 0, processes)
                _PLANS[(a, b, profile, alpha, 0, "default")] = res
                f = float(res.objective) if res.feasible else float("inf")
                today = TODAY.get((pair, alpha, profile), (float("nan"), 0, float("nan")))
                best = BEST_KNOWN.get((pair, alpha, profile), float("nan"))
                rows.append((pair, alpha, profile, f, today, best, wall, cpu, res))
                say(
                    f"{pair:<7} {alpha:4.2f} {profile:<10} {f:9.4f} {today[0]:9.4f} "
                    f"{100 * (f / today[0] - 1):+7.2f}% {best:9.4f} {100 * (f / best - 1):+7.2f}% "
                    f"{wall:7.2f} {cpu:6.2f} {res.search.evaluations:6d} "
                    f"{res.search.stop_reason} ({res.search.method})"
                )
    return {"rows": rows}


def section_seeds(cell: Any, quick: bool, processes: int | None) -> dict[str, Any]:
    """Seeds 1-5 of the default plan() on every task against BEST_KNOWN."""
    seeds = [1] if quick else [1, 2, 3, 4, 5]
    say(f"\n== seeds: default plan(), seeds {seeds}, against the best known ==")
    worst = -float("inf")
    out = {}
    for a, b in PAIRS:
        pair = f"{a}-{b}"
        for alpha in ALPHAS:
            for profile in PROFILES:
                objs = []
                for sd in seeds:
                    res = run_plan(cell, a, b, profile, alpha, sd, processes)
                    objs.append(float(res.objective) if res.feasible else float("inf"))
                best = BEST_KNOWN.get((pair, alpha, profile), min(objs))
                gaps = [o / best - 1 for o in objs]
                worst = max(worst, *gaps)
                out[(pair, alpha, profile)] = (best, objs)
                say(
                    f"{pair:<7} {alpha:4.2f} {profile:<10} best known {best:9.4f}; seeds: "
                    + " ".join(
                        f"{o:9.4f} ({100 * g:+.2f}%)" for o, g in zip(objs, gaps, strict=True)
                    )
                )
    say(
        f"seeds within 1 % of the best known on every task: "
        f"{'met' if worst <= 0.01 else 'MISSED'} (worst {100 * worst:+.2f} %)"
    )
    return out


def summary_speed(sp: dict[str, Any]) -> None:
    rows = sp["rows"]
    walls = [r[6] for r in rows]
    cpus = [r[7] for r in rows]
    med, worst = statistics.median(walls), max(walls)
    say(
        f"default plan() median wall <= 1 s and worst <= 2 s: "
        f"{'met' if med <= 1.0 and worst <= 2.0 else 'MISSED'} (median {med:.2f} s, worst "
        f"{worst:.2f} s over {len(walls)} plans; CPU median {statistics.median(cpus):.2f} s, "
        f"worst {max(cpus):.2f} s; load average {load()})"
    )
    lost = []
    for pair, alpha, profile, f, today, best, *_ in rows:
        t = today[0]
        ok = f <= t * (1 + 1e-9) or (t <= best * (1 + 1e-9) and f <= t * 1.005)
        if not ok:
            lost.append(f"{pair} {alpha} {profile} {100 * (f / t - 1):+.2f}%")
    say(
        f"objective <= today's default plan's (or within 0.5 % where today's is the best "
        f"known) on every task: {'met' if not lost else 'MISSED'} ({len(lost)} of "
        f"{len(rows)} lost{': ' + ', '.join(lost) if lost else ''})"
    )
    by = {(r[0], r[1], r[2]): r[3] for r in rows}
    bs = [
        f"{p} {a}: {100 * (by[(p, a, 'bspline')] / by[(p, a, 'sextic-via')] - 1):+.3f}%"
        for (p, a, prof) in by
        if prof == "bspline" and by[(p, a, "bspline")] > by[(p, a, "sextic-via")] * (1 + 1e-9)
    ]
    say(
        f"B-spline <= sextic on every pair and alpha (default plan): "
        f"{'met' if not bs else 'MISSED'} ({len(bs)} lost{': ' + ', '.join(bs) if bs else ''})"
    )


# ---------------------------------------------------------------------------- summary
def summary(cell: Any, rows: list[Row], a1: list[Row], sp: dict[str, Any] | None) -> None:
    say("\n== final table ==")
    say(HEADER)
    for r in rows + a1:
        say(r.line())
    say("\n== targets ==")
    if sp:
        summary_speed(sp)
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
    fine = [(k, fine_ratio(cell, res.trajectory)) for k, res in _PLANS.items() if res.feasible]
    if fine:
        over = [k for k, f in fine if not f <= 1.0]
        say(
            f"v, a and torque limits hold at 0.1 ms on every feasible plan of this run: "
            f"{'met' if not over else 'MISSED'} ({len(over)} of {len(fine)} over; worst "
            f"{max(f for _, f in fine):.5f}{'; ' + str(over[:3]) if over else ''})"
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 seed, alpha 0.75, shorter long run")
    ap.add_argument("--sections", default="speed,main,alpha1,seeds")
    ap.add_argument("--seeds", default="1", help="seeds of the main and alpha1 sections")
    ap.add_argument("--processes", type=int, default=None, help="passed to plan()")
    ap.add_argument("--pairs", default="", help="e.g. M1-M2,M4-M1 (default: all 4)")
    args = ap.parse_args()
    if args.pairs:
        PAIRS[:] = [tuple(p.split("-")) for p in args.pairs.split(",")]
    warnings.filterwarnings("ignore")
    sections = {s.strip() for s in args.sections.split(",")}
    seeds = [int(s) for s in args.seeds.split(",")]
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
    sp = section_speed(cell, args.processes) if "speed" in sections else None
    rows = section_main(cell, alphas, seeds, args.processes) if "main" in sections else []
    a1 = section_alpha1(cell, seeds, args.processes) if "alpha1" in sections else []
    if "seeds" in sections:
        section_seeds(cell, args.quick, args.processes)
    summary(cell, rows, a1, sp)
    say(f"\ntotal {time.perf_counter() - t0:.0f} s; load average {load()} at the end")


if __name__ == "__main__":
    sys.exit(main())
