"""PointCloud: construction, file round trips, errors, primitives, mesh sampling."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from cloudtraj import PointCloud
from cloudtraj.errors import InputError, UnitsWarning


@pytest.fixture
def cloud() -> PointCloud:
    rng = np.random.default_rng(0)
    return PointCloud(rng.uniform(-1.0, 2.0, (500, 3)))


def test_copy_and_readonly() -> None:
    a = np.zeros((3, 3))
    c = PointCloud(a)
    a[0, 0] = 5.0
    assert c.points[0, 0] == 0.0
    with pytest.raises(ValueError):
        c.points[0, 0] = 1.0
    assert len(c) == 3
    np.testing.assert_array_equal(c.bounds, np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [
        ("a.ply", {"binary": True}),
        ("a.ply", {"binary": False}),
        ("a.pcd", {"binary": True}),
        ("a.pcd", {"binary": False}),
        ("a.xyz", {}),
        ("a.txt", {}),
        ("a.csv", {}),
        ("a.npy", {}),
    ],
)
def test_round_trip(tmp_path: Path, cloud: PointCloud, name: str, kwargs: dict) -> None:
    path = tmp_path / name
    cloud.save(path, **kwargs)
    back = PointCloud.load(path)
    np.testing.assert_allclose(back.points, cloud.points, rtol=0, atol=1e-12)
    assert back.source == str(path)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_pcd_binary_compressed(tmp_path: Path, cloud: PointCloud) -> None:
    import pypcd4

    pc = pypcd4.PointCloud.from_points(cloud.points, ("x", "y", "z"), (np.float64,) * 3)
    pc.save(tmp_path / "c.pcd", encoding=pypcd4.Encoding.BINARY_COMPRESSED)
    np.testing.assert_array_equal(PointCloud.load(tmp_path / "c.pcd").points, cloud.points)


def test_text_variants(tmp_path: Path) -> None:
    p = tmp_path / "h.csv"
    p.write_text("X, Y, Z, intensity\n1, 2, 3, 9\n4, 5, 6, 9\n")
    np.testing.assert_array_equal(PointCloud.load(p).points, [[1, 2, 3], [4, 5, 6]])
    p = tmp_path / "w.txt"
    p.write_text("# comment\n1 2 3\n\n4\t5   6\n")
    np.testing.assert_array_equal(PointCloud.load(p).points, [[1, 2, 3], [4, 5, 6]])


def test_save_replaces_atomically(tmp_path: Path, cloud: PointCloud) -> None:
    path = tmp_path / "a.npy"
    PointCloud(np.ones((2, 3))).save(path)
    cloud.save(path)
    assert len(PointCloud.load(path)) == len(cloud)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy"]


def test_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="empty"):
        PointCloud(np.zeros((0, 3)))
    with pytest.raises(InputError, match="shape"):
        PointCloud(np.zeros((4, 2)))
    with pytest.raises(InputError, match="NaN or inf"):
        PointCloud([[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(InputError, match="NaN or inf"):
        PointCloud([[0, 0, np.inf]])
    bad = tmp_path / "bad.xyz"
    bad.write_text("0 0 0\nnan 1 2\n")
    with pytest.raises(InputError, match=r"bad\.xyz.*NaN"):
        PointCloud.load(bad)
    empty = tmp_path / "empty.xyz"
    empty.write_text("")
    with pytest.raises(InputError, match=r"empty\.xyz.*empty"):
        PointCloud.load(empty)
    unk = tmp_path / "a.las"
    unk.write_text("x")
    with pytest.raises(InputError, match=r"a\.las.*unknown file suffix.*\.ply"):
        PointCloud.load(unk)
    with pytest.raises(InputError, match="suffix"):
        PointCloud(np.zeros((1, 3))).save(tmp_path / "a.stl")
    with pytest.raises(InputError, match="not found"):
        PointCloud.load(tmp_path / "missing.ply")
    for name, content in [
        ("g.ply", b"\x00\x01garbage\xff" * 20),
        ("g.pcd", b"not a pcd header\n1 2 3\n"),
        ("g.npy", b"garbage"),
        ("g.xyz", b"hello world foo\nbar baz qux\n"),
        ("g.csv", b"1,2\n3,4\n"),
        ("g.stl", b"garbage"),
    ]:
        path = tmp_path / name
        path.write_bytes(content)
        kw = {"spacing": 0.1} if name.endswith(".stl") else {}
        with pytest.raises(InputError, match=name.replace(".", r"\.")):
            PointCloud.load(path, **kw)
    np.save(tmp_path / "w.npy", np.zeros((3, 4)))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        PointCloud.load(tmp_path / "w.npy")


def test_units_warning() -> None:
    with pytest.warns(UnitsWarning, match="millimetres"):
        PointCloud(np.array([[0, 0, 0], [100.0, 0, 0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PointCloud(np.array([[0, 0, 0], [10.0, 0, 0]]))


def test_box_and_cylinder_primitives() -> None:
    b = PointCloud.box([0.3, 0.2, 0.5], 0.04)
    np.testing.assert_allclose(b.bounds, [[-0.15, -0.1, -0.25], [0.15, 0.1, 0.25]], atol=1e-15)
    # every surface point within spacing of a sample: check a dense sample of the mesh
    mesh = trimesh.creation.box([0.3, 0.2, 0.5])
    surf, _ = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    d, _ = cKDTree(b.points).query(surf)
    assert d.max() <= 0.04
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(
        PointCloud.box([0.3, 0.2, 0.5], 0.04, T).bounds, b.bounds + [1, 2, 3]
    )
    c = PointCloud.cylinder(0.1, 0.4, 0.03, axis="x")
    np.testing.assert_allclose(c.bounds[:, 0], [-0.2, 0.2])
    cm = trimesh.creation.cylinder(radius=0.1, height=0.4, sections=256)
    surf, _ = trimesh.sample.sample_surface(cm, 20000, seed=2)
    d, _ = cKDTree(c.points[:, [1, 2, 0]]).query(surf)
    assert d.max() <= 0.03
    s = PointCloud.sphere(0.2, 0.03)
    np.testing.assert_allclose(np.linalg.norm(s.points, axis=1), 0.2)
    np.testing.assert_array_equal(
        PointCloud.box([1, 1, 1], 0.1).points, PointCloud.box([1, 1, 1], 0.1).points
    )


@pytest.mark.parametrize("kind", ["box", "sphere", "sliver"])
def test_mesh_sampling_covers_surface(tmp_path: Path, kind: str) -> None:
    if kind == "box":
        mesh = trimesh.creation.box([1.0, 0.4, 0.3])
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(2, 0.3)
    else:
        mesh = trimesh.Trimesh(
            vertices=[[0, 0, 0], [1.0, 0, 0], [0.5, 0.01, 0], [0.5, -0.01, 0.0]],
            faces=[[0, 1, 2], [0, 3, 1]],
        )
    spacing = 0.03
    path = tmp_path / "m.stl"
    mesh.export(path)
    s = PointCloud.load(path, spacing=spacing)
    again = PointCloud.from_mesh(mesh, spacing)
    np.testing.assert_array_equal(again.points, PointCloud.from_mesh(mesh, spacing).points)
    assert cKDTree(s.points).query(mesh.vertices)[0].max() <= spacing + 1e-6  # STL is float32
    tree = cKDTree(again.points)
    assert tree.query(mesh.vertices)[0].max() <= spacing
    assert tree.query(mesh.triangles_center)[0].max() <= spacing
    surf, _ = trimesh.sample.sample_surface(mesh, 20000, seed=3)
    assert tree.query(surf)[0].max() <= spacing
    # not wastefully dense: kept points are >= 0.65 * spacing apart
    assert tree.query(again.points, k=2)[0][:, 1].min() >= 0.65 * spacing - 1e-12
    with pytest.raises(InputError, match="spacing"):
        PointCloud.load(path)


def test_ply_mesh_needs_spacing(tmp_path: Path) -> None:
    path = tmp_path / "m.ply"
    trimesh.creation.box([0.2, 0.2, 0.2]).export(path)
    with pytest.raises(InputError, match="spacing"):
        PointCloud.load(path)
    assert len(PointCloud.load(path, spacing=0.05)) > 8


def test_voxel_downsample(cloud: PointCloud) -> None:
    h = 0.25
    ds = cloud.voxel_downsample(h)
    keys = np.floor((ds.points - cloud.points.min(axis=0)) / h).astype(int)
    assert len(np.unique(keys, axis=0)) == len(ds)
    d, _ = cKDTree(ds.points).query(cloud.points)
    assert d.max() <= np.sqrt(3) * h
    assert len(ds) < len(cloud)
    np.testing.assert_array_equal(ds.points, cloud.voxel_downsample(h).points)
    with pytest.raises(InputError, match="spacing"):
        cloud.voxel_downsample(0.0)


def test_transform_concatenate_hull(cloud: PointCloud) -> None:
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [1, 0, 0]
    moved = cloud.transform(T)
    np.testing.assert_allclose(moved.points, cloud.points @ T[:3, :3].T + T[:3, 3])
    both = PointCloud.concatenate([cloud, moved])
    assert len(both) == 2 * len(cloud)
    with pytest.raises(InputError):
        PointCloud.concatenate([])
    h = cloud.convex_hull_vertices()
    assert len(h) < len(cloud)
    # planar, collinear and single-point clouds
    rng = np.random.default_rng(4)
    plane = PointCloud(np.column_stack([rng.random((50, 2)), np.zeros(50)]))
    line = PointCloud(np.outer(rng.random(20), [1.0, 2.0, 3.0]))
    point = PointCloud(np.ones((5, 3)))
    for c in (cloud, plane, line, point):
        hv = c.convex_hull_vertices()
        for R in (np.eye(3), T[:3, :3], np.linalg.qr(rng.normal(size=(3, 3)))[0]):
            np.testing.assert_allclose((hv @ R.T).min(0), (c.points @ R.T).min(0), atol=1e-12)
            np.testing.assert_allclose((hv @ R.T).max(0), (c.points @ R.T).max(0), atol=1e-12)


# ------------------------------------------------------------- bounded work, honest files


@pytest.mark.parametrize("seed", range(6))
def test_the_point_cap_bounds_every_accepted_primitive(monkeypatch, seed: int) -> None:
    """The count computed before sampling is an upper bound: with the cap one below a
    shape's true count the shape is refused, with three times its count it is sampled."""
    from cloudtraj.geometry.pointcloud import sampling as pc  # where the samplers read the cap

    rng = np.random.default_rng(seed)
    h = float(rng.uniform(0.02, 0.08))
    shapes = [
        ("box", lambda: PointCloud.box(rng_size, h)),
        ("cylinder", lambda: PointCloud.cylinder(rng_size[0], rng_size[1], h)),
        ("sphere", lambda: PointCloud.sphere(rng_size[2], h)),
    ]
    rng_size = rng.uniform(0.01, 1.5, 3)
    for _name, make in shapes:
        n = len(make())
        monkeypatch.setattr(pc, "MAX_CLOUD_POINTS", n - 1)
        with pytest.raises(InputError, match="cap"):
            make()
        monkeypatch.setattr(pc, "MAX_CLOUD_POINTS", 3 * n + 40)
        assert len(make()) == n
        monkeypatch.setattr(pc, "MAX_CLOUD_POINTS", 5_000_000)


