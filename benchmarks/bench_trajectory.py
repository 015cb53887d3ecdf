"""Benchmark: 1000 candidate quintic B-splines (6 joints, 4 via-points) in one batched call
versus a Python loop over scipy ``make_interp_spline`` / ``PPoly``.

Each side does the same work per candidate: fit the interpolating quintic B-spline with
zero velocity and acceleration at both ends, the exact jerk integral ∫q⃛² dt per joint,
the exact peaks of |q̇|, |q̈|, |q⃛| per joint, and 100 samples of q, q̇, q̈, q⃛.

Run: ``python benchmarks/bench_trajectory.py`` (best of several repeats, fixed seed).
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import BSpline, PPoly, make_interp_spline

from cloudtraj.trajectory.bspline import QuinticBSpline

B, M, N, K = 1000, 6, 6, 100  # candidates, waypoints (start + 4 via + goal), joints, samples
REPEATS_OURS, REPEATS_SCIPY = 7, 3


def make_case(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.3, 2.0, size=(B, M - 1))
    times = np.concatenate([np.zeros((B, 1)), np.cumsum(w, axis=-1)], axis=-1)
    return times, rng.uniform(-2.0, 2.0, size=(B, M, N))


def ours(times: np.ndarray, q: np.ndarray):
    spl = QuinticBSpline(times, q)
    J = spl.jerk_integral()
    pk = spl.peaks()
    s = spl.sample(spl.duration[:, None] * np.linspace(0.0, 1.0, K))
    return J, pk, s


def scipy_loop(times: np.ndarray, q: np.ndarray):
    z = np.zeros(N)
    Js, pks, ss = [], [], []
    for b in range(B):
        sp = make_interp_spline(times[b], q[b], k=5, bc_type=([(1, z), (2, z)], [(1, z), (2, z)]))
        J = np.empty(N)
        pk = np.empty((3, N))
        for j in range(N):  # PPoly.from_spline needs scalar-valued splines
            pp = PPoly.from_spline(BSpline(sp.t, sp.c[:, j], 5))
            jc = pp.derivative(3).c  # (3, S) descending
            sq = np.stack([np.polymul(jc[:, i], jc[:, i]) for i in range(jc.shape[1])], axis=1)
            J[j] = PPoly(sq, pp.x).integrate(pp.x[0], pp.x[-1])
            ders = [pp.derivative(nu) for nu in (1, 2, 3, 4)]
            for nu in range(3):
                r = ders[nu + 1].roots(extrapolate=False)
                cand = np.concatenate([pp.x, r[np.isfinite(r)]])
                pk[nu, j] = np.max(np.abs(ders[nu](cand)))
        t = np.linspace(0.0, times[b, -1], K)
        ss.append([sp(t, nu) for nu in range(4)])
        Js.append(J)
        pks.append(pk)
    return np.array(Js), np.array(pks), ss


def best_of(fn, repeats: int, *args) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    times, q = make_case()
    ours(times, q)  # warm-up (allocations)
    t_ours, (J, pk, s) = best_of(ours, REPEATS_OURS, times, q)
    t_sc, (Jr, pkr, sr) = best_of(scipy_loop, REPEATS_SCIPY, times, q)
    # Cross-check that both sides computed the same thing.
    errJ = np.max(np.abs(J - Jr) / np.abs(Jr))
    errP = max(np.max(np.abs(a - pkr[:, i]) / pkr[:, i]) for i, a in enumerate(pk))
    errS = max(np.max(np.abs(s[nu] - np.array([x[nu] for x in sr]))) for nu in range(4))
    print(f"case: {B} candidates x {N} joints, {M} waypoints ({M - 2} via-points), {K} samples")
    print(
        f"cloudtraj batched (fit + jerk_integral + peaks + sample): {t_ours * 1e3:9.2f} ms "
        f"(best of {REPEATS_OURS})"
    )
    print(
        f"scipy loop (make_interp_spline + PPoly):               {t_sc * 1e3:9.2f} ms "
        f"(best of {REPEATS_SCIPY})"
    )
    print(f"speed-up: {t_sc / t_ours:.1f}x")
    print(f"agreement: jerk integral rel {errJ:.1e}, peaks rel {errP:.1e}, samples abs {errS:.1e}")


if __name__ == "__main__":
    main()
