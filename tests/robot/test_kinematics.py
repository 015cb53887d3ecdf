"""FK against pinocchio's URDF parser; IK round trips; batch/scalar agreement."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from cloudtraj import InputError, Robot, UnreachableError
from cloudtraj.robot.kinematics import wrap_pi


def _ros_chain_urdf(ros_urdf, forearm: float) -> str:
    """The ROS-Industrial URDF with its forearm set to ``forearm`` metres."""
    text = ros_urdf.read_text()
    assert 'xyz="1.392 0 0 "' in text
    return text.replace('xyz="1.392 0 0 "', f'xyz="{forearm} 0 0 "')


def _pin_flange(model, data, q, frame="tool0"):
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(frame)].homogeneous


def test_dh_fk_matches_ros_chain_through_pinocchio(robot, ros_urdf, rng, tmp_path):
    """Table 6.1 DH with the documented offsets equals the ROS-Industrial chain, 1.142 m forearm."""
    path = tmp_path / "irb6640_235.urdf"
    path.write_text(_ros_chain_urdf(ros_urdf, 1.142))
    model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    idx = [model.joints[model.getJointId(f"joint_{i}")].idx_q for i in range(1, 7)]
    q = rng.uniform(robot.limits.lower, robot.limits.upper, (200, 6))
    ours = robot.fk(q)
    for k in range(len(q)):
        qp = pin.neutral(model)
        qp[idx] = q[k]
        np.testing.assert_allclose(ours[k], _pin_flange(model, data, qp), atol=1e-12)


def test_abb_zero_pose(robot):
    """At q = 0 the lower arm is vertical and the upper arm horizontal along +x."""
    F = robot.link_frames(np.zeros(6))
    np.testing.assert_allclose(F[2, :3, 3], [0.32, 0, 0.78], atol=1e-12)  # joint 2
    np.testing.assert_allclose(F[3, :3, 3], [0.32, 0, 0.78 + 1.075], atol=1e-12)  # joint 3
    np.testing.assert_allclose(
        F[-1, :3, 3], [0.32 + 1.142 + 0.2, 0, 0.78 + 1.075 + 0.2], atol=1e-12
    )
    # positive q2 tips the lower arm forward (+x)
    F2 = robot.link_frames(np.array([0, 0.3, 0, 0, 0, 0.0]))
    assert F2[3, 0, 3] > 0.32 + 0.3


def test_urdf_loader_matches_pinocchio(ros_urdf, rng):
    r = Robot.from_urdf(ros_urdf)
    assert r.n_joints == 6 and len(r.shapes[3]) == 1 and r.shapes[3][0].kind == "mesh"
    model = pin.buildModelFromUrdf(str(ros_urdf))
    data = model.createData()
    idx = [model.joints[model.getJointId(f"joint_{i}")].idx_q for i in range(1, 7)]
    q = rng.uniform(r.limits.lower, r.limits.upper, (50, 6))
    ours = r.fk(q)
    for k in range(len(q)):
        qp = pin.neutral(model)
        qp[idx] = q[k]
        np.testing.assert_allclose(ours[k], _pin_flange(model, data, qp), atol=1e-12)


def test_fk_batch_matches_scalar(robot, rng):
    q = rng.uniform(-2, 2, (7, 3, 6))
    batch = robot.fk(q)
    assert batch.shape == (7, 3, 4, 4)
    for idx in np.ndindex(7, 3):
        np.testing.assert_array_equal(batch[idx], robot.fk(q[idx]))
    frames = robot.link_frames(q)
    assert frames.shape == (7, 3, 8, 4, 4)
    np.testing.assert_array_equal(frames[..., -1, :, :], batch)


def _configs(robot, rng, n):
    lo, hi = robot.limits.lower, robot.limits.upper
    q = rng.uniform(lo, hi, (n, 6))
    q[: n // 10, 4] = rng.uniform(-1e-7, 1e-7, n // 10)  # wrist singularity q5 ~ 0
    q[n // 10 : n // 5, 4] = rng.choice([-1e-3, 1e-3], n // 10)
    for j in range(6):  # at the bounds
        q[n // 5 + j * 50 : n // 5 + j * 50 + 25, j] = lo[j]
        q[n // 5 + j * 50 + 25 : n // 5 + (j + 1) * 50, j] = hi[j]
    return q


def test_ik_round_trip(robot, rng):
    q = _configs(robot, rng, 4000)
    T = robot.fk(q)
    sols = robot.ik(T)
    assert sols.valid.any(-1).all()
    # every valid solution maps back to the target
    qs = np.where(sols.valid[..., None], sols.q, 0.0)
    Ts = robot.fk(qs)
    err = np.abs(Ts - T[:, None]).max(axis=(-1, -2))
    assert err[sols.valid].max() < 1e-8
    # every valid solution is within the bounds
    assert np.all(sols.q[sols.valid] >= robot.limits.lower - 1e-9)
    assert np.all(sols.q[sols.valid] <= robot.limits.upper + 1e-9)
    # the original configuration is among them (up to the wrist's q4 + q6 freedom at q5 = 0)
    d = np.abs(wrap_pi(sols.q - q[:, None]))
    reg = np.abs(q[:, 4]) > 1e-2
    found = np.where(sols.valid, np.max(d, axis=-1), np.inf).min(-1)
    assert np.all(found[reg] < 1e-6)
    # nearest solution to the original is the original itself (exact copies, not 2*pi away)
    qn, ok = robot.ik_nearest_batch(T[reg], q[reg])
    assert ok.all()
    np.testing.assert_allclose(qn, q[reg], atol=1e-6)


def test_ik_includes_two_pi_copies(robot):
    q = np.array([0.3, 0.2, -0.4, 2.0, 0.6, 0.7])
    sols = robot.ik(robot.fk(q))
    good = sols.q[sols.valid]
    # q6 = 0.7 - 2 pi is within [-6.28, 6.28] and q4 = 2.0 - 2 pi within [-5.23, 5.23]
    assert np.any(np.all(np.abs(good - (q + [0, 0, 0, 0, 0, -2 * np.pi])) < 1e-9, axis=1))
    # but q4 = 2.0 + 2 pi is outside its bounds and must not appear
    assert not np.any(np.all(np.abs(good - (q + [0, 0, 0, 2 * np.pi, 0, 0])) < 1e-9, axis=1))
    assert np.any(np.all(np.abs(good - (q + [0, 0, 0, -2 * np.pi, 0, 0])) < 1e-9, axis=1))


def test_ik_unreachable(robot):
    T = np.eye(4)
    T[:3, 3] = [5.0, 0.0, 1.0]
    sols = robot.ik(T)
    assert not sols.valid.any()
    with pytest.raises(UnreachableError, match="out of reach"):
        robot.ik_nearest(T, np.zeros(6))
    q, ok = robot.ik_nearest_batch(T[None], np.zeros((1, 6)))
    assert not ok[0] and np.isnan(q).all()


def test_ik_scalar_and_batch_agree(robot, rng):
    q = rng.uniform(robot.limits.lower, robot.limits.upper, (20, 6))
    T = robot.fk(q)
    sols = robot.ik(T)
    for k in range(20):
        one = robot.ik(T[k])
        np.testing.assert_array_equal(one.valid, sols.valid[k])
        np.testing.assert_array_equal(one.q[one.valid], sols.q[k][sols.valid[k]])


def test_ik_agrees_with_py_opw_kinematics(robot, rng):
    """An independent OPW implementation (rs-opw-kinematics) finds the same configurations."""
    opw = pytest.importorskip("py_opw_kinematics")
    km = opw.KinematicModel(
        a1=0.32,
        a2=-0.2,
        b=0.0,
        c1=0.78,
        c2=1.075,
        c3=1.142,
        c4=0.2,
        offsets=(0, 0, -np.pi / 2, 0, 0, 0),
        flip_axes=(False,) * 6,
    )
    ref = opw.Robot(km, degrees=False)
    q = rng.uniform(-1.0, 1.0, (30, 6))
    q[:, 4] = np.where(np.abs(q[:, 4]) < 0.1, 0.5, q[:, 4])
    ours = robot.ik(robot.fk(q))
    for k in range(30):
        theirs = np.array(ref.inverse(ref.forward(q[k])))
        mine = wrap_pi(ours.q[k][ours.valid[k]])
        for s in theirs:
            if np.all(s >= robot.limits.lower) and np.all(s <= robot.limits.upper):
                d = np.abs(wrap_pi(mine - s)).max(axis=1)
                assert d.min() < 1e-6


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros((3, 7)), [np.nan] * 6, "abc"])
def test_bad_q(robot, bad):
    with pytest.raises(InputError, match=r"q (must|contains)"):
        robot.fk(bad)


def test_compiled_fk_sin_and_cos_are_one_ulp(robot, rng):
    """The compiled FK's own sin and cos are within one ulp: joint 1 turns about the base
    z, so with the other joints at 0 the rotation of link frame 1 is Rz(q1), whose entries
    are the kernel's cos(q1) and sin(q1) themselves (times 1 and plus 0: exact)."""
    x = np.concatenate([rng.uniform(-20, 20, 200_000), np.linspace(-7, 7, 100_001)])
    q = np.zeros((len(x), 6))
    q[:, 0] = x
    R = robot.link_frames(q, which=[1])[:, 0, :3, :3]
    s, c = R[:, 1, 0], R[:, 0, 0]
    np.testing.assert_array_equal(R[:, 0, 1], -s)
    np.testing.assert_array_equal(R[:, 1, 1], c)
    assert np.abs(s - np.sin(x)).max() <= 2.3e-16
    assert np.abs(c - np.cos(x)).max() <= 2.3e-16


