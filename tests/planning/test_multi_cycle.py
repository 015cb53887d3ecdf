"""plan_cell_cycle: routes of several robots through shared machines, with waits."""

from __future__ import annotations

import numpy as np
import pytest
from tests._reference import CrossReference

from cloudtraj import InputError, MultiCell, Workcell
from cloudtraj.errors import NoPlanError
from cloudtraj.planning.multi_cycle import CellCycle, plan_cell_cycle
from cloudtraj.status import Status

ROUTES = {"R1": ["R1.M1", "R1.M2", "R1.M3"], "R2": ["R2.M5", "R2.M2", "R2.M5"]}


@pytest.fixture(scope="module")
def twin() -> MultiCell:
    return Workcell.demo("twin")


@pytest.fixture(scope="module")
def cycle(twin: MultiCell) -> CellCycle:
    return plan_cell_cycle(twin, ROUTES, processes=1)


def _at_machine(cycle: CellCycle, twin: MultiCell, machine: str) -> list[tuple[str, float, float]]:
    """Per robot, when it holds ``machine``: from setting off towards its station until it
    has left it (brute force over the legs)."""
    spans = []
    for r in cycle.robots:
        legs = cycle.robot_legs(r)
        for i, leg in enumerate(legs):
            if twin.arm(r).stations[leg.goal].machine == machine:
                t_in = leg.start_s
                t_out = legs[i + 1].end_s if i + 1 < len(legs) else cycle.cycle_time_s
                spans.append((r, t_in, t_out))
        if twin.arm(r).stations[legs[0].start].machine == machine:
            spans.append((r, 0.0, legs[0].end_s))
    return spans


def test_one_robot_at_a_shared_machine_at_a_time(cycle: CellCycle, twin: MultiCell) -> None:
    assert cycle.status is Status.FEASIBLE, cycle.violations
    spans = _at_machine(cycle, twin, "M2")
    assert {r for r, _, _ in spans} == {"R1", "R2"}
    for i, (ra, a0, a1) in enumerate(spans):
        for rb, b0, b1 in spans[i + 1 :]:
            if ra != rb:
                assert a1 <= b0 + 1e-12 or b1 <= a0 + 1e-12, (ra, rb)
    # somebody waited for M2, and the wait is part of the cycle
    waits = [leg for leg in cycle.legs if leg.wait_s > 0]
    assert any("M2 busy" in leg.wait_reason for leg in waits)
    assert cycle.cycle_time_s == pytest.approx(max(leg.end_s for leg in cycle.legs), abs=1e-12)
    # each robot's legs follow each other, and a leg starts where the last one ended
    for r in cycle.robots:
        legs = cycle.robot_legs(r)
        for a, b in zip(legs, legs[1:], strict=False):
            assert b.start_s >= a.end_s - 1e-12
            qa = a.trajectory.sample(np.array([a.execution_time_s])).q[0]
            qb = b.trajectory.sample(np.zeros(1)).q[0]
            np.testing.assert_allclose(qa, qb, atol=1e-9)


def test_no_two_robots_collide_over_the_cycle(cycle: CellCycle, twin: MultiCell) -> None:
    t, q = cycle.sample(0.005)
    assert CrossReference(twin).clearance(q).min() >= twin.margin - 1e-9
    assert all(leg.result.feasible for leg in cycle.legs)


def test_gantt_rows_cover_each_robot_without_gaps(cycle: CellCycle) -> None:
    for r in cycle.robots:
        rows = sorted((t0, t1) for rr, _, _, t0, t1 in cycle.gantt() if rr == r)
        assert rows[0][0] == pytest.approx(0.0, abs=1e-12)
        for (_, a1), (b0, _) in zip(rows, rows[1:], strict=False):
            assert b0 == pytest.approx(a1, abs=1e-9)
        assert rows[-1][1] == pytest.approx(cycle.cycle_time_s, abs=1e-9)


@pytest.mark.parametrize(
    ("routes", "field", "match"),
    [
        ({"R1": ["R1.M1", "R2.M5"], "R2": ["R2.M5", "R2.M2"]}, "routes.R1[1]", "R2's station"),
        ({"R1": ["R1.M1", "R1.M3"]}, "routes", "no route for robot R2"),
        ({"R1": ["R1.M1"], "R2": ["R2.M5", "R2.M2"]}, "routes.R1", "at least two"),
        ({"R1": ["R1.M1", "R1.M1"], "R2": ["R2.M5", "R2.M2"]}, "routes.R1[1]", "twice"),
        ({"R9": ["R1.M1", "R1.M3"], "R2": ["R2.M5", "R2.M2"]}, "routes.R9", "R9"),
    ],
)
def test_bad_routes_name_the_field(twin: MultiCell, routes: dict, field: str, match: str) -> None:
    with pytest.raises(InputError, match=match) as e:
        plan_cell_cycle(twin, routes)
    assert e.value.field == field


def test_routes_that_deadlock_on_a_machine_are_refused(twin: MultiCell) -> None:
    """Both routes end at M2 (capacity 1): whoever gets there first holds it to the end of
    the cycle, so the other can never set off; the scheduler says so instead of waiting."""
    routes = {"R1": ["R1.M1", "R1.M2"], "R2": ["R2.M5", "R2.M2"]}
    with pytest.raises(NoPlanError, match="deadlock"):
        plan_cell_cycle(twin, routes)


def test_the_cycles_robot_robot_clearance_is_measured_not_the_swept_bound(
    cycle: CellCycle, twin: MultiCell
) -> None:
    """Issue 32: the cycle showed its swept bound as 'least robot-robot clearance' (0.072 m
    where the least distance was 0.177 m). The figure is the least distance at the 1 ms
    samples, as the brute-force reference measures it (exact up to the model's
    max_distance); the swept bound keeps its own name and is below it."""
    model = twin.cross_model
    cap, tol = model.max_distance, model.tolerance
    K = int(np.ceil(cycle.cycle_time_s / 0.001)) + 1
    t = np.linspace(0.0, cycle.cycle_time_s, K)
    q = {r: cycle.sample_robot(r, t) for r in twin.robot_names}
    want = float(CrossReference(twin).clearance(q, bound=cap).min())
    got = cycle.cross_clearance_m
    assert min(want, cap) - 1e-9 <= got <= min(want, cap) + tol + 1e-9, (got, want)
    assert cycle.cross_swept_clearance_m <= got + 1e-12
    rec = cycle.to_dict()
    assert rec["robot_robot_clearance_m"] == got
    assert rec["robot_robot_swept_clearance_m"] == cycle.cross_swept_clearance_m
    # issue 39: a figure at the query's cap says so, in the record and the summary
    capped = want >= cap
    assert rec["robot_robot_clearance_at_cap"] is capped
    assert rec["robot_robot_clearance_cap_m"] == cap
    said = f"robot-robot clearance ≥ {cap:g} m (the query's cap)"
    assert (said in cycle.summary()) is capped, cycle.summary()
