"""The chapter's case study (section 6.4) on a cell: cases, tables, comparisons, figures, report."""

from __future__ import annotations

import base64
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cloudtraj._capped import CAP_NOTE, at_cap
from cloudtraj._io import atomic_write_text
from cloudtraj.report._escape import html_text, md_text

log = logging.getLogger(__name__)

ALPHAS = (0.25, 0.5, 0.75)
VIA_PROFILES = ("quintic-via", "sextic-via", "bspline")
LABEL = {
    "quintic": "Original (quintic, no via-point)",
    "quintic-via": "Single via-point, two 5th-degree polynomials",
    "sextic-via": "Single via-point, 6th-degree polynomial",
    "bspline": "Multi via-point, 5th-degree B-spline",
}
COLORS = {
    "quintic": "tab:blue",
    "quintic-via": "tab:orange",
    "sextic-via": "tab:green",
    "bspline": "tab:red",
}


@dataclass
class CaseStudy:
    """All results of the demo: ``original`` and ``cases[(profile, alpha)]``."""

    original: Any
    cases: dict[tuple[str, float], Any]
    front: Any | None
    comparisons: list[tuple[str, str]]


def fmt_via(xyz: np.ndarray) -> str:
    if len(xyz) == 0:
        return "-"
    rows = ["(" + ", ".join(f"{v:.3f}" for v in p) + ")" for p in xyz]
    return "; ".join(rows)


def table_rows(study: CaseStudy, cell: Any = None) -> list[dict[str, Any]]:
    """One row per case, in the form of Tables 6.2/6.3 plus our clearance and feasibility.

    With the ``cell``, each row also says where the least clearance is: its pair
    (``min_clearance_pair``) and time (``min_clearance_time_s``), from the verification's
    own samples (:func:`~cloudtraj.planning.verify.least_clearance_profile`).
    """
    from cloudtraj.planning.verify import least_clearance_profile

    rows = []
    items = [(("quintic", None), study.original)] + list(study.cases.items())
    for (prof, a), r in items:
        where: dict[str, Any] = {}
        if cell is not None:
            least = least_clearance_profile(cell, r.trajectory)
            where = {
                "min_clearance_pair": list(least.pair),
                "min_clearance_time_s": least.time_s,
                # the collision query stops at its cap: a figure there means at least it
                "min_clearance_cap_m": float(cell.collision_model.max_distance),
            }
        rows.append(
            {
                "case": LABEL[prof],
                "profile": prof,
                "alpha": a,
                "jerk_rad2_s5": r.jerk_integral,
                "execution_time_s": r.execution_time_s,
                "via_points": fmt_via(r.via_points_xyz),
                "min_clearance_m": r.min_clearance_m,
                **where,
                "feasible": r.feasible,
                "collision_free": r.collision_free,
            }
        )
    return rows


#: Header of the results table: one unit per column, stated in the header.
TABLE_HEADER = (
    "Case",
    "α",
    "Jerk Σ∫q⃛² dt (rad²/s⁵)",
    "Execution time (s)",
    "Optimal via-points (wrist centre, m)",
    "Min clearance (m), where",
    "Collision-free",
    "Feasible",
)


def fmt_jerk(value: float) -> str:
    """The jerk integral in rad²/s⁵, as the table prints it (3 decimals)."""
    return f"{value:.3f}"


def _cell(text: str) -> str:
    """Text shown literally in a Markdown table cell (markup and '|' escaped, one line)."""
    return md_text(text)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The results table (Tables 6.2/6.3) as a GitHub-style Markdown table."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
    for r in rows:
        a = "-" if r["alpha"] is None else f"{r['alpha']:.2f}"
        clear = f"{r['min_clearance_m']:.4f}"
        if at_cap(r["min_clearance_m"], r.get("min_clearance_cap_m", math.inf)):
            clear = f"≥ {r['min_clearance_cap_m']:g} {CAP_NOTE}"
        if "min_clearance_pair" in r:
            p, q = r["min_clearance_pair"]
            clear += f" ({_cell(p)} vs {_cell(q)}, t = {r['min_clearance_time_s']:.3f} s)"
        lines.append(
            f"| {_cell(r['case'])} | {a} | {fmt_jerk(r['jerk_rad2_s5'])} | "
            f"{r['execution_time_s']:.3f} | "
            f"{r['via_points']} | {clear} | "
            f"{'yes' if r['collision_free'] else 'no'} | {'yes' if r['feasible'] else 'no'} |"
        )
    return "\n".join(lines)


