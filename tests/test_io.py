"""Written files get the user's umask, like open(..., "w"), and the library never touches it."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from cloudtraj._io import atomic_open, atomic_write_bytes, atomic_write_text
from cloudtraj.geometry.pointcloud import PointCloud


@pytest.fixture
def umask_022_untouchable(monkeypatch):
    """Run with umask 022; any os.umask call by the code under test fails the test."""
    old = os.umask(0o022)
    calls = []

    def forbidden(mask):
        calls.append(mask)
        raise AssertionError("the library called os.umask")

    monkeypatch.setattr(os, "umask", forbidden)
    yield calls
    monkeypatch.undo()
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_atomic_writes_get_the_umask(tmp_path, umask_022_untouchable):
    atomic_write_text(tmp_path / "a.txt", "hello\n")
    atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
    with atomic_open(tmp_path / "sub" / "c.json", "w", encoding="utf-8") as fh:
        fh.write("{}")
    # the reference: what a plain open() gives under the same umask
    with open(tmp_path / "plain.txt", "w") as fh:
        fh.write("x")
    assert _mode(tmp_path / "plain.txt") == 0o644
    for name in ("a.txt", "b.bin", "sub/c.json"):
        assert _mode(tmp_path / name) == 0o644, name
    assert (tmp_path / "a.txt").read_text() == "hello\n"
    # nothing left behind but the files themselves
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin", "plain.txt", "sub"]
    assert umask_022_untouchable == []


@pytest.mark.parametrize("suffix", [".npy", ".ply", ".pcd", ".xyz", ".csv"])
def test_point_cloud_save_gets_the_umask(tmp_path, umask_022_untouchable, suffix):
    cloud = PointCloud.box([0.2, 0.2, 0.2], 0.05)
    path = tmp_path / f"c{suffix}"
    cloud.save(path)
    assert _mode(path) == 0o644
    np.testing.assert_allclose(PointCloud.load(path).points, cloud.points, atol=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_a_stricter_umask_is_respected(tmp_path, monkeypatch):
    old = os.umask(0o077)
    try:
        monkeypatch.setattr(os, "umask", lambda m: pytest.fail("os.umask called"))
        atomic_write_text(tmp_path / "private.txt", "x")
        PointCloud.box([0.2, 0.2, 0.2], 0.05).save(tmp_path / "private.npy")
    finally:
        monkeypatch.undo()
        os.umask(old)
    assert _mode(tmp_path / "private.txt") == 0o600
    assert _mode(tmp_path / "private.npy") == 0o600


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "keep.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]
