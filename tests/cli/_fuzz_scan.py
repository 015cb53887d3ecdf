"""The fuzz cases of ``cloudtraj scan`` (issue 32, part 4), for tests/cli/test_fuzz.py.

Scan files of every format (PLY binary and ascii, little and big endian, PCD, XYZ/TXT/CSV,
NPY, E57, LAS 1.2 and 1.4, LAZ), each cut at its boundaries, with inflated and deflated
header counts, the wrong magic (empty, random bytes, text, another format), zero and one
point, NaN, inf and huge coordinates, duplicate properties and wrong types; ``--names``
values (YAML's special words, numbers, unicode, newlines, quotes, very long); hostile file
names; ``--robot`` paths. Every file is generated here, small: the valid scans are a 20 k
point synthetic scan of the demo cell (tests/scan/_synthetic.py) at 4 cm voxels, about a
second a case; the errors stop at the header or the read.

Each case is a ``(name, files, args, expect, names, loads)`` tuple that test_fuzz.py turns
into its ``Case``: ``error`` cases exit 2 with one line naming the file and the field;
``valid`` ones exit 0 and their cell file (``loads``) loads back with the cell loader.
"""

# ruff: noqa: E501 - the case tables read best one case a line

from __future__ import annotations

import functools
import io
import random
import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scan"))
import _synthetic as syn  # noqa: E402

BASE = ",".join(str(v) for v in syn.BASE_IN_SCAN)
Q = ",".join(f"{v:.6f}" for v in np.degrees(syn.Q_SCAN))
ROBOT_YAML = Path(__file__).resolve().parents[2] / "src/cloudtraj/robot/data/irb6640.yaml"
#: a scan case taking longer than this (s) is a hang (the valid ones take about a second)
SCAN_BOUND_S = 30.0


@functools.lru_cache(maxsize=1)
def scene() -> np.ndarray:
    """(20000, 3) float, mm: the synthetic scan of the demo cell, in the scanner's frame."""
    return syn.make_scan(20_000, seed=4).points


SMALL = np.random.default_rng(32).uniform(-1000.0, 1000.0, (200, 3))  # mm


# ------------------------------------------------------------------------ the formats
def ply(pts: np.ndarray, fmt: str = "binary_little_endian", count: int | None = None,
        props: str = "float x\nproperty float y\nproperty float z", dtype: str = "<f4") -> bytes:  # fmt: skip
    n = len(pts) if count is None else count
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty {props}\nend_header\n").encode()
    if fmt == "ascii":
        return head + "".join(" ".join(f"{v:.9g}" for v in p) + "\n" for p in pts).encode()
    return head + np.ascontiguousarray(pts, dtype=dtype).tobytes()


def pcd(pts: np.ndarray, data: str = "binary", points: int | None = None,
        fields: str = "x y z", types: str = "F F F") -> bytes:  # fmt: skip
    n = len(pts)
    k = len(fields.split())
    head = (
        f"VERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * k)}\nTYPE {types}\n"
        f"COUNT {' '.join(['1'] * k)}\nWIDTH {n if points is None else points}\nHEIGHT 1\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n if points is None else points}\nDATA {data}\n"
    ).encode()
    if data == "ascii":
        return head + "".join(" ".join(f"{v:.9g}" for v in p) + "\n" for p in pts).encode()
    return head + np.ascontiguousarray(pts, dtype="<f4").tobytes()


def text(pts: np.ndarray, sep: str = " ", header: str = "") -> bytes:
    return (header + "".join(sep.join(f"{v:.9g}" for v in p) + "\n" for p in pts)).encode()


def npy(arr: Any) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=isinstance(arr, np.ndarray) and arr.dtype == object)
    return buf.getvalue()