def test_compiled_fk_matches_numpy_chain(robot, rng):
    from cloudtraj.robot.kinematics import forward_chain

    q = rng.uniform(-7, 7, (500, 6))
    base = robot.fk(np.array([0.3, 0.1, -0.2, 0.5, 0.4, 0.2]))  # any rigid pose
    ref = forward_chain(robot.placements, robot.axes, robot.flange, q, base)
    np.testing.assert_allclose(robot.link_frames(q, base), ref, atol=1e-13)


def test_compiled_rnea_matches_numpy_rnea(robot, rng):
    from cloudtraj.robot.dynamics import rnea

    r = robot.with_payload(100.0, [0.1, 0, 0.3], np.diag([3.0, 2.0, 1.0]))
    q, qd, qdd = (rng.uniform(-3, 3, (200, 6)) for _ in range(3))
    ref = rnea(r.placements, r.axes, r.flange, *r.inertias_with_payload, q, qd, qdd)
    np.testing.assert_allclose(
        r.inverse_dynamics(q, qd, qdd) + r.balancer_torque(q), ref, rtol=1e-11, atol=1e-8
    )


def test_compiled_lanes_do_not_mix_configurations(robot, rng):
    """FK and RNEA run 32 configurations at a time: any batch size, and any place in a
    batch, gives a configuration the same bits as alone."""
    q, qd, qdd = (rng.uniform(-3, 3, (70, 6)) for _ in range(3))
    frames = robot.link_frames(q, which=[1, 4, 7])
    tau = robot.inverse_dynamics(q, qd, qdd)
    for lo, hi in ((0, 1), (5, 36), (31, 64), (69, 70)):
        np.testing.assert_array_equal(robot.link_frames(q[lo:hi], which=[1, 4, 7]), frames[lo:hi])
        np.testing.assert_array_equal(
            robot.inverse_dynamics(q[lo:hi], qd[lo:hi], qdd[lo:hi]), tau[lo:hi]
        )


