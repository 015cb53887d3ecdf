"""Tests of cloudtraj.report.figures: valid, deterministic PNGs and precise input errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from cloudtraj.errors import InputError
from cloudtraj.report.figures import (
    _subsample,
    cloud_map,
    jerk_profiles,
    non_dominated,
    pareto_front,
)

DPI = 120


def _png(path: Path) -> Image.Image:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = Image.open(path)
    img.load()
    assert img.format == "PNG"
    return img


def _colors(img: Image.Image) -> int:
    return len(np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0))


def _cases(rng: np.random.Generator) -> list[tuple[str, np.ndarray, np.ndarray]]:
    t = np.linspace(0.0, 2.0, 201)
    jerk = np.stack([np.sin((j + 1) * np.pi * t) * (j + 1) for j in range(6)], axis=1)
    return [("quintic", t, jerk), ("B-spline", 1.2 * t, 0.5 * jerk + rng.normal(0, 0.01, (201, 6)))]


def _cell(rng: np.random.Generator) -> dict[str, Any]:
    press = rng.uniform([1.0, -1.0, 0.0], [2.0, 0.0, 1.5], (15000, 3))
    conveyor = rng.uniform([-1.0, 1.0, 0.0], [0.0, 2.0, 1.0], (10000, 3))
    s = np.linspace(0.0, 1.0, 40)[:, None]
    path = (1 - s) * np.array([1.5, -0.5, 1.6]) + s * np.array([-0.5, 1.5, 1.2])
    return {
        "clouds": [("press", press, "tab:gray"), ("conveyor", conveyor, (0.5, 0.3, 0.1))],
        "paths": [("plan", path, "red")],
        "vias": [("via 1", path[[20]])],
    }


# --------------------------------------------------------------------------- valid PNGs


def test_jerk_profiles_png(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "out" / "jerk.png"
    jerk_profiles(out, _cases(rng), joint_names=[f"J{i}" for i in range(1, 7)], title="Jerk")
    img = _png(out)
    assert img.size == (8 * DPI, round((0.8 + 2.4 * 2) * DPI))
    assert _colors(img) > 10
    assert "Software" not in img.info
    assert [p.name for p in out.parent.iterdir()] == ["jerk.png"]  # no temp file left


@pytest.mark.parametrize("view", ["top", "iso"])
def test_cloud_map_png(tmp_path: Path, rng: np.random.Generator, view: str) -> None:
    out = tmp_path / f"map_{view}.png"
    cloud_map(out, **_cell(rng), view=view, title="cell", max_points=5000)  # type: ignore[arg-type]
    img = _png(out)
    assert img.size == (8 * DPI, 7 * DPI)
    rgb = np.asarray(img.convert("RGB")).astype(int)
    red = (rgb[..., 0] > 200) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)
    assert red.sum() > 50  # the path is drawn


def test_cloud_map_empty_cloud_and_no_paths(tmp_path: Path) -> None:
    out = tmp_path / "m.png"
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    cloud_map(out, [("empty", np.zeros((0, 3)), "k"), ("two", pts, "b")], [], view="iso")
    _png(out)


def test_pareto_front_png(tmp_path: Path, rng: np.random.Generator) -> None:
    t = rng.uniform(1.0, 5.0, 100)
    front = np.c_[t, 50.0 / t**3 * rng.uniform(1.0, 3.0, 100)]
    marked = [("α = 0.1", 2.0, 5.0), ("α = 0.5", 3.0, 2.0), ("α = 0.9", 4.5, 1.0)]
    out = tmp_path / "pareto.png"
    pareto_front(out, front, marked, title="Pareto front")
    img = _png(out)
    assert img.size == (7 * DPI, 5 * DPI)


def test_pngs_are_deterministic(tmp_path: Path) -> None:
    def draw(d: Path) -> list[bytes]:
        rng = np.random.default_rng(7)
        jerk_profiles(d / "j.png", _cases(rng))
        cloud_map(d / "m.png", **_cell(rng), max_points=3000)
        pareto_front(d / "p.png", rng.uniform(1, 2, (20, 2)))
        return [(d / n).read_bytes() for n in ("j.png", "m.png", "p.png")]

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    assert draw(tmp_path / "a") == draw(tmp_path / "b")


# --------------------------------------------------------------------------- helpers


def test_subsample_is_proportional_and_seeded() -> None:
    sizes = [30000, 10000, 0, 5]
    picks = _subsample(sizes, 4000)
    kept = [
        len(range(n)[p]) if isinstance(p, slice) else len(p)
        for n, p in zip(sizes, picks, strict=True)
    ]
    assert kept == [2999, 999, 0, 1]  # floor(n * 4000 / 40005), at least 1 point per cloud
    assert sum(kept) <= 4000
    for n, p in zip(sizes, picks, strict=True):
        if not isinstance(p, slice):
            assert np.all(np.diff(p) > 0) and (len(p) == 0 or p[-1] < n)
    again = _subsample(sizes, 4000)
    assert all(np.array_equal(a, b) for a, b in zip(picks[:2], again[:2], strict=True))
    assert _subsample([10, 20], 30) == [slice(None), slice(None)]


def test_non_dominated() -> None:
    front = np.array([[1.0, 5.0], [2.0, 3.0], [2.0, 4.0], [3.0, 3.0], [4.0, 1.0], [1.0, 6.0]])
    nd = front[non_dominated(front)]
    np.testing.assert_array_equal(nd, [[1.0, 5.0], [2.0, 3.0], [4.0, 1.0]])


def _dominates(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(a <= b) and np.any(a < b))


def test_non_dominated_against_brute_force(rng: np.random.Generator) -> None:
    for _ in range(20):
        pts = np.round(rng.uniform(0.0, 4.0, (40, 2)), 1)  # ties and duplicates happen
        got = {tuple(p) for p in pts[non_dominated(pts)]}
        want = {tuple(p) for p in pts if not any(_dominates(o, p) for o in pts)}
        assert got == want


def test_pareto_front_no_plotted_plan_dominates_the_front(tmp_path: Path) -> None:
    # Regression: the alpha plans lay below the plotted "non-dominated" front.
    t = np.linspace(2.0, 5.0, 30)
    cands = np.c_[t, 40.0 / t**3]
    marked = [("α=0.25", 3.0, 0.5), ("α=0.5", 2.5, 1.2), ("α=0.75", 4.9, 40.0 / 4.9**3 * 2)]
    nd = pareto_front(tmp_path / "p.png", cands, marked)
    plotted = np.vstack([cands, [[m[1], m[2]] for m in marked]])
    for f in nd:
        assert not any(_dominates(p, f) for p in plotted), f
    # every plotted point not on the front is dominated by a front point
    on = {tuple(f) for f in nd}
    for p in plotted:
        assert tuple(p) in on or any(_dominates(f, p) for f in nd), p
    # the two good alpha plans are on the front, the poor one is not
    assert (3.0, 0.5) in on and (2.5, 1.2) in on
    assert (4.9, 40.0 / 4.9**3 * 2) not in on
    _png(tmp_path / "p.png")


# --------------------------------------------------------------------------- bad input


def _bad_jerk(rng: np.random.Generator, i: int) -> Any:
    cases = _cases(rng)
    label, t, jerk = cases[1]
    if i == 0:
        jerk = jerk.copy()
        jerk[17, 3] = np.nan
    elif i == 1:
        jerk = jerk[:-1]
    elif i == 2:
        t = t[::-1]
    elif i == 3:
        jerk = jerk[:, :5]
    elif i == 4:
        jerk = jerk[:, 0]
    cases[1] = (label, t, jerk)
    return cases


@pytest.mark.parametrize(
    ("i", "match"),
    [
        (
            0,
            r"field 'cases\[1\]\.jerk': case 'B-spline' jerk contains NaN or inf "
            r"at index \(17, 3\)",
        ),
        (1, r"field 'cases\[1\]\.jerk': case 'B-spline' jerk has 200 rows but t has 201 samples"),
        (2, r"field 'cases\[1\]\.t': case 'B-spline' t must be non-decreasing"),
        (3, r"field 'cases\[1\]\.jerk': case 'B-spline' jerk has 5 joints, cases\[0\] has 6"),
        (
            4,
            r"field 'cases\[1\]\.jerk': case 'B-spline' jerk must have shape \(K, n\), "
            r"got \(201,\)",
        ),
    ],
)
def test_jerk_profiles_bad_input(
    tmp_path: Path, rng: np.random.Generator, i: int, match: str
) -> None:
    out = tmp_path / "j.png"
    with pytest.raises(InputError, match=match):
        jerk_profiles(out, _bad_jerk(rng, i))
    assert not out.exists()


def test_jerk_profiles_bad_names_and_empty(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(InputError, match=r"field 'joint_names': must hold 6 names"):
        jerk_profiles(tmp_path / "j.png", _cases(rng), joint_names=["a", "b"])
    with pytest.raises(InputError, match=r"field 'cases': needs at least one case"):
        jerk_profiles(tmp_path / "j.png", [])
    with pytest.raises(InputError, match=r"field 'cases\[0\]': must be a tuple"):
        jerk_profiles(tmp_path / "j.png", [("only label",)])  # type: ignore[list-item]


def test_cloud_map_bad_input(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "m.png"
    cell = _cell(rng)
    with pytest.raises(InputError, match=r"field 'view': view must be 'top' or 'iso'"):
        cloud_map(out, **cell, view="side")  # type: ignore[arg-type]
    bad = dict(cell, clouds=[("press", np.zeros((10, 2)), "k")])
    with pytest.raises(
        InputError, match=r"field 'clouds\[0\]\.points': cloud 'press' must have shape \(N, 3\)"
    ):
        cloud_map(out, **bad)
    pts = np.zeros((10, 3))
    pts[4, 2] = np.inf
    bad = dict(cell, paths=[("plan", pts, "red")])
    with pytest.raises(InputError, match=r"path 'plan' contains NaN or inf at index \(4, 2\)"):
        cloud_map(out, **bad)
    bad = dict(cell, paths=[("plan", np.zeros((3, 3)), "nocolor")])
    with pytest.raises(InputError, match=r"field 'paths\[0\]\.color': path 'plan': not a valid"):
        cloud_map(out, **bad)
    bad = dict(cell, vias=[("v", np.zeros((0, 3)))])
    with pytest.raises(InputError, match=r"via 'v' needs at least 1 point"):
        cloud_map(out, **bad)
    with pytest.raises(InputError, match="nothing to draw"):
        cloud_map(out, [], [])
    with pytest.raises(InputError, match="max_points must be an int >= 1"):
        cloud_map(out, **cell, max_points=0)
    assert not out.exists()


def test_pareto_front_bad_input(tmp_path: Path) -> None:
    out = tmp_path / "p.png"
    with pytest.raises(InputError, match=r"field 'front': must have shape \(M, 2\), got \(4, 3\)"):
        pareto_front(out, np.ones((4, 3)))
    with pytest.raises(InputError, match=r"field 'front': contains NaN or inf at index \(1, 0\)"):
        pareto_front(out, [[1.0, 2.0], [np.nan, 1.0]])
    with pytest.raises(InputError, match=r"needs at least one point"):
        pareto_front(out, np.zeros((0, 2)))
    with pytest.raises(
        InputError, match=r"field 'marked\[0\]': marked 'a' \(time, jerk\) contains"
    ):
        pareto_front(out, np.ones((3, 2)), [("a", float("nan"), 1.0)])
    assert not out.exists()
