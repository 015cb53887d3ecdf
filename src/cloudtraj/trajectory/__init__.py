"""trajectory layer: pure mathematics of joint trajectories (no robot, no geometry).

* :mod:`~cloudtraj.trajectory.piecewise` — :class:`PiecewisePolynomial`, the batched
  common representation (sampling, exact jerk integral, exact peaks).
* :mod:`~cloudtraj.trajectory.profiles` — :class:`Quintic`, :class:`TwoQuintics`,
  :class:`SexticVia` (thesis eq. 6.7-6.10).
* :mod:`~cloudtraj.trajectory.bspline` — :class:`QuinticBSpline` (eq. 6.11-6.12).
* :mod:`~cloudtraj.trajectory.retime` — :func:`retime`, time-jerk optimal (eq. 6.2)
  jerk-limited trajectories through waypoints under exact velocity, acceleration and jerk
  limits; :mod:`~cloudtraj.trajectory.double_s` — exact time-optimal rest to rest.

Nothing is imported here so that ``import cloudtraj`` stays fast; import the modules.
"""