def _pct(new: float, old: float) -> float:
    return 100.0 * (new - old) / old if old else float("nan")


def comparisons(study: CaseStudy, alpha: float = 0.5) -> list[tuple[str, str]]:
    """The chapter's stated comparisons, computed from our results at one α."""
    o = study.original
    qv = study.cases.get(("quintic-via", alpha))
    sx = study.cases.get(("sextic-via", alpha))
    bs = study.cases.get(("bspline", alpha))
    out: list[tuple[str, str]] = []
    if qv is not None:
        out.append(
            (
                "Jerk of the via-point quintic vs the original (chapter: −39.78 %)",
                f"{_pct(qv.jerk_integral, o.jerk_integral):+.2f} %",
            )
        )
        out.append(
            (
                "TCP path length of the via-point quintic vs the original (chapter: −36 %)",
                f"{_pct(qv.tcp_path_length_m, o.tcp_path_length_m):+.2f} %",
            )
        )
    if qv is not None and sx is not None:
        out.append(
            (
                "Execution time of the sextic vs the via-point quintic (chapter: −11.1 %)",
                f"{_pct(sx.execution_time_s, qv.execution_time_s):+.2f} %",
            )
        )
        out.append(
            (
                "Jerk of the sextic vs the via-point quintic (chapter: about ×2)",
                f"×{sx.jerk_integral / qv.jerk_integral:.2f}",
            )
        )
        out.append(
            (
                "TCP path length of the sextic vs the via-point quintic (chapter: +24.48 %)",
                f"{_pct(sx.tcp_path_length_m, qv.tcp_path_length_m):+.2f} %",
            )
        )
    if sx is not None and bs is not None:
        out.append(
            (
                "Jerk of the B-spline vs the sextic (chapter: −69.9 %)",
                f"{_pct(bs.jerk_integral, sx.jerk_integral):+.2f} %",
            )
        )
        out.append(
            (
                "TCP path length of the B-spline vs the sextic (chapter: −2.9 %)",
                f"{_pct(bs.tcp_path_length_m, sx.tcp_path_length_m):+.2f} %",
            )
        )
    feas = [(k, r) for k, r in study.cases.items() if r.feasible and k[1] == 0.75]
    if feas:
        (prof, a), r = min(feas, key=lambda kv: kv[1].objective)
        out.append(
            (
                "Best case at α = 0.75, least eq. 6.2 objective (chapter: B-spline, 2.11 s)",
                f"{LABEL[prof]}: {r.execution_time_s:.3f} s, jerk {r.jerk_integral:.4g}",
            )
        )
    return out


#: Colours of the machines (muted, one each, cycling), of the paths (saturated) and of the
#: robot and its tool (orange, which no path and no machine uses).
MACHINE_COLORS = ("#9e9e9e", "#c9b27c", "#8fb3c9", "#c99a9a", "#9dc49d", "#b7a3cc")
PATH_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "#000080", "#006400")
ROBOT_COLOR = "#ff7f0e"
#: The robot's base (fixed, drawn with the machines): dark grey, apart from the moving arm
BASE_COLOR = "#3d3d3d"
TOOL_COLOR = "#b35806"
#: One colour per robot of a multi-robot cell (the first is ROBOT_COLOR), and its tool's.
ROBOT_COLORS = (ROBOT_COLOR, "#1b9e77", "#7570b3", "#e7298a")
TOOL_COLORS = (TOOL_COLOR, "#0f5c45", "#45417a", "#8c1a55")


def machine_color(k: int) -> str:
    """The colour of the k-th machine of a cell."""
    return MACHINE_COLORS[k % len(MACHINE_COLORS)]


def machine_scene(cell: Any) -> tuple[list[Any], list[Any]]:
    """The machines for the viewer: (clouds, solids). A machine of boxes and cylinders is
    its solids; one with a mesh file or a scan is its points (and its primitive parts'
    solids): scans stay points."""
    clouds, solids = [], []
    for k, m in enumerate(cell.machines):
        color = machine_color(k)
        if not (getattr(m, "primitive", False) and m.solids):
            clouds.append((m.name, m.cloud.points, color))
        solids += [(m.name, v, t, color) for v, t in getattr(m, "solids", ())]
    return clouds, solids


