"""trajectory layer: pure mathematics of joint trajectories (no robot, no geometry).

* :mod:`~cloudtraj.trajectory.piecewise` — :class:`PiecewisePolynomial`, the batched
  common representation (sampling, exact jerk integral, exact peaks).
* :mod:`~cloudtraj.trajectory.profiles` — :class:`Quintic`, :class:`TwoQuintics`,
  :class:`SexticVia` (thesis eq. 6.7-6.10).
* :mod:`~cloudtraj.trajectory.bspline` — :class:`QuinticBSpline` (eq. 6.11-6.12).
* :mod:`~cloudtraj.trajectory.retime` — :func:`retime`, time-jerk optimal interval times
  (eq. 6.2) under exact velocity, acceleration and jerk limits.

Nothing is imported here so that ``import cloudtraj`` stays fast; import the modules.
"""
