"""Fuzz suite of bad input at the command line (issue 13, part 9).

A seeded generator mutates the demo cell file (NaN, inf, huge, negative, zero, wrong
types, wrong lengths, missing and extra keys, broken YAML, paths outside the cell's
folder), point-cloud files (PCD and PLY header counts that disagree with the data,
truncation, garbage, NaN, millimetres) and CLI arguments (out of range, degenerate tasks,
bad ``--out``, bad plan.json and trajectory CSVs, bad jobs files).

Every case is classified by the generator itself: ``error`` cases must exit 2 with one
line that names the file or the argument (and the field where there is one), no
traceback, and nothing written; ``valid`` cases are mutations that leave a valid input
(a quoted number, a reordered list, a smaller margin, ...) and must succeed. Nothing is
skipped: the case counts are asserted.

The cases run in-process through typer's CliRunner; a handful run the real console
script in a subprocess to show that stderr holds one line and no traceback.
"""

# ruff: noqa: E501 - the case tables read best one case a line

from __future__ import annotations

import contextlib
import copy
import json
import math
import random
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cloudtraj.cli import app

SEED = 20261215
DEMO_YAML = Path(__file__).resolve().parents[2] / "src/cloudtraj/workcell/data/demo_cell.yaml"
DEMO = yaml.safe_load(DEMO_YAML.read_text())
TWIN_YAML = DEMO_YAML.with_name("twin_cell.yaml")
TWIN = yaml.safe_load(TWIN_YAML.read_text())
#: a case taking longer than this (s) is a hang
CASE_BOUND_S = 120.0
STATS = {"cases": 0, "tracebacks": 0, "hangs": 0, "silent acceptances": 0, "failures": 0}

runner = CliRunner()


@dataclass
class Case:
    """One fuzz case: the files to write (relative name -> bytes or YAML-able data), the CLI
    arguments ("{d}" is the case's folder) and the expected outcome."""

    name: str
    args: list[str]
    expect: str  # "error" | "valid"
    files: dict[str, Any] = field(default_factory=dict)
    # strings the output must contain for an error (file, field or argument)
    names: list[str] = field(default_factory=list)
    # strings the output must not contain (the content of a file that was read)
    absent: list[str] = field(default_factory=list)
    # the error is typer's own (a value that is not of the option's type): exit 2 with its
    # usage panel in-process, one line through the console script (tested below)
    parser: bool = False
    # a plan.json edit: applied to a real plan's record, written to p/plan.json (with its
    # trajectory.csv) before the run
    plan_edit: Any = None
    # a valid case's cell file ("{d}/out/cell.yaml"): it must load back with the cell loader
    loads: str | None = None
    # the case is a hang after this long (s): an alarm stops it (the scan cases)
    bound_s: float | None = None
    # a cache forgery (tests/_forgeries.py): applied to the demo cell's cache file, which
    # the run then finds in its cache folder (the result must be that of a sound file)
    cache_edit: Any = None
    # files put in the collision cache folder before the run (name -> bytes, or a _Link):
    # each must still be there, unchanged, afterwards, and named in the run's warning
    cache_folder: dict[str, Any] | None = None


class _Link(str):
    """A symbolic link to be made (its target) where a case's file would be written."""


# ----------------------------------------------------------------------------- helpers


def _demo_name() -> str:
    """The built-in demo cell's name, read from its YAML."""
    from importlib import resources

    import yaml

    ref = resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"
    return str(yaml.safe_load(ref.read_text(encoding="utf-8"))["name"])


