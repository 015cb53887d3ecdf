"""Benchmark of the workcell collision check on the demo cell, against coal.

Every link with geometry and the tool against every machine (and the robot base, and the
tool against the links it can reach), i.e. ``Workcell.demo().collision_model`` as is, on
one core. Configurations are samples of random joint-space trajectories between the
cell's stations (direct quintics, two quintics and sextics through random via-points):
most are free, some collide.

Prints, best of several runs after warm-up:

* configurations/s of ``cell.check(q, precise=False)`` (eq. 6.6 alone) and of
  ``cell.check(q, precise=True)``, with forward kinematics included (``cell.check``) and
  excluded (``cell.collision_model.check`` on precomputed poses), and FK alone;
* the false-positive rate of plain eq. 6.6 (flagged by the boxes, cleared by the
  precise phase);
* the same queries through coal (``coal.distance`` per pair per configuration in a Python
  loop; links and tool as the convex hulls of their clouds, machines as their boxes, the
  robot base as its hull) on a subset, its rate, the ratio, and how often its verdict
  agrees with ours (hull vs points: they differ by design).

Run::

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_collision.py
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import best_of, one_core  # noqa: E402

one_core()

import argparse  # noqa: E402
import inspect  # noqa: E402
import time  # noqa: E402
from importlib import resources  # noqa: E402

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics  # noqa: E402
from cloudtraj.workcell.cell import Workcell, pose_matrix  # noqa: E402


def configurations(cell: Workcell, n_traj: int, k: int, seed: int) -> np.ndarray:
    """Samples (n_traj * k, 6) of random trajectories between random pairs of stations."""
    rng = np.random.default_rng(seed)
    names = list(cell.stations)
    qs = {n: cell.station_q(n) for n in names}
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    sd = np.array([0.25, 0.25, 0.25, 0.4, 0.3, 0.4])
    out = []
    for _ in range(n_traj):
        a, b = rng.choice(len(names), 2, replace=False)
        q0, q1 = qs[names[a]], qs[names[b]]
        T = rng.uniform(2.0, 4.0)
        t = np.linspace(0.0, T, k)
        kind = rng.random()
        if kind < 0.2:
            traj = Quintic(q0, q1, T)
        else:
            qv = np.clip(0.5 * (q0 + q1) + rng.normal(0.0, sd), lo, hi)
            qv[1] -= abs(rng.normal(0.0, 0.1))  # often lift the arm a little
            if kind < 0.6:
                traj = TwoQuintics(q0, qv, q1, rng.uniform(0.3, 0.7) * T, T)
            else:
                traj = SexticVia(q0, qv, q1, T, rng.uniform(0.35, 0.65) * T)
        out.append(traj.sample(t).q)
    return np.clip(np.concatenate(out), lo, hi)


def aabb_by_pair(cell: Workcell, Q: np.ndarray) -> dict[tuple[str, str], float]:
    """Fraction of configurations where each checked pair's margin-grown boxes overlap."""
    if not len(Q):
        return {}
    names = cell.robot.link_names
    model = cell.collision_model
    F = cell.robot.link_frames(Q, cell.base)
    n = cell.robot.n_joints
    boxes = {}
    for name in model.body_names:
        k = names.index(name) if name in names else n + 1
        cloud = cell.tool.cloud if k == n + 1 else cell.link_clouds[k]
        h = cloud.convex_hull_vertices()
        w = np.einsum("nij,kj->nki", F[:, k, :3, :3], h) + F[:, k, None, :3, 3]
        boxes[name] = np.stack([w.min(1), w.max(1)], axis=1)
    for mach in cell.machines:
        boxes[mach.name] = mach.cloud.bounds[None]
    boxes[names[0]] = cell.link_clouds[0].transform(cell.base).bounds[None]
    m = cell.margin
    out = {}
    for a, b in model.checked_pairs:
        A, B = boxes[a], boxes[b]
        ov = np.all((B[:, 0] - m <= A[:, 1]) & (B[:, 1] + m >= A[:, 0]), axis=1)
        out[(a, b)] = float(ov.mean())
    return out


