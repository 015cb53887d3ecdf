"""The preview page of a segmented scan: one self-contained HTML file (plotly inline).

Each object in its own colour with its name; the floor, robot and outlier points that were
taken out greyed (click their legend entries to show or hide them); the robot drawn at its
scan pose; and a table of the steps, each with how many points it took out and why.
Every string from the user (the title, object names) is escaped for HTML; object names
are restricted to letters, digits, ``_``, ``.`` and ``-`` besides.

The page stays light whatever the scan's size (as the plan viewer's): the voxels drawn are
thinned on a coarser grid to at most :data:`MAX_PREVIEW_POINTS`, their coordinates rounded
to the millimetre, and plotly.js and the figure are gzipped in the page (base64) and
unpacked by the browser (``DecompressionStream``). The legend stands at the top left,
clear of plotly's toolbar.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._packed_html import UNPACK_JS, pack_text, plotly_bundle
from cloudtraj.scan.read import _pack
from cloudtraj.scan.segment import FLOOR, OUTLIER, ROBOT, Segmentation

__all__ = ["MAX_PREVIEW_POINTS", "preview_html"]

#: points drawn at most, over every trace (thinned on a coarser grid)
MAX_PREVIEW_POINTS = 60_000
#: the least points drawn of a trace that has them (a small object stays visible)
MIN_TRACE_POINTS = 300
_PALETTE = (
    "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#d62728",
    "#ff7f0e", "#7f7f7f",
)  # fmt: skip
PLOT_ID = "scan-preview"


def _thin(pts: NDArray[np.float64], cell: float, keep: int) -> NDArray[np.float64]:
    """One point of ``pts`` (m, 3) per cube of edge ``cell`` (the first in order), then
    evenly every k-th if still more than ``keep``."""
    if len(pts) <= keep:
        return pts
    if cell > 0:
        _, first = np.unique(_pack(np.floor(pts / cell).astype(np.int64)), return_index=True)
        pts = pts[np.sort(first)]
    if len(pts) > keep:
        pts = pts[np.round(np.linspace(0, len(pts) - 1, max(keep, 1))).astype(np.intp)]
    return pts


def _coarse_cell(sets: list[NDArray[np.float64]], size: float, budget: int) -> float:
    """The least multiple of the voxel edge ``size`` whose grid leaves at most ``budget``
    cubes over all point sets (each set thinned alone)."""
    k = 1
    while k < 64:
        n = sum(
            len(np.unique(_pack(np.floor(p / (k * size)).astype(np.int64)))) for p in sets if len(p)
        )
        if n <= budget:
            return k * size
        k = max(k + 1, int(k * (n / budget) ** 0.5))
    return k * size


def preview_html(
    seg: Segmentation, *, title: str, robot_points: NDArray[np.float64] | None = None
) -> str:
    """The preview page's HTML text."""
    c = seg.grid.centres()
    sets: list[tuple[str, NDArray[np.float64], dict[str, Any]]] = []
    for j, o in enumerate(seg.objects):
        colour = "#aaaaaa" if o.name == "clutter" else _PALETTE[j % len(_PALETTE)]
        sets.append((o.name, c[o.voxels], {"color": colour, "size": 2}))
    grey = {"floor": "#d0d0d0", "robot (removed)": "#909090", "outliers (removed)": "#ff9999"}
    removed = ((FLOOR, "floor"), (ROBOT, "robot (removed)"), (OUTLIER, "outliers (removed)"))
    for kind, label in removed:
        sets.append((label, c[seg.removed(kind)], {"color": grey[label], "size": 1.5}))
    if robot_points is not None and len(robot_points):
        sets.append(("robot at scan pose", robot_points, {"color": "#ff7f0e", "size": 2}))
    cell = _coarse_cell([p for _, p, _ in sets], seg.grid.size, MAX_PREVIEW_POINTS)
    thinned = [_thin(p, cell, MAX_PREVIEW_POINTS) for _, p, _ in sets]
    total = sum(len(p) for p in thinned) or 1
    data: list[dict[str, Any]] = []
    for (name, _, marker), p in zip(sets, thinned, strict=True):
        if not len(p):
            continue
        share = max(MIN_TRACE_POINTS, int(MAX_PREVIEW_POINTS * len(p) / total))
        p = _thin(p, 0.0, share)
        xyz = np.round(p, 3)
        data.append(
            {
                "type": "scatter3d", "mode": "markers", "name": html.escape(name),
                "x": xyz[:, 0].tolist(), "y": xyz[:, 1].tolist(), "z": xyz[:, 2].tolist(),
                "marker": marker, "hoverinfo": "name",
                "visible": "legendonly" if "outliers" in name else True,
            }
        )  # fmt: skip
    if seg.objects:
        tops = np.round(
            np.array([[*((o.lo[:2] + o.hi[:2]) / 2), o.hi[2] + 0.1] for o in seg.objects]), 3
        )
        data.append(
            {
                "type": "scatter3d", "mode": "text", "name": "names",
                "x": tops[:, 0].tolist(), "y": tops[:, 1].tolist(), "z": tops[:, 2].tolist(),
                "text": [html.escape(o.name) for o in seg.objects],
                "textfont": {"size": 14, "color": "#111"},
            }
        )  # fmt: skip
    layout = {
        "scene": {
            "aspectmode": "data",
            **{f"{a}axis": {"title": {"text": f"{a} (m)"}} for a in "xyz"},
            "camera": {"eye": {"x": 1.25, "y": -1.25, "z": 0.9}},
        },
        "margin": {"l": 0, "r": 0, "t": 10, "b": 0},
        "height": 720,
        # top left: plotly's toolbar stands at the top right and would cover the first entry
        "legend": {
            "itemsizing": "constant", "x": 0.0, "y": 1.0, "xanchor": "left", "yanchor": "top",
            "bgcolor": "rgba(255,255,255,0.8)",
        },
    }  # fmt: skip
    figure = json.dumps({"data": data, "layout": layout}, separators=(",", ":"))
    rows = "".join(
        f"<tr><td>{html.escape(s.name)}</td><td>{s.points:,}</td><td>{s.voxels:,}</td>"
        f"<td>{html.escape(s.why)}</td></tr>"
        for s in seg.steps
    )
    objs = "".join(
        f"<tr><td>{html.escape(o.name)}</td><td>{o.n_points:,}</td>"
        f"<td>{html.escape(json.dumps([round(float(v), 3) for v in o.lo]))}</td>"
        f"<td>{html.escape(json.dumps([round(float(v), 3) for v in o.hi]))}</td></tr>"
        for o in seg.objects
    )
    g = seg.grid
    t = html.escape(title)
    shown = sum(len(d["x"]) for d in data if d["mode"] == "markers")
    config = json.dumps({"displaylogo": False, "responsive": True})
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{t}: scan preview</title>
<style>body{{font-family:sans-serif;margin:1em}}table{{border-collapse:collapse;margin:.5em 0}}
td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}}</style></head><body>
<h2>{t}: scan preview</h2>
<p>{g.n_points + g.n_cropped:,} scan points read, {g.n_cropped:,} outside the crop box;
{g.n_points:,} in {len(g.keys):,} voxels of {g.size:g} m, {shown:,} of them drawn (one per
{cell:g} m cube at most). Cell frame: the robot's base frame.
Click a legend entry to show or hide it.</p>
<table><tr><th>step</th><th>points</th><th>voxels</th><th>why</th></tr>{rows}</table>
<table><tr><th>object</th><th>points</th><th>box min (m)</th><th>box max (m)</th></tr>{objs}</table>
<div id="{PLOT_ID}" style="height:720px; width:100%;"></div>
<script type="text/javascript">
(async function () {{
{UNPACK_JS}
    const code = document.createElement("script");
    code.text = await unpack("{plotly_bundle()}");
    document.head.appendChild(code);
    const fig = JSON.parse(await unpack("{pack_text(figure)}"));
    await Plotly.newPlot(document.getElementById("{PLOT_ID}"), fig.data, fig.layout, {config});
}})();
</script>
</body></html>
"""


def unpack_figure(page: str) -> dict[str, Any]:
    """The figure (``data``, ``layout``) packed in a preview page's text (for tests and
    tools)."""
    start = page.index('JSON.parse(await unpack("') + len('JSON.parse(await unpack("')
    packed = page[start : page.index('"', start)]
    out: dict[str, Any] = json.loads(gzip.decompress(base64.b64decode(packed)).decode("utf-8"))
    return out