def _leaves(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[tuple[Any, ...], Any]]:
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _leaves(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _leaves(v, (*path, i))
    else:
        out.append((path, obj))
    return out


def _get(obj: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        obj = obj[p]
    return obj


def _set(obj: Any, path: tuple[Any, ...], value: Any) -> None:
    _get(obj, path[:-1])[path[-1]] = value


def _field_prefix(path: tuple[Any, ...]) -> str:
    """The top of a field path as the errors print it: ``machines[2]``, ``tool``."""
    head = str(path[0])
    if len(path) > 1 and isinstance(path[1], int):
        head += f"[{path[1]}]"
    return head


def _kind(path: tuple[Any, ...]) -> str:
    names = [p for p in path if isinstance(p, str)]
    last = names[-1] if names else ""
    parent = names[-2] if len(names) > 1 else ""
    if last in ("size", "radius", "length"):
        return "positive"
    if last in ("xyz", "approach") or parent in ("xyz",):
        return "coord"
    if last == "rpy_deg":
        return "angle"
    if last in ("mass",):
        return "mass"
    if last in ("com", "inertia"):
        return "tool_vec"
    if last == "spacing":
        return "spacing"
    if last == "margin":
        return "margin"
    return "other"


# values that are wrong for every numeric leaf of the cell
_ALWAYS_BAD = [".nan", ".inf", "-.inf", "1e999", "abc", [], {}, None, True]
_BAD_BY_KIND = {
    "positive": [0, -0.3, 1e308, 1e6, "1.0e308"],
    "coord": [1e308, -1e308, 1e4, "1.0e308"],
    "angle": [1e308, -1e9],
    "mass": [-1.0, 1e308, "1.0e308"],
    "tool_vec": [1e308, -1e308],
    "spacing": [0, -0.03, 1e-4, 1e-3, 0.9, 1e308],
    "margin": [-0.01, 5.0, 1e308],
}


def _yaml_text(data: Any) -> str:
    """YAML for data that may hold the special floats as strings '.nan', '.inf'."""
    # libyaml's emitter when there is one: the same YAML, 5 times faster (the default
    # sample's collection had taken 7 s, most of it here)
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    text = yaml.dump(data, Dumper=dumper, sort_keys=False, allow_unicode=False)
    for s in (".nan", ".inf", "-.inf"):
        text = text.replace(f"'{s}'", s)
    return text


class _Yaml:
    """A cell file's data (copied), written as YAML (:func:`_yaml_text`) only when its case
    runs: dumping the ~440 mutated cells at collection took 3 s of the default sample's."""

    def __init__(self, data: Any) -> None:
        self.data = copy.deepcopy(data)


def _cell_case(name: str, data: Any, expect: str, names: list[str]) -> Case:
    return Case(
        name,
        ["check", "{d}/cell.yaml", "{d}/traj.csv"],
        expect,
        files={"cell.yaml": data if isinstance(data, bytes) else _Yaml(data)},
        names=["{d}/cell.yaml", *names],
    )


# ----------------------------------------------------------------------- cell mutations


def cell_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    leaves = [(p, v) for p, v in _leaves(DEMO) if isinstance(v, (int, float)) and p[0] != "name"]
    # every numeric leaf of the tool, the collision settings and the stations at least once
    # with a random always-bad value, plus a sample of the machines' leaves with bad values
    # of their kind
    for path, _v in leaves:
        if path[0] in ("tool", "collision", "stations", "robot") or rng.random() < 0.25:
            bad = rng.choice(_ALWAYS_BAD)
            d = copy.deepcopy(DEMO)
            _set(d, path, bad)
            cases.append(_cell_case(f"leaf {path} = {bad!r}", d, "error", [_field_prefix(path)]))
    for kind, values in _BAD_BY_KIND.items():
        of_kind = [p for p, _ in leaves if _kind(p) == kind]
        for bad in values:
            for path in rng.sample(of_kind, min(3, len(of_kind))):
                d = copy.deepcopy(DEMO)
                _set(d, path, bad)
                cases.append(
                    _cell_case(f"{kind} {path} = {bad!r}", d, "error", [_field_prefix(path)])
                )
    # vectors of the wrong length
    vecs = [p for p, v in _leaves_vectors(DEMO)]
    for path in rng.sample(vecs, 8):
        d = copy.deepcopy(DEMO)
        v = _get(d, path)
        _set(d, path, v[:2] if rng.random() < 0.5 else [*v, 0.0])
        cases.append(_cell_case(f"vector length {path}", d, "error", [_field_prefix(path)]))
    # missing required keys
    for path in [
        ("tool",),
        ("tool", "tcp"),
        ("tool", "mass"),
        ("stations", 0, "name"),
        ("stations", 1, "tcp"),
        ("machines", 0, "name"),
        ("machines", 1, "geometry"),
        ("machines", 2, "geometry", 0, "box", "size"),
        ("tool", "geometry", 0, "cylinder", "radius"),
    ]:
        d = copy.deepcopy(DEMO)
        del _get(d, path[:-1])[path[-1]]
        cases.append(_cell_case(f"missing {path}", d, "error", [_field_prefix(path)]))
    # extra keys anywhere a mapping is
    maps = _mappings(DEMO)
    for path in rng.sample(maps, 12):
        d = copy.deepcopy(DEMO)
        _get(d, path)["unexpected_key"] = 1
        where = _field_prefix(path) if path else "unexpected_key"
        cases.append(_cell_case(f"extra key at {path}", d, "error", [where]))
    # wrong container types
    for path, bad in [
        (("machines",), "M1"),
        (("stations",), {"name": "A"}),
        (("tool",), [1, 2]),
        (("tool", "geometry"), "box"),
        (("machines", 0, "geometry"), []),
        (("machines", 1, "pose"), [0, 0, 0]),
        (("collision",), 0.03),
        (("robot",), "irb6640"),
        (("robot", "base"), None),
    ]:
        d = copy.deepcopy(DEMO)
        _set(d, path, bad)
        cases.append(_cell_case(f"type {path} = {bad!r}", d, "error", [_field_prefix(path)]))
    # semantic errors the schema or the loader must catch
    sem: list[tuple[str, Any, str]] = []
    d = copy.deepcopy(DEMO)
    d["stations"][2]["machine"] = "M9"
    sem.append(("station names an unknown machine", d, "stations[2]"))
    d = copy.deepcopy(DEMO)
    d["machines"][1]["name"] = "M1"
    sem.append(("duplicate machine names", d, "machine names must be unique"))
    d = copy.deepcopy(DEMO)
    d["stations"][1]["name"] = "M1"
    sem.append(("duplicate station names", d, "station names must be unique"))
    d = copy.deepcopy(DEMO)
    d["machines"][0]["geometry"][0]["cylinder"] = {"radius": 0.1, "length": 0.1}
    sem.append(("part with two kinds", d, "machines[0]"))
    d = copy.deepcopy(DEMO)
    d["tool"]["geometry"][0]["cylinder"]["axis"] = "w"
    sem.append(("cylinder axis w", d, "tool"))
    d = copy.deepcopy(DEMO)
    d["stations"][0]["tcp"]["xyz"] = [0.0, -9.0, 1.0]
    sem.append(("station out of reach", d, "stations[0]"))
    d = copy.deepcopy(DEMO)
    d["stations"][3]["tcp"]["xyz"] = [-1.0, 1.4, 0.3]
    sem.append(("station inside its machine", d, "stations[3]"))
    for part in ("mesh", "cloud"):
        for bad_path in ("../outside.stl", "/etc/passwd.ply", "sub/../../x.ply"):
            d = copy.deepcopy(DEMO)
            d["machines"][0]["geometry"][0] = {part: {"path": bad_path}}
            sem.append((f"{part} path {bad_path}", d, "machines[0]"))
    for key, val in (("model", "/etc/passwd"), ("model", "../robot.yaml"), ("urdf", "/x.urdf")):
        d = copy.deepcopy(DEMO)
        d["robot"] = {key: val}
        sem.append((f"robot.{key} = {val}", d, f"robot.{key}"))
    d = copy.deepcopy(DEMO)
    d["robot"] = {"model": "missing_robot.yaml"}
    sem.append(("robot model file missing", d, "robot.model"))
    d = copy.deepcopy(DEMO)
    d["machines"][0]["geometry"][0] = {"mesh": {"path": "nothing.stl"}}
    sem.append(("mesh file missing", d, "machines[0]"))
    d = copy.deepcopy(DEMO)
    d["machines"][0]["geometry"][0] = {"cloud": {"path": "scan.e57"}}
    sem.append(("unknown cloud suffix", d, "machines[0]"))
    for name, data, where in sem:
        cases.append(_cell_case(name, data, "error", [where]))
    # files the cell names that are not what they should be (and never echoed)
    import trimesh

    mm_box = trimesh.creation.box(extents=[600.0, 500.0, 400.0])  # a box in millimetres
    named_files: list[tuple[str, Any, dict[str, Any], str]] = [
        ("urdf that is YAML", {"urdf": "r.urdf"}, {"r.urdf": b"name: secret-word\n"}, "robot.urdf"),
        (
            "urdf that is other XML",
            {"urdf": "r.urdf"},
            {"r.urdf": b"<html>secret-word</html>"},
            "robot.urdf",
        ),
        (
            "robot model that is text",
            {"model": "r.yaml"},
            {"r.yaml": b"secret-word\n"},
            "robot.model",
        ),
        (
            "robot model that is a list",
            {"model": "r.yaml"},
            {"r.yaml": b"- secret-word\n"},
            "robot.model",
        ),
        (
            "robot model with an unknown key",
            {"model": "r.yaml"},
            {"r.yaml": b"secret-word: 1\n"},
            "robot.model",
        ),
    ]
    for name, robot, extra, where in named_files:
        d = copy.deepcopy(DEMO)
        d["robot"] = robot
        c = _cell_case(name, d, "error", [where])
        c.files.update(extra)
        c.absent = ["secret-word"]
        cases.append(c)
    d = copy.deepcopy(DEMO)
    d["machines"][0]["geometry"][0] = {"mesh": {"path": "mm.stl"}}
    c = _cell_case("mesh in millimetres", d, "error", ["machines[0]", "scale: 0.001"])
    c.files["mm.stl"] = mm_box.export(file_type="stl")
    cases.append(c)
    # files that are not a cell at all
    for name, raw in [
        ("empty file", b""),
        ("binary garbage", bytes(rng.randrange(256) for _ in range(300))),
        ("unclosed bracket", b"tool: [unclosed\n  mass: 1\n"),
        ("a top-level list", b"- 1\n- 2\n"),
        ("a scalar", b"just words\n"),
        ("tabs", b"tool:\n\tmass: 1\n"),
        ("latin-1", "name: caf\xe9\n".encode("latin-1")),
        ("duplicate anchors", b"a: &x 1\nb: *y\n"),
    ]:
        cases.append(_cell_case(name, raw, "error", []))
    # mutations that leave a valid cell: they must load and pass the check
    valid: list[tuple[str, Any]] = []
    d = copy.deepcopy(DEMO)
    d["collision"]["spacing"] = "0.03"
    valid.append(("quoted spacing", d))
    d = copy.deepcopy(DEMO)
    d["machines"] = list(reversed(d["machines"]))
    valid.append(("machines reordered", d))
    d = copy.deepcopy(DEMO)
    d["collision"]["margin"] = 0.015
    valid.append(("smaller margin", d))
    d = copy.deepcopy(DEMO)
    d["name"] = "a renamed cell \u00e9"
    d["tool"]["name"] = "another gripper"
    valid.append(("renamed cell and tool", d))
    d = copy.deepcopy(DEMO)
    d["robot"]["base"]["rpy_deg"] = [0.0, 0.0, 360.0]
    valid.append(("base turned a full turn", d))
    d = copy.deepcopy(DEMO)
    d["stations"].append({**copy.deepcopy(d["stations"][2]), "name": "M3_copy"})
    valid.append(("a duplicated station under a new name", d))
    d = copy.deepcopy(DEMO)
    d["collision"]["resolution"] = 0.03
    valid.append(("explicit default resolution", d))
    # a cell may have no stations (a scanned cell before they are taught): check still works
    d = copy.deepcopy(DEMO)
    del d["stations"]
    valid.append(("no stations key", d))
    d = copy.deepcopy(DEMO)
    d["stations"] = []
    valid.append(("an empty station list", d))
    for name, data in valid:
        cases.append(_cell_case(name, data, "valid", []))
    return cases


def _leaves_vectors(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[tuple[Any, ...], Any]]:
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _leaves_vectors(v, (*path, k))
    elif isinstance(obj, list):
        if obj and all(isinstance(v, (int, float)) for v in obj) and len(obj) == 3:
            out.append((path, obj))
        else:
            for i, v in enumerate(obj):
                out += _leaves_vectors(v, (*path, i))
    return out


def _mappings(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = []
    if isinstance(obj, dict):
        out.append(path)
        for k, v in obj.items():
            out += _mappings(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _mappings(v, (*path, i))
    return out


# ----------------------------------------------------------------------- cloud mutations


def _box_points() -> np.ndarray:
    from cloudtraj import PointCloud

    return PointCloud.box([0.3, 0.3, 0.3], 0.05).points.copy()


def _pcd(pts: np.ndarray, data: str, points: int | None = None, width: int | None = None) -> bytes:
    n = len(pts)
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {n if width is None else width}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n if points is None else points}\nDATA {data}\n"
    ).encode()
    if data == "ascii":
        return head + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pts).encode()
    if data == "binary":
        return head + pts.astype("<f4").tobytes()
    raw = b"".join(pts[:, k].astype("<f4").tobytes() for k in range(3))
    return head + struct.pack("<II", len(raw), len(raw)) + raw  # stored "compressed" size


def _ply(pts: np.ndarray, binary: bool, count: int | None = None) -> bytes:
    n = len(pts) if count is None else count
    fmt = "binary_little_endian" if binary else "ascii"
    head = (
        f"ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n"
    ).encode()
    if binary:
        return head + pts.astype("<f4").tobytes()
    return head + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in pts).encode()