def scene_clouds(cell: Any, q: np.ndarray) -> list[tuple[str, np.ndarray, str]]:
    """Machines, the robot's base and links and the tool at configuration q, in the cell frame."""
    out = [(m.name, m.cloud.points, machine_color(k)) for k, m in enumerate(cell.machines)]
    F = cell.robot.link_frames(q, cell.base)
    robot = [cl.transform(F[k]).points for k, cl in enumerate(cell.link_clouds) if cl is not None]
    if robot:
        out.append(("robot", np.concatenate(robot), ROBOT_COLOR))
    if cell.tool.cloud is not None:
        out.append((cell.tool.name, cell.tool.cloud.transform(F[-1]).points, TOOL_COLOR))
    return out


def clearance_marker(cell: Any, res: Any, dt: float = 0.001) -> tuple[Any, np.ndarray]:
    """The verification's least clearance of a plan, and a segment that shows where.

    The figure, its pair and its time are :func:`~cloudtraj.planning.verify.
    least_clearance_profile` on the verification's own samples (``dt``, 1 ms): the number
    the report, ``check`` and the plan's ``min_clearance_m`` give. The segment joins the
    pair's closest points of the drawn clouds at that time (to show where; its length is
    the sampled clouds' distance, not the figure).

    Returns
    -------
    least : LeastClearance
    points : (2, 3) float, m, cell frame
        The robot/tool point and the point of what it comes closest to.
    """
    from scipy.spatial import cKDTree

    from cloudtraj.planning.verify import least_clearance_profile

    least = least_clearance_profile(cell, res.trajectory, dt)
    q = res.trajectory.sample(np.array([least.time_s])).q
    F = cell.robot.link_frames(q, cell.base)[0]  # (n + 2, 4, 4)
    n = cell.robot.n_joints
    clouds: dict[str, np.ndarray] = {m.name: m.cloud.points for m in cell.machines}
    if cell.link_clouds[0] is not None:
        clouds["base"] = cell.link_clouds[0].transform(F[0]).points
    for k in cell.body_frames:
        if k <= n and cell.link_clouds[k] is not None:
            clouds[cell.robot.link_names[k]] = cell.link_clouds[k].transform(F[k]).points
        elif k > n and cell.tool.cloud is not None:
            clouds[cell.tool.name] = cell.tool.cloud.transform(F[k]).points
    a, b = least.pair
    if a not in clouds or b not in clouds:
        p = F[-1][:3, 3]
        return least, np.stack([p, p])
    d, idx = cKDTree(clouds[b]).query(clouds[a])
    j = int(np.argmin(d))
    return least, np.stack([clouds[a][j], clouds[b][idx[j]]])


def lead_path(cell: Any, res: Any, dt: float = 0.02) -> np.ndarray:
    T = float(res.trajectory.duration)
    t = np.linspace(0, T, int(np.ceil(T / dt)) + 1)
    q = res.trajectory.sample(t).q
    P = cell.lead_point(q, res.lead)
    return (P @ cell.base[:3, :3].T) + cell.base[:3, 3]


def plan_figures(
    out: Path, cell: Any, named: list[tuple[str, Any]], *, prefix: str = ""
) -> dict[str, str]:
    """Jerk profiles, top and isometric maps and the viewer for a list of (label, result)."""
    from cloudtraj.report import figures
    from cloudtraj.report.viewer import write_viewer

    out.mkdir(parents=True, exist_ok=True)
    files = {}
    cases = []
    for label, r in named:
        t, s = r.sampled(0.005)
        cases.append((label, t, s.qddd))
    files["jerk"] = f"{prefix}jerk_profiles.png"
    figures.jerk_profiles(out / files["jerk"], cases, title="Jerk per joint")
    q0 = named[0][1].trajectory.sample(np.array([0.0])).q[0]
    clouds = scene_clouds(cell, q0)
    paths = [
        (label, lead_path(cell, r), PATH_COLORS[i % len(PATH_COLORS)])
        for i, (label, r) in enumerate(named)
    ]
    vias = [
        (
            f"{label} via-points",
            (np.asarray(r.via_points_xyz) @ cell.base[:3, :3].T) + cell.base[:3, 3],
        )
        for label, r in named
        if len(r.via_points_xyz)
    ]
    for view in ("top", "iso"):
        files[view] = f"{prefix}map_{view}.png"
        figures.cloud_map(
            out / files[view],
            clouds,
            paths,
            vias,
            view=view,
            title=f"Point-cloud map ({'top' if view == 'top' else 'isometric'} view)",
        )
    bodies = []
    for k, cl in enumerate(cell.link_clouds):
        if cl is not None and k > 0:
            bodies.append((cell.robot.link_names[k], cl.points, ROBOT_COLOR))
    if cell.tool.cloud is not None:
        bodies.append((cell.tool.name, cell.tool.cloud.points, TOOL_COLOR))
    plans = []
    for label, r in named:
        T = float(r.trajectory.duration)
        tt = np.linspace(0, T, 31 if len(named) > 1 else 41)
        least, pts = clearance_marker(cell, r)
        plans.append(
            {
                "name": label,
                "poses": cell.body_poses(r.trajectory.sample(tt).q),
                "times": tt,
                "closest": {"distance": least.clearance_m, "points": pts, "text": least.text()},
            }
        )
    static, solids = machine_scene(cell)
    if cell.link_clouds[0] is not None:
        static.append(("robot base", cell.link_clouds[0].transform(cell.base).points, BASE_COLOR))
    marks = [("stations (planned TCP)", name, st.tcp[:3, 3]) for name, st in cell.stations.items()]
    focus = np.vstack([cell.base[:3, 3]] + [st.tcp[:3, 3] for st in cell.stations.values()])
    files["viewer"] = f"{prefix}viewer.html"
    write_viewer(
        out / files["viewer"],
        clouds=static,
        trajectories=[(label, p, c) for label, p, c in paths],
        animation={"bodies": bodies, "plans": plans, "active": len(plans) - 1},
        marks=marks,
        camera_focus=focus,
        title=f"cloudtraj: {cell.name}",
        solids=solids,
    )
    return files


