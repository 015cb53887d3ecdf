"""Plain CSV of time and joint values (and their derivatives): write and read.

The format lives in :mod:`cloudtraj._joint_csv`, below the planning layer, so that a
plan's :meth:`~cloudtraj.planning.result.PlanResult.save` writes it without importing
the report layer; this module is its place among the exporters.
"""

from __future__ import annotations

from cloudtraj._joint_csv import read_joint_csv, read_trajectory_csv, to_csv

__all__ = ["to_csv", "read_joint_csv", "read_trajectory_csv"]
