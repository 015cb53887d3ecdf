"""CollisionModel against brute-force references (cdist over all transformed points)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from cloudtraj import PointCloud
from cloudtraj.errors import InputError
from cloudtraj.geometry.collision import CollisionModel, Query


def _pose(rng: np.random.Generator, lo: float, hi: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(lo, hi, 3)
    return T


def _random_shape(rng: np.random.Generator, spacing: float) -> PointCloud:
    kind = rng.integers(4)
    if kind == 0:
        return PointCloud.box(rng.uniform(0.05, 0.4, 3), spacing)
    if kind == 1:
        return PointCloud.cylinder(rng.uniform(0.03, 0.15), rng.uniform(0.05, 0.4), spacing)
    if kind == 2:
        return PointCloud.sphere(rng.uniform(0.05, 0.2), spacing)
    return PointCloud(rng.uniform(-0.15, 0.15, (int(rng.integers(1, 60)), 3)))


def _scene(seed: int):
    rng = np.random.default_rng(seed)
    sp = 0.04
    obstacles = []
    for j in range(int(rng.integers(1, 4))):
        parts = [
            _random_shape(rng, sp).transform(_pose(rng, -0.6, 0.6))
            for _ in range(int(rng.integers(1, 3)))
        ]
        obstacles.append((f"m{j}", PointCloud.concatenate(parts)))
    bodies = [(f"b{k}", _random_shape(rng, sp)) for k in range(int(rng.integers(2, 5)))]
    nb = len(bodies)
    self_pairs = [(0, nb - 1)] + ([(1, nb - 1)] if nb > 2 else [])
    if seed % 2:
        obstacle_pairs = [(b, j) for b in range(nb) for j in range(len(obstacles)) if (b + j) % 2]
    else:
        obstacle_pairs = None
    margin = float(rng.choice([0.0, 0.02, 0.06]))
    return rng, obstacles, bodies, self_pairs, obstacle_pairs, margin


def _checked(obstacles, bodies, self_pairs, obstacle_pairs):
    no = len(obstacles)
    op = obstacle_pairs
    if op is None:
        op = [(b, j) for b in range(len(bodies)) for j in range(no)]
    return [(b, j, False) for b, j in op] + [(a, b, True) for a, b in self_pairs]


def _brute(obstacles, bodies, checked, poses, margin):
    n = len(poses)
    dmin = np.full(n, np.inf)
    box_min = np.full(n, np.inf)
    box_hit = np.zeros(n, bool)
    for i in range(n):
        W = [
            c.points @ poses[i, b, :3, :3].T + poses[i, b, :3, 3] for b, (_, c) in enumerate(bodies)
        ]
        for a, j, is_self in checked:
            other = W[j] if is_self else obstacles[j][1].points
            dmin[i] = min(dmin[i], cdist(W[a], other).min())
            alo, ahi = W[a].min(0), W[a].max(0)
            olo, ohi = other.min(0), other.max(0)
            box_hit[i] |= bool(np.all((olo - margin <= ahi) & (ohi + margin >= alo)))
            gap = np.maximum(np.maximum(olo - ahi, alo - ohi), 0.0)
            box_min[i] = min(box_min[i], float(np.linalg.norm(gap)))
    return dmin, box_min, box_hit


def _scene_model(seed: int, n: int):
    """A random scene, its model (3 cm grid, 0.2 m cap), n random poses, the checked pairs."""
    rng, obstacles, bodies, self_pairs, obstacle_pairs, margin = _scene(seed)
    model = CollisionModel(
        obstacles, bodies, self_pairs, obstacle_pairs, margin=margin, resolution=0.03,
        max_distance=0.2,
    )  # fmt: skip
    poses = np.stack([[_pose(rng, -0.7, 0.7) for _ in bodies] for _ in range(n)])
    checked = _checked(obstacles, bodies, self_pairs, obstacle_pairs)
    return rng, obstacles, bodies, margin, model, poses, checked


@pytest.mark.parametrize("seed", range(16))
def test_against_brute_force(seed: int) -> None:
    rng, obstacles, bodies, margin, model, poses, checked = _scene_model(seed, 200)
    n = len(poses)
    d, box_min, box_hit = _brute(obstacles, bodies, checked, poses, margin)

    rep = model.check(poses)
    assert rep.collision.shape == (n,) and rep.pair.shape == (n, 2)
    np.testing.assert_array_equal(rep.collision, d < margin)  # never missed, never invented
    exact = d < model.exact_band
    np.testing.assert_allclose(rep.clearance_m[exact], d[exact], rtol=0, atol=1e-12)
    capped = np.minimum(d, model.max_distance)
    err = rep.clearance_m - capped
    assert err.min() >= -1e-9
    assert err.max() <= model.tolerance
    np.testing.assert_array_equal(rep.aabb_collision, box_hit)

    broad = model.check(poses, precise=False)
    np.testing.assert_array_equal(broad.aabb_collision, box_hit)
    np.testing.assert_array_equal(broad.collision, box_hit)
    np.testing.assert_allclose(broad.clearance_m, box_min, rtol=0, atol=1e-12)
    # boxes are conservative: every precise collision is flagged by the boxes
    assert not np.any(rep.collision & ~rep.aabb_collision)
    # the reported pair is the colliding one
    for i in np.flatnonzero(rep.collision):
        a = rep.pair[i, 0]
        names = rep.pair_names(int(i))
        assert names[0] == bodies[a][0]


def test_near_margin_and_pair_codes() -> None:
    """Two boxes at distances sweeping across the margin; obstacle and self pairs."""
    sp = 0.02
    box = PointCloud.box([0.2, 0.2, 0.2], sp)
    obstacles = [("wall", PointCloud.box([0.1, 1.0, 1.0], sp))]
    bodies = [("a", box), ("b", box)]
    margin = 0.05
    model = CollisionModel(obstacles, bodies, self_pairs=[(0, 1)], margin=margin, resolution=0.02)
    gaps = np.linspace(0.0, 0.12, 61)
    poses = np.tile(np.eye(4), (len(gaps), 2, 1, 1))
    poses[:, 0, 0, 3] = 0.05 + 0.1 + gaps  # wall face at x=0.05, box half size 0.1
    poses[:, 1, 0, 3] = 10.0  # far away
    rep = model.check(poses)
    np.testing.assert_array_equal(rep.collision, gaps < margin - 1e-12)
    near = gaps < model.exact_band - 1e-9
    np.testing.assert_allclose(rep.clearance_m[near], gaps[near], atol=1e-12)
    assert rep.pair_names(0) == ("a", "wall")
    assert tuple(rep.pair[0]) == (0, 0)
    # self pair: body b right next to a
    poses[:, 1, 0, 3] = poses[:, 0, 0, 3] + 0.2 + 0.01
    rep = model.check(poses)
    assert rep.collision.all()
    np.testing.assert_allclose(rep.clearance_m, np.minimum(gaps, 0.01), atol=1e-12)
    assert tuple(rep.pair[-1]) == (0, 1 + 1)  # code = n_obstacles + body index
    assert rep.pair_names(len(gaps) - 1) == ("a", "b")


def test_no_pairs_and_single_configuration() -> None:
    bodies = [("a", PointCloud.box([0.1, 0.1, 0.1], 0.05))]
    model = CollisionModel([], bodies)
    rep = model.check(np.eye(4)[None])
    assert rep.collision.tolist() == [False]
    assert rep.clearance_m[0] == np.inf
    assert rep.pair_names(0) == ("", "")


def test_input_validation() -> None:
    box = PointCloud.box([0.1, 0.1, 0.1], 0.05)
    obstacles = [("m", box)]
    bodies = [("a", box), ("b", box)]
    model = CollisionModel(obstacles, bodies, resolution=0.05)
    with pytest.raises(InputError, match=r"shape \(N, 2, 4, 4\)"):
        model.check(np.zeros((3, 1, 4, 4)))
    bad = np.tile(np.eye(4), (2, 2, 1, 1))
    bad[1, 0, 0, 3] = np.nan
    with pytest.raises(InputError, match="configuration 1, body 0"):
        model.check(bad)
    bad[1, 0, 0, 3] = 0.0
    bad[0, 1, 0, 0] = 2.0
    with pytest.raises(InputError, match="rigid"):
        model.check(bad)
    with pytest.raises(InputError, match="margin"):
        CollisionModel(obstacles, bodies, margin=-0.1)
    with pytest.raises(InputError, match="resolution"):
        CollisionModel(obstacles, bodies, resolution=0)
    with pytest.raises(InputError, match="self_pairs"):
        CollisionModel(obstacles, bodies, self_pairs=[(0, 0)])
    with pytest.raises(InputError, match="self_pairs"):
        CollisionModel(obstacles, bodies, self_pairs=[(0, 5)])
    with pytest.raises(InputError, match="obstacle_pairs"):
        CollisionModel(obstacles, bodies, obstacle_pairs=[(0, 1)])
    with pytest.raises(InputError, match="PointCloud"):
        CollisionModel([("m", np.zeros((3, 3)))], bodies)


def test_check_is_the_default_query() -> None:
    """check() is query() with the default Query (and its precise/exact options), to the
    bit; a query's options are validated."""
    rng, obstacles, bodies, margin, model, poses, checked = _scene_model(7, 120)
    for precise in (True, False):
        for exact in (True, False):
            a = model.check(poses, precise, exact)
            b = model.query(poses, Query(precise=precise, exact=exact))
            for f in ("collision", "clearance_m", "pair", "aabb_collision"):
                np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
            assert a.precise is b.precise is precise
    with pytest.raises(InputError, match="at_least must be >= the margin"):
        model.query(poses, Query(at_least=margin - 0.01))
    with pytest.raises(InputError, match="rigid"):
        model.query(poses * 2.0, Query())
    # validate=False takes the poses as given (the caller vouches for them)
    fast = model.query(poses, Query(validate=False))
    np.testing.assert_array_equal(fast.clearance_m, model.check(poses).clearance_m)


