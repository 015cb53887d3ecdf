"""The chapter's case study (section 6.4) on a cell: cases, tables, comparisons, figures, report."""

from __future__ import annotations

import base64
import html
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cloudtraj._io import atomic_write_text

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


def table_rows(study: CaseStudy) -> list[dict[str, Any]]:
    """One row per case, in the form of Tables 6.2/6.3 plus our clearance and feasibility."""
    rows = []
    items = [(("quintic", None), study.original)] + list(study.cases.items())
    for (prof, a), r in items:
        rows.append(
            {
                "case": LABEL[prof],
                "profile": prof,
                "alpha": a,
                "jerk_e3": r.jerk_integral / 1e3,
                "execution_time_s": r.execution_time_s,
                "via_points": fmt_via(r.via_points_xyz),
                "min_clearance_m": r.min_clearance_m,
                "feasible": r.feasible,
                "collision_free": r.collision_free,
            }
        )
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| Case | α | Jerk ×10³ (rad²/s⁵) | Execution time (s) | Optimal via-points "
        "(wrist centre, m) | Min clearance (m) | Collision-free | Feasible |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a = "-" if r["alpha"] is None else f"{r['alpha']:.2f}"
        lines.append(
            f"| {r['case']} | {a} | {r['jerk_e3']:.4f} | {r['execution_time_s']:.3f} | "
            f"{r['via_points']} | {r['min_clearance_m']:.4f} | "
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


def scene_clouds(cell: Any, q: np.ndarray) -> list[tuple[str, np.ndarray, str]]:
    """Machines, the robot's base and links and the tool at configuration q, in the cell frame."""
    out = [(m.name, m.cloud.points, "0.55") for m in cell.machines]
    F = cell.robot.link_frames(q, cell.base)
    robot = [cl.transform(F[k]).points for k, cl in enumerate(cell.link_clouds) if cl is not None]
    if robot:
        out.append(("robot", np.concatenate(robot), "tab:orange"))
    if cell.tool.cloud is not None:
        out.append((cell.tool.name, cell.tool.cloud.transform(F[-1]).points, "tab:purple"))
    return out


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
    palette = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:brown", "tab:pink"]
    paths = [
        (label, lead_path(cell, r), palette[i % len(palette)]) for i, (label, r) in enumerate(named)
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
    best = named[-1][1]
    T = float(best.trajectory.duration)
    tt = np.linspace(0, T, 41)
    qq = best.trajectory.sample(tt).q
    bodies = []
    for k, cl in enumerate(cell.link_clouds):
        if cl is not None and k > 0:
            bodies.append((cell.robot.link_names[k], cl.points, "orange"))
    if cell.tool.cloud is not None:
        bodies.append((cell.tool.name, cell.tool.cloud.points, "purple"))
    poses = cell.body_poses(qq)
    static = [(m.name, m.cloud.points, "gray") for m in cell.machines]
    if cell.link_clouds[0] is not None:
        static.append(("robot base", cell.link_clouds[0].transform(cell.base).points, "orange"))
    files["viewer"] = f"{prefix}viewer.html"
    write_viewer(
        out / files["viewer"],
        clouds=static,
        trajectories=[(label, p, c) for label, p, c in paths],
        animation={"bodies": bodies, "poses": poses, "times": tt},
        title=f"cloudtraj: {cell.name}",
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
) -> CaseStudy:
    """Plan every case, write the tables, the figures, report.md/html and viewer.html.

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
    )
    _stop_if_interrupted(original)
    original.save(out / "cases" / "original")
    cases: dict[tuple[str, float], Any] = {}
    for prof in VIA_PROFILES:
        for a in ALPHAS:
            say(f"{prof}, alpha = {a}")
            r = plan(cell, start, goal, profile=prof, alpha=a, n_via=4, seed=seed, options=opts)
            _stop_if_interrupted(r)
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
    )
    _stop_if_interrupted(front)
    study = CaseStudy(original, cases, front, [])
    study.comparisons = comparisons(study)
    rows = table_rows(study)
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
    single = [(lbl, *r.sampled(0.005)) for lbl, r in named[:3]]
    figures.jerk_profiles(
        out / files["jerk_single"],
        [(lbl, t, smp.qddd) for lbl, t, smp in single],
        title="Fig. 6.4: original, via-point quintic, sextic",
    )
    if front.front is not None and len(front.front):
        files["pareto"] = "pareto_front.png"
        marked = [
            (f"α={a}", cases[("bspline", a)].execution_time_s, cases[("bspline", a)].jerk_integral)
            for a in ALPHAS
        ]
        figures.pareto_front(
            out / files["pareto"],
            front.front,
            marked,
            title="Time-jerk Pareto front (B-spline, 4 via-points)",
        )
    write_report(out, cell, study, rows, files, quick)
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
        f"# cloudtraj case study: {cell.name}",
        "",
        "The chapter's M1 → M2 transfer (section 6.4) on the built-in cell, a reconstruction "
        "of the chapter's cell (not its measured data). Jerk is Σ_j ∫ q⃛_j² dt; the via-points "
        "are wrist-centre positions in the robot base frame. Every plan was checked at 1 ms "
        "sampling with the precise collision phase.",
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
    md += [f"| {k} | {v} |" for k, v in study.comparisons]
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
    atomic_write_text(out / "report.md", "\n".join(md))
    # HTML with the PNGs embedded
    body = []
    for line in md:
        if line.startswith("!["):
            name = line[line.rindex("(") + 1 : -1]
            data = base64.b64encode((out / name).read_bytes()).decode()
            body.append(
                f'<img alt="{html.escape(name)}" src="data:image/png;base64,{data}" '
                'style="max-width:100%">'
            )
        elif line.startswith("|"):
            body.append(line)
        elif line.startswith("#"):
            lvl = len(line) - len(line.lstrip("#"))
            body.append(f"<h{lvl}>{html.escape(line[lvl:].strip())}</h{lvl}>")
        elif line.startswith("Interactive"):
            body.append(f'<p><a href="{files["viewer"]}">Interactive 3-D viewer</a></p>')
        elif line:
            body.append(f"<p>{html.escape(line)}</p>")
    out_html, table = [], []
    for b in body + [""]:
        if b.startswith("|"):
            table.append(b)
            continue
        if table:
            cells = [
                [c.strip() for c in r.strip("|").split("|")]
                for r in table
                if not set(r) <= set("|- ")
            ]
            t = "<table border=1 cellspacing=0 cellpadding=4>"
            t += "<tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cells[0]) + "</tr>"
            for r in cells[1:]:
                t += "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
            out_html.append(t + "</table>")
            table = []
        out_html.append(b)
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>cloudtraj case study</title>"
        "</head><body style='font-family:sans-serif;max-width:1100px;margin:auto'>"
        + "\n".join(out_html)
        + "</body></html>"
    )
    atomic_write_text(out / "report.html", page)
