"""Benchmark: cloudtraj ``retime`` against Ruckig and TOPP-RA (issue 15's targets).

Sections (ours and the alternative side by side):

1. Rest to rest, one segment: random 6-joint tasks with random limits; our α = 1 time
   against Ruckig's time-optimal time (target ≤ 1.05×; median and worst).
2. Multi-waypoint: random 6-joint paths with 3-8 waypoints, rest at both ends, IRB 6640
   velocity/acceleration limits, jmax = 10·amax. Ours (α = 1) against
   Ruckig chained through the same waypoints with the waypoint velocities our solver
   chose (target acceleration 0, and ours), and against TOPP-RA's time-optimal time
   (velocity and acceleration limits only, cubic spline through the waypoints over
   s ∈ [0, 1], ``ParametrizeConstAccel``). Targets: ≤ Ruckig chained, ≤ 1.25× TOPP-RA.
   The same paths with ``knots=1`` (no extra knot: one quintic per interval) and, on a
   few of them, ``knots=3``.
3. Compute: median wall time per 6-joint path with 5 waypoints on one core (BLAS
   threads set to 1 before numpy is imported), default and ``knots=1``, beside
   TOPP-RA's for the same path.
4. Smoothness at α = 0.5: the previous retime (C⁴ B-spline, intervals free) gives a
   duration T and a jerk integral J; ours with ``duration=T`` gives J' (target J' ≤ J).

Every one of our trajectories is also checked: exact peaks and 1 ms samples within the
limits, and it passes the waypoints.

Run: ``python benchmarks/bench_retime.py`` (full counts: 1000 / 200 / 50 / 30 paths,
a few minutes) or ``--quick`` (100 / 30 / 10 / 5).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core: BLAS threads would fight for the machine

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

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
    """Exact peaks and 1 ms samples within the limits; passes the waypoints."""
    pk = tr.peaks()
    ok = bool(np.all(pk.qd <= vmax) and np.all(pk.qdd <= amax) and np.all(pk.qddd <= jmax))
    t = np.arange(0.0, float(tr.duration), 1e-3)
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
    print(f"   limit or waypoint violations (exact peaks, 1 ms): {bad}")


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
    for j, name, target in ((1, "Ruckig chained a=0", 1.0), (2, "Ruckig chained a=ours", 1.0)):
        r = a[:, 0] / a[:, j]
        print(
            f"   ours / {name:<22} {stats(r[np.isfinite(r)])}  "
            f"meets <= {target}: {np.mean(r <= target):.0%}"
        )
    r = a[:, 0] / a[:, 3]
    print(
        f"   ours / {'TOPP-RA (no jerk limit)':<22} {stats(r[np.isfinite(r)])}  "
        f"meets <= 1.25: {np.mean(r <= 1.25):.0%}"
    )
    print(f"   limit or waypoint violations (exact peaks, 1 ms): {bad}")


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
        ours1.append(_best_of(lambda q=q: retime(q, VMAX, AMAX, JMAX, 1.0, knots=1)))
        theirs.append(_best_of(lambda q=q: toppra_solve(q, VMAX, AMAX)))
    print(f"\n3. compute, {count} random 6-joint paths with 5 waypoints, one core, best of 3")
    for name, arr in (
        ("ours, alpha=1, default knots=2", ours),
        ("ours, alpha=1, knots=1", ours1),
        ("TOPP-RA (v/a only, no jerk)", theirs),
    ):
        print(
            f"   {name:<32} median {np.median(arr) * 1e3:6.1f} ms   "
            f"90th percentile {np.percentile(arr, 90) * 1e3:6.1f} ms"
        )
    print("   (target: ours <= 20 ms median)")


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
    n1, n2, n3, n4, n5 = (100, 30, 10, 5, 4) if args.quick else (1000, 200, 50, 30, 12)
    t0 = time.perf_counter()
    print("cloudtraj retime vs Ruckig (jerk-limited, time-optimal) and TOPP-RA (v/a only)")
    section_rest_to_rest(n1)
    section_multi(n2, None, "default knots=2 (1 extra free knot per interval)")
    section_multi(n2, 1, "knots=1 (one quintic per interval)")
    section_multi(n5, 3, "knots=3 (2 extra free knots per interval)")
    section_compute(n3)
    section_smooth(n4)
    print(f"\n(total bench time {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