def _stop_if_interrupted(res: Any) -> None:
    """A plan cut short by Ctrl-C stops the study: it is not saved, and no report follows."""
    if getattr(res, "status", None) == "interrupted":
        raise KeyboardInterrupt


def run_case_study(
    cell: Any,
    out: Path,
    *,
    quick: bool,
    seed: int = 1,
    start: str = "M1",
    goal: str = "M2",
    progress: Callable[[str], None] | None = None,
    steps: Callable[[float, int], None] | None = None,
) -> CaseStudy:
    """Plan every case, write the tables, the figures, report.md/html and viewer.html.

    ``progress(message)`` is told each step as it starts; ``steps(done, total)`` how many
    of the ``total`` steps (the plans, then the figures) are done, fractionally within a
    plan (by its generations), for a bar with an ETA.

    Ctrl-C raises KeyboardInterrupt: the cases finished so far stay in ``out/cases``, the
    interrupted one is not saved, and no results.json or report is written.
    """
    from cloudtraj.planning.api import PlanOptions, plan
    from cloudtraj.report import figures

    opts = (
        PlanOptions(pop_size=24, generations=12, refine_iterations=40)
        if quick
        else PlanOptions(pop_size=64, generations=150, refine_iterations=300)
    )
    say = progress or (lambda msg: None)
    total = 1 + len(VIA_PROFILES) * len(ALPHAS) + 2  # the plans, the front, the figures
    done = [0]

    def step() -> None:
        done[0] += 1
        if steps is not None:
            steps(float(done[0]), total)

    def gens(g: int, n: int, *_: Any) -> None:
        if steps is not None:
            steps(done[0] + min(g / max(n, 1), 1.0), total)

    out.mkdir(parents=True, exist_ok=True)
    say("original trajectory (rest-to-rest quintic, planned blind to the machines)")
    from dataclasses import replace

    original = plan(
        cell,
        start,
        goal,
        profile="quintic",
        alpha=0.5,
        seed=seed,
        options=replace(opts, collision=False),
        progress=gens,
    )
    _stop_if_interrupted(original)
    step()
    original.save(out / "cases" / "original")
    cases: dict[tuple[str, float], Any] = {}
    for prof in VIA_PROFILES:
        for a in ALPHAS:
            say(f"{prof}, alpha = {a}")
            r = plan(
                cell, start, goal, profile=prof, alpha=a, n_via=4, seed=seed, options=opts,
                progress=gens,
            )  # fmt: skip
            _stop_if_interrupted(r)
            step()
            r.save(out / "cases" / f"{prof}_a{a}")
            cases[(prof, a)] = r
    say("time-jerk Pareto front (NSGA-II, B-spline)")
    front = plan(
        cell,
        start,
        goal,
        profile="bspline",
        n_via=4,
        alpha=0.75,
        seed=seed,
        pareto=True,
        options=opts,
        progress=gens,
    )
    _stop_if_interrupted(front)
    step()
    study = CaseStudy(original, cases, front, [])
    study.comparisons = comparisons(study)
    rows = table_rows(study, cell)
    atomic_write_text(
        out / "results.json",
        json.dumps(
            {
                "rows": rows,
                "comparisons": study.comparisons,
                "pareto_front": front.to_dict().get("pareto_front", []),
            },
            indent=2,
        )
        + "\n",
    )
    say("figures")
    named = [("original quintic", original)] + [
        (f"{p} α=0.75", cases[(p, 0.75)]) for p in VIA_PROFILES
    ]
    files = plan_figures(out, cell, named)
    files["jerk_single"] = "jerk_profiles_single.png"
    single = [(lbl, r.sampled(0.005)) for lbl, r in named[:3]]
    figures.jerk_profiles(
        out / files["jerk_single"],
        [(lbl, t, smp.qddd) for lbl, (t, smp) in single],
        title="Fig. 6.4: original, via-point quintic, sextic",
    )
    if front.front is not None and len(front.front):
        files["pareto"] = "pareto_front.png"
        # The front is recomputed over the candidates and the feasible alpha plans.
        marked = [
            (f"α={a}", cases[("bspline", a)].execution_time_s, cases[("bspline", a)].jerk_integral)
            for a in ALPHAS
            if cases[("bspline", a)].feasible
        ]
        figures.pareto_front(
            out / files["pareto"],
            front.front,
            marked,
            title="Time-jerk Pareto front (B-spline, 4 via-points)",
        )
    write_report(out, cell, study, rows, files, quick)
    step()
    return study


