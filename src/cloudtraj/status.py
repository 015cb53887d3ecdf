"""One status vocabulary for plans, batch jobs and the command line."""

from __future__ import annotations

import enum

__all__ = ["Status"]


class Status(enum.StrEnum):
    """How a plan, a batch job or a cycle ended.

    ``FEASIBLE``: planned and passed the dense verification. ``INFEASIBLE``: planned, but the
    verification names violations. ``INTERRUPTED``: stopped (Ctrl-C); the best candidate so
    far. ``NO_PLAN``: nothing to plan (a start or goal out of reach or in collision,
    :class:`~cloudtraj.errors.NoPlanError`). ``FAILED``: an error stopped it (the job records
    the error's type and message). ``SKIPPED``: a batch job whose stored result was reused.
    """

    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"
    INTERRUPTED = "interrupted"
    NO_PLAN = "no-plan"
    FAILED = "failed"
    SKIPPED = "skipped"

    @property
    def planned(self) -> bool:
        """True when there is a trajectory (feasible, infeasible or interrupted)."""
        return self in (Status.FEASIBLE, Status.INFEASIBLE, Status.INTERRUPTED)
