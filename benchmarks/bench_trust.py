"""Benchmark: trust in ``feasible`` (issue 13's target: 0 false-feasible plans over at
least 1,000 random plans).

Random plans (station pair, profile, α, seed; cheap search options ``pop_size=8,
generations=2, refine_iterations=2``, the dense check at the default 1 ms) in randomly
perturbed copies of the demo cell (every machine moved by up to 5 cm and turned by up to
5°, its station with it plus up to 2 cm; perturbations that make a station invalid are
skipped and counted). Every plan the library calls feasible is re-checked by the
brute-force reference of ``tests/_reference.py``: its own DH forward kinematics, scipy
KD-tree distances over every checked pair at every 1 ms sample, pinocchio's RNEA with the
tool and gravity added by hand, the balancer from the robot file, the position bounds,
velocities and accelerations from the samples and from finite differences of q.

A feasible plan is false-feasible if the reference finds clearance < margin - 1e-6 m,
a limit ratio > 1 + 1e-6, a position outside its bounds, anything non-finite, or end
TCP poses off the stations by more than 10 µm.

Run: ``python benchmarks/bench_trust.py`` (1,000 plans, 10 per cell) or ``--quick``
(100); ``--plans N``, ``--processes P``, ``--time-limit S`` (stop starting cells after S
seconds and report what was run).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("CLOUDTRAJ_THREADS", "1")

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import _reference as ref_mod  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="100 plans")
    ap.add_argument("--per-cell", type=int, default=10, help="plans per perturbed cell")
    ap.add_argument("--processes", type=int, default=1)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--time-limit", type=float, default=float("inf"), help="s")
    args = ap.parse_args()
    n_plans = 100 if args.quick else args.plans
    n_cells = -(-n_plans // args.per_cell)
    sizes = [min(args.per_cell, n_plans - i * args.per_cell) for i in range(n_cells)]
    t0 = time.perf_counter()
    cases: list[ref_mod.Case] = []
    skipped = 0
    done_cells = 0

    def take(result: tuple[list[ref_mod.Case], int]) -> None:
        nonlocal skipped, done_cells
        cs, sk = result
        cases.extend(cs)
        skipped += sk
        done_cells += 1
        nf = sum(c.feasible for c in cases)
        nb = sum(bool(c.false_feasible) for c in cases)
        print(
            f"  {done_cells:4d}/{n_cells} cells, {len(cases):5d} plans, {nf:5d} feasible, "
            f"{nb} false-feasible, {time.perf_counter() - t0:7.1f} s",
            flush=True,
        )
        for c in cs:
            if c.false_feasible:
                print(f"  FALSE-FEASIBLE {c.describe()}: {c.false_feasible}", flush=True)

    print(
        f"bench_trust: {n_plans} plans in {n_cells} perturbed cells, seed {args.seed}, "
        f"{args.processes} process(es)"
    )
    if args.processes <= 1:
        for i, n in enumerate(sizes):
            if time.perf_counter() - t0 > args.time_limit:
                break
            take(ref_mod.run_cell(i, args.seed, n))
    else:
        with ProcessPoolExecutor(args.processes, mp_context=mp.get_context("fork")) as ex:
            pending = set()
            nxt = 0
            while nxt < n_cells or pending:
                while (
                    nxt < n_cells
                    and len(pending) < args.processes
                    and time.perf_counter() - t0 <= args.time_limit
                ):
                    pending.add(ex.submit(ref_mod.run_cell, nxt, args.seed, sizes[nxt]))
                    nxt += 1
                if not pending:
                    break
                fin, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in fin:
                    take(f.result())
    wall = time.perf_counter() - t0
    feas = [c for c in cases if c.feasible and c.ref is not None]
    bad = [c for c in feas if c.false_feasible]
    errors = [c for c in cases if c.error]
    gap = min((c.ref.min_clearance_m - c.margin for c in feas), default=float("nan"))
    worst: dict[str, float] = {}
    for c in feas:
        for k, v in c.ref.ratios.items():
            worst[k] = max(worst.get(k, 0.0), v)
    end_err = max((c.ref.endpoint_error_m for c in feas), default=float("nan"))
    print()
    print(f"plans                       {len(cases)} (asked {n_plans}) in {done_cells} cells")
    print(f"skipped perturbations       {skipped} (a station out of reach or in collision)")
    print(f"refused (NoPlanError, ...)  {len(errors)}")
    print(f"feasible                    {len(feas)}")
    print(f"false-feasible              {len(bad)}   (target 0)")
    near = "none within margin + 5 cm" if not np.isfinite(gap) else f"{gap * 1e3:.4f} mm"
    print(f"worst clearance - margin    {near}   (reference, feasible plans)")
    print(
        "worst limit ratio           " + ", ".join(f"{k} {v:.9f}" for k, v in sorted(worst.items()))
    )
    print(f"worst end TCP error         {end_err:.2e} m")
    print(f"time                        {wall:.1f} s ({wall / max(len(cases), 1):.2f} s a plan)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
