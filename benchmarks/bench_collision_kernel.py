"""Benchmark of the geometry collision kernel (broad phase and broad + precise phase).

Synthetic scene resembling the demo cell: a 10-body robot-like chain (boxes and
cylinders sampled at 2.5 cm) in random joint configurations, against 4 machines of
3 boxes each; a few self pairs. Prints configurations per second on one core (best of
several runs after warm-up) and the same queries through coal (convex hulls,
``coal.distance`` per pair per configuration in a Python loop).

Run::

    NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_collision_kernel.py
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from cloudtraj.geometry.collision import CollisionModel  # noqa: E402
from cloudtraj.geometry.pointcloud import PointCloud  # noqa: E402

SPACING = 0.025


def _T(R: NDArray[np.float64] | None = None, t: tuple[float, ...] = (0, 0, 0)) -> NDArray:
    M = np.eye(4)
    if R is not None:
        M[:3, :3] = R
    M[:3, 3] = t
    return M


def _rz(q: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(q), np.sin(q)
    M = np.zeros(q.shape + (4, 4))
    M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1] = c, -s, s, c
    M[..., 2, 2] = M[..., 3, 3] = 1
    return M


def _ry(q: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(q), np.sin(q)
    M = np.zeros(q.shape + (4, 4))
    M[..., 0, 0], M[..., 0, 2], M[..., 2, 0], M[..., 2, 2] = c, s, -s, c
    M[..., 1, 1] = M[..., 3, 3] = 1
    return M


def _rx(q: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(q), np.sin(q)
    M = np.zeros(q.shape + (4, 4))
    M[..., 1, 1], M[..., 1, 2], M[..., 2, 1], M[..., 2, 2] = c, -s, s, c
    M[..., 0, 0] = M[..., 3, 3] = 1
    return M


def scene() -> tuple[list[tuple[str, PointCloud]], list[tuple[str, PointCloud]], list]:
    """Machines (world frame) and robot bodies (body frames) and self pairs."""
    s = SPACING
    bodies = [
        ("base", PointCloud.cylinder(0.30, 0.30, s, _T(t=(0, 0, 0.15)))),
        ("column", PointCloud.box([0.45, 0.40, 0.35], s, _T(t=(0.05, 0, 0.175)))),
        ("motor_j2", PointCloud.cylinder(0.12, 0.20, s, _T(t=(0, 0.25, 0)), axis="y")),
        ("lower_arm", PointCloud.box([0.16, 0.18, 0.80], s, _T(t=(0, 0, 0.40)))),
        ("upper_arm", PointCloud.cylinder(0.09, 0.70, s, _T(t=(0.35, 0, 0)), axis="x")),
        ("motor_j3", PointCloud.box([0.25, 0.22, 0.22], s, _T(t=(-0.12, 0, 0)))),
        ("wrist", PointCloud.cylinder(0.07, 0.18, s, _T(t=(0.09, 0, 0)), axis="x")),
        ("flange", PointCloud.cylinder(0.05, 0.04, s, _T(t=(0.02, 0, 0)), axis="x")),
        ("tool", PointCloud.box([0.28, 0.10, 0.10], s, _T(t=(0.14, 0, 0)))),
        ("gripper", PointCloud.box([0.06, 0.16, 0.06], s, _T(t=(0.03, 0, 0)))),
    ]
    machines = []
    rng = np.random.default_rng(7)
    for j, ang in enumerate(np.deg2rad([0, 90, 180, 270])):
        parts = []
        rad = 1.45 + 0.1 * j
        c, sn = np.cos(ang), np.sin(ang)
        R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
        for size, off in (
            ((0.8, 1.0, 0.9), (0.0, 0.0, 0.45)),
            ((0.5, 0.6, 0.5), (-0.1, 0.1, 1.15)),
            ((0.3, 0.9, 0.08), (-0.45, 0.0, 0.85)),
        ):
            jitter = rng.uniform(-0.03, 0.03, 3)
            t = R @ (np.array([rad, 0, 0]) + np.array(off) + jitter)
            parts.append(PointCloud.box(size, s, _T(R, tuple(t))))
        machines.append((f"machine{j}", PointCloud.concatenate(parts)))
    self_pairs = [(8, 3), (8, 0), (9, 1), (6, 1), (8, 1)]
    return machines, bodies, self_pairs


def robot_poses(n: int, seed: int = 0) -> NDArray[np.float64]:
    """(n, 10, 4, 4) world poses of the chain for random joint angles."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(
        [-np.pi, -1.2, -1.6, -np.pi, -2.0, -np.pi], [np.pi, 1.2, 1.2, np.pi, 2.0, np.pi], (n, 6)
    )
    one = np.broadcast_to(np.eye(4), (n, 4, 4))
    base = one.copy()
    col = _rz(q[:, 0])
    j2 = col @ _T(t=(0.10, 0, 0.45)) @ _ry(q[:, 1])
    lower = j2
    j3 = lower @ _T(t=(0, 0, 0.80)) @ _ry(q[:, 2])
    upper = j3
    wrist = upper @ _T(t=(0.70, 0, 0)) @ _rx(q[:, 3]) @ _ry(q[:, 4])
    flange = wrist @ _T(t=(0.18, 0, 0)) @ _rx(q[:, 5])
    tool = flange @ _T(t=(0.04, 0, 0))
    grip = tool @ _T(t=(0.28, 0, 0))
    return np.ascontiguousarray(
        np.stack([base, col, j2, lower, upper, j3, wrist, flange, tool, grip], axis=1)
    )


