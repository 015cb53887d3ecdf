"""Batch planning: 16 demo-cell jobs serially vs on 2 local Dask workers, and Dask's overhead.

Run: ``python benchmarks/bench_batch.py [--workers 2] [--quick]``. The cell is loaded before
timing on both sides (each worker loads it once, via ``client.run(batch.warm, ...)``), so
the figures compare planning only; the cluster start-up and warm-up are printed apart.
"""

from __future__ import annotations

import argparse
import time

from _common import one_core

one_core()


def _noop(x: int) -> int:
    return x


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="tiny options (smoke test)")
    a = ap.parse_args()

    from cloudtraj import batch
    from cloudtraj.status import Status

    opts = (
        {"pop_size": 16, "generations": 4, "refine_iterations": 0}
        if a.quick
        else {"pop_size": 32, "generations": 40, "refine_iterations": 10}
    )
    spec = {
        "cell": "demo",
        "options": opts,
        "jobs": [
            {
                "from": "M1",
                "to": "M2",
                "profile": ["quintic", "quintic-via", "sextic-via", "bspline"],
                "alpha": [0.25, 0.75],
                "seed": [1, 2],
            },
        ],
    }
    jobs = batch.expand_jobs(spec)
    print(f"{len(jobs)} jobs, options {opts}")

    t0 = time.perf_counter()
    batch.warm("demo", "demo")
    print(f"serial: cell load + precompute          {time.perf_counter() - t0:8.2f} s")
    t0 = time.perf_counter()
    ser = batch.plan_many(jobs)
    t_ser = time.perf_counter() - t0
    print(f"serial: 16 jobs                         {t_ser:8.2f} s")

    t0 = time.perf_counter()
    with batch.local_client(a.workers) as client:
        client.wait_for_workers(a.workers)
        t_up = time.perf_counter() - t0
        t0 = time.perf_counter()
        client.run(batch.warm, "demo", "demo")
        t_warm = time.perf_counter() - t0
        print(f"cluster: start {a.workers} workers                {t_up:8.2f} s")
        print(f"cluster: cell load on every worker      {t_warm:8.2f} s")
        t0 = time.perf_counter()
        par = batch.plan_many(jobs, client=client)
        t_par = time.perf_counter() - t0
        print(f"cluster: 16 jobs on {a.workers} workers             {t_par:8.2f} s")
        print(
            f"speed-up                                {t_ser / t_par:8.2f} x "
            f"(target >= 1.7x on 2 cores)"
        )

        def strip(r: batch.JobResult) -> object:
            return {k: v for k, v in (r.result or {}).items() if k != "wall_time_s"}

        same = all(
            strip(x) == strip(y) and x.status == y.status for x, y in zip(ser, par, strict=True)
        )
        print(f"cluster results equal serial, to the bit: {same}")
        print(
            "statuses: "
            + ", ".join(
                f"{s.value} {sum(r.status is s for r in par)}"
                for s in (Status.FEASIBLE, Status.INFEASIBLE, Status.FAILED)
            )
        )

        n = 200
        client.gather(client.map(_noop, range(n), pure=False))  # warm-up
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        t_batch = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        for i in range(n):
            client.submit(_noop, i, pure=False).result()
        t_rt = (time.perf_counter() - t0) / n
        print(f"Dask overhead, {n} no-op tasks at once:  {t_batch * 1e3:8.3f} ms / task")
        print(f"Dask overhead, one no-op round trip:    {t_rt * 1e3:8.3f} ms / task")


if __name__ == "__main__":
    main()