@pytest.mark.parametrize(
    "make",
    [
        lambda: PointCloud.box([1e6, 1.0, 1.0], 0.03),
        lambda: PointCloud.box([1e308, 1e308, 1e308], 0.03),
        lambda: PointCloud.box([1.0, 1.0, 1.0], 1e-4),
        lambda: PointCloud.cylinder(1e308, 1.0, 0.03),
        lambda: PointCloud.cylinder(0.1, 1e9, 0.03),
        lambda: PointCloud.sphere(1e5, 0.03),
        lambda: PointCloud.from_mesh(trimesh.creation.box(extents=[1e3, 1e3, 1e3]), 0.03),
    ],
)
def test_huge_primitives_are_refused_before_allocating(make) -> None:
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(InputError, match=r"5,000,000|cap"):
            make()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 5e6  # bytes: nothing close to the cloud was allocated


def _pcd_text(pts: np.ndarray, points: int, data: str = "ascii") -> bytes:
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n"
    ).encode()
    if data == "ascii":
        return head + "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in pts).encode()
    return head + np.ascontiguousarray(pts, dtype="<f8").tobytes()


def test_pcd_header_must_match_the_data(tmp_path: Path, cloud: PointCloud) -> None:
    pts = cloud.points[:50]
    cases = {
        "says_more.pcd": _pcd_text(pts, 500),  # the audit's case: 500 declared, 50 rows
        "says_less.pcd": _pcd_text(pts, 40),
        "bin_says_more.pcd": _pcd_text(pts, 51, "binary"),
        "bin_truncated.pcd": _pcd_text(pts, 50, "binary")[:-8],  # one coordinate short
        "bin_cut_at_a_row.pcd": _pcd_text(pts, 50, "binary")[:-24],  # a whole point short
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(InputError, match=re.escape(name) + ".*POINTS"):
            PointCloud.load(tmp_path / name)
    (tmp_path / "ok.pcd").write_bytes(_pcd_text(pts, 50, "binary"))
    np.testing.assert_array_equal(PointCloud.load(tmp_path / "ok.pcd").points, pts)
    # a compressed file cut short
    import pypcd4

    c = pypcd4.PointCloud.from_points(cloud.points, ("x", "y", "z"), (np.float64,) * 3)
    c.save(tmp_path / "c.pcd", encoding=pypcd4.Encoding.BINARY_COMPRESSED)
    raw = (tmp_path / "c.pcd").read_bytes()
    (tmp_path / "c_cut.pcd").write_bytes(raw[:-50])
    with pytest.raises(InputError, match="c_cut.pcd.*truncated"):
        PointCloud.load(tmp_path / "c_cut.pcd")


def test_ply_header_must_match_the_data(tmp_path: Path, cloud: PointCloud) -> None:
    for binary in (False, True):
        cloud.save(tmp_path / "a.ply", binary=binary)
        raw = (tmp_path / "a.ply").read_bytes()
        n = len(cloud)
        variants = {
            "more": raw.replace(f"element vertex {n}".encode(), f"element vertex {n + 5}".encode()),
            "less": raw.replace(f"element vertex {n}".encode(), f"element vertex {n - 5}".encode()),
            "cut": raw[: len(raw) - (24 if binary else 60)],
        }
        for tag, data in variants.items():
            p = tmp_path / f"{tag}_{int(binary)}.ply"
            p.write_bytes(data)
            with pytest.raises(InputError, match=re.escape(p.name) + ".*PLY header declares"):
                PointCloud.load(p)


def test_mesh_subdivision_is_bounded_by_its_work_not_its_estimate(monkeypatch, tmp_path):
    """Regression: a vertex thrown far off (a corrupt coordinate in a 684-byte STL put one
    at 6.5 km) makes long triangles whose longest-edge bisection takes many times the leaves
    the up-front estimate counts (almost 10x at 40 m), and the sampling asked for more than 1 GB.
    The subdivision counts its work and refuses past the budget (4x the cap in vertices)."""
    from cloudtraj.geometry.pointcloud import sampling

    box = trimesh.creation.box([0.2, 0.2, 0.2])
    v = box.vertices.copy()
    v[0, 0] = -40.0
    mesh = trimesh.Trimesh(v, box.faces, process=False)
    path = tmp_path / "corrupt.stl"
    mesh.export(path)
    assert len(PointCloud.from_mesh(mesh, 0.05)) > 0  # within the default budget
    monkeypatch.setattr(sampling, "MAX_CLOUD_POINTS", 200_000)  # 800,000 vertices of work
    with pytest.raises(InputError, match=r"corrupt\.stl.*subdivide it into more than [\d,]+ "):
        PointCloud.load(path, spacing=0.05)
