"""The outcome of a leg and of a job, and how a job's result is assembled from its legs.

Statuses are :class:`cloudtraj.status.Status`:

- ``FEASIBLE``, ``INFEASIBLE``: planned; the plan passed, or did not pass, the dense
  verification (``reason`` then says what fails).
- ``INTERRUPTED``: stopped by Ctrl-C; a plan may hold the best candidate so far.
- ``NO_PLAN``: nothing to plan (a start or goal out of reach or in collision);
  ``reason`` is ``"NoPlanError: ..."``.
- ``FAILED``: an error stopped the job; ``reason`` is ``"ErrorType: message"``.
- ``SKIPPED``: a stored result was reused (:func:`cloudtraj.batch.store.read_stored`).

A cycle takes the worst status of its legs (failed, no-plan, interrupted, infeasible,
feasible, in that order) and the reason of the first leg that has it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cloudtraj.batch.jobs import Job, leg_dir
from cloudtraj.status import Status

if TYPE_CHECKING:
    from cloudtraj.planning.multi import CellPlan
    from cloudtraj.planning.multi_cycle import CellCycle
    from cloudtraj.planning.result import PlanResult

__all__ = ["JobResult", "JSONRecord", "LegOutcome", "assemble"]

#: a JSON object, as ``json.loads`` and ``PlanResult.to_dict()`` give it (values: JSON types)
JSONRecord = dict[str, Any]

#: how bad a leg's status is for its cycle (the worst leg decides)
_RANK = {
    Status.FEASIBLE: 0,
    Status.INFEASIBLE: 1,
    Status.INTERRUPTED: 2,
    Status.NO_PLAN: 3,
    Status.FAILED: 4,
}


@dataclass(frozen=True)
class LegOutcome:
    """How one leg ended.

    status : FEASIBLE | INFEASIBLE | INTERRUPTED (the plan's) | NO_PLAN | FAILED
    reason : "" when feasible; the plan's message, or ``"ErrorType: message"``
    plan : the PlanResult (a multi-robot job: its CellPlan or CellCycle), or None when no
        plan was made (NO_PLAN, FAILED, or INTERRUPTED
        before the first generation)
    wall_time_s : planning wall time, s
    """

    status: Status
    reason: str
    plan: PlanResult | CellPlan | CellCycle | None
    wall_time_s: float


@dataclass(frozen=True)
class JobResult:
    """The outcome of one job.

    status : a :class:`~cloudtraj.status.Status` (see the module's docstring)
    reason : why a job failed, has no plan or is infeasible ("" otherwise)
    result : the plan's ``to_dict()`` (a transfer) or the cycle record (``cycle.json``);
        None when the job has no plan (FAILED, NO_PLAN, INTERRUPTED before any plan)
    legs : for a cycle, one dict per leg: from, to, status (a Status), reason, result
    wall_time_s : planning wall time, s (for a skipped job: the stored one)
    plans : the PlanResults made in this run (None for a leg without one); empty for a
        skipped job

    The figures (``execution_time_s``, ``cycle_time_s``, ``jerk_integral``,
    ``min_clearance_m``) are None when ``result`` is None (``status`` and ``reason`` say
    why), and also where the stored figure is not finite (JSON ``null``). They never
    raise.
    """

    job: Job
    status: Status
    reason: str = ""
    result: JSONRecord | None = None
    legs: list[dict[str, Any]] | None = None
    wall_time_s: float = 0.0
    plans: list[PlanResult | CellPlan | CellCycle | None] = field(default_factory=list, repr=False)

    @property
    def name(self) -> str:
        return self.job.name

    @property
    def feasible(self) -> bool | None:
        """Whether the plan (every leg of a cycle) passed the verification; None without one."""
        return None if self.result is None else bool(self.result["feasible"])

    def _figure(self, k: str) -> float | None:
        if self.result is None:
            return None
        v = self.result[k]
        return None if v is None else float(v)

    @property
    def execution_time_s(self) -> float | None:
        """The transfer's execution time, or a cycle's cycle time (sum of the legs), s."""
        return self._figure("cycle_time_s" if self.job.is_cycle else "execution_time_s")

    @property
    def cycle_time_s(self) -> float | None:
        """A cycle's cycle time (sum of the legs' execution times), s; None for a transfer."""
        return self._figure("cycle_time_s") if self.job.is_cycle else None

    @property
    def jerk_integral(self) -> float | None:
        """Σ_j ∫ q⃛_j² dt, rad²/s⁵ (summed over the legs of a cycle)."""
        return self._figure("jerk_integral")

    @property
    def min_clearance_m(self) -> float | None:
        """The smallest clearance along the plan (over the legs of a cycle), m."""
        return self._figure("min_clearance_m")


def _sum(values: list[float | None]) -> float | None:
    """The sum of the figures, or None when one of them is not finite (None)."""
    finite = [v for v in values if v is not None]
    return None if len(finite) < len(values) else float(sum(finite))


def assemble(job: Job, outcomes: list[LegOutcome]) -> JobResult:
    """The JobResult of ``job`` from its legs' outcomes (in the order of ``job.legs()``)."""
    legs = job.legs()
    wall = float(sum(o.wall_time_s for o in outcomes))
    plans = [o.plan for o in outcomes]
    if not job.is_cycle:
        o = outcomes[0]
        if o.plan is None:
            return JobResult(job, o.status, o.reason, None, None, wall)
        return JobResult(job, o.status, o.reason, o.plan.to_dict(), None, wall, plans)
    # a cycle: the legs, then the cycle record with the cycle time
    leg_recs: list[dict[str, Any]] = []
    status, reason = Status.FEASIBLE, ""
    for i, (leg, o) in enumerate(zip(legs, outcomes, strict=True)):
        d = None if o.plan is None else o.plan.to_dict()
        leg_recs.append(
            {"from": leg.start, "to": leg.goal, "status": o.status, "reason": o.reason, "result": d}
        )
        if _RANK[o.status] > _RANK[status]:
            status, reason = o.status, f"leg {i} {leg.start}-{leg.goal}: {o.reason}"
    if any(lr["result"] is None for lr in leg_recs):
        return JobResult(job, status, reason, None, leg_recs, wall, plans)
    rs = [lr["result"] for lr in leg_recs]
    rec = {
        "key": job.key,
        "job": job.describe(),
        "cycle": list(job.cycle or ()),
        "status": status.value,
        "reason": reason,
        "feasible": status is Status.FEASIBLE,
        "cycle_time_s": _sum([r["execution_time_s"] for r in rs]),
        "jerk_integral": _sum([r["jerk_integral"] for r in rs]),
        "min_clearance_m": min(
            (r["min_clearance_m"] for r in rs if r["min_clearance_m"] is not None), default=None
        ),
        "wall_time_s": wall,
        "legs": [
            {
                "dir": leg_dir(i, leg),
                "from": leg.start,
                "to": leg.goal,
                "status": lr["status"].value,
                "reason": lr["reason"],
                "key": leg.key,
                "execution_time_s": lr["result"]["execution_time_s"],
                "jerk_integral": lr["result"]["jerk_integral"],
                "min_clearance_m": lr["result"]["min_clearance_m"],
            }
            for i, (leg, lr) in enumerate(zip(legs, leg_recs, strict=True))
        ],
    }
    return JobResult(job, status, reason, rec, leg_recs, wall, plans)
