"""Robot layer throughput: batched FK, inverse dynamics and IK against a pinocchio loop.

Run:  python benchmarks/bench_robot.py
Both sides run on one core, in this one process. The alternative is the straightforward
per-configuration loop over pinocchio's C++ (``framesForwardKinematics``, ``rnea``) and,
for IK, over py-opw-kinematics (rs-opw-kinematics) when it is installed.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import best_of, one_core, row  # noqa: E402

one_core()

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from cloudtraj import Robot  # noqa: E402


def main() -> None:
    robot = Robot.irb6640().with_payload(150.0, [0, 0, 0.35], np.diag([8.0, 8.0, 5.0]))
    rng = np.random.default_rng(0)
    N = 100_000
    q = rng.uniform(robot.limits.lower, robot.limits.upper, (N, 6))
    qd = rng.uniform(-1, 1, (N, 6))
    qdd = rng.uniform(-5, 5, (N, 6))
    model = robot.pinocchio_model()
    data = model.createData()
    fid = model.getFrameId("flange")
    M = 5_000

    def pin_fk() -> None:
        for k in range(M):
            pin.framesForwardKinematics(model, data, q[k])
            _ = data.oMf[fid].homogeneous

    def pin_id() -> None:
        for k in range(M):
            pin.rnea(model, data, q[k], qd[k], qdd[k])

    t_fk = best_of(lambda: robot.fk(q), 5)
    t_fk_links = best_of(lambda: robot.link_frames(q), 5)
    t_pfk = best_of(pin_fk, 3)
    print(f"configurations: ours {N:,} per batched call, pinocchio loop {M:,}")
    print(row("FK (flange)", N / t_fk, M / t_pfk, "cfg/s"))
    print(row("FK (all link frames)", N / t_fk_links, M / t_pfk, "cfg/s"))
    t_id = best_of(lambda: robot.inverse_dynamics(q, qd, qdd), 3)
    t_pid = best_of(pin_id, 3)
    print(row("inverse dynamics (RNEA)", N / t_id, M / t_pid, "cfg/s"))
    T = robot.fk(q[:20_000])
    t_ik = best_of(lambda: robot.ik(T), 3)
    sols = robot.ik(T)
    n_sol = int(sols.valid.sum())
    try:
        import py_opw_kinematics as opw
        from scipy.spatial.transform import RigidTransform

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
        poses = [RigidTransform.from_matrix(T[k]) for k in range(2000)]

        def opw_loop() -> int:
            return sum(len(ref.inverse(p)) for p in poses)

        t_ref = best_of(opw_loop, 3)
        ref_sols = opw_loop()
        q_ref = q[:20_000]
        t_near = best_of(lambda: robot.ik_nearest_batch(T, q_ref), 3)

        def opw_near() -> int:
            return sum(len(ref.inverse(p, tuple(q_ref[k]))) for k, p in enumerate(poses))

        t_ref_near = best_of(opw_near, 3)
        print(row("IK nearest (compiled)", len(T) / t_near, 2000 / t_ref_near, "tgt/s"))
        print(row("IK all solutions (numpy)", len(T) / t_ik, 2000 / t_ref, "tgt/s"))
        print(row("IK solutions in bounds (numpy)", n_sol / t_ik, ref_sols / t_ref, "sol/s"))
    except ImportError:
        print(
            f"IK: ours {len(T) / t_ik:,.0f} targets/s, {n_sol / t_ik:,.0f} solutions/s "
            "(py-opw-kinematics not installed: no yardstick)"
        )


if __name__ == "__main__":
    main()
