"""Benchmark of multi-robot cells (issue 18): the twin cell's crossing transfer, the
robot-robot check against the single-robot check, and 1, 2 and 3 robots in one cell.

1. **Crossing transfer** (``Workcell.demo("twin")``: R1 M4 -> M1 while R2 M5 -> M2): the
   wall and CPU time of ``plan_cell`` with 2 processes (target: a feasible joint plan in
   <= 10 s on 2 cores), whether each robot planned alone collides with the other, and the
   joint plan's makespan, waits and robot-robot clearance.
2. **Check rate**: configurations/s of ``MultiCell.check`` (both robots: machines, self
   and robot-robot) against ``cell.arm("R1").check`` (one robot against the machines and
   itself) on the same cell, one core, best of 5 (target: at least half). The
   configurations are samples of random trajectories between each robot's stations,
   paired in time.
3. **Scaling**: a cell of 1, 2 and 3 robots (the twin cell less R2, the twin cell, and it
   with a third IRB 6640 R3 at M4 and a bench M6 of its own): plan time and joint-search
   evaluations per second of ``plan_cell``.

Run::

    python benchmarks/bench_multi.py            # all
    python benchmarks/bench_multi.py --sections 1 2
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import argparse  # noqa: E402
import copy  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402
from importlib import resources  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402
from _common import best_of  # noqa: E402

from cloudtraj import MultiCell, Task, Workcell, plan_cell  # noqa: E402
from cloudtraj.trajectory.profiles import Quintic  # noqa: E402

CROSSING = [Task("R1", "R1.M4", "R1.M1"), Task("R2", "R2.M5", "R2.M2")]


def _twin_spec() -> dict:
    ref = resources.files("cloudtraj.workcell") / "data" / "twin_cell.yaml"
    return yaml.safe_load(ref.read_text(encoding="utf-8"))


def _cell(spec: dict, folder: str, name: str) -> MultiCell:
    p = Path(folder) / f"{name}.yaml"
    p.write_text(yaml.safe_dump(spec, sort_keys=False))
    return MultiCell.from_yaml(p)


def crossing() -> None:
    print("1. twin cell, crossing transfer R1 M4 -> M1 with R2 M5 -> M2 (plan_cell)")
    cell = Workcell.demo("twin")
    plan_cell(cell, CROSSING, joint_generations=1, processes=2)  # warm-up: kernels compiled
    for run in range(2):
        w, c = time.perf_counter(), time.process_time()
        res = plan_cell(cell, CROSSING, processes=2)
        wall, cpu = time.perf_counter() - w, time.process_time() - c
        waits = ", ".join(f"{r.robot} {r.delay_s:.3f} s" for r in res.robots)
        print(
            f"   run {run + 1}: {res.status.value} in {wall:.2f} s wall ({cpu:.2f} s CPU in "
            f"the main process; target <= 10 s); makespan {res.makespan_s:.3f} s, waits "
            f"{waits}, robot-robot clearance {res.cross_clearance_m:.4f} m"
        )
        print(
            f"          alone: collide = {res.independent_collides} (robot-robot clearance "
            f"{res.independent_cross_clearance_m:.4f} m); phases "
            + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items())
        )


def _samples(cell: MultiCell, n_traj: int, k: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    out = {}
    for r, arm in cell.arms.items():
        names = list(arm.stations)
        qs = {s: arm.station_q(s) for s in names}
        rows = []
        for _ in range(n_traj):
            a, b = rng.choice(len(names), 2, replace=False)
            tr = Quintic(qs[names[a]], qs[names[b]], 3.0)
            rows.append(tr.sample(np.linspace(0, 3.0, k)).q)
        out[r] = np.concatenate(rows)
    return out


def check_rate() -> None:
    print("2. check rate, one core: both robots (MultiCell.check) vs one (arm.check)")
    os.environ["CLOUDTRAJ_THREADS"] = "1"
    cell = Workcell.demo("twin")
    q = _samples(cell, 40, 50, seed=1)
    n = len(q["R1"])
    one = cell.arm("R1")
    for precise in (False, True):
        t1 = best_of(lambda p=precise: one.check(q["R1"], p), 5, time.process_time)
        t2 = best_of(lambda p=precise: cell.check(q, p), 5, time.process_time)
        cross = cell.check(q, precise).cross_clearance_m
        print(
            f"   precise={precise!s:5}: one robot {n / t1:10,.0f} conf/s, two robots "
            f"{n / t2:10,.0f} conf/s, ratio {t1 / t2:.2f} (target >= 0.5); "
            f"{n} configurations, {int((cross < cell.margin).sum())} robot-robot contacts"
        )


def _three(spec: dict) -> dict:
    s = copy.deepcopy(spec)
    s["name"] = "Triple sand-core cell (the twin cell, and R3 sharing M4, with its bench M6)"
    s["robots"].append(
        {
            "name": "R3",
            "model": "irb6640",
            "base": {"xyz": [-2.9, 0.4, 0.0], "rpy_deg": [0, 0, 35]},
        }
    )
    s["machines"].append(
        {
            "name": "M6",
            "pose": {"xyz": [-3.30, 2.09, 0.0], "rpy_deg": [0, 0, -145]},
            "geometry": [
                {"name": "table", "box": {"size": [0.7, 0.6, 0.1], "pose": {"xyz": [0, 0, 0.9]}}},
                {
                    "name": "stand",
                    "box": {"size": [0.5, 0.4, 0.85], "pose": {"xyz": [0, 0, 0.425]}},
                },
            ],
        }
    )
    m4 = next(st for st in s["stations"] if st["name"] == "R1.M4")
    s["stations"] += [
        {**copy.deepcopy(m4), "name": "R3.M4", "robot": "R3"},
        {
            "name": "R3.M6", "robot": "R3", "machine": "M6",
            "tcp": {"xyz": [-3.30, 2.09, 0.95], "rpy_deg": [0, 180, 125.0]},
            "approach": [0, 0, 0.05],
        },
    ]  # fmt: skip
    return s


def scaling() -> None:
    print("3. scaling: 1, 2, 3 robots in one cell (plan_cell, 2 processes)")
    spec = _twin_spec()
    one = copy.deepcopy(spec)
    one["robots"] = one["robots"][:1]
    one["stations"] = [st for st in one["stations"] if st["robot"] == "R1"]
    with tempfile.TemporaryDirectory() as d:
        cells = [
            (_cell(one, d, "one"), CROSSING[:1]),
            (Workcell.demo("twin"), CROSSING),
            (_cell(_three(spec), d, "three"), [*CROSSING, Task("R3", "R3.M6", "R3.M4")]),
        ]
        for cell, tasks in cells:
            w = time.perf_counter()
            res = plan_cell(cell, tasks, processes=2)
            wall = time.perf_counter() - w
            rate = res.joint_evaluations / max(res.timings["joint_s"], 1e-9)
            print(
                f"   {len(tasks)} robot(s): {res.status.value} in {wall:.2f} s; makespan "
                f"{res.makespan_s:.3f} s; joint search {res.joint_evaluations} candidates in "
                f"{res.timings['joint_s']:.2f} s = {rate:,.0f} candidates/s; "
                f"robot-robot clearance {res.cross_clearance_m:.4f} m"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", type=int, nargs="*", default=[1, 2, 3])
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores)")
    for k, fn in ((1, crossing), (2, check_rate), (3, scaling)):
        if k in args.sections:
            fn()
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
