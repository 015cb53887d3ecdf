"""cloudtraj.scan: a synthetic scan of the demo cell (tests/scan/_synthetic.py, with the
truth of every point) segmented into its machines; every reader against the same points;
the exact single linkage against scipy's; the written cell loads, checks and asks for
stations; bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _synthetic as syn  # noqa: E402

from cloudtraj import Workcell  # noqa: E402
from cloudtraj.errors import InputError  # noqa: E402
from cloudtraj.scan import ScanOptions, read_voxels, segment  # noqa: E402
from cloudtraj.scan import read as scan_read  # noqa: E402
from cloudtraj.scan.pipeline import scan_to_cell  # noqa: E402
from cloudtraj.scan.read import read_points_in  # noqa: E402
from cloudtraj.scan.segment import FLOOR, ROBOT, _gap_clusters  # noqa: E402
from cloudtraj.workcell.cell import pose_matrix  # noqa: E402

BASE = ",".join(str(v) for v in syn.BASE_IN_SCAN)
Q_DEG = np.degrees(syn.Q_SCAN)


def _iou(a_lo, a_hi, b_lo, b_hi) -> float:
    inter = np.prod(np.maximum(np.minimum(a_hi, b_hi) - np.maximum(a_lo, b_lo), 0))
    return float(inter / (np.prod(a_hi - a_lo) + np.prod(b_hi - b_lo) - inter))


def evaluate(scan: syn.SyntheticScan, seg) -> dict:
    """The issue's figures for a segmentation of a synthetic scan."""
    # the points as the file holds them (float32 mm), in the cell frame
    pts32 = scan.points.astype(np.float32).astype(np.float64)
    T = np.linalg.inv(pose_matrix(syn.BASE_IN_SCAN[:3], syn.BASE_IN_SCAN[3:]))
    P = (pts32 * scan.unit) @ T[:3, :3].T + T[:3, 3]
    fate = seg.fate(P)
    out: dict = {
        "floor_removed": float(np.mean(fate[scan.labels == syn.FLOOR] < 0)),
        "robot_removed": float(np.mean(fate[scan.labels == syn.ROBOT] < 0)),
        "machines": {},
    }
    for i, name in enumerate(scan.names):
        f = fate[scan.labels == syn.MACHINE0 + i]
        objs = np.unique(f[f >= 0])
        best = int(np.bincount(f[f >= 0]).argmax())
        o = seg.objects[best]
        box = scan.machine_boxes[i]
        out["machines"][name] = {
            "removed": int(np.sum(f < 0)),
            "objects": len(objs),
            "iou": _iou(box[0], box[1], o.lo, o.hi),
            "object": o.name,
        }
    keys = [(syn.FENCE_A, "fence_a"), (syn.FENCE_B, "fence_b"), (syn.TRAY, "tray")]
    keys += [(syn.FENCE_C, "fence_c"), (syn.WALL, "wall")]
    for lab, key in keys:
        f = fate[scan.labels == lab]
        if len(f):
            out[key] = {
                "kept": float(np.mean(f >= 0)),
                "objects": {seg.objects[j].name for j in np.unique(f[f >= 0])},
            }
    return out


def check_targets(scan: syn.SyntheticScan, seg, ev: dict) -> None:
    """The issue's targets: every machine one object of its own with IoU >= 0.9 and none
    of its points removed, floor >= 99.5 % and robot >= 99.9 % removed, every fence, wall
    and the tray kept (99 %) in one object of its own (a wall or fence object for the
    fences and walls), every object of a machine's points holding no other's."""
    assert ev["floor_removed"] >= 0.995, ev["floor_removed"]
    assert ev["robot_removed"] >= 0.999, ev["robot_removed"]
    names = set()
    for name, m in ev["machines"].items():
        assert m["objects"] == 1 and m["iou"] >= 0.9 and m["removed"] == 0, (name, m)
        names.add(m["object"])
    assert len(names) == 4  # four different objects
    others = set()
    present = [k for k in ("fence_a", "fence_b", "tray", "fence_c", "wall") if k in ev]
    for key in present:
        k = ev[key]
        assert k["kept"] >= 0.99 and len(k["objects"]) == 1, (key, k)
        (obj,) = k["objects"]
        if key != "tray":
            assert obj.startswith("wall_" if key == "wall" else "fence_"), (key, obj)
        others.add(obj)
    assert len(others) == len(present) and not others & names  # each its own object


