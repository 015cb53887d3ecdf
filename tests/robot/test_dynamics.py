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


# ------------------------------------------------------------ gravity in the world frame
G_WORLD = np.array([0.0, 0.0, -9.81])
MOUNTS = {
    "wall (roll 90)": (np.pi / 2, 0.0, 0.0),
    "ceiling (roll 180)": (np.pi, 0.0, 0.0),
    "tilted": (0.5, -0.9, 1.2),
}


def _static_reference(r, q, g):
    """Static torques by the principle of virtual work, written apart from any RNEA:
    tau_j = z_j . sum_{i >= j} (c_i - p_j) x (-m_i g), every vector in the base frame."""
    mass, com, _ = r.inertias_with_payload
    F = r.link_frames(q)  # (N, n + 2, 4, 4)
    n = r.n_joints
    c = np.einsum("kaij,aj->kai", F[:, 1 : n + 1, :3, :3], com) + F[:, 1 : n + 1, :3, 3]
    z = np.einsum("kaij,aj->kai", F[:, 1 : n + 1, :3, :3], r.axes)
    tau = np.zeros((len(q), n))
    for j in range(n):
        for i in range(j, n):
            arm = c[:, i] - F[:, j + 1, :3, 3]
            tau[:, j] += np.einsum("ki,ki->k", z[:, j], np.cross(arm, -mass[i] * g))
    return tau


