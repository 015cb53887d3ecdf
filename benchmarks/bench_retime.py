"""Benchmark: cloudtraj ``retime`` against Ruckig and TOPP-RA (issues 15 and 26).

Sections (ours and the alternative side by side):

0. Published tasks (``shared/data/retime/published-tasks.yaml``): Fang 2020 T1 and T2
   (rest to rest, 6 joints) at α = 1, 0.999 and 0.99 against Ruckig's exact time and
   Fang's published times; at α < 1 the objective of our answer beside the α = 1
   answer's under the same objective (issue 26: never worse than what it already knows).
   Yu 2025 T4 (four waypoints) at α = 1 against Yu's 7.144 s, and (full run) two lower
   bounds: the shortest Ruckig chain a global search (differential evolution over every
   waypoint state) finds, and each joint alone through its own waypoints (issue 37).

1. Rest to rest, one segment: random 6-joint tasks with random limits; our α = 1 time
   against Ruckig's time-optimal time (target ≤ 1.05×; median and worst).
2. Multi-waypoint: random 6-joint paths with 3-8 waypoints, rest at both ends, IRB 6640
   velocity/acceleration limits, jmax = 10·amax. Ours (α = 1) against
   Ruckig chained through the same waypoints with the waypoint velocities our solver
   chose (target acceleration 0, and ours), and against TOPP-RA's time-optimal time
   (velocity and acceleration limits only, cubic spline through the waypoints over
   s ∈ [0, 1], ``ParametrizeConstAccel``). Targets: ≤ 1.02× (median) and ≤ 1.05×
   (worst) Ruckig chained with our states, ≤ 1.25× TOPP-RA.
3. Compute: median and 90th percentile wall time per 6-joint path with 5 waypoints on
   one core (BLAS and numba threads set to 1 before numpy is imported), α = 1 (and
   α = 0.999, not a target), beside TOPP-RA's for the same path.
4. Smoothness at α = 0.5: the previous retime (C⁴ B-spline, intervals free) gives a
   duration T and a jerk integral J; ours with ``duration=T`` gives J' (target J' ≤ J).

Every one of our trajectories is also checked: exact peaks and 1 ms samples within the
limits, and it passes the waypoints.

5. α monotonicity and "never worse" on the multi-waypoint paths: at α = 0.999 and 0.9,
   the count of paths where our answer scores worse, under its own objective, than the
   α = 1 answer, the count where it is shorter than the α = 1 answer (target 0), and
   the count where Ruckig chained through its waypoint states is shorter than α = 1 (a
   basin the α = 1 search missed).

Every one of our trajectories is checked at 0.1 ms samples too (velocity, acceleration,
jerk ≤ their limits, no tolerance).

Run: ``NUMBA_NUM_THREADS=1 taskset -c 0 python benchmarks/bench_retime.py`` (full counts:
1000 / 200 / 50 / 30 paths, several minutes) or ``--quick`` (100 / 30 / 10 / 5).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"  # one core: BLAS threads would fight for the machine

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from cloudtraj.trajectory._retime_bspline import retime_bspline  # noqa: E402
from cloudtraj.trajectory.retime import retime  # noqa: E402

VMAX = np.array([1.91, 1.57, 1.57, 3.31, 2.44, 4.09])
AMAX = np.array([5.44, 5.09, 7.29, 42.01, 27.0, 59.34])
JMAX = 10.0 * AMAX


def ruckig_time(q0, v0, a0, q1, v1, a1, vmax, amax, jmax) -> float:
    import ruckig

    n = len(q0)
    inp = ruckig.InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q0, v0, a0
    inp.target_position, inp.target_velocity, inp.target_acceleration = q1, v1, a1
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = vmax, amax, jmax
    traj = ruckig.Trajectory(n)
    res = ruckig.Ruckig(n).calculate(inp, traj)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return float("nan")
    return float(traj.duration)


def ruckig_chain(q, V, A, vmax, amax, jmax) -> float:
    return sum(
        ruckig_time(q[i], V[i], A[i], q[i + 1], V[i + 1], A[i + 1], vmax, amax, jmax)
        for i in range(q.shape[0] - 1)
    )


def toppra_solve(q, vmax, amax):
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    path = toppra.SplineInterpolator(np.linspace(0.0, 1.0, q.shape[0]), q)
    cons = [
        constraint.JointVelocityConstraint(np.stack([-vmax, vmax], axis=1)),
        constraint.JointAccelerationConstraint(np.stack([-amax, amax], axis=1)),
    ]
    inst = algo.TOPPRA(cons, path, parametrizer="ParametrizeConstAccel")
    return inst.compute_trajectory(0.0, 0.0)


def check(tr, q, vmax, amax, jmax) -> bool:
    """Exact peaks and 0.1 ms samples within the limits; passes the waypoints."""
    pk = tr.peaks()
    ok = bool(np.all(pk.qd <= vmax) and np.all(pk.qdd <= amax) and np.all(pk.qddd <= jmax))
    t = np.append(np.arange(0.0, float(tr.duration), 1e-4), float(tr.duration))
    s = tr.sample(t)
    ok &= bool(np.all(np.abs(s.qd) <= vmax) and np.all(np.abs(s.qdd) <= amax))
    ok &= bool(np.all(np.abs(s.qddd) <= jmax))
    ok &= bool(np.max(np.abs(tr(tr.info.waypoint_times) - q)) < 1e-9)
    return ok


def stats(r: np.ndarray) -> str:
    return f"median {np.median(r):.4f}  worst {np.max(r):.4f}  best {np.min(r):.4f}"


def section_rest_to_rest(count: int) -> None:
    rng = np.random.default_rng(1)
    ratios, bad = [], 0
    for _ in range(count):
        q0, q1 = rng.uniform(-2.5, 2.5, (2, 6))
        vmax = VMAX * rng.uniform(0.3, 2.0, 6)
        amax = AMAX * rng.uniform(0.3, 2.0, 6)
        jmax = amax * rng.uniform(2.0, 50.0, 6)
        tr = retime(np.stack([q0, q1]), vmax, amax, jmax, 1.0)
        z = np.zeros(6)
        tref = ruckig_time(q0, z, z, q1, z, z, vmax, amax, jmax)
        ratios.append(float(tr.duration) / tref)
        bad += not check(tr, np.stack([q0, q1]), vmax, amax, jmax)
    r = np.asarray(ratios)
    print(f"\n1. rest to rest, {count} random 6-joint tasks, random v/a/j limits")
    print(f"   ours / Ruckig time-optimal:  {stats(r)}   (target <= 1.05)")
    print(f"   limit or waypoint violations (exact peaks, 0.1 ms): {bad}")


TASKS = Path(__file__).resolve().parents[2] / "shared/data/retime/published-tasks.yaml"


def published_tasks() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """name -> (waypoints (m, 6) rad, limits (3, 6) rad/s, rad/s^2, rad/s^3)."""
    import yaml

    path = TASKS if TASKS.is_file() else Path("/work/shared/data/retime/published-tasks.yaml")
    out = {}
    for name, t in yaml.safe_load(path.read_text())["tasks"].items():
        if "limits_rad" in t:
            lim = np.array([t["limits_rad"][k] for k in ("velocity", "acceleration", "jerk")])
        else:
            lim = np.deg2rad([t["limits"][k] for k in ("velocity", "acceleration", "jerk")])
        q = np.array(t["waypoints_rad"]) if "waypoints_rad" in t else np.deg2rad(t["waypoints_deg"])
        out[name] = (np.asarray(q, dtype=float), np.asarray(lim, dtype=float))
    return out


def chain_global(q, lim, seeds=(0,), maxiter=300, popsize=20) -> float:
    """The shortest chain of Ruckig's exact segments through q found by a global search
    (scipy's differential evolution) over every interior waypoint's velocity and
    acceleration (as fractions of the limits), then the pattern search from it. Each
    segment between given states takes Ruckig's minimum time, so over all states this is
    the minimum time through the waypoints under the limits; the search is global in
    intent, not proven."""
    from scipy.optimize import differential_evolution

    from cloudtraj.trajectory._retime_chain import Chain

    m, n = q.shape
    ch = Chain(q, lim)
    scale = lim[:2].T[None]

    def states(x):
        X = np.zeros((m, n, 2))
        X[1:-1] = x.reshape(m - 2, n, 2) * scale
        return X

    def total(x):
        X = states(x)
        for i in range(1, m - 1):
            for j in range(n):
                if not ch.safe_joint(i, j, X[i, j, 0], X[i, j, 1]):
                    return 1e3
        t = float(np.sum(ch.times(X)))
        return t if np.isfinite(t) else 1e3

    best = None
    for seed in seeds:
        r = differential_evolution(
            total, [(-1.0, 1.0)] * (2 * n * (m - 2)), seed=seed, maxiter=maxiter,
            popsize=popsize, tol=1e-10, polish=False,
        )  # fmt: skip
        if best is None or r.fun < best.fun:
            best = r
    _, T, _, _ = ch.improve_states(states(best.x), max_calls=20_000)
    return float(np.sum(T))


def section_published(full: bool) -> None:
    z = np.zeros(6)
    print("\n0. published tasks (shared/data/retime/published-tasks.yaml)")
    tasks = published_tasks()
    for name, paper in (("fang2020_task1", "Fang 4.092 s"), ("fang2020_task2", "Fang 1.944 s")):
        W, (V, A, J) = tasks[name]
        ref = ruckig_time(W[0], z, z, W[1], z, z, V, A, J)
        fast = retime(W, V, A, J, 1.0)
        print(
            f"   {name}, alpha=1: ours {float(fast.duration):.3f} s | Ruckig {ref:.3f} s | "
            f"{paper}   limits at 0.1 ms: {'ok' if check(fast, W, V, A, J) else 'VIOLATED'}"
        )
        for a in (0.999, 0.99):
            tr = retime(W, V, A, J, a)
            jf = float(np.sum(fast.jerk_integral()))
            f_fast = a * 6 * float(fast.duration) + (1 - a) * jf
            print(
                f"   {name}, alpha={a}: ours {float(tr.duration):.3f} s, objective "
                f"{tr.info.objective:.4f} (returned: {tr.info.chosen}) | the alpha=1 answer "
                f"scores {f_fast:.4f}   "
                f"{'ok' if tr.info.objective <= f_fast * (1 + 1e-12) else 'WORSE'}"
            )
    W, lim = tasks["yu2025_task4"]
    V, A, J = lim
    t0 = time.perf_counter()
    fast = retime(W, V, A, J, 1.0)
    dt = time.perf_counter() - t0
    ok = check(fast, W, V, A, J)
    print(
        f"   yu2025_task4, alpha=1: ours {float(fast.duration):.3f} s ({dt * 1e3:.0f} ms) | "
        f"Yu 2025 7.144 s | limits at 0.1 ms: {'ok' if ok else 'VIOLATED'}"
    )
    for a in (0.999, 0.9):
        tr = retime(W, V, A, J, a)
        print(f"   yu2025_task4, alpha={a}: ours {float(tr.duration):.3f} s (>= alpha=1: "
              f"{'yes' if float(tr.duration) >= float(fast.duration) else 'NO'})")  # fmt: skip
    if not full:
        print("   (the lower bounds: full run only)")
        return
    # Lower bounds: every trajectory through the waypoints under the limits is a chain of
    # segments between its waypoint states, each no shorter than Ruckig's for those
    # states; a joint alone is a relaxation (its waypoint times need not be the others').
    glob = chain_global(W, lim, seeds=(0, 1))
    alone = [chain_global(W[:, j : j + 1], lim[:, j : j + 1], seeds=(0, 1), maxiter=500,
                          popsize=30) for j in range(6)]  # fmt: skip
    jb = int(np.argmax(alone))
    print(
        f"   yu2025_task4 bounds: the chain's global search (differential evolution, 2 "
        f"seeds) {glob:.3f} s; each joint alone (the same search on its own waypoints) "
        f"{', '.join(f'{t:.3f}' for t in alone)} s: joint {jb + 1} alone needs "
        f"{alone[jb]:.3f} s > 7.144 s. Ours is {float(fast.duration) / glob - 1:+.2%} "
        f"from the global search, {float(fast.duration) / alone[jb] - 1:+.2%} from the "
        "one-joint bound"
    )


def section_alpha(count: int) -> None:
    rng = np.random.default_rng(2)
    worse = {0.999: 0, 0.9: 0}
    faster = {0.999: 0, 0.9: 0}
    through = {0.999: 0, 0.9: 0}
    bad = 0
    for _ in range(count):
        m = int(rng.integers(3, 9))
        q = rng.uniform(-1.5, 1.5, (m, 6))
        fast = retime(q, VMAX, AMAX, JMAX, 1.0)
        T1 = float(fast.duration)
        J1 = float(np.sum(fast.jerk_integral()))
        for a in worse:
            tr = retime(q, VMAX, AMAX, JMAX, a)
            bad += not check(tr, q, VMAX, AMAX, JMAX)
            f1 = a * 6 * T1 + (1 - a) * J1
            worse[a] += tr.info.objective > f1 * (1 + 1e-12)
            faster[a] += float(tr.duration) < T1 * (1 - 1e-12)
            # Ruckig chained through the alpha < 1 answer's own waypoint states: a start
            # the alpha = 1 search does not have (it would need the alpha < 1 solve).
            c = ruckig_chain(q, tr.info.velocities, tr.info.accelerations, VMAX, AMAX, JMAX)
            through[a] += c < T1 * (1 - 1e-9)
    print(f"\n5. alpha < 1 against the alpha = 1 answer, {count} random paths (3-8 waypoints)")
    for a in worse:
        print(
            f"   alpha={a}: scores worse than the alpha=1 answer under its own objective: "
            f"{worse[a]} (target 0); shorter than alpha=1: {faster[a]} (target 0); "
            f"Ruckig chained through its waypoint states shorter than alpha=1: {through[a]}"
        )
    print(f"   limit or waypoint violations (exact peaks, 0.1 ms): {bad}")


def section_multi(count: int, knots: int | None, label: str) -> None:
    rng = np.random.default_rng(2)
    rows = []
    bad = 0
    for _ in range(count):
        m = int(rng.integers(3, 9))
        q = rng.uniform(-1.5, 1.5, (m, 6))
        tr = retime(q, VMAX, AMAX, JMAX, 1.0, knots=knots)
        bad += not check(tr, q, VMAX, AMAX, JMAX)
        V, A = tr.info.velocities, tr.info.accelerations
        c0 = ruckig_chain(q, V, np.zeros_like(A), VMAX, AMAX, JMAX)
        c1 = ruckig_chain(q, V, A, VMAX, AMAX, JMAX)
        tp = toppra_solve(q, VMAX, AMAX)
        ttp = float(tp.duration) if tp is not None else float("nan")
        rows.append((float(tr.duration), c0, c1, ttp))
    a = np.asarray(rows)
    print(f"\n2. multi-waypoint, {count} random 6-joint paths (3-8 waypoints), {label}")
    print(
        f"   mean duration s: ours {np.mean(a[:, 0]):.3f} | Ruckig chained (a=0) "
        f"{np.nanmean(a[:, 1]):.3f} | Ruckig chained (a=ours) {np.nanmean(a[:, 2]):.3f} | "
        f"TOPP-RA v/a {np.nanmean(a[:, 3]):.3f}"
    )
    for j, name, target in ((1, "Ruckig chained a=0", 1.0), (2, "Ruckig chained a=ours", 1.02)):
        r = a[:, 0] / a[:, j]
        print(
            f"   ours / {name:<22} {stats(r[np.isfinite(r)])}  "
            f"meets <= {target}: {np.mean(r <= target):.0%}"
        )
    print("   (issue 26 targets: ours / Ruckig chained a=ours: median <= 1.02, worst <= 1.05)")
    r = a[:, 0] / a[:, 3]
    print(
        f"   ours / {'TOPP-RA (no jerk limit)':<22} {stats(r[np.isfinite(r)])}  "
        f"meets <= 1.25: {np.mean(r <= 1.25):.0%}"
    )
    print(f"   limit or waypoint violations (exact peaks, 0.1 ms): {bad}")


def _best_of(fn, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def section_compute(count: int) -> None:
    rng = np.random.default_rng(3)
    ours, ours1, theirs = [], [], []
    for _ in range(count):
        q = rng.uniform(-1.5, 1.5, (5, 6))
        ours.append(_best_of(lambda q=q: retime(q, VMAX, AMAX, JMAX, 1.0)))
        ours1.append(_best_of(lambda q=q: retime(q, VMAX, AMAX, JMAX, 0.999), repeats=1))
        theirs.append(_best_of(lambda q=q: toppra_solve(q, VMAX, AMAX)))
    print(f"\n3. compute, {count} random 6-joint paths with 5 waypoints, one core, best of 3")
    for name, arr in (
        ("ours, alpha=1", ours),
        ("ours, alpha=0.999", ours1),
        ("TOPP-RA (v/a only, no jerk)", theirs),
    ):
        print(
            f"   {name:<32} median {np.median(arr) * 1e3:6.1f} ms   "
            f"90th percentile {np.percentile(arr, 90) * 1e3:6.1f} ms"
        )
    print("   (targets: alpha=1 <= 20 ms median, <= 50 ms 90th percentile (issue 26); "
          "alpha=0.999 <= 30 ms median (issue 37))")  # fmt: skip


def section_smooth(count: int) -> None:
    rng = np.random.default_rng(4)
    rows = []
    for _ in range(count):
        m = int(rng.integers(3, 7))
        q = rng.uniform(-1.5, 1.5, (m, 6))
        old = retime_bspline(q, VMAX, AMAX, JMAX, 0.5)
        T = float(old.duration)
        new = retime(q, VMAX, AMAX, JMAX, 0.5, duration=T)
        free = retime(q, VMAX, AMAX, JMAX, 0.5)
        rows.append(
            (
                float(np.sum(new.jerk_integral())) / float(np.sum(old.jerk_integral())),
                float(new.duration) / T,
                free.info.objective / old.info.objective,
            )
        )
    a = np.asarray(rows)
    print(f"\n4. smoothness at alpha = 0.5, {count} random paths (3-6 waypoints)")
    print(f"   jerk integral, ours at the previous retime's duration / previous: {stats(a[:, 0])}")
    print(f"   (our duration / previous duration: {stats(a[:, 1])})")
    print(f"   eq. 6.2 objective, ours (alpha=0.5, free) / previous: {stats(a[:, 2])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller counts (about a minute)")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    n1, n2, n3, n4 = (100, 30, 10, 5) if args.quick else (1000, 200, 50, 30)
    t0 = time.perf_counter()
    print("cloudtraj retime vs Ruckig (jerk-limited, time-optimal) and TOPP-RA (v/a only)")
    section_published(not args.quick)
    section_rest_to_rest(n1)
    section_multi(n2, None, "alpha=1 (Ruckig chain through improved waypoint states)")
    section_compute(n3)
    section_smooth(n4)
    section_alpha(n2)
    print(f"\n(total bench time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