def write_report(
    out: Path,
    cell: Any,
    study: CaseStudy,
    rows: list[dict[str, Any]],
    files: dict[str, str],
    quick: bool,
) -> None:
    md = [
        f"# cloudtraj case study: {md_text(cell.name)}",
        "",
        "The chapter's M1 → M2 transfer (section 6.4) on the built-in cell, a reconstruction "
        "of the chapter's cell (not its measured data). Jerk is Σ_j ∫ q⃛_j² dt in rad²/s⁵; "
        "the via-points are wrist-centre positions in the robot base frame. Every plan was "
        "checked at 1 ms sampling with the precise collision phase.",
        "",
        f"Run: {'--quick' if quick else 'full'}.",
        "",
        "## Results (Tables 6.2 and 6.3)",
        "",
        markdown_table(rows),
        "",
        "## The chapter's comparisons, from our results (α = 0.5)",
        "",
        "| Comparison | Ours |",
        "|---|---|",
    ]
    md += [f"| {_cell(k)} | {_cell(v)} |" for k, v in study.comparisons]
    md += ["", "## Figures", ""]
    caps = {
        "jerk": "Jerk profiles (Fig. 6.4/6.7)",
        "jerk_single": "Single via-point jerk (Fig. 6.4)",
        "top": "Point-cloud map, top view (Fig. 6.1a/6.2)",
        "iso": "Point-cloud map, isometric (Fig. 6.3/6.5/6.6/6.8)",
        "pareto": "Time-jerk Pareto front with the three α solutions",
    }
    for key, cap in caps.items():
        if key in files:
            md += [f"### {cap}", "", f"![{cap}]({files[key]})", ""]
    md += [f"Interactive 3-D viewer: [{files['viewer']}]({files['viewer']})", ""]
    text = "\n".join(md)
    atomic_write_text(out / "report.md", text)
    atomic_write_text(out / "report.html", render_html(text, out))


_CSS = """
body { font-family: sans-serif; max-width: 1200px; margin: auto; padding: 0 1em; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #999; padding: 4px 8px; vertical-align: top; }
th { background: #eee; }
td { overflow-wrap: break-word; }
img { max-width: 100%; }
"""


def render_html(markdown: str, base: Path, title: str = "cloudtraj case study") -> str:
    """report.md as a self-contained HTML page (markdown-it-py, tables on).

    Local PNG images are embedded as ``data:`` URIs read from ``base``; raw HTML in the
    Markdown is escaped (``html=False``); ``title`` is the page's title (plain text).
    """
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    tokens = md.parse(markdown)
    for tok in tokens:
        for child in tok.children or ():
            if child.type == "image":
                src = str(child.attrs.get("src", ""))
                f = base / src
                if src.endswith(".png") and f.is_file():
                    data = base64.b64encode(f.read_bytes()).decode()
                    child.attrs["src"] = f"data:image/png;base64,{data}"
    body = md.renderer.render(tokens, md.options, {})
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'>"
        f"<title>{html_text(title)}</title>"
        f"<style>{_CSS}</style></head><body>\n{body}</body></html>\n"
    )