def e57(pts: np.ndarray, tmp: Path) -> bytes:
    import pye57

    p = tmp / "f.e57"
    e = pye57.E57(str(p), mode="w")
    e.write_scan_raw({"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2]})
    e.close()
    return p.read_bytes()


def las(pts: np.ndarray, tmp: Path, suffix: str = ".las", version: str = "1.2") -> bytes:
    import laspy

    h = laspy.LasHeader(point_format=3 if version == "1.2" else 6, version=version)
    h.scales = np.array([1e-3] * 3)
    h.offsets = np.zeros(3)
    d = laspy.LasData(h)
    d.x, d.y, d.z = pts[:, 0], pts[:, 1], pts[:, 2]
    p = tmp / f"f{suffix}"
    d.write(p)
    return p.read_bytes()


def _patched(data: bytes, fmt: str, at: int, value: Any) -> bytes:
    b = bytearray(data)
    struct.pack_into(fmt, b, at, value)
    return bytes(b)


# -------------------------------------------------------------------------- the cases
def _scan_args(fname: str, *extra: str) -> list[str]:
    return ["scan", f"{{d}}/{fname}", "--scale", "0.001", "--base", BASE, "--scan-q-deg", Q,
            "--voxel", "0.04", "--out", "{d}/out", *extra]  # fmt: skip


def scan_cases(rng: random.Random, tmp: Path) -> list[tuple[Any, ...]]:
    """Every scan case: (name, files, args, expect, names, loads)."""
    out: list[tuple[Any, ...]] = []

    def err(name: str, fname: str, content: bytes, *needles: str, extra: tuple = ()) -> None:
        out.append((name, {fname: content}, _scan_args(fname, *extra), "error",
                    [f"{{d}}/{fname}", *needles], None))  # fmt: skip

    def ok(name: str, files: dict[str, Any], fname: str, *extra: str, out_dir: str = "out") -> None:
        args = _scan_args(fname, *extra)
        args[args.index("{d}/out")] = f"{{d}}/{out_dir}"
        out.append((name, files, args, "valid", [], f"{{d}}/{out_dir}/cell.yaml"))

    big = scene()
    s = SMALL
    good = {
        "scan.ply": ply(big), "scan.pcd": pcd(big), "scan.xyz": text(big),
        "scan.csv": text(big, ",", "x,y,z\n"), "scan.npy": npy(big), "scan.e57": e57(big, tmp),
        "scan.las": las(big, tmp), "scan.laz": las(big, tmp, ".laz"),
    }  # fmt: skip
    small = {
        ".ply": ply(s), ".pcd": pcd(s), ".xyz": text(s), ".npy": npy(s), ".e57": e57(s, tmp),
        ".las": las(s, tmp), ".laz": las(s, tmp, ".laz"),
    }  # fmt: skip

    # every format intact, and its variants (big-endian, ascii, float64, Fortran order, 1.4)
    for fname, content in good.items():
        ok(f"scan {fname} intact", {fname: content}, fname)
    for name, fname, content in [
        ("ply big-endian", "v.ply", ply(big, "binary_big_endian", dtype=">f4")),
        ("ply ascii", "v.ply", ply(big, "ascii")),
        ("ply doubles", "v.ply", ply(big, props="double x\nproperty double y\nproperty double z", dtype="<f8")),
        ("pcd ascii", "v.pcd", pcd(big, "ascii")),
        ("txt tab separated", "v.txt", text(big, "\t")),
        ("npy big-endian", "v.npy", npy(big.astype(">f8"))),
        ("npy float32", "v.npy", npy(big.astype("<f4"))),
        ("npy Fortran order", "v.npy", npy(np.asfortranarray(big))),
        ("las 1.4", "v.las", las(big, tmp, ".las", "1.4")),
    ]:  # fmt: skip
        ok(f"scan {name}", {fname: content}, fname)

    # the wrong magic: empty, random bytes, text, another format, under every suffix
    suffixes = [".ply", ".pcd", ".xyz", ".txt", ".csv", ".npy", ".e57", ".las", ".laz"]
    for suf in suffixes:
        fname = f"scan{suf}"
        err(f"scan{suf} empty", fname, b"", "empty")
        err(
            f"scan{suf} random bytes",
            fname,
            bytes(rng.randrange(256) for _ in range(600)),
            "is not",
        )
        if suf not in (".xyz", ".txt", ".csv"):
            err(
                f"scan{suf} text",
                fname,
                b"just some words, not points\n" * 22,
                "is not",
                "holds text",
            )
        others = [
            k for k in small if k != suf and not (suf in (".xyz", ".txt", ".csv") and k == ".xyz")
        ]
        for other in rng.sample(others, 3):
            err(f"scan{suf} holding a {other} file", fname, small[other], "is not")
    err("scan.las text starting LASF", "scan.las", b"LASF " + b"x" * 595, "version")

    # LAS: cut at every boundary, counts inflated and deflated, bad header fields
    for ver in ("1.2", "1.4"):
        data = las(s, tmp, ".las", ver)
        off = struct.unpack_from("<I", data, 96)[0]
        rec = struct.unpack_from("<H", data, 105)[0]
        hsize = struct.unpack_from("<H", data, 94)[0]
        cuts = {"in the header": 100, "at the header's end": hsize, "at the points": off,
                "after 1 record": off + rec, "after 199 records": off + 199 * rec,
                "mid-record": off + 50 * rec + rec // 2, "1 byte short": len(data) - 1}  # fmt: skip
        for what, at in cuts.items():
            err(
                f"las {ver} cut {what}",
                "scan.las",
                data[:at],
                *(("point_count",) if at >= off else ()),
            )
        at, fmt = (247, "<Q") if ver == "1.4" else (107, "<I")
        legacy = (lambda d: _patched(d, "<I", 107, 0)) if ver == "1.4" else (lambda d: d)
        huge = 10**12 if ver == "1.4" else 2**32 - 1
        for n, word in (
            (400, "inflated"),
            (huge, "inflated"),
            (199, "deflated"),
            (1, "deflated"),
            (0, "no points"),
        ):
            err(
                f"las {ver} count {n}",
                "scan.las",
                legacy(_patched(data, fmt, at, n)),
                "point_count",
                word,
            )
        err(f"las {ver} data padded", "scan.las", data + b"\0" * 7, "point_count", "7 bytes")
    data = small[".las"]
    for name, patch, field in [
        ("version 2.0", ("<B", 24, 2), "version"), ("point format 42", ("<B", 104, 42), "point_format"),
        ("record length 3", ("<H", 105, 3), "point_data_record_length"),
        ("a billion VLRs", ("<I", 100, 10**9), "number_of_vlrs"),
        ("points past the end", ("<I", 96, 10**8), "offset_to_point_data"),
        ("header size 4", ("<H", 94, 4), "header_size"), ("scale 0", ("<d", 131, 0.0), "scales"),
        ("scale NaN", ("<d", 139, float("nan")), "scales"),
        ("offset inf", ("<d", 163, float("inf")), "scales"),
    ]:  # fmt: skip
        err(f"las {name}", "scan.las", _patched(data, *patch), field)
    # LAZ: cut, counts inflated and deflated (its chunk table)
    lz = las(np.tile(s, (300, 1)) + np.arange(60_000)[:, None] * 1e-3, tmp, ".laz")  # 2 chunks
    for what, at in {
        "at half": len(lz) // 2,
        "in the header": 120,
        "3 bytes short": len(lz) - 3,
    }.items():
        err(f"laz cut {what}", "scan.laz", lz[:at], "point_count" if at > 400 else "header")
    for n, word in (
        (120_000, "inflated"),
        (60_001, "point_count"),
        (40_000, "deflated"),
        (1, "deflated"),
    ):
        err(f"laz count {n}", "scan.laz", _patched(lz, "<I", 107, n), "point_count", word)

    # PLY: cut, counts, duplicates, wrong types, formats
    p = ply(s)
    hend = p.index(b"end_header\n") + len(b"end_header\n")
    for what, at in {"in the header": 30, "at end_header": hend, "after 1 vertex": hend + 12,
                     "mid-vertex": hend + 100 * 12 + 5, "1 byte short": len(p) - 1}.items():  # fmt: skip
        err(f"ply cut {what}", "scan.ply", p[:at], "vertex" if at >= hend else "")
    pa = ply(s, "ascii")
    err("ply ascii cut mid-row", "scan.ply", pa[: len(pa) - 15], "element vertex", "cut short")
    for n, word in ((400, "inflated"), (150, "deflated"), (0, "no vertices"), (-5, "no vertices")):
        err(f"ply count {n}", "scan.ply", ply(s, count=n), "vertex", word)
        err(f"ply ascii count {n}", "scan.ply", ply(s, "ascii", count=n), "")
    xs = np.concatenate([s, s[:, :1]], 1)
    err(
        "ply x twice",
        "scan.ply",
        ply(xs, props="float x\nproperty float y\nproperty float z\nproperty float x"),
        "vertex.property x",
        "twice",
    )
    err(
        "ply ascii x twice",
        "scan.ply",
        ply(xs, "ascii", props="float x\nproperty float y\nproperty float z\nproperty float x"),
        "vertex.property x",
        "twice",
    )
    err(
        "ply vertex element twice",
        "scan.ply",
        p.replace(b"end_header", b"element vertex 3\nproperty float x\nend_header"),
        "element vertex",
        "twice",
    )
    err(
        "ply property of type string",
        "scan.ply",
        ply(s, props="string x\nproperty float y\nproperty float z"),
        "PLY",
    )
    err("ply format binary_middle_endian", "scan.ply", ply(s, "binary_middle_endian"), "format")
    err("ply without z", "scan.ply", ply(s[:, :2], props="float x\nproperty float y"), "")
    err(
        "ply no end_header",
        "scan.ply",
        b"ply\nformat ascii 1.0\nelement vertex 3\n" + b"1 2 3\n" * 3,
        "end_header",
    )

    # PCD
    for data_kind in ("binary", "ascii"):
        c = pcd(s, data_kind)
        err(f"pcd {data_kind} cut", "scan.pcd", c[: len(c) - 30], "POINTS")
        err(f"pcd {data_kind} POINTS inflated", "scan.pcd", pcd(s, data_kind, points=400), "POINTS")
        err(f"pcd {data_kind} POINTS deflated", "scan.pcd", pcd(s, data_kind, points=100), "POINTS")
    err("pcd zero points", "scan.pcd", pcd(s[:0], "ascii"), "")
    err("pcd no x y z", "scan.pcd", pcd(s, fields="a b c"), "x, y, z")
    err(
        "pcd x twice",
        "scan.pcd",
        pcd(np.concatenate([s, s[:, :1]], 1), fields="x y z x", types="F F F F"),
        "",
    )

    # NPY: cut, counts, wrong types and shapes
    n_ = npy(s)
    for what, at in {"in the header": 40, "at the data": 128, "mid-data": 128 + 2000}.items():
        err(f"npy cut {what}", "scan.npy", n_[:at], "npy")
    err("npy shape deflated", "scan.npy", npy(s[:150]) + s[150:].tobytes(), "shape", "lost")
    err("npy shape inflated", "scan.npy", n_.replace(b"(200, 3)", b"(900, 3)"), "npy")
    for name, arr in [("strings", np.array([["a", "b", "c"]] * 5)), ("objects", np.array([[1, 2, 3]] * 4, dtype=object)),
                      ("complex", s.astype(complex)), ("shape (200, 2)", s[:, :2]), ("shape (200,)", s[:, 0]),
                      ("shape (0, 3)", s[:0]), ("structured", np.zeros(5, dtype=[("x", "f8"), ("y", "f8")]))]:  # fmt: skip
        err(f"npy of {name}", "scan.npy", npy(arr), "")

    # E57: cut at its boundaries, damaged pages, a forged length
    e = small[".e57"]
    for what, at in {
        "in the header": 30,
        "after the header": 48,
        "at half": len(e) // 2,
        "1 byte short": len(e) - 1,
    }.items():
        err(f"e57 cut {what}", "scan.e57", e[:at], "header" if at < 48 else "filePhysicalLength")
    for k in rng.sample(range(48, len(e)), 3):
        b = bytearray(e)
        b[k] ^= 0x5A
        err(f"e57 byte {k} damaged", "scan.e57", bytes(b), "E57")
    err("e57 page size 7", "scan.e57", _patched(e, "<Q", 40, 7), "pageSize")

    # text: cut mid-line, words, one column
    t = text(s)
    err("xyz cut mid-row", "scan.xyz", t[: len(t) - 12], "")
    err("xyz with words", "scan.xyz", b"1 2 3\n4 five 6\n" * 20, "")
    err("csv header only", "scan.csv", b"x,y,z\n", "empty")

    # zero and one point, NaN, inf, huge coordinates
    one = big[:1]
    for fname, content in (
        ("one.npy", npy(one)),
        ("one.ply", ply(one)),
        ("one.las", las(one, tmp)),
    ):
        # one point is too few for a cell (at least 1,000): refused naming the file
        out.append(
            (
                f"scan {fname}: one point",
                {fname: content},
                _scan_args(fname),
                "error",
                [fname, "holds 1 points: too few for a cell"],
                None,
            )
        )
    err("las zero points", "scan.las", las(s[:0], tmp), "point_count")
    for what, val in (("NaN", np.nan), ("inf", np.inf), ("-inf", -np.inf)):
        b = big.copy()
        b[77, 1] = val
        err(f"npy with {what} at 77", "scan.npy", npy(b), "points[77]", "finite")
        err(f"ply with {what} at 77", "scan.ply", ply(b), "points[77]", "finite")
    b = big.copy()
    b[77, 1] = np.nan
    err("xyz with NaN", "scan.xyz", text(b), "NaN")
    err("pcd with NaN", "scan.pcd", pcd(b), "NaN")
    for what, val, needle in (("1e5 m", 1e8, "points[123]"), ("1e300", 1e300, "points[123]"),
                              ("1e4 m", 1e7, "point 123"), ("float32 max", 3.4e38, "points[123]")):  # fmt: skip
        b = big.copy()
        b[123] = [val, 0.0, 0.0]
        err(f"npy point at {what}", "scan.npy", npy(b), needle)
    b = big.copy()
    b[123] = [1e8, 0.0, 0.0]
    err("ply point at 1e5 m", "scan.ply", ply(b), "points[123]", "41,943")

    # --names values
    specials = ["true", "false", "null", "yes", "no", "on", "off", "-", "5", "010", "0x1f",
                "1e3", ".inf", ".nan", "NULL", "True", "..", "_", "a" * 64]  # fmt: skip
    for v in specials:
        quoted = f"'{v}'" if v == "-" else v
        ok(f"names M1: {v}", {"scan.npy": good["scan.npy"], "names.yaml": f"M1: {quoted}\n"},
           "scan.npy", "--names", "{d}/names.yaml")  # fmt: skip
    for name, content, needle in [
        ("unicode", "M1: prëss\n", "M1"), ("a newline", 'M1: "a\\nb"\n', "M1"),
        ("quotes", "M1: \"it's\"\n", "M1"), ("65 characters", f"M1: {'a' * 65}\n", "M1"),
        ("10,000 characters", f"M1: {'a' * 10_000}\n", "M1"), ("empty", "M1:\n", "M1"),
        ("a list", "M1: [a, b]\n", "M1"), ("a mapping", "M1: {a: b}\n", "M1"),
        ("an unknown object", "M99: x\n", "M99"), ("an object twice", "M1: a\nM1: b\n", "twice"),
        ("two objects one name", "M1: x\nM2: x\n", "two objects"),
        ("a key with a newline", '"M1\\nM2": x\n', "M1\\nM2"), ("not YAML", "M1: [unclosed\n", "YAML"),
        ("a list file", "- M1\n", "mapping"), ("binary", "\x00\x01\x02", ""),
        ("slash", "M1: a/b\n", "M1"), ("space", "M1: a b\n", "M1"),
    ]:  # fmt: skip
        out.append((f"names {name}", {"scan.npy": good["scan.npy"], "names.yaml": content},
                    _scan_args("scan.npy", "--names", "{d}/names.yaml"), "error",
                    ["{d}/names.yaml", needle], None))  # fmt: skip

    # hostile file names, of the scan and of --out
    for fname in ["a\nmachines: []\nb.npy", "tab\tcr\r.npy", "quote'double\".npy", "# hash: colon.npy",
                  "ünïcødé 扫描.npy", "{flow}, [list] &a *b !t %.npy", "-dash.npy", "\u2028sep\x85.npy",
                  "x" * 240 + ".npy"]:  # fmt: skip
        ok(f"scan file named {fname[:30]!r}", {fname: good["scan.npy"]}, fname)
    ok("--out named with a newline", {"scan.npy": good["scan.npy"]}, "scan.npy", out_dir="o\nut: x")

    # --robot paths
    robot = ROBOT_YAML.read_bytes()
    ok("--robot outside the cell folder", {"scan.npy": good["scan.npy"], "robots/r.yaml": robot},
       "scan.npy", "--robot", "{d}/robots/r.yaml")  # fmt: skip
    ok("--robot named with a newline", {"scan.npy": good["scan.npy"], "r\nx.yaml": robot},
       "scan.npy", "--robot", "{d}/r\nx.yaml")  # fmt: skip
    ok("--robot irb6640-235", {"scan.npy": good["scan.npy"]}, "scan.npy", "--robot", "irb6640-235")
    for name, files, arg, needle in [
        ("missing", {}, "{d}/none.yaml", "{d}/none.yaml"),
        ("a folder", {"rdir/x": b"x"}, "{d}/rdir", "{d}/rdir"),
        ("a scan file", {}, "{d}/scan.npy", "{d}/scan.npy"),
        ("text", {"r.yaml": b"not: [a robot\n"}, "{d}/r.yaml", "{d}/r.yaml"),
        ("with an unknown key", {"r.yaml": robot.replace(b"limits:", b"limitz:")}, "{d}/r.yaml", "limit"),
    ]:  # fmt: skip
        out.append((f"--robot {name}", {"scan.npy": good["scan.npy"], **files},
                    _scan_args("scan.npy", "--robot", arg), "error", [needle], None))  # fmt: skip
    return out