def test_urdf_chain_gets_a_verified_analytic_ik(ros_urdf, rng):
    """The ROS-Industrial URDF names no OPW parameters; they are recognised from the chain."""
    r = Robot.from_urdf(ros_urdf)
    assert r.opw is not None
    assert (r.opw.a1, r.opw.c1, r.opw.c2) == pytest.approx((0.32, 0.78, 1.075))
    assert (r.opw.a2, r.opw.c3, r.opw.c4) == pytest.approx((-0.2, 1.392, 0.2))
    q = rng.uniform(np.maximum(r.limits.lower, -2.5), np.minimum(r.limits.upper, 2.5), (500, 6))
    q[:, 4] = np.where(np.abs(q[:, 4]) < 0.05, 0.3, q[:, 4])
    qn, ok = r.ik_nearest_batch(r.fk(q), q)
    assert ok.all()
    np.testing.assert_allclose(qn, q, atol=1e-7)


def test_non_opw_chain_gets_no_ik(tmp_path):
    """A chain whose wrist is not spherical is not mistaken for an OPW arm."""
    from cloudtraj.robot.opw import opw_from_chain

    r = Robot.irb6640()
    P = r.placements.copy()
    P[4, 1, 3] += 0.05  # offset joint 5 sideways: axes 4-6 no longer meet
    assert opw_from_chain(P, r.axes, r.flange) is None
    assert opw_from_chain(r.placements, r.axes, r.flange) is not None