def coal_scene(cell: Workcell):  # type: ignore[no-untyped-def]
    """coal geometry of the cell: body hulls (body frames), obstacle shapes (world)."""
    import coal

    def convex(pts: np.ndarray):  # type: ignore[no-untyped-def]
        v = coal.StdVec_Vec3s()
        for p in pts:
            v.append(np.asarray(p, dtype=np.float64))
        return coal.ConvexBase.convexHull(v, False, "")

    def tf(T: np.ndarray):  # type: ignore[no-untyped-def]
        out = coal.Transform3s()
        out.setRotation(np.ascontiguousarray(T[:3, :3]))
        out.setTranslation(np.ascontiguousarray(T[:3, 3]))
        return out

    model = cell.collision_model
    n = cell.robot.n_joints
    bodies = {}
    for k in range(1, n + 1):
        if cell.link_clouds[k] is not None:
            bodies[cell.robot.link_names[k]] = convex(cell.link_clouds[k].convex_hull_vertices())
    bodies[cell.tool.name] = convex(cell.tool.cloud.convex_hull_vertices())
    # machines as their boxes, from the cell file (machine pose o part pose)
    ref = resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"
    spec = yaml.safe_load(ref.read_text(encoding="utf-8"))
    obstacles: dict[str, list] = {}
    for m in spec["machines"]:
        M = pose_matrix(m["pose"]["xyz"], m["pose"].get("rpy_deg", (0, 0, 0)))
        parts = []
        for g in m["geometry"]:
            b = g["box"]
            P = pose_matrix(b["pose"]["xyz"], b["pose"].get("rpy_deg", (0, 0, 0)))
            parts.append((coal.Box(*b["size"]), tf(M @ P)))
        obstacles[m["name"]] = parts
    base = cell.link_clouds[0].transform(cell.base)
    obstacles[cell.robot.link_names[0]] = [(convex(base.convex_hull_vertices()), tf(np.eye(4)))]
    index = {name: i for i, name in enumerate(model.body_names)}
    pairs = []
    for a, b in model.checked_pairs:
        if b in obstacles:
            for shape, T in obstacles[b]:
                pairs.append((index[a], bodies[a], -1, shape, T))
        else:
            pairs.append((index[a], bodies[a], index[b], bodies[b], None))
    return pairs, tf


