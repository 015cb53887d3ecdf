"""Hostile names in every field of a cell reach no page as markup or script.

A single-robot cell and a two-robot cell whose name, machines, machine parts, stations and
tool carry strings built to break out of HTML text, attributes, inline ``<script>`` JSON,
plotly's pseudo-HTML, Markdown and matplotlib's mathtext, are written through the CLI
(``cell``, ``plan``, ``plan-cell``) and the case-study report, into an output folder whose
own name is hostile. Each HTML page is then opened in one headless Chromium: no injected
script ran, no injected element exists, and the names are shown as written.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from cloudtraj.cli import main

# One payload per context: closing a script, an element with a handler, plotly and Markdown
# markup, an entity, a mathtext expression, quotes and a line separator.
_PAYLOAD = (
    "</script><script>window.__pwned=(window.__pwned||[]).concat(['{f}'])</script>"
    "<img src=x onerror=\"window.__pwned=(window.__pwned||[]).concat(['{f}'])\">"
    "<b>b</b> &amp; *em* [l](javascript:alert(1)) `c` | $\\frac$ '\"\u2028{f}"
)


# Station names may not hold ", = : @" (the command line separates names with them): their
# payload runs its script through atob (base64 without padding, so no "=") and drops the
# attribute and link parts, which need "=" and ":".
_STATION_PAYLOAD = (
    "</script><script>eval(atob('{b64}'))</script>"
    "<b>b</b> &amp; *em* [l](x) `c` | $\\frac$ '\"\u2028{f}"
)


def hostile(field: str) -> str:
    """A hostile string that names its field (``{f}`` becomes the field)."""
    if "station" not in field:
        return _PAYLOAD.replace("{f}", field)
    import base64

    js = f"window.__pwned=(window.__pwned||[]).concat(['{field}'])"
    while len(js) % 3:  # no '=' padding
        js += " "
    b64 = base64.b64encode(js.encode()).decode()
    return _STATION_PAYLOAD.replace("{b64}", b64).replace("{f}", field)


FIELDS = ("cell", "machine1", "machine2", "part", "station1", "station2", "tool", "tool part")

_MACHINES = """
  - name: {m1}
    pose: {{xyz: [-0.805, -1.993, 0.0], rpy_deg: [0, 0, -22.0]}}
    geometry:
      - {{name: {part}, box: {{size: [0.7, 0.6, 0.1], pose: {{xyz: [0, 0, 0.9]}}}}}}
      - {{name: body, box: {{size: [1.3, 1.0, 0.9], pose: {{xyz: [0, -0.85, 0.45]}}}}}}
  - name: {m2}
    pose: {{xyz: [1.147, -1.638, 0.0], rpy_deg: [0, 0, 35.0]}}
    geometry:
      - {{name: table, box: {{size: [0.7, 0.6, 0.1], pose: {{xyz: [0, 0, 0.9]}}}}}}
      - {{name: hood, box: {{size: [0.3, 0.8, 1.35], pose: {{xyz: [-0.55, -0.60, 0.675]}}}}}}
"""
_TOOL = """
tool:
  name: {tool}
  tcp: {{xyz: [0.0, 0.0, 0.50]}}
  mass: 125.0
  com: [0.0, 0.0, 0.28]
  inertia: [[6.5, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 3.5]]
  geometry:
    - {{name: {tpart}, box: {{size: [0.40, 0.22, 0.24], pose: {{xyz: [0, 0, 0.34]}}}}}}