def test_compiled_nearest_ik_matches_the_numpy_path(robot, rng):
    """ik_nearest_batch (compiled) picks the same solution as ik() + argmin over candidates."""
    q = _configs(robot, rng, 3000)
    T = robot.fk(q)
    q_ref = q + rng.normal(0, 0.4, q.shape)
    got, ok = robot.ik_nearest_batch(T, q_ref)
    sols = robot.ik(T)
    d = np.where(sols.valid, np.linalg.norm(sols.q - q_ref[:, None], axis=-1), np.inf)
    ref = np.take_along_axis(sols.q, np.argmin(d, -1)[:, None, None], axis=-2)[:, 0]
    np.testing.assert_array_equal(ok, np.isfinite(d.min(-1)))
    # away from the wrist singularity the same joints; at q5 ~ 0 only q4 + q6 is defined,
    # so there the same pose
    regular = ok & (np.abs(ref[:, 4]) > 1e-3)
    np.testing.assert_allclose(got[regular], ref[regular], atol=1e-9)
    np.testing.assert_allclose(robot.fk(got[ok]), T[ok], atol=1e-9)
    # batch shapes broadcast, unreachable targets are masked
    far = np.eye(4)
    far[:3, 3] = [6.0, 0, 1]
    qb, okb = robot.ik_nearest_batch(np.stack([T[0], far]), np.zeros(6))
    assert okb.tolist() == [True, False] and np.isnan(qb[1]).all()


def _unaligned_twin(robot):
    """The same arm with each link frame turned about its own joint axis by a constant
    angle. The FK is unchanged (to rounding), but the placements now carry rotations, so
    the compiled kernels, which need an aligned chain, do not apply: FK and IK take their
    numpy paths. Only the chain is turned (not the shapes or inertias)."""
    from scipy.spatial.transform import Rotation

    n = robot.n_joints
    C = [np.eye(4)]  # the base frame stays
    for i in range(n):
        Ci = np.eye(4)
        Ci[:3, :3] = Rotation.from_rotvec(0.3 * (i + 1) * robot.axes[i]).as_matrix()
        C.append(Ci)
    P = np.stack([C[i].T @ robot.placements[i] @ C[i + 1] for i in range(n)])
    twin = replace(robot, placements=P, flange=C[n].T @ robot.flange)
    np.testing.assert_allclose(twin.fk(np.full(6, 0.4)), robot.fk(np.full(6, 0.4)), atol=1e-14)
    assert not np.allclose(P[:, :3, :3], np.eye(3))
    return twin


