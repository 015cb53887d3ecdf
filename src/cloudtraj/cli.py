"""The ``cloudtraj`` command line. Thin: it parses, calls the library, prints and writes.

Exit codes: 0 success; 1 no feasible plan (the reason is printed); 2 bad input (one line
naming the file and the field).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode="rich",
    help="Offline trajectory planning for robot workcells modelled as point clouds. "
    "Plans trade time against smoothness with one weight, alpha in [0, 1]: "
    "0 = smoothest (least jerk), 1 = fastest (shortest time).",
)

_ALPHA_HELP = (
    "Time versus smoothness, in [0, 1]: 0 = smoothest (least jerk), 1 = fastest "
    "(shortest time); the weight of time in the chapter's eq. 6.2."
)


def _show_version(value: bool) -> None:
    if value:
        from cloudtraj import __version__

        typer.echo(f"cloudtraj {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_show_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Offline trajectory planning for robot workcells modelled as point clouds."""


CellArg = Annotated[str, typer.Argument(help="A cell YAML file, or 'demo' for the built-in cell.")]


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=False, highlight=False)


def _fail(code: int, msg: str) -> None:
    from rich.console import Console

    Console(stderr=True, highlight=False).print(f"[bold red]error:[/] {msg}", soft_wrap=True)
    raise typer.Exit(code)


def _run(fn: Any) -> Any:
    """Run a command body, mapping library errors to exit codes with no traceback."""
    from cloudtraj.errors import CloudtrajError, InputError, NoPlanError

    try:
        return fn()
    except InputError as exc:
        _fail(2, str(exc))
    except NoPlanError as exc:
        _fail(1, f"no plan: {exc}")
    except CloudtrajError as exc:
        _fail(1, str(exc))
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        _fail(2, f"{exc.filename}: {exc.strerror}")


def _cell(path: str) -> Any:
    from cloudtraj.workcell.cell import Workcell

    return Workcell.demo() if path == "demo" else Workcell.from_yaml(path)


def _progress_bar(console: Any) -> Any:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )


@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("demo_out"),
    quick: Annotated[bool, typer.Option(help="Small search (under 2 minutes on 2 cores).")] = False,
    seed: Annotated[int, typer.Option(help="Seed of every search.")] = 1,
) -> None:
    """The chapter's case study on the built-in cell (M1 -> M2): every profile at alpha 0.25,
    0.5 and 0.75 (alpha trades time against smoothness: 0 = smoothest, 1 = fastest), the
    results table (the chapter's Tables 6.2/6.3), the comparisons, figures, report and 3-D
    viewer.

    Example: [bold]cloudtraj demo --quick --out demo_out[/]
    """
    console = _console()

    def body() -> None:
        from cloudtraj.report.casestudy import run_case_study

        cell = _cell("demo")
        console.print(f"[bold]{cell.name}[/]\n{cell.robot.describe()}")
        with console.status("planning") as status:
            study = run_case_study(
                cell,
                out,
                quick=quick,
                seed=seed,
                progress=lambda m: status.update(f"planning: {m}"),
            )
        from rich.table import Table

        from cloudtraj.report.casestudy import fmt_jerk, table_rows

        t = Table(title="Results (in the form of Tables 6.2/6.3)")
        for col in (
            "case",
            "α",
            "jerk rad²/s⁵",
            "time s",
            "via-points (m)",
            "clearance m",
            "feasible",
        ):
            t.add_column(col)
        for r in table_rows(study):
            t.add_row(
                r["case"],
                "-" if r["alpha"] is None else f"{r['alpha']:.2f}",
                fmt_jerk(r["jerk_rad2_s5"]),
                f"{r['execution_time_s']:.3f}",
                r["via_points"],
                f"{r['min_clearance_m']:.4f}",
                "yes" if r["feasible"] else "no",
            )
        console.print(t)
        for k, v in study.comparisons:
            console.print(f"  {k}: [bold]{v}[/]")
        console.print(f"Wrote {out}/report.md, report.html, viewer.html, figures and cases/.")

    _run(body)


