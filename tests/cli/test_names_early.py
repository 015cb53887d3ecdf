"""Names on the command line are checked against the cell file before the cell is loaded
(issue 39, part 3): a typo is answered at once, naming the file and the field, with a
close match when there is one."""

from __future__ import annotations

import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cloudtraj.cli import app

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PICK = str(EXAMPLES / "pick_and_place_cell.yaml")


@pytest.fixture
def no_loading(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any load of a cell fails the test: the answer must come from the names alone."""
    from cloudtraj.workcell.cell import Workcell
    from cloudtraj.workcell.multi import MultiCell

    def loaded(*args: object, **kwargs: object) -> None:
        raise AssertionError("the cell was loaded before its names were checked")

    monkeypatch.setattr(Workcell, "from_yaml", classmethod(loaded))
    monkeypatch.setattr(MultiCell, "from_yaml", classmethod(loaded))
    monkeypatch.setattr(MultiCell, "demo", classmethod(loaded))


CASES = [
    (["plan", "demo", "--from", "m1", "--to", "M2"], "demo", "--from", "'m1'", "'M1'"),
    (["plan", "demo", "--from", "M1", "--to", "M9"], "demo", "--to", "'M9'", "M1, M2, M3, M4"),
    (["plan-cell", "twin", "--task", "R1:R1.M4-R1.m1"], "twin", "--task", "'R1.m1'", "'R1.M1'"),
    (["plan-cell", "twin", "--task", "r1:R1.M4-R1.M1"], "twin", "--task", "'r1'", "'R1'"),
    (["plan-cell", "twin", "--task", "R1:R1.M4-R2.M5"], "twin", "--task", "R2.M5", "robot R2's"),
    (["cycle", "twin", "--route", "R2=R2.M5,R2.m2"], "twin", "--route", "'R2.m2'", "'R2.M2'"),
    (["cycle", "twin", "--route", "R3=R2.M5,R2.M2"], "twin", "--route", "'R3'", "R1, R2"),
    (["cycle", PICK, "--route", "M1,m2,M3"], PICK, "--route[1]", "'m2'", "'M2'"),
]


@pytest.mark.parametrize(("args", "file", "field", "name", "hint"), CASES, ids=lambda c: str(c))
def test_a_typo_is_answered_before_the_cell_is_loaded(
    no_loading: None, tmp_path: Path, args: list[str], file: str, field: str, name: str, hint: str
) -> None:
    r = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "o")], catch_exceptions=True)
    assert r.exit_code == 2, r.output
    line = " ".join(r.output.split())  # rich may wrap the line at the runner's width
    for part in (file, f"field '{field}'", name, hint):
        assert part in line, (part, line)
    assert "Traceback" not in r.output and not (tmp_path / "o").exists()


def test_a_typo_costs_well_under_a_second_of_cpu() -> None:
    """The real program (interpreter start included): under 1 s of CPU time. Wall time is
    what the user waits; on a shared machine it is printed, CPU time is asserted."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-m", "cloudtraj.cli", "plan", "demo", "--from", "M1", "--to", "M9"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert r.returncode == 2, r.stderr
    assert "no station named 'M9'" in r.stderr
    print(f"typo answered: {wall:.2f} s wall, {cpu:.2f} s CPU")
    assert cpu < 1.0, f"{cpu:.2f} s CPU, {wall:.2f} s wall"
