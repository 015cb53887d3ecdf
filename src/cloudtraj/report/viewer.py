"""Interactive 3-D viewer: one self-contained HTML file (plotly) that opens with no network.

The file embeds plotly.js inline, shows the static workcell clouds, the tool paths as 3-D
lines and, optionally, the robot bodies moving along the trajectory (plotly animation
frames with a Play/Pause button and a time slider). Coordinates are in m, times in s.

Once the plot has been drawn, an inline script sets ``data-rendered`` on ``<body>`` to the
number of traces (and ``data-frames`` to the number of animation frames); the browser test
waits for that marker.

plotly is imported inside :func:`write_viewer` so that ``import cloudtraj`` stays fast.
"""

from __future__ import annotations

import logging
import os
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj._packed_html import UNPACK_JS, pack_text, plotly_bundle
from cloudtraj.errors import InputError
from cloudtraj.report._escape import gl_text, html_text, plotly_text, script_json
from cloudtraj.report.figures import (
    Color,
    _array,
    _check_path,
    _color,
    _entries,
    _label,
    _point_sets,
    _positive_int,
    _subsample,
)

__all__ = ["write_viewer", "DIV_ID", "PLAN_SELECT_ID", "PLAN_NAME_ID"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: id of the plot's ``<div>`` (fixed, so the same input gives the same file).
DIV_ID = "cloudtraj-viewer"
#: id of the ``<select>`` that picks the animated plan, and of the plan's name on screen.
PLAN_SELECT_ID = "cloudtraj-plan"
PLAN_NAME_ID = "cloudtraj-plan-name"

# Marker symbols and colours of the mark groups (stations, approach points, ...).
_MARK_SYMBOLS = ("diamond", "circle", "square", "cross", "x")
_MARK_COLORS = ("#000000", "#555555", "#1a1a80", "#6b3d00", "#004d40")
# Colour of the closest-approach segment.
_CLOSEST_COLOR = "#e7298a"

# Characters per line of the plot's title (wrapped: plotly runs long titles off the page).
_TITLE_WIDTH = 90

# Lighting of the solids (robot bodies, machines): soft, from above and one side.
_LIGHTING = {"ambient": 0.45, "diffuse": 0.8, "specular": 0.15, "roughness": 0.6}
_LIGHT = {"x": 1e4, "y": 5e3, "z": 2e4}

# Tolerance on the rigid-transform check of animation poses.
_POSE_TOL = 1e-4

_POST_SCRIPT = """
var gd = document.getElementById('{plot_id}');
var info = {info};
var current = info.active;
function cloudtrajMark() {
    var n = String((gd.data || []).length);
    var nf = info.plans.length ? String(info.plans[current].frames.length)
        : String(((gd._transitionData || {})._frames || []).length);
    var gl = document.querySelector('#{plot_id} .gl-container canvas') ? '1' : '0';
    document.body.setAttribute('data-rendered', n);
    document.body.setAttribute('data-frames', nf);
    document.body.setAttribute('data-webgl', gl);
    document.body.setAttribute('data-plans', String(info.plans.length));
    if (info.plans.length) {
        document.body.setAttribute('data-plan', info.plans[current].name);
    }
}
function cloudtrajSelect(k) {
    current = k;
    var p = info.plans[k];
    var still = {mode: 'immediate', frame: {duration: 0, redraw: true},
                 transition: {duration: 0}};
    var steps = p.frames.map(function (f, i) {
        return {label: p.times[i], method: 'animate', args: [[f], still]};
    });
    var play = {mode: 'immediate', fromcurrent: true,
                frame: {duration: p.dt_ms, redraw: true}, transition: {duration: 0}};
    var lay = {'sliders[0].steps': steps, 'sliders[0].active': 0,
               'updatemenus[0].buttons[0].args': [p.frames, play],
               'title.text': info.title + '<br>animated: ' + p.title_name};
    var label = document.getElementById('cloudtraj-plan-name');
    if (label) { label.textContent = p.name; }
    return Plotly.relayout(gd, lay).then(function () {
        if (info.closest >= 0) {
            var c = p.closest || {x: [], y: [], z: [], text: []};
            return Plotly.restyle(gd, {x: [c.x], y: [c.y], z: [c.z], text: [c.text]},
                                  [info.closest]);
        }
    }).then(function () {
        return Plotly.animate(gd, [p.frames[0]], still);
    }).then(cloudtrajMark);
}
var sel = document.getElementById('cloudtraj-plan');
if (sel) {
    sel.addEventListener('change', function () { cloudtrajSelect(Number(sel.value)); });
}
cloudtrajMark();
gd.on('plotly_afterplot', cloudtrajMark);
"""


@dataclass(frozen=True)
class _Plan:
    name: str
    poses: FloatArray  # (F, B, 4, 4)
    times: FloatArray  # (F,)
    closest: tuple[float, FloatArray, str] | None  # (clearance m, points (2, 3) m, label)


def _check_poses(
    poses_in: Any, times_in: Any, field: str, bodies: Sequence[tuple[str, FloatArray, Any]]
) -> tuple[FloatArray, FloatArray]:
    poses = _array(poses_in, f"{field}.poses", "(F, B, 4, 4)")
    times = _array(times_in, f"{field}.times", "(F,)")
    n_frames, n_bodies = poses.shape[:2]
    if n_frames == 0:
        raise InputError("needs at least one frame", field=f"{field}.poses")
    if n_bodies != len(bodies):
        raise InputError(
            f"has {n_bodies} bodies on axis 1 but animation.bodies has {len(bodies)}",
            field=f"{field}.poses",
        )
    if times.shape[0] != n_frames:
        raise InputError(
            f"has {times.shape[0]} times but {field}.poses has {n_frames} frames",
            field=f"{field}.times",
        )
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f"must be strictly increasing (times[{k}] = {times[k]:g} <= "
            f"times[{k - 1}] = {times[k - 1]:g})",
            field=f"{field}.times",
        )
    bottom = np.abs(poses[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
    rot = poses[..., :3, :3]
    ortho = np.abs(np.einsum("...ji,...jk->...ik", rot, rot) - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(rot)
    bad = (bottom > _POSE_TOL) | (ortho > _POSE_TOL) | (det < 0)
    if bad.any():
        f, b = (int(i) for i in np.argwhere(bad)[0])
        raise InputError(
            f"pose of body {b} ({bodies[b][0]!r}) at frame {f} is not a rigid transform "
            "(rotation must be orthonormal with det +1, last row [0, 0, 0, 1])",
            field=f"{field}.poses[{f}, {b}]",
        )
    return poses, times


def _check_closest(value: Any, field: str) -> tuple[float, FloatArray, str] | None:
    if value is None:
        return None
    if (
        not isinstance(value, Mapping)
        or not {"distance", "points"} <= set(value)
        or set(value) - {"distance", "points", "text"}
    ):
        raise InputError(
            "must be a dict with keys 'distance' (m), 'points' (2, 3) m and optional 'text'",
            field=field,
        )
    d = _array([value["distance"]], f"{field}.distance", "(1,)")
    pts = _array(value["points"], f"{field}.points", "(2, 3)")
    text = _label(value.get("text", _closest_text(float(d[0]))), f"{field}.text")
    return float(d[0]), pts, text


def _hull(pts: FloatArray, max_points: int, seed: int) -> tuple[FloatArray, NDArray[np.intp]]:
    """The convex hull of a body's points: its vertices (V, 3) (points of the body) and
    triangles (T, 3) (indices into them). Bodies of more than ``max_points`` points are
    subsampled first (seeded); flat or tiny ones are joggled by qhull (``QJ``)."""
    from scipy.spatial import ConvexHull, QhullError

    (k,) = _subsample([pts.shape[0]], max(max_points, 4), seed=seed)
    sub = pts[k]
    if sub.shape[0] < 4:
        sub = np.concatenate([sub] * 4)[:4]
    try:
        hull = ConvexHull(sub)
    except QhullError:
        hull = ConvexHull(sub, qhull_options="QJ")
    used = np.unique(hull.simplices)
    remap = np.full(sub.shape[0], -1, dtype=np.intp)
    remap[used] = np.arange(used.shape[0])
    return sub[used], remap[hull.simplices]


def _check_animation(
    animation: Any, max_body_points: int
) -> tuple[list[tuple[str, FloatArray, str | None, NDArray[np.intp]]], list[_Plan], int]:
    """Validate the animation dict; return (bodies as hulls, plans, active plan index)."""
    if not isinstance(animation, Mapping):
        raise InputError(
            "must be a dict with keys 'bodies' and 'poses', 'times' (one plan) or 'plans'",
            field="animation",
            value=type(animation).__name__,
        )
    single = {"bodies", "poses", "times", "name", "closest"}
    multi = {"bodies", "plans", "active"}
    if "plans" in animation:
        extra = sorted(set(animation) - multi)
        missing = [k for k in ("bodies",) if k not in animation]
    else:
        extra = sorted(set(animation) - single)
        missing = [k for k in ("bodies", "poses", "times") if k not in animation]
    if missing:
        raise InputError(f"missing key(s) {missing}", field="animation")
    if extra:
        raise InputError(f"unknown key(s) {extra}", field="animation")
    bodies = _point_sets(animation["bodies"], "animation.bodies", "body", min_points=1)
    if not bodies:
        raise InputError("needs at least one body", field="animation.bodies")
    plans: list[_Plan] = []
    if "plans" in animation:
        items = animation["plans"]
        if isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Sequence) or not items:
            raise InputError("must be a non-empty list of plan dicts", field="animation.plans")
        for i, item in enumerate(items):
            f = f"animation.plans[{i}]"
            if not isinstance(item, Mapping):
                raise InputError("must be a dict with keys 'name', 'poses', 'times'", field=f)
            missing = [k for k in ("name", "poses", "times") if k not in item]
            if missing:
                raise InputError(f"missing key(s) {missing}", field=f)
            extra = sorted(set(item) - {"name", "poses", "times", "closest"})
            if extra:
                raise InputError(f"unknown key(s) {extra}", field=f)
            name = _label(item["name"], f"{f}.name")
            poses, times = _check_poses(item["poses"], item["times"], f, bodies)
            plans.append(
                _Plan(name, poses, times, _check_closest(item.get("closest"), f"{f}.closest"))
            )
        active = animation.get("active", len(plans) - 1)
        if (
            isinstance(active, bool)
            or not isinstance(active, (int, np.integer))
            or not (0 <= active < len(plans))
        ):
            raise InputError(
                f"must be a plan index in [0, {len(plans) - 1}]",
                field="animation.active",
                value=active,
            )
    else:
        poses, times = _check_poses(animation["poses"], animation["times"], "animation", bodies)
        name = _label(animation.get("name", "plan"), "animation.name")
        plans.append(
            _Plan(name, poses, times, _check_closest(animation.get("closest"), "animation.closest"))
        )
        active = 0
    hulls = []
    for i, (name, pts, color) in enumerate(bodies):
        verts, tris = _hull(pts, max_body_points, seed=1 + i)
        hulls.append((name, verts, color, tris))
    return hulls, plans, int(active)


def _solids(value: Any) -> list[tuple[str, FloatArray, NDArray[np.intp], str]]:
    """Validate ``solids``: (name, vertices (V, 3) m, triangles (T, 3) int, color)."""
    out = []
    for i, (name, verts, tris, color) in enumerate(_entries(value, "solids", 4, "(name, V, T, c)")):
        nm = _label(name, f"solids[{i}].name")
        v = _array(verts, f"solids[{i}].vertices", "(V, 3)", f"solid {nm!r}")
        t = np.asarray(tris)
        if (
            t.ndim != 2
            or t.shape[1] != 3
            or t.shape[0] == 0
            or not np.issubdtype(t.dtype, np.integer)
            or t.min() < 0
            or t.max() >= v.shape[0]
        ):
            raise InputError(
                f"solid {nm!r}: must be (T, 3) integer indices into its {v.shape[0]} vertices",
                field=f"solids[{i}].triangles",
            )
        out.append((nm, v, t.astype(np.intp), _color(color, f"solids[{i}].color", nm)))
    return out


def _moving_points(bodies: Sequence[tuple[Any, ...]], poses: FloatArray) -> NDArray[np.float32]:
    """World coordinates of every body vertex at every frame: (F, sum Vb, 3) float32, m."""
    out = []
    for b, (_, pts, *_) in enumerate(bodies):
        rot = poses[:, b, :3, :3]  # (F, 3, 3)
        trans = poses[:, b, :3, 3]  # (F, 3)
        out.append(np.einsum("fij,nj->fni", rot, pts) + trans[:, None, :])
    return np.concatenate(out, axis=1).astype(np.float32)


def _marks(value: Any) -> list[tuple[str, str, FloatArray]]:
    items = _entries(value, "marks", 3, "(group, label, xyz (3,) m)")
    out = []
    for i, (group, label, xyz) in enumerate(items):
        g = _label(group, f"marks[{i}].group")
        lab = _label(label, f"marks[{i}].label")
        out.append((g, lab, _array(xyz, f"marks[{i}].xyz", "(3,)", f"mark {lab!r}")))
    return out


#: the direction every viewer looks from (towards the scene): from +x, -y, 45 degrees up
#: (the same for every cell, so that two cells' viewers compare at a glance)
_VIEW = np.array([1.0, -1.0, np.sqrt(2.0)]) / 2.0


def _camera(focus: FloatArray | None, lo: FloatArray, hi: FloatArray) -> dict[str, Any]:
    """The initial camera: from :data:`_VIEW` (the same for every cell), looking at the
    centroid of ``focus`` (P, 3) (robot bases, stations; else the box's centre), as close
    as lets the whole box fit the plot (:func:`_project`), so that the scene fills it.

    Plotly's camera lives in the scene's normalised box (the data box scaled to the
    aspect ratio, centred on 0).
    """
    span = np.maximum(hi - lo, 1e-9)
    ratio = span / span.max()
    mid = 0.5 * (lo + hi)
    c = np.zeros(3) if focus is None or focus.shape[0] == 0 else (
        (focus.mean(axis=0) - mid) / span * ratio)  # fmt: skip
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])  # fmt: skip
    up = {"x": 0.0, "y": 0.0, "z": 1.0}
    centre = {"x": float(c[0]), "y": float(c[1]), "z": float(c[2])}
    dist = 3.0
    for d in np.arange(0.9, 3.0, 0.05):  # the nearest eye that shows every corner
        eye = c + d * _VIEW
        cam = {"eye": dict(zip("xyz", map(float, eye), strict=True)), "center": centre, "up": up}
        xy = _project(cam, corners, lo, hi)
        if np.all(np.abs(xy[:, 0]) < 0.5 * _PLOT_W) and np.all(np.abs(xy[:, 1]) < 0.45 * _PLOT_PX):
            dist = float(d)
            break
    eye = c + dist * _VIEW
    return {"eye": dict(zip("xyz", map(float, eye), strict=True)), "center": centre, "up": up}


