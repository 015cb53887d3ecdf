"""Tests of cloudtraj.report.viewer: the HTML itself, and a real render in headless Chromium.

The browser test uses the ``open_page`` fixture of ``conftest.py`` (headless Chromium
over the DevTools protocol on a pipe).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cloudtraj.errors import InputError
from cloudtraj.report.viewer import DIV_ID, PLAN_NAME_ID, PLAN_SELECT_ID, write_viewer

# --------------------------------------------------------------------------- synthetic scene


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _scene(
    rng: np.random.Generator, n_frames: int = 10, n_bodies: int = 3, body_points: int = 500
) -> dict[str, Any]:
    press = rng.uniform([1.0, -1.0, 0.0], [2.0, 0.0, 1.5], (4000, 3))
    conveyor = rng.uniform([-1.0, 1.0, 0.0], [0.0, 2.0, 1.0], (3000, 3))
    s = np.linspace(0.0, 1.0, 60)[:, None]
    path = (1 - s) * np.array([1.5, -0.5, 1.6]) + s * np.array([-0.5, 1.5, 1.2])
    bodies = [
        (f"link{b}", rng.uniform(-0.1, 0.1, (body_points, 3)) + [0.3 * b, 0.0, 0.5], f"C{b}")
        for b in range(n_bodies)
    ]
    poses = np.tile(np.eye(4), (n_frames, n_bodies, 1, 1))
    for f, a in enumerate(np.linspace(0.0, np.pi / 2, n_frames)):
        poses[f, :, :3, :3] = _rz(a)
        poses[f, :, :3, 3] = [0.2, 0.1, 0.0]
    return {
        "clouds": [("press", press, "gray"), ("conveyor", conveyor, (0.55, 0.27, 0.07))],
        "trajectories": [("tool path", path, "red")],
        "animation": {"bodies": bodies, "poses": poses, "times": np.linspace(0, 1.8, n_frames)},
    }


# --------------------------------------------------------------------------- the HTML file


def _plot_call(text: str) -> str:
    """The page's own script: from the ``Plotly.newPlot`` call on (after the bundle)."""
    i = text.rfind("Plotly.newPlot(")
    assert i > 0, "no Plotly.newPlot call in the HTML"
    return text[i:]


def test_viewer_html_is_self_contained(tmp_path: Path, rng: np.random.Generator) -> None:
    out = tmp_path / "sub" / "viewer.html"
    write_viewer(out, title="Cell <A> & B", **_scene(rng))
    text = out.read_text(encoding="utf-8")
    assert re.match(r"\s*(<!doctype html>\s*)?<html>", text, flags=re.I)
    assert "<title>Cell &lt;A&gt; &amp; B</title>" in text
    assert f'id="{DIV_ID}"' in text
    # plotly.js is inline: no external script, stylesheet or module import.
    srcs = re.findall(r"<script\b[^>]*\bsrc\s*=\s*[\"']?([^\"' >]+)", text, flags=re.I)
    assert srcs == []
    assert not re.search(r"<link\b[^>]*href\s*=\s*[\"']?https?://", text, flags=re.I)
    script = _plot_call(text)
    has_frames, has_marker = "Plotly.addFrames" in script, "data-rendered" in script
    assert has_frames
    assert has_marker
    assert len(text) > 1_000_000  # the plotly.js bundle itself
    # no temp file left next to the output
    assert [p.name for p in out.parent.iterdir()] == ["viewer.html"]


def test_viewer_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a.html", tmp_path / "b.html"
    write_viewer(a, **_scene(np.random.default_rng(3)))
    write_viewer(b, **_scene(np.random.default_rng(3)))
    assert a.read_bytes() == b.read_bytes()