@app.command("plan")
def plan_cmd(
    cell: CellArg,
    from_: Annotated[str, typer.Option("--from", help="Start station.")],
    to: Annotated[str, typer.Option("--to", help="Goal station.")],
    profile: Annotated[
        str, typer.Option(help="quintic | quintic-via | sextic-via | bspline")
    ] = "bspline",
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    via: Annotated[int, typer.Option(help="Via-points of the B-spline.")] = 4,
    seed: Annotated[int, typer.Option(help="Seed of the search.")] = 0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("plan_out"),
    pareto: Annotated[
        bool, typer.Option(help="NSGA-II time-jerk front instead of one alpha.")
    ] = False,
    pop_size: Annotated[int, typer.Option(help="GA population.")] = 48,
    generations: Annotated[int, typer.Option(help="GA generations.")] = 150,
    dt: Annotated[float, typer.Option(help="Constraint sample step in the search, s.")] = 0.025,
    figures: Annotated[bool, typer.Option(help="Write figures and the viewer.")] = True,
    orientation: Annotated[
        str, typer.Option(help="Via-point orientation: slerp (tool turns evenly) or joint.")
    ] = "slerp",
    lead: Annotated[str, typer.Option(help="Lead point: wrist, flange or tcp.")] = "wrist",
    processes: Annotated[
        int | None,
        typer.Option(help="Processes sharing the search (default: the allowed cores)."),
    ] = None,
) -> None:
    """Plan one transfer; write plan.json, trajectory.csv, figures and viewer.html.

    Example: [bold]cloudtraj plan demo --from M1 --to M2 --profile bspline --alpha 0.75 --out out[/]
    """
    console = _console()

    def body() -> None:
        from cloudtraj.planning.api import PlanOptions, plan

        c = _cell(cell)
        opts = PlanOptions(
            pop_size=pop_size, generations=generations, dt=dt, orientation=orientation, lead=lead
        )
        with _progress_bar(console) as bar:
            task = bar.add_task(f"{from_} -> {to} {profile}", total=generations, info="")

            def prog(g: int, n: int, f: float, feas: bool) -> None:
                bar.update(
                    task,
                    completed=g,
                    info=f"best {f:.4g} {'feasible' if feas else 'not feasible yet'}",
                )

            res = plan(
                c,
                from_,
                to,
                profile=profile,
                n_via=via,
                alpha=alpha,
                seed=seed,
                pareto=pareto,
                options=opts,
                progress=prog,
                processes=processes,
            )
        res.save(out)
        if figures:
            from cloudtraj.report.casestudy import plan_figures

            plan_figures(out, c, [(f"{profile} α={alpha}", res)])
            if res.front is not None and len(res.front):
                from cloudtraj.report.figures import pareto_front

                pareto_front(
                    out / "pareto_front.png",
                    res.front,
                    [(f"α={alpha}", res.execution_time_s, res.jerk_integral)],
                )
        console.print(
            f"{res.status.value}: time {res.execution_time_s:.3f} s, jerk "
            f"{res.jerk_integral:.4g}, clearance {res.min_clearance_m:.4f} m; wrote {out}"
        )
        if not res.feasible:
            _fail(1, res.message)

    _run(body)


