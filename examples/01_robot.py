"""The IRB 6640 model: forward and inverse kinematics, and torques (eq. 6.1).

Run: python examples/01_robot.py
"""

import numpy as np

from cloudtraj import Robot

robot = Robot.irb6640().with_payload(125.0, com=[0.0, 0.0, 0.28])  # gripper + sand cores, kg, m
print(robot.describe())

q = np.array([0.3, 0.4, -0.2, 0.5, 0.9, -0.4])  # rad
T = robot.fk(q)  # flange pose (4, 4), m
print("flange position, m:", np.round(T[:3, 3], 4))

sols = robot.ik(T)  # every solution within the bounds, with their 2*pi copies
print("IK solutions within the bounds:", int(sols.valid.sum()))
q_back = robot.ik_nearest(T, q)  # the branch nearest a reference
print("round trip error, rad:", float(np.abs(q_back - q).max()))

tau = robot.inverse_dynamics(q, np.zeros(6), np.zeros(6))  # N m, holding the arm still
print("holding torques, N m:", np.round(tau, 1))
print("as a share of Table 6.1's limits:", np.round(np.abs(tau) / robot.limits.torque, 3))