def test_viewer_size_for_40_frames(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = _scene(rng, n_frames=40, n_bodies=8, body_points=2000)
    big = rng.uniform(-2.0, 2.0, (100_000, 3))
    scene["clouds"] = [*scene["clouds"], ("big", big, "#336699")]
    out = tmp_path / "big.html"
    write_viewer(out, **scene)
    size = out.stat().st_size
    assert size < 15e6, f"viewer is {size / 1e6:.1f} MB"


def test_viewer_without_animation(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = _scene(rng)
    out = tmp_path / "static.html"
    write_viewer(out, clouds=scene["clouds"], trajectories=scene["trajectories"])
    script = _plot_call(out.read_text(encoding="utf-8"))
    has_frames, has_slider = "Plotly.addFrames" in script, '"sliders"' in script
    assert not has_frames
    assert not has_slider


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda s: s["clouds"].append(("bad", np.zeros((4, 2)), "red")),
            r"field 'clouds\[2\]\.points': cloud 'bad' must have shape \(N, 3\), got \(4, 2\)",
        ),
        (
            lambda s: s["trajectories"].append(("p", np.full((3, 3), np.nan), "red")),
            r"field 'trajectories\[1\]\.points': trajectory 'p' contains NaN or inf "
            r"at index \(0, 0\)",
        ),
        (
            lambda s: s["clouds"].append(("c", np.zeros((4, 3)), "notacolor")),
            r"field 'clouds\[2\]\.color': cloud 'c': not a valid color \(got 'notacolor'\)",
        ),
        (
            lambda s: s["animation"].update(poses=s["animation"]["poses"][:, :2]),
            r"field 'animation\.poses': has 2 bodies on axis 1 but animation\.bodies has 3",
        ),
        (
            lambda s: s["animation"].update(times=s["animation"]["times"][::-1]),
            r"field 'animation\.times': must be strictly increasing "
            r"\(times\[1\] = 1\.6 <= times\[0\] = 1\.8\)",
        ),
        (
            lambda s: s["animation"]["poses"].__setitem__((4, 1, 0, 0), 2.0),
            r"pose of body 1 \('link1'\) at frame 4 is not a rigid transform",
        ),
        (lambda s: s["animation"].pop("times"), r"missing key\(s\) \['times'\]"),
        (
            lambda s: s["animation"]["poses"].__setitem__((0, 0, 0, 3), np.inf),
            r"field 'animation\.poses': contains NaN or inf at index \(0, 0, 0, 3\)",
        ),
    ],
)
def test_viewer_bad_input(
    tmp_path: Path, rng: np.random.Generator, mutate: Any, match: str
) -> None:
    scene = _scene(rng)
    scene["clouds"] = list(scene["clouds"])
    scene["trajectories"] = list(scene["trajectories"])
    mutate(scene)
    out = tmp_path / "v.html"
    with pytest.raises(InputError, match=match):
        write_viewer(out, **scene)
    assert not out.exists()


def test_viewer_nothing_to_show(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="nothing to show"):
        write_viewer(tmp_path / "v.html", clouds=[], trajectories=[])


# --------------------------------------------------------------------------- headless Chromium


def _hull_size(points: np.ndarray) -> int:
    """Vertices of the convex hull of a body's points (qhull): what the viewer draws."""
    from scipy.spatial import ConvexHull

    return int(np.unique(ConvexHull(points).simplices).shape[0])


def test_viewer_renders_in_headless_chromium(
    tmp_path: Path, rng: np.random.Generator, open_page: Callable[[Path], Any]
) -> None:
    scene = _scene(rng)
    out = tmp_path / "viewer.html"
    write_viewer(out, **scene)
    page = open_page(out)
    rendered = page.wait_for("document.body && document.body.getAttribute('data-rendered')")
    n_traces = len(scene["clouds"]) + len(scene["trajectories"]) + 1  # + robot (labels: SVG)
    assert rendered == str(n_traces)
    n_frames = len(scene["animation"]["times"])
    assert page.eval("document.body.getAttribute('data-frames')") == str(n_frames)
    assert page.eval("document.body.getAttribute('data-webgl')") == "1"
    # Query the DOM in the page (never pull the 5 MB document into an assert).
    assert page.eval(f"document.querySelectorAll('#{DIV_ID} .main-svg').length") >= 1
    n_canvas = page.eval(f"document.querySelectorAll('#{DIV_ID} .gl-container canvas').length")
    assert n_canvas >= 1
    assert page.eval("document.querySelectorAll('.slider-container').length") == 1
    assert page.eval("document.title") == "cloudtraj viewer"
    no_webgl = page.eval(
        f"document.getElementById('{DIV_ID}').innerText.includes('WebGL is not supported')"
    )
    assert no_webgl is False

    # Jump to the last frame: the moving trace must hold the posed body points.
    last = page.eval(
        f"""(async () => {{
            const gd = document.getElementById('{DIV_ID}');
            await Plotly.animate(gd, ['f{n_frames - 1}'], {{mode: 'immediate',
                frame: {{duration: 0, redraw: true}}, transition: {{duration: 0}}}});
            const tr = gd._fullData[gd._fullData.length - 1];  // decoded, as drawn
            return [Array.from(tr.x), Array.from(tr.y), Array.from(tr.z)];
        }})()""",
        await_promise=True,
    )
    got = np.array(last, dtype=np.float64).T  # (P, 3): the vertices of every body's hull
    anim = scene["animation"]
    n_body = [_hull_size(b[1]) for b in anim["bodies"]]
    assert got.shape == (sum(n_body), 3)
    start = 0
    for (_, pts, _), n, pose in zip(anim["bodies"], n_body, anim["poses"][-1], strict=True):
        world = pts @ pose[:3, :3].T + pose[:3, 3]
        part = got[start : start + n]
        start += n
        # every drawn vertex is one of the body's points posed at the last frame
        d = np.linalg.norm(part[:, None, :] - world[None, :, :], axis=-1).min(axis=1)
        assert d.max() < 1e-5, d.max()

    time.sleep(0.5)  # let late errors arrive
    page.eval("1")
    assert page.errors() == []