def coal_check(pairs, tf, poses: np.ndarray, margin: float):  # type: ignore[no-untyped-def]
    """Minimum distance over the pairs per configuration (Python loop) and the rate."""
    import coal

    req = coal.DistanceRequest()
    res = coal.DistanceResult()
    n, nb = poses.shape[:2]
    dmin = np.full(n, np.inf)
    t0 = time.perf_counter()
    for i in range(n):
        tfs = [tf(poses[i, b]) for b in range(nb)]
        best = np.inf
        for a, sa, j, sb, Tb in pairs:
            res.clear()
            d = coal.distance(sa, tfs[a], sb, Tb if j < 0 else tfs[j], req, res)
            if d < best:
                best = d
        dmin[i] = best
    rate = n / (time.perf_counter() - t0)
    return dmin < margin, dmin, rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trajectories", type=int, default=500)
    ap.add_argument("--samples", type=int, default=100, help="configurations per trajectory")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--coal-n", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    t0 = time.perf_counter()
    cell = Workcell.demo()
    model = cell.collision_model
    build = time.perf_counter() - t0
    Q = configurations(cell, args.trajectories, args.samples, args.seed)
    n = len(Q)
    poses = cell.body_poses(Q)
    print(f"cell: {cell}")
    print(
        f"  {model.n_bodies} bodies, {model.n_obstacles} obstacles, "
        f"{len(model.checked_pairs)} checked pairs; spacing {cell.spacing} m, margin "
        f"{cell.margin} m; load + model build {build:.2f} s"
    )
    print(f"  threads: NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")
    print(f"configurations: {n:,} ({args.trajectories} trajectories x {args.samples} samples)")

    r = args.repeats
    t_fk = best_of(lambda: cell.body_poses(Q), r)
    t_b = best_of(lambda: cell.check(Q, precise=False), r)
    t_bm = best_of(lambda: model.check(poses, precise=False), r)
    t_p = best_of(lambda: cell.check(Q, precise=True), r)
    t_pm = best_of(lambda: model.check(poses, precise=True), r)
    print(f"\nrates, one core, best of {r} after warm-up (configurations/s)")
    print(f"  FK alone (cell.body_poses)              {n / t_fk:>12,.0f}")
    print(f"  eq. 6.6 AABB   with FK (cell.check)      {n / t_b:>12,.0f}   target >= 200,000")
    print(f"  eq. 6.6 AABB   without FK (model.check)  {n / t_bm:>12,.0f}")
    print(f"  AABB + precise with FK (cell.check)      {n / t_p:>12,.0f}   target >= 20,000")
    print(f"  AABB + precise without FK (model.check)  {n / t_pm:>12,.0f}")
    if "names" in inspect.signature(cell.check).parameters:
        # cell.check names the colliding pair of every flagged configuration in Python;
        # with eq. 6.6 alone most configurations are flagged, so this is most of its cost
        t_bn = best_of(lambda: cell.check(Q, precise=False, names=False), r)
        t_pn = best_of(lambda: cell.check(Q, precise=True, names=False), r)
        print(f"  eq. 6.6 AABB   with FK, names=False      {n / t_bn:>12,.0f}")
        print(f"  AABB + precise with FK, names=False      {n / t_pn:>12,.0f}")

    rep = cell.check(Q, precise=True)
    coll, aabb = rep.collision, rep.aabb_collision
    fp = aabb & ~coll
    print("\nverdicts")
    print(f"  in collision (precise)     {coll.mean():7.2%}  ({coll.sum():,})")
    print(f"  flagged by eq. 6.6 alone   {aabb.mean():7.2%}  ({aabb.sum():,})")
    print(f"  missed by eq. 6.6          {(coll & ~aabb).sum():,}  (must be 0)")
    print(
        f"  eq. 6.6 false positives    {fp.sum() / max(aabb.sum(), 1):7.2%} of its flags, "
        f"{fp.mean():.2%} of all configurations"
    )

    top = sorted(aabb_by_pair(cell, Q[fp]).items(), key=lambda kv: -kv[1])[:5]
    print(
        "  pairs behind the false positives (share of them whose boxes overlap): "
        + ", ".join(f"{a}-{b} {v:.0%}" for (a, b), v in top)
    )

    pairs, tf = coal_scene(cell)
    cn = min(args.coal_n, n)
    idx = np.random.default_rng(args.seed + 1).choice(n, cn, replace=False)
    c_coll, c_d, c_rate = coal_check(pairs, tf, poses[idx], cell.margin)
    ours = coll[idx]
    print(
        f"\ncoal {getattr(__import__('coal'), '__version__', '?')}: coal.distance per pair "
        f"({len(pairs)} shape pairs: body hulls vs machine boxes / base hull / link hulls), "
        f"Python loop, {cn:,} configurations"
    )
    print(f"  coal                                    {c_rate:>12,.0f} configurations/s")
    print(f"  ratio ours (AABB + precise, with FK) / coal     {n / t_p / c_rate:8.1f}x")
    print(f"  ratio ours (AABB + precise, without FK) / coal  {n / t_pm / c_rate:8.1f}x")
    agree = (c_coll == ours).mean()
    print(
        f"  verdicts agree {agree:.2%}: both collide {(c_coll & ours).sum()}, both free "
        f"{(~c_coll & ~ours).sum()}, coal only {(c_coll & ~ours).sum()}, ours only "
        f"{(~c_coll & ours).sum()}"
    )
    ok = ~ours & np.isfinite(c_d)
    diff = rep.clearance_m[idx][ok] - np.minimum(c_d[ok], model.max_distance)
    print(
        "  clearance ours - coal (free configurations; hulls are fatter than the sampled "
        f"surfaces): median {np.median(diff) * 1000:.1f} mm, 95th pct "
        f"{np.percentile(diff, 95) * 1000:.1f} mm"
    )


if __name__ == "__main__":
    main()