@app.command()
def check(
    cell: CellArg,
    traj: Annotated[
        Path, typer.Argument(help="CSV with columns t, q1..q6 (rad), optionally more.")
    ],
) -> None:
    """Check a joint trajectory against the limits and collisions (1 ms resampling).

    Example: [bold]cloudtraj check demo plan_out/trajectory.csv[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np
        from scipy.interpolate import make_interp_spline

        from cloudtraj.planning.verify import verify
        from cloudtraj.report.export import read_joint_csv

        c = _cell(cell)
        t, q = read_joint_csv(traj)
        n = c.robot.n_joints
        if q.shape[1] < n:
            from cloudtraj.errors import InputError

            raise InputError(
                f"needs {n} joint columns q1..q{n}, found {q.shape[1]}", file=str(traj)
            )
        q = q[:, :n]
        k = min(5, len(t) - 1)
        spl = make_interp_spline(t, q, k=k)
        tt = np.arange(t[0], t[-1] + 1e-12, 0.001)
        ver = verify(c, tt, spl(tt), spl(tt, 1), spl(tt, 2))
        console.print(
            f"min clearance {ver.min_clearance_m:.4f} m; peak ratios v "
            f"{ver.velocity_ratio.max():.3f}, a {ver.acceleration_ratio.max():.3f}, "
            f"torque {ver.torque_ratio.max():.3f}"
        )
        if not ver.feasible:
            for v in ver.violations:
                console.print(f"  FAIL {v.message()}")
            _fail(1, "the trajectory violates the constraints above")
        console.print("OK: every limit holds and no collision at 1 ms sampling")

    _run(body)


@app.command()
def export(
    plan_json: Annotated[
        list[Path],
        typer.Argument(
            help="One or more plan.json written by 'cloudtraj plan'; several make one "
            "RAPID cycle (a procedure per leg, in order)."
        ),
    ],
    format: Annotated[str, typer.Option("--format", help="rapid | ros | csv")] = "rapid",
    out: Annotated[Path | None, typer.Option(help="Output file.")] = None,
    cell: Annotated[
        str | None,
        typer.Option(
            help="The plan's cell (YAML, or 'demo'): RAPID tool data and zones. "
            "Default: the built-in cell when the plan was made on it."
        ),
    ] = None,
    module: Annotated[str, typer.Option(help="RAPID module name.")] = "CloudtrajPlan",
    proc: Annotated[
        str, typer.Option(help="RAPID main procedure (a cycle's legs get their own).")
    ] = "main",
    tool: Annotated[
        str | None, typer.Option(help="Name of the RAPID tooldata (default: t + tool name).")
    ] = None,
    zone: Annotated[
        str,
        typer.Option(help="'auto' (per target, within the tolerance), or a zone: fine, z1, ..."),
    ] = "auto",
    speed: Annotated[
        str, typer.Option(help="RAPID speeddata of the timed moves (\\T sets the time).")
    ] = "v1000",
    tol_deg: Annotated[
        float,
        typer.Option(help="Joint tolerance of the RAPID targets and zones, degrees."),
    ] = 0.1,
    spacing: Annotated[
        float | None, typer.Option(help="Largest time between two RAPID targets, s.")
    ] = None,
    dwell: Annotated[float, typer.Option(help="RAPID cycle: WaitTime after each leg, s.")] = 0.0,
) -> None:
    """Export a plan as an ABB RAPID module, a ROS JointTrajectory (YAML) or a CSV.

    RAPID: the trajectory is resampled at 1 ms and reduced to the fewest joint targets
    it needs so that joint-linear motion stays within --tol-deg; each MoveAbsJ carries
    the planned time (\\T).

    Example: [bold]cloudtraj export plan_out/plan.json --format rapid --module Cell1
    --tol-deg 0.1[/]
    """
    console = _console()

    def body() -> None:
        import json
        import re

        from cloudtraj.errors import InputError
        from cloudtraj.report import export as ex

        if format not in ("rapid", "ros", "csv"):
            raise InputError("expected rapid, ros or csv", field="--format", value=format)
        if format != "rapid" and len(plan_json) != 1:
            raise InputError(
                f"--format {format} takes one plan.json, got {len(plan_json)}",
                field="PLAN_JSON",
            )
        plans = []
        for pj in plan_json:
            if not pj.is_file():
                raise InputError("file not found", file=str(pj))
            try:
                meta = json.loads(pj.read_text())
            except json.JSONDecodeError as exc:
                raise InputError(f"not valid JSON: {exc}", file=str(pj)) from None
            if not isinstance(meta, dict):
                raise InputError("expected a JSON object", file=str(pj))
            csv_path = pj.parent / "trajectory.csv"
            if not csv_path.is_file():
                raise InputError(
                    "the plan's trajectory.csv is missing beside it", file=str(csv_path)
                )
            plans.append((pj, meta, ex.read_trajectory_csv(csv_path)))
        pj0, meta0, data0 = plans[0]
        suffix = {"rapid": ".mod", "ros": ".yaml", "csv": ".csv"}[format]
        dest = out or pj0.with_name(f"plan_{format}{suffix}")
        t, q = data0["t"], data0["q"]
        if format == "ros":
            n = q.shape[1]
            names = [f"joint_{i + 1}" for i in range(n)]
            ex.to_ros_yaml(dest, t, q, data0.get("qd"), data0.get("qdd"), joint_names=names)
            console.print(f"wrote {dest} ({meta0.get('profile', '?')}, {t[-1]:.3f} s)")
            return
        if format == "csv":
            ex.to_csv(dest, t, q, data0.get("qd"), data0.get("qdd"))
            console.print(f"wrote {dest} ({meta0.get('profile', '?')}, {t[-1]:.3f} s)")
            return

        opts = ex.RapidOptions(
            module=module,
            proc=proc,
            tool=tool,
            zone=zone,
            speed=speed,
            tol_deg=tol_deg,
            spacing_s=spacing,
            dwell_s=dwell,
        )
        flags = {"module": "--module", "proc": "--proc", "tool": "--tool", "zone": "--zone"}
        flags |= {"speed": "--speed", "tol_deg": "--tol-deg", "spacing_s": "--spacing"}
        flags |= {"dwell_s": "--dwell"}
        try:
            opts.check()
        except InputError as exc:
            flag = flags.get(exc.field or "", exc.field)
            raise InputError(exc.reason, field=flag, value=exc.value) from None
        if cell is None:
            from importlib import resources

            import yaml

            ref = resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"
            demo_name = str(yaml.safe_load(ref.read_text(encoding="utf-8"))["name"])
            made_on = {str(m.get("cell", "")) for _, m, _ in plans}
            if made_on != {demo_name}:
                other = sorted(made_on - {demo_name})[0]
                raise InputError(
                    f"the plan was made on cell {other!r}: give its YAML with --cell "
                    "(tool data and zones come from it)",
                    field="--cell",
                )
        c = _cell(cell or "demo")
        legs = []
        used: set[str] = set()
        for k, (_, meta, data) in enumerate(plans):
            tt, qq = ex.resample(data["t"], data["q"], data.get("qd"), data.get("qdd"))
            if len(plans) == 1:
                name = proc
            else:
                raw = f"{meta.get('start', 'leg')}_to_{meta.get('goal', k + 1)}"
                name = re.sub(r"[^A-Za-z0-9_]", "_", raw)
                if not name[:1].isalpha():
                    name = "leg_" + name
                name = name[:28]
                while name.lower() in used:
                    name = f"{name[:26]}_{k + 1}"
            used.add(name.lower())
            legs.append(ex.RapidLeg(name, tt, qq))
        res = ex.to_rapid_cycle(
            dest,
            legs,
            options=opts,
            tool=c.tool,
            tcp_fk=c.tcp_positions,
            main=len(plans) > 1,
        )
        n_fine = sum(z.count("fine") - 1 for z in res.zones)
        console.print(
            f"wrote {dest}: {len(legs)} leg(s), {res.n_targets} targets from "
            f"{sum(res.samples)} samples at 1 ms, largest joint-linear deviation "
            f"{max(res.max_deviation_deg):.4f} deg (tolerance {tol_deg:g} deg), "
            f"{n_fine} intermediate fine point(s)"
        )

    _run(body)


@app.command("cell")
def cell_cmd(
    cell: CellArg,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("cell_out"),
) -> None:
    """Draw a cell (top and isometric maps, viewer) and check its stations before planning.

    Example: [bold]cloudtraj cell my_cell.yaml --out cell_out[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np

        from cloudtraj.report import figures
        from cloudtraj.report.casestudy import scene_clouds
        from cloudtraj.report.viewer import write_viewer

        c = _cell(cell)
        console.print(repr(c))
        q0 = c.station_q(next(iter(c.stations)))
        clouds = scene_clouds(c, q0)
        st = np.array([s.tcp[:3, 3] for s in c.stations.values()])
        for view in ("top", "iso"):
            figures.cloud_map(
                out / f"cell_{view}.png",
                clouds,
                [],
                [("stations (TCP)", st)],
                view=view,
                title=c.name,
            )
        write_viewer(out / "cell_viewer.html", clouds=clouds, trajectories=[], title=c.name)
        for name in c.stations:
            q = c.station_q(name)
            r = c.check(q[None])
            console.print(
                f"station {name}: q = {np.round(q, 3).tolist()} rad, clearance "
                f"{r.clearance_m[0]:.3f} m"
            )
        console.print(f"wrote {out}/cell_top.png, cell_iso.png, cell_viewer.html")

    _run(body)


@app.command()
def retime(
    waypoints: Annotated[Path, typer.Argument(help="CSV of joint waypoints (rad), one per row.")],
    vmax: Annotated[str, typer.Option(help="Velocity limits, comma separated, rad/s.")],
    amax: Annotated[str, typer.Option(help="Acceleration limits, rad/s^2.")],
    jmax: Annotated[str, typer.Option(help="Jerk limits, rad/s^3.")],
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    out: Annotated[Path, typer.Option(help="Output CSV of the sampled trajectory.")] = Path(
        "retimed.csv"
    ),
    dt: Annotated[float, typer.Option(help="Output sample step, s.")] = 0.01,
) -> None:
    """Time-jerk retiming of a quintic B-spline through given joint waypoints.

    Example: [bold]cloudtraj retime wp.csv --vmax 1.9,1.5,1.5,3.3,2.4,4
    --amax 5,5,7,40,27,59 --jmax 50,50,70,400,270,590[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np

        from cloudtraj.errors import InputError
        from cloudtraj.report.export import to_csv
        from cloudtraj.trajectory.retime import retime as _retime

        if not waypoints.is_file():
            raise InputError("file not found", file=str(waypoints))
        try:
            wp = np.loadtxt(waypoints, delimiter=",", ndmin=2, comments="#")
        except ValueError as exc:
            raise InputError(
                f"expected numeric rows of joint angles: {exc}", file=str(waypoints)
            ) from None

        def vec(s: str, name: str) -> Any:
            try:
                return np.array([float(x) for x in s.split(",")])
            except ValueError:
                raise InputError("expected comma-separated numbers", field=name, value=s) from None

        traj = _retime(wp, vec(vmax, "--vmax"), vec(amax, "--amax"), vec(jmax, "--jmax"), alpha)
        T = float(traj.duration)
        t = np.linspace(0, T, int(np.ceil(T / dt)) + 1)
        s = traj.sample(t)
        to_csv(out, t, s.q, s.qd, s.qdd, s.qddd)
        console.print(
            f"duration {T:.4f} s, intervals {np.round(traj.segment_times, 4).tolist()} s, "
            f"jerk integral {float(traj.jerk_integral().sum()):.4g}; wrote {out}"
        )

    _run(body)


@app.command()
def batch(
    jobs: Annotated[
        Path, typer.Argument(help="A jobs YAML file (cell + list of jobs; lists sweep).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("batch_out"),
    scheduler: Annotated[str | None, typer.Option(help="Address of a Dask scheduler.")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Local worker processes (default: cores).")
    ] = None,
) -> None:
    """Run many plans on a Dask cluster (local by default) and write a summary.

    Example: [bold]cloudtraj batch jobs.yaml --out batch_out --workers 2[/]
    """
    console = _console()

    def body() -> None:
        from cloudtraj.batch import main_batch

        results = main_batch(jobs, out, scheduler=scheduler, workers=workers)
        bad = [r for r in results if getattr(r, "status", "") == "failed"]
        console.print(f"{len(results)} jobs, {len(bad)} failed; wrote {out}/summary.md")

    _run(body)


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
