"""Benchmark: cloudtraj ``retime`` versus TOPP-RA (toppra) on the same waypoints.

Limits: ABB IRB 6640 joint velocity and acceleration limits; our jerk limit is
``jmax = 10 * amax`` (a documented choice; TOPP-RA has no jerk limit). TOPP-RA gets
velocity and acceleration limits only, on a cubic spline path
(``toppra.SplineInterpolator``) through the same waypoints over the normalised path
parameter s ∈ [0, 1]. Note the geometric paths differ: TOPP-RA keeps its spline path and
optimises the speed along it (time-optimal for v/a, unbounded jerk), cloudtraj chooses
the interval times of a C⁴ quintic B-spline through the waypoints (jerk-limited).

Printed per waypoint set: trajectory duration and compute time (best of repeats) for
cloudtraj at α = 1 (minimum time), α = 0.5, and α = 1 with the jerk limit lifted
(jmax = 1e6·amax, v/a only, like TOPP-RA), and for TOPP-RA; plus TOPP-RA's sampled peak
jerk (finite differences of its acceleration at 1 ms).

Run: ``python benchmarks/bench_retime.py``.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from cloudtraj.trajectory.retime import retime

VMAX = np.array([1.91, 1.57, 1.57, 3.31, 2.44, 4.09])
AMAX = np.array([5.44, 5.09, 7.29, 42.01, 27.0, 59.34])
JMAX = 10.0 * AMAX
REPEATS = 5


def waypoint_sets() -> list[tuple[str, np.ndarray]]:
    rng = np.random.default_rng(42)
    sets = [
        (
            "pick-place 3 wp",
            np.array(
                [
                    [0.0, -0.3, 0.2, 0.0, 0.5, 0.0],
                    [0.8, 0.1, -0.2, 0.4, -0.3, 1.0],
                    [1.6, -0.2, 0.3, -0.2, 0.4, 2.0],
                ]
            ),
        ),
    ]
    for m in (4, 6, 8):
        sets.append((f"random {m} wp", rng.uniform(-1.5, 1.5, size=(m, 6))))
    return sets


def best_time(fn, repeats: int = REPEATS):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run_toppra(q: np.ndarray):
    import toppra
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    ss = np.linspace(0.0, 1.0, q.shape[0])
    path = toppra.SplineInterpolator(ss, q)
    pc_vel = constraint.JointVelocityConstraint(np.stack([-VMAX, VMAX], axis=1))
    pc_acc = constraint.JointAccelerationConstraint(np.stack([-AMAX, AMAX], axis=1))
    inst = algo.TOPPRA([pc_vel, pc_acc], path, parametrizer="ParametrizeConstAccel")
    return inst.compute_trajectory(0.0, 0.0)


def toppra_peaks(traj) -> tuple[float, float, float]:
    t = np.arange(0.0, traj.duration, 1e-3)
    qd = traj(t, 1)
    qdd = traj(t, 2)
    jerk = np.diff(qdd, axis=0) / 1e-3
    return (
        float(np.max(np.abs(qd) / VMAX)),
        float(np.max(np.abs(qdd) / AMAX)),
        float(np.max(np.abs(jerk) / JMAX)),
    )


def main() -> None:
    warnings.filterwarnings("ignore")
    print("IRB 6640 limits; cloudtraj jmax = 10*amax; TOPP-RA: v/a only (no jerk limit)")
    hdr = (
        f"{'waypoints':<16} {'method':<28} {'duration s':>10} {'compute ms':>10}  "
        "peak/limit v, a, j"
    )
    print(hdr)
    print("-" * len(hdr))
    for name, q in waypoint_sets():
        rows = []
        for label, alpha, jmax in (
            ("cloudtraj a=1.0", 1.0, JMAX),
            ("cloudtraj a=0.5", 0.5, JMAX),
            ("cloudtraj a=1.0 no-jerk-lim", 1.0, 1e6 * AMAX),
        ):
            dt, tr = best_time(lambda a=alpha, j=jmax, q=q: retime(q, VMAX, AMAX, j, a))
            pk = tr.peaks()
            ratios = (np.max(pk.qd / VMAX), np.max(pk.qdd / AMAX), np.max(pk.qddd / JMAX))
            rows.append((label, float(tr.duration), dt, ratios))
        try:
            dt, traj = best_time(lambda q=q: run_toppra(q))
            if traj is None:
                rows.append(("toppra (failed)", float("nan"), dt, (np.nan,) * 3))
            else:
                rows.append(("toppra v/a", float(traj.duration), dt, toppra_peaks(traj)))
        except Exception as exc:  # noqa: BLE001 - report, do not crash the benchmark
            rows.append((f"toppra error: {type(exc).__name__}", float("nan"), 0.0, (np.nan,) * 3))
        for label, dur, dt, r in rows:
            print(
                f"{name:<16} {label:<28} {dur:10.3f} {dt * 1e3:10.2f}  "
                f"{r[0]:.3f}, {r[1]:.3f}, {r[2]:.3f}"
            )


if __name__ == "__main__":
    main()
