"""The distance grid of the precise phase against a KD-tree query per node (the former
build): the values must be bit-identical, including ties, duplicates and flat clouds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cloudtraj.errors import InputError
from cloudtraj.geometry.collision import CollisionModel
from cloudtraj.geometry.collision.build import Target
from cloudtraj.geometry.pointcloud import PointCloud

LEVELS = 255


def kdtree_grid(pts: np.ndarray, h: float, pad: float) -> np.ndarray:
    """The reference: one KD-tree query per node, capped at pad (the build before #19)."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    origin = lo - pad
    dims = np.ceil((hi + pad - origin) / h).astype(np.int64) + 1
    axes = [origin[i] + h * np.arange(dims[i]) for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    d, _ = cKDTree(pts).query(nodes, distance_upper_bound=pad)
    return np.minimum(np.floor(d / (pad / LEVELS)), LEVELS).astype(np.uint8)


def clouds(rng: np.random.Generator) -> dict[str, np.ndarray]:
    box = PointCloud.box((0.4, 0.3, 0.2), 0.02).points
    return {
        "random": rng.uniform(-0.3, 0.3, (400, 3)),
        "box": box,
        "box_turned": PointCloud.box((0.4, 0.3, 0.2), 0.025)
        .transform(np.array([[0.6, -0.8, 0, 0.1], [0.8, 0.6, 0, 0], [0, 0, 1, 0.03], [0, 0, 0, 1]]))
        .points,
        "flat_z": np.c_[rng.uniform(0, 0.5, (300, 2)), np.full(300, 0.1)],
        "duplicates": np.repeat(rng.uniform(0, 0.2, (20, 3)), 5, axis=0),
        "single": np.array([[0.1, -0.2, 0.3]]),
        "on_nodes": np.round(rng.uniform(0, 0.3, (200, 3)) / 0.02) * 0.02,
        "line": np.c_[np.linspace(0, 0.5, 50), np.zeros(50), np.zeros(50)],
    }


@pytest.mark.parametrize("h, pad", [(0.02, 0.1), (0.03, 0.25), (0.011, 0.07)])
def test_grid_bit_identical_to_kdtree(rng: np.random.Generator, h: float, pad: float) -> None:
    for name, pts in clouds(rng).items():
        t = Target(np.ascontiguousarray(pts, dtype=np.float64), h, pad)
        ref = kdtree_grid(pts, h, pad)
        assert t.grid.shape == ref.shape, name
        bad = int((t.grid != ref).sum())
        assert bad == 0, f"{name}: {bad} of {ref.size} nodes differ"
        assert (ref < LEVELS).any(), name  # the band is not empty: the test has teeth


def test_grid_memory_bound_refused_before_building(monkeypatch: pytest.MonkeyPatch) -> None:
    cloud = PointCloud.box((0.5, 0.5, 0.5), 0.05)
    monkeypatch.setenv("CLOUDTRAJ_MAX_GRID_BYTES", "1000")
    with pytest.raises(
        InputError,
        match=r"nodes, .* bytes .* over the bound of 1,000 bytes.*"
        r"CLOUDTRAJ_MAX_GRID_BYTES",
    ):
        CollisionModel([("m", cloud)], [("b", cloud)], resolution=0.05)
    monkeypatch.setenv("CLOUDTRAJ_MAX_GRID_BYTES", "-3")
    with pytest.raises(InputError, match="must be > 0 bytes"):
        CollisionModel([("m", cloud)], [("b", cloud)], resolution=0.05)
    monkeypatch.setenv("CLOUDTRAJ_MAX_GRID_BYTES", "lots")
    with pytest.raises(InputError, match="must be a number of bytes"):
        CollisionModel([("m", cloud)], [("b", cloud)], resolution=0.05)
    monkeypatch.setenv("CLOUDTRAJ_MAX_GRID_BYTES", str(10**9))
    m = CollisionModel([("m", cloud)], [("b", cloud)], resolution=0.05)
    assert m.memory_bytes > 0