def best_rate(fn, n: int, repeats: int) -> float:  # type: ignore[no-untyped-def]
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best


def coal_rate(model_parts, poses: NDArray[np.float64], pairs, n: int) -> float:  # type: ignore[no-untyped-def]
    import coal

    def convex(pts: NDArray[np.float64]):  # type: ignore[no-untyped-def]
        v = coal.StdVec_Vec3s()
        for p in pts:
            v.append(np.asarray(p, dtype=np.float64))
        return coal.ConvexBase.convexHull(v, False, "")

    machines, bodies = model_parts
    m_shapes = [convex(PointCloud(c.points).convex_hull_vertices()) for _, c in machines]
    b_shapes = [convex(c.convex_hull_vertices()) for _, c in bodies]
    ident = coal.Transform3s()
    req = coal.DistanceRequest()
    res = coal.DistanceResult()
    t0 = time.perf_counter()
    for i in range(n):
        tfs = []
        for b in range(len(bodies)):
            tf = coal.Transform3s()
            tf.setRotation(poses[i, b, :3, :3])
            tf.setTranslation(poses[i, b, :3, 3])
            tfs.append(tf)
        for kind, b, j in pairs:
            res.clear()
            if kind == 0:
                coal.distance(b_shapes[b], tfs[b], m_shapes[j], ident, req, res)
            else:
                coal.distance(b_shapes[b], tfs[b], b_shapes[j], tfs[j], req, res)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="configurations per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--margin", type=float, default=0.02)
    ap.add_argument("--resolution", type=float, default=0.02)
    ap.add_argument("--coal-n", type=int, default=2000)
    args = ap.parse_args()

    machines, bodies, self_pairs = scene()
    nbp = sum(len(c) for _, c in bodies)
    nmp = sum(len(c) for _, c in machines)
    print(f"scene: {len(bodies)} bodies ({nbp} points), {len(machines)} machines ({nmp} points)")
    t0 = time.perf_counter()
    model = CollisionModel(
        machines, bodies, self_pairs=self_pairs, margin=args.margin, resolution=args.resolution
    )
    print(
        f"model build: {time.perf_counter() - t0:.2f} s  (resolution {args.resolution} m, "
        f"margin {args.margin} m, tolerance {model.tolerance * 1000:.1f} mm, "
        f"{len(model.checked_pairs)} pairs)"
    )
    poses = robot_poses(args.n)
    model.check(poses[:100], precise=True)  # warm-up / compile
    model.check(poses[:100], precise=False)
    r_b = best_rate(lambda: model.check(poses, precise=False), args.n, args.repeats)
    r_p = best_rate(lambda: model.check(poses, precise=True), args.n, args.repeats)
    rep = model.check(poses, precise=True)
    rb = model.check(poses, precise=False)
    threads = os.environ["NUMBA_NUM_THREADS"]
    print(f"configurations: {args.n}, single thread (NUMBA_NUM_THREADS={threads})")
    print(f"  AABB (eq. 6.6) alone : {r_b:12,.0f} configurations/s")
    print(f"  AABB + precise       : {r_p:12,.0f} configurations/s")
    nc = int(rep.collision.sum())
    na = int(rb.aabb_collision.sum())
    print(
        f"  colliding (precise): {nc / args.n:.1%}; boxes flag {na / args.n:.1%}; "
        f"box false-positive rate {(na - nc) / max(na, 1):.1%}"
    )
    print(
        f"  clearance: median {np.median(rep.clearance_m) * 1000:.0f} mm "
        f"(capped at {model.max_distance} m)"
    )
    no = len(machines)
    pairs = [(0, b, j) for b in range(len(bodies)) for j in range(no)] + [
        (1, a, b) for a, b in self_pairs
    ]
    cn = min(args.coal_n, args.n)
    r_c = coal_rate((machines, bodies), poses, pairs, cn)
    print(
        f"  coal convex-hull distance, Python loop over {len(pairs)} pairs: "
        f"{r_c:12,.0f} configurations/s"
    )
    print(f"  ratio AABB+precise / coal: {r_p / r_c:.1f}x; AABB / coal: {r_b / r_c:.1f}x")


if __name__ == "__main__":
    main()