#: the labels' leader lengths tried, px, and the turns of their direction tried, degrees
_LEADS = (45.0, 75.0, 105.0, 140.0, 180.0, 230.0, 290.0)
_TURNS = (0.0, 25.0, -25.0, 50.0, -50.0, 80.0, -80.0, 120.0, -120.0, 180.0)
#: the plot's drawing height and width assumed when placing labels and fitting the
#: camera (a window of 1200 x 900 px, less the legend, title and slider), px
_PLOT_PX = 700.0
_PLOT_W = 950.0
#: px per unit of a point's offset over its depth in the initial view: measured on the
#: demo's viewer in a 1200 x 900 window (stations drawn where predicted within ~10 px)
_FOCAL_PX = 676.0


def _project(
    camera: Mapping[str, Any], pts: FloatArray, lo: FloatArray, hi: FloatArray
) -> FloatArray:
    """Screen positions (N, 2), px, y up, of world points (N, 3) m under plotly's camera
    (its eye, centre and up in the scene's normalised box; perspective): an estimate of
    where the initial view draws them, for placing labels."""
    span = np.maximum(hi - lo, 1e-9)
    p = (pts - 0.5 * (lo + hi)) / span * (span / span.max())
    eye = np.array([camera["eye"][k] for k in "xyz"])
    c = np.array([camera.get("center", {}).get(k, 0.0) for k in "xyz"])
    up = np.array([camera.get("up", {}).get(k, float(k == "z")) for k in "xyz"])
    f = (c - eye) / np.linalg.norm(c - eye)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = p - eye
    depth = np.maximum(d @ f, 1e-6)
    return np.stack([(d @ r) / depth, (d @ u) / depth], axis=1) * _FOCAL_PX


