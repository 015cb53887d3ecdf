"""Tests of cloudtraj.report.export.rapid: a RAPID module that runs the plan as planned.

The exported modules are read back with a small RAPID tokenizer and recursive-descent
parser (below; written for these tests, not shared with the writer): declarations,
MoveAbsJ arguments, procedure calls, WaitTime, and matching PROC/ENDPROC and
MODULE/ENDMODULE. The reduced targets are then checked independently: linear
interpolation between them at the planned times (the cumulated ``\\T`` values) against
the 1 ms samples.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from cloudtraj.errors import InputError
from cloudtraj.report.export import (
    RAPID_MAX_IDENT,
    SMALL_ZONES,
    ZONES,
    RapidLeg,
    RapidOptions,
    choose_zones,
    corner_radii,
    reduce_targets,
    resample,
    to_csv,
    to_rapid,
    to_rapid_cycle,
)

# --------------------------------------------------------------------------- a RAPID reader

_TOKEN = re.compile(
    r"""(?P<ws>[ \t\r\n]+)|(?P<comment>![^\n]*)|(?P<num>[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)
    |(?P<ident>[A-Za-z][A-Za-z0-9_]*)|(?P<op>:=|[\[\](),;\\])""",
    re.X,
)


def tokenize(text: str) -> list[tuple[str, str, int]]:
    """(kind, text, line) of every token; comments and blanks dropped. Fails on junk."""
    out, pos, line = [], 0, 1
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        assert m, f"line {line}: cannot read {text[pos : pos + 20]!r}"
        kind = m.lastgroup or ""
        if kind not in ("ws", "comment"):
            out.append((kind, m.group(), line))
        line += m.group().count("\n")
        pos = m.end()
    return out


@dataclass
class Move:
    target: str
    switches: list[str]
    speed: str
    time: float | None
    zone: str
    tool: str
    tload: str | None


class Parser:
    """Recursive descent over the tokens of one module (RAPID keywords ignore case)."""

    def __init__(self, text: str) -> None:
        self.toks = tokenize(text)
        self.i = 0

    def peek(self) -> tuple[str, str, int]:
        return self.toks[self.i] if self.i < len(self.toks) else ("eof", "", -1)

    def take(self, want: str | None = None, kind: str | None = None) -> str:
        k, s, line = self.peek()
        if want is not None and s.lower() != want.lower():
            raise AssertionError(f"line {line}: expected {want!r}, got {s!r}")
        if kind is not None and k != kind:
            raise AssertionError(f"line {line}: expected a {kind}, got {s!r}")
        self.i += 1
        return s

    def value(self) -> Any:
        k, s, _ = self.peek()
        if s == "[":
            self.take("[")
            items = [self.value()]
            while self.peek()[1] == ",":
                self.take(",")
                items.append(self.value())
            self.take("]")
            return items
        if k == "num":
            return float(self.take())
        if s.upper() in ("TRUE", "FALSE"):
            return self.take().upper() == "TRUE"
        return self.take(kind="ident")

    def module(self) -> dict[str, Any]:
        self.take("MODULE")
        name = self.take(kind="ident")
        decls: dict[str, tuple[str, str, Any]] = {}
        procs: dict[str, list[Any]] = {}
        while self.peek()[1].upper() in ("CONST", "PERS", "TASK", "VAR"):
            storage = self.take().upper()
            if storage == "TASK":
                storage += " " + self.take("PERS").upper()
            typ = self.take(kind="ident")
            dname = self.take(kind="ident")
            assert dname.lower() not in {d.lower() for d in decls}, f"{dname} declared twice"
            self.take(":=")
            decls[dname] = (storage, typ, self.value())
            self.take(";")
        while self.peek()[1].upper() == "PROC":
            self.take("PROC")
            pname = self.take(kind="ident")
            assert pname.lower() not in {p.lower() for p in procs}, f"PROC {pname} twice"
            self.take("(")
            self.take(")")
            procs[pname] = self.statements()
            self.take("ENDPROC")
        self.take("ENDMODULE")
        assert self.peek()[0] == "eof", f"text after ENDMODULE: {self.peek()}"
        return {"name": name, "decls": decls, "procs": procs}

    def statements(self) -> list[Any]:
        out: list[Any] = []
        while self.peek()[1].upper() not in ("ENDPROC", ""):
            word = self.take(kind="ident")
            if word == "MoveAbsJ":
                out.append(self.move())
            elif word == "WaitTime":
                self.take("\\")
                self.take("InPos")
                self.take(",")
                out.append(("WaitTime", float(self.take(kind="num"))))
            else:
                out.append(("call", word))
            self.take(";")
        return out

    def move(self) -> Move:
        target = self.take(kind="ident")
        switches = []
        while self.peek()[1] == "\\":
            self.take("\\")
            switches.append(self.take(kind="ident"))
        self.take(",")
        speed = self.take(kind="ident")
        time = None
        if self.peek()[1] == "\\":
            self.take("\\")
            self.take("T")
            self.take(":=")
            time = float(self.take(kind="num"))
        self.take(",")
        zone = self.take(kind="ident")
        self.take(",")
        tool = self.take(kind="ident")
        tload = None
        if self.peek()[1] == "\\":
            self.take("\\")
            self.take("TLoad")
            self.take(":=")
            tload = self.take(kind="ident")
        return Move(target, switches, speed, time, zone, tool, tload)


def parse(text: str) -> dict[str, Any]:
    return Parser(text).module()


def test_parser_rejects_broken_modules() -> None:
    good = (
        "MODULE A\n  CONST num x:=1;\n  PROC main()\n    WaitTime \\InPos, 1;\n"
        "  ENDPROC\nENDMODULE\n"
    )
    assert parse(good)["decls"]["x"] == ("CONST", "num", 1.0)
    for bad in (
        good.replace("ENDPROC", ""),
        good.replace("ENDMODULE", "ENDPROC"),
        good.replace("x:=1;", "x:=1"),
        good.replace("PROC main()", "PROC main("),
        good + "junk",
    ):
        with pytest.raises(AssertionError):
            parse(bad)


# --------------------------------------------------------------------------- fixtures


def _tool() -> SimpleNamespace:
    tcp = np.eye(4)
    tcp[:3, :3] = Rotation.from_euler("xyz", [10.0, -20.0, 35.0], degrees=True).as_matrix()
    tcp[:3, 3] = [0.01, -0.02, 0.5]
    axes = Rotation.from_euler("zyx", [30.0, 10.0, -5.0], degrees=True).as_matrix()
    inertia = axes @ np.diag([6.5, 5.0, 3.5]) @ axes.T
    return SimpleNamespace(
        name="gripper", tcp=tcp, mass=125.0, com=np.array([0.0, 0.01, 0.28]), inertia=inertia
    )


def _fk(q: np.ndarray) -> np.ndarray:
    """A smooth TCP position map (m) of the first three joints, roughly arm-sized."""
    q = np.asarray(q)
    r = 1.5 + 0.8 * np.cos(q[:, 1]) + 0.5 * np.cos(q[:, 1] + q[:, 2])
    z = 0.8 * np.sin(q[:, 1]) + 0.5 * np.sin(q[:, 1] + q[:, 2]) + 0.05 * q[:, 3]
    return np.stack([r * np.cos(q[:, 0]), r * np.sin(q[:, 0]), z], axis=1)


def _traj(duration: float = 3.0, dt: float = 0.001, phase: float = 0.0) -> tuple[Any, Any]:
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    s = t / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    q0 = np.array([-1.9, 0.4, -0.5, 0.1, 1.4, phase])
    q1 = np.array([-0.9, 0.1, -0.2, -0.6, 1.0, 2.0 + phase])
    q = q0 + np.outer(blend, q1 - q0)
    q += 0.15 * np.sin(np.pi * s)[:, None] * np.array([0.0, 1.0, 0.6, 0.3, 0.0, 0.0])
    return t, q


def _targets(mod: dict[str, Any], proc: str) -> tuple[np.ndarray, np.ndarray, list[Move]]:
    """(times s, joints deg (M, 6), moves) of a leg procedure as the controller reads it."""
    moves = [s for s in mod["procs"][proc] if isinstance(s, Move)]
    q = []
    for mv in moves:
        storage, typ, value = mod["decls"][mv.target]
        assert (storage, typ) == ("CONST", "jointtarget")
        robax, extax = value
        assert len(robax) == 6 and extax == [9e9] * 6
        q.append(robax)
    assert moves[0].time is None  # the untimed move to the start
    times = np.concatenate([[0.0], np.cumsum([mv.time for mv in moves[1:]])])
    return times, np.array(q), moves


# --------------------------------------------------------------------------- the module


def test_rapid_leg_reproduces_the_trajectory_within_the_tolerance(tmp_path: Path) -> None:
    t, q = _traj()
    out = tmp_path / "Leg.mod"
    tol_deg = 0.1
    res = to_rapid(
        out,
        t,
        q,
        options=RapidOptions(module="CellPlan", proc="run_plan", tol_deg=tol_deg),
        tool=_tool(),
        tcp_fk=_fk,
    )
    text = out.read_text(encoding="utf-8")
    mod = parse(text)
    assert mod["name"] == "CellPlan" and list(mod["procs"]) == ["run_plan"]
    assert all(len(n) <= RAPID_MAX_IDENT for n in mod["decls"])
    times, qdeg, moves = _targets(mod, "run_plan")
    # Planned timing: the \T values add up to the duration, and each target sits at its
    # sample's time.
    assert times[-1] == pytest.approx(t[-1], abs=1e-4)
    np.testing.assert_allclose(times, t[res.targets[0]], atol=1e-4)
    # Independent check: joint-linear motion at the planned times against every sample.
    lin = np.stack([np.interp(t, times, qdeg[:, j]) for j in range(6)], axis=1)
    dev = np.abs(lin - np.degrees(q)).max()
    assert dev <= tol_deg / 2 + 1e-4  # half for the targets, rounding to 1e-4 deg
    assert dev == pytest.approx(res.max_deviation_deg[0], abs=2e-4)
    # Few targets: far fewer than samples, and no more than a uniform time grid needs.
    n = len(moves)
    assert n < len(t) / 20

    def uniform_dev(m: int) -> float:
        tu = np.linspace(0.0, t[-1], m)
        qu = np.stack([np.interp(tu, t, q[:, j]) for j in range(6)], axis=1)
        back = np.stack([np.interp(t, tu, qu[:, j]) for j in range(6)], axis=1)
        return float(np.abs(back - q).max())

    uniform = next(m for m in range(2, 3000) if uniform_dev(m) <= math.radians(tol_deg / 2))
    assert n <= uniform
    # Tool, load and moves.
    tool = mod["decls"]["tGripper"]
    assert tool[:2] == ("TASK PERS", "tooldata")
    assert mod["decls"]["tGripper_load"][:2] == ("TASK PERS", "loaddata")
    assert [mv.switches for mv in moves] == [["NoEOffs"]] * n
    assert moves[0].speed == "v100" and moves[0].zone == "fine"
    assert all(mv.speed == "v1000" for mv in moves[1:])
    assert all((mv.tool, mv.tload) == ("tGripper", "tGripper_load") for mv in moves)
    assert moves[-1].zone == "fine"
    for mv in moves[1:-1]:
        if mv.zone in SMALL_ZONES:
            storage, typ, value = mod["decls"][mv.zone]
            assert (storage, typ) == ("CONST", "zonedata")
            assert value[1] == SMALL_ZONES[mv.zone]
        else:
            assert mv.zone in ZONES or mv.zone == "fine"
    assert sum(mv.zone == "fine" for mv in moves[1:-1]) == 0  # the robot never stops


def test_reduction_keeps_no_removable_target(rng: np.random.Generator) -> None:
    t, q = _traj(duration=2.0, phase=0.3)
    q = q + 0.002 * np.cumsum(rng.standard_normal(q.shape), axis=0) * 0.05
    tol = math.radians(0.05)
    idx = reduce_targets(t, q, tol)
    assert idx[0] == 0 and idx[-1] == len(t) - 1 and np.all(np.diff(idx) > 0)

    def dev(i: int, j: int) -> float:
        u = (t[i : j + 1] - t[i]) / (t[j] - t[i])
        return float(np.abs(q[i : j + 1] - (q[i] + u[:, None] * (q[j] - q[i]))).max())

    assert all(dev(i, j) <= tol for i, j in zip(idx[:-1], idx[1:], strict=True))
    # dropping any one interior target breaks the tolerance (a local minimum)
    for m in range(1, len(idx) - 1):
        assert dev(idx[m - 1], idx[m + 1]) > tol


def test_reduction_spacing_and_a_straight_line() -> None:
    t = np.linspace(0.0, 2.0, 2001)
    q = np.outer(t, np.ones(6))  # joint-linear in time: two targets suffice
    np.testing.assert_array_equal(reduce_targets(t, q, 1e-6), [0, 2000])
    idx = reduce_targets(t, q, 1e-6, spacing=0.3)
    assert np.diff(t[idx]).max() <= 0.3 + 1e-9 and len(idx) == 8


def test_corner_radius_closed_form() -> None:
    # TCP = L * (q1, q2, q3): moving joint 1 alone by span, the TCP is L * u * span (m)
    # from the corner, so the largest radius within tol is L * tol (m), in mm * 1000.
    length = 20.0
    tol = math.radians(0.08)
    q = np.zeros((3, 6))
    q[0, 0], q[2, 0] = -0.2, 0.3

    def fk(x: np.ndarray) -> np.ndarray:
        return length * x[:, :3]

    r = corner_radii(q, fk, tol)
    want = length * tol * 1000.0  # 27.9 mm
    assert want / 1.2 <= r[0] <= want
    assert choose_zones(q, fk, tol) == ["z15"]  # 23 mm fits, z20 (30 mm) does not
    # A joint that turns while the TCP stays: no zone keeps the joints in place.
    q2 = np.zeros((3, 6))
    q2[0, 5], q2[2, 5] = -0.5, 0.5
    assert choose_zones(q2, fk, tol) == ["fine"]


def test_tooldata_in_abb_units(tmp_path: Path) -> None:
    t, q = _traj(duration=1.0)
    tool = _tool()
    to_rapid(tmp_path / "T.mod", t, q, options=RapidOptions(tool="tG1"), tool=tool, tcp_fk=_fk)
    mod = parse((tmp_path / "T.mod").read_text(encoding="utf-8"))
    robhold, (pos, quat), load = mod["decls"]["tG1"][2]
    assert robhold is True
    np.testing.assert_allclose(pos, tool.tcp[:3, 3] * 1000.0, atol=0.01)  # mm
    # quaternion [q1..q4], q1 scalar, against scipy's (x, y, z, w)
    rot = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    np.testing.assert_allclose(rot.as_matrix(), tool.tcp[:3, :3], atol=1e-5)
    mass, cog, aom, *moments = load
    assert mass == 125.0
    np.testing.assert_allclose(cog, tool.com * 1000.0, atol=0.01)
    axes = Rotation.from_quat([aom[1], aom[2], aom[3], aom[0]]).as_matrix()
    np.testing.assert_allclose(axes @ np.diag(moments) @ axes.T, tool.inertia, atol=1e-3)
    assert mod["decls"]["tG1_load"][2] == load


def test_rapid_cycle_one_module(tmp_path: Path) -> None:
    legs = [
        RapidLeg("M1_to_M2", *_traj(duration=2.0)),
        RapidLeg("M2_to_M3", *_traj(duration=1.5, phase=0.7)),
    ]
    out = tmp_path / "Cycle.mod"
    opts = RapidOptions(module="Cycle", proc="main", dwell_s=0.5, zone="z1", tol_deg=0.2)
    res = to_rapid_cycle(out, legs, options=opts, tool=None)
    mod = parse(out.read_text(encoding="utf-8"))
    assert list(mod["procs"]) == ["M1_to_M2", "M2_to_M3", "main"]
    assert mod["procs"]["main"] == [
        ("call", "M1_to_M2"),
        ("WaitTime", 0.5),
        ("call", "M2_to_M3"),
        ("WaitTime", 0.5),
    ]
    for k, leg in enumerate(legs):
        times, qdeg, moves = _targets(mod, leg.name)
        assert all(mv.tool == "tool0" and mv.tload is None for mv in moves)
        assert [mv.zone for mv in moves[1:]] == ["z1"] * (len(moves) - 2) + ["fine"]
        lin = np.stack([np.interp(leg.t, times, qdeg[:, j]) for j in range(6)], axis=1)
        # a fixed zone: the whole tolerance goes to the targets
        assert np.abs(lin - np.degrees(leg.q)).max() <= 0.2 + 1e-4
        assert len(moves) == len(res.targets[k])
    assert not any(n.lower().startswith("tool") for n in mod["decls"])


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"module": "1Plan"}, r"field 'module': must be a RAPID identifier"),
        ({"module": "M" * 33}, r"at most 32 characters"),
        ({"proc": "main plan"}, r"field 'proc': must be a RAPID identifier"),
        ({"proc": "ENDPROC"}, r"field 'proc': is a RAPID reserved word"),
        ({"zone": "z-10"}, r"field 'zone': must be a RAPID identifier"),
        ({"tol_deg": 0.0}, r"field 'tol_deg': must be a positive number of degrees"),
        ({"spacing_s": -1.0}, r"field 'spacing_s': must be a positive number"),
        ({"dwell_s": -0.1}, r"field 'dwell_s': must be >= 0 s"),
    ],
)
def test_rapid_bad_options(tmp_path: Path, options: dict[str, Any], match: str) -> None:
    t, q = _traj(duration=0.2)
    out = tmp_path / "bad.mod"
    with pytest.raises(InputError, match=match):
        to_rapid(out, t, q, options=RapidOptions(**options), tcp_fk=_fk)
    assert not out.exists()


def test_rapid_bad_legs_and_arrays(tmp_path: Path) -> None:
    t, q = _traj(duration=0.2)
    out = tmp_path / "bad.mod"
    with pytest.raises(InputError, match=r"field 'zone': zone 'auto' needs tcp_fk"):
        to_rapid(out, t, q)
    with pytest.raises(InputError, match=r"field 'legs\[1\]\.name': names must be unique"):
        to_rapid_cycle(out, [RapidLeg("a", t, q), RapidLeg("A", t, q)], tcp_fk=_fk)
    with pytest.raises(InputError, match=r"field 'legs\[0\]\.name': names must be unique"):
        to_rapid_cycle(out, [RapidLeg("main", t, q)], tcp_fk=_fk)
    with pytest.raises(InputError, match=r"q must have shape \(201, 6\)"):
        to_rapid(out, t, q[:, :5], tcp_fk=_fk)
    qn = q.copy()
    qn[3, 2] = np.nan
    with pytest.raises(InputError, match=r"q contains NaN or inf at q\[3, 2\]"):
        to_rapid(out, t, qn, tcp_fk=_fk)
    with pytest.raises(InputError, match=r"t needs at least 2 sample"):
        to_rapid(out, t[:1], q[:1], tcp_fk=_fk)
    assert not out.exists()


def test_resample_is_exact_for_a_quintic() -> None:
    t = np.linspace(0.0, 2.0, 201)  # 10 ms, as trajectory.csv
    s = t / 2.0
    a = np.array([0.3, -1.2, 0.5, 2.0, -0.7, 1.1])
    q = np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, a)
    qd = np.outer((30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0, a)
    qdd = np.outer((60 * s - 180 * s**2 + 120 * s**3) / 4.0, a)
    tn, qn = resample(t, q, qd, qdd, dt=0.001)
    assert len(tn) == 2001 and tn[-1] == 2.0
    sn = tn / 2.0
    np.testing.assert_allclose(qn, np.outer(10 * sn**3 - 15 * sn**4 + 6 * sn**5, a), atol=1e-12)


# --------------------------------------------------------------------------- CLI


def _demo_name() -> str:
    import yaml

    import cloudtraj.workcell

    path = Path(cloudtraj.workcell.__file__).parent / "data" / "demo_cell.yaml"
    return str(yaml.safe_load(path.read_text(encoding="utf-8"))["name"])


def _plan_dir(tmp_path: Path, name: str, start: str, goal: str, cell: str) -> Path:
    d = tmp_path / name
    d.mkdir()
    t = np.linspace(0.0, 2.0, 201)
    s = t / 2.0
    a = np.array([0.6, -0.2, 0.3, 0.5, -0.4, 1.0])
    q0 = np.array([-1.95, 0.67, -0.57, 0.0, 1.47, 0.0])
    q = q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, a)
    qd = np.outer((30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0, a)
    qdd = np.outer((60 * s - 180 * s**2 + 120 * s**3) / 4.0, a)
    to_csv(d / "trajectory.csv", t, q, qd, qdd)
    meta = {"cell": cell, "profile": "quintic", "start": start, "goal": goal}
    (d / "plan.json").write_text(json.dumps(meta))
    return d / "plan.json"


def test_cli_export_rapid_options_and_cycle(tmp_path: Path) -> None:
    from cloudtraj.cli import app

    demo = _demo_name()
    p1 = _plan_dir(tmp_path, "a", "M1", "M2", demo)
    p2 = _plan_dir(tmp_path, "b", "M2", "M3", demo)
    runner = CliRunner()
    out = tmp_path / "one.mod"
    r = runner.invoke(
        app,
        ["export", str(p1), "--format", "rapid", "--module", "Cell1", "--proc", "pick",
         "--tol-deg", "0.05", "--out", str(out)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    mod = parse(out.read_text(encoding="utf-8"))
    assert mod["name"] == "Cell1" and list(mod["procs"]) == ["pick"]
    times, qdeg, _ = _targets(mod, "pick")
    t = np.arange(0.0, 2.0005, 0.001)
    s = t / 2.0
    a = np.array([0.6, -0.2, 0.3, 0.5, -0.4, 1.0])
    q0 = np.array([-1.95, 0.67, -0.57, 0.0, 1.47, 0.0])
    q = q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, a)
    lin = np.stack([np.interp(t, times, qdeg[:, j]) for j in range(6)], axis=1)
    assert np.abs(lin - np.degrees(q)).max() <= 0.025 + 1e-4
    assert "tGripper" in mod["decls"]  # the demo cell's tool
    cyc = tmp_path / "cycle.mod"
    r = runner.invoke(
        app, ["export", str(p1), str(p2), "--out", str(cyc), "--dwell", "1.5", "--zone", "z1"]
    )
    assert r.exit_code == 0, r.output
    mod = parse(cyc.read_text(encoding="utf-8"))
    assert list(mod["procs"]) == ["M1_to_M2", "M2_to_M3", "main"]
    assert ("WaitTime", 1.5) in mod["procs"]["main"]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--tol-deg", "0"], "field '--tol-deg': must be a positive number of degrees"),
        (["--module", "1x"], "field '--module': must be a RAPID identifier"),
        (["--zone", "z 1"], "field '--zone': must be a RAPID identifier"),
        (["--spacing", "-2"], "field '--spacing': must be a positive number"),
        (["--dwell", "-1"], "field '--dwell': must be >= 0 s"),
        (["--proc", "MODULE"], "field '--proc': is a RAPID reserved word"),
        (["--format", "ros", "SECOND"], "field 'PLAN_JSON': --format ros takes one plan.json"),
    ],
)
def test_cli_export_bad_options_exit_2(tmp_path: Path, args: list[str], match: str) -> None:
    from cloudtraj.cli import app

    p1 = _plan_dir(tmp_path, "a", "M1", "M2", _demo_name())
    args = [str(p1) if a == "SECOND" else a for a in args]
    r = CliRunner().invoke(app, ["export", str(p1), *args])
    assert r.exit_code == 2
    assert match in " ".join(r.output.split())
    assert "Traceback" not in r.output
    assert not (p1.parent / "plan_rapid.mod").exists()


def test_cli_export_other_cell_needs_cell_option(tmp_path: Path) -> None:
    from cloudtraj.cli import app

    p1 = _plan_dir(tmp_path, "a", "M1", "M2", "some other cell")
    r = CliRunner().invoke(app, ["export", str(p1)])
    assert r.exit_code == 2
    assert "field '--cell'" in r.output and "some other cell" in " ".join(r.output.split())
