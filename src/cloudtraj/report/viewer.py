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

import html
import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj.errors import InputError
from cloudtraj.report.figures import (
    Color,
    _array,
    _check_path,
    _point_sets,
    _positive_int,
    _subsample,
)

__all__ = ["write_viewer", "DIV_ID"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: id of the plot's ``<div>`` (fixed, so the same input gives the same file).
DIV_ID = "cloudtraj-viewer"

# Tolerance on the rigid-transform check of animation poses.
_POSE_TOL = 1e-4

_POST_SCRIPT = """
var gd = document.getElementById('{plot_id}');
function cloudtrajMark() {
    var n = String((gd.data || []).length);
    var nf = String(((gd._transitionData || {})._frames || []).length);
    var gl = document.querySelector('#{plot_id} .gl-container canvas') ? '1' : '0';
    document.body.setAttribute('data-rendered', n);
    document.body.setAttribute('data-frames', nf);
    document.body.setAttribute('data-webgl', gl);
}
cloudtrajMark();
gd.on('plotly_afterplot', cloudtrajMark);
"""


def _check_animation(
    animation: Any, max_body_points: int
) -> tuple[list[tuple[str, FloatArray, str | None]], FloatArray, FloatArray]:
    """Validate the animation dict; return (bodies subsampled, poses (F, B, 4, 4), times)."""
    if not isinstance(animation, Mapping):
        raise InputError(
            "must be a dict with keys 'bodies', 'poses', 'times'",
            field="animation",
            value=type(animation).__name__,
        )
    missing = [k for k in ("bodies", "poses", "times") if k not in animation]
    if missing:
        raise InputError(f"missing key(s) {missing}", field="animation")
    extra = sorted(set(animation) - {"bodies", "poses", "times"})
    if extra:
        raise InputError(f"unknown key(s) {extra}", field="animation")
    bodies = _point_sets(animation["bodies"], "animation.bodies", "body", min_points=1)
    if not bodies:
        raise InputError("needs at least one body", field="animation.bodies")
    poses = _array(animation["poses"], "animation.poses", "(F, B, 4, 4)")
    times = _array(animation["times"], "animation.times", "(F,)")
    n_frames, n_bodies = poses.shape[:2]
    if n_frames == 0:
        raise InputError("needs at least one frame", field="animation.poses")
    if n_bodies != len(bodies):
        raise InputError(
            f"has {n_bodies} bodies on axis 1 but animation.bodies has {len(bodies)}",
            field="animation.poses",
        )
    if times.shape[0] != n_frames:
        raise InputError(
            f"has {times.shape[0]} times but animation.poses has {n_frames} frames",
            field="animation.times",
        )
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f"must be strictly increasing (times[{k}] = {times[k]:g} <= "
            f"times[{k - 1}] = {times[k - 1]:g})",
            field="animation.times",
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
            field=f"animation.poses[{f}, {b}]",
        )
    picked = []
    rng_seed = 1
    for i, (name, pts, color) in enumerate(bodies):
        (k,) = _subsample([pts.shape[0]], max_body_points, seed=rng_seed + i)
        picked.append((name, pts[k], color))
    return picked, poses, times


def _moving_points(
    bodies: Sequence[tuple[str, FloatArray, str | None]], poses: FloatArray
) -> NDArray[np.float32]:
    """World coordinates of every body point at every frame: (F, sum Nb, 3) float32, m."""
    out = []
    for b, (_, pts, _) in enumerate(bodies):
        rot = poses[:, b, :3, :3]  # (F, 3, 3)
        trans = poses[:, b, :3, 3]  # (F, 3)
        out.append(np.einsum("fij,nj->fni", rot, pts) + trans[:, None, :])
    return np.concatenate(out, axis=1).astype(np.float32)


