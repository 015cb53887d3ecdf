"""Benchmark: from a scan of the cell to a cell file (issues 29 and 38's targets).

Sections (``--sections``, comma separated; default all):

* ``targets``: the synthetic scans of the demo cell (tests/scan/_synthetic.py: machine
  surfaces, floor, two fences, a cable tray, the robot with its gripper at a known
  configuration, 2 mm noise, 1 % outliers; 5 M points in millimetres), the demo scan and
  the close one (a fence 5 cm behind M3, a wall 10 cm beside M1; and both at 2 cm), through
  ``scan_to_cell``: per machine the number of objects it fell into, its bounding-box IoU
  against the truth and its points removed; the fraction of floor and robot points
  removed; whether each fence, wall and the tray is an object of its own (targets: one
  object, IoU >= 0.9, 0 points removed per machine; floor >= 99.5 %, robot >= 99.9 %).
* ``scale``: ``cloudtraj scan`` on a 10 M point scan (binary PLY, mm) as a separate
  process under ``/usr/bin/time -v`` on one core: wall time, peak memory, the time of
  each step and the preview's size (targets: <= 30 s, <= 2 GiB, preview <= 3 MB).
* ``open3d``: where ``open3d`` imports, its voxel down-sampling, statistical outlier
  removal, RANSAC plane and DBSCAN on the same scan beside ours, to show why cloudtraj
  does not depend on it (it is not a dependency: ``pip install open3d-cpu`` and, on
  Debian, ``apt-get install libusb-1.0-0`` to run this section).

Run: ``python benchmarks/bench_scan.py`` (``--points`` for the scale section's size).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "scan"))
sys.path.insert(0, str(ROOT / "tests"))
import _synthetic as syn  # noqa: E402

BASE = ",".join(str(v) for v in syn.BASE_IN_SCAN)
Q_DEG = np.degrees(syn.Q_SCAN)


def section_targets(tmp: Path) -> None:
    for close, gaps in ((False, (0.05, 0.10)), (True, (0.05, 0.10)), (True, (0.02, 0.02))):
        _targets(tmp, close, gaps)


def _targets(tmp: Path, close: bool, gaps: tuple[float, float]) -> None:
    from test_scan import evaluate

    from cloudtraj.scan.pipeline import scan_to_cell

    scan = syn.make_scan(5_000_000, close=close, gaps=gaps)
    p = tmp / "scan5m.ply"
    syn.write_ply(p, scan.points)
    t = time.perf_counter()
    out = tmp / (f"cell5m_close_{gaps[0]:g}_{gaps[1]:g}" if close else "cell5m")
    rep = scan_to_cell([p], out, scale=0.001, base=syn.BASE_IN_SCAN, q_scan_deg=Q_DEG)
    wall = time.perf_counter() - t
    seg = rep.segmentation
    ev = evaluate(scan, seg)
    what = (
        f"close (fence {100 * gaps[0]:g} cm behind M3, wall {100 * gaps[1]:g} cm beside M1)"
        if close
        else "demo"
    )
    print(f"\n## targets: synthetic {what} scan, {len(scan.points):,} points (mm), {wall:.1f} s")
    print("| machine | objects | IoU | points removed |")
    print("|---|---|---|---|")
    ok = True
    objs = set()
    fate = seg.fate(scan.cell_points())
    for i, (name, m) in enumerate(ev["machines"].items()):
        f = fate[scan.labels == syn.MACHINE0 + i]
        where = {seg.objects[j].name: int(np.sum(f == j)) for j in np.unique(f[f >= 0])}
        print(f"| {name} | {m['objects']} {where} | {m['iou']:.3f} | {m['removed']} |")
        ok &= m["objects"] == 1 and m["iou"] >= 0.9 and m["removed"] == 0
        objs.add(m["object"])
    n_mach = int(np.sum((scan.labels >= syn.MACHINE0) & (scan.labels < syn.MACHINE0 + 4)))
    lost = sum(m["removed"] for m in ev["machines"].values())
    print(f"machine points removed: {lost} of {n_mach:,} (target 0)")
    print(f"floor removed: {100 * ev['floor_removed']:.3f} % (target >= 99.5 %)")
    print(f"robot removed: {100 * ev['robot_removed']:.3f} % (target >= 99.9 %)")
    fp = seg.floor_points
    if fp is not None:
        print(f"floor noise {1000 * fp.sigma:.2f} mm, foot radius {1000 * fp.radius:.1f} mm")
    for key in ("fence_a", "fence_b", "tray", "fence_c", "wall"):
        if key not in ev:
            continue
        k = ev[key]
        print(f"{key}: {100 * k['kept']:.2f} % kept, in object(s) {sorted(k['objects'])}")
        ok &= len(k["objects"]) == 1 and not k["objects"] & objs
        if key != "tray":
            ok &= all(o.startswith(("wall_", "fence_")) for o in k["objects"])
        objs |= k["objects"]
    for o in seg.objects:
        print(f"object {o.name}: {o.n_points:,} points, box {o.lo.round(3)} .. {o.hi.round(3)}")
    for st in seg.steps:
        print(f"step {st.name}: {st.points:,} points ({st.voxels:,} voxels): {st.why}")
    print("times: " + ", ".join(f"{k} {v:.1f} s" for k, v in rep.seconds.items()))
    size = (out / "preview.html").stat().st_size / 1e6
    print(f"preview.html: {size:.2f} MB")
    ok &= ev["floor_removed"] >= 0.995 and ev["robot_removed"] >= 0.999
    print(
        "targets (one object each, IoU, 0 removed, floor, robot, walls apart):",
        "met" if ok else "NOT met",
    )


def section_scale(tmp: Path, n: int) -> None:
    scan = syn.make_scan(n, seed=11)
    p = tmp / f"scan{n}.ply"
    syn.write_ply(p, scan.points)
    del scan
    cmd = ["/usr/bin/time", "-v", "taskset", "-c", "0", sys.executable, "-m", "cloudtraj.cli"]
    cmd += ["scan", str(p), "--scale", "0.001", "--base", BASE, "--out", str(tmp / "cell10m")]
    cmd += ["--scan-q-deg", ",".join(f"{v:.6f}" for v in Q_DEG)]
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    wall = re.search(r"Elapsed \(wall clock\) time.*: (\S+)", r.stderr)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr)
    print(f"\n## scale: {n:,} points (binary PLY, mm) to cell.yaml, one core")
    if r.returncode != 0:
        print("FAILED:", r.stderr[-2000:])
        return
    secs = float("nan")
    if wall:  # h:mm:ss or m:ss.ss
        secs = sum(float(x) * 60**i for i, x in enumerate(reversed(wall.group(1).split(":"))))
    gib = int(rss.group(1)) / 2**20 if rss else float("nan")
    print(f"wall {secs:.1f} s (target <= 30 s), peak memory {gib:.2f} GiB (target <= 2 GiB)")
    size = (tmp / "cell10m" / "preview.html").stat().st_size / 1e6
    print(f"preview.html: {size:.2f} MB (target <= 3 MB)")
    for line in r.stdout.splitlines():
        if line.startswith(("time:", "read ", "  ")):
            print(line)


def section_open3d(tmp: Path) -> None:
    print("\n## open3d, on the same 5 M point scan (cell frame, m)")
    try:
        import open3d as o3d  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any import failure: say it and skip
        print(f"open3d does not import here ({type(exc).__name__}: {exc}); skipped")
        return
    from cloudtraj.scan import ScanOptions, read_voxels, segment
    from cloudtraj.workcell.cell import Workcell

    scan = syn.make_scan(5_000_000)
    pts = scan.cell_points()
    p = tmp / "o3d.npy"
    np.save(p, pts)
    cell = Workcell.demo()
    t0 = time.perf_counter()
    grid = read_voxels([p], 0.015)
    t1 = time.perf_counter()
    segment(
        grid, robot=cell.robot, q_scan=syn.Q_SCAN, tool_points=cell.tool.cloud.points,
        options=ScanOptions(voxel=0.015),
    )  # fmt: skip
    t2 = time.perf_counter()
    print(f"cloudtraj: voxels {t1 - t0:.2f} s, every other step {t2 - t1:.2f} s "
          f"({len(grid.keys):,} voxels)")  # fmt: skip
    code = f"""