@pytest.fixture(scope="module")
def demo() -> Workcell:
    return Workcell.demo()


@pytest.fixture(scope="module")
def small_scan() -> syn.SyntheticScan:
    return syn.make_scan(2_000_000, seed=3)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A small scan (400 k points, mm) for the file, CLI and bad-input tests."""
    p = tmp_path_factory.mktemp("tiny") / "tiny.ply"
    syn.write_ply(p, syn.make_scan(400_000, seed=4).points)
    return p


TINY = ScanOptions(voxel=0.04)


@pytest.fixture(scope="module")
def small_seg(small_scan, demo, tmp_path_factory):
    p = tmp_path_factory.mktemp("scan") / "scan.ply"
    syn.write_ply(p, small_scan.points)
    T = np.linalg.inv(pose_matrix(syn.BASE_IN_SCAN[:3], syn.BASE_IN_SCAN[3:]))
    grid = read_voxels([p], 0.02, scale=0.001, transform=T)
    seg = segment(
        grid, robot=demo.robot, q_scan=syn.Q_SCAN, tool_points=demo.tool.cloud.points,
        tool_covering=demo.tool.covering[0], options=ScanOptions(voxel=0.02),
        points=lambda v, plane, h: read_points_in(
            [p], grid, v, scale=0.001, transform=T, below=(plane, h)
        ),
    )  # fmt: skip
    return seg, p


@pytest.mark.slow
def test_a_fence_5_cm_behind_a_machine_and_a_wall_10_cm_beside_another_stay_apart(demo, tmp_path):
    """The close scan (a fence 5 cm behind M3, a wall 10 cm beside M1; 2 M points, 2 cm
    voxels): each machine its own object, the fence a fence and the wall a wall, the floor
    removed point by point without a machine point (against the truth of every point)."""
    scan = syn.make_scan(2_000_000, seed=5, close=True)
    p = tmp_path / "close.ply"
    syn.write_ply(p, scan.points)
    rep = scan_to_cell(
        [p], tmp_path / "cell", scale=0.001, base=syn.BASE_IN_SCAN, q_scan_deg=Q_DEG,
        options=ScanOptions(voxel=0.02),
    )  # fmt: skip
    seg = rep.segmentation
    ev = evaluate(scan, seg)
    check_targets(scan, seg, ev)
    assert ev["machines"]["M3"]["iou"] >= 0.9 and ev["machines"]["M1"]["iou"] >= 0.9
    walls = sorted(o.name for o in seg.objects if o.is_wall)
    assert walls == ["fence_1", "fence_2", "fence_3", "wall_1"], walls
    # the floor rule, point by point: within the noise of the plane and no machine's foot
    fp = seg.floor_points
    assert fp is not None and 0.0015 <= fp.sigma <= 0.0025  # the scan's 2 mm noise
    _accounted(seg)
    text = rep.cell_file.read_text()
    assert "  - name: wall_1\n" in text and "  - name: fence_3\n" in text


def _accounted(seg) -> None:
    """Every point is accounted for: removed by a step or in an object, once."""
    kinds = {FLOOR, ROBOT, -3}
    assert np.all((seg.labels >= 0) | np.isin(seg.labels, list(kinds)))
    assert sum(s.points for s in seg.steps) + sum(o.n_points for o in seg.objects) == (
        seg.grid.n_points
    )


def ev_keys(ev: dict) -> list[str]:
    """The names of the objects holding the fences, walls and the tray."""
    return [n for k in ("fence_a", "fence_b", "tray", "fence_c", "wall") if k in ev
            for n in ev[k]["objects"]]  # fmt: skip


def test_synthetic_scan_gives_each_machine_as_one_object(small_scan, small_seg):
    """2 M points at 2 cm voxels (the 5 M point, 1.5 cm case is the slow test below)."""
    seg, _ = small_seg
    ev = evaluate(small_scan, seg)
    check_targets(small_scan, seg, ev)
    # the fences, the tray and the machines are seven different objects
    assert len(set(ev_keys(ev)) | {m["object"] for m in ev["machines"].values()}) == 7
    _accounted(seg)


@pytest.mark.slow
def test_five_million_point_scan_in_millimetres_meets_the_targets(tmp_path, demo):
    scan = syn.make_scan(5_000_000)
    p = tmp_path / "scan.ply"
    syn.write_ply(p, scan.points)
    rep = scan_to_cell([p], tmp_path / "cell", scale=0.001, base=syn.BASE_IN_SCAN, q_scan_deg=Q_DEG)
    ev = evaluate(scan, rep.segmentation)
    check_targets(scan, rep.segmentation, ev)


def test_single_linkage_is_exact_against_scipy():
    from scipy.cluster.hierarchy import fcluster, linkage

    rng = np.random.default_rng(5)
    for trial in range(6):
        # clumps of points on a 1 cm voxel grid, some within the gap of each other
        centres = rng.uniform(0, 1.0, (8, 3))
        pts = np.concatenate([c + rng.normal(0, 0.02, (40, 3)) for c in centres])
        ijk = np.floor(pts / 0.01).astype(np.int64)
        gap = 0.05 + 0.02 * trial
        ours = _gap_clusters(pts, ijk, gap)
        ref = fcluster(linkage(pts, "single"), t=gap, criterion="distance")
        # the same partition (labels differ)
        pairs = {(a, b) for a, b in zip(ours, ref, strict=True)}
        assert len(pairs) == len(set(ours)) == len(set(ref)), trial


def _same_grid(a, b, atol: float = 1e-9) -> None:
    np.testing.assert_array_equal(a.keys, b.keys)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_allclose(a.centroids, b.centroids, rtol=0, atol=atol)


def test_every_format_and_chunking_give_the_same_voxels(tmp_path, monkeypatch):
    import laspy
    import pye57

    rng = np.random.default_rng(2)
    pts = rng.uniform(-1.0, 1.0, (5000, 3))
    np.save(tmp_path / "s.npy", pts)
    np.savetxt(tmp_path / "s.xyz", pts)
    syn.write_ply(tmp_path / "s.ply", pts)  # float32
    e = pye57.E57(str(tmp_path / "s.e57"), mode="w")
    e.write_scan_raw({"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2]})
    e.close()
    for suffix in (".las", ".laz"):
        h = laspy.LasHeader(point_format=3, version="1.2")
        h.scales = np.array([1e-6] * 3)
        h.offsets = np.zeros(3)
        las = laspy.LasData(h)
        las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
        las.write(tmp_path / f"s{suffix}")
    ref = read_voxels([tmp_path / "s.npy"], 0.1)
    assert ref.n_points == 5000 and ref.counts.sum() == 5000
    # E57 stores float32 here, LAS integers at 1 µm
    for name, atol in (("s.xyz", 1e-9), ("s.e57", 1e-7), ("s.las", 1e-6), ("s.laz", 1e-6)):
        _same_grid(read_voxels([tmp_path / name], 0.1), ref, atol)
    # float32 PLY: the same voxels where no point is within float32 rounding of a face
    ply = read_voxels([tmp_path / "s.ply"], 0.1)
    assert abs(len(ply.keys) - len(ref.keys)) <= 2 and ply.n_points == 5000
    # chunked reading gives the same grid as reading whole
    monkeypatch.setattr(scan_read, "CHUNK_POINTS", 777)
    _same_grid(read_voxels([tmp_path / "s.npy"], 0.1), ref)
    _same_grid(read_voxels([tmp_path / "s.las"], 0.1), ref, 1e-6)
    # every scan point lies within sqrt(3)/2 voxel of its voxel's centre
    c = ref.centres()[ref.index_of(pts)]
    assert np.linalg.norm(pts - c, axis=1).max() <= np.sqrt(3) / 2 * 0.1 + 1e-12


def test_written_cell_loads_checks_and_asks_for_stations(tiny, tmp_path):
    rep = scan_to_cell(
        [tiny], tmp_path / "cell", scale=0.001, base=syn.BASE_IN_SCAN, q_scan_deg=Q_DEG,
        options=TINY,
    )  # fmt: skip
    text = rep.cell_file.read_text()
    assert "# M1:" in text and "stations: []" in text
    cell = Workcell.from_yaml(rep.cell_file)
    assert [m.name for m in cell.machines] == [o.name for o in rep.segmentation.objects]
    assert cell.stations == {}
    r = cell.check(cell.home()[None])
    assert r.clearance_m.shape == (1,)
    from cloudtraj import plan

    with pytest.raises(InputError, match="no stations yet"):
        plan(cell, "M1", "M2")
    html = (tmp_path / "cell" / "preview.html").read_text()
    for o in rep.segmentation.objects:
        assert f">{o.name}<" in html  # in the objects table
    from cloudtraj.scan.preview import MAX_PREVIEW_POINTS, unpack_figure

    fig = unpack_figure(html)
    traces = {d["name"]: d for d in fig["data"]}
    assert {"floor", "robot at scan pose"} | {o.name for o in rep.segmentation.objects} <= set(
        traces
    )
    drawn = sum(len(d["x"]) for d in fig["data"] if d["mode"] == "markers")
    assert drawn <= MAX_PREVIEW_POINTS + 300 * len(traces)
    # every point drawn is one of the trace's voxel centres (thinned, not moved: mm rounding)
    c = rep.segmentation.grid.centres()
    o = rep.segmentation.objects[0]
    t = traces[o.name]
    xyz = np.column_stack([t["x"], t["y"], t["z"]])
    from scipy.spatial import cKDTree

    assert cKDTree(c[o.voxels]).query(xyz)[0].max() <= 0.0009
    # the legend at the top left, clear of plotly's toolbar (top right)
    assert fig["layout"]["legend"]["x"] == 0.0 and fig["layout"]["legend"]["xanchor"] == "left"
    assert "DecompressionStream" in html and len(html) < 3_000_000


def test_names_file_renames_and_refuses_mistakes(tiny, tmp_path):
    p = tiny
    kw = {"scale": 0.001, "base": syn.BASE_IN_SCAN, "q_scan_deg": Q_DEG, "options": TINY}
    names = tmp_path / "names.yaml"
    names.write_text("M1: fence_back\nM3: shooter\n")
    rep = scan_to_cell([p], tmp_path / "a", names_file=str(names), **kw)
    got = [o.name for o in rep.segmentation.objects]
    assert got[0] == "fence_back" and got[2] == "shooter"
    assert (tmp_path / "a" / "objects" / "shooter.ply").is_file()
    for text, match in (
        ("M1: a\nM1: b\n", "twice"),
        ("M99: a\n", "does not have"),
        ("M1: M2\n", "two objects would be named"),
        ("M1: '</script>'\n", "a name is"),
        ("- M1\n", "mapping"),
    ):
        names.write_text(text)
        with pytest.raises(InputError, match=match):
            scan_to_cell([p], tmp_path / "b", names_file=str(names), **kw)
        assert not (tmp_path / "b").exists()  # nothing written


def test_bad_scans_get_one_clear_error(tmp_path, tiny):
    p = tiny
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    trunc = tmp_path / "trunc.ply"
    trunc.write_bytes(p.read_bytes()[:5000])
    kw = {"base": syn.BASE_IN_SCAN, "q_scan_deg": Q_DEG, "options": TINY}
    cases = [
        ([empty], {"scale": 0.001}, "empty"),
        ([trunc], {"scale": 0.001}, "truncated"),
        ([p], {"scale": 1.0}, "looks like millimetres"),
        ([p], {"scale": 0.001, "base": (40.0, 0, 0, 0, 0, 0)}, "outside the scan"),
        ([p], {"scale": 0.001, "max_bytes": 10**6}, "over the bound"),
        ([tmp_path / "nope.ply"], {"scale": 0.001}, "not found"),
        ([tmp_path / "s.dxf"], {"scale": 0.001}, "unknown scan suffix"),
        ([p], {"scale": 0.001, "q_scan_deg": [0, 0, 0, 0, 200, 0]}, "outside its range"),
    ]
    (tmp_path / "s.dxf").write_text("x")
    for files, extra, match in cases:
        with pytest.raises(InputError, match=match):
            scan_to_cell(files, tmp_path / "out", **{**kw, **extra})
        assert not (tmp_path / "out").exists(), match
    # no floor: a scan of the inside of a round tank, walls only
    rng = np.random.default_rng(0)
    th, z = rng.uniform(0, 2 * np.pi, 20000), rng.uniform(0.5, 2.0, 20000)
    np.save(tmp_path / "air.npy", np.stack([np.cos(th), np.sin(th), z], 1))
    with pytest.raises(InputError, match="no floor plane found.*--floor-z"):
        scan_to_cell([tmp_path / "air.npy"], tmp_path / "out", options=TINY)


def test_cli_scan_writes_the_cell_and_refuses_bad_input(tiny, tmp_path):
    p = tiny
    cmd = [sys.executable, "-m", "cloudtraj.cli", "scan", str(p), "--scale", "0.001"]
    cmd += ["--base", BASE, "--scan-q-deg", ",".join(f"{v:.6f}" for v in Q_DEG)]
    import cloudtraj

    demo_file = Path(cloudtraj.__file__).parent / "workcell" / "data" / "demo_cell.yaml"
    like = ["--like", str(demo_file)]
    r = subprocess.run([*cmd, "--voxel", "0.04", "--out", str(tmp_path / "c"), *like],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "object M1" in r.stdout and (tmp_path / "c" / "cell.yaml").is_file()
    assert "named after the machines of" in r.stdout and "-> M3 (box IoU" in r.stdout
    chk = subprocess.run(
        [sys.executable, "-m", "cloudtraj.cli", "cell", str(tmp_path / "c" / "cell.yaml"),
         "--out", str(tmp_path / "cellout")], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert chk.returncode == 0, chk.stderr
    for args, match in (
        (["--base", "1,2,3"], "--base"),
        (["--gap", "0.01"], "gap"),
        (["--voxel", "0"], "--voxel"),
        (["--crop", "1,1,1,0,0,0"], "--crop"),
        (["--wall-min-height", "0"], "--wall-min-height"),
    ):
        r = subprocess.run([*cmd, *args, "--out", str(tmp_path / "bad")],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        assert r.returncode == 2, (args, r.stderr)
        assert match in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
        assert not (tmp_path / "bad").exists()


def add_demo_stations(cell_file: Path) -> None:
    """Put the demo cell's four stations (without their machine names) into a scanned cell."""
    import yaml

    stations = [
        {k: v for k, v in s.items() if k != "machine"} for s in syn._demo_spec()["stations"]
    ]
    text = cell_file.read_text().replace(
        "stations: []", yaml.safe_dump({"stations": stations}, default_flow_style=None).rstrip()
    )
    cell_file.write_text(text)


