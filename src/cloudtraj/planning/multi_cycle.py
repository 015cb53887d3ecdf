"""Cycles of a multi-robot cell: every robot's station sequence, with waits.

``plan_cell_cycle(cell, routes)`` plans each robot's legs (station to station, each alone
against the machines and itself, as :func:`~cloudtraj.planning.api.plan` does) and
schedules them on the cell's clock:

* **Machines are shared.** A robot holds the machine of a station from the moment it sets
  off towards it until it has left it (the end of its next leg; to the end of the cycle at
  its last station, from the start at its first). No more than ``Machine.capacity`` robots
  hold a machine at a time: a robot whose next station's machine is full waits at its
  station until one leaves.
* **Robots give way.** The whole cycle is checked robot against robot on the common clock
  (swept between samples, as :func:`~cloudtraj.planning.multi.cross_check`). Where two
  robots would collide, the leg that started later waits ``delay_step`` longer, and the
  cycle is scheduled again, until no two robots collide (or ``max_rounds``).

The cycle time is when the last robot ends its last leg. A wait is part of a robot's plan:
each :class:`Leg` records how long it waited before it and why.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._capped import at_cap, clearance_text
from cloudtraj._names import did_you_mean
from cloudtraj.errors import InputError, NoPlanError
from cloudtraj.planning.multi import (
    FAST_OPTIONS,
    Task,
    _plan_alone,
    least_sampled_clearance,
    swept_samples,
)
from cloudtraj.planning.parallel import usable_processes
from cloudtraj.planning.request import PlanOptions
from cloudtraj.planning.result import PlanResult
from cloudtraj.status import Status
from cloudtraj.trajectory.piecewise import PiecewisePolynomial
from cloudtraj.workcell.multi import MultiCell

Array = NDArray[np.float64]

__all__ = ["CellCycle", "Leg", "plan_cell_cycle"]


@dataclass(frozen=True)
class Leg:
    """One leg of a robot in a cell cycle. Times in cell time, s.

    It waits ``wait_s`` at its start station (``wait_reason`` says why: a busy machine, or
    giving way to another robot) and moves during ``[start_s, end_s]``.
    """

    robot: str
    index: int
    start: str
    goal: str
    start_s: float
    wait_s: float
    wait_reason: str
    execution_time_s: float
    jerk_integral: float
    trajectory: PiecewisePolynomial
    result: PlanResult

    @property
    def end_s(self) -> float:
        return self.start_s + self.execution_time_s


@dataclass(frozen=True)
class CellCycle:
    """A planned cycle of every robot of a cell.

    status : FEASIBLE only if every leg passes its dense verification and no two robots come
        closer than the margin at any 1 ms sample of the cycle (swept between samples).
    cycle_time_s : when the last robot ends its last leg.
    legs : every leg, in cell-time order of their starts.
    """

    status: Status
    message: str
    cycle_time_s: float
    jerk_integral: float
    legs: tuple[Leg, ...]
    cross_clearance_m: float
    cross_time_s: float
    violations: tuple[str, ...]
    rounds: int
    wall_time_s: float
    seed: int
    cell: str = ""
    #: the verdict's swept robot-robot clearance, a lower bound of the motion between the
    #: samples (< margin is a collision); ``cross_clearance_m`` is the measured least
    #: distance at the 1 ms samples (exact up to the cross model's max_distance)
    cross_swept_clearance_m: float = float("nan")
    #: the cap of the robot-robot distance query (the cross model's max_distance, m):
    #: ``cross_clearance_m`` at it means at least that much
    cross_cap_m: float = float("inf")

    @property
    def feasible(self) -> bool:
        return self.status is Status.FEASIBLE

    @property
    def robots(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(leg.robot for leg in self.legs))

    def robot_legs(self, robot: str) -> tuple[Leg, ...]:
        return tuple(leg for leg in self.legs if leg.robot == robot)

    def waits_s(self) -> dict[str, float]:
        """Per robot, its total waiting in the cycle, s."""
        return {r: float(sum(leg.wait_s for leg in self.robot_legs(r))) for r in self.robots}

    def sample_robot(self, robot: str, t: Any) -> Array:
        """Robot ``robot``'s configurations (K, n) rad at cell times ``t`` (K,) s: it holds
        its start before its first leg, each goal between legs, its last goal after."""
        tt = np.asarray(t, dtype=np.float64)
        legs = self.robot_legs(robot)
        q = np.repeat(legs[0].trajectory.sample(np.zeros(1)).q, tt.size, axis=0)
        for leg in legs:
            m = tt >= leg.start_s
            if m.any():
                q[m] = leg.trajectory.sample(tt[m] - leg.start_s).q
        return q

    def sample(self, dt: float = 0.01) -> tuple[Array, dict[str, Array]]:
        """Cell times (K,) from 0 to the cycle time and each robot's q (K, n) rad."""
        K = max(int(np.ceil(self.cycle_time_s / dt)) + 1, 2)
        t = np.linspace(0.0, self.cycle_time_s, K)
        return t, {r: self.sample_robot(r, t) for r in self.robots}

    def gantt(self) -> list[tuple[str, str, str, float, float]]:
        """Rows (robot, kind, label, t0, t1): ``"wait"`` and ``"move"`` spans of each leg,
        and ``"hold"`` at the last station to the cycle's end."""
        rows = []
        for leg in self.legs:
            if leg.wait_s > 0:
                rows.append(
                    (leg.robot, "wait", leg.wait_reason, leg.start_s - leg.wait_s, leg.start_s)
                )
            rows.append((leg.robot, "move", f"{leg.start} -> {leg.goal}", leg.start_s, leg.end_s))
        for r in self.robots:
            last = self.robot_legs(r)[-1]
            if last.end_s < self.cycle_time_s:
                rows.append((r, "hold", f"at {last.goal}", last.end_s, self.cycle_time_s))
        return rows

    def to_dict(self) -> dict[str, Any]:
        """A JSON record: status and figures (the keys of a plan's record where they mean
        the same: ``execution_time_s`` is the cycle time, ``min_clearance_m`` the least
        clearance of every robot to the machines, itself and the other robots) and the legs."""
        own = [leg.result.min_clearance_m for leg in self.legs]
        least = min([*own, self.cross_clearance_m])

        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "kind": "cell_cycle",
            "cell": self.cell,
            "status": self.status.value,
            "message": self.message,
            "feasible": self.feasible,
            "execution_time_s": num(self.cycle_time_s),
            "cycle_time_s": num(self.cycle_time_s),
            "jerk_integral": num(self.jerk_integral),
            "min_clearance_m": num(least),
            "robot_robot_clearance_m": num(self.cross_clearance_m),
            "robot_robot_clearance_at_cap": at_cap(self.cross_clearance_m, self.cross_cap_m),
            "robot_robot_clearance_cap_m": num(self.cross_cap_m),
            "robot_robot_closest_time_s": num(self.cross_time_s),
            "robot_robot_swept_clearance_m": num(self.cross_swept_clearance_m),
            "violations": list(self.violations),
            "waits_s": self.waits_s(),
            "wall_time_s": self.wall_time_s,
            "seed": self.seed,
            "legs": [
                {
                    "robot": g.robot,
                    "leg": g.index + 1,
                    "from": g.start,
                    "to": g.goal,
                    "start_s": g.start_s,
                    "wait_s": g.wait_s,
                    "wait_reason": g.wait_reason,
                    "execution_time_s": g.execution_time_s,
                    "end_s": g.end_s,
                    "jerk_integral": g.jerk_integral,
                    "min_clearance_m": num(g.result.min_clearance_m),
                }
                for g in self.legs
            ],
        }

    def summary(self) -> str:
        lines = [
            f"{self.status.value}: cycle {self.cycle_time_s:.3f} s, jerk "
            f"{self.jerk_integral:.4g} rad^2/s^5, robot-robot clearance "
            f"{clearance_text(self.cross_clearance_m, self.cross_cap_m, 3)}, waits "
            + ", ".join(f"{r} {w:.2f} s" for r, w in self.waits_s().items())
        ]
        for leg in self.legs:
            why = f" after waiting {leg.wait_s:.2f} s ({leg.wait_reason})" if leg.wait_s else ""
            lines.append(
                f"  {leg.robot} leg {leg.index + 1}: {leg.start} -> {leg.goal} at "
                f"{leg.start_s:.3f}-{leg.end_s:.3f} s{why}"
            )
        return "\n".join(lines + [f"  violation: {v}" for v in self.violations[:5]])


