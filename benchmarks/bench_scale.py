"""Benchmark of the demo cell at fine collision spacings (issue 19), on one core.

For each spacing (the distance-grid resolution follows it), the demo cell with only
``collision.spacing`` changed:

* machine points: the machines' clouds;
* build: ``Workcell.from_yaml`` plus the first ``check`` (the four stations), with an
  empty cache (so ours includes storing the model); ours, and the build before issue 19
  (one KD-tree query per grid node, kept here as :func:`kdtree_target_init` and patched
  in), which is run down to ``--old-down-to``
  (slower spacings print the figure measured in the issue, marked ``*``);
* cached load: the same with the model in the on-disk cache (a temporary folder), and the
  model load alone;
* precise checks/s: ``collision_model.check(poses, precise=True)`` on sampled trajectories
  between the stations (poses precomputed), best of 3; and verdicts only
  (``at_least=margin, exact=False``: collision or not, as a search asks);

Times are CPU seconds of this process (everything runs on one thread), so that they mean
one core even on a shared machine; the load average is printed at the end.
* the model's memory (grids, buckets, trees).

Then ``cloudtraj check demo <a quintic>`` in a subprocess with a warm cache (wall time).

Run::

    PYTHONPATH=src python benchmarks/bench_scale.py            # ~2-4 min
    PYTHONPATH=src python benchmarks/bench_scale.py --old-down-to 0.01   # + ~5 min
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import best_of, one_core  # noqa: E402

one_core()

import argparse  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import resources  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402
from bench_collision import configurations  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

import cloudtraj.geometry.collision.build as col  # noqa: E402
from cloudtraj.geometry.collision import Query  # noqa: E402
from cloudtraj.workcell.cell import Workcell  # noqa: E402

# Measured in issue 19 with the build before it (Workcell.from_yaml + first check).
ISSUE_OLD_BUILD = {0.05: 0.4, 0.03: 2.3, 0.02: 11.3, 0.015: 38.0, 0.01: 230.8}
ISSUE_OLD_CHECKS = {0.05: 70_097, 0.03: 44_985, 0.02: 32_064, 0.015: 24_811, 0.01: 13_156}


def kdtree_target_init(self, pts, h, pad):  # type: ignore[no-untyped-def]
    """``Target.__init__`` (collision.build) before issue 19: one KD-tree query per grid node."""
    lo = pts.min(axis=0)
    hi = pts.max(axis=0)
    self.box = np.stack([lo, hi])
    origin = lo - pad
    dims = np.ceil((hi + pad - origin) / h).astype(np.int64) + 1
    self.origin = origin
    self.dims = dims
    tree = cKDTree(pts)
    axes = [origin[i] + h * np.arange(dims[i]) for i in range(3)]
    n = int(np.prod(dims))
    grid = np.empty(n, dtype=np.uint8)
    quantum = pad / 255
    ny, nz = int(dims[1]), int(dims[2])
    step = max(1, 400_000 // (ny * nz))
    gy, gz = np.meshgrid(axes[1], axes[2], indexing="ij")
    for i0 in range(0, int(dims[0]), step):
        xs = axes[0][i0 : i0 + step]
        nodes = np.empty((len(xs), ny * nz, 3))
        nodes[:, :, 0] = xs[:, None]
        nodes[:, :, 1] = gy.ravel()[None]
        nodes[:, :, 2] = gz.ravel()[None]
        d, _ = tree.query(nodes.reshape(-1, 3), distance_upper_bound=pad)
        steps = np.minimum(np.floor(d / quantum), 255)
        grid[i0 * ny * nz : (i0 + len(xs)) * ny * nz] = steps.astype(np.uint8)
    self.grid = grid
    cell = np.floor((pts - origin) / h + 0.5).astype(np.int64)
    flat = (cell[:, 0] * ny + cell[:, 1]) * nz + cell[:, 2]
    srt = np.argsort(flat, kind="stable")
    self.points = np.ascontiguousarray(pts[srt])
    counts = np.bincount(flat, minlength=n)
    start = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(counts, out=start[1:])
    self.start = start
    # ... then the buckets in today's layout, which the check kernel reads
    self.points, self.start = col.buckets(pts, origin, dims, h)


def cpu_best_of(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    """Least CPU time (s) of ``repeat`` calls after a warm-up: the kernel runs on one
    thread, so this is its one-core time even on a shared machine."""
    return best_of(fn, repeat, clock=time.process_time)


def cell_file(folder: Path, spacing: float) -> Path:
    ref = resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"
    spec = yaml.safe_load(ref.read_text(encoding="utf-8"))
    spec["collision"]["spacing"] = spacing
    p = folder / f"cell_{spacing:g}.yaml"
    p.write_text(yaml.safe_dump(spec), encoding="utf-8")
    return p


def build(path: Path) -> tuple[float, Workcell, float]:
    """(from_yaml + model + first check, the cell, the model alone), CPU s (one thread)."""
    t0 = time.process_time()
    cell = Workcell.from_yaml(path, validate=False)
    t1 = time.process_time()
    model = cell.collision_model
    t2 = time.process_time()
    q = np.stack([cell.station_q(n) for n in cell.stations])
    cell.check(q)
    t3 = time.process_time()
    assert model is cell.collision_model
    return t3 - t0, cell, t2 - t1


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacings", default="0.05,0.03,0.02,0.015,0.01")
    ap.add_argument("--old-down-to", type=float, default=0.02)
    ap.add_argument("--configs", type=int, default=20_000)
    a = ap.parse_args()
    spacings = [float(s) for s in a.spacings.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    os.environ["CLOUDTRAJ_CACHE_DIR"] = str(tmp / "cache")
    # warm-up: compile (or load) every kernel once
    os.environ["CLOUDTRAJ_NO_CACHE"] = "1"
    build(cell_file(tmp, 0.08))
    rows = []
    for sp in spacings:
        path = cell_file(tmp, sp)
        os.environ["CLOUDTRAJ_NO_CACHE"] = "0"
        t_ours, cell, t_model = build(path)  # an empty cache: build and store
        t_cached, cell2, t_load = build(path)
        model = cell2.collision_model
        pts = sum(len(m.cloud) for m in cell.machines)
        Q = configurations(cell, max(a.configs // 100, 1), 100, seed=3)
        P = cell.body_poses(Q)
        r = model.check(P)
        assert np.array_equal(r.clearance_m, cell.collision_model.check(P).clearance_m)
        rate = len(Q) / cpu_best_of(lambda m=model, p=P: m.query(p, Query(validate=False)), 3)
        verdict = len(Q) / cpu_best_of(
            lambda m=model, p=P: m.query(p, Query(validate=False, at_least=m.margin, exact=False)),
            3,
        )
        mem = model.memory
        grid_ours = cell.collision_model.to_arrays()["targets.grid"]
        del cell, cell2, model
        if sp >= a.old_down_to - 1e-12:
            os.environ["CLOUDTRAJ_NO_CACHE"] = "1"
            new_init = col.Target.__init__
            col.Target.__init__ = kdtree_target_init  # type: ignore[method-assign]
            try:
                t_old, cold, _ = build(path)
                same = np.array_equal(cold.collision_model.to_arrays()["targets.grid"], grid_ours)
            finally:
                col.Target.__init__ = new_init  # type: ignore[method-assign]
            old = f"{t_old:7.1f} s  {'=' if same else '!'}"
            del cold
        else:
            old = f"{ISSUE_OLD_BUILD.get(sp, float('nan')):7.1f} s* "
        rows.append((sp, pts, t_ours, old, t_cached, t_load, rate, verdict, mem))
        print(
            f"{sp * 100:4.1f} cm  {pts:>9,} pts  build ours {t_ours:6.1f} s (model {t_model:5.1f}) "
            f"old {old}  cached {t_cached:5.2f} s (model {t_load:4.2f})  "
            f"precise {rate:>9,.0f} cfg/s (issue: {ISSUE_OLD_CHECKS.get(sp, 0):,}), "
            f"verdicts {verdict:>9,.0f} cfg/s  "
            f"memory {sum(mem.values()) / 2**20:6.1f} MiB",
            flush=True,
        )
    print()
    print(
        "| spacing | machine points | build (ours) | build (before) | cached load (model) "
        "| precise checks/s, 1 core | verdicts only | memory (grids / buckets / trees) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for sp, pts, t_ours, old, t_cached, t_load, rate, verdict, mem in rows:
        mib = {k: v / 2**20 for k, v in mem.items()}
        print(
            f"| {sp * 100:g} cm | {pts:,} | {t_ours:.1f} s | {old.replace('=', '').strip()} | "
            f"{t_cached:.2f} s ({t_load:.2f} s) | {rate:,.0f} | {verdict:,.0f} | "
            f"{sum(mib.values()):.0f} MiB "
            f"({mib['grids']:.0f} / {mib['buckets']:.0f} / {mib['trees']:.1f}) |"
        )
    print("(* as measured in issue 19; '=' after a time: the grids are bit-identical)")
    check_wall(tmp)
    shutil.rmtree(tmp, ignore_errors=True)  # the cells and caches of this run


def check_wall(tmp: Path) -> None:
    """``cloudtraj check demo q.csv``, wall time of a cold then a warm cache."""
    from cloudtraj.report.export import to_csv
    from cloudtraj.trajectory.profiles import Quintic

    cell = Workcell.demo()
    traj = Quintic(cell.station_q("M1"), cell.station_q("M3"), 4.0)
    t = np.linspace(0, 4.0, 401)
    csv = tmp / "q.csv"
    to_csv(csv, t, traj.sample(t).q)
    env = dict(os.environ, CLOUDTRAJ_NO_CACHE="0", CLOUDTRAJ_CACHE_DIR=str(tmp / "cli-cache"))
    cmd = [sys.executable, "-m", "cloudtraj.cli", "check", "demo", str(csv)]
    walls, cpus = [], []
    for _ in range(3):
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        walls.append(time.perf_counter() - t0)
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime)
        assert r.returncode in (0, 1), r.stderr
    print(
        f"cloudtraj check demo (1 ms resampling): cold cache {walls[0]:.2f} s wall "
        f"({cpus[0]:.2f} s CPU), warm cache {min(walls[1:]):.2f} s wall "
        f"({min(cpus[1:]):.2f} s CPU); load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