def _two_plans(scene: dict[str, Any]) -> dict[str, Any]:
    anim = scene["animation"]
    poses_b = anim["poses"].copy()[:7]
    poses_b[:, :, :3, 3] += [0.5, -0.3, 0.2]
    return {
        "bodies": anim["bodies"],
        "plans": [
            {
                "name": "quintic α=0.75",
                "poses": anim["poses"],
                "times": anim["times"],
                "closest": {"distance": 0.031, "points": [[1.0, -0.5, 1.0], [1.0, -0.5, 1.031]]},
            },
            {
                "name": "B-spline α=0.75",
                "poses": poses_b,
                "times": np.linspace(0.0, 1.2, 7),
                "closest": {"distance": 0.047, "points": [[0.0, 1.0, 0.9], [0.0, 1.047, 0.9]]},
            },
        ],
        "active": 0,
    }


def test_viewer_plan_selector_labels_and_marks(
    tmp_path: Path, rng: np.random.Generator, open_page: Callable[[Path], Any]
) -> None:
    scene = _scene(rng)
    scene["animation"] = _two_plans(scene)
    marks = [
        ("stations", "M1", [1.5, -0.5, 1.6]),
        ("stations", "M2", [-0.5, 1.5, 1.2]),
        ("approach points", "M1 approach", [1.5, -0.5, 1.65]),
    ]
    out = tmp_path / "viewer.html"
    write_viewer(
        out,
        **scene,
        marks=marks,
        camera_focus=[[0.0, 0.0, 0.0], [1.5, -0.5, 1.6], [-0.5, 1.5, 1.2]],
    )
    page = open_page(out)
    page.wait_for("document.body && document.body.getAttribute('data-rendered')")
    # the selector lists the plans, the first is shown and named on screen
    options = page.eval(
        f"Array.from(document.getElementById('{PLAN_SELECT_ID}').options).map(o => o.text)"
    )
    assert options == ["quintic α=0.75", "B-spline α=0.75"]
    assert page.eval(f"document.getElementById('{PLAN_NAME_ID}').textContent") == options[0]
    assert page.eval("document.body.getAttribute('data-plan')") == options[0]
    assert page.eval("document.body.getAttribute('data-frames')") == "10"
    title = f"document.getElementById('{DIV_ID}')._fullLayout.title.text"
    assert page.eval(title).endswith("animated: quintic α=0.75")
    # machines labelled (SVG annotations with leader lines), each in its cloud's colour,
    # then the stations and approach points; the marks' markers carry their names on hover
    traces = page.eval(
        f"""document.getElementById('{DIV_ID}').data.map(t => [t.name, t.mode,
            Array.from(t.text || []), t.marker ? t.marker.color : null,
            Array.from(t.hovertext || [])])"""
    )
    by_name = {t[0]: t for t in traces}
    notes = page.eval(
        f"""document.getElementById('{DIV_ID}')._fullLayout.scene.annotations.map(a =>
            [a.text, a.font.color, a.showarrow])"""
    )
    assert [n[0] for n in notes] == ["press", "conveyor", "M1", "M2", "M1 approach"]
    assert [n[1] for n in notes[:2]] == [by_name["press"][3], by_name["conveyor"][3]]
    assert by_name["press"][3] != by_name["conveyor"][3] and all(n[2] for n in notes)
    assert by_name["stations"][4] == ["M1", "M2"]
    assert by_name["approach points"][4] == ["M1 approach"]
    assert by_name["least clearance"][2] == ["", "clearance 31.0 mm"]
    drawn = page.eval("Array.from(document.querySelectorAll('g.annotation-text-g')).length")
    assert drawn == len(notes)
    # the camera looks at the focus (robot base, stations) from above, from the direction
    # every viewer looks from (+x, -y, 45 degrees up), whatever the cell
    cam = page.eval(f"document.getElementById('{DIV_ID}')._fullLayout.scene.camera")
    eye = np.array([cam["eye"][k] for k in "xyz"])
    centre = np.array([cam["center"][k] for k in "xyz"])
    view = (eye - centre) / np.linalg.norm(eye - centre)
    assert np.allclose(view, [0.5, -0.5, np.sqrt(0.5)], atol=1e-9), view
    # switch to the second plan: name, title, slider, robot pose and least clearance follow
    page.eval(
        f"""(() => {{ const s = document.getElementById('{PLAN_SELECT_ID}');
            s.value = '1'; s.dispatchEvent(new Event('change')); }})()"""
    )
    page.wait_for(
        "document.body.getAttribute('data-plan') === 'B-spline α=0.75' ? 1 : null", timeout=30
    )
    assert page.eval(f"document.getElementById('{PLAN_NAME_ID}').textContent") == options[1]
    assert page.eval(title).endswith("animated: B-spline α=0.75")
    assert page.eval("document.body.getAttribute('data-frames')") == "7"
    n_steps = f"document.getElementById('{DIV_ID}')._fullLayout.sliders[0].steps.length"
    assert page.eval(n_steps) == 7
    closest = page.eval(
        f"""(() => {{ const t = document.getElementById('{DIV_ID}').data.find(
            t => t.name === 'least clearance'); return [Array.from(t.text), Array.from(t.y)];
        }})()"""
    )
    assert closest == [["", "clearance 47.0 mm"], [1.0, 1.047]]
    drawn = page.eval(
        f"""(() => {{ const gd = document.getElementById('{DIV_ID}');
            const tr = gd._fullData.find(t => t.name === 'robot');
            return [Array.from(tr.x), Array.from(tr.y), Array.from(tr.z)]; }})()"""
    )
    got = np.array(drawn).T
    plan_b = scene["animation"]["plans"][1]
    body0 = scene["animation"]["bodies"][0][1]
    pose = plan_b["poses"][0, 0]
    world = body0 @ pose[:3, :3].T + pose[:3, 3]
    n0 = _hull_size(body0)
    d = np.linalg.norm(got[:n0, None, :] - world[None, :, :], axis=-1).min(axis=1)
    assert d.max() < 1e-5
    time.sleep(0.3)
    assert page.errors() == []


def test_viewer_bad_plans(tmp_path: Path, rng: np.random.Generator) -> None:
    scene = _scene(rng)
    two = _two_plans(scene)
    two["active"] = 2
    with pytest.raises(InputError, match=r"field 'animation\.active': must be a plan index"):
        write_viewer(tmp_path / "v.html", clouds=scene["clouds"], trajectories=[], animation=two)
    two = _two_plans(scene)
    two["plans"][1]["closest"] = {"distance": 0.1, "points": [[0.0, 0.0, 0.0]]}
    with pytest.raises(InputError, match=r"animation\.plans\[1\]\.closest\.points"):
        write_viewer(tmp_path / "v.html", clouds=scene["clouds"], trajectories=[], animation=two)
    with pytest.raises(InputError, match=r"field 'marks\[0\]\.xyz'"):
        write_viewer(
            tmp_path / "v.html",
            clouds=scene["clouds"],
            trajectories=[],
            marks=[("s", "M1", [1, 2])],
        )
    assert not (tmp_path / "v.html").exists()
