"""A pick-and-place cycle of one robot: its route's stations, each with its process, and
the transfers between their stand-offs, every leg with the load it carries.

For a route ``S1, S2, ..., Sm`` (stations with a process, see
:mod:`cloudtraj.workcell.process`) the robot starts at S1's stand-off with the gripper
empty and, at each station, runs its approach line, the gripper action, its retract line
(:func:`~cloudtraj.planning.lines.plan_line`), then the transfer to the next station's
stand-off (:func:`~cloudtraj.planning.api.plan`). The load of a leg is what the gripper
holds during it: the tool alone until a ``grip``, the tool and the part
(:meth:`~cloudtraj.workcell.cell.Workcell.holding`) until a ``release``. A leg's plan and
its 1 ms verification (torque included) are made with that load, in the cell whose robot
carries it; the lines also with the contact allowance of their station. The route must
make sense of the part: a ``grip`` with the gripper empty, a ``release`` with the part
held (:func:`route_loads`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from cloudtraj.errors import InputError
from cloudtraj.planning.lines import LineKind, LineOptions, LinePlan, plan_line
from cloudtraj.status import Status

if TYPE_CHECKING:
    from cloudtraj.planning.request import PlanOptions
    from cloudtraj.planning.result import PlanResult
    from cloudtraj.workcell.cell import Workcell
    from cloudtraj.workcell.process import StationProcess

__all__ = ["ProcessCycle", "StationStep", "plan_process_cycle", "route_loads"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class StationStep:
    """What the robot does at one station of the route: ``approach`` (planned with the
    load held before), the process's action, ``retract`` (with the load held after)."""

    station: str
    process: StationProcess = field(repr=False)
    approach: LinePlan = field(repr=False)
    retract: LinePlan = field(repr=False)

    @property
    def feasible(self) -> bool:
        return self.approach.feasible and self.retract.feasible


@dataclass(frozen=True)
class ProcessCycle:
    """A planned pick-and-place cycle.

    Attributes
    ----------
    route : tuple of str — the stations in order
    steps : tuple of StationStep — one per station
    transfers : tuple of PlanResult — ``transfers[i]`` from ``route[i]``'s retract to
        ``route[i + 1]``'s stand-off
    loaded : tuple of bool — per transfer, planned with the part held
    """

    route: tuple[str, ...]
    steps: tuple[StationStep, ...] = field(repr=False)
    transfers: tuple[PlanResult, ...] = field(repr=False)
    loaded: tuple[bool, ...]

    @property
    def feasible(self) -> bool:
        return all(s.feasible for s in self.steps) and all(p.feasible for p in self.transfers)

    @property
    def status(self) -> Status:
        """FEASIBLE only if every leg is; INTERRUPTED if a transfer's search was stopped
        (its best candidate so far); else INFEASIBLE."""
        if any(p.status is Status.INTERRUPTED for p in self.transfers):
            return Status.INTERRUPTED
        return Status.FEASIBLE if self.feasible else Status.INFEASIBLE

    def problems(self) -> list[str]:
        """One line per leg that is not feasible: which, and its verification's words."""
        out = []
        for st in self.steps:
            for ln in (st.approach, st.retract):
                if not ln.feasible:
                    out.append(f"{st.station} {ln.kind}: {ln.verification.summary()}")
        for i, p in enumerate(self.transfers):
            if not p.feasible:
                out.append(f"{self.route[i]} -> {self.route[i + 1]}: {'; '.join(p.violations)}")
        return out

    @property
    def motion_s(self) -> float:
        """The time of the planned motions, s (lines and transfers; without the waits)."""
        lines = sum(s.approach.duration_s + s.retract.duration_s for s in self.steps)
        return float(lines + sum(p.execution_time_s for p in self.transfers))