def write_viewer(
    path: str | os.PathLike[str],
    *,
    clouds: Sequence[tuple[str, ArrayLike, Color]],
    trajectories: Sequence[tuple[str, ArrayLike, Color]],
    animation: Mapping[str, Any] | None = None,
    title: str = "cloudtraj viewer",
    max_points: int = 30000,
    max_body_points: int = 300,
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
        Moving bodies (robot links, tool):

        - ``"bodies"`` : list of (name, points (Nb, 3) float m in the body frame, color),
          each subsampled to at most ``max_body_points`` points;
        - ``"poses"`` : (F, B, 4, 4) float, world pose of each of the B bodies at each of
          the F frames (homogeneous transforms, translation in m);
        - ``"times"`` : (F,) float, s, strictly increasing.

        Rendered as plotly frames with a Play/Pause button and a time slider; all moving
        points are one Scatter3d trace, colored per body. Playback runs at real time
        (frame duration = mean frame spacing, at least 20 ms).
    title : str
        Plot and page title.
    max_points : int
        Maximum number of static cloud points in total.
    max_body_points : int
        Maximum number of points per animated body.

    Notes
    -----
    The axis ranges are fixed to the bounds of everything shown (over all frames) and
    ``scene.aspectmode="data"``, so the scale is equal on x, y, z and does not change
    while the animation plays. float32 coordinates (0.1 mm resolution over tens of m) keep
    the file small: about 7 MB for 30k cloud points and 40 frames of 2k moving points,
    most of it plotly.js.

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
    anim = None if animation is None else _check_animation(animation, max_body_points)
    if not any(p.shape[0] for _, p, _ in cl) and not tr and anim is None:
        raise InputError("nothing to show: clouds and trajectories are empty, no animation")

    picks = _subsample([p.shape[0] for _, p, _ in cl], max_points)
    cl = [(n, p[k], c) for (n, p, c), k in zip(cl, picks, strict=True)]

    traces: list[Any] = []
    bounds: list[NDArray[Any]] = []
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
                name=name,
                marker={"size": 1.5, "color": color},
                hoverinfo="name",
            )
        )
    for label, xyz, color in tr:
        p32 = xyz.astype(np.float32)
        bounds.append(p32)
        traces.append(
            go.Scatter3d(
                x=p32[:, 0],
                y=p32[:, 1],
                z=p32[:, 2],
                mode="lines",
                name=label,
                line={"width": 5, "color": color},
            )
        )

    frames: list[Any] = []
    layout_extra: dict[str, Any] = {}
    if anim is not None:
        bodies, poses, times = anim
        moving = _moving_points(bodies, poses)  # (F, P, 3)
        bounds.append(moving.reshape(-1, 3))
        point_colors = np.concatenate([[c] * p.shape[0] for _, p, c in bodies]).tolist()
        point_names = np.concatenate([[n] * p.shape[0] for n, p, _ in bodies]).tolist()
        robot_index = len(traces)
        traces.append(
            go.Scatter3d(
                x=moving[0, :, 0],
                y=moving[0, :, 1],
                z=moving[0, :, 2],
                mode="markers",
                name="robot",
                marker={"size": 2.5, "color": point_colors},
                hovertext=point_names,
                hoverinfo="text",
            )
        )
        names = [f"f{i}" for i in range(len(times))]
        frames = [
            go.Frame(
                name=names[i],
                traces=[robot_index],
                data=[go.Scatter3d(x=m[:, 0], y=m[:, 1], z=m[:, 2])],
            )
            for i, m in enumerate(moving)
        ]
        dt_ms = 1000.0 * float(np.mean(np.diff(times))) if len(times) > 1 else 100.0
        dt_ms = max(20.0, dt_ms)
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
                            None,
                            {
                                "mode": "immediate",
                                "fromcurrent": True,
                                "frame": {"duration": dt_ms, "redraw": True},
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
                    {"label": f"{t:.2f}", "method": "animate", "args": [[name], still]}
                    for name, t in zip(names, times, strict=True)
                ],
            }
        ]

    allpts = np.concatenate(bounds, axis=0).astype(np.float64)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    pad = 0.02 * max(float(np.max(hi - lo)), 1e-3)
    axes = {
        f"{ax}axis": {"title": {"text": f"{ax} [m]"}, "range": [lo[i] - pad, hi[i] + pad]}
        for i, ax in enumerate("xyz")
    }
    fig = go.Figure(data=traces, frames=frames or None)
    fig.update_layout(
        title={"text": title},
        scene={"aspectmode": "data", **axes},
        legend={"itemsizing": "constant"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        **layout_extra,
    )
    text = pio.to_html(
        fig,
        include_plotlyjs=True,
        full_html=True,
        div_id=DIV_ID,
        post_script=_POST_SCRIPT,
        config={"displaylogo": False, "responsive": True},
        default_height="90vh",
        default_width="100%",
        auto_play=False,
    )
    end_head = "</head>"
    if end_head in text:
        text = text.replace(end_head, f"<title>{html.escape(title)}</title>\n{end_head}", 1)
    atomic_write_text(path, text)
    log.debug(
        "wrote viewer %s: %d traces, %d frames, %.1f MB",
        path,
        len(traces),
        len(frames),
        len(text) / 1e6,
    )