def _routes(cell: MultiCell, routes: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    if not isinstance(routes, Mapping) or not routes:
        raise InputError("give each robot its route: {robot: [station, ...]}", field="routes")
    out = {}
    for r, seq in routes.items():
        if r not in cell.arms:
            raise InputError(
                f"names robot '{r}'{did_you_mean(r, cell.robot_names)}; the cell has "
                f"{', '.join(cell.robot_names)}",
                field=f"routes.{r}",
            )
        if isinstance(seq, str) or len(seq) < 2:
            raise InputError("a route lists at least two stations", field=f"routes.{r}")
        for i, s in enumerate(seq):
            if s not in cell.arm(r).stations:
                hint = f"; it is robot {cell.robot_of(s)}'s station" if s in cell.stations else ""
                raise InputError(
                    f"robot {r} has no station '{s}'{hint}"
                    f"{did_you_mean(s, cell.arm(r).stations)}; its stations are "
                    f"{', '.join(cell.arm(r).stations)}",
                    field=f"routes.{r}[{i}]",
                    value=s,
                )
            if i and s == seq[i - 1]:
                raise InputError(
                    f"station '{s}' twice in a row: a leg needs two stations",
                    field=f"routes.{r}[{i}]",
                )
        out[r] = list(seq)
    missing = [r for r in cell.robot_names if r not in out]
    if missing:
        raise InputError(f"no route for robot {', '.join(missing)}", field="routes")
    return out


def _machine(cell: MultiCell, robot: str, station: str) -> str | None:
    return cell.arm(robot).stations[station].machine


def _schedule(
    cell: MultiCell,
    routes: dict[str, list[str]],
    durations: dict[str, list[float]],
    extra: dict[str, list[float]],
    dwell: float,
) -> tuple[dict[str, list[float]], dict[str, list[str]]]:
    """Start times of every leg (per robot) under the machines' capacities, with the extra
    waits ``extra``; and why each leg waited ("" if it did not)."""
    robots = list(routes)
    nxt = {r: 0 for r in robots}
    ready = {r: 0.0 for r in robots}
    starts: dict[str, list[float]] = {r: [] for r in robots}
    why: dict[str, list[str]] = {r: [] for r in robots}
    # holds: machine -> {robot: release time or None (not yet known)}
    holds: dict[str, dict[str, float | None]] = {}
    for r in robots:
        m = _machine(cell, r, routes[r][0])
        if m is not None:
            holds.setdefault(m, {})[r] = None
    while any(nxt[r] < len(routes[r]) - 1 for r in robots):
        best: tuple[float, str, str] | None = None
        for r in robots:
            k = nxt[r]
            if k >= len(routes[r]) - 1:
                continue
            t0 = ready[r] + extra[r][k]
            reason = "gives way to another robot" if extra[r][k] > 0 else ""
            m = _machine(cell, r, routes[r][k + 1])
            held_here = _machine(cell, r, routes[r][k])
            if m is not None and m != held_here:
                others = [v for o, v in holds.get(m, {}).items() if o != r]
                cap = cell.capacity(m)
                if len(others) >= cap:
                    known = sorted(v for v in others if v is not None)
                    need = len(others) - cap + 1  # releases needed before it may set off
                    if len(known) < need:
                        continue  # a holder's release is not scheduled yet
                    if known[need - 1] > t0:
                        t0 = known[need - 1]
                        owner = [o for o, v in holds[m].items() if v == known[need - 1]]
                        reason = f"machine {m} busy ({owner[0] if owner else '?'})"
            if best is None or t0 < best[0]:
                best = (t0, r, reason)
        if best is None:
            waiting = [r for r in robots if nxt[r] < len(routes[r]) - 1]
            raise NoPlanError(
                "the routes deadlock: "
                + ", ".join(f"{r} waits at {routes[r][nxt[r]]} for {routes[r][nxt[r] + 1]}"
                            for r in waiting)
                + "; every one waits for a machine another holds"
            )  # fmt: skip
        t0, r, reason = best
        k = nxt[r]
        starts[r].append(t0)
        why[r].append(reason)
        end = t0 + durations[r][k]
        here, there = _machine(cell, r, routes[r][k]), _machine(cell, r, routes[r][k + 1])
        if there is not None:
            holds.setdefault(there, {})[r] = None
        if here is not None and here != there:
            holds[here][r] = end
        ready[r] = end + dwell
        nxt[r] = k + 1
    return starts, why


def plan_cell_cycle(
    cell: MultiCell,
    routes: Mapping[str, Sequence[str]],
    *,
    profile: str = "sextic-via",
    n_via: int = 4,
    alpha: float = 0.5,
    seed: int = 0,
    options: PlanOptions | None = None,
    dwell_s: float = 0.0,
    delay_step: float = 0.05,
    cross_dt: float = 0.01,
    max_rounds: int = 400,
    processes: int | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> CellCycle:
    """Plan and schedule every robot's route through its stations (see the module).

    Parameters
    ----------
    cell : MultiCell
    routes : robot name -> its stations in order (at least two; every robot a route)
    profile, n_via, alpha, seed, options : of each leg's plan, as in
        :func:`~cloudtraj.planning.api.plan` (default options
        :data:`~cloudtraj.planning.multi.FAST_OPTIONS`)
    dwell_s : s, how long a robot stays at each station between two legs
    delay_step : s, how much longer a leg waits each time it must give way
    cross_dt : s, the robot-robot sample step while scheduling (swept between samples);
        the final check is at ``options.verify_dt``
    max_rounds : rounds of giving way before the cycle is returned as infeasible
    processes : as in :func:`~cloudtraj.planning.api.plan`, for the legs' own searches
    progress : optional callback ``(step, done, total)``: the legs alone (0 of 2), then
        the schedule (1 of 2)

    Raises
    ------
    InputError
        An unknown robot or station, a station of another robot, a route of fewer than two
        stations, a robot without a route, a bad number.
    NoPlanError
        A leg's start or goal is unreachable or in collision, or the routes deadlock on the
        machines' capacities.
    """
    t_wall = time.perf_counter()
    if not isinstance(cell, MultiCell):
        raise InputError("plan_cell_cycle takes a MultiCell", field="cell")
    rt = _routes(cell, routes)
    for name, v, lo, hi in (
        ("dwell_s", dwell_s, 0.0, 3600.0),
        ("delay_step", delay_step, 1e-3, 10.0),
        ("cross_dt", cross_dt, 1e-4, 1.0),
    ):
        if not (isinstance(v, int | float) and np.isfinite(v) and lo <= v <= hi):
            raise InputError(f"must be a number in [{lo:g}, {hi:g}] s", field=name, value=v)
    if not (isinstance(max_rounds, int) and 0 <= max_rounds <= 100_000):
        raise InputError("must be an integer in 0..100000", field="max_rounds", value=max_rounds)
    opts = options or FAST_OPTIONS
    tasks = [Task(r, a, b) for r, seq in rt.items() for a, b in zip(seq, seq[1:], strict=False)]
    kw = {"profile": profile, "n_via": n_via, "alpha": alpha, "seed": seed, "options": opts}
    tell = progress or (lambda step, done, total: None)
    tell(f"every robot's {len(tasks)} legs alone", 0, 2)
    results = _plan_alone(cell, tasks, kw, usable_processes(processes))
    by_robot: dict[str, list[PlanResult]] = {r: [] for r in rt}
    for task, res in zip(tasks, results, strict=True):
        by_robot[task.robot].append(res)
    durations = {r: [float(x.execution_time_s) for x in v] for r, v in by_robot.items()}
    extra = {r: [0.0] * len(v) for r, v in by_robot.items()}
    names = cell.robot_names
    rounds = 0
    tell("the schedule (a leg waits where robots would collide)", 1, 2)
    while True:
        starts, why = _schedule(cell, rt, durations, extra, float(dwell_s))
        legs = _legs(rt, by_robot, starts, why, durations, float(dwell_s))
        cyc = max(leg.end_s for leg in legs)  # the cycle time
        t, q = _sample(cell, cyc, legs, cross_dt)
        clear, coll, pair = swept_samples(cell, [q[r][None] for r in names])
        if not coll.any() or rounds >= max_rounds:
            break
        # the first collision: the robot of the two whose current leg started later waits
        k = int(np.argmax(coll[0]))
        ra, rb = _robots_of(cell, pair[0, k])
        late = _give_way(legs, ra, rb, float(t[k]))
        if late is None:
            break  # both robots hold still there: no wait can help
        r, i = late
        if extra[r][i] > sum(map(sum, durations.values())):
            break  # waiting longer than the whole cycle moves did not clear it: it cannot
        extra[r][i] += float(delay_step)
        rounds += 1
    return _verify(cell, legs, cyc, opts, rounds, seed, t_wall)


def _legs(
    rt: dict[str, list[str]],
    by_robot: dict[str, list[PlanResult]],
    starts: dict[str, list[float]],
    why: dict[str, list[str]],
    durations: dict[str, list[float]],
    dwell: float,
) -> list[Leg]:
    legs = []
    for r, seq in rt.items():
        ready = 0.0
        for i, res in enumerate(by_robot[r]):
            s0 = starts[r][i]
            legs.append(
                Leg(
                    robot=r,
                    index=i,
                    start=seq[i],
                    goal=seq[i + 1],
                    start_s=s0,
                    wait_s=max(s0 - ready, 0.0),
                    wait_reason=why[r][i],
                    execution_time_s=durations[r][i],
                    jerk_integral=float(res.jerk_integral),
                    trajectory=res.trajectory,
                    result=res,
                )
            )
            ready = s0 + durations[r][i] + dwell
    legs.sort(key=lambda leg: (leg.start_s, leg.robot))
    return legs


def _sample(
    cell: MultiCell, cycle_time: float, legs: list[Leg], dt: float
) -> tuple[Array, dict[str, Array]]:
    view = CellCycle(
        Status.INFEASIBLE, "", cycle_time, 0.0, tuple(legs), np.nan, np.nan, (), 0, 0.0, 0
    )
    K = max(int(np.ceil(cycle_time / dt)) + 1, 2)
    t = np.linspace(0.0, cycle_time, K)
    return t, {r: view.sample_robot(r, t) for r in cell.robot_names}


def _robots_of(cell: MultiCell, codes: NDArray[np.int64]) -> tuple[str, str]:
    """The two robots of a cross-model pair (body code, target code)."""
    model = cell.cross_model
    a, b = int(codes[0]), int(codes[1])
    name_a = model.body_names[a]
    no = model.n_obstacles
    name_b = model.obstacle_names[b] if b < no else model.body_names[b - no]
    return name_a.split("/")[0], name_b.split("/")[0]


def _give_way(legs: list[Leg], ra: str, rb: str, t: float) -> tuple[str, int] | None:
    """The leg to delay for a collision of robots ra and rb at time t: of the two robots'
    legs under way (or next) at t, the one that started later; None if neither moves."""
    cands = []
    for r in (ra, rb):
        mine = [leg for leg in legs if leg.robot == r]
        moving = [leg for leg in mine if leg.start_s <= t <= leg.end_s]
        if moving:
            cands.append(moving[0])
    if not cands:
        return None
    leg = max(cands, key=lambda g: (g.start_s, g.robot))
    return leg.robot, leg.index


def _verify(
    cell: MultiCell,
    legs: list[Leg],
    cycle_time: float,
    opts: PlanOptions,
    rounds: int,
    seed: int,
    t_wall: float,
) -> CellCycle:
    names = cell.robot_names
    t, q = _sample(cell, cycle_time, legs, opts.verify_dt)
    clear, coll, pair = swept_samples(cell, [q[r][None] for r in names], exact=True)
    viol = [
        f"{leg.robot} leg {leg.index + 1} {leg.start} -> {leg.goal}: {v}"
        for leg in legs
        for v in leg.result.violations
    ]
    viol += [
        f"{leg.robot} leg {leg.index + 1}: not feasible alone"
        for leg in legs
        if not leg.result.feasible
    ]
    k = int(np.argmin(clear[0]))
    # the figure shown is measured at the samples; the swept bound (clear) is the verdict's
    least, least_t = least_sampled_clearance(cell, t, [q[r] for r in names])
    if coll.any():
        ra, rb = _robots_of(cell, pair[0, k])
        viol.append(
            f"robot-robot collision at t = {t[k]:.3f} s ({ra} vs {rb}), swept clearance "
            f"{clear[0, k]:.4f} m < margin {cell.margin:.4f} m"
            + (f", after {rounds} rounds of giving way" if rounds else "")
        )
    viol = list(dict.fromkeys(viol))
    ok = not viol
    return CellCycle(
        status=Status.FEASIBLE if ok else Status.INFEASIBLE,
        message=(
            "feasible: every leg within its limits and clear of the machines, itself and the "
            "other robots at 1 ms sampling (robot-robot swept between samples)"
            if ok
            else "; ".join(viol[:3])
        ),
        cycle_time_s=cycle_time,
        jerk_integral=float(sum(leg.jerk_integral for leg in legs)),
        legs=tuple(legs),
        cross_clearance_m=least,
        cross_time_s=least_t,
        violations=tuple(viol),
        rounds=rounds,
        wall_time_s=time.perf_counter() - t_wall,
        seed=seed,
        cell=cell.name,
        cross_swept_clearance_m=float(clear[0, k]),
        cross_cap_m=float(cell.cross_model.max_distance),
    )
