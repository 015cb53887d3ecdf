"""The pick-and-place cycle of the example cell (issue 33 parts 2-3): every line and
transfer planned and verified with the load it carries, the torques of the loaded legs
against pinocchio's RNEA with the tool and the part as two bodies of their own (not the
library's combined load: tests/_reference.py, payload_torques), and the route's sense of
the part checked before planning. The planning test is slow (about 70 s on 2 cores)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests._reference import payload_torques

from cloudtraj.errors import InputError
from cloudtraj.planning.multi import FAST_OPTIONS
from cloudtraj.planning.process_cycle import plan_process_cycle, route_loads
from cloudtraj.trajectory.envelope import sample_envelope
from cloudtraj.workcell.cell import Workcell

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_and_place_cell.yaml"


@pytest.fixture(scope="module")
def cell() -> Workcell:
    return Workcell.from_yaml(EXAMPLE)


def test_route_must_make_sense_of_the_part(cell: Workcell) -> None:
    assert route_loads(cell, ["M1", "M2", "M3", "M4"]) == [False, True, False, True]
    with pytest.raises(InputError) as e:  # a release with nothing held
        route_loads(cell, ["M2", "M1"])
    assert e.value.field == "stations[1].process.action" and e.value.file == str(EXAMPLE)
    with pytest.raises(InputError) as e:  # a grip with the part held
        route_loads(cell, ["M1", "M3"])
    assert e.value.field == "stations[2].process.action"
    with pytest.raises(InputError) as e:
        route_loads(cell, ["M1", "M7"])
    assert e.value.field == "route[1]"
    demo = Workcell.demo()  # stations without a process
    with pytest.raises(InputError, match="has no process"):
        route_loads(demo, ["M1", "M2"])


_reference_torques = payload_torques


@pytest.mark.slow
def test_pick_and_place_cycle_planned_and_verified(cell: Workcell) -> None:
    cyc = plan_process_cycle(cell, ["M1", "M2", "M3", "M4"], options=FAST_OPTIONS, seed=0)
    assert cyc.feasible, cyc.problems()
    assert cyc.loaded == (True, False, True)
    # the lines: empty on the way to a grip, loaded after it; loaded to a release, empty after
    loads = [(s.approach.loaded, s.retract.loaded) for s in cyc.steps]
    assert loads == [(False, True), (True, False), (False, True), (True, False)]
    held = cell.holding()
    for p, loaded in zip(cyc.transfers, cyc.loaded, strict=True):
        assert p.feasible
        # each transfer was planned in the cell whose robot carries its load
        want = held.robot.payload[0] if loaded else cell.robot.payload[0]
        assert p.request.cell is not None and p.request.cell.robot.payload[0] == want
    # the legs join: transfer i from station i's stand-off to station i+1's
    for i, p in enumerate(cyc.transfers):
        np.testing.assert_allclose(p.request.q_start, cyc.steps[i].retract.q[-1], atol=1e-9)
        np.testing.assert_allclose(p.request.q_goal, cyc.steps[i + 1].approach.q[0], atol=1e-9)
    # the torques of the loaded legs, against pinocchio with the part as a body of its own
    lim = cell.robot.limits.torque
    for p, loaded in zip(cyc.transfers, cyc.loaded, strict=True):
        t, smp = p.sampled(0.001)
        ref = _reference_torques(cell, loaded, smp.q[::10], smp.qd[::10], smp.qdd[::10])
        ours = p.request.cell.robot.inverse_dynamics(smp.q[::10], smp.qd[::10], smp.qdd[::10])
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-6)
        assert np.max(np.abs(ref) / lim) <= p.torque_ratio.max() + 1e-9
    for s in cyc.steps:
        for ln in (s.approach, s.retract):
            c = held if ln.loaded else cell
            ref = _reference_torques(cell, ln.loaded, ln.q, ln.qd, ln.qdd)
            ours = c.robot.inverse_dynamics(ln.q, ln.qd, ln.qdd)
            np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-6)
            # the verification's torque ratio is the reference's peak envelope (the
            # between-samples rule of sample_envelope)
            np.testing.assert_allclose(
                ln.verification.torque_ratio,
                np.max(sample_envelope(ref) / lim, axis=0),
                rtol=1e-9,
                atol=1e-9,
            )
    # the part weighs: the loaded retract at M1 needs more shoulder torque than its approach
    m1 = cyc.steps[0]
    r_app, r_ret = m1.approach.verification.torque_ratio, m1.retract.verification.torque_ratio
    assert r_ret[1] > r_app[1] + 0.05, (r_app, r_ret)