@pytest.mark.parametrize("rpy", list(MOUNTS.values()), ids=list(MOUNTS))
def test_rnea_with_a_rotated_base_matches_pinocchio(robot, rng, rpy):
    r0 = robot.with_payload(180.0, [0.02, -0.01, 0.35], np.diag([9.0, 8.0, 5.0]))
    R = pin.rpy.rpyToMatrix(*rpy)  # base -> world, fixed-axis roll, pitch, yaw
    g = R.T @ G_WORLD
    r = r0.with_gravity(g)
    model = r0.pinocchio_model()  # built with the default gravity, turned by hand here
    model.gravity = pin.Motion(g, np.zeros(3))
    data = model.createData()
    q = rng.uniform(r.limits.lower, r.limits.upper, (200, 6))
    qd = rng.uniform(-2, 2, (200, 6))
    qdd = rng.uniform(-10, 10, (200, 6))
    ours = r.inverse_dynamics(q, qd, qdd) + r.balancer_torque(q)
    ref = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(200)])
    np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-8)
    # the robot's own pinocchio model carries the same gravity
    np.testing.assert_allclose(r.pinocchio_model().gravity.linear, g, atol=1e-15)
    # and the numpy RNEA agrees
    from cloudtraj.robot.dynamics import rnea

    ref_np = rnea(r.placements, r.axes, r.flange, *r.inertias_with_payload, q, qd, qdd, gravity=g)
    np.testing.assert_allclose(ours, ref_np, rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("rpy", list(MOUNTS.values()), ids=list(MOUNTS))
def test_static_torques_of_a_rotated_base_in_closed_form(robot, rng, rpy):
    R = pin.rpy.rpyToMatrix(*rpy)
    r = robot.with_payload(150.0, [0.0, 0.0, 0.4]).with_gravity(R.T @ G_WORLD)
    q = rng.uniform(r.limits.lower, r.limits.upper, (100, 6))
    ours = r.gravity_torque(q) + r.balancer_torque(q)
    np.testing.assert_allclose(ours, _static_reference(r, q, R.T @ G_WORLD), atol=1e-8)


def test_wall_and_ceiling_mounts_by_hand(robot, rng):
    r = robot.with_payload(150.0, [0.0, 0.0, 0.4])
    q = rng.uniform(r.limits.lower, r.limits.upper, (50, 6))
    floor = r.gravity_torque(q) + r.balancer_torque(q)
    # upside down, gravity's torques change sign (the balancer's spring does not)
    ceiling = r.with_gravity([0.0, 0.0, 9.81])
    np.testing.assert_allclose(ceiling.gravity_torque(q) + r.balancer_torque(q), -floor, atol=1e-9)
    # on a wall (gravity along -y of the base) axis 1 carries 9.81 * sum(m_i * x_i): the
    # moment of every mass about the base z axis; on the floor it carries nothing
    wall = r.with_gravity([0.0, -9.81, 0.0])
    mass, com, _ = r.inertias_with_payload
    F = r.link_frames(q)[:, 1:7]
    x = (np.einsum("kaij,aj->kai", F[..., :3, :3], com) + F[..., :3, 3])[..., 0]
    np.testing.assert_allclose(wall.gravity_torque(q)[:, 0], 9.81 * x @ mass, rtol=1e-12)
    np.testing.assert_allclose(floor[:, 0], 0.0, atol=1e-9)
    assert np.abs(wall.gravity_torque(q)[:, 0]).max() > 1000.0


def test_default_gravity_is_bit_identical(robot, rng):
    """The upright robot keeps (0, 0, -9.81) and the same torques, to the bit."""
    from cloudtraj.robot.dynamics import GRAVITY, gravity_in_base

    assert np.array_equal(robot.gravity, GRAVITY)
    g = gravity_in_base(np.eye(4))
    assert np.array_equal(g, GRAVITY) and not np.signbit(g[:2]).any()
    q = rng.uniform(robot.limits.lower, robot.limits.upper, (64, 6))
    qd, qdd = rng.uniform(-1, 1, (2, 64, 6))
    a = robot.inverse_dynamics(q, qd, qdd)
    b = robot.with_gravity(g).inverse_dynamics(q, qd, qdd)
    assert np.array_equal(a, b)


def test_gravity_in_base():
    from cloudtraj.robot.dynamics import gravity_in_base
    from cloudtraj.workcell.cell import pose_matrix

    np.testing.assert_allclose(
        gravity_in_base(pose_matrix([1, 2, 3], [90, 0, 0])), [0, -9.81, 0], atol=1e-14
    )
    np.testing.assert_allclose(
        gravity_in_base(pose_matrix([0, 0, 0], [180, 0, 0])), [0, 0, 9.81], atol=1e-14
    )
    np.testing.assert_allclose(
        gravity_in_base(pose_matrix([0, 0, 0], [0, 90, 0])), [9.81, 0, 0], atol=1e-14
    )
    # a yaw alone leaves gravity on the base z, exactly
    assert np.array_equal(gravity_in_base(pose_matrix([0, 0, 0], [0, 0, 35])), [0, 0, -9.81])


@pytest.mark.parametrize("bad", [[0, 0, np.nan], [0, np.inf, 0], [0, 0], [0, 0, -1e4]])
def test_with_gravity_refuses_bad_vectors(robot, bad):
    with pytest.raises(InputError, match="gravity"):
        robot.with_gravity(bad)


@pytest.mark.parametrize(
    ("com", "inertia", "field"),
    [([np.nan, 0, 0.28], None, "com"), ([0, 0, 0.3], np.diag([1.0, np.inf, 1.0]), "inertia")],
)
def test_with_payload_refuses_non_finite_values(robot, com, inertia, field):
    with pytest.raises(InputError, match=f"field '{field}'"):
        robot.with_payload(20.0, com, inertia)


def test_wall_mounted_cell_gets_gravity_turned(tmp_path, rng):
    """A cell file with robot.base.rpy_deg [90, 0, 0]: the cell's robot uses (0, -9.81, 0)."""
    from cloudtraj import Workcell

    cell_data = {
        "tool": {"tcp": {"xyz": [0, 0, 0.3]}, "mass": 60.0, "com": [0, 0, 0.2]},
        "stations": [{"name": "S", "tcp": {"xyz": [1.6, -0.8, 1.0], "rpy_deg": [0, 180, 0]}}],
    }
    floor = Workcell.from_yaml(_write_cell(tmp_path, cell_data, "floor.yaml"), validate=False)
    cell_data["robot"] = {"base": {"xyz": [0.0, 2.0, 1.5], "rpy_deg": [90, 0, 0]}}
    wall = Workcell.from_yaml(_write_cell(tmp_path, cell_data, "wall.yaml"), validate=False)
    np.testing.assert_allclose(wall.robot.gravity, [0.0, -9.81, 0.0], atol=1e-14)
    assert np.array_equal(floor.robot.gravity, [0.0, 0.0, -9.81])
    q = rng.uniform(wall.robot.limits.lower, wall.robot.limits.upper, (40, 6))
    z = np.zeros_like(q)
    # pinocchio, with the floor model's gravity set to the world's down in the wall base
    model = floor.robot.pinocchio_model()
    model.gravity = pin.Motion(np.array([0.0, -9.81, 0.0]), np.zeros(3))
    data = model.createData()
    ref = np.array([pin.rnea(model, data, q[k], z[k], z[k]) for k in range(len(q))])
    ours = wall.robot.gravity_torque(q) + wall.robot.balancer_torque(q)
    np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-8)
    assert not np.allclose(ours, floor.robot.gravity_torque(q) + floor.robot.balancer_torque(q))


def _write_cell(tmp_path, data, name):
    import yaml

    p = tmp_path / name
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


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
