"""The names of a cell file read from its YAML alone, and the close-match hints of a typo."""

from __future__ import annotations

import difflib
from pathlib import Path

import pytest
import yaml

from cloudtraj._names import close_matches, did_you_mean
from cloudtraj.errors import InputError
from cloudtraj.workcell.cell import Workcell
from cloudtraj.workcell.multi import MultiCell
from cloudtraj.workcell.names import CellNames


def test_a_name_that_differs_only_in_case_is_the_match() -> None:
    assert close_matches("m1", ["M1", "M2", "M3"]) == ["M1"]
    assert close_matches("r1.m4", ["R1.M1", "R1.M4", "R2.M5"]) == ["R1.M4"]
    assert did_you_mean("m1", ["M1", "M2"]) == " (did you mean 'M1'?)"


def test_close_matches_are_difflibs_when_no_case_fold_matches() -> None:
    known = ["press", "oven", "conveyor", "dip_tank"]
    for typo in ("pres", "ovne", "conveyer", "diptank", "zzz"):
        want = difflib.get_close_matches(typo, known, n=3, cutoff=0.6)
        assert close_matches(typo, known) == want, typo
    assert did_you_mean("zzz", known) == ""


def test_the_built_in_cells_names_are_those_the_full_load_finds() -> None:
    demo = CellNames.read("demo")
    assert demo.complete and not demo.multi
    assert demo.stations == tuple(Workcell.demo().stations)
    twin = CellNames.read("twin")
    cell = MultiCell.demo("twin")
    assert twin.multi and twin.complete
    assert twin.robots == cell.robot_names
    for r in cell.robot_names:
        assert twin.robot_stations(r) == tuple(cell.arm(r).stations)


def test_a_typo_names_the_file_the_field_and_the_close_match() -> None:
    names = CellNames.read("demo")
    with pytest.raises(InputError, match=r"'--to': no station named 'm2' .*did you mean 'M2'"):
        names.check_station("m2", "--to")
    try:
        names.check_station("m2", "--to")
    except InputError as exc:
        assert exc.file == "demo (the built-in cell)" and exc.field == "--to"
        assert "M1, M2, M3, M4" in str(exc)
    names.check_station("M2", "--to")  # a station: no error
    twin = CellNames.read("twin")
    with pytest.raises(InputError, match=r"robot R1 has no station 'R2\.M5'.*robot R2's station"):
        twin.check_station("R2.M5", "--task", robot="R1")
    with pytest.raises(InputError, match=r"no robot named 'r2' under 'robots' \(did you mean 'R2'"):
        twin.check_robot("r2", "--route")


def test_an_entry_without_a_name_leaves_the_check_to_the_full_load(tmp_path: Path) -> None:
    d = yaml.safe_load(Path(_demo_file()).read_text())
    d["stations"].append({"machine": "M1"})  # no name: the full load names the field
    p = tmp_path / "cell.yaml"
    p.write_text(yaml.safe_dump(d))
    names = CellNames.read(str(p))
    assert not names.complete
    names.check_station("M9", "--to")  # not refused here
    with pytest.raises(InputError, match=r"stations\[4\]"):
        Workcell.from_yaml(p)


def test_a_missing_file_is_refused_as_the_full_load_refuses_it(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        CellNames.read(str(tmp_path / "nope.yaml"))


def _demo_file() -> str:
    import cloudtraj.workcell

    return str(Path(cloudtraj.workcell.__file__).parent / "data" / "demo_cell.yaml")


def test_the_full_loads_late_checks_give_the_same_hint() -> None:
    with pytest.raises(InputError, match=r"no station named 'm1' \(did you mean 'M1'\?\)"):
        Workcell.demo().station("m1")
    with pytest.raises(InputError, match=r"no robot named 'r1' \(did you mean 'R1'\?\)"):
        MultiCell.demo("twin").arm("r1")