def _chained_nearest(robot, T, q_ref):
    """ik_nearest_path's rule written out: each target's reference is the last reachable
    solution before it."""
    ref = np.broadcast_to(q_ref, T.shape[:-3] + (6,))
    qs, oks = [], []
    for k in range(T.shape[-3]):
        q, ok = robot.ik_nearest_batch(T[..., k, :, :], ref)
        ref = np.where(ok[..., None], q, ref)
        qs.append(q)
        oks.append(ok)
    return np.stack(qs, axis=-2), np.stack(oks, axis=-1)


def test_path_ik_chains_the_nearest_solution(robot, rng):
    """ik_nearest_path (one compiled call) equals ik_nearest_batch chained target by target,
    to the bit, with unreachable targets in the path (they keep the previous reference), and
    so does the numpy fallback of a robot without the compiled path."""
    q = _configs(robot, rng, 4 * 300).reshape(300, 4, 6)
    T = robot.fk(q)
    far = np.eye(4)
    far[:3, 3] = [6.0, 0, 1]
    T[::7, 1] = far  # unreachable second target
    T[::11, 0] = far  # unreachable first target
    q0 = q[:, 0] + rng.normal(0, 0.3, (300, 6))
    got, ok = robot.ik_nearest_path(T, q0)
    want, want_ok = _chained_nearest(robot, T, q0)
    assert got.shape == (300, 4, 6) and ok.shape == (300, 4)
    assert not ok[::7, 1].any() and not ok[::11, 0].any() and ok.sum() > 900
    np.testing.assert_array_equal(ok, want_ok)
    np.testing.assert_array_equal(got, want)
    # batch shapes: no batch, and a reference broadcast over the batch
    g1, o1 = robot.ik_nearest_path(T[3], q0[3])
    np.testing.assert_array_equal(g1, got[3])
    np.testing.assert_array_equal(o1, ok[3])
    g2, _ = robot.ik_nearest_path(T.reshape(3, 100, 4, 4, 4), np.zeros(6))
    np.testing.assert_array_equal(g2.reshape(300, 4, 6), _chained_nearest(robot, T, np.zeros(6))[0])
    # the numpy path (no compiled kernel: a chain whose placements carry rotations)
    slow = _unaligned_twin(robot)
    g3, o3 = slow.ik_nearest_path(T[:40], q0[:40])
    w3, wo3 = _chained_nearest(slow, T[:40], q0[:40])
    np.testing.assert_array_equal(g3, w3)
    np.testing.assert_array_equal(o3, wo3)
    # and it agrees with the compiled path on reachability and poses (the joints may differ
    # at the wrist singularity, as in the test above)
    np.testing.assert_array_equal(o3, ok[:40])
    np.testing.assert_allclose(robot.fk(g3[o3]), T[:40][o3], atol=1e-9)
    g5, o5 = slow.ik_nearest_path(T[:40, :0], q0[:40])
    assert g5.shape == (40, 0, 6) and o5.shape == (40, 0)
    g4, o4 = robot.ik_nearest_path(T[:, :0], q0)  # no target (a profile without via-points)
    assert g4.shape == (300, 0, 6) and o4.shape == (300, 0)
    with pytest.raises(InputError, match="P, 4, 4"):
        robot.ik_nearest_path(T[0, 0], q0[0])


def test_link_frames_subset_equals_the_full_set():
    robot = Robot.irb6640()
    rng = np.random.default_rng(8)
    q = rng.uniform(robot.limits.lower, robot.limits.upper, (20, 6))
    base = np.eye(4)
    base[:3, 3] = (0.3, -0.2, 0.1)
    full = robot.link_frames(q, base)
    for which in ([7], [0, 3, 7], [6, 2, 1]):
        np.testing.assert_array_equal(robot.link_frames(q, base, which=which), full[:, which])
    with pytest.raises(InputError, match="frame indices"):
        robot.link_frames(q, which=[8])