def route_loads(cell: Workcell, route: Sequence[str], field: str = "route") -> list[bool]:
    """Whether the part is held when the robot arrives at each station of ``route`` (the
    gripper empty at the start), checking that the route makes sense of the part.

    Raises
    ------
    InputError
        A route of fewer than two stations, an unknown station or one without a process
        (naming ``field``); a ``grip`` while the part is held or a ``release`` with nothing
        held (naming the cell file and ``stations[i].process.action``).
    """
    names = list(route)
    if len(names) < 2:
        raise InputError("a cycle needs at least two stations", field=field, value=names)
    held, out = False, []
    order = list(cell.stations)
    for k, name in enumerate(names):
        if name not in cell.stations:
            from cloudtraj._names import did_you_mean
            from cloudtraj.workcell.cell import station_list

            raise InputError(
                f"no station named '{name}'{did_you_mean(name, cell.stations)}; the cell has "
                f"{station_list(cell.stations)}",
                field=f"{field}[{k}]",
                value=name,
            )
        pr = cell.processes.get(name)
        if pr is None:
            raise InputError(
                f"station '{name}' has no process (approach, action, ...); a pick-and-place "
                "cycle runs one at every station",
                field=f"{field}[{k}]",
                value=name,
            )
        out.append(held)
        where = f"stations[{order.index(name)}].process.action"
        if pr.action == "grip":
            if held:
                raise InputError(
                    f"a grip at '{name}' (stop {k + 1} of the route) while the part is held: "
                    "release it first",
                    file=cell.source or None,
                    field=where,
                    value=pr.action.value,
                )
            held = True
        elif pr.action == "release":
            if not held:
                raise InputError(
                    f"a release at '{name}' (stop {k + 1} of the route) with nothing held: "
                    "no grip comes before it",
                    file=cell.source or None,
                    field=where,
                    value=pr.action.value,
                )
            held = False
    return out


def plan_process_cycle(
    cell: Workcell,
    route: Sequence[str],
    *,
    profile: str = "sextic-via",
    alpha: float = 0.5,
    n_via: int = 4,
    seed: int = 0,
    options: PlanOptions | None = None,
    processes: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> ProcessCycle:
    """Plan a pick-and-place cycle along ``route`` (see the module).

    Parameters
    ----------
    cell : Workcell — with a ``part`` where the route grips, a process at every station
    route : sequence of str — the stations in order
    profile, alpha, n_via, seed, options, processes
        Each transfer's, as :func:`~cloudtraj.planning.api.plan` (the options'
        ``verify_dt`` and ``jerk_limit`` are the lines' too)
    progress : optional callback ``(step, done, total)``, told as each step starts: the
        step's description, how many of the ``total`` steps (every station's two lines,
        then the transfers) are done

    Returns
    -------
    ProcessCycle — ``feasible`` only if every line and every transfer is.

    Raises
    ------
    InputError
        A bad route (:func:`route_loads`) or bad plan arguments, before any planning.
    """
    from cloudtraj.planning.api import plan
    from cloudtraj.planning.request import PlanOptions, PlanRequest
    from cloudtraj.workcell.contact import contact_bodies

    opts = options or PlanOptions()
    names = list(route)
    arrive = route_loads(cell, names)
    held = cell.holding() if cell.part is not None else None
    bodies = contact_bodies(cell)

    def with_load(loaded: bool) -> Workcell:
        return held if (loaded and held is not None) else cell

    line_opts = LineOptions(dt=opts.verify_dt, jerk_limit=opts.jerk_limit)
    total = 2 * len(names) + len(names) - 1
    tell = progress or (lambda step, done, n: None)
    leave = []
    steps = []
    for k, (name, before) in enumerate(zip(names, arrive, strict=True)):
        pr = cell.processes[name]
        after = before if pr.action is None else pr.action == "grip"
        leave.append(after)
        tell(f"lines at {name}", 2 * k, total)
        app = plan_line(with_load(before), name, LineKind.APPROACH, bodies=bodies,
                        loaded=before, options=line_opts)  # fmt: skip
        ret = plan_line(with_load(after), name, LineKind.RETRACT, bodies=bodies,
                        loaded=after, options=line_opts)  # fmt: skip
        steps.append(StationStep(name, pr, app, ret))
    # the transfers' requests first: every argument checked before any search
    requests = []
    for i in range(len(names) - 1):
        a, b = names[i], names[i + 1]
        pr = cell.processes[a]
        start: str | tuple[float, ...] = a
        if pr.retract_m != pr.approach_m:  # the retract ends elsewhere than the stand-off
            start = tuple(float(v) for v in steps[i].retract.q[-1])
        requests.append(
            PlanRequest(
                with_load(leave[i]),
                start,
                b,
                profile=profile,
                alpha=alpha,
                n_via=n_via,
                options=opts,
                seed=seed,
            )  # fmt: skip
        )
    transfers = []
    for i, req in enumerate(requests):
        tell(f"transfer {names[i]} -> {names[i + 1]}", 2 * len(names) + i, total)
        log.info("transfer %s -> %s (%s)", names[i], names[i + 1],
                 "part held" if leave[i] else "empty")  # fmt: skip
        transfers.append(plan(req, processes=processes))
    return ProcessCycle(tuple(names), tuple(steps), tuple(transfers), tuple(leave[:-1]))