def test_threads_give_the_same_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    """A large check split over threads (CLOUDTRAJ_THREADS) answers as one thread does."""
    rng, obstacles, bodies, margin, model, poses, checked = _scene_model(5, 5000)
    sweep = rng.uniform(0.0, 0.05, (len(poses), len(checked)))
    rows = rng.integers(0, len(poses), 4500)
    spec = Query(sweep=sweep, rows=rows, exact=False, at_least=margin + 0.03)
    monkeypatch.setenv("CLOUDTRAJ_THREADS", "1")
    one = [model.check(poses), model.query(poses, spec)]
    monkeypatch.setenv("CLOUDTRAJ_THREADS", "3")
    three = [model.check(poses), model.query(poses, spec)]
    for a, b in zip(one, three, strict=True):
        assert a.collision.any() and not a.collision.all()
        for f in ("collision", "clearance_m", "pair", "aabb_collision"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    monkeypatch.setenv("CLOUDTRAJ_THREADS", "many")
    with pytest.raises(InputError, match="CLOUDTRAJ_THREADS.*'many'"):
        model.check(poses[:3])


def test_pair_bodies_name_the_source_of_each_motion() -> None:
    """pair_bodies: (source body, target body or -1) per checked pair; of a self pair the
    body with fewer points is the source."""
    big, small = PointCloud.box([0.4, 0.4, 0.4], 0.02), PointCloud.box([0.1, 0.1, 0.1], 0.05)
    model = CollisionModel(
        [("m", small)], [("big", big), ("small", small)], self_pairs=[(0, 1)], resolution=0.05
    )
    assert model.checked_pairs == [("big", "m"), ("small", "m"), ("big", "small")]
    assert model.pair_bodies.tolist() == [[0, -1], [1, -1], [1, 0]]
    assert model.pair_motion.tolist() == [0, 1, 2]
    assert not model.pair_bodies.flags.writeable and not model.pair_inflation.flags.writeable


def _pair_distances(obstacles, bodies, checked, poses):
    """(N, P) exact distance of every checked pair (cdist), in checked_pairs order."""
    out = np.empty((len(poses), len(checked)))
    for i in range(len(poses)):
        W = [
            c.points @ poses[i, b, :3, :3].T + poses[i, b, :3, 3] for b, (_, c) in enumerate(bodies)
        ]
        for p, (a, j, is_self) in enumerate(checked):
            other = W[j] if is_self else obstacles[j][1].points
            out[i, p] = cdist(W[a], other).min()
    return out


@pytest.mark.parametrize("seed", range(8))
def test_sweep_against_brute_force(seed: int) -> None:
    """With a per-pair sweep every answer refers to min_p (d_p - sweep_p), exactly as the
    module's guarantees say; the cheap boxes (exact_boxes=False) change nothing else."""
    rng, obstacles, bodies, margin, model, poses, checked = _scene_model(100 + seed, 150)
    assert [(bodies[a][0], (bodies if s else obstacles)[j][0]) for a, j, s in checked] == (
        model.checked_pairs
    )
    D = _pair_distances(obstacles, bodies, checked, poses)
    sweep = rng.uniform(0.0, 0.1, D.shape) * (rng.random(D.shape) < 0.7)
    swept = (D - sweep).min(axis=1)
    for boxes in (True, False):
        rep = model.query(poses, Query(sweep=sweep, exact_boxes=boxes))
        np.testing.assert_array_equal(rep.collision, swept < margin)
        exact = swept < model.exact_band
        np.testing.assert_allclose(rep.clearance_m[exact], swept[exact], rtol=0, atol=1e-12)
        err = rep.clearance_m - np.minimum(swept, model.max_distance)
        assert err.min() >= -1e-9 and err.max() <= model.tolerance
        # "at least the margin" with an early stop: the verdict is unchanged
        fast = model.query(
            poses, Query(sweep=sweep, exact=False, at_least=margin, exact_boxes=boxes)
        )
        np.testing.assert_array_equal(fast.collision, swept < margin)
        assert np.all(fast.clearance_m[~fast.collision] >= margin)
        # some rows, out of order and repeated, checked in place: the same answers
        rows = rng.integers(0, len(poses), 40)
        sub = model.query(poses, Query(sweep=sweep, exact_boxes=boxes, rows=rows))
        np.testing.assert_array_equal(sub.collision, swept[rows] < margin)
        ok = exact[rows]
        np.testing.assert_allclose(sub.clearance_m[ok], swept[rows][ok], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(sub.clearance_m, rep.clearance_m[rows])
    with pytest.raises(InputError, match="rows"):
        model.query(poses, Query(rows=[0, len(poses)]))
    # zero sweep is no sweep
    plain = model.check(poses)
    zero = model.query(poses, Query(sweep=np.zeros_like(D)))
    np.testing.assert_array_equal(plain.clearance_m, zero.clearance_m)
    with pytest.raises(InputError, match="sweep"):
        model.query(poses, Query(sweep=-sweep - 1e-3))
    with pytest.raises(InputError, match="sweep"):
        model.query(poses, Query(sweep=sweep[:, :1]))


def test_pair_steps_bound_the_motion_of_every_point() -> None:
    """pair_steps >= the largest displacement of any point of the source body relative to
    its target (brute force over the points); equal to it for a pure translation."""
    rng, obstacles, bodies, self_pairs, obstacle_pairs, margin = _scene(3)
    model = CollisionModel(obstacles, bodies, self_pairs, obstacle_pairs, margin=margin)
    checked = _checked(obstacles, bodies, self_pairs, obstacle_pairs)
    # a smooth random motion: small random turns and shifts per step
    n = 40
    poses = np.empty((n, len(bodies), 4, 4))
    poses[0] = [_pose(rng, -0.5, 0.5) for _ in bodies]
    for k in range(1, n):
        for b in range(len(bodies)):
            step = np.eye(4)
            step[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix()
            step[:3, 3] = rng.normal(0, 0.02, 3)
            poses[k, b] = poses[k - 1, b] @ step
    S = model.pair_steps(poses)
    assert S.shape == (n - 1, len(checked))
    per_motion = model.pair_steps(poses, per_motion=True)
    np.testing.assert_array_equal(per_motion[:, model.pair_motion], S)
    # a sweep given per motion is the same as the same sweep given per pair
    sw = np.vstack([per_motion, per_motion[-1:]])
    a = model.query(poses, Query(sweep=sw[:, model.pair_motion]))
    b = model.query(poses, Query(sweep=sw, sweep_per_motion=True))
    np.testing.assert_array_equal(a.clearance_m, b.clearance_m)
    np.testing.assert_array_equal(a.pair, b.pair)
    for p, (a, j) in enumerate(model.pair_bodies):
        src, tgt = int(a), int(j)
        X = bodies[src][1].points
        for k in range(n - 1):
            M0, M1 = poses[k, src], poses[k + 1, src]
            if tgt >= 0:
                M0 = np.linalg.inv(poses[k, tgt]) @ M0
                M1 = np.linalg.inv(poses[k + 1, tgt]) @ M1
            true = np.linalg.norm(X @ (M1[:3, :3] - M0[:3, :3]).T + M1[:3, 3] - M0[:3, 3], axis=1)
            assert true.max() <= S[k, p] + 1e-12
    # pure translation: the bound is the translation itself
    moved = poses.copy()
    moved[1:] = moved[0]
    moved[1:, :, 0, 3] += 0.01 * np.arange(1, n)[:, None]
    S = model.pair_steps(moved)
    obstacle_pairs_idx = model.pair_bodies[:, 1] < 0
    np.testing.assert_allclose(S[:, obstacle_pairs_idx], 0.01, atol=1e-8)
    np.testing.assert_allclose(S[:, ~obstacle_pairs_idx], 0.0, atol=1e-8)


def test_motion_deltas_bound_the_displacement_from_the_reference() -> None:
    """motion_deltas >= the largest displacement of any point of a pair's source body,
    relative to its target, between a configuration and the reference configuration it is
    paired with (brute force over the points), equal to pair_steps between the two, and the
    translation itself for a pure translation."""
    rng, obstacles, bodies, self_pairs, obstacle_pairs, margin = _scene(4)
    model = CollisionModel(obstacles, bodies, self_pairs, obstacle_pairs, margin=margin)
    K, N, nb = 12, 36, len(bodies)
    ref = np.array([[_pose(rng, -0.5, 0.5) for _ in bodies] for _ in range(K)])
    pair_of = rng.integers(0, K, N)  # the reference configuration of each
    poses = np.empty((N, nb, 4, 4))
    for e in range(N):
        for b in range(nb):
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.05, 3)).as_matrix()
            turn[:3, 3] = rng.normal(0, 0.02, 3)
            poses[e, b] = ref[pair_of[e], b] @ turn
    D = model.motion_deltas(ref, poses, pair_of)
    assert D.shape == (N, len(model.checked_pairs))
    per_motion = model.motion_deltas(ref, poses, pair_of, per_motion=True)
    np.testing.assert_array_equal(per_motion[:, model.pair_motion], D)
    for e in range(N):
        k = pair_of[e]
        np.testing.assert_array_equal(D[e], model.pair_steps(np.stack([ref[k], poses[e]]))[0])
        for p, (a, j) in enumerate(model.pair_bodies):
            src, tgt = int(a), int(j)
            M0, M1 = ref[k, src], poses[e, src]
            if tgt >= 0:
                M0 = np.linalg.inv(ref[k, tgt]) @ M0
                M1 = np.linalg.inv(poses[e, tgt]) @ M1
            X = bodies[src][1].points
            true = np.linalg.norm(X @ (M1[:3, :3] - M0[:3, :3]).T + M1[:3, 3] - M0[:3, 3], axis=1)
            assert true.max() <= D[e, p] + 1e-12
    # rows compare chosen configurations in place
    rows = np.array([30, 7, 8, 31, 2, 3])
    np.testing.assert_array_equal(
        model.motion_deltas(ref, poses, pair_of[rows], rows=rows), D[rows]
    )
    shifted = ref.copy()
    shifted[:, :, 1, 3] += 0.03
    D = model.motion_deltas(ref, shifted, np.arange(K))
    world = model.pair_bodies[:, 1] < 0
    np.testing.assert_allclose(D[:, world], 0.03, atol=1e-8)
    np.testing.assert_allclose(D[:, ~world], 0.0, atol=1e-8)
    with pytest.raises(InputError, match="reference_rows"):
        model.motion_deltas(ref, poses, pair_of[:-1])
    with pytest.raises(InputError, match="reference_rows"):
        model.motion_deltas(ref, poses, pair_of + K)
    with pytest.raises(InputError, match="rows"):
        model.motion_deltas(ref, poses, pair_of[:2], rows=[0, N])


# ------------------------------------------------------------- sampling accounted for
def _surface_box(rng: np.random.Generator, size: np.ndarray, n: int) -> np.ndarray:
    """n points uniform on the faces of a box centred at the origin (true surface)."""
    a = rng.integers(0, 3, n)
    P = rng.uniform(-0.5, 0.5, (n, 3)) * size
    P[np.arange(n), a] = np.where(rng.random(n) < 0.5, -0.5, 0.5) * size[a]
    return P


@pytest.mark.parametrize("size", [(0.56, 0.30, 0.08), (0.7, 0.6, 0.1), (0.04, 0.26, 0.36)])
def test_box_covering_radius_bounds_the_true_surface(size):
    from scipy.spatial import cKDTree

    s = np.asarray(size)
    h = 0.03
    lin, planar = PointCloud.box_covering(s, h)
    assert lin == 0.0
    rng = np.random.default_rng(0)
    Y = _surface_box(rng, s, 60_000)
    d = cKDTree(PointCloud.box(s, h).points).query(Y)[0]
    assert d.max() <= planar
    assert d.max() >= 0.9 * planar  # and not loose
    assert planar <= h / np.sqrt(2) + 1e-9


@pytest.mark.parametrize("rl", [(0.13, 0.06), (0.45, 0.28), (0.1, 0.04), (0.25, 0.44)])
def test_cylinder_covering_radius_bounds_the_true_surface(rl):
    from scipy.spatial import cKDTree

    r, L = rl
    h = 0.03
    lin, planar = PointCloud.cylinder_covering(r, L, h)
    rng = np.random.default_rng(1)
    n = 60_000
    phi = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-L / 2, L / 2, n)
    mantle = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    rho = r * np.sqrt(rng.random(n))
    cap = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.sign(z) * L / 2])
    d = cKDTree(PointCloud.cylinder(r, L, h).points).query(np.vstack([mantle, cap]))[0]
    assert d.max() <= lin + planar
    assert d.max() >= 0.8 * planar
    n_ang = max(8, np.ceil(2 * np.pi * r / h))
    assert lin == pytest.approx(r * (1 - np.cos(np.pi / n_ang)), rel=1e-6, abs=1e-8)


