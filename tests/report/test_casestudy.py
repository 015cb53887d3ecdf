"""Tests of cloudtraj.report.casestudy's report: the Markdown table and report.html."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from cloudtraj.report.casestudy import (
    ALPHAS,
    TABLE_HEADER,
    VIA_PROFILES,
    CaseStudy,
    markdown_table,
    table_rows,
    write_report,
)
from cloudtraj.report.figures import pareto_front


def _result(k: int) -> SimpleNamespace:
    return SimpleNamespace(
        jerk_integral=3.5 + 1.25 * k,  # rad^2/s^5, as the plan reports it
        execution_time_s=2.0 + 0.1 * k,
        via_points_xyz=np.array([[0.5, -1.5, 1.0 + 0.01 * k], [0.6, -1.2, 1.1]]),
        min_clearance_m=0.02 + 0.001 * k,
        feasible=k > 0,
        collision_free=k > 0,
    )


def _study() -> CaseStudy:
    cases = {}
    k = 1
    for prof in VIA_PROFILES:
        for a in ALPHAS:
            cases[(prof, a)] = _result(k)
            k += 1
    return CaseStudy(_result(0), cases, None, [("Jerk | of a vs b", "+1.00 %")])


def _write(tmp_path: Path) -> tuple[Path, list[dict[str, Any]]]:
    study = _study()
    rows = table_rows(study)
    pareto_front(tmp_path / "pareto_front.png", [[1.0, 2.0], [2.0, 1.0]])
    files = {"pareto": "pareto_front.png", "viewer": "viewer.html"}
    write_report(tmp_path, SimpleNamespace(name="test cell"), study, rows, files, True)
    return tmp_path, rows


def test_table_rows_keep_the_jerk_in_si_units() -> None:
    # Regression: the column said "x10^3" and showed jerk / 1000.
    study = _study()
    rows = table_rows(study)
    assert len(rows) == 1 + len(VIA_PROFILES) * len(ALPHAS)
    assert rows[0]["jerk_rad2_s5"] == study.original.jerk_integral
    table = markdown_table(rows)
    assert "rad²/s⁵" in TABLE_HEADER[2] and "×10" not in table
    first = table.splitlines()[2].split("|")
    assert first[3].strip() == "3.500"  # the jerk integral itself, in rad²/s⁵


def test_report_html_has_one_table_row_per_case(tmp_path: Path) -> None:
    out, rows = _write(tmp_path)
    page = (out / "report.html").read_text(encoding="utf-8")
    tables = re.findall(r"<table>(.*?)</table>", page, flags=re.S)
    assert len(tables) == 2
    body = tables[0].split("<tbody>")[1]
    assert body.count("<tr>") == len(rows)
    assert tables[0].split("<tbody>")[0].count("<th>") == len(TABLE_HEADER)
    assert "---" not in page
    assert "data:image/png;base64," in page  # the figure is embedded
    assert '<a href="viewer.html">' in page
    # the '|' inside a comparison's text is kept, not taken for a column break
    assert "<td>Jerk | of a vs b</td>" in tables[1]


def test_report_renders_in_headless_chromium(
    tmp_path: Path, open_page: Callable[[Path], Any]
) -> None:
    out, rows = _write(tmp_path)
    page = open_page(out / "report.html")
    page.wait_for("document.readyState === 'complete' ? 1 : null")
    shape = page.eval(
        """(() => {
            const t = document.querySelector('table');
            const head = t.querySelectorAll('thead tr');
            return [head.length, head[0].children.length,
                    t.querySelectorAll('tbody tr').length,
                    Array.from(t.querySelectorAll('tbody tr')).map(r => r.children.length),
                    Array.from(head[0].children).map(c => c.textContent)];
        })()"""
    )
    n_head_rows, n_cols, n_rows, cells_per_row, header = shape
    assert n_head_rows == 1
    assert n_cols == len(TABLE_HEADER)
    assert n_rows == len(rows)
    assert cells_per_row == [len(TABLE_HEADER)] * len(rows)
    assert header == list(TABLE_HEADER)
    first_jerk = page.eval("document.querySelector('table tbody tr').children[2].textContent")
    assert float(first_jerk) == pytest.approx(rows[0]["jerk_rad2_s5"], rel=1e-3)
    # the page does not scroll sideways at 1200 px
    assert page.eval("document.documentElement.scrollWidth <= window.innerWidth")
    assert page.errors() == []


class _Cloud:
    def __init__(self, points: np.ndarray) -> None:
        self.points = points

    def transform(self, T: np.ndarray) -> _Cloud:
        return _Cloud(self.points @ T[:3, :3].T + T[:3, 3])


def _fake_cell(rng: np.random.Generator) -> SimpleNamespace:
    """One machine (a slab) and a 'robot' (a blob) that slides along x with q[0]."""
    slab = rng.uniform([0.0, -0.5, 0.0], [1.0, 0.5, 0.4], (3000, 3))
    blob = rng.normal(0.0, 0.05, (800, 3)) + [0.0, 0.0, 0.9]

    def link_frames(q: np.ndarray, base: np.ndarray) -> np.ndarray:
        F = np.tile(np.eye(4), (2, 1, 1))
        F[:, 0, 3] = q[0]
        F[:, 2, 3] = -0.3 * np.sin(q[0] * 3.0)  # dips towards the slab on the way
        return F

    return SimpleNamespace(
        machines=[SimpleNamespace(name="slab", cloud=_Cloud(slab))],
        robot=SimpleNamespace(link_frames=link_frames),
        base=np.eye(4),
        link_clouds=[_Cloud(blob)],
        tool=SimpleNamespace(name="tool", cloud=None),
    )


def test_closest_approach_against_brute_force(rng: np.random.Generator) -> None:
    from scipy.spatial.distance import cdist

    from cloudtraj.report.casestudy import closest_approach

    cell = _fake_cell(rng)

    class Traj:
        duration = 2.0

        def sample(self, t: Any) -> SimpleNamespace:
            t = np.atleast_1d(np.asarray(t, dtype=np.float64))
            q = np.zeros((len(t), 6))
            q[:, 0] = -0.5 + t  # x from -0.5 to 1.5 m
            return SimpleNamespace(q=q)

    res = SimpleNamespace(trajectory=Traj())
    t, d, pts = closest_approach(cell, res)
    # brute force: every 5 ms, every pair of points
    slab = cell.machines[0].cloud.points
    best = (np.inf, 0.0)
    for tk in np.arange(0.0, 2.0001, 0.005):
        q = res.trajectory.sample(tk).q[0]
        F = cell.robot.link_frames(q, cell.base)[0]
        blob = cell.link_clouds[0].transform(F).points
        dk = cdist(blob, slab).min()
        if dk < best[0]:
            best = (dk, tk)
    assert d == pytest.approx(best[0], abs=2e-3)
    assert np.linalg.norm(pts[0] - pts[1]) == pytest.approx(d, rel=1e-9)
    assert any(np.allclose(pts[1], p) for p in slab)  # a point of the machine
    assert abs(t - best[1]) < 0.06
