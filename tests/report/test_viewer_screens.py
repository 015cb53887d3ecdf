"""Screenshots of the demo's viewer and of the twin cell's, in headless Chromium (slow: plans).

The robots are solids (their convex hulls, lit), each robot in its own colour, the
machines points; the demo viewer (four plans) stays under 3 MB. The screenshots are
written to ``CLOUDTRAJ_SCREENSHOTS`` (a folder) when it is set, to look at.
"""

from __future__ import annotations

import base64
import io
import os
import time
from pathlib import Path

import numpy as np
import pytest

from cloudtraj import PlanOptions, Workcell, plan

pytestmark = pytest.mark.slow


def _shot(open_page, path: Path, name: str) -> np.ndarray:  # noqa: ANN001
    from matplotlib.image import imread

    page = open_page(path)
    page.wait_for("document.body && document.body.getAttribute('data-rendered')")
    time.sleep(1.5)  # WebGL settles
    assert page.errors() == []
    png = base64.b64decode(
        page.dt.call("Page.captureScreenshot", {"format": "png"}, session=page.session)["data"]
    )
    folder = os.environ.get("CLOUDTRAJ_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / f"{name}.png").write_bytes(png)
    return imread(io.BytesIO(png))[..., :3]  # (H, W, 3) floats in [0, 1]


#: the boxes of the viewer's labels as drawn (SVG annotations above the WebGL scene)
_BOXES = """Array.from(document.querySelectorAll('g.annotation-text-g')).map(function (a) {
    var r = a.getBoundingClientRect();
    return [r.left, r.top, r.right, r.bottom, a.textContent];
})"""


def _labels_apart(open_page, path: Path, names: set[str]) -> None:  # noqa: ANN001
    """Every label is drawn, inside the window, and no two labels' boxes overlap (issue
    39: the robot base's label was hidden by the robot, the clearance sat on M2's)."""
    page = open_page(path)
    page.wait_for("document.body && document.body.getAttribute('data-rendered')")
    time.sleep(1.0)
    boxes = page.eval(_BOXES)
    width, height = page.eval("[window.innerWidth, window.innerHeight]")
    assert names <= {b[4] for b in boxes}, boxes
    for b in boxes:
        assert 0 <= b[0] < b[2] <= width and 0 <= b[1] < b[3] <= height, b
    for i, a in enumerate(boxes):
        for b in boxes[:i]:
            apart = a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1]
            assert apart, f"labels {a[4]!r} and {b[4]!r} overlap: {a[:4]} {b[:4]}"
    # the scene fills the page: the plot reaches the window's bottom
    plot = page.eval("document.getElementById('cloudtraj-viewer').getBoundingClientRect().bottom")
    assert plot >= 0.97 * height, (plot, height)


def _share(img: np.ndarray, hex_color: str, tol: float = 0.12) -> float:
    """Share of the pixels within ``tol`` of a colour (or a shade of it: lit faces)."""
    rgb = np.array([int(hex_color[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    # a lit face is the colour scaled (darker or lighter): compare directions
    norm = np.linalg.norm(img, axis=-1, keepdims=True) + 1e-9
    cos = (img / norm) @ (rgb / np.linalg.norm(rgb))
    return float(np.mean((cos > 1 - tol * tol) & (norm[..., 0] > 0.25)))


def test_demo_viewer_screenshot(tmp_path: Path, open_page) -> None:  # noqa: ANN001
    from cloudtraj.report.casestudy import ROBOT_COLOR, plan_figures

    cell = Workcell.demo()
    opts = PlanOptions(pop_size=8, generations=2)
    res = plan(cell, "M1", "M2", profile="bspline", seed=1, options=opts, processes=1)
    # four plans, as the demo's viewer has
    named = [(f"plan {k}", res) for k in range(4)]
    plan_figures(tmp_path, cell, named)
    size = (tmp_path / "viewer.html").stat().st_size
    assert size < 3e6, f"demo-like viewer is {size / 1e6:.2f} MB"
    img = _shot(open_page, tmp_path / "viewer.html", "demo_viewer")
    assert img.std() > 0.05  # not a blank page
    assert _share(img, ROBOT_COLOR) > 0.002  # the robot's solid faces are on screen
    _labels_apart(open_page, tmp_path / "viewer.html", {"robot base", "M1", "M2", "M3", "M4"})


def test_twin_viewer_screenshot(tmp_path: Path, open_page) -> None:  # noqa: ANN001
    from cloudtraj.planning.multi import plan_cell
    from cloudtraj.report.casestudy import ROBOT_COLORS
    from cloudtraj.report.multi import write_cell_outputs

    twin = Workcell.demo("twin")
    tasks = [
        {"robot": "R1", "start": "R1.M4", "goal": "R1.M1"},
        {"robot": "R2", "start": "R2.M5", "goal": "R2.M2"},
    ]
    cp = plan_cell(twin, tasks, options=PlanOptions(pop_size=8, generations=2), processes=1)
    write_cell_outputs(tmp_path, twin, cp)
    img = _shot(open_page, tmp_path / "viewer.html", "twin_viewer")
    assert img.std() > 0.05
    # both robots drawn, each in its own colour
    assert _share(img, ROBOT_COLORS[0]) > 0.001
    assert _share(img, ROBOT_COLORS[1]) > 0.001
    _labels_apart(open_page, tmp_path / "viewer.html", {"M1", "M2", "R1.M1", "R2.M5"})
