"""Tests of cloudtraj.report.export: ROS JointTrajectory YAML, CSV round trip (RAPID: see
test_export_rapid.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cloudtraj.errors import InputError
from cloudtraj.report.export import (
    read_joint_csv,
    read_trajectory_csv,
    to_csv,
    to_ros_yaml,
)

JOINTS = [f"joint_{i}" for i in range(1, 7)]


def _traj(k: int = 101, duration: float = 2.0) -> tuple[np.ndarray, ...]:
    t = np.linspace(0.0, duration, k)
    w = np.arange(1, 7) * 0.7
    q = 1.3 * np.sin(np.outer(t, w) + 0.2)
    q[:, 5] *= 2.5  # axis 6 beyond ±180°
    qd = 1.3 * w * np.cos(np.outer(t, w) + 0.2)
    qdd = -1.3 * w**2 * np.sin(np.outer(t, w) + 0.2)
    qddd = -1.3 * w**3 * np.cos(np.outer(t, w) + 0.2)
    return t, q, qd, qdd, qddd


# --------------------------------------------------------------------------- ROS YAML


def test_ros_yaml(tmp_path: Path) -> None:
    t, q, qd, qdd, _ = _traj(k=31, duration=1.5)
    t = t + 0.123456789  # non-zero start, nanosecond part
    out = tmp_path / "traj.yaml"
    to_ros_yaml(out, t, q, qd, qdd, joint_names=JOINTS, frame_id="world")
    doc = yaml.safe_load(out.read_text(encoding="utf-8"))
    assert set(doc) == {"header", "joint_names", "points"}
    assert doc["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "world"}
    assert doc["joint_names"] == JOINTS
    assert len(doc["points"]) == 31
    for k, pt in enumerate(doc["points"]):
        assert set(pt) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
        np.testing.assert_array_equal(pt["positions"], q[k])  # exact float repr
        np.testing.assert_array_equal(pt["velocities"], qd[k])
        np.testing.assert_array_equal(pt["accelerations"], qdd[k])
        assert pt["effort"] == []
        tfs = pt["time_from_start"]
        assert isinstance(tfs["sec"], int) and isinstance(tfs["nanosec"], int)
        assert 0 <= tfs["nanosec"] < 1_000_000_000
        assert tfs["sec"] + tfs["nanosec"] * 1e-9 == pytest.approx(t[k], abs=1e-9)


def test_ros_yaml_positions_only_and_rounding(tmp_path: Path) -> None:
    t = np.array([0.0, 0.9999999999, 2.0])
    q = np.zeros((3, 2))
    out = tmp_path / "p.yaml"
    to_ros_yaml(out, t, q, joint_names=["a", "b"])
    doc = yaml.safe_load(out.read_text(encoding="utf-8"))
    assert doc["header"]["frame_id"] == "base_link"
    assert doc["points"][1]["time_from_start"] == {"sec": 1, "nanosec": 0}
    assert doc["points"][0]["velocities"] == [] and doc["points"][0]["accelerations"] == []


def test_ros_yaml_bad_input(tmp_path: Path) -> None:
    t, q, qd, *_ = _traj(k=4)
    out = tmp_path / "bad.yaml"
    with pytest.raises(InputError, match=r"joint_names must hold 6 non-empty str"):
        to_ros_yaml(out, t, q, joint_names=JOINTS[:5])
    with pytest.raises(InputError, match=r"joint_names must be unique"):
        to_ros_yaml(out, t, q, joint_names=["a"] * 6)
    with pytest.raises(InputError, match=r"qd must have shape \(4, 6\) \(K from t\), got \(3, 6\)"):
        to_ros_yaml(out, t, q, qd[:3], joint_names=JOINTS)
    with pytest.raises(InputError, match=r"t must be >= 0"):
        to_ros_yaml(out, t - 1.0, q, joint_names=JOINTS)
    assert not out.exists()


# --------------------------------------------------------------------------- CSV


def test_csv_round_trip(tmp_path: Path) -> None:
    t, q, qd, qdd, qddd = _traj(k=57)
    out = tmp_path / "traj.csv"
    to_csv(out, t, q, qd, qdd, qddd, joint_names=JOINTS)
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines[0] == "# joint_names: " + ",".join(JOINTS)
    header = lines[1].split(",")
    assert header[:7] == ["t", "q1", "q2", "q3", "q4", "q5", "q6"]
    assert header[7] == "qd1" and header[13] == "qdd1" and header[19] == "qddd1"
    assert len(header) == 25 and len(lines) == 2 + 57
    t2, q2 = read_joint_csv(out)
    np.testing.assert_allclose(t2, t, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(q2, q, rtol=1e-8, atol=1e-9)
    data = np.loadtxt(out, delimiter=",", comments="#", skiprows=2)
    np.testing.assert_allclose(data[:, 13:19], qdd, rtol=1e-8, atol=1e-9)


def test_read_trajectory_csv_blocks(tmp_path: Path) -> None:
    t, q, qd, qdd, qddd = _traj(k=9)
    out = tmp_path / "all.csv"
    to_csv(out, t, q, qd, qdd, qddd)
    got = read_trajectory_csv(out)
    assert list(got) == ["t", "q", "qd", "qdd", "qddd"]
    for name, ref in zip(got, (t, q, qd, qdd, qddd), strict=True):
        np.testing.assert_allclose(got[name], ref, rtol=1e-8, atol=1e-9, err_msg=name)
    to_csv(out, t, q, qdd=qdd)
    assert list(read_trajectory_csv(out)) == ["t", "q", "qdd"]
    out.write_text("t,q1,q2,qd1\n0,1,2,3\n")
    with pytest.raises(InputError, match=r"field 'line 1': header has 1 'qd' columns but 2 'q'"):
        read_trajectory_csv(out)


def test_csv_only_given_blocks(tmp_path: Path) -> None:
    t, q, _, qdd, _ = _traj(k=5)
    out = tmp_path / "a.csv"
    to_csv(out, t, q[:, :3], qdd=qdd[:, :3])
    assert out.read_text().splitlines()[0] == "t,q1,q2,q3,qdd1,qdd2,qdd3"
    t2, q2 = read_joint_csv(out)
    assert q2.shape == (5, 3)


def test_read_csv_other_layouts(tmp_path: Path) -> None:
    f = tmp_path / "x.csv"
    f.write_text("\ufeffq2, time ,extra,q1\n\n1.0,0.0,x,2.0\n# comment\n3.0,0.5,y,4.0\n")
    t, q = read_joint_csv(f)
    np.testing.assert_array_equal(t, [0.0, 0.5])
    np.testing.assert_array_equal(q, [[2.0, 1.0], [4.0, 3.0]])
    f.write_text("0,1,2\n0.1,1.5,2.5\n")  # headerless: t, q1, q2
    t, q = read_joint_csv(f)
    np.testing.assert_array_equal(q, [[1.0, 2.0], [1.5, 2.5]])
    f.write_text("t;q1\n0;1\n1;2\n")
    t, q = read_joint_csv(f)
    np.testing.assert_array_equal(t, [0.0, 1.0])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "t,q1,q2\n0,1,2\n0.1,abc,2\n",
            r"field 'line 3, column q1': expected a number \(got 'abc'\)",
        ),
        ("t,q1,q2\n0,1,2\n0.1,1\n", r"field 'line 3': has 2 columns, expected 3"),
        ("t,q1\n0,1\n0.2,1\n0.2,3\n", r"line 4, column t': t must be strictly increasing: 0\.2"),
        ("t,q1\n0,1\n0.1,nan\n", r"field 'line 3, column q1': expected a finite number"),
        ("time,a,b\n0,1,2\n", r"field 'line 1': header has no 'q1' column"),
        ("x,q1\n0,1\n", r"field 'line 1': header has no 't' column"),
        ("# only a comment\n\n", r"no data rows"),
        ("t,q1\n", r"no data rows after the header"),
        ("0.5\n1.0\n", r"field 'line 1': expected at least 2 columns"),
        ("t,q1,Q1\n0,1,1\n", r"duplicate column 'q1'"),
    ],
)
def test_read_csv_bad_input(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        read_joint_csv(f)
    assert info.value.file == str(f)
    assert str(info.value).startswith(str(f))


def test_read_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        read_joint_csv(tmp_path / "nope.csv")


def test_csv_bad_input(tmp_path: Path) -> None:
    t, q, *_ = _traj(k=4)
    out = tmp_path / "bad.csv"
    with pytest.raises(InputError, match=r"qddd must have shape \(4, 6\)"):
        to_csv(out, t, q, qddd=q[:, :2])
    with pytest.raises(InputError, match=r"joint names must not contain ','"):
        to_csv(out, t, q, joint_names=["a,b", "c", "d", "e", "f", "g"])
    with pytest.raises(InputError, match=r"t must have shape \(K,\), got \(4, 1\)"):
        to_csv(out, t[:, None], q)
    assert not out.exists()


def test_atomic_outputs_get_ordinary_permissions(tmp_path):
    """Regression: files written through a temporary file were private (0600)."""
    import os
    import stat

    from cloudtraj._io import atomic_write_text

    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE((tmp_path / "a.txt").stat().st_mode)
    assert mode == 0o644
    assert not list(tmp_path.glob(".*.tmp"))