def _on_triangles(verts: FloatArray, tris: NDArray[np.intp], n: int = 10) -> FloatArray:
    """Points (T * n(n+1)/2, 3) spread over each triangle (a barycentric grid of ``n``
    steps): where a solid is drawn, for labels to keep off."""
    ij = [(i, j) for i in range(n) for j in range(n - i)]
    w = np.array([[(i + 1 / 3) / n, (j + 1 / 3) / n] for i, j in ij])
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    pts = a[:, None] + w[None, :, :1] * (b - a)[:, None] + w[None, :, 1:] * (c - a)[:, None]
    return pts.reshape(-1, 3)


def _obstacles(parts: Sequence[FloatArray]) -> FloatArray | None:
    """The points labels keep off, (P, 3) m, or None."""
    parts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in parts if len(p)]
    return np.concatenate(parts) if parts else None


def _overlap(a: tuple[float, ...], b: tuple[float, ...], pad: float = 0.0) -> bool:
    """Whether two boxes (x0, y0, x1, y1) overlap, or come closer than ``pad``."""
    return a[0] < b[2] + pad and b[0] < a[2] + pad and a[1] < b[3] + pad and b[1] < a[3] + pad


def _annotations(
    labels: Sequence[tuple[str, FloatArray, str, int]],
    camera: Mapping[str, Any],
    lo: FloatArray,
    hi: FloatArray,
    avoid: Sequence[FloatArray] = (),
    bodies: FloatArray | None = None,
) -> list[dict[str, Any]]:
    """Scene annotations of ``labels`` (text, anchor (3,) m, colour, font size px): each a
    box off its anchor, joined to it by a leader line, placed so that no two boxes overlap
    and none covers an anchor, an ``avoid`` point or a point of ``bodies`` (P, 3) m (the
    solids and clouds, the robot at its first frame) in the initial view.

    A label leaves its anchor away from the centre of all the anchors on screen (a label
    at the centre, the robot base's, takes the widest gap between the others); the first
    leader length and turn that keep its box clear of those placed before is taken."""
    if not labels:
        return []
    anchors = np.array([a for _, a, _, _ in labels], dtype=np.float64)
    pts = np.vstack([anchors, *[np.asarray(a, dtype=np.float64)[None] for a in avoid]])
    scr = _project(camera, pts, lo, hi)
    at, kept = scr[: len(labels)], scr[len(labels) :]
    centre = at.mean(axis=0)
    angles = np.arctan2(*(at - centre).T[::-1])
    boxes: list[tuple[float, float, float, float]] = []
    for x, y in at:  # every anchor stays visible: a small box around it
        boxes.append((x - 6, y - 6, x + 6, y + 6))
    for x, y in kept:  # the clearance's text, to the right of its point
        boxes.append((x - 6, y - 12, x + 260, y + 12))
    body_xy = np.zeros((0, 2)) if bodies is None else _project(camera, bodies, lo, hi)

    def on_body(box: tuple[float, float, float, float]) -> bool:
        x, y = body_xy[:, 0], body_xy[:, 1]
        return bool(np.any((x > box[0]) & (x < box[2]) & (y > box[1]) & (y < box[3])))

    out = []
    for k, (text, anchor, color, size) in enumerate(labels):
        w, h = 0.62 * size * len(text) + 10, size + 10
        v = at[k] - centre
        if np.hypot(*v) < 30:  # at the centre: the widest gap between the other labels
            others = np.sort(np.delete(angles, k)) if len(labels) > 1 else np.array([0.0])
            gaps = np.diff(np.append(others, others[0] + 2 * np.pi))
            base = others[int(np.argmax(gaps))] + 0.5 * float(gaps.max())
        else:
            base = float(np.arctan2(v[1], v[0]))
        best = None
        for lead in _LEADS:
            for turn in _TURNS:
                a = base + np.radians(turn)
                cx, cy = at[k] + lead * np.array([np.cos(a), np.sin(a)])
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                clear = not any(_overlap(box, b, 4.0) for b in boxes) and not on_body(box)
                if clear or best is None:
                    best = (box, cx - at[k][0], cy - at[k][1])
                if clear:
                    break
            else:
                continue
            break
        assert best is not None
        box, dx, dy = best
        boxes.append(box)
        out.append(
            {
                "x": float(anchor[0]), "y": float(anchor[1]), "z": float(anchor[2]),
                "text": plotly_text(text), "showarrow": True, "arrowhead": 0,
                "arrowwidth": 1.2, "arrowcolor": color, "ax": float(dx), "ay": float(-dy),
                "font": {"size": size, "color": color}, "bgcolor": "rgba(255,255,255,0.85)",
                "bordercolor": color, "borderwidth": 1, "borderpad": 2,
            }
        )  # fmt: skip
    return out


