"""``cloudtraj cycle`` on a cell of one robot (issue 33 parts 2-3, step 5): the route's
sense of the part and its other bad input refused before planning (exit 2, nothing
written), a cycle that is not feasible gets no program (exit 1), and the README's command
on the example (slow): feasible, its module checked by the tests' RAPID checker against
the cycle it planned (tests/_rapid.py, check_process_program), and every leg's
recorded peak torque ratio that of pinocchio's RNEA with the gripper and the part as
bodies of their own, from the plan files the command wrote."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from tests._rapid import check_module, check_process_program
from tests._reference import payload_torques
from typer.testing import CliRunner

from cloudtraj.planning.process_cycle import ProcessCycle, plan_process_cycle
from cloudtraj.report.process import process_rapid
from cloudtraj.workcell.cell import Workcell

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pick_and_place_cell.yaml"


def _cli(args: list[str]) -> Any:
    from cloudtraj.cli import app

    return CliRunner().invoke(app, args)


@pytest.mark.parametrize(
    ("route", "extra", "field"),
    [
        ("M1,M3", [], "stations[2].process.action"),  # a grip while holding
        ("M2,M1", [], "stations[1].process.action"),  # a release with nothing held
        ("M1,M7", [], "--route[1]"),
        ("R1=M1,M2", [], "--route"),
        ("M1,M2", ["--dwell", "1"], "--dwell"),
    ],
)
def test_cycle_bad_route_exit_2_nothing_written(
    tmp_path: Path, route: str, extra: list[str], field: str
) -> None:
    out = tmp_path / "out"
    r = _cli(["cycle", str(EXAMPLE), "--route", route, "--out", str(out), *extra])
    assert r.exit_code == 2, r.output
    assert f"field '{field}'" in r.output
    if field.startswith("stations"):
        assert str(EXAMPLE) in r.output
    assert not out.exists()


def test_cycle_not_feasible_gets_no_program(tmp_path: Path) -> None:
    """The refusal rule: the plan files and the summary, no RAPID module, exit 1."""
    out = tmp_path / "out"
    r = _cli(["cycle", str(EXAMPLE), "--route", "M1,M2", "--profile", "quintic",
              "--pop-size", "4", "--generations", "1", "--out", str(out)])  # fmt: skip
    assert r.exit_code == 1, r.output
    assert "no RAPID module written" in " ".join(r.output.split())
    assert not list(out.glob("*.mod"))
    rec = json.loads((out / "process_cycle.json").read_text())
    assert rec["status"] == "infeasible" and rec["program"] is False
    assert [leg["leg"] for leg in rec["legs"]] == [
        "M1 approach", "M1 retract", "M1 -> M2", "M2 approach", "M2 retract",
    ]  # fmt: skip
    assert (out / "transfers" / "1_M1_M2" / "plan.json").is_file()
    # --allow-infeasible: the program for simulation only, every procedure ends it first
    sim = tmp_path / "sim"
    r = _cli(["cycle", str(EXAMPLE), "--route", "M1,M2", "--profile", "quintic",
              "--pop-size", "4", "--generations", "1", "--out", str(sim),
              "--allow-infeasible"])  # fmt: skip
    assert r.exit_code == 1, r.output
    assert "FOR SIMULATION ONLY" in " ".join(r.output.split())
    text = (sim / "PickAndPlace.mod").read_text()
    assert text.splitlines()[1] == "    ! FOR SIMULATION ONLY: NOT SAFE TO RUN ON A ROBOT."
    mod = check_module(text)
    assert all(body[0] == ("EXIT",) for body in mod.procs.values()), mod.procs
    assert json.loads((sim / "process_cycle.json").read_text())["simulation_only"] is True


@pytest.mark.slow
def test_cycle_command_plans_verifies_and_exports_the_example(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The README's command on the example: feasible, its program checked against the
    cycle it planned, and the recorded peak torque ratio of every leg, loaded or not, that
    of pinocchio's RNEA with the gripper and the part as bodies of their own, from the
    plan files the command wrote."""
    import cloudtraj.planning.process_cycle as pc
    from cloudtraj.planning.result import PlanResult
    from cloudtraj.report.export import read_trajectory_csv
    from cloudtraj.trajectory.envelope import sample_envelope

    planned: list[ProcessCycle] = []

    def record(*args: Any, **kwargs: Any) -> ProcessCycle:
        planned.append(plan_process_cycle(*args, **kwargs))
        return planned[-1]

    monkeypatch.setattr(pc, "plan_process_cycle", record)
    out = tmp_path / "pnp_out"
    r = _cli(["cycle", str(EXAMPLE), "--route", "M1,M2,M3,M4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    cell = Workcell.from_yaml(EXAMPLE)
    rec = json.loads((out / "process_cycle.json").read_text())
    assert rec["status"] == "feasible" and rec["program"] is True
    (cyc,) = planned
    text = (out / "PickAndPlace.mod").read_text()
    assert text == process_rapid("unused.mod", cell, cyc, write=False).text
    check_process_program(text, cell, cyc)
    lim = cell.robot.limits.torque
    legs = {leg["leg"]: leg for leg in rec["legs"]}
    n_loaded = 0
    for st in cyc.steps:
        for ln in (st.approach, st.retract):
            data = read_trajectory_csv(out / "lines" / f"{st.station}_{ln.kind}.csv")
            ref = payload_torques(cell, ln.loaded, data["q"], data["qd"], data["qdd"])
            peak = float(np.max(sample_envelope(ref) / lim))  # the between-samples rule
            np.testing.assert_allclose(legs[f"{st.station} {ln.kind}"]["peak_torque_ratio"],
                                       peak, rtol=1e-6)  # fmt: skip
            n_loaded += ln.loaded
    for i, loaded in enumerate(cyc.loaded):
        a, b = cyc.route[i], cyc.route[i + 1]
        p = PlanResult.load(out / "transfers" / f"{i + 1}_{a}_{b}")
        t, smp = p.sampled(0.001)
        ref = payload_torques(cell, loaded, smp.q, smp.qd, smp.qdd)
        peak = float(np.max(sample_envelope(ref) / lim))
        recorded = legs[f"{a} -> {b}"]["peak_torque_ratio"]
        assert peak <= recorded + 1e-9 and peak >= recorded - 5e-3, (peak, recorded)
        n_loaded += loaded
    assert n_loaded == 6  # M1 retract, M1 -> M2, M2 approach; the same from M3 to M4