TRANSFERS = (("M1", "M2"), ("M2", "M3"), ("M3", "M4"), ("M4", "M1"))


@pytest.mark.slow
def test_plans_on_the_scanned_cell_are_clear_of_the_true_cell(
    small_scan, small_seg, demo, tmp_path
):
    """The demo's stations added to the scanned cell: every transfer plans feasibly, and the
    brute-force reference finds each plan clear of the demo cell's true geometry."""
    import _reference as ref_mod

    from cloudtraj import plan

    _, p = small_seg
    # 1 cm voxels: their covering (8.7 mm) leaves the demo's 5 cm stand-off above the margin
    rep = scan_to_cell(
        [p], tmp_path / "cell", scale=0.001, base=syn.BASE_IN_SCAN, q_scan_deg=Q_DEG,
        options=ScanOptions(voxel=0.01),
    )  # fmt: skip
    add_demo_stations(rep.cell_file)
    cell = Workcell.from_yaml(rep.cell_file)
    ref = ref_mod.Reference(demo)
    for a, b in TRANSFERS:
        res = plan(cell, a, b, seed=1)
        assert res.feasible, (a, b, res.message)
        chk = ref.check(res.trajectory)
        assert chk.min_clearance_m >= demo.margin - 1e-6, (a, b, chk)