def write_viewer(
    path: str | os.PathLike[str],
    *,
    clouds: Sequence[tuple[str, ArrayLike, Color]],
    trajectories: Sequence[tuple[str, ArrayLike, Color]],
    animation: Mapping[str, Any] | None = None,
    marks: Sequence[tuple[str, str, ArrayLike]] = (),
    label_clouds: bool = True,
    camera_focus: ArrayLike | None = None,
    title: str = "cloudtraj viewer",
    max_points: int = 30000,
    max_body_points: int = 5000,
    solids: Sequence[tuple[str, ArrayLike, ArrayLike, Color]] = (),
) -> None:
    """Write a self-contained interactive HTML viewer of a workcell and its trajectories.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.html`` file (written atomically).
    clouds : list of (name, points, color)
        Static scene clouds (machines, robot base). ``points`` : (N, 3) float, m, world
        frame; ``color`` : a matplotlib/CSS color. Subsampled (seeded, proportionally) to
        at most ``max_points`` points in total.
    trajectories : list of (label, xyz, color)
        Tool paths drawn as 3-D lines; ``xyz`` : (K, 3) float, m.
    animation : dict, optional
        Moving bodies (robot links, tool) along one or more plans:

        - ``"bodies"`` : list of (name, points (Nb, 3) float m in the body frame, color),
          each drawn as a solid, lit: the convex hull of its points (of at most
          ``max_body_points`` of them);
        - one plan: ``"poses"`` : (F, B, 4, 4) float, world pose of each of the B bodies
          at each of the F frames (translation in m); ``"times"`` : (F,) float, s,
          strictly increasing; optional ``"name"`` (str) and ``"closest"``;
        - or several: ``"plans"`` : list of dicts with ``"name"``, ``"poses"``,
          ``"times"`` and optional ``"closest"``, and ``"active"`` : the index shown
          first (default: the last).

        ``"closest"`` is ``{"distance": m, "points": (2, 3) m, "text": str}``: the least
        clearance of the plan (the verification's figure), drawn as a segment between
        ``points`` labelled ``text`` (default ``"clearance <distance> mm"``). Rendered as
        plotly frames with Play/Pause and a time slider; with several plans a selector
        above the plot picks the plan animated, and the plan's name is shown above the plot
        and in the title. Playback runs at real time (frame duration = mean frame
        spacing, >= 20 ms).
    marks : list of (group, label, xyz)
        Points marked and labelled in 3-D (stations, approach points): one legend entry
        and marker symbol per group; ``xyz`` : (3,) float, m.
    label_clouds : bool
        Label each static cloud and solid with its name: a box off the body, joined to
        its top centre by a leader line (an SVG annotation, drawn above the scene: never
        hidden by a body); the marks get such labels too, whatever this says.
    camera_focus : (P, 3) float, m, optional
        Points the initial camera looks at (robot base, stations): their centroid, from
        +x, -y and 45 degrees up as every viewer (else the centre of the box), as near as
        shows the whole box.
    title : str
        Plot and page title.
    max_points : int
        Maximum number of static cloud points in total.
    max_body_points : int
        Maximum number of points of each animated body (seeded subsample) from which its
        convex hull is drawn.

    Notes
    -----
    The axis ranges are fixed to the bounds of everything shown (over all frames) and the
    aspect ratio equals the data ranges, so the scale is equal on x, y, z and does not
    change while the animation plays. The page holds plotly.js and the figure gzipped
    (base64), unpacked by the browser (``DecompressionStream``: Chromium 80, Firefox 113,
    Safari 16.4 or later); with float32 coordinates and bodies drawn as hulls the demo's
    viewer (30k cloud points, 4 plans of 31 frames) is about 2.8 MB, 2 MB of it plotly.js.
    ``<body>`` gets ``data-rendered`` (traces), ``data-frames`` (frames of the plan
    shown), ``data-plans`` and ``data-plan`` (the name of the plan shown) once drawn.

    solids : list of (name, vertices, triangles, color)
        Static solids (machines modelled as boxes and cylinders), drawn lit:
        ``vertices`` (V, 3) float, m; ``triangles`` (T, 3) int indices into them. One
        legend entry per name (parts of one machine share it) and a 3-D label, as clouds.

    Raises
    ------
    InputError
        Wrong shapes, NaN/inf, bad colors, poses that are not rigid transforms, times that
        do not increase, or nothing to show.
    """
    import plotly.graph_objects as go
    import plotly.io as pio

    path = _check_path(path)
    if not isinstance(title, str):
        raise InputError("title must be a str", value=title)
    max_points = _positive_int(max_points, "max_points")
    max_body_points = _positive_int(max_body_points, "max_body_points")
    cl = _point_sets(clouds, "clouds", "cloud")
    tr = _point_sets(trajectories, "trajectories", "trajectory", min_points=1)
    mk = _marks(marks)
    focus = None if camera_focus is None else _array(camera_focus, "camera_focus", "(P, 3)")
    anim = None if animation is None else _check_animation(animation, max_body_points)
    so = _solids(solids)
    if not any(p.shape[0] for _, p, _ in cl) and not tr and anim is None and not mk and not so:
        raise InputError("nothing to show: clouds and trajectories are empty, no animation")

    picks = _subsample([p.shape[0] for _, p, _ in cl], max_points)
    cl = [(n, p[k], c) for (n, p, c), k in zip(cl, picks, strict=True)]

    traces: list[Any] = []
    bounds: list[NDArray[Any]] = []
    label_xyz, label_text, label_color = [], [], []
    for name, pts, color in cl:
        if not pts.shape[0]:
            continue
        p32 = pts.astype(np.float32)
        bounds.append(p32)
        traces.append(
            go.Scatter3d(
                x=p32[:, 0],
                y=p32[:, 1],
                z=p32[:, 2],
                mode="markers",
                name=plotly_text(name),
                marker={"size": 1.5, "color": color},
                hoverinfo="name",
            )
        )
        top = pts[:, 2].max()
        label_xyz.append([*np.median(pts[:, :2], axis=0), top + 0.15])
        label_text.append(name)
        label_color.append(color)
    for label, xyz, color in tr:
        p32 = xyz.astype(np.float32)
        bounds.append(p32)
        traces.append(
            go.Scatter3d(
                x=p32[:, 0],
                y=p32[:, 1],
                z=p32[:, 2],
                mode="lines",
                name=plotly_text(label),
                line={"width": 5, "color": color},
            )
        )
    shown: set[str] = set()
    for name, verts, tris, color in so:
        v32 = verts.astype(np.float32)
        bounds.append(v32)
        traces.append(
            go.Mesh3d(
                x=v32[:, 0],
                y=v32[:, 1],
                z=v32[:, 2],
                i=tris[:, 0].astype(np.int32),
                j=tris[:, 1].astype(np.int32),
                k=tris[:, 2].astype(np.int32),
                color=color,
                flatshading=True,
                lighting=_LIGHTING,
                lightposition=_LIGHT,
                name=plotly_text(name),
                legendgroup=plotly_text(name),
                showlegend=name not in shown,
                hoverinfo="name",
            )
        )
        if name not in shown:
            label_xyz.append([*np.median(verts[:, :2], axis=0), verts[:, 2].max() + 0.15])
            label_text.append(name)
            label_color.append(color)
        shown.add(name)
    # the labels: SVG annotations above the 3-D scene (never hidden by a body), each off
    # its body with a leader line to it (placed by _place_labels); machines and clouds
    # first, then the marks (stations)
    labels: list[tuple[str, FloatArray, str, int]] = []
    if label_clouds:
        named = zip(label_text, label_xyz, label_color, strict=True)
        labels += [(t, np.asarray(x, dtype=np.float64), str(c), 15) for t, x, c in named]
    groups = list(dict.fromkeys(g for g, _, _ in mk))
    for gi, group in enumerate(groups):
        members = [(lab, xyz) for g, lab, xyz in mk if g == group]
        xyz = np.array([m[1] for m in members])
        bounds.append(xyz.astype(np.float32))
        traces.append(
            go.Scatter3d(
                x=xyz[:, 0],
                y=xyz[:, 1],
                z=xyz[:, 2],
                mode="markers",
                name=plotly_text(group),
                hovertext=[plotly_text(m[0]) for m in members],
                hoverinfo="text",
                marker={
                    "size": 6,
                    "symbol": _MARK_SYMBOLS[gi % len(_MARK_SYMBOLS)],
                    "color": _MARK_COLORS[gi % len(_MARK_COLORS)],
                    "line": {"width": 1, "color": "#ffffff"},
                },
            )
        )
        tint = _MARK_COLORS[gi % len(_MARK_COLORS)]
        labels += [(m[0], np.asarray(m[1], dtype=np.float64), tint, 12) for m in members]

    frames: list[Any] = []
    avoid: list[FloatArray] = []
    obstacles: list[FloatArray] = [p[:: max(1, len(p) // 1500)] for _, p, _ in cl if len(p)]
    obstacles += [_on_triangles(v, t) for _, v, t, _ in so]
    layout_extra: dict[str, Any] = {}
    info: dict[str, Any] = {"plans": [], "active": 0, "robot": -1, "closest": -1}
    if anim is not None:
        bodies, plans, active = anim
        moving = [_moving_points(bodies, pl.poses) for pl in plans]  # each (F, P, 3)
        T0 = plans[active].poses[0]  # (B, 4, 4): the bodies where the viewer opens
        for b, (_, hv, _, ht) in enumerate(bodies):
            obstacles.append(_on_triangles(hv @ T0[b, :3, :3].T + T0[b, :3, 3], ht))
        for m in moving:
            bounds.append(m.reshape(-1, 3))
        # every body a solid: its convex hull, lit, one mesh for all of them
        offsets = np.cumsum([0] + [p.shape[0] for _, p, _, _ in bodies])
        tris = np.concatenate([t + o for (_, _, _, t), o in zip(bodies, offsets, strict=False)])
        face_colors = [c for _, _, c, t in bodies for _ in range(t.shape[0])]
        point_names = [plotly_text(n) for n, p, _, _ in bodies for _ in range(p.shape[0])]
        robot_index = len(traces)
        m0 = moving[active]
        traces.append(
            go.Mesh3d(
                x=m0[0, :, 0],
                y=m0[0, :, 1],
                z=m0[0, :, 2],
                i=tris[:, 0].astype(np.int32),
                j=tris[:, 1].astype(np.int32),
                k=tris[:, 2].astype(np.int32),
                facecolor=face_colors,
                flatshading=True,
                lighting=_LIGHTING,
                lightposition=_LIGHT,
                name="robot",
                showlegend=True,
                hovertext=point_names,
                hoverinfo="text",
            )
        )
        info["robot"] = robot_index
        info["active"] = active
        if any(pl.closest is not None for pl in plans):
            info["closest"] = len(traces)
            first = plans[active].closest
            cx = [] if first is None else first[1][:, 0].tolist()
            cy = [] if first is None else first[1][:, 1].tolist()
            cz = [] if first is None else first[1][:, 2].tolist()
            ctext = ["", gl_text(first[2])] if first is not None else []
            if first is not None:  # its text, right of its second point: kept clear
                avoid.append(np.asarray(first[1][1], dtype=np.float64))
            traces.append(
                go.Scatter3d(
                    x=cx,
                    y=cy,
                    z=cz,
                    mode="lines+markers+text",
                    name="least clearance",
                    text=ctext,
                    textposition="middle right",
                    line={"width": 6, "color": _CLOSEST_COLOR},
                    marker={"size": 4, "color": _CLOSEST_COLOR},
                    textfont={"size": 14, "color": _CLOSEST_COLOR},
                )
            )
        for k, (pl, m) in enumerate(zip(plans, moving, strict=True)):
            names = [f"p{k}f{i}" if len(plans) > 1 else f"f{i}" for i in range(len(pl.times))]
            frames += [
                go.Frame(
                    name=names[i],
                    traces=[robot_index],
                    data=[go.Mesh3d(x=mi[:, 0], y=mi[:, 1], z=mi[:, 2])],
                )
                for i, mi in enumerate(m)
            ]
            dt_ms = 1000.0 * float(np.mean(np.diff(pl.times))) if len(pl.times) > 1 else 100.0
            info["plans"].append(
                {
                    "name": pl.name,
                    "title_name": plotly_text(pl.name),
                    "frames": names,
                    "times": [f"{t:.2f}" for t in pl.times],
                    "dt_ms": max(20.0, dt_ms),
                    "closest": None
                    if pl.closest is None
                    else {
                        "x": pl.closest[1][:, 0].tolist(),
                        "y": pl.closest[1][:, 1].tolist(),
                        "z": pl.closest[1][:, 2].tolist(),
                        "text": ["", gl_text(pl.closest[2])],
                    },
                }
            )
        cur = info["plans"][active]
        still = {"mode": "immediate", "frame": {"duration": 0, "redraw": True}}
        still["transition"] = {"duration": 0}
        layout_extra["updatemenus"] = [
            {
                "type": "buttons",
                "direction": "left",
                "x": 0.0,
                "y": 0.0,
                "xanchor": "left",
                "yanchor": "top",
                "pad": {"t": 40, "r": 10},
                "showactive": False,
                "buttons": [
                    {
                        "label": "Play",
                        "method": "animate",
                        "args": [
                            cur["frames"],
                            {
                                "mode": "immediate",
                                "fromcurrent": True,
                                "frame": {"duration": cur["dt_ms"], "redraw": True},
                                "transition": {"duration": 0},
                            },
                        ],
                    },
                    {"label": "Pause", "method": "animate", "args": [[None], still]},
                ],
            }
        ]
        layout_extra["sliders"] = [
            {
                "active": 0,
                "x": 0.12,
                "y": 0.0,
                "len": 0.88,
                "xanchor": "left",
                "yanchor": "top",
                "pad": {"t": 30},
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "steps": [
                    {"label": lab, "method": "animate", "args": [[name], still]}
                    for name, lab in zip(cur["frames"], cur["times"], strict=True)
                ],
            }
        ]

    allpts = np.concatenate(bounds, axis=0).astype(np.float64)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    pad = 0.02 * max(float(np.max(hi - lo)), 1e-3)
    lo, hi = lo - pad, hi + pad
    axes = {
        f"{ax}axis": {"title": {"text": f"{ax} [m]"}, "range": [lo[i], hi[i]]}
        for i, ax in enumerate("xyz")
    }
    span = hi - lo
    ratio = span / span.max()
    # the title wrapped (plotly does not), each line escaped; the plan animated on its own line
    lines = [plotly_text(x) for x in textwrap.wrap(title, _TITLE_WIDTH)] or [""]
    if info["plans"]:
        lines.append(f"animated: {info['plans'][info['active']]['title_name']}")
    fig = go.Figure(data=traces, frames=frames or None)
    camera = _camera(focus, lo, hi)
    fig.update_layout(
        title={"text": "<br>".join(lines)},
        scene={
            "aspectmode": "manual",
            "aspectratio": {"x": ratio[0], "y": ratio[1], "z": ratio[2]},
            "camera": camera,
            "annotations": _annotations(labels, camera, lo, hi, avoid, _obstacles(obstacles)),
            **axes,
        },
        legend={"itemsizing": "constant"},
        margin={"l": 0, "r": 0, "t": 16 + 24 * len(lines), "b": 0},
        **layout_extra,
    )
    info["title"] = "<br>".join(lines[: len(lines) - bool(info["plans"])])
    # The page's own script: every string in it is a JSON literal escaped for <script>.
    script = _POST_SCRIPT.replace("{info}", script_json(info)).replace("{plot_id}", DIV_ID)
    bar = ""
    if info["plans"]:
        options = "".join(
            f'<option value="{k}"{" selected" if k == info["active"] else ""}>'
            f"{html_text(p['name'])}</option>"
            for k, p in enumerate(info["plans"])
        )
        bar = (
            '<div style="font-family:sans-serif;padding:6px 10px">'
            f'<label for="{PLAN_SELECT_ID}"><b>Animated plan:</b></label> '
            f'<select id="{PLAN_SELECT_ID}">{options}</select> '
            f'<span id="{PLAN_NAME_ID}" style="font-weight:bold;margin-left:1em">'
            f"{html_text(info['plans'][info['active']]['name'])}</span></div>"
        )
    # plotly.js and the figure's JSON gzipped in the page (4.8 MB -> 2 MB for plotly.js)
    # and unpacked by the browser (DecompressionStream): base64 holds no markup
    add_frames = "await Plotly.addFrames(plotDiv, fig.frames);" if frames else ""
    text = _PAGE.format(
        title=html_text(title),
        bar=bar,
        div=DIV_ID,
        figure=pack_text(pio.to_json(fig, validate=False)),
        bundle=plotly_bundle(),
        unpack=UNPACK_JS,
        config=script_json({"displaylogo": False, "responsive": True}),
        add_frames=add_frames,
        post_script=script,
    )
    atomic_write_text(path, text)
    log.debug(
        "wrote viewer %s: %d traces, %d frames, %.1f MB",
        path,
        len(traces),
        len(frames),
        len(text) / 1e6,
    )


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8" /><title>{title}</title>
<style>html, body {{ height: 100%; margin: 0; }}
body {{ display: flex; flex-direction: column; }}
#{div} {{ flex: 1 1 auto; min-height: 480px; width: 100%; }}</style></head>
<body>{bar}
<div id="{div}" class="plotly-graph-div"></div>
<script type="text/javascript">
(async function () {{
{unpack}
    const code = document.createElement("script");
    code.text = await unpack("{bundle}");
    document.head.appendChild(code);
    const fig = JSON.parse(await unpack("{figure}"));
    const plotDiv = document.getElementById("{div}");
    await Plotly.newPlot(plotDiv, fig.data, fig.layout, {config});
    {add_frames}
    {post_script}
}})();
</script>
</body>
</html>
"""


def _closest_text(distance: float) -> str:
    return f"clearance {1000.0 * distance:.1f} mm"