import time, numpy as np, open3d as o3d
t=time.perf_counter(); pc=o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.load({str(p)!r})))
t0=time.perf_counter(); v=pc.voxel_down_sample(0.015); t1=time.perf_counter()
v2,_=v.remove_statistical_outlier(8, 3.0); t2=time.perf_counter()
_,inl=v2.segment_plane(0.02, 3, 200); t3=time.perf_counter()
rest=v2.select_by_index(inl, invert=True)
lab=np.asarray(rest.cluster_dbscan(eps=0.15, min_points=1)); t4=time.perf_counter()
print(f"open3d: load {{t0-t:.2f}} s, voxel {{t1-t0:.2f}} s, outliers {{t2-t1:.2f}} s, "
      f"plane {{t3-t2:.2f}} s, DBSCAN {{t4-t3:.2f}} s ({{len(v.points):,}} voxels, "
      f"{{lab.max()+1}} clusters)")
"""
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    print(r.stdout.strip() or r.stderr[-800:], f"(process {time.perf_counter() - t:.1f} s)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", default="targets,scale,open3d")
    ap.add_argument("--points", type=int, default=10_000_000, help="scale section's points")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for s in args.sections.split(","):
            if s == "targets":
                section_targets(tmp)
            elif s == "scale":
                section_scale(tmp, args.points)
            elif s == "open3d":
                section_open3d(tmp)
            else:
                raise SystemExit(f"unknown section {s!r}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
