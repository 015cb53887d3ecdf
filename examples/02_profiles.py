"""The chapter's joint-space profiles, their exact jerk integrals and peaks, and retiming.

Run: python examples/02_profiles.py
"""

import numpy as np

from cloudtraj import Quintic, QuinticBSpline, SexticVia, TwoQuintics, retime

q0 = np.zeros(6)
qv = np.array([0.4, 0.2, -0.1, 0.0, 0.3, 0.0])
q1 = np.array([0.9, 0.1, 0.2, 0.0, 0.1, 0.5])
T = 3.0

profiles = {
    "quintic (eq. 6.7)": Quintic(q0, q1, T),
    "two quintics": TwoQuintics(q0, qv, q1, T / 2, T),
    "sextic (eq. 6.8-6.10)": SexticVia(q0, qv, q1, T),
    "quintic B-spline (eq. 6.11)": QuinticBSpline([0.0, 1.5, 3.0], np.stack([q0, qv, q1])),
}
for name, p in profiles.items():
    jerk = p.jerk_integral().sum()  # sum over joints of the integral of jerk^2, rad^2/s^5
    pk = p.peaks()  # exact max |q'|, |q''|, |q'''| per joint
    print(f"{name:<28} jerk {jerk:9.4f}  peak |q'| {pk.qd.max():.3f} rad/s")

# A whole batch of candidates is one object: 1000 B-splines through 4 via-points.
rng = np.random.default_rng(0)
waypoints = rng.uniform(-1, 1, (1000, 6, 6))
batch = QuinticBSpline.from_intervals(waypoints, np.full((1000, 5), 0.6))
print("batched jerk integrals:", batch.jerk_integral().shape)

# Time-jerk retiming through given waypoints (eq. 6.2 with velocity, acceleration, jerk limits)
vmax = np.array([1.91, 1.57, 1.57, 3.31, 2.44, 4.09])
amax = np.array([5.44, 5.09, 7.29, 42.01, 27.0, 59.34])
traj = retime(np.stack([q0, qv, q1]), vmax, amax, 10 * amax, alpha=0.5)
print("retimed duration, s:", round(float(traj.duration), 4), "intervals:", traj.segment_times)
