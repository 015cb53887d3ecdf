"""Batch planning: sweeps of jobs over one workcell, serially or on a Dask cluster.

A jobs file (YAML) names a cell and a list of jobs; a list in any job field expands into a
sweep (the cartesian product of every listed field)::

    cell: demo            # or a path to a cell file (relative to the jobs file)
    options: {pop_size: 48, generations: 40}   # optional PlanOptions fields for all jobs
    jobs:
      - {from: M1, to: M2, profile: [quintic, bspline], alpha: [0.25, 0.75], seed: [1, 2]}
      - {cycle: [M1, M2, M3, M4, M1], profile: bspline, alpha: 0.75}

:func:`plan_many` plans the jobs (one task per transfer; a ``cycle`` job is one task per leg,
assembled after) and writes ``out/<job.name>/plan.json`` (+ ``trajectory.csv``), or for a
cycle ``out/<job.name>/leg_<i>_<from>-<to>/plan.json`` and ``cycle.json``, then
``out/summary.csv`` and ``out/summary.md``. A rerun skips the jobs whose result is stored
under the same key.

Modules: :mod:`~cloudtraj.batch.spec` (the jobs file and its expansion into jobs),
:mod:`~cloudtraj.batch.jobs` (Job, Leg, their keys), :mod:`~cloudtraj.batch.result`
(JobResult, LegOutcome, statuses), :mod:`~cloudtraj.batch.store` (the stored files and the
summary), :mod:`~cloudtraj.batch.run` (planning, serially or on Dask). The command line's
``cloudtraj batch`` is :func:`cloudtraj.cli.main_batch`.
"""

from __future__ import annotations

import warnings

from cloudtraj.batch import run as _run
from cloudtraj.batch.jobs import Job, Leg
from cloudtraj.batch.result import JobResult, LegOutcome
from cloudtraj.batch.run import (
    Progress,
    cell_loads,
    last_run,
    local_client,
    plan_many,
    run_leg,
    warm,
)
from cloudtraj.batch.spec import JobEntry, JobsFile, OptionsSpec, cell_ref, expand_jobs, load_jobs
from cloudtraj.batch.store import read_stored, write_summary

__all__ = [
    "Job",
    "JobEntry",
    "JobResult",
    "JobsFile",
    "Leg",
    "LegOutcome",
    "OptionsSpec",
    "Progress",
    "cell_loads",
    "cell_ref",
    "expand_jobs",
    "last_run",
    "load_jobs",
    "local_client",
    "plan_many",
    "read_stored",
    "run_leg",
    "warm",
    "write_summary",
]


def __getattr__(name: str) -> object:
    if name == "PLANS_RUN":  # a live counter of cloudtraj.batch.run
        return _run.PLANS_RUN
    if name == "main_batch":  # moved to the command line's module
        warnings.warn(
            "cloudtraj.batch.main_batch moved to cloudtraj.cli.main_batch",
            DeprecationWarning,
            stacklevel=2,
        )
        from cloudtraj.cli import main_batch

        return main_batch
    raise AttributeError(f"module 'cloudtraj.batch' has no attribute {name!r}")