"""
_STATION = (
    "  - {{name: {name}, {robot}machine: {m}, tcp: {{xyz: {xyz}, rpy_deg: {rpy}}}, "
    "approach: [0, 0, 0.05]}}\n"
)
_M1 = ("[-0.805, -1.993, 0.950]", "[0, 180, -112.0]")
_M2 = ("[1.147, -1.638, 0.950]", "[0, 180, -55.0]")


def _q(s: str) -> str:
    return json.dumps(s)  # a JSON string is a YAML double-quoted scalar


def _names() -> dict[str, str]:
    f = {k: _q(hostile(k)) for k in FIELDS}
    return {
        "m1": f["machine1"],
        "m2": f["machine2"],
        "part": f["part"],
        "tool": f["tool"],
        "tpart": f["tool part"],
    }


def single_cell(path: Path) -> Path:
    n = _names()
    text = f"name: {_q(hostile('cell'))}\nrobot: {{model: irb6640}}\n"
    text += _TOOL.format(**n) + "machines:" + _MACHINES.format(**n) + "stations:\n"
    for st, m, (xyz, rpy) in (("station1", n["m1"], _M1), ("station2", n["m2"], _M2)):
        text += _STATION.format(name=_q(hostile(st)), robot="", m=m, xyz=xyz, rpy=rpy)
    text += "collision: {spacing: 0.05, margin: 0.02}\n"
    path.write_text(text, encoding="utf-8")
    return path


def twin_cell(path: Path) -> Path:
    n = _names()
    text = f"name: {_q(hostile('cell'))}\nrobots:\n"
    text += "  - {name: R1, model: irb6640, base: {xyz: [0.0, 0.0, 0.0]}}\n"
    text += (
        "  - {name: R2, model: irb6640, base: {xyz: [2.60, -1.30, 0.0], rpy_deg: [0, 0, 180]}}\n"
    )
    text += _TOOL.format(**n) + "machines:" + _MACHINES.format(**n) + "stations:\n"
    rows = [
        ("station1", "R1", n["m1"], _M1),
        ("station2", "R1", n["m2"], _M2),
        ("R2 station1", "R2", n["m2"], _M2),
        ("R2 station2", "R2", n["m1"], ("[1.6, -0.2, 1.5]", "[0, 180, 0]")),
    ]
    for st, robot, m, (xyz, rpy) in rows:
        text += _STATION.format(
            name=_q(hostile(st)), robot=f"robot: {robot}, ", m=m, xyz=xyz, rpy=rpy
        )
    text += "collision: {spacing: 0.05, margin: 0.02}\n"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def quick_pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The pages that need no plan: the hostile cell's ``cell_viewer.html``, and the viewer
    and the report written with a hostile string in every argument (fast)."""
    from types import SimpleNamespace

    import numpy as np

    from cloudtraj.report.casestudy import ALPHAS, VIA_PROFILES, CaseStudy, table_rows, write_report
    from cloudtraj.report.viewer import write_viewer

    root = tmp_path_factory.mktemp("esc") / hostile("folder").replace("/", "_")[:120]
    root.mkdir()
    one = single_cell(root / "cell.yaml")
    try:
        main(["cell", str(one), "--out", str(root / "cell")])
    except SystemExit as e:
        assert e.code in (0, None), e.code
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (5, 1, 1, 1))
    poses[:, 0, 0, 3] = np.linspace(0.0, 0.5, 5)
    plan = {"poses": poses, "times": np.linspace(0.0, 1.0, 5)}
    closest = {"distance": -0.009, "points": [[0.0, 0.0, 1.0], [0.0, 0.0, 1.1]]}
    write_viewer(
        root / "viewer.html",
        clouds=[(hostile("machine1"), rng.uniform(0, 1, (200, 3)), "gray")],
        trajectories=[(hostile("path"), rng.uniform(0, 1, (20, 3)), "red")],
        animation={
            "bodies": [(hostile("tool"), rng.uniform(-0.1, 0.1, (50, 3)), "orange")],
            "plans": [
                {"name": hostile("plan label"), **plan, "closest": closest},
                {"name": hostile("plan 2"), **plan, "closest": {**closest, "text": hostile("t")}},
            ],
        },
        marks=[(hostile("stations"), hostile("station1"), [0.5, 0.5, 1.0])],
        title=hostile("cell"),
    )
    res = SimpleNamespace(
        jerk_integral=1.0,
        execution_time_s=2.0,
        via_points_xyz=np.zeros((0, 3)),
        min_clearance_m=0.02,
        feasible=True,
        collision_free=True,
    )
    study = CaseStudy(res, {(p, a): res for p in VIA_PROFILES for a in ALPHAS}, None, [])
    study.comparisons = [(hostile("comparison"), hostile("value"))]
    cell = SimpleNamespace(name=hostile("cell"))
    write_report(root, cell, study, table_rows(study), {"viewer": "viewer.html"}, quick=True)
    return {
        "cell_viewer": root / "cell" / "cell_viewer.html",
        "any_viewer": root / "viewer.html",
        "any_report": root / "report.html",
    }


