"""Batched inverse dynamics against pinocchio's RNEA; the model file's validation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cloudtraj import InputError, Robot


def test_rnea_matches_pinocchio(robot, rng):
    r = robot.with_payload(180.0, [0.02, -0.01, 0.35], np.diag([9.0, 8.0, 5.0]))
    model = r.pinocchio_model()
    data = model.createData()
    q = rng.uniform(r.limits.lower, r.limits.upper, (300, 6))
    qd = rng.uniform(-2, 2, (300, 6))
    qdd = rng.uniform(-10, 10, (300, 6))
    ours = r.inverse_dynamics(q, qd, qdd) + r.balancer_torque(q)
    ref = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(300)])
    np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-8)
    # the shapes broadcast and a single state gives the same row
    np.testing.assert_allclose(
        r.inverse_dynamics(q[3], qd[3], qdd[3]), ours[3] - r.balancer_torque(q[3])
    )


def test_mass_matrix_consistency(robot, rng):
    """tau(q, 0, e_i) - tau(q, 0, 0) is column i of pinocchio's CRBA mass matrix."""
    model = robot.pinocchio_model()
    data = model.createData()
    q = rng.uniform(-1, 1, 6)
    z = np.zeros(6)
    g = robot.inverse_dynamics(q, z, z)
    cols = np.stack([robot.inverse_dynamics(q, z, e) - g for e in np.eye(6)], axis=1)
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(cols, M, rtol=1e-10, atol=1e-9)


def test_total_mass_and_balancer(robot):
    assert 1310 <= robot.mass.sum() + 250 <= 1405
    # the balancer relieves axis 2 when the lower arm tilts
    q = np.array([0.0, 0.6, -0.6, 0.0, 0.0, 0.0])
    z = np.zeros(6)
    with_bal = robot.inverse_dynamics(q, z, z)[1]
    without = with_bal + robot.balancer_torque(q)[1]
    assert abs(with_bal) < abs(without)


def test_gravity_within_limits_in_ordinary_poses(robot, rng):
    r = robot.with_payload(150.0, [0, 0, 0.4])
    q = rng.uniform(-0.6, 0.6, (500, 6))
    tau = r.gravity_torque(q)
    assert np.all(np.abs(tau) < r.limits.torque)


def _write(tmp_path, text):
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return p


BASE = """
name: test
kinematics:
  dh: {d: [0.78, 0, 0, 1.142, 0, 0.2], a: [0.32, 1.075, 0.2, 0, 0, 0], alpha: [-1.5708, 0, -1.5708, -1.5708, 1.5708, 0]}
limits:
  position: [[-2, 2], [-2, 2], [-2, 2], [-2, 2], [-2, 2], [-2, 2]]
  velocity: [1, 1, 1, 1, 1, 1]
  acceleration: [1, 1, 1, 1, 1, 1]
  torque: [1, 1, 1, 1, 1, 1]
"""


def test_yaml_robot_loads(tmp_path):
    r = Robot.from_yaml(_write(tmp_path, BASE))
    assert r.n_joints == 6 and r.opw is None
    with pytest.raises(InputError, match="no OPW parameters"):
        r.ik(np.eye(4))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            ("velocity: [1, 1, 1, 1, 1, 1]", ""),
            r"field 'limits.velocity': required field is missing",
        ),
        (("velocity: [1, 1, 1, 1, 1, 1]", "velocity: [1, 1, x, 1, 1, 1]"), r"limits.velocity.2"),
        (
            ("d: [0.78, 0, 0, 1.142, 0, 0.2]", "d: [0.78, 0, 0, 1.142, 0]"),
            r"DH table 'a' has 6 entries, 'd' has 5",
        ),
        (
            (
                "a: [0.32, 1.075, 0.2, 0, 0, 0], alpha: [-1.5708, 0, -1.5708, -1.5708, 1.5708, 0]",
                "a: [0.32], alpha: [0], theta_offset: [0]",
            ),
            r"DH table 'a' has 1 entries",
        ),
        (
            ("torque: [1, 1, 1, 1, 1, 1]", "torque: [1, 1, -5, 1, 1, 1]"),
            r"limits.torque\[2\]': joint 3 limit must be > 0",
        ),
        (
            ("[[-2, 2], [-2, 2]", "[[2, -2], [-2, 2]"),
            r"limits.position\[0\]': position bounds are inverted",
        ),
    ],
)
def test_bad_robot_file(tmp_path, edit, match):
    old, new = edit
    assert old in BASE
    p = _write(tmp_path, BASE.replace(old, new))
    with pytest.raises(InputError, match=match) as info:
        Robot.from_yaml(p)
    assert str(p) in str(info.value)


def test_dh_wrong_row_count(tmp_path):
    text = BASE.replace(
        "d: [0.78, 0, 0, 1.142, 0, 0.2], a: [0.32, 1.075, 0.2, 0, 0, 0], alpha: [-1.5708, 0, -1.5708, -1.5708, 1.5708, 0]",
        "d: [0.78, 0], a: [0.32, 1.0], alpha: [0, 0]",
    )
    with pytest.raises(InputError, match=r"kinematics.dh.d': the DH table must have 6 rows"):
        Robot.from_yaml(_write(tmp_path, text))


def test_missing_file():
    with pytest.raises(InputError, match="file not found"):
        Robot.from_yaml("/nonexistent/robot.yaml")