def cloud_cases(rng: random.Random) -> list[Case]:
    pts = _box_points()
    n = len(pts)
    files: list[tuple[str, str, bytes]] = []  # (case name, file name, content)
    for data in ("ascii", "binary"):
        good = _pcd(pts, data)
        files.append((f"pcd {data} POINTS larger", "scan.pcd", _pcd(pts, data, points=n + 50)))
        files.append((f"pcd {data} POINTS smaller", "scan.pcd", _pcd(pts, data, points=n // 10)))
        files.append((f"pcd {data} WIDTH disagrees", "scan.pcd", _pcd(pts, data, width=n - 1)))
        for _ in range(4):
            cut = rng.randrange(len(good) - len(pts) * 12 + 5, len(good) - 1)
            files.append((f"pcd {data} truncated at {cut}", "scan.pcd", good[:cut]))
        files.append((f"pcd {data} extra rows", "scan.pcd", good + good[-40:]))
    files.append(("pcd header only", "scan.pcd", _pcd(pts[:0], "ascii", points=10, width=10)))
    files.append(("pcd no DATA line", "scan.pcd", b"VERSION 0.7\nFIELDS x y z\n"))
    files.append(("pcd garbage", "scan.pcd", bytes(rng.randrange(256) for _ in range(200))))
    files.append(("pcd compressed, cut", "scan.pcd", _pcd(pts, "binary_compressed")[:-100]))
    for binary in (False, True):
        tag = "binary" if binary else "ascii"
        good = _ply(pts, binary)
        files.append((f"ply {tag} count larger", "scan.ply", _ply(pts, binary, n + 7)))
        files.append((f"ply {tag} count smaller", "scan.ply", _ply(pts, binary, n - 7)))
        for _ in range(3):
            cut = rng.randrange(len(good) - len(pts) * 12 + 5, len(good) - 1)
            files.append((f"ply {tag} truncated at {cut}", "scan.ply", good[:cut]))
    files.append(("ply not a ply", "scan.ply", b"this is not a ply\n"))
    files.append(("ply no end_header", "scan.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n"))
    nan = pts.copy()
    nan[rng.randrange(n), rng.randrange(3)] = np.nan
    files.append(
        ("xyz with NaN", "scan.xyz", "".join(f"{a} {b} {c}\n" for a, b, c in nan).encode())
    )
    files.append(("xyz with words", "scan.xyz", b"1 2 3\n4 five 6\n"))
    files.append(("xyz empty", "scan.xyz", b""))
    files.append(("xyz binary", "scan.xyz", b"\x00\x01\x02" * 50))
    mm = pts * 1000.0
    files.append(
        ("xyz in millimetres", "scan.xyz", "".join(f"{a} {b} {c}\n" for a, b, c in mm).encode())
    )
    files.append(("pcd in millimetres", "scan.pcd", _pcd(mm, "binary")))
    files.append(("npy of shape (n, 2)", "scan.npy", _npy(pts[:, :2])))
    files.append(("npy with a pickle header", "scan.npy", b"\x93NUMPY\x01\x00garbage"))
    files.append(("stl garbage", "scan.stl", bytes(rng.randrange(256) for _ in range(120))))
    cases = []
    for name, fname, content in files:
        kind = "mesh" if fname.endswith(".stl") else "cloud"
        cases.append(
            Case(
                name,
                ["check", "{d}/cell.yaml", "{d}/traj.csv"],
                "error",
                files={"cell.yaml": _cell_with_scan(fname, kind), fname: content},
                names=["{d}/cell.yaml", "machines[4]"],
            )
        )
    # the unmutated files of every format, and the millimetre file with its scale: valid
    for name, fname, content, scale in [
        ("pcd ascii intact", "scan.pcd", _pcd(pts, "ascii"), 1.0),
        ("pcd binary intact", "scan.pcd", _pcd(pts, "binary"), 1.0),
        ("ply binary intact", "scan.ply", _ply(pts, True), 1.0),
        ("xyz in millimetres with scale 0.001", "scan.xyz", "".join(f"{a} {b} {c}\n" for a, b, c in mm).encode(), 0.001),
    ]:  # fmt: skip
        cases.append(
            Case(
                name,
                ["check", "{d}/cell.yaml", "{d}/traj.csv"],
                "valid",
                files={"cell.yaml": _cell_with_scan(fname, "cloud", scale), fname: content},
            )
        )
    return cases


def _npy(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _cell_with_scan(fname: str, kind: str, scale: float = 1.0) -> str:
    """The demo cell with a fifth machine, a scanned box 4 m away from the robot."""
    d = copy.deepcopy(DEMO)
    spec: dict[str, Any] = {"path": fname}
    if scale != 1.0:
        spec["scale"] = scale
    d["machines"].append(
        {"name": "scan", "pose": {"xyz": [0.0, 4.5, 0.2]}, "geometry": [{kind: spec}]}
    )
    return _yaml_text(d)


# ------------------------------------------------------------------------ CLI arguments

_PLAN = ["plan", "demo", "--from", "M1", "--to", "M2", "--out", "{d}/out", "--no-figures"]


def cli_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    for opt, values in {
        "--via": ["0", "-1", "17", "500", "100000"],
        "--alpha": ["nan", "inf", "-inf", "-0.1", "1.5", "1e308"],
        "--pop-size": ["0", "1", "-5", "1000000"],
        "--generations": ["0", "-1", "10000000"],
        "--dt": ["0", "-0.01", "nan", "1e-9", "inf", "2"],
        "--processes": ["0", "-1", "1000"],
        "--seed": ["-1", "4294967296"],
        "--profile": ["cubic", "", "BSPLINE"],
        "--orientation": ["sideways"],
        "--lead": ["elbow"],
    }.items():
        for v in values:
            cases.append(Case(f"plan {opt} {v}", [*_PLAN, opt, v], "error", names=[opt]))
    for v in ("abc", "1.5", ""):
        cases.append(
            Case(
                f"plan --via {v!r} (parser)",
                [*_PLAN, "--via", v],
                "error",
                names=["--via"],
                parser=True,
            )
        )
    cases.append(Case("plan from = to", ["plan", "demo", "--from", "M1", "--to", "M1", "--out", "{d}/o"], "error", names=["--to"]))  # fmt: skip
    cases.append(Case("plan unknown station", ["plan", "demo", "--from", "M1", "--to", "M9", "--out", "{d}/o"], "error", names=["--to", "M9"]))  # fmt: skip
    cases.append(Case("plan --out is a file", ["plan", "demo", "--from", "M1", "--to", "M2", "--out", "{d}/afile"], "error", files={"afile": b"x"}, names=["--out"]))  # fmt: skip
    cases.append(Case("plan --out under a file", ["plan", "demo", "--from", "M1", "--to", "M2", "--out", "{d}/afile/sub"], "error", files={"afile": b"x"}, names=["--out"]))  # fmt: skip
    cases.append(Case("cell --out under a file", ["cell", "demo", "--out", "{d}/afile/sub"], "error", files={"afile": b"x"}, names=["--out"]))  # fmt: skip
    cases.append(Case("demo --seed -1", ["demo", "--quick", "--seed", "-1", "--out", "{d}/o"], "error", names=["--seed"]))  # fmt: skip
    cases.append(Case("demo --out is a file", ["demo", "--quick", "--out", "{d}/afile"], "error", files={"afile": b"x"}, names=["--out"]))  # fmt: skip
    cases.append(Case("batch --workers -1", ["batch", "{d}/jobs.yaml", "--workers", "-1", "--out", "{d}/o"], "error", files={"jobs.yaml": "jobs: [{from: M1, to: M2}]\n"}, names=["--workers"]))  # fmt: skip
    cases.append(Case("batch --out is a file", ["batch", "{d}/jobs.yaml", "--workers", "0", "--out", "{d}/afile"], "error", files={"jobs.yaml": "jobs: [{from: M1, to: M2}]\n", "afile": b"x"}, names=["--out"]))  # fmt: skip

    # check: trajectory CSVs
    row = "0,0.1,0.2,0.3,0.4,0.5,0.6\n"
    for name, text in [
        ("one row", "t,q1,q2,q3,q4,q5,q6\n" + row),
        ("one headerless row", row),
        ("header only", "t,q1,q2,q3,q4,q5,q6\n"),
        ("empty", ""),
        ("NaN value", "t,q1,q2,q3,q4,q5,q6\n" + row + "0.1,nan,0,0,0,0,0\n"),
        ("inf value", "t,q1,q2,q3,q4,q5,q6\n" + row + "0.1,0,inf,0,0,0,0\n"),
        ("time goes back", "t,q1,q2,q3,q4,q5,q6\n0.2,0,0,0,0,0,0\n" + row),
        ("repeated time", row + row),
        ("10^9 s long", row + "1e9,0.1,0.2,0.3,0.4,0.5,0.6\n"),
        ("1e308 s long", row + "1e308,0.1,0.2,0.3,0.4,0.5,0.6\n"),
        ("1e308 rad", row + "0.1,1e308,0.2,0.3,0.4,0.5,0.6\n"),
        ("three joints", "t,q1,q2,q3\n0,0,0,0\n0.1,0,0,0\n"),
        ("ragged row", "t,q1,q2,q3,q4,q5,q6\n" + row + "0.1,0,0\n"),
        ("no t column", "q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0\n0,0,0,0,0,0\n"),
        ("words", "t,q1,q2,q3,q4,q5,q6\n" + row + "0.1,a,b,c,d,e,f\n"),
        ("binary", "\x00\x01\x02\x03"),
    ]:
        cases.append(Case(f"check csv {name}", ["check", "demo", "{d}/t.csv"], "error", files={"t.csv": text.encode("utf-8", "surrogateescape")}, names=["{d}/t.csv"]))  # fmt: skip
    cases.append(Case("check csv missing", ["check", "demo", "{d}/none.csv"], "error", names=["{d}/none.csv"]))  # fmt: skip

    # export: plan.json and its trajectory.csv
    # clear of every machine at 1 ms (export verifies it; +0.2 rad would touch M3)
    good_csv = "t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n0.5,-0.1,-0.1,-0.1,-0.1,-0.1,-0.1\n1,-0.2,-0.2,-0.2,-0.2,-0.2,-0.2\n"
    good_plan = {
        "status": "feasible",
        "cell": _demo_name(),  # the RAPID export takes its tool data from this cell
        "profile": "bspline",
        "execution_time_s": 1.0,
        "feasible": True,
    }
    for name, text in [
        ("a list", "[1, 2, 3]"),
        ("null", "null"),
        ("a string", '"plan"'),
        ("NaN", json.dumps({**good_plan, "jerk_integral": math.nan})),
        ("Infinity", json.dumps({**good_plan, "execution_time_s": math.inf})),
        ("empty object", "{}"),
        ("no profile", json.dumps({k: v for k, v in good_plan.items() if k != "profile"})),
        ("bad status", json.dumps({**good_plan, "status": "great"})),
        ("negative duration", json.dumps({**good_plan, "execution_time_s": -1})),
        ("duration is text", json.dumps({**good_plan, "execution_time_s": "1"})),
        ("duration disagrees with the CSV", json.dumps({**good_plan, "execution_time_s": 2.5})),
        ("not JSON", "{profile: bspline"),
        ("empty", ""),
    ]:
        for fmt in rng.sample(["rapid", "ros", "csv"], 2):
            cases.append(Case(f"export {fmt} plan.json {name}", ["export", "{d}/p/plan.json", "--format", fmt], "error", files={"p/plan.json": text, "p/trajectory.csv": good_csv}, names=["{d}/p/"]))  # fmt: skip
    for name, csv in [
        ("one row", "t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n"),
        ("NaN", good_csv + "1.5,nan,0,0,0,0,0\n"),
        ("time goes back", good_csv + "0.7,0,0,0,0,0,0\n"),
    ]:
        cases.append(Case(f"export trajectory.csv {name}", ["export", "{d}/p/plan.json"], "error", files={"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": csv}, names=["{d}/p/trajectory.csv"]))  # fmt: skip
    cases.append(Case("export trajectory.csv missing", ["export", "{d}/p/plan.json"], "error", files={"p/plan.json": json.dumps(good_plan)}, names=["trajectory.csv"]))  # fmt: skip
    cases.append(Case("export --format pdf", ["export", "{d}/p/plan.json", "--format", "pdf"], "error", files={"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": good_csv}, names=["--format"]))  # fmt: skip
    for cmd, args in {
        "export": ["export", "{d}/p/plan.json", "--out", "{o}"],
        "export csv": ["export", "{d}/p/plan.json", "--format", "csv", "--out", "{o}"],
    }.items():
        pj = {"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": good_csv}
        for where, o, extra in [
            ("under /proc", "/proc/cloudtraj-x.out", {}),
            ("a dangling symbolic link", "{d}/dl.out", {"dl.out": _Link("nowhere/x.out")}),
            ("under /dev/null", "/dev/null/x.out", {}),
        ]:
            cases.append(Case(f"{cmd} --out {where}", [a.replace("{o}", o) for a in args], "error", files={**pj, **extra}, names=["--out", o]))  # fmt: skip
    for cmd, args in {
        "plan": ["plan", "demo", "--from", "M3", "--to", "M4", "--out", "{o}"],
        "cell": ["cell", "demo", "--out", "{o}"],
        "cycle": ["cycle", "twin", "--route", "R2=R2.M5,R2.M2", "--out", "{o}"],
        "plan-cell": [
            "plan-cell",
            "twin",
            "--task",
            "R1:R1.M4-R1.M1",
            "--task",
            "R2:R2.M5-R2.M2",
            "--out",
            "{o}",
        ],
    }.items():
        for where, o, extra in [
            ("under /proc", "/proc/cloudtraj-o", {}),
            ("a dangling symbolic link", "{d}/dl", {"dl": _Link("nowhere/dir")}),
        ]:
            cases.append(Case(f"{cmd} --out {where}", [a.replace("{o}", o) for a in args], "error", files=extra, names=["--out", o]))  # fmt: skip
    cases.append(Case("export --out is a folder", ["export", "{d}/p/plan.json", "--out", "{d}/p"], "error", files={"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": good_csv}, names=["--out"]))  # fmt: skip
    cases.append(Case("export --out under a file", ["export", "{d}/p/plan.json", "--out", "{d}/afile/x.mod"], "error", files={"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": good_csv, "afile": b"x"}, names=["--out"]))  # fmt: skip
    for fmt in ("rapid", "ros", "csv"):
        cases.append(Case(f"export {fmt} of a valid plan", ["export", "{d}/p/plan.json", "--format", fmt], "valid", files={"p/plan.json": json.dumps(good_plan), "p/trajectory.csv": good_csv}))  # fmt: skip

    # batch: jobs files
    for name, text, where in [
        ("from = to", "jobs: [{from: M1, to: M1}]\n", "jobs[0].to"),
        ("a sweep over from = to", "jobs: [{from: [M1, M2], to: [M2, M3]}]\n", "jobs[0].to"),
        ("a cycle that stays", "jobs: [{cycle: [M1, M2, M2, M1]}]\n", "jobs[0].cycle"),
        ("n_via 500", "jobs: [{from: M1, to: M2, n_via: 500}]\n", "jobs[0].n_via"),
        ("seed -1", "jobs: [{from: M1, to: M2, seed: -1}]\n", "jobs[0].seed"),
        ("alpha nan", "jobs: [{from: M1, to: M2, alpha: .nan}]\n", "jobs[0].alpha"),
        ("alpha 2", "jobs: [{from: M1, to: M2, alpha: 2}]\n", "jobs[0].alpha"),
        ("pop_size 0", "options: {pop_size: 0}\njobs: [{from: M1, to: M2}]\n", "options.pop_size"),
        (
            "pop_size 1e9",
            "options: {pop_size: 1000000000}\njobs: [{from: M1, to: M2}]\n",
            "options.pop_size",
        ),
        (
            "generations 1e9",
            "options: {generations: 1000000000}\njobs: [{from: M1, to: M2}]\n",
            "options.generations",
        ),
        ("dt 1e-9", "options: {dt: 1.0e-9}\njobs: [{from: M1, to: M2}]\n", "options.dt"),
        ("dt nan", "options: {dt: .nan}\njobs: [{from: M1, to: M2}]\n", "options.dt"),
        (
            "verify_dt 1e-9",
            "options: {verify_dt: 1.0e-9}\njobs: [{from: M1, to: M2}]\n",
            "options.verify_dt",
        ),
        ("w_max inf", "options: {w_max: .inf}\njobs: [{from: M1, to: M2}]\n", "options.w_max"),
        ("no jobs", "jobs: []\n", "jobs"),
        ("jobs not a list", "jobs: M1\n", "jobs"),
        ("extra key", "jobs: [{from: M1, to: M2, speed: 3}]\n", "jobs[0].speed"),
        ("cell outside", "cell: ../cell.yaml\njobs: [{from: M1, to: M2}]\n", "cell"),
        ("cell absolute", "cell: /etc/passwd\njobs: [{from: M1, to: M2}]\n", "cell"),
        ("cell missing", "cell: nowhere.yaml\njobs: [{from: M1, to: M2}]\n", "cell"),
        ("empty", "", "jobs"),
        ("a list", "- 1\n", "<root>"),
    ]:
        cases.append(Case(f"batch jobs {name}", ["batch", "{d}/jobs.yaml", "--workers", "0", "--out", "{d}/o"], "error", files={"jobs.yaml": text}, names=["{d}/jobs.yaml", where]))  # fmt: skip

    # --allow-outside: the same outside path is then looked up (and here not found)
    d = copy.deepcopy(DEMO)
    d["machines"][0]["geometry"][0] = {"mesh": {"path": "../outside_nowhere.stl"}}
    cases.append(Case("--allow-outside reaches the file check", ["check", "{d}/cell.yaml", "{d}/traj.csv", "--allow-outside"], "error", files={"cell.yaml": _yaml_text(d)}, names=["{d}/cell.yaml", "file not found"]))  # fmt: skip
    return cases


# ------------------------------------------------------------ multi-robot commands

_PC = ["plan-cell", "twin", "--task", "R1:R1.M4-R1.M1", "--out", "{d}/o", "--no-figures"]
_CY = ["cycle", "twin", "--route", "R2=R2.M5,R2.M2", "--out", "{d}/o", "--no-figures"]


def multi_cases(rng: random.Random) -> list[Case]:
    cases: list[Case] = []
    for base, cmd in ((_PC, "plan-cell"), (_CY, "cycle")):
        for opt, values in {
            "--alpha": ["nan", "inf", "-0.1", "1.5"],
            "--pop-size": ["0", "1", "-5", "1000000"],
            "--generations": ["0", "-1", "10000000"],
            "--processes": ["0", "-1", "1000"],
            "--seed": ["-1", "4294967296"],
            "--profile": ["cubic", "", "BSPLINE"],
        }.items():
            for v in values:
                cases.append(Case(f"{cmd} {opt} {v}", [*base, opt, v], "error", names=[opt]))
        cases.append(Case(f"{cmd} --out is a file", [*base[:-3], "--out", "{d}/afile"], "error", files={"afile": b"x"}, names=["--out"]))  # fmt: skip
        cases.append(Case(f"{cmd} on the one-robot demo", [base[0], "demo", *base[2:]], "error", names=["demo"]))  # fmt: skip
        cases.append(Case(f"{cmd} cell missing", [base[0], "{d}/none.yaml", *base[2:]], "error", names=["{d}/none.yaml"]))  # fmt: skip
        cases.append(Case(f"{cmd} --pop-size abc (parser)", [*base, "--pop-size", "abc"], "error", names=["--pop-size"], parser=True))  # fmt: skip
    for v in ("-1", "nan", "inf", "3601"):
        cases.append(Case(f"plan-cell --joint-generations/--task delay {v}", [*_PC[:3], f"R1:R1.M4-R1.M1@{v}", *_PC[4:]], "error", names=["--task"]))  # fmt: skip
    cases.append(Case("plan-cell --joint-generations -1", [*_PC, "--joint-generations", "-1"], "error", names=["--joint-generations"]))  # fmt: skip
    for task in ("R1", "R1:", "R1:R1.M4", "R1:R1.M4-", ":R1.M4-R1.M1", "R1:-R1.M1", "R1:R1.M4-R1.M9",
                 "R1:R1.M4-R1.M1@x", "R1:M4-M1", "R1:R1.M4-R1.M1-R1.M2"):  # fmt: skip
        cases.append(Case(f"plan-cell --task {task!r}", [*_PC[:3], task, *_PC[4:]], "error", names=["--task"]))  # fmt: skip
    cases.append(Case("plan-cell a robot of another's stations", [*_PC[:3], "R1:R2.M5-R2.M2", *_PC[4:]], "error", names=["R2.M5"]))  # fmt: skip
    cases.append(Case("plan-cell an unknown robot", [*_PC[:3], "R9:R1.M4-R1.M1", *_PC[4:]], "error", names=["R9"]))  # fmt: skip
    for v in ("-1", "nan", "inf", "1e9"):
        cases.append(Case(f"cycle --dwell {v}", [*_CY, "--dwell", v], "error", names=["--dwell"]))
    for route in (
        "R2",
        "=R2.M5,R2.M2",
        "R9=R2.M5,R2.M2",
        "R2=R2.M5",
        "R2=R2.M5,R2.M9",
        "R2=",
        "R2=R1.M1,R1.M2",
    ):
        cases.append(Case(f"cycle --route {route!r}", [*_CY[:3], route, *_CY[4:]], "error", names=["--route" if not route.startswith("R9") else "R9"]))  # fmt: skip
    cases.append(Case("cycle two routes of one robot", [*_CY, "--route", "R2=R2.M2,R2.M5"], "error", names=["--route"]))  # fmt: skip
    return cases


def twin_cases(rng: random.Random) -> list[Case]:
    """Mutations of the twin cell file, run by plan-cell: each must be refused at load."""
    cases: list[Case] = []
    args = ["plan-cell", "{d}/cell.yaml", "--task", "R1:R1.M4-R1.M1", "--out", "{d}/o", "--no-figures"]  # fmt: skip

    def case(name: str, data: Any, where: str) -> Case:
        text = data if isinstance(data, bytes) else _Yaml(data)
        return Case(name, list(args), "error", files={"cell.yaml": text}, names=["{d}/cell.yaml", where])  # fmt: skip

    leaves = [(p, v) for p, v in _leaves(TWIN) if isinstance(v, (int, float)) and p[0] != "name"]
    for path, _v in leaves:
        if path[0] in ("robots", "tool", "collision", "stations") or rng.random() < 0.2:
            bad = rng.choice(_ALWAYS_BAD)
            d = copy.deepcopy(TWIN)
            _set(d, path, bad)
            cases.append(case(f"twin leaf {path} = {bad!r}", d, _field_prefix(path)))
    sem: list[tuple[str, Any, str]] = []
    d = copy.deepcopy(TWIN)
    d["robots"][1]["name"] = "R1"
    sem.append(("two robots of one name", d, "robots[1].name"))
    d = copy.deepcopy(TWIN)
    d["robots"] = []
    sem.append(("no robots", d, "robots"))
    d = copy.deepcopy(TWIN)
    d["robots"][1]["base"]["xyz"] = [0.3, 0.0, 0.0]
    sem.append(("bases overlap", d, "robots[1]"))
    d = copy.deepcopy(TWIN)
    del d["stations"][2]["robot"]
    sem.append(("a station without its robot", d, "stations[2].robot"))
    d = copy.deepcopy(TWIN)
    d["stations"][2]["robot"] = "R7"
    sem.append(("a station of an unknown robot", d, "stations[2].robot"))
    d = copy.deepcopy(TWIN)
    d["stations"] = [s for s in d["stations"] if s["robot"] != "R2"]
    sem.append(("a robot without stations (N5)", d, "robots[1]"))
    d = copy.deepcopy(TWIN)
    d["robot"] = {"model": "irb6640"}
    sem.append(("both robot and robots", d, "robot"))
    d = copy.deepcopy(TWIN)
    d["robots"][0]["model"] = "/etc/passwd"
    sem.append(("a robot model outside", d, "robots[0]"))
    d = copy.deepcopy(TWIN)
    d["robots"][1]["name"] = "R 2"
    sem.append(("a robot name with a space", d, "robots[1].name"))
    d = copy.deepcopy(TWIN)
    del d["tool"]
    sem.append(("no tool at all", d, "tool"))
    for bad_name in ("R2,M5", "R2=M5", "R2:M5", "R2@M5", " R2.M5"):
        d = copy.deepcopy(TWIN)
        d["stations"][5]["name"] = bad_name
        sem.append((f"station name {bad_name!r} (N10)", d, "stations[5].name"))
    d = copy.deepcopy(TWIN)
    d["machines"][1]["capacity"] = 0
    sem.append(("capacity 0", d, "machines[1].capacity"))
    d = copy.deepcopy(TWIN)
    d["robots"] = [copy.deepcopy(TWIN["robots"][0]) for _ in range(9)]
    sem.append(("nine robots", d, "robots"))
    d = copy.deepcopy(TWIN)
    d["robots"][0]["extra"] = 1
    sem.append(("an unknown robot key", d, "robots[0]"))
    for name, data, where in sem:
        cases.append(case(name, data, where))
    for name, raw in [("empty", b""), ("a list", b"- 1\n"), ("garbage", bytes(rng.randrange(256) for _ in range(200)))]:  # fmt: skip
        cases.append(Case(f"twin file {name}", list(args), "error", files={"cell.yaml": raw}, names=["{d}/cell.yaml"]))  # fmt: skip
    return cases


# ------------------------------------------------------------------ plan.json edits


def _drop(key: str) -> Any:
    return lambda r: r.pop(key)


def _put(path: tuple[Any, ...], value: Any) -> Any:
    def edit(r: dict[str, Any]) -> None:
        _set(r, path, value(_get(r, path)) if callable(value) else value)

    return edit


def _scaled(v: Any, f: float) -> Any:
    """Nested lists of numbers, each times ``f``."""
    return [_scaled(x, f) for x in v] if isinstance(v, list) else v * f


def plan_json_cases(rng: random.Random) -> list[Case]:
    """Hand edits of a real plan.json (``cloudtraj export``): each is refused, naming the
    file and the field."""
    edits: list[tuple[str, Any, str]] = [
        ("format 99", _put(("format",), 99), "format"),
        ("format 1", _put(("format",), 1), "format"),
        ("format '2'", _put(("format",), "2"), "format"),
        ("format null", _put(("format",), None), "format"),
        ("format missing", _drop("format"), "format"),
        ("feasible 'yes'", _put(("feasible",), "yes"), "feasible"),
        ("feasible 1", _put(("feasible",), 1), "feasible"),
        ("feasible null", _put(("feasible",), None), "feasible"),
        ("feasible flipped", _put(("feasible",), lambda v: not v), "feasible"),
        ("collision_free 'true'", _put(("collision_free",), "true"), "collision_free"),
        ("verification.feasible 0", _put(("verification", "feasible"), 0), "verification.feasible"),
        ("verification a list", _put(("verification",), []), "verification"),
        ("status FEASIBLE", _put(("status",), "FEASIBLE"), "status"),
        ("status skipped", _put(("status",), "skipped"), "status"),
        ("profile 3", _put(("profile",), 3), "profile"),
        ("execution_time_s 0", _put(("execution_time_s",), 0), "execution_time_s"),
        ("execution_time_s true", _put(("execution_time_s",), True), "execution_time_s"),
        ("execution_time_s 1e7", _put(("execution_time_s",), 1e7), "execution_time_s"),
        ("alpha -0.5", _put(("alpha",), -0.5), "alpha"),
        ("alpha '0.5'", _put(("alpha",), "0.5"), "alpha"),
        ("seed 2^33", _put(("seed",), 2**33), "seed"),
        ("seed 1.5", _put(("seed",), 1.5), "seed"),
        ("evaluations -1", _put(("evaluations",), -1), "evaluations"),
        ("generations 'many'", _put(("generations",), "many"), "generations"),
        ("wall_time_s -3", _put(("wall_time_s",), -3.0), "wall_time_s"),
        ("jerk_integral -1", _put(("jerk_integral",), -1.0), "jerk_integral"),
        ("tcp_path_length_m -1", _put(("tcp_path_length_m",), -1.0), "tcp_path_length_m"),
        ("min_clearance_m 'far'", _put(("min_clearance_m",), "far"), "min_clearance_m"),
        ("segment_times_s negative", _put(("segment_times_s",), lambda v: [-1.0, *v[1:]]), "segment_times_s[0]"),
        ("segment_times_s a number", _put(("segment_times_s",), 1.0), "segment_times_s"),
        ("segment_times_s of text", _put(("segment_times_s",), lambda v: [str(x) for x in v]), "segment_times_s[0]"),
        ("via_points_q rows of 5 (N6)", _put(("via_points_q",), [[0.1] * 5, [0.2] * 5]), "via_points_q"),
        ("via_points_q rows of 7", _put(("via_points_q",), [[0.1] * 7]), "via_points_q"),
        ("via_points_q ragged", _put(("via_points_q",), [[0.1] * 6, [0.1] * 5]), "via_points_q"),
        ("via_points_q of text", _put(("via_points_q",), [["a"] * 6]), "via_points_q[0][0]"),
        ("via_points_xyz rows of 2", _put(("via_points_xyz",), [[0.1, 0.2]]), "via_points_xyz"),
        ("velocity ratio negative", _put(("peak_ratios", "velocity"), lambda v: [-1.0, *v[1:]]), "peak_ratios.velocity[0]"),
        ("torque ratios of 5", _put(("peak_ratios", "torque"), lambda v: v[:5]), "peak_ratios.torque"),
        ("acceleration ratios text", _put(("peak_ratios", "acceleration"), "high"), "peak_ratios.acceleration"),
        ("peak_ratios a list", _put(("peak_ratios",), [1, 2]), "peak_ratios"),
        ("violations of numbers", _put(("violations",), [1]), "violations[0]"),
        ("violations a string", _put(("violations",), "none"), "violations"),
        ("message a number", _put(("message",), 5), "message"),
        ("request a list", _put(("request",), []), "request"),
        ("request missing", _drop("request"), "request"),
        ("trajectory kind", _put(("trajectory", "kind"), "nurbs"), "trajectory.kind"),
        ("trajectory a string", _put(("trajectory",), "x"), "trajectory"),
        ("breaks of text", _put(("trajectory", "breaks"), ["a", "b"]), "trajectory.breaks"),
        ("breaks decreasing", _put(("trajectory", "breaks"), lambda v: v[::-1]), "trajectory.breaks"),
        ("coeffs empty", _put(("trajectory", "coeffs"), []), "trajectory"),
        ("pareto_front of numbers", _put(("pareto_front",), [1, 2]), "pareto_front[0]"),
        ("non_finite a list", _put(("non_finite",), [1]), "non_finite"),
        ("request.q_start of 5", _put(("request", "q_start"), lambda v: v[:5]), "request.q_start"),
        ("request.alpha 7", _put(("request", "alpha"), 7), "request"),
        ("request.profile unknown", _put(("request", "profile"), "cubic"), "request"),
    ]  # fmt: skip
    # issue 32: edits that keep the file well formed but make it disagree with itself
    edits += [
        ("coefficients x3 (ends off q_start)", _put(("trajectory", "coeffs"), lambda v: _scaled(v, 3.0)), "trajectory.coeffs"),
        ("coefficients x1e308", _put(("trajectory", "coeffs"), lambda v: _scaled(v, 1e308)), "trajectory.coeffs"),
        ("breaks x0.3 (stops short of q_goal)", _put(("trajectory", "breaks"), lambda v: _scaled(v, 0.3)), "trajectory"),
        ("breaks from 1 s", _put(("trajectory", "breaks"), lambda v: [b + 1.0 for b in v]), "trajectory.breaks"),
        ("request.q_goal moved 0.1 rad", _put(("request", "q_goal"), lambda v: [v[0] + 0.1, *v[1:]]), "request.q_goal"),
        ("request.q_start moved 0.1 rad", _put(("request", "q_start"), lambda v: [v[0] - 0.1, *v[1:]]), "request.q_start"),
        ("feasible with a listed violation", _put(("violations",), ["velocity of joint 1 exceeded at t = 1 s"]), "violations"),
        ("interrupted, verification.feasible true", _put(("status",), "interrupted"), "feasible"),
        ("infeasible but verified feasible", lambda r: r.update(status="infeasible", feasible=False), "verification.feasible"),
        ("feasible with a negative clearance", _put(("min_clearance_m",), -0.01), "min_clearance_m"),
        ("execution_time_s doubled", _put(("execution_time_s",), lambda v: 2 * v), "execution_time_s"),
        ("segment_times_s halved", _put(("segment_times_s",), lambda v: [x / 2 for x in v]), "segment_times_s"),
        ("segment_times_s split in two", _put(("segment_times_s",), lambda v: [v[0] / 2, v[0] / 2]), "segment_times_s"),
        ("a via-point in a quintic", _put(("via_points_q",), [[0.1] * 6]), "via_points_q"),
        ("a via_points_xyz point without its via-point", _put(("via_points_xyz",), [[0.1, 0.2, 0.3]]), "via_points_xyz"),
        ("start renamed", _put(("start",), "M9"), "start"),
        ("goal renamed", _put(("goal",), "M1"), "goal"),
        ("cell renamed", _put(("cell",), "another cell"), "cell"),
        ("profile copy bspline", _put(("profile",), "bspline"), "profile"),
        ("alpha copy 0.9", _put(("alpha",), 0.9), "alpha"),
        ("lead_point copy tcp", _put(("lead_point",), "tcp"), "lead_point"),
        ("request with an extra key", _put(("request", "zz"), 1), "request.zz"),
        ("verification with an extra key", _put(("verification", "zz"), 1), "verification.zz"),
        ("trajectory with an extra key", _put(("trajectory", "zz"), 1), "trajectory.zz"),
        ("nested 100,000 deep", lambda r: json.dumps(r)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested"),
        ("a NaN coefficient", lambda r: json.dumps(r).replace('"coeffs": [[[', '"coeffs": [[[NaN, ', 1), "NaN"),
    ]  # fmt: skip
    cases = []
    for name, edit, where in edits:
        fmt = rng.choice(["csv", "ros", "rapid"])
        cases.append(Case(f"plan.json {name} ({fmt})", ["export", "{d}/p/plan.json", "--format", fmt, "--out", "{d}/x.out"], "error", names=["{d}/p/plan.json", where], plan_edit=edit))  # fmt: skip
    cases.append(Case("plan.json unedited (csv)", ["export", "{d}/p/plan.json", "--format", "csv", "--out", "{d}/x.csv"], "valid", plan_edit=lambda r: None))  # fmt: skip
    # an unknown key is refused since issue 32 (it was allowed, and unread)
    cases.append(Case("plan.json with an extra key (csv)", ["export", "{d}/p/plan.json", "--format", "csv", "--out", "{d}/x.csv"], "error", names=["{d}/p/plan.json", "batch_key"], plan_edit=_put(("batch_key",), "abc")))  # fmt: skip
    return cases


# ---------------------------------------------------------------- cache files


def cache_cases() -> list[Case]:
    """The demo cell's collision-cache file forged (valid CRCs) or spoilt: ``check`` gives
    the result of a sound file (the file is refused, with one warning, and rebuilt)."""
    from tests._forgeries import FORGERIES

    kinds = [*FORGERIES, "truncated file", "garbage file"]
    cases = [
        Case(f"cache {k}", ["check", "demo", "{d}/traj.csv"], "valid", cache_edit=k) for k in kinds
    ]
    # issue 32: a user's files named like the cache's models, in a folder capped at 0 MiB
    # (every model of its own but the one just stored is evicted): all left alone, named
    empty_npz = b"PK\x05\x06" + b"\0" * 18
    folders = {
        "a user's collision-*.npz (bytes)": {"collision-mine.npz": b"my data"},
        "a user's collision-*.npz (an empty zip)": {"collision-0123.npz": empty_npz},
        "a user's npz named like a model's hash": {"collision-" + "ab" * 20 + ".npz": _npy(np.arange(3.0))},
        "a symbolic link named like a model": {"collision-link.npz": _Link("../outside.npz")},
        "four foreign files": {f"collision-u{i}.npz": b"u" * (i + 1) for i in range(4)},
    }  # fmt: skip
    for name, files in folders.items():
        cases.append(Case(f"cache folder: {name}", ["check", "demo", "{d}/traj.csv"], "valid", cache_folder=files))  # fmt: skip
    return cases


# ------------------------------------------------------------------------------ running


def scan_cases(rng: random.Random) -> list[Case]:
    """``cloudtraj scan``'s cases (tests/cli/_fuzz_scan.py): scan files of every format and
    their mutations, --names values, hostile file names, --robot paths."""
    import tempfile

    from tests.cli._fuzz_scan import SCAN_BOUND_S
    from tests.cli._fuzz_scan import scan_cases as make

    with tempfile.TemporaryDirectory() as tmp:
        rows = make(rng, Path(tmp))
    return [
        Case(f"scan: {name}", args, expect, files=files, names=[n for n in names if n], loads=loads,
             bound_s=SCAN_BOUND_S)
        for name, files, args, expect, names, loads in rows
    ]  # fmt: skip


def all_cases() -> list[Case]:
    rng = random.Random(SEED)
    return (
        cell_cases(rng) + cloud_cases(rng) + cli_cases(rng) + multi_cases(rng)
        + twin_cases(rng) + plan_json_cases(rng) + cache_cases() + scan_cases(rng)
    )  # fmt: skip


CASES = all_cases()


def _traj_csv(cell: Any) -> str:
    """A short still trajectory at station M3, clear of every machine."""
    q = cell.station_q("M3")
    rows = [",".join(["t"] + [f"q{i + 1}" for i in range(6)])]
    for t in (0.0, 0.05):
        rows.append(",".join(f"{v!r}" for v in [t, *q.tolist()]))
    return "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def traj_text() -> str:
    from cloudtraj import Workcell

    return _traj_csv(Workcell.from_yaml(DEMO_YAML, validate=False))


def _write(d: Path, files: dict[str, Any], traj: str) -> None:
    (d / "traj.csv").write_text(traj)
    for name, content in files.items():
        p = d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, _Link):
            p.symlink_to(str(content))
        elif isinstance(content, _Yaml):
            p.write_text(_yaml_text(content.data))
        elif isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


def _listing(d: Path) -> dict[str, int]:
    return {str(p.relative_to(d)): p.lstat().st_mtime_ns for p in sorted(d.rglob("*"))}


def test_generator_is_large_seeded_and_classified():
    again = all_cases()
    assert [(c.name, c.args, c.expect) for c in again] == [
        (c.name, c.args, c.expect) for c in CASES
    ]
    n_err = sum(c.expect == "error" for c in CASES)
    n_ok = sum(c.expect == "valid" for c in CASES)
    assert n_err + n_ok == len(CASES) >= 1000  # 727 on f2bce0d, before issue 32
    for cmd in ("plan-cell", "cycle", "export", "check", "plan", "batch"):
        assert sum(c.args[0] == cmd for c in CASES) >= 20, cmd
    scans = [c for c in CASES if c.args[0] == "scan"]
    assert len(scans) >= 140 and sum(c.expect == "valid" for c in scans) >= 30
    assert all(c.loads for c in scans if c.expect == "valid")
    assert sum(c.cache_edit is not None for c in CASES) >= 20
    assert sum(c.plan_edit is not None for c in CASES) >= 80
    assert sum(c.cache_folder is not None for c in CASES) >= 5
    assert sum("--out" in c.names for c in CASES) >= 20
    assert len(SAMPLE) == 30
    assert n_ok >= 10  # the generator also makes mutations that are still valid
    print(f"fuzz cases: {len(CASES)} ({n_err} errors, {n_ok} valid)")


def _sample(cases: list[Case], n: int = 30) -> set[int]:
    """A representative sample of the cases for the default run: a few of every command
    and expectation (seeded), no cache forgery but one (each rebuilds the demo's model)."""
    rng = random.Random(SEED + 1)
    groups: dict[tuple[str, str, bool], list[int]] = {}
    for i, c in enumerate(cases):
        groups.setdefault((c.args[0], c.expect, c.cache_edit is not None), []).append(i)
    keys = sorted(groups)
    pick: set[int] = set()
    while len(pick) < n:
        for k in keys:
            left = [i for i in groups[k] if i not in pick]
            if left and len(pick) < n and (not k[2] or not any(cases[i].cache_edit for i in pick)):
                pick.add(rng.choice(left))
    return pick


SAMPLE = _sample(CASES)


@pytest.fixture(scope="module")
def plan_record(tmp_path_factory) -> tuple[dict[str, Any], str]:
    """A real (tiny) plan's plan.json record and trajectory.csv, feasible (M3 -> M4:
    export verifies it at 1 ms and takes it): the base of the edits."""
    from cloudtraj import PlanOptions, Workcell, plan

    d = tmp_path_factory.mktemp("fuzz-plan")
    opts = PlanOptions(pop_size=2, generations=1, refine_iterations=0)
    plan(Workcell.demo(), "M3", "M4", profile="quintic", options=opts, processes=1).save(d)
    return json.loads((d / "plan.json").read_text()), (d / "trajectory.csv").read_text()


@pytest.fixture(scope="module")
def demo_cache(tmp_path_factory) -> tuple[Path, str]:
    """The demo cell's collision-cache file (built once) and its key."""
    import os

    from cloudtraj import Workcell
    from cloudtraj.geometry import cache as mc

    d = tmp_path_factory.mktemp("fuzz-cache")
    old = os.environ.get("CLOUDTRAJ_CACHE_DIR")
    os.environ["CLOUDTRAJ_CACHE_DIR"] = str(d)
    try:
        c = Workcell.demo()
        c.collision_model  # noqa: B018 - builds and stores it
        a, kw = c._collision_inputs
        key = mc.model_key(*a, **kw)
    finally:
        if old is None:
            os.environ.pop("CLOUDTRAJ_CACHE_DIR")
        else:
            os.environ["CLOUDTRAJ_CACHE_DIR"] = old
    (f,) = sorted(d.glob("*.npz"))
    return f, key


def _prepare(
    case: Case, d: Path, request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Write the plan.json edit or the forged cache file a case runs on."""
    if case.plan_edit is not None:
        rec, csv = request.getfixturevalue("plan_record")
        rec = copy.deepcopy(rec)
        text = case.plan_edit(rec)  # the record edited in place, or the file's new text
        (d / "p").mkdir()
        (d / "p" / "plan.json").write_text(text if isinstance(text, str) else json.dumps(rec))
        (d / "p" / "trajectory.csv").write_text(csv)
    if case.cache_edit is not None:
        import shutil

        from tests._forgeries import FORGERIES, forge

        src, key = request.getfixturevalue("demo_cache")
        cdir = d.parent / (d.name + "-cache")
        cdir.mkdir()
        f = cdir / src.name
        shutil.copy(src, f)
        if case.cache_edit == "truncated file":
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 3])
        elif case.cache_edit == "garbage file":
            f.write_bytes(b"PK\x03\x04 not a model")
        else:
            forge(f, key, FORGERIES[case.cache_edit])
        monkeypatch.setenv("CLOUDTRAJ_CACHE_DIR", str(cdir))
        monkeypatch.setenv("CLOUDTRAJ_NO_CACHE", "0")
    if case.cache_folder is not None:
        cdir = _cache_folder(d)
        cdir.mkdir(parents=True)
        for name, content in case.cache_folder.items():
            if isinstance(content, _Link):
                (cdir / name).symlink_to(str(content))
            else:
                (cdir / name).write_bytes(content)
        (cdir / "../outside.npz").write_bytes(b"outside")
        monkeypatch.setenv("CLOUDTRAJ_CACHE_DIR", str(cdir))
        monkeypatch.setenv("CLOUDTRAJ_CACHE_MAX_MB", "0")
        monkeypatch.setenv("CLOUDTRAJ_NO_CACHE", "0")


def _cache_folder(d: Path) -> Path:
    """A case's collision-cache folder (beside its folder, so that the outputs stay apart)."""
    return d.parent / (d.name + "-cache") / "models"


class _Hang(BaseException):
    """A case past its bound (not an Exception: neither the CLI nor CliRunner catches it)."""


@contextlib.contextmanager
def _alarm(seconds: float | None) -> Iterator[None]:
    """Stop the block with _Hang after ``seconds`` (SIGALRM; the CLI handles only SIGINT
    and SIGTERM)."""
    if seconds is None:
        yield
        return

    def ring(signum: int, frame: Any) -> None:
        raise _Hang(f"no answer after {seconds:g} s")

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, marks=() if i in SAMPLE else pytest.mark.slow) for i, c in enumerate(CASES)],
    ids=[c.name for c in CASES],
)
def test_fuzz_case(case: Case, tmp_path: Path, traj_text: str, request, monkeypatch):
    d = tmp_path
    _write(d, case.files, traj_text)
    _prepare(case, d, request, monkeypatch)
    before = _listing(d)
    args = [a.replace("{d}", str(d)) for a in case.args]
    t0 = time.monotonic()
    with _alarm(case.bound_s):
        r = runner.invoke(app, args, catch_exceptions=True)
    took = time.monotonic() - t0
    out = r.output
    STATS["cases"] += 1
    if (
        "Traceback" in out
        or "internal error" in out
        or not (r.exception is None or isinstance(r.exception, SystemExit))
    ):
        STATS["tracebacks"] += 1
    elif took > CASE_BOUND_S:
        STATS["hangs"] += 1
    elif case.expect == "error" and r.exit_code == 0:
        STATS["silent acceptances"] += 1
    STATS["failures"] += 1  # taken back below when every assertion holds
    assert "Traceback" not in out, out
    assert "internal error" not in out, out
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert took < CASE_BOUND_S, f"took {took:.0f} s"
    if case.expect == "valid":
        assert r.exit_code == 0, out
        if case.loads is not None:
            from cloudtraj import Workcell

            Workcell.from_yaml(case.loads.replace("{d}", str(d)))  # no --allow-outside
            assert not [p for p in d.iterdir() if p.name.startswith(".")], "temporaries left"
        if case.cache_edit is not None:
            assert "ignored the collision cache file" in out, out
            assert "OK: every limit holds" in out, out
        if case.cache_folder is not None:
            cdir = _cache_folder(d)
            for name, content in case.cache_folder.items():
                f = cdir / name
                if isinstance(content, _Link):
                    assert f.is_symlink() and (f.parent / content).read_bytes() == b"outside"
                else:
                    assert f.read_bytes() == content, f"{name} changed or removed"
                assert name in " ".join(out.split()) or "more" in out, (name, out)
            assert "left alone" in out, out
            assert len(list(cdir.glob("collision-*.npz"))) == len(case.cache_folder) + 1, out
            assert "OK: every limit holds" in out, out
        STATS["failures"] -= 1
        return
    assert r.exit_code == 2, out
    lines = [ln for ln in out.splitlines() if ln.strip()]
    if not case.parser:
        assert len(lines) == 1, out
    for s in case.names:
        assert s.replace("{d}", str(d)) in out, (s, out)
    for s in case.absent:
        assert s not in out, (s, out)
    assert _listing(d) == before, "an error case wrote or changed files"
    STATS["failures"] -= 1


# ----------------------------------------------------------- the real console script


@pytest.mark.parametrize(
    "args",
    [
        ["plan", "demo", "--from", "M1", "--to", "M1"],
        ["plan", "demo", "--from", "M1", "--to", "M2", "--via", "500"],
        ["plan", "demo", "--from", "M1", "--to", "M2", "--via", "abc"],
        ["plan", "demo", "--from", "M1", "--to", "M2", "--out", "{d}/afile/sub"],
        ["export", "{d}/p/plan.json"],
        ["check", "{d}/cell.yaml", "{d}/t.csv"],
    ],
)
def test_console_script_one_line_no_traceback(args: list[str], tmp_path: Path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "plan.json").write_text("[1, 2, 3]")
    (tmp_path / "p" / "trajectory.csv").write_text("t,q1\n0,0\n1,1\n")
    d = copy.deepcopy(DEMO)
    d["tool"]["geometry"][1]["box"]["pose"]["xyz"] = [1e308, 0, 0]
    (tmp_path / "cell.yaml").write_text(_yaml_text(d))
    (tmp_path / "t.csv").write_text("t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n")
    before = _listing(tmp_path)
    r = subprocess.run(
        [sys.executable, "-m", "cloudtraj.cli", *[a.replace("{d}", str(tmp_path)) for a in args]],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert _listing(tmp_path) == before