@pytest.fixture(scope="module")
def pages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every HTML page the tool writes for the hostile cells, planned: name -> file (slow)."""
    from cloudtraj.report.casestudy import (
        CaseStudy,
        comparisons,
        plan_figures,
        table_rows,
        write_report,
    )
    from cloudtraj.workcell.multi import load_cell

    root = tmp_path_factory.mktemp("esc") / hostile("folder").replace("/", "_")[:120]
    root.mkdir()
    one = single_cell(root / "cell.yaml")
    two = twin_cell(root / "twin.yaml")
    s1, s2 = hostile("station1"), hostile("station2")
    small = ["--pop-size", "6", "--generations", "1", "--processes", "1"]
    for argv in (
        ["cell", str(one), "--out", str(root / "cell")],
        ["plan", str(one), "--from", s1, "--to", s2, *small, "--out", str(root / "plan")],
        [
            "plan-cell",
            str(two),
            "--task",
            f"R1:{s1}-{s2}",
            "--task",
            f"R2:{hostile('R2 station1')}-{hostile('R2 station2')}",
            *small,
            "--out",
            str(root / "multi"),
        ],
    ):
        try:
            main(argv)
        except SystemExit as e:  # 1: planned but infeasible, which is fine here
            assert e.code in (0, 1, None), (argv[0], e.code)
    # the case-study report of `demo`, from the plan above in every case
    from cloudtraj import PlanResult

    cell = load_cell(one)
    res = PlanResult.load(root / "plan")
    cases = {
        (p, a): res for p in ("quintic-via", "sextic-via", "bspline") for a in (0.25, 0.5, 0.75)
    }
    study = CaseStudy(res, cases, None, [])
    study.comparisons = comparisons(study)
    files = plan_figures(root / "study", cell, [(hostile("plan label"), res)])
    write_report(root / "study", cell, study, table_rows(study), files, quick=True)
    return {
        "cell_viewer": root / "cell" / "cell_viewer.html",
        "plan_viewer": root / "plan" / "viewer.html",
        "study_viewer": root / "study" / "viewer.html",
        "study_report": root / "study" / "report.html",
        "multi_viewer": root / "multi" / "viewer.html",
        "multi_report": root / "multi" / "report.html",
    }


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[Path], Any]]:
    """One headless Chromium for the module; opens a file in a fresh tab."""
    import importlib.util

    # this folder's conftest (the DevTools client), by path: tests/ is not a package
    spec = importlib.util.spec_from_file_location(
        "_chromium", Path(__file__).with_name("conftest.py")
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    CHROMIUM, DevTools, Page, chromium_argv = (
        mod.CHROMIUM,
        mod.DevTools,
        mod.Page,
        mod.chromium_argv,
    )

    if not os.access(CHROMIUM, os.X_OK):
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing under CI")
        pytest.skip(f"{CHROMIUM} is not installed")
    dt = DevTools(chromium_argv(CHROMIUM, tmp_path_factory.mktemp("chromium-profile")))

    opened: list[str] = []

    def _open(path: Path) -> Page:
        for old in opened:  # one page at a time: a viewer's WebGL costs the CPU
            dt.call("Target.closeTarget", {"targetId": old})
        opened.clear()
        target = dt.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        opened.append(target)
        session = dt.call("Target.attachToTarget", {"targetId": target, "flatten": True})
        sid = session["sessionId"]
        for domain in ("Runtime.enable", "Log.enable", "Page.enable"):
            dt.call(domain, session=sid)
        dt.events.clear()
        nav = dt.call("Page.navigate", {"url": path.as_uri()}, session=sid)
        assert "errorText" not in nav, nav
        return Page(dt, sid)

    try:
        yield _open
    finally:
        dt.close()


def _loaded(page: Any, viewer: bool) -> None:
    if viewer:
        page.wait_for("document.body && document.body.getAttribute('data-rendered')")
    else:
        page.wait_for("document.readyState === 'complete' ? 1 : null")
    time.sleep(0.3)


def _no_injection(page: Any) -> None:
    assert page.eval("window.__pwned === undefined ? null : window.__pwned") is None
    assert page.eval("document.querySelectorAll('[onerror], img[src=x]').length") == 0
    # every <script> is one of the page's own: none starts with the payload's code
    scripts = page.eval("Array.from(document.scripts).map(s => s.text.slice(0, 40))")
    assert not any("__pwned" in s for s in scripts), scripts
    assert page.errors() == []


_ZWSP = "\u200b"
_ALL = (*FIELDS, "R2 station1", "R2 station2", "path", "plan label", "plan 2", "stations")

#: the hostile strings each page must show (as written) besides the cell's name
_SHOWN = {
    "cell_viewer": ("machine1", "machine2"),
    "any_viewer": ("machine1", "path", "stations", "plan label"),
    "plan_viewer": ("machine1", "machine2"),
    "study_viewer": ("machine1", "machine2", "plan label"),
    "multi_viewer": ("machine1", "machine2"),
    "any_report": ("comparison", "value"),
    "study_report": (),
    "multi_report": ("station1", "station2", "R2 station1", "R2 station2"),
}


def _squash(text: str) -> str:
    return "".join(text.split())


def _has_hostile(text: str) -> bool:
    return any(hostile(f) in text for f in (*_ALL, "comparison", "value", "t"))


def _check_viewer(page: Any, name: str) -> None:
    _loaded(page, viewer=True)
    _no_injection(page)
    # SVG text plotly drew (legend, title), the selector and the page's title: as written
    legend = page.eval(
        "Array.from(document.querySelectorAll('.legendtext')).map(e => e.textContent)"
    )
    title = page.eval("(document.querySelector('.gtitle') || {}).textContent")
    options = page.eval("Array.from(document.querySelectorAll('option')).map(o => o.text)")
    # (the plot's title is wrapped into lines: compared without white space)
    assert _squash(hostile("cell")) in _squash(title)
    assert hostile("cell") in page.eval("document.title")
    for f in _SHOWN[name]:
        shown = [*legend, *options, _squash(title)]
        assert any(hostile(f) in x or _squash(hostile(f)) in x for x in shown), (f, shown)
    for x in [*legend, *options]:
        assert "pwned" not in x or _has_hostile(x), x  # never partly eaten as markup
    bold = "document.querySelectorAll('.legendtext tspan[style*=bold], .gtitle [style*=bold]')"
    bold += ".length"
    assert page.eval(bold) == 0
    # WebGL text (3-D labels): no tag can form, the characters otherwise as written;
    # hover text: plotly's entities, decoded back to the same characters when shown
    data = page.eval(
        """document.getElementById('cloudtraj-viewer').data.map(t => [
            Array.from(t.text || []).map(String), Array.from(t.hovertext || []).map(String)])"""
    )
    texts = [x for tr in data for x in tr[0]]
    hovers = [x for tr in data for x in tr[1]]
    assert all(re.search("<(?!\u200b)", x) is None for x in texts)
    assert all("<" not in x for x in hovers)
    # the labels (SVG annotations): the names as written, no markup formed
    notes = page.eval(
        "Array.from(document.querySelectorAll('g.annotation-text-g')).map(e => e.textContent)"
    )
    assert notes and any(_has_hostile(x) for x in notes), notes
    # (the names no longer need to be among the 3-D texts: since the viewer's labels became
    # annotations, the multi-robot viewer shows its stations' names there only)
    assert (
        page.eval("document.querySelectorAll('g.annotation-text-g b, g.annotation a').length") == 0
    )


def _check_report(page: Any, name: str) -> None:
    _loaded(page, viewer=False)
    _no_injection(page)
    flat = " ".join(page.eval("document.body.innerText").split())
    for f in ("cell", *_SHOWN[name]):
        assert " ".join(hostile(f).split()) in flat, f
    marks = "document.querySelectorAll('h1 *, td *, li em, li b, a[href^=javascript]').length"
    assert page.eval(marks) == 0
    assert page.eval("document.title") == "cloudtraj case study" or hostile("cell") in page.eval(
        "document.title"
    )


def _check(page: Any, name: str) -> None:
    (_check_report if name.endswith("report") else _check_viewer)(page, name)


@pytest.mark.parametrize("name", ["cell_viewer", "any_viewer", "any_report"])
def test_pages_show_hostile_names_literally(
    name: str, quick_pages: dict[str, Path], browser: Callable[[Path], Any]
) -> None:
    _check(browser(quick_pages[name]), name)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name", ["plan_viewer", "study_viewer", "multi_viewer", "study_report", "multi_report"]
)
def test_planned_pages_show_hostile_names_literally(
    name: str, pages: dict[str, Path], browser: Callable[[Path], Any]
) -> None:
    _check(browser(pages[name]), name)


def test_no_page_holds_the_raw_payload(quick_pages: dict[str, Path]) -> None:
    for name, path in quick_pages.items():
        text = path.read_text(encoding="utf-8")
        # escaped for its context everywhere: never the payload's markup itself
        assert "<script>window.__pwned" not in text, name
        assert not re.search(r"<img src=x", text), name