def test_like_names_the_objects_after_the_cells_machines(tmp_path):
    """--like the demo cell: the object holding each demo machine's points (the truth of
    every point) is named after it, the others keep names of their own; the stations
    template names the final names; --names renames after --like."""
    import cloudtraj

    scan = syn.make_scan(400_000, seed=4)
    p = tmp_path / "s.ply"
    syn.write_ply(p, scan.points)
    demo_file = Path(cloudtraj.__file__).parent / "workcell" / "data" / "demo_cell.yaml"
    kw = {"scale": 0.001, "base": syn.BASE_IN_SCAN, "q_scan_deg": Q_DEG, "options": TINY}
    nf = tmp_path / "names.yaml"  # --names applies to the names --like gave
    nf.write_text("M2: setter\nfence_1: back_fence\n")
    rep = scan_to_cell([p], tmp_path / "a", like=str(demo_file), names_file=str(nf), **kw)
    seg = rep.segmentation
    ev = evaluate(scan, seg)
    final = {"M1": "M1", "M2": "setter", "M3": "M3", "M4": "M4"}
    for name, m in ev["machines"].items():
        assert m["object"] == final[name], (name, m)  # by size: M1..M4 in another order
    names = [o.name for o in seg.objects]
    assert len(set(names)) == len(names) and {"back_fence", "fence_2"} <= set(names)
    text = rep.cell_file.read_text()
    for name in final.values():
        assert f"#   - {{name: {name}, machine: {name}, tcp: {{xyz: [" in text
    for name in scan.names:
        assert sum(f"-> {name} (box IoU" in line for line in rep.naming[1:]) == 1, rep.naming
    cell = Workcell.from_yaml(rep.cell_file)
    assert [m.name for m in cell.machines] == names
    with pytest.raises(InputError, match="not found"):
        scan_to_cell([p], tmp_path / "c", like=str(tmp_path / "none.yaml"), **kw)
    assert not (tmp_path / "c").exists()


def test_too_few_points_and_a_scan_of_one_plane_say_so(tmp_path):
    """Fewer than 1,000 points: one error naming the file; a scan of the floor alone: a
    cell without machines and a stated warning (in the report and the cell file)."""
    rng = np.random.default_rng(1)
    few = tmp_path / "few.npy"
    np.save(few, np.column_stack([rng.uniform(-2, 2, (999, 2)), np.zeros(999)]))
    with pytest.raises(InputError, match=r"few.npy.*holds 999 points: too few for a cell"):
        scan_to_cell([few], tmp_path / "out", options=TINY)
    assert not (tmp_path / "out").exists()
    n = 60_000
    flat = tmp_path / "flat.npy"
    np.save(flat, np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.normal(0, 0.002, n)]))
    rep = scan_to_cell([flat], tmp_path / "flat", options=TINY)
    assert not [o for o in rep.segmentation.objects if o.name != "clutter"]
    assert rep.warnings and "nothing stands on the floor" in rep.warnings[0]
    assert "# WARNING: nothing stands on the floor" in rep.cell_file.read_text()
    Workcell.from_yaml(rep.cell_file)  # it loads
