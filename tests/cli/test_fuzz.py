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

import copy
import json
import math
import random
import struct
import subprocess
import sys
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
    text = yaml.safe_dump(data, sort_keys=False)
    for s in (".nan", ".inf", "-.inf"):
        text = text.replace(f"'{s}'", s)
    return text


def _cell_case(name: str, data: Any, expect: str, names: list[str]) -> Case:
    return Case(
        name,
        ["check", "{d}/cell.yaml", "{d}/traj.csv"],
        expect,
        files={"cell.yaml": _yaml_text(data) if not isinstance(data, bytes) else data},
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
        ("stations",),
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
        (("stations",), []),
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
    good_csv = "t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n0.5,0.1,0.1,0.1,0.1,0.1,0.1\n1,0.2,0.2,0.2,0.2,0.2,0.2\n"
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


# ------------------------------------------------------------------------------ running


def all_cases() -> list[Case]:
    rng = random.Random(SEED)
    return cell_cases(rng) + cloud_cases(rng) + cli_cases(rng)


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
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)


def _listing(d: Path) -> dict[str, int]:
    return {str(p.relative_to(d)): p.stat().st_mtime_ns for p in sorted(d.rglob("*"))}


def test_generator_is_large_seeded_and_classified():
    again = all_cases()
    assert [(c.name, c.args, c.expect) for c in again] == [
        (c.name, c.args, c.expect) for c in CASES
    ]
    n_err = sum(c.expect == "error" for c in CASES)
    n_ok = sum(c.expect == "valid" for c in CASES)
    assert n_err + n_ok == len(CASES) >= 300
    assert n_ok >= 10  # the generator also makes mutations that are still valid
    print(f"fuzz cases: {len(CASES)} ({n_err} errors, {n_ok} valid)")


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fuzz_case(case: Case, tmp_path: Path, traj_text: str):
    d = tmp_path
    _write(d, case.files, traj_text)
    before = _listing(d)
    args = [a.replace("{d}", str(d)) for a in case.args]
    r = runner.invoke(app, args, catch_exceptions=True)
    out = r.output
    assert "Traceback" not in out, out
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    if case.expect == "valid":
        assert r.exit_code == 0, out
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