def _coal_distance(shape_a, Ta, shape_b, Tb) -> float:
    import coal

    req, res = coal.DistanceRequest(), coal.DistanceResult()
    A = coal.Transform3s(Ta[:3, :3], Ta[:3, 3])
    B = coal.Transform3s(Tb[:3, :3], Tb[:3, 3])
    return max(float(coal.distance(shape_a, A, shape_b, B, req, res)), 0.0)


def test_box_against_a_point_reports_a_lower_bound_of_the_true_distance():
    """A sampled box (3 cm) and a point at a known distance from its true surface: every
    clearance at or above the margin is <= the true distance and within the covering
    radius of it; a point closer than the margin is always a collision."""
    size = np.array([0.7, 0.6, 0.1])
    h, margin = 0.03, 0.02
    cover = PointCloud.box_covering(size, h)
    model = CollisionModel(
        [("box", PointCloud.box(size, h))], [("point", PointCloud(np.zeros((1, 3))))],
        margin=margin, resolution=h, obstacle_covering=[cover],
    )  # fmt: skip
    plain = CollisionModel(
        [("box", PointCloud.box(size, h))], [("point", PointCloud(np.zeros((1, 3))))],
        margin=margin, resolution=h,
    )  # fmt: skip
    assert model.pair_inflation[0] == pytest.approx(np.hypot(margin, cover[1]) - margin)
    rng = np.random.default_rng(4)
    n = 3000
    # above the top face (over cell centres, edges and corners too) and off the sides
    X = rng.uniform(-0.5, 0.5, (n, 3)) * (size + 0.2)
    X[: n // 2, 2] = size[2] / 2 + rng.uniform(0.0, 0.12, n // 2)
    true = np.linalg.norm(np.maximum(np.abs(X) - size / 2, 0.0), axis=1)
    keep = true > 0  # outside the solid
    X, true = X[keep], true[keep]
    T = np.tile(np.eye(4), (len(X), 1, 1, 1))
    T[:, 0, :3, 3] = X
    rep = model.check(T)
    c = rep.clearance_m
    assert np.all(rep.collision[true < margin])  # sound
    free = ~rep.collision
    assert free.sum() > 200 and (~free).sum() > 200
    # a lower bound of the true distance where it is exact (below the exact band), and at
    # most the kernel's tolerance above it beyond
    exact = free & (c < model.exact_band)
    assert exact.sum() > 100
    assert np.all(c[exact] <= true[exact] + 1e-12)
    assert np.all(c[free] <= true[free] + model.tolerance)
    assert np.all(c >= np.minimum(true, model.max_distance) - cover[1] - 1e-9)  # and close
    # the points alone overestimate it by up to the covering radius near the margin
    raw = plain.check(T).clearance_m
    assert np.any(raw[true < margin] >= margin)  # what the audit found
    assert (raw - true).max() > 0.5 * cover[1]


def test_sampled_shapes_never_closer_than_the_reported_clearance():
    """Boxes and cylinders sampled at 3 cm, at random poses, against coal's exact
    distances between the true shapes: verdicts sound, clearances lower bounds."""
    import coal

    h, margin = 0.03, 0.02
    rng = np.random.default_rng(9)
    box_a = np.array([0.4, 0.3, 0.2])
    r, L = 0.12, 0.3
    box_b = np.array([0.5, 0.25, 0.1])
    model = CollisionModel(
        [("B", PointCloud.box(box_b, h))],
        [("A", PointCloud.box(box_a, h)), ("C", PointCloud.cylinder(r, L, h))],
        margin=margin, resolution=h,
        body_covering=[PointCloud.box_covering(box_a, h), PointCloud.cylinder_covering(r, L, h)],
        obstacle_covering=[PointCloud.box_covering(box_b, h)],
    )  # fmt: skip
    shapes = [coal.Box(*box_a), coal.Cylinder(r, L)]
    target = coal.Box(*box_b)
    n = 400
    poses = np.stack([[_pose(rng, -0.45, 0.45) for _ in range(2)] for _ in range(n)])
    true = np.array(
        [
            min(_coal_distance(shapes[k], poses[i, k], target, np.eye(4)) for k in range(2))
            for i in range(n)
        ]
    )
    rep = model.check(poses)
    assert np.all(rep.collision[true < margin])
    free = ~rep.collision
    assert free.sum() > 30 and (true < margin).sum() > 30
    c = rep.clearance_m
    exact = free & (c < model.exact_band)
    assert exact.sum() > 10
    assert np.all(c[exact] <= true[exact] + 1e-9)
    assert np.all(c[free] <= true[free] + model.tolerance)
    # and at most the sampling's covering (plus the kernel's tolerance) below it
    cb = PointCloud.box_covering(box_b, h)
    covers = [PointCloud.box_covering(box_a, h), PointCloud.cylinder_covering(r, L, h)]
    worst = max(ca[0] + cb[0] + np.hypot(ca[1], cb[1]) for ca in covers)
    cap = np.minimum(true, model.max_distance)
    assert np.all(c >= cap - worst - 1e-9)
