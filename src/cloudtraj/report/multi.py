"""Outputs of a multi-robot plan or cycle: per-robot programs and trajectories, the Gantt
chart, the viewer animating every robot, and a report.

``write_cell_outputs(out, cell, plan)`` writes, for a :class:`~cloudtraj.planning.multi.
CellPlan` or a :class:`~cloudtraj.planning.multi_cycle.CellCycle`:

* ``<robot>_trajectory.csv``: the robot's joints on the cell's clock (waits included);
* ``<robot>_joint_trajectory.yaml``: the same as a ROS 2 JointTrajectory;
* ``<robot>.mod``: one RAPID module per robot (a MultiMove task each, ``T_ROB1``, ...) with
  the synchronisation points the plan needs (:func:`rapid_modules`);
* ``gantt.png``, ``viewer.html``, ``cell_plan.json``, ``report.md`` and ``report.html``.

Synchronisation (RAPID ``WaitSyncTask``): every task meets the others at the start
(``sync_start``), so that the planned waits, being timed from there, keep the robots apart
as planned. Where a robot waits for a machine that another robot holds, the two tasks also
meet where the other has left the machine (``sync_<k>``), so that the waiting robot enters
it only once the machine is free, whatever the real timing of the other's leg. Waits to
give way to another robot's motion are timed (``WaitTime``) from the last meeting point.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cloudtraj._capped import clearance_text
from cloudtraj._io import atomic_write_text
from cloudtraj.planning.multi import CellPlan
from cloudtraj.planning.multi_cycle import CellCycle, Leg
from cloudtraj.report._escape import md_code, md_text
from cloudtraj.status import Status
from cloudtraj.workcell.multi import MultiCell

__all__ = ["as_cycle", "rapid_modules", "write_cell_outputs"]

#: The cell's clock step of the written trajectories, s.
OUTPUT_DT = 0.01


def comment(text: str) -> str:
    """A RAPID ``!`` comment of ``text``, names in it unable to end the line."""
    from cloudtraj.report.export.rapid import comment_text

    return "! " + comment_text(text)


def as_cycle(plan: CellPlan | CellCycle) -> CellCycle:
    """A CellPlan (one transfer per robot) as the CellCycle of one leg per robot."""
    if isinstance(plan, CellCycle):
        return plan
    return plan.as_cycle()


def _sync_events(cyc: CellCycle, cell: MultiCell) -> list[tuple[str, str, Leg, Leg]]:
    """Per wait for a busy machine: (sync name, machine, the releasing leg, the waiting leg).

    The releasing leg is the holder's leg that leaves the machine's station and ends last
    before (or when) the waiting leg sets off."""
    out = []
    k = 0
    for leg in cyc.legs:
        if not leg.wait_reason.startswith("machine "):
            continue
        machine = leg.wait_reason.split()[1]
        holder = leg.wait_reason.split("(")[-1].rstrip(")")
        leaving = [
            g
            for g in cyc.robot_legs(holder)
            if cell.arm(holder).stations[g.start].machine == machine
            and g.end_s <= leg.start_s + 1e-9
        ]
        if leaving:
            k += 1
            out.append((f"sync_{k}", machine, max(leaving, key=lambda g: g.end_s), leg))
    return out


def rapid_modules(
    folder: Path,
    cell: MultiCell,
    plan: CellPlan | CellCycle,
    options: Any = None,
    *,
    write: bool = True,
    simulation_only: Sequence[str] = (),
) -> dict[str, Any]:
    """One RAPID module per robot, ``<folder>/<robot>.mod`` (MultiMove tasks ``T_ROB1``...,
    in the cell's robot order). Their world is the cell's frame: one work object per
    machine, its user frame the machine's pose in the cell, shared by every task (``PERS``),
    and each module states its robot's base frame in the world (the base calibration).
    Every module is rendered and checked before any is written (``write=False``: none is;
    their text is each export's ``text``). Returns each robot's
    :class:`~cloudtraj.report.export.rapid.RapidExport`. ``simulation_only``: see
    :func:`~cloudtraj.report.export.rapid.to_rapid_cycle` (a plan that is not feasible).

    Raises
    ------
    DeviationError
        A module's stated joint deviation exceeds ``options.tol_deg`` (unless
        ``options.allow_deviation``).
    """
    from dataclasses import replace

    from cloudtraj.report.export.rapid import (
        RapidLeg,
        RapidOptions,
        rapid_station,
        to_rapid_cycle,
    )

    cyc = as_cycle(plan)
    base = options or RapidOptions()
    robots = list(cell.robot_names)
    tasks = [f"T_ROB{i + 1}" for i in range(len(robots))]
    events = _sync_events(cyc, cell)
    task_list = ",".join(f'["{t}"]' for t in tasks)
    decl = [
        "! MultiMove: the tasks of every robot, and where they meet (WaitSyncTask).",
        f"PERS tasks all_tasks{{{len(tasks)}}} := [{task_list}];",
        "VAR syncident sync_start;",
    ]
    for name, machine, rel, wait in events:
        pair = ",".join(f'["{tasks[robots.index(r)]}"]' for r in (rel.robot, wait.robot))
        decl += [
            comment(f"{name}: {wait.robot} enters {machine} once {rel.robot} has left it."),
            f"PERS tasks {name}_tasks{{2}} := [{pair}];",
            f"VAR syncident {name};",
        ]
    out = {}
    for r in robots:
        legs = cyc.robot_legs(r)
        arm = cell.arm(r)
        rl = []
        for leg in legs:
            T = leg.execution_time_s
            t = np.linspace(0.0, T, max(int(np.ceil(T / 0.001)) + 1, 2))
            q = leg.trajectory.sample(t).q
            rl.append(
                RapidLeg(
                    f"leg{leg.index + 1}",
                    t,
                    q,
                    rapid_station(arm, leg.start, q[0]),
                    rapid_station(arm, leg.goal, q[-1]),
                )
            )
        body = ["WaitSyncTask sync_start, all_tasks;"]
        clock = 0.0  # the planned cell time this task has reached
        for leg in legs:
            for name, _, rel, wait in events:
                if wait is leg:
                    body.append(
                        f"WaitSyncTask {name}, {name}_tasks;  " + comment(f"{rel.robot} has left")
                    )
                    clock = max(clock, rel.end_s)
            pause = leg.start_s - clock
            if pause > 5e-4:
                why = "  " + comment(leg.wait_reason) if leg.wait_reason else ""
                body.append(f"WaitTime \\InPos, {pause:.3f};{why}")
            body.append(f"leg{leg.index + 1};  " + comment(f"{leg.start} -> {leg.goal}"))
            clock = leg.end_s
            for name, _, rel, _ in events:
                if rel is leg:
                    body.append(
                        f"WaitSyncTask {name}, {name}_tasks;  " + comment(f"{rel.goal} reached")
                    )
        opts = replace(base, module=f"Cloudtraj{r}"[:32].replace(".", "_").replace("-", "_"))
        task = tasks[robots.index(r)]
        out[r] = to_rapid_cycle(
            folder / f"{r}.mod",
            rl,
            options=opts,
            tool=arm.tool,
            tcp_fk=arm.tcp_positions,
            tcp_pose=_tcp_pose(arm),
            main_body=body,
            declarations=[comment(f"Task {task}: robot {r}."), *decl],
            base=arm.base,
            world="cell",
            write=False,
            simulation_only=simulation_only,
        )
    # every task's module checked before any is written
    if write:
        for r, res in out.items():
            atomic_write_text(folder / f"{r}.mod", res.text)
    return out


def _tcp_pose(arm: Any) -> Any:
    """``q (N, 6) -> (N, 4, 4)``: the arm's TCP poses in its base frame."""

    def pose(q: Any) -> Any:
        return arm.robot.fk(q) @ arm.tool.tcp

    return pose


def _report(cyc: CellCycle, files: dict[str, str], title: str) -> str:
    status = cyc.status.value
    message = cyc.message.removeprefix(f"{status}: ").removeprefix(f"{status}; ")
    lines = [
        f"# {md_text(title)}",
        "",
        f"**{status}**: {md_text(message)}",
        "",
        f"Cycle time **{cyc.cycle_time_s:.3f} s**, summed jerk {cyc.jerk_integral:.4g} "
        f"rad²/s⁵, least robot-robot clearance "
        f"{clearance_text(cyc.cross_clearance_m, cyc.cross_cap_m)} "
        f"(t = {cyc.cross_time_s:.3f} s; measured at the 1 ms samples; the verdict's swept "
        f"bound between samples {cyc.cross_swept_clearance_m:.4f} m).",
        "",
        "| robot | leg | from | to | waits (s) | why | starts (s) | moves (s) | ends (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in cyc.legs:
        lines.append(
            f"| {md_text(g.robot)} | {g.index + 1} | {md_text(g.start)} | {md_text(g.goal)} | "
            f"{g.wait_s:.3f} | {md_text(g.wait_reason or '-')} | {g.start_s:.3f} | "
            f"{g.execution_time_s:.3f} | "
            f"{g.end_s:.3f} |"
        )
    lines += ["", "![Gantt chart of the cycle](gantt.png)", ""]
    if cyc.violations:
        lines += ["## Violations", "", *(f"- {md_text(v)}" for v in cyc.violations), ""]
    lines += ["## Files", "", *(f"- {md_code(f)}: {md_text(w)}" for w, f in files.items()), ""]
    return "\n".join(lines)


def write_cell_outputs(
    out: str | Path,
    cell: MultiCell,
    plan: CellPlan | CellCycle,
    *,
    figures: bool = True,
    rapid_options: Any = None,
    allow_infeasible: bool = False,
) -> dict[str, str]:
    """Write every output of a multi-robot plan or cycle into ``out`` (see the module).

    A plan that is not feasible gets no robot programs (``<robot>.mod``,
    ``<robot>_joint_trajectory.yaml``); with ``allow_infeasible`` it gets them for
    simulation only (their first lines say so in capitals, and every RAPID procedure
    starts with ``EXIT;``). Its report, figures, CSVs and ``cell_plan.json`` are written.

    Returns what was written: description -> file name.
    """
    from cloudtraj.report.casestudy import render_html
    from cloudtraj.report.export.csv import to_csv
    from cloudtraj.report.export.ros import to_ros_yaml

    folder = Path(out)
    cyc = as_cycle(plan)
    programs = cyc.status is Status.FEASIBLE or allow_infeasible
    sim = (
        simulation_lines(cyc, folder / "cell_plan.json")
        if cyc.status is not Status.FEASIBLE
        else []
    )
    # the RAPID modules first: one refused (its deviation) leaves nothing written
    mods = (
        rapid_modules(folder, cell, plan, rapid_options, write=False, simulation_only=sim)
        if programs
        else {}
    )
    folder.mkdir(parents=True, exist_ok=True)
    t, q = cyc.sample(OUTPUT_DT)
    files: dict[str, str] = {}
    for r in cyc.robots:
        arm = cell.arm(r)
        qd = np.gradient(q[r], t, axis=0)
        to_csv(folder / f"{r}_trajectory.csv", t, q[r], joint_names=arm.robot.joint_names)
        files[f"{r}: joints on the cell's clock (s, rad), waits included"] = f"{r}_trajectory.csv"
        if not programs:
            continue
        to_ros_yaml(
            folder / f"{r}_joint_trajectory.yaml",
            t,
            q[r],
            qd,
            joint_names=arm.robot.joint_names,
            warning=sim,
        )
        files[f"{r}: ROS 2 JointTrajectory"] = f"{r}_joint_trajectory.yaml"
    for r, res in mods.items():
        atomic_write_text(folder / f"{r}.mod", res.text)
        files[f"{r}: RAPID module (MultiMove task, synchronised)"] = f"{r}.mod"
    atomic_write_text(folder / "cell_plan.json", json.dumps(plan.to_dict(), indent=2))
    files["the plan's figures, legs and waits"] = "cell_plan.json"
    if figures:
        from cloudtraj.report.figures import gantt

        gantt(
            folder / "gantt.png", cyc.gantt(), cyc.cycle_time_s, title=f"{cell.name}",
            robots=cell.robot_names,
        )  # fmt: skip
        files["Gantt chart of the cycle"] = "gantt.png"
        _viewer(folder / "viewer.html", cell, cyc)
        files["3-D viewer of every robot"] = "viewer.html"
    title = f"{cell.name}: {'cycle' if isinstance(plan, CellCycle) else 'plan'}"
    md = _report(cyc, files, title)
    atomic_write_text(folder / "report.md", md)
    atomic_write_text(folder / "report.html", render_html(md, folder, title=f"cloudtraj: {title}"))
    return files


def simulation_lines(cyc: CellCycle, plan_file: Path) -> list[str]:
    """The first lines of a program written from a plan that is not feasible (for
    simulation only): the plan file, its status, its first violation."""
    worst = " ".join((cyc.violations[0] if cyc.violations else cyc.message).split())
    return [
        "FOR SIMULATION ONLY: NOT SAFE TO RUN ON A ROBOT (--allow-infeasible).",
        f"PLAN {plan_file}: STATUS {cyc.status.value.upper()}.",
        f"WORST VIOLATION: {worst}.",
    ]


def _viewer(path: Path, cell: MultiCell, cyc: CellCycle) -> None:
    from cloudtraj.report.casestudy import PATH_COLORS, ROBOT_COLORS, TOOL_COLORS, machine_scene
    from cloudtraj.report.viewer import write_viewer

    frames = max(40, min(80, int(cyc.cycle_time_s / 0.1)))
    t = np.linspace(0.0, cyc.cycle_time_s, frames)
    q = {r: cyc.sample_robot(r, t) for r in cell.robot_names}
    clouds, solids = machine_scene(cell)
    bodies = []
    for i, (r, arm) in enumerate(cell.arms.items()):
        # each robot in its own colour, its tool in a darker shade of it
        color, tool_color = ROBOT_COLORS[i % len(ROBOT_COLORS)], TOOL_COLORS[i % len(TOOL_COLORS)]
        if arm.link_clouds[0] is not None:
            clouds.append((f"{r} base", arm.link_clouds[0].transform(arm.base).points, color))
        n = arm.robot.n_joints
        for k in arm.body_frames:
            if k <= n:
                bodies.append((f"{r}/{arm.robot.link_names[k]}", arm.link_clouds[k].points, color))
            else:
                bodies.append((f"{r}/{arm.tool.name}", arm.tool.cloud.points, tool_color))
    tk = np.linspace(0.0, cyc.cycle_time_s, 400)
    paths = [
        (
            f"{r} TCP",
            cell.arm(r).tcp_positions(cyc.sample_robot(r, tk)),
            PATH_COLORS[i % len(PATH_COLORS)],
        )
        for i, r in enumerate(cell.robot_names)
    ]
    marks = [
        (f"{r} stations", s, st.tcp[:3, 3])
        for r, arm in cell.arms.items()
        for s, st in arm.stations.items()
    ]
    write_viewer(
        path,
        clouds=clouds,
        trajectories=paths,
        animation={"bodies": bodies, "poses": cell.body_poses(q), "times": t, "name": "cycle"},
        marks=marks,
        title=f"cloudtraj: {cell.name}",
        solids=solids,
        camera_focus=np.stack([a.base[:3, 3] for a in cell.arms.values()]),
    )
