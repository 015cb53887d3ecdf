"""The ``cloudtraj`` command line. Thin: it parses, calls the library, prints and writes.

Exit codes: 0 success; 1 no feasible plan, or a batch with a failed job (the reason is
printed); 2 bad input (one line naming the file and the field, or the argument; nothing is
written); 130 interrupted (Ctrl-C, SIGINT) and 143 (SIGTERM), within 2 s at any moment
(:mod:`cloudtraj._interrupt`). A plan's :class:`~cloudtraj.status.Status` maps to its code
in :data:`EXIT_CODES`.

Every argument is checked before any work starts (``--out`` included); the bounds below
keep a mistyped number from turning into hours of search or gigabytes of memory.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__" or os.path.basename(sys.argv[0]) == "cloudtraj":
    # Run as the program: a Ctrl-C or SIGTERM during the imports below ends it with 130 /
    # 143 at once, not with an import's traceback. Installed before the first import of the
    # package's own (even ``_interrupt``'s threading and contextlib take a few ms under
    # load), with the builtin ``_signal`` and ``os._exit`` only, which are always loaded.
    import _signal

    def _startup_exit(signum: int, frame: object) -> None:
        os._exit(128 + signum)

    _signal.signal(_signal.SIGINT, _startup_exit)
    _signal.signal(_signal.SIGTERM, _startup_exit)

import contextlib  # noqa: E402
import math  # noqa: E402
from collections.abc import Callable, Iterator  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING, Annotated, Any, NoReturn  # noqa: E402

import typer  # noqa: E402

import cloudtraj._interrupt as _interrupt  # noqa: E402
from cloudtraj._capped import clearance_text  # noqa: E402
from cloudtraj._limits import (  # noqa: E402
    MAX_CHECK_SAMPLES,
    MAX_DT,
    MAX_GENERATIONS,
    MAX_JOINT_LIMIT,
    MAX_JOINT_RAD,
    MAX_OUTPUT_SAMPLES,
    MAX_POP_SIZE,
    MAX_PROCESSES,
    MAX_RETIME_KNOTS,
    MAX_RETIME_PIECES,
    MAX_SEED,
    MAX_VIA,
    MIN_DT,
    MIN_JOINT_LIMIT,
)
from cloudtraj.planning.modes import SEARCHES, Lead, Orientation, Profile  # noqa: E402
from cloudtraj.status import Status  # noqa: E402

if TYPE_CHECKING:
    from cloudtraj.batch import JobResult, Progress

PROFILES = tuple(p.value for p in Profile)
#: the range of a joint limit of ``retime`` and the least output step, s
_LIM_RANGE = f"[{MIN_JOINT_LIMIT:g}, {MAX_JOINT_LIMIT:g}]"
MIN_OUT_DT = 1e-4
#: the longest start delay of a plan-cell task and dwell of a cycle, s
MAX_DELAY_S = 3600.0

#: The exit code of a plan's status (and of an error's): 0 done, 1 no feasible plan or a
#: failure, 130 Ctrl-C. (``batch`` counts an infeasible job as a result: it exits 0.)
EXIT_CODES: dict[Status, int] = {
    Status.FEASIBLE: 0,
    Status.SKIPPED: 0,
    Status.INFEASIBLE: 1,
    Status.NO_PLAN: 1,
    Status.FAILED: 1,
    Status.INTERRUPTED: 130,
}
#: Bad input (an argument or a file's field): nothing is done.
EXIT_BAD_INPUT = 2

#: the rich markup the help texts mean (the examples in bold); any other '[' is literal
_HELP_TAGS = ("[bold]", "[/bold]", "[/]")


def _help_text(text: str | None) -> str | None:
    """A help text as rich should read it: its paragraphs re-flowed (the source's line
    breaks are not the terminal's) and every '[' escaped but for :data:`_HELP_TAGS`, so
    that ``[cf1,cf4,cf6,cfx]`` or a user's ``[0, 1]`` is printed, never taken as markup."""
    if not text:
        return text
    import inspect
    import re

    paragraphs = inspect.cleandoc(text).split("\n\n")
    flowed = "\n\n".join(" ".join(p.split()) for p in paragraphs)

    def escape(m: re.Match[str]) -> str:
        kept = m.group(0).startswith("\\") or flowed.startswith(_HELP_TAGS, m.start())
        return m.group(0) if kept else "\\["

    return re.sub(r"\\?\[", escape, flowed)


def _as_option(param: Any) -> Any:
    """``param`` seen as an option (for its value's metavar)."""
    import types

    return types.SimpleNamespace(
        param_type_name="option",
        is_flag=False,
        type_descriptor=getattr(param, "type_descriptor", None),
        type=getattr(param, "type", None),
    )


def _metavar(param: Any) -> str:
    """A click-style metavar: CELL for an argument, TEXT/INTEGER/FLOAT/PATH for an option's
    value, none for a flag (its two forms, --figures/--no-figures, say it all)."""
    if param.param_type_name == "argument":
        return str(param.name).upper()
    if getattr(param, "is_flag", False):
        return ""
    desc = getattr(param, "type_descriptor", None)  # typer >= 0.16; click's type before
    ann = getattr(desc, "annotation", None) if desc is not None else None
    if ann is None:
        name = str(getattr(getattr(param, "type", None), "name", "text")).upper()
        return {"STRING": "TEXT"}.get(name, name)
    import typing

    args = [a for a in typing.get_args(ann) if a is not type(None)] or [ann]
    kind = args[0]
    while typing.get_origin(kind) is list:
        kind = typing.get_args(kind)[0]
    if isinstance(kind, type) and issubclass(kind, os.PathLike):
        return "PATH"
    return {int: "INTEGER", float: "FLOAT", bool: ""}.get(kind, "TEXT")  # type: ignore[call-overload]


class _Help:
    """What the help of every command shares: re-flowed, escaped help texts (the
    command's and its parameters'), click-style metavars, and a usage line that names
    an argument CELL, not {cell}."""

    def _fix_help(self) -> None:
        me: Any = self
        me.help = _help_text(me.help)
        me.short_help = _help_text(me.short_help)
        for param in me.params:
            param.help = _help_text(getattr(param, "help", None))
            if param.metavar is None:
                param.metavar = _metavar(param)
            if param.param_type_name == "argument" and hasattr(param, "display_type_rich"):
                # typer >= 0.16 prints an argument's type beside its name: TEXT, not <str>
                kind = _metavar(_as_option(param))
                param.display_type_rich = lambda ctx, kind=kind: kind

    def get_help_option(self, ctx: Any) -> Any:
        opt = super().get_help_option(ctx)  # type: ignore[misc]
        if opt is not None:
            opt.metavar = ""
        return opt


class _Command(_Help, typer.core.TyperCommand):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._fix_help()

    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        me: Any = self
        rv = [me.options_metavar] if me.options_metavar else []
        for param in me.get_params(ctx):
            if param.param_type_name != "argument":
                rv.extend(param.get_usage_pieces(ctx))
                continue
            name = param.metavar + ("..." if param.nargs != 1 else "")
            rv.append(name if param.required else f"[{name}]")
        return rv


class _Group(_Help, typer.core.TyperGroup):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._fix_help()


app = typer.Typer(
    cls=_Group,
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
_SEED_HELP = f"Seed of the search, 0 to {MAX_SEED}."
#: ``export --tol-deg``: the joint tolerance of the RAPID targets, degrees
MIN_TOL_DEG, MAX_TOL_DEG = 1e-4, 90.0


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
MultiCellArg = Annotated[
    str,
    typer.Argument(help="A cell YAML file with 'robots', or 'twin' for the built-in twin cell."),
]
NoCache = Annotated[
    bool,
    typer.Option(
        "--no-cache", help="Build the collision model instead of loading it from the cache."
    ),
]


def _console() -> Any:
    """The console of a command's output. When it is not a terminal (a log, a pipe), its
    lines are not wrapped at 80 columns: tables print at their own width, unwrapped."""
    from rich.console import Console

    console = Console(stderr=False, highlight=False)
    if not console.is_terminal:  # (also when COLUMNS is set: a log has no columns)
        console = Console(stderr=False, highlight=False, width=LOG_WIDTH)
    return console


def _severity(v: Any) -> float:
    """How far a violation is over its limit, relative to it: a ratio (1 at the limit)."""
    return float(v.severity)


def _fail(code: int, msg: str) -> None:
    from rich.console import Console
    from rich.markup import escape

    # the message may hold brackets (field paths, ranges, user values): never markup
    Console(stderr=True, highlight=False).print(
        f"[bold red]error:[/] {escape(msg)}", soft_wrap=True
    )
    raise typer.Exit(code)


def _show_warning(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
    """The library's warnings as one line on stderr (no Python file, line or source)."""
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True, highlight=False).print(
        f"[yellow]warning:[/] {escape(str(message))}", soft_wrap=True
    )


def _run(fn: Any) -> Any:
    """Run a command body, mapping library errors to exit codes with no traceback.

    An unexpected exception (a bug) exits 1 with its type and message; set
    ``CLOUDTRAJ_DEBUG=1`` to see its traceback instead. Warnings print as one line.
    """
    import warnings

    from cloudtraj.errors import CloudtrajError, InputError, NoPlanError

    warnings.showwarning = _show_warning

    try:
        out = fn()
        _interrupt.check()  # a signal whose exception something swallowed: still obeyed
        return out
    except (typer.Exit, typer.Abort):
        raise
    except KeyboardInterrupt:
        _fail(_interrupt.exit_code(), "interrupted")
    except InputError as exc:
        _fail(EXIT_BAD_INPUT, str(exc))
    except NoPlanError as exc:
        _fail(EXIT_CODES[Status.NO_PLAN], f"no plan: {exc}")
    except CloudtrajError as exc:
        _fail(EXIT_CODES[Status.FAILED], str(exc))
    except OSError as exc:
        _fail(EXIT_BAD_INPUT, f"{exc.filename or ''}: {exc.strerror or exc}")
    except Exception as exc:  # noqa: BLE001 - a bug: one line, not a traceback
        if os.environ.get("CLOUDTRAJ_DEBUG"):
            raise
        _fail(
            EXIT_CODES[Status.FAILED],
            f"internal error {type(exc).__name__}: {exc} (CLOUDTRAJ_DEBUG=1 shows where)",
        )


def _names(cell: str) -> Any:
    """The names of CELL's file (:class:`~cloudtraj.workcell.names.CellNames`), read from
    its YAML alone: the commands check the stations and robots they were given against
    them before the cell is loaded and its collision model loaded or built."""
    from cloudtraj.workcell.names import CellNames

    return CellNames.read(cell)


def _cell(
    path: str, allow_outside: bool = False, no_cache: bool = False, model: bool = True
) -> Any:
    from cloudtraj.workcell.cell import Workcell

    if no_cache:
        os.environ["CLOUDTRAJ_NO_CACHE"] = "1"  # inherited by the search's processes too
    # feedback while a large cell loads and its collision model is built (seconds to
    # minutes the first time; then loaded from the cache)
    with _progress_bar(_console()) as bar:
        bar.add_task("loading the cell and its collision model (built once, then cached)", info="")
        c = (
            Workcell.demo()
            if path == "demo"
            else Workcell.from_yaml(path, allow_outside=allow_outside)
        )
        if model:
            c.collision_model  # noqa: B018 - built here, under the spinner
    return c


AllowOutside = Annotated[
    bool,
    typer.Option(
        "--allow-outside",
        help="Accept paths in the cell file outside its folder (absolute or '../').",
    ),
]


def _bad(arg: str, msg: str, value: Any) -> None:
    from cloudtraj.errors import InputError

    raise InputError(msg, field=arg, value=value)


def _alpha(value: float) -> None:
    """``--alpha``, by the library's one check of alpha."""
    from cloudtraj._validate import check_alpha

    check_alpha(value, "--alpha")


def _int_in(arg: str, value: int | None, lo: int, hi: int) -> None:
    if value is not None and not lo <= value <= hi:
        _bad(arg, f"must be an integer in [{lo}, {hi}]", value)


def _float_in(arg: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        _bad(arg, f"must be a finite number in [{lo:g}, {hi:g}]", value)


#: ``--jmax`` of the planning commands (retime's option of the same name)
ZoneOpt = Annotated[
    str,
    typer.Option(
        "--zone",
        help="RAPID zones: 'auto' (per target, within --tol-deg), or a zone: fine, z1, ...",
    ),
]
TolDegOpt = Annotated[
    float,
    typer.Option(
        "--tol-deg",
        help=f"Joint tolerance of the RAPID targets and zones, degrees, {MIN_TOL_DEG:g} to "
        f"{MAX_TOL_DEG:g}.",
    ),
]
AllowInfeasibleCell = Annotated[
    bool,
    typer.Option(
        "--allow-infeasible",
        help="Write the robot programs of a plan that is not feasible, for simulation "
        "only (marked so in capitals; every RAPID procedure starts with EXIT).",
    ),
]
AllowDeviation = Annotated[
    bool,
    typer.Option(
        "--allow-deviation",
        help="Write a RAPID program whose stated joint deviation exceeds --tol-deg (a "
        "warning says so); default: refused, exit 2, nothing written.",
    ),
]


def _deviation(exc: Any) -> Any:
    """A DeviationError of the library in the CLI's words (its options)."""
    from cloudtraj.errors import InputError

    return InputError(
        f"--zone {exc.zone} gives a joint deviation of {exc.deviation_deg:.4f} deg (leg "
        f"{exc.leg}) against the tolerance --tol-deg {exc.tol_deg:g} deg: use --zone auto "
        "or a smaller zone, a larger --tol-deg, or --allow-deviation to write it anyway; "
        "nothing was written",
        field="--zone",
        value=exc.zone,
    )


#: RapidOptions' fields -> the CLI's options
_RAPID_FLAGS = {"module": "--module", "proc": "--proc", "tool": "--tool", "zone": "--zone"}
_RAPID_FLAGS |= {"speed": "--speed", "tol_deg": "--tol-deg", "spacing_s": "--spacing"}
_RAPID_FLAGS |= {"dwell_s": "--dwell", "allow_deviation": "--allow-deviation"}


def _rapid_options(**kw: Any) -> Any:
    """RapidOptions of the CLI's options, checked (errors name the options)."""
    from cloudtraj.errors import InputError
    from cloudtraj.report.export.rapid import RapidOptions

    _float_in("--tol-deg", kw["tol_deg"], MIN_TOL_DEG, MAX_TOL_DEG)
    opts = RapidOptions(**kw)
    try:
        opts.check()
    except InputError as exc:
        flag = _RAPID_FLAGS.get(exc.field or "", exc.field)
        raise InputError(exc.reason, field=flag, value=exc.value) from None
    return opts


JerkLimit = Annotated[
    str | None,
    typer.Option(
        "--jmax",
        help="Jerk limits, rad/s^3: one number for every joint or one per joint, comma "
        "separated, imposed in the search and the 1 ms check (default: none).",
    ),
]


def _jerk_limit(jmax: str | None) -> float | tuple[float, ...] | None:
    """``--jmax`` as PlanOptions.jerk_limit (its range is PlanOptions' check)."""
    if jmax is None:
        return None
    try:
        vals = tuple(float(x) for x in jmax.split(","))
    except ValueError:
        _bad("--jmax", "expected one number or comma-separated numbers (rad/s^3)", jmax)
    if not all(math.isfinite(v) and v > 0 for v in vals):
        _bad("--jmax", "expected finite positive limits (rad/s^3)", jmax)
    return vals[0] if len(vals) == 1 else vals


def _check_out_dir(out: Path, arg: str = "--out", given: Path | None = None) -> None:
    """``out`` is, or can be made, a writable folder: refuse before any work starts
    (``given``: the path the user gave, named in the message, when ``out`` is its folder)."""
    p = Path(out)
    shown = str(given if given is not None else out)
    if p.exists() and not p.is_dir():
        _bad(arg, ("" if given is None else f"{p} ") + "is a file, not a folder", shown)
    q = p.absolute()
    while not q.exists():
        if q.is_symlink():
            _bad(arg, f"{q} is a symbolic link to a missing path ({os.readlink(q)})", shown)
        q = q.parent
    if not q.is_dir():
        _bad(arg, f"cannot make the folder: {q} is a file", shown)
    if not os.access(q, os.W_OK | os.X_OK):
        _bad(arg, f"cannot write in {q}", shown)
    if q != p.absolute():  # the folder is to be made: try it (a file system such as /proc
        # refuses whatever the permissions say), with a folder of our own, removed at once
        import tempfile

        try:
            os.rmdir(tempfile.mkdtemp(prefix=".cloudtraj-probe-", dir=q))
        except OSError as exc:
            _bad(arg, f"cannot make a folder in {q}: {exc.strerror or exc}", shown)


def _check_out_file(out: Path, arg: str = "--out") -> None:
    """``out`` can be written as a file (not a folder; its folder exists or can be made)."""
    p = Path(out)
    if p.is_dir():
        _bad(arg, "is a folder, expected a file name", str(out))
    if p.is_symlink() and not p.exists():
        _bad(arg, f"is a symbolic link to a missing path ({os.readlink(p)})", str(out))
    _check_out_dir(p.parent if str(p.parent) else Path("."), arg, given=p)


@contextlib.contextmanager
def _writing(arg: str, out: Path) -> Iterator[None]:
    """A failed write of ``out`` (a folder that refuses files, as /proc; a disk full) as
    bad input naming the option and the user's path, never a temporary file's."""
    try:
        yield
    except OSError as exc:
        _bad(arg, f"cannot write {out}: {exc.strerror or type(exc).__name__}", str(out))


#: in a log (output not a terminal), a progress line at least this often, s
LOG_PERIOD_S = 4.0
#: the width of a log's lines (output not a terminal): wide enough that no table wraps
LOG_WIDTH = 1000


def _step_progress(bar: Any, task: Any) -> Callable[[str, int, int], None]:
    """The ``progress(step, done, total)`` of a command of steps (plan-cell, cycle) shown on
    ``bar``'s ``task`` as "planning: STEP" with its count; a step names stations and robots,
    so it is never markup; a signal is checked at each step."""
    from rich.markup import escape

    def tell(step: str, done: int, total: int) -> None:
        _interrupt.check()
        bar.update(task, description=f"planning: {escape(step)}", completed=done, total=total)

    return tell


def _progress_bar(console: Any) -> Any:
    """What a long step is doing, as :class:`rich.progress.Progress` (``add_task``,
    ``update``, a ``with`` block): in a terminal a bar with the count done, the time taken
    and the time left (ETA); when the output is not a terminal (a log, a pipe) a plain line
    at each new step and at least every :data:`LOG_PERIOD_S` s (:class:`_LogProgress`)."""
    if not console.is_terminal:
        return _LogProgress(console)
    from rich.progress import (
        BarColumn,
        Progress,
        ProgressColumn,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
    )
    from rich.text import Text

    class Count(ProgressColumn):  # "3/12"; "71" while the total is unknown (never "71/?")
        def render(self, task: Any) -> Text:
            done = f"{task.completed:g}" if task.completed == int(task.completed) else (
                f"{task.completed:.1f}")  # fmt: skip
            if task.total is None:
                return Text(done if task.completed else "")
            return Text(f"{done}/{task.total:g}")

    class Eta(ProgressColumn):  # "ETA 1 min 05 s" once the rate is known
        def render(self, task: Any) -> Text:
            left = task.time_remaining
            return Text("" if task.total is None or left is None else f"ETA {_duration(left)}")

    return Progress(
        SpinnerColumn(),
        TextColumn("{task.description}"),
        BarColumn(),
        Count(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        Eta(),
        console=console,
        transient=True,
    )


def _duration(s: float) -> str:
    """``"42 s"``, ``"3 min 05 s"``, ``"1 h 02 min"``."""
    s = max(0.0, s)
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


class _LogProgress:
    """:func:`_progress_bar` for output that is not a terminal: plain lines, no control
    characters. A line is printed when a task's description changes, and otherwise at
    most every :data:`LOG_PERIOD_S` s while it advances; a heartbeat thread prints one when
    nothing was printed for that long (a long plan, a compilation: never silent for more
    than twice the period). A step done within the period prints nothing (a bad input
    stays one line). Each line: time since the start, the description, the count
    done of the total and the ETA (from the rate so far) when the total is known."""

    def __init__(self, console: Any) -> None:
        import threading

        self._console = console
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._tasks: dict[int, dict[str, Any]] = {}
        self._t0 = 0.0
        self._last = 0.0
        self._thread = threading.Thread(target=self._beat, name="cloudtraj-progress", daemon=True)

    def __enter__(self) -> _LogProgress:
        import time

        self._t0 = self._last = time.monotonic()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def add_task(self, description: str, total: float | None = None, **fields: Any) -> int:
        import time

        k = len(self._tasks)
        now = time.monotonic()
        with self._lock:
            self._tasks[k] = {"description": description, "total": total, "completed": 0.0,
                              "info": fields.get("info", ""), "t0": now}  # fmt: skip
        return k  # printed when it changes or lasts (an answer at once prints no line)

    def update(self, task: int, **kw: Any) -> None:
        import time

        with self._lock:
            t = self._tasks[task]
            new = "description" in kw and kw["description"] != t["description"]
            t.update({k: v for k, v in kw.items() if k in t and k != "t0"})
            due = time.monotonic() - self._last >= LOG_PERIOD_S
        if new or due:
            self._print(task)

    def _line(self, task: int) -> str:
        import time

        from rich.markup import escape

        t = self._tasks[task]
        now = time.monotonic()
        # the description and info are rich markup, as in the bar (callers escape names)
        parts = [escape(f"[{_duration(now - self._t0)}] ") + str(t["description"])]
        total, done = t["total"], float(t["completed"] or 0.0)
        if total:
            parts.append(f"{done:g}/{total:g}" if done == int(done) else f"{done:.1f}/{total:g}")
            took = now - t["t0"]
            if 0 < done < total:
                parts.append(f"ETA {_duration(took / done * (total - done))}")
        elif done:
            parts.append(f"{done:g} done")
        if t["info"]:
            parts.append(str(t["info"]))
        return parts[0] + (": " + ", ".join(parts[1:]) if parts[1:] else "")

    def _print(self, task: int) -> None:
        import time

        with self._lock:
            line = self._line(task)
            self._last = time.monotonic()
        self._console.print(line, soft_wrap=True, highlight=False)
        with contextlib.suppress(Exception):
            self._console.file.flush()

    def _beat(self) -> None:
        import time

        while not self._stop.wait(0.5):
            with self._lock:
                quiet = time.monotonic() - self._last >= LOG_PERIOD_S
                last = max(self._tasks, default=None)
            if quiet and last is not None:
                self._print(last)


@app.command(cls=_Command)
def demo(
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("demo_out"),
    quick: Annotated[bool, typer.Option(help="Small search (under 2 minutes on 2 cores).")] = False,
    seed: Annotated[
        int,
        typer.Option(
            help=f"Seed of every search, 0 to {MAX_SEED} (1: the seed of the results the "
            "README shows; the other commands default to 0)."
        ),
    ] = 1,
    no_cache: NoCache = False,
) -> None:
    """The chapter's case study on the built-in cell (M1 -> M2): every profile at alpha 0.25,
    0.5 and 0.75 (alpha trades time against smoothness: 0 = smoothest, 1 = fastest), the
    results table (the chapter's Tables 6.2/6.3), the comparisons, figures, report and 3-D
    viewer.

    Example: [bold]cloudtraj demo --quick --out demo_out[/]
    """
    console = _console()

    def body() -> None:
        from rich.markup import escape

        from cloudtraj.report.casestudy import run_case_study

        _int_in("--seed", seed, 0, MAX_SEED)
        _check_out_dir(out)
        cell = _cell("demo", no_cache=no_cache)
        console.print(f"[bold]{cell.name}[/]\n{cell.robot.describe()}")

        def say(msg: str) -> None:
            _interrupt.check()  # between two plans: a swallowed Ctrl-C stops the next
            bar.update(task, description=f"planning: {escape(msg)}")

        def steps(done: float, total: int) -> None:
            bar.update(task, completed=done, total=total)

        import time

        started = time.time() - 1.0  # file times may be rounded
        try:
            with _progress_bar(console) as bar:
                task = bar.add_task("planning", total=12, info="")
                study = run_case_study(cell, out, quick=quick, seed=seed, progress=say, steps=steps)
            _interrupt.check()
        except KeyboardInterrupt:
            with _interrupt.deferred():
                _demo_interrupted(out, started)
        from rich.table import Table

        from cloudtraj.report.casestudy import fmt_jerk, table_rows

        t = Table(title="Results (in the form of Tables 6.2/6.3)")
        for col in (
            "case",
            "α",
            "jerk rad²/s⁵",
            "time s",
            "via-points (m)",
            "clearance m (where)",
            "feasible",
        ):
            t.add_column(col)
        for r in table_rows(study, cell):
            p, q = (escape(x) for x in r["min_clearance_pair"])
            t.add_row(
                r["case"],
                "-" if r["alpha"] is None else f"{r['alpha']:.2f}",
                fmt_jerk(r["jerk_rad2_s5"]),
                f"{r['execution_time_s']:.3f}",
                r["via_points"],
                f"{clearance_text(r['min_clearance_m'], r['min_clearance_cap_m'])} ({p} vs {q}, "
                f"t = {r['min_clearance_time_s']:.3f} s)",
                "yes" if r["feasible"] else "no",
            )
        console.print(t)
        for k, v in study.comparisons:
            console.print(f"  {k}: [bold]{v}[/]")
        console.print(f"Wrote {out}/report.md, report.html, viewer.html, figures and cases/.")

    _run(body)


def _demo_interrupted(out: Path, started: float) -> None:
    """Ctrl-C in the demo: keep the finished cases, write no report, exit 130.

    ``run_case_study`` stops at the interrupted case without saving it and writes the report
    files only after every case; report files left in ``out`` by an earlier run are removed
    (they would describe other results). ``out/INTERRUPTED.txt`` lists the cases kept.
    """
    cases = out / "cases"
    done = []
    if cases.is_dir():  # the cases this run finished (not those of an earlier run)
        done = sorted(
            p.name
            for p in cases.iterdir()
            if (p / "plan.json").is_file() and (p / "plan.json").stat().st_mtime >= started
        )
    for name in ("report.md", "report.html", "results.json", "viewer.html"):
        (out / name).unlink(missing_ok=True)
    if out.is_dir():
        from cloudtraj._io import atomic_write_text

        atomic_write_text(
            out / "INTERRUPTED.txt",
            "The demo was interrupted (Ctrl-C); no report was written.\n"
            "Finished cases kept in cases/: " + (", ".join(done) or "none") + "\n",
        )
    _fail(
        _interrupt.exit_code(),
        f"interrupted; {len(done)} finished case(s) kept in {cases}, no report written",
    )


@app.command("plan", cls=_Command)
def plan_cmd(
    cell: CellArg,
    from_: Annotated[str, typer.Option("--from", metavar="STATION", help="Start station.")],
    to: Annotated[str, typer.Option("--to", metavar="STATION", help="Goal station.")],
    profile: Annotated[
        str, typer.Option(help="quintic | quintic-via | sextic-via | bspline")
    ] = "bspline",
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    via: Annotated[
        int, typer.Option(help=f"Via-points, 1 (0 without a B-spline) to {MAX_VIA}.")
    ] = 4,
    seed: Annotated[int, typer.Option(help=_SEED_HELP)] = 0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("plan_out"),
    pareto: Annotated[
        bool, typer.Option(help="NSGA-II time-jerk front instead of one alpha.")
    ] = False,
    pop_size: Annotated[int, typer.Option(help=f"GA population, 2 to {MAX_POP_SIZE:,}.")] = 48,
    generations: Annotated[
        int, typer.Option(help=f"GA generations, 1 to {MAX_GENERATIONS:,}.")
    ] = 150,
    search: Annotated[
        str,
        typer.Option(
            help="local (seeds, then CMA-ES, stopped on stagnation; the GA only where it "
            "finds nothing feasible) or global (the GA of --pop-size x --generations)."
        ),
    ] = "local",
    time_limit: Annotated[
        float | None,
        typer.Option(help="Return the best plan found within about this many seconds, (0, 86400]."),
    ] = None,
    dt: Annotated[
        float,
        typer.Option(help=f"Constraint sample step in the search, s, {MIN_DT:g} to {MAX_DT:g}."),
    ] = 0.025,
    figures: Annotated[bool, typer.Option(help="Write figures and the viewer.")] = True,
    orientation: Annotated[
        str, typer.Option(help="Via-point orientation: slerp (tool turns evenly) or joint.")
    ] = "slerp",
    lead: Annotated[str, typer.Option(help="Lead point: wrist, flange or tcp.")] = "wrist",
    jmax: JerkLimit = None,
    processes: Annotated[
        int | None,
        typer.Option(
            help=f"Processes sharing the search, 1 to {MAX_PROCESSES} (default: the allowed cores)."
        ),
    ] = None,
    allow_outside: AllowOutside = False,
    no_cache: NoCache = False,
) -> None:
    """Plan one transfer; write plan.json, trajectory.csv, figures and viewer.html.

    Example: [bold]cloudtraj plan demo --from M1 --to M2 --profile bspline --alpha 0.75 --out out[/]
    """
    console = _console()

    def body() -> None:
        if profile not in PROFILES:
            _bad("--profile", f"unknown profile; expected {', '.join(PROFILES)}", profile)
        _alpha(alpha)
        _int_in("--via", via, 1 if profile == "bspline" else 0, MAX_VIA)
        _int_in("--pop-size", pop_size, 2, MAX_POP_SIZE)
        _int_in("--generations", generations, 1, MAX_GENERATIONS)
        _float_in("--dt", dt, MIN_DT, MAX_DT)
        _int_in("--processes", processes, 1, MAX_PROCESSES)
        _int_in("--seed", seed, 0, MAX_SEED)
        if search not in SEARCHES:
            _bad("--search", f"expected {' or '.join(SEARCHES)}", search)
        if time_limit is not None and not (math.isfinite(time_limit) and 0 < time_limit <= 86400):
            _bad("--time-limit", "must be a number of seconds in (0, 86400]", time_limit)
        if orientation not in tuple(Orientation):
            _bad("--orientation", "expected slerp or joint", orientation)
        if lead not in tuple(Lead):
            _bad("--lead", "expected wrist, flange or tcp", lead)
        if from_ == to:
            _bad("--to", "is the start station: a transfer needs two different stations", to)
        _check_out_dir(out)
        names = _names(cell)  # a typo answered before the cell and its model are loaded
        if not names.multi:
            for arg, name in (("--from", from_), ("--to", to)):
                names.check_station(name, arg)
        c = _cell(cell, allow_outside, no_cache)
        from cloudtraj._names import did_you_mean
        from cloudtraj.planning.api import PlanOptions, PlanRequest, plan
        from cloudtraj.workcell.cell import station_list

        for arg, name in (("--from", from_), ("--to", to)):
            if name not in c.stations:
                _bad(
                    arg,
                    f"no station named '{name}'{did_you_mean(name, c.stations)}; the cell has "
                    f"{station_list(c.stations)}",
                    name,
                )
        jl = _jerk_limit(jmax)
        if isinstance(jl, tuple) and len(jl) != c.robot.n_joints:
            _bad("--jmax", f"expected one number or {c.robot.n_joints} (one per joint)", jmax)
        opts = PlanOptions(
            pop_size=pop_size, generations=generations, dt=dt, orientation=orientation,
            lead=lead, search=search, jerk_limit=jl,
        )  # fmt: skip
        # the request is checked once, here, before any search
        request = PlanRequest(
            c, from_, to, profile=profile, n_via=via, alpha=alpha, seed=seed, pareto=pareto,
            options=opts,
        )  # fmt: skip
        with _progress_bar(console) as bar:
            # the local search stops on stagnation: no total, the bar pulses
            total = generations if search == "global" or pareto else None
            task = bar.add_task(f"{from_} -> {to} {profile}", total=total, info="")

            def prog(g: int, n: int, f: float, feas: bool) -> None:
                _interrupt.check()
                bar.update(
                    task,
                    completed=g,
                    total=n or None,
                    info=f"gen {g}: best {f:.4g} {'feasible' if feas else 'not feasible yet'}",
                )

            res = plan(request, progress=prog, processes=processes, time_limit=time_limit)
        stopped = res.status is Status.INTERRUPTED
        with _interrupt.deferred():  # the best so far, marked interrupted, is written whole
            res.save(out)
        if figures and not stopped:
            from cloudtraj.report.casestudy import plan_figures

            plan_figures(out, c, [(f"{profile} α={alpha}", res)])
            if res.front is not None and len(res.front):
                from cloudtraj.report.figures import pareto_front

                pareto_front(
                    out / "pareto_front.png",
                    res.front,
                    [(f"α={alpha}", res.execution_time_s, res.jerk_integral)],
                )
        from rich.markup import escape

        from cloudtraj.planning.verify import least_clearance_profile

        least = least_clearance_profile(c, res.trajectory, opts.verify_dt)
        a, b = (escape(x) for x in least.pair)
        console.print(
            f"{res.status.value}: time {res.execution_time_s:.3f} s, jerk "
            f"{res.jerk_integral:.4g}, clearance "
            f"{clearance_text(res.min_clearance_m, c.collision_model.max_distance)} ({a} vs {b}, "
            f"t = {least.time_s:.3f} s); wrote {escape(str(out))}"
        )
        if stopped:
            _fail(_interrupt.exit_code(), res.message)
        if EXIT_CODES[res.status]:
            _fail(EXIT_CODES[res.status], res.message)

    _run(body)


@app.command(cls=_Command)
def check(
    cell: CellArg,
    traj: Annotated[
        Path, typer.Argument(help="CSV with columns t, q1..q6 (rad), optionally more.")
    ],
    allow_outside: AllowOutside = False,
    no_cache: NoCache = False,
) -> None:
    """Check a joint trajectory against the limits and collisions (1 ms resampling).

    Example: [bold]cloudtraj check demo plan_out/trajectory.csv[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np
        from rich.markup import escape
        from scipy.interpolate import make_interp_spline

        from cloudtraj.errors import InputError
        from cloudtraj.planning.verify import least_clearance, verify
        from cloudtraj.report.export import read_joint_csv

        t, q = read_joint_csv(traj)
        if len(t) < 2:
            raise InputError(
                f"holds {len(t)} row: a trajectory needs at least 2 (t, q1..qn) rows",
                file=str(traj),
            )
        if not t[-1] - t[0] <= MAX_CHECK_SAMPLES * 0.001:
            raise InputError(
                f"spans {t[-1] - t[0]:.6g} s: more than {MAX_CHECK_SAMPLES:,} samples at 1 ms "
                f"(at most {MAX_CHECK_SAMPLES * 0.001:g} s)",
                file=str(traj),
                field="t",
            )
        c = _cell(cell, allow_outside, no_cache)
        n = c.robot.n_joints
        if q.shape[1] < n:
            raise InputError(
                f"needs {n} joint columns q1..q{n}, found {q.shape[1]}", file=str(traj)
            )
        q = q[:, :n]
        far = np.argwhere(~(np.abs(q) <= 1e3))
        if len(far):
            r, j = (int(v) for v in far[0])
            raise InputError(
                "joint angles must lie within +-1000 rad",
                file=str(traj),
                field=f"data row {r + 1}, column q{j + 1}",
                value=float(q[r, j]),
            )
        k = min(5, len(t) - 1)
        spl = make_interp_spline(t, q, k=k)
        tt = np.arange(t[0], t[-1] + 1e-12, 0.001)
        ver = verify(c, tt, spl(tt), spl(tt, 1), spl(tt, 2))
        least = least_clearance(c, tt, spl(tt))
        a, b = least.pair
        kind = c.check(spl(tt), names=False)
        by = []
        for what, cl, pr in (
            ("machines", kind.machine_clearance_m, kind.machine_pairs),
            ("self", kind.self_clearance_m, kind.self_pairs),
        ):
            if cl is not None and pr is not None and np.isfinite(cl).any():
                i = int(np.argmin(cl))
                x, y = (escape(v) for v in pr[i])
                cl_i = clearance_text(float(cl[i]), c.collision_model.max_distance)
                by.append(f"{what} {cl_i} ({x} vs {y}, t = {tt[i]:.3f} s)")
        if by:
            console.print("clearance by kind: " + "; ".join(by))
        console.print(
            f"min clearance {clearance_text(ver.min_clearance_m, c.collision_model.max_distance)}"
            f" ({escape(a)} vs {escape(b)}, t = "
            f"{least.time_s:.3f} s); peak ratios v "
            f"{ver.velocity_ratio.max():.3f}, a {ver.acceleration_ratio.max():.3f}, "
            f"torque {ver.torque_ratio.max():.3f}"
        )
        if not ver.feasible:
            # the worst first: by how far each is over its limit
            for v in sorted(ver.violations, key=_severity, reverse=True):
                console.print(f"  FAIL {escape(v.message())}")
            _fail(1, "the trajectory violates the constraints above")
        console.print("OK: every limit holds and no collision at 1 ms sampling")

    _run(body)


@app.command(cls=_Command)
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
    zone: ZoneOpt = "auto",
    speed: Annotated[
        str, typer.Option(help="RAPID speeddata of the timed moves (\\T sets the time).")
    ] = "v1000",
    tol_deg: TolDegOpt = 0.1,
    spacing: Annotated[
        float | None,
        typer.Option(help=f"Largest time between two RAPID targets, s, 0.001 to {MAX_DELAY_S:g}."),
    ] = None,
    dwell: Annotated[
        float, typer.Option(help=f"RAPID cycle: WaitTime after each leg, s, 0 to {MAX_DELAY_S:g}.")
    ] = 0.0,
    allow_deviation: AllowDeviation = False,
    allow_infeasible: Annotated[
        bool,
        typer.Option(
            "--allow-infeasible",
            help="Write a plan that is not feasible at its 1 ms check, or was interrupted, "
            "for simulation only: marked so in capitals, and a RAPID program ends (EXIT) "
            "before its first move.",
        ),
    ] = False,
) -> None:
    """Export a plan as an ABB RAPID module, a ROS JointTrajectory (YAML) or a CSV.

    The outputs are sampled from the plan's exact polynomial (plan.json); a plan saved
    without one is read from its trajectory.csv. RAPID: the trajectory is sampled at 1 ms
    and reduced to the fewest joint targets it needs so that joint-linear motion stays
    within --tol-deg; each MoveAbsJ carries the planned time (\\T).

    Before anything is written, every plan is checked against itself (its polynomial ends
    at its request's q_start and q_goal, its verdict agrees with its violations) and its
    limits and collisions are verified again at 1 ms on the cell; a plan that is not
    feasible there, or was interrupted, is refused (exit 2) unless --allow-infeasible.

    Example: [bold]cloudtraj export plan_out/plan.json --format rapid --module Cell1
    --tol-deg 0.1[/]
    """
    console = _console()

    def body() -> None:
        import re

        from cloudtraj.errors import DeviationError, InputError
        from cloudtraj.report import export as ex

        if format not in ("rapid", "ros", "csv"):
            raise InputError("expected rapid, ros or csv", field="--format", value=format)
        if format != "rapid" and len(plan_json) != 1:
            raise InputError(
                f"--format {format} takes one plan.json, got {len(plan_json)}",
                field="PLAN_JSON",
            )
        # everything is read and checked before any writer runs; a plan.json with the
        # polynomial is exported from it, one without from the trajectory.csv beside it
        plans = [(pj, ex.read_plan_source(pj)) for pj in plan_json]
        pj0, src0 = plans[0]
        meta0 = src0.meta
        suffix = {"rapid": ".mod", "ros": ".yaml", "csv": ".csv"}[format]
        dest = out or pj0.with_name(f"plan_{format}{suffix}")
        _check_out_file(dest)
        if format == "rapid":
            if spacing is not None:
                _float_in("--spacing", spacing, 1e-3, MAX_DELAY_S)
            _float_in("--dwell", dwell, 0.0, MAX_DELAY_S)
            opts = _rapid_options(
                module=module, proc=proc, tool=tool, zone=zone, speed=speed, tol_deg=tol_deg,
                spacing_s=spacing, dwell_s=dwell, allow_deviation=allow_deviation,
            )  # fmt: skip
        c = _export_cell(cell, plans)
        # every plan verified again at 1 ms on its cell: an unsafe one is refused
        checks = [ex.check_source(src, c, file=str(pj)) for pj, src in plans]
        unsafe = [k for k in checks if not k.safe]
        if unsafe and not allow_infeasible:
            _fail(EXIT_BAD_INPUT, unsafe[0].refusal())
        sim = [ln for k in unsafe for ln in k.warning()]
        if sim:
            from rich.markup import escape

            console.print(
                f"[yellow]warning:[/] {escape(unsafe[0].refusal().split('; not exported')[0])}; "
                f"writing {escape(str(dest))} FOR SIMULATION ONLY (--allow-infeasible)",
                soft_wrap=True,
            )
        if format in ("ros", "csv"):
            data0 = src0.samples()
            t, q = data0["t"], data0["q"]
            with _writing("--out", dest):
                if format == "ros":
                    names = [f"joint_{i + 1}" for i in range(q.shape[1])]
                    ex.to_ros_yaml(
                        dest, t, q, data0.get("qd"), data0.get("qdd"), joint_names=names,
                        warning=_sim_banner(sim),
                    )  # fmt: skip
                else:
                    ex.to_csv(
                        dest, t, q, data0.get("qd"), data0.get("qdd"), warning=_sim_banner(sim)
                    )
            console.print(f"wrote {dest} ({meta0.get('profile', '?')}, {t[-1]:.3f} s)")
            return
        legs = []
        used: set[str] = set()
        for k, (pj, src) in enumerate(plans):
            meta = src.meta
            tt, qq = src.resampled(0.001)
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
            try:
                start = ex.rapid_station(c, str(meta.get("start", "")), qq[0])
                goal = ex.rapid_station(c, str(meta.get("goal", "")), qq[-1])
            except InputError as exc:
                raise InputError(
                    exc.reason, file=str(pj), field=exc.field, value=exc.value
                ) from None
            legs.append(ex.RapidLeg(name, tt, qq, start, goal))
        try:
            with _writing("--out", dest):
                res = ex.to_rapid_cycle(
                    dest,
                    legs,
                    options=opts,
                    tool=c.tool,
                    tcp_fk=c.tcp_positions,
                    tcp_pose=lambda q: c.robot.fk(q) @ c.tool.tcp,
                    main=len(plans) > 1,
                    base=c.base,
                    simulation_only=sim,
                )
        except DeviationError as exc:
            raise _deviation(exc) from None
        except InputError as exc:
            if not (exc.field or "").startswith("legs["):
                raise
            k = int((exc.field or "")[5:].split("]")[0])
            raise InputError(exc.reason, file=str(plans[k][0]), field=exc.field) from None
        n_fine = sum(z.count("fine") - 1 for z in res.zones)
        console.print(
            f"wrote {dest}: {len(legs)} leg(s), {res.n_targets} targets from "
            f"{sum(res.samples)} samples at 1 ms, largest joint deviation "
            f"{max(res.max_deviation_deg):.4f} deg with the zones' corner paths "
            f"(tolerance {tol_deg:g} deg), {n_fine} intermediate fine point(s)"
            + (" FOR SIMULATION ONLY (EXIT before the first move)" if sim else "")
        )

    _run(body)


def _sim_banner(lines: list[str]) -> list[str]:
    """The capitals a file written with --allow-infeasible opens with ([] for a safe one)."""
    if not lines:
        return []
    return ["FOR SIMULATION ONLY: NOT SAFE TO RUN ON A ROBOT (--allow-infeasible).", *lines]


def _export_cell(cell: str | None, plans: list[tuple[Path, Any]]) -> Any:
    """export's cell (with its collision model, for the 1 ms check): ``--cell``, or the
    built-in cell when every plan was made on it."""
    from cloudtraj.errors import InputError

    if cell is None:
        import yaml

        from cloudtraj._io import packaged_file

        with packaged_file("workcell", "demo_cell.yaml") as demo:
            demo_name = str(yaml.safe_load(demo.read_text(encoding="utf-8"))["name"])
        made_on = {str(src.meta.get("cell", "")) for _, src in plans}
        if made_on != {demo_name}:
            other = sorted(made_on - {demo_name})[0]
            raise InputError(
                f"the plan was made on cell {other!r}: give its YAML with --cell (the plan "
                "is checked on it at 1 ms; tool data and zones come from it)",
                field="--cell",
            )
    return _cell(cell or "demo")


@app.command("cell", cls=_Command)
def cell_cmd(
    cell: CellArg,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("cell_out"),
    list_: Annotated[
        bool,
        typer.Option(
            "--list",
            help="Print the machines, stations and robots as tables and stop (no figures; "
            "also for a cell of several robots, or 'twin').",
        ),
    ] = False,
    allow_outside: AllowOutside = False,
    no_cache: NoCache = False,
) -> None:
    """Draw a cell (top and isometric maps, viewer) and check its stations before planning.

    Stations are shown in mm and degrees (TCP in the cell frame, approach included; joint
    angles) with their ABB configuration [cf1,cf4,cf6,cfx].

    Example: [bold]cloudtraj cell my_cell.yaml --out cell_out[/], [bold]cloudtraj cell
    demo --list[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np

        from cloudtraj.report import figures
        from cloudtraj.report.casestudy import scene_clouds
        from cloudtraj.report.viewer import write_viewer

        if list_:
            _list_cell(console, cell, allow_outside)
            return
        _check_out_dir(out)
        c = _cell(cell, allow_outside, no_cache)
        console.print(repr(c), markup=False)
        cm = c.collision_model
        mem = cm.memory
        console.print(
            f"collision model: resolution {cm.resolution:g} m, memory "
            f"{sum(mem.values()) / 2**20:.1f} MiB ("
            + ", ".join(f"{k} {v / 2**20:.1f}" for k, v in mem.items())
            + " MiB)"
        )
        q0 = c.station_q(next(iter(c.stations))) if c.stations else c.home()
        clouds = scene_clouds(c, q0)
        st = np.array([s.tcp[:3, 3] for s in c.stations.values()]).reshape(-1, 3)
        for view in ("top", "iso"):
            figures.cloud_map(
                out / f"cell_{view}.png",
                clouds,
                [],
                [("stations (TCP)", st)] if len(st) else [],
                view=view,
                title=c.name,
            )
        from cloudtraj.report.casestudy import machine_scene

        machine_clouds, solids = machine_scene(c)
        write_viewer(
            out / "cell_viewer.html",
            clouds=machine_clouds + clouds[len(c.machines) :],  # then the robot and tool
            trajectories=[],
            title=c.name,
            solids=solids,
        )
        from rich.markup import escape

        from cloudtraj.planning.verify import least_clearance

        for row in c.station_table():
            q = c.station_q(row["name"])
            least = least_clearance(c, [0.0], q[None])
            a, b = least.pair
            xyz = ", ".join(f"{v:.1f}" for v in row["xyz_mm"])
            qd = ", ".join(f"{v:.2f}" for v in row["q_deg"])
            conf = ",".join(str(v) for v in row["conf"])
            console.print(
                f"station {escape(row['name'])}: TCP ({xyz}) mm, q = \\[{qd}] deg, conf "
                f"\\[{conf}], clearance {clearance_text(least.clearance_m, cm.max_distance)} "
                f"({escape(a)} vs {escape(b)})",
                soft_wrap=True,
            )
        console.print(f"wrote {out}/cell_top.png, cell_iso.png, cell_viewer.html")

    _run(body)


def _list_cell(console: Any, cell: str, allow_outside: bool) -> None:
    """``cloudtraj cell --list``: machines, stations and robots of a cell, as tables."""
    from rich.table import Table
    from rich.text import Text

    from cloudtraj.workcell.multi import MultiCell, load_cell

    def row(table: Any, *cells: Any) -> None:  # names come from the file: never markup
        table.add_row(*(Text(str(c)) for c in cells))

    if cell == "demo":
        c: Any = _cell("demo", model=False)
    elif cell == "twin":
        c = MultiCell.demo("twin")
    else:
        c = load_cell(cell, allow_outside=allow_outside)
    arms = c.arms if isinstance(c, MultiCell) else {"": c}
    machines = c.machines
    tm = Table(title=f"{c.name}: machines")
    for col in ("machine", "points", "capacity", "x range (mm)", "y range (mm)", "z range (mm)"):
        tm.add_column(col)
    for m in machines:
        lo, hi = m.cloud.bounds
        rng = [f"{lo[k] * 1000:.0f} .. {hi[k] * 1000:.0f}" for k in range(3)]
        row(tm, m.name, f"{len(m.cloud):,}", str(m.capacity), *rng)
    console.print(tm)
    tr = Table(title="robots")
    for col in ("robot", "model", "base xyz (mm)", "tool", "tool mass (kg)", "TCP (mm, flange)"):
        tr.add_column(col)
    for r, arm in arms.items():
        b = ", ".join(f"{v * 1000:.0f}" for v in arm.base[:3, 3])
        tcp = ", ".join(f"{v * 1000:.1f}" for v in arm.tool.tcp[:3, 3])
        row(tr, r or "-", arm.robot.name, b, arm.tool.name, f"{arm.tool.mass:g}", tcp)
    console.print(tr)
    ts = Table(title="stations (TCP in the cell frame, approach included)")
    cols = ["station", "robot", "machine", "x, y, z (mm)", "rpy (deg)", "q (deg)", "conf", "taught"]
    for col in cols:
        ts.add_column(col)
    for r, arm in arms.items():
        for st in arm.station_table():
            row(
                ts,
                st["name"],
                r or "-",
                st["machine"] or "-",
                ", ".join(f"{v:.1f}" for v in st["xyz_mm"]),
                ", ".join(f"{v:.1f}" for v in st["rpy_deg"]),
                ", ".join(f"{v:.2f}" for v in st["q_deg"]),
                "[" + ",".join(str(v) for v in st["conf"]) + "]",
                st["taught"],
            )
    console.print(ts)


@app.command(cls=_Command)
def retime(
    waypoints: Annotated[Path, typer.Argument(help="CSV of joint waypoints (rad), one per row.")],
    vmax: Annotated[
        str, typer.Option(help=f"Velocity limits, comma separated, rad/s; each in {_LIM_RANGE}.")
    ],
    amax: Annotated[str, typer.Option(help=f"Acceleration limits, rad/s^2; each in {_LIM_RANGE}.")],
    jmax: Annotated[str, typer.Option(help=f"Jerk limits, rad/s^3; each in {_LIM_RANGE}.")],
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    knots: Annotated[
        int,
        typer.Option(
            help=f"Pieces per waypoint interval, 0 (default: 2) to {MAX_RETIME_KNOTS}; "
            f"intervals x pieces at most {MAX_RETIME_PIECES}."
        ),
    ] = 0,
    out: Annotated[Path, typer.Option(help="Output CSV of the sampled trajectory.")] = Path(
        "retimed.csv"
    ),
    dt: Annotated[
        str,
        typer.Option(
            help=f"Output sample step, s, in [{MIN_OUT_DT:g}, {MAX_DT:g}] (at most "
            f"{MAX_OUTPUT_SAMPLES:,} samples)."
        ),
    ] = "0.01",
) -> None:
    """Jerk-limited time-jerk retiming through given joint waypoints (rest at both ends).

    The waypoint velocities and accelerations are chosen with the intervals; two
    waypoints at --alpha 1 give the exact time-optimal (double-S) motion. Waypoints: finite
    joint angles within +-100 rad, at most 101 rows.

    Example: [bold]cloudtraj retime wp.csv --vmax 1.9,1.5,1.5,3.3,2.4,4
    --amax 5,5,7,40,27,59 --jmax 50,50,70,400,270,590 --alpha 1[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np

        from cloudtraj.errors import InputError
        from cloudtraj.report.export import to_csv
        from cloudtraj.trajectory.retime import retime as _retime
        from cloudtraj.trajectory.retime import sample_times

        _alpha(alpha)
        _int_in("--knots", knots, 0, MAX_RETIME_KNOTS)
        try:
            step = float(dt)
        except ValueError:
            step = math.nan
        if not (math.isfinite(step) and MIN_OUT_DT <= step <= MAX_DT):
            _bad("--dt", f"must be a number of seconds in [{MIN_OUT_DT:g}, {MAX_DT:g}]", dt)

        def vec(s: str, name: str) -> Any:
            try:
                arr = np.array([float(x) for x in s.split(",")])
            except ValueError:
                raise InputError("expected comma-separated numbers", field=name, value=s) from None
            if not np.all(np.isfinite(arr)):
                raise InputError("expected finite numbers (no NaN or inf)", field=name, value=s)
            if np.any(arr < MIN_JOINT_LIMIT) or np.any(arr > MAX_JOINT_LIMIT):
                raise InputError(f"expected limits in {_LIM_RANGE}", field=name, value=s)
            return arr

        lims = [vec(v, n) for v, n in ((vmax, "--vmax"), (amax, "--amax"), (jmax, "--jmax"))]
        _check_out_file(out)
        if not waypoints.is_file():
            raise InputError("file not found", file=str(waypoints))
        try:
            wp = np.loadtxt(waypoints, delimiter=",", ndmin=2, comments="#")
        except (ValueError, UnicodeDecodeError) as exc:
            raise InputError(
                f"expected numeric rows of joint angles: {exc}", file=str(waypoints)
            ) from None
        if not np.all(np.isfinite(wp)):
            i = int(np.argwhere(~np.isfinite(wp))[0][0])
            raise InputError(
                f"row {i + 1} holds NaN or inf; expected finite joint angles",
                file=str(waypoints),
                field="waypoints",
            )
        far = np.argwhere(~(np.abs(wp) <= MAX_JOINT_RAD))
        if len(far):
            i, j = (int(v) for v in far[0])
            raise InputError(
                f"joint angles must lie within +-{MAX_JOINT_RAD:g} rad",
                file=str(waypoints),
                field=f"row {i + 1}, column {j + 1}",
                value=float(wp[i, j]),
            )
        m, n = wp.shape
        if not 2 <= m <= MAX_RETIME_PIECES // 2 + 1:
            raise InputError(
                f"holds {m} waypoint rows; expected 2 to {MAX_RETIME_PIECES // 2 + 1}",
                file=str(waypoints),
            )
        for arr, name in zip(lims, ("--vmax", "--amax", "--jmax"), strict=True):
            if len(arr) != n:
                raise InputError(
                    f"gives {len(arr)} limits for {n} joints (the waypoints' columns)",
                    field=name,
                    value=",".join(f"{v:g}" for v in arr),
                )
        pieces = (m - 1) * (knots or 2)
        if pieces > MAX_RETIME_PIECES:
            _bad(
                "--knots",
                f"{m - 1} intervals x {knots or 2} pieces = {pieces}; at most {MAX_RETIME_PIECES}",
                knots,
            )
        # the time-optimal rest-to-rest times bound the duration from below: refuse a
        # trajectory that would be too long to write before optimizing it
        from cloudtraj.trajectory.double_s import double_s_time

        t_low = float(np.sum(np.max(double_s_time(np.abs(np.diff(wp, axis=0)), *lims), axis=1)))
        if t_low / step > MAX_OUTPUT_SAMPLES:
            _bad(
                "--dt",
                f"the motion lasts at least {t_low:.6g} s under these limits: more than "
                f"{MAX_OUTPUT_SAMPLES:,} samples at {step:g} s (raise the limits or --dt)",
                dt,
            )
        traj = _retime(wp, lims[0], lims[1], lims[2], alpha, knots=knots or None)
        t = sample_times(traj, step, name="--dt")
        s = traj.sample(t)
        to_csv(out, t, s.q, s.qd, s.qdd, s.qddd)
        T = float(traj.duration)
        console.print(
            f"duration {T:.4f} s, waypoint intervals "
            f"{np.round(traj.info.intervals, 4).tolist()} s, "
            f"jerk integral {float(traj.jerk_integral().sum()):.4g} ({traj.info.method}); "
            f"wrote {len(t)} samples to {out}"
        )
        info = traj.info
        line = f"solver: {info.status}; returned: {info.chosen}"
        if info.status == "not converged":
            line += f" (the solve did not converge: {info.reason})"
        console.print(line, markup=False)

    _run(body)


def main_batch(
    jobs_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    *,
    allow_outside: bool = False,
    on_loaded: Callable[[int], None] | None = None,
) -> list[JobResult]:
    """Plan a jobs file into ``out`` (``cloudtraj batch``).

    ``scheduler``: the address of a running Dask scheduler; otherwise a local cluster of
    ``workers`` processes (default: one per CPU); ``workers=0`` plans serially in-process.
    ``allow_outside``: see :func:`cloudtraj.batch.load_jobs`. A failed job is a result
    (status FAILED or NO_PLAN, with the reason); the command exits 1 when there is any.
    ``on_loaded(n)`` is told the number of jobs once the file is read, before any starts.
    """
    from cloudtraj.batch import load_jobs, local_client, plan_many

    jobs = load_jobs(jobs_path, allow_outside=allow_outside)
    if on_loaded is not None:
        on_loaded(len(jobs))
    if workers == 0 and not scheduler:
        return plan_many(jobs, out=out, progress=progress)
    with local_client(workers, scheduler=scheduler) as client:
        return plan_many(jobs, client=client, out=out, progress=progress)


@app.command(cls=_Command)
def batch(
    jobs: Annotated[
        Path, typer.Argument(help="A jobs YAML file (cell + list of jobs; lists sweep).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("batch_out"),
    scheduler: Annotated[str | None, typer.Option(help="Address of a Dask scheduler.")] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            help=f"Local worker processes, 0 (serial) to {MAX_PROCESSES} (default: cores)."
        ),
    ] = None,
    allow_outside: AllowOutside = False,
) -> None:
    """Run many plans on a Dask cluster (local by default) and write a summary.

    Exits 1 when any job failed or had nothing to plan (each is printed), 130 when
    interrupted (the summary lists the jobs not planned; a rerun plans them), 0 otherwise
    (infeasible plans are results, not failures).

    Example: [bold]cloudtraj batch jobs.yaml --out batch_out --workers 2[/]
    """
    console = _console()

    def body() -> None:
        from rich.markup import escape

        from cloudtraj.status import Status

        _int_in("--workers", workers, 0, MAX_PROCESSES)
        _check_out_dir(out)
        failed = [0]
        with _progress_bar(console) as bar:
            task = bar.add_task("jobs", total=None, info="")

            def progress(done: int, n: int, r: Any) -> None:
                failed[0] += r.status in (Status.FAILED, Status.NO_PLAN)
                bar.update(task, completed=done, total=n, info=f"{failed[0]} failed")

            results = main_batch(
                jobs,
                out,
                scheduler=scheduler,
                workers=workers,
                allow_outside=allow_outside,
                progress=progress,
                on_loaded=lambda n: bar.update(task, completed=0, total=n),
            )
        bad = [r for r in results if r.status in (Status.FAILED, Status.NO_PLAN)]
        for r in bad:
            # a reason may hold brackets (field paths, "[bug at ...]"): never markup
            console.print(
                escape(f"  {r.status.value.upper()} {r.name}: {r.reason}"), soft_wrap=True
            )
        console.print(escape(f"{len(results)} jobs, {len(bad)} failed; wrote {out}/summary.md"))
        stopped = sum(r.status is Status.INTERRUPTED for r in results)
        if stopped:
            _fail(
                _interrupt.exit_code(),
                f"interrupted; {stopped} of {len(results)} jobs not finished",
            )
        if bad:
            _fail(1, f"{len(bad)} of {len(results)} jobs failed (listed above)")

    _run(body)


def _multi_cell(cell: str, allow_outside: bool, no_cache: bool) -> Any:
    """A multi-robot cell: a file with 'robots', or 'twin' for the built-in one."""
    from cloudtraj.workcell.multi import MultiCell

    if no_cache:
        os.environ["CLOUDTRAJ_NO_CACHE"] = "1"
    if cell == "twin":
        return MultiCell.demo("twin")
    if cell == "demo":
        _bad("CELL", "is the built-in cell of one robot; give a cell with robots, or 'twin'", cell)
    return MultiCell.from_yaml(cell, allow_outside=allow_outside)


def _options(pop_size: int, generations: int, jmax: str | None = None) -> Any:
    from dataclasses import replace

    from cloudtraj.planning.multi import FAST_OPTIONS

    _int_in("--pop-size", pop_size, 2, MAX_POP_SIZE)
    _int_in("--generations", generations, 1, MAX_GENERATIONS)
    return replace(
        FAST_OPTIONS, pop_size=pop_size, generations=generations, jerk_limit=_jerk_limit(jmax)
    )


def _split_leg(spec: str, legs: str, stations: Any, file: str | None = None) -> tuple[str, str]:
    """FROM and TO of a task's ``FROM-TO``: the one cut at a '-' whose two sides are
    stations of the cell (station names may hold '-', as ``R2-M5``); an error names the
    cell ``file`` when given."""
    from cloudtraj.errors import InputError

    try:
        return _cut_leg(spec, legs, stations)
    except InputError as exc:
        if file is None:
            raise
        raise InputError(exc.reason, file=file, field=exc.field, value=exc.value) from None


def _cut_leg(spec: str, legs: str, stations: Any) -> tuple[str, str]:
    cuts = [(legs[:i], legs[i + 1 :]) for i, ch in enumerate(legs) if ch == "-"]
    cuts = [(a, b) for a, b in cuts if a and b]
    known = [(a, b) for a, b in cuts if a in stations and b in stations]
    if len(known) == 1:
        return known[0]
    if len(known) > 1:
        _bad("--task", f"'{legs}' splits into two stations in {len(known)} ways; ambiguous", spec)
    if len(cuts) == 1:
        a, b = cuts[0]
        unknown = a if a not in stations else b
        from cloudtraj._names import did_you_mean

        _bad(
            "--task",
            f"no station named '{unknown}'{did_you_mean(unknown, stations)}; the cell has "
            f"{', '.join(stations)}",
            spec,
        )
    _bad(
        "--task",
        f"no cut of '{legs}' at a '-' gives two stations; the cell has {', '.join(stations)}",
        spec,
    )
    raise AssertionError  # pragma: no cover - _bad raises


def _write_multi(
    console: Any,
    out: Path,
    c: Any,
    res: Any,
    figures: bool,
    rapid: Any = None,
    allow_infeasible: bool = False,
) -> None:
    from cloudtraj.errors import DeviationError
    from cloudtraj.report.multi import write_cell_outputs

    try:
        write_cell_outputs(
            out, c, res, figures=figures, rapid_options=rapid, allow_infeasible=allow_infeasible
        )
    except DeviationError as exc:
        raise _deviation(exc) from None
    console.print(res.summary(), soft_wrap=True, highlight=False, markup=False)
    console.print(f"wrote {out}")
    if not res.feasible:
        viol = res.violations[0] if res.violations else res.message
        what = (
            "RAPID modules and ROS trajectories written FOR SIMULATION ONLY (--allow-infeasible)"
            if allow_infeasible
            else "no RAPID modules or ROS trajectories written (--allow-infeasible writes "
            "them for simulation only)"
        )
        _fail(1, f"{out / 'cell_plan.json'}: status {res.status.value}; {viol}; {what}")


@app.command("plan-cell", cls=_Command)
def plan_cell_cmd(
    cell: MultiCellArg,
    task: Annotated[
        list[str],
        typer.Option(
            help="One per robot: ROBOT:FROM-TO (station names of that robot), e.g. "
            "R1:R1.M4-R1.M1; ROBOT:FROM-TO@DELAY gives a start delay in s."
        ),
    ],
    profile: Annotated[
        str, typer.Option(help="quintic | quintic-via | sextic-via | bspline")
    ] = "sextic-via",
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    seed: Annotated[int, typer.Option(help=_SEED_HELP)] = 0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("cell_plan_out"),
    pop_size: Annotated[
        int,
        typer.Option(
            help=f"GA population of each robot's search, 2 to {MAX_POP_SIZE:,} (16, not "
            "plan's 48: one search per robot, then the joint search over them)."
        ),
    ] = 16,
    generations: Annotated[
        int,
        typer.Option(
            help=f"GA generations of each robot, 1 to {MAX_GENERATIONS:,} (15, not plan's "
            "150: as above)."
        ),
    ] = 15,
    joint_generations: Annotated[
        int, typer.Option(help=f"Generations of the joint GA, 0 to {MAX_GENERATIONS:,}.")
    ] = 10,
    jmax: JerkLimit = None,
    figures: Annotated[bool, typer.Option(help="Write the Gantt chart and the viewer.")] = True,
    processes: Annotated[
        int | None,
        typer.Option(help=f"Processes, 1 to {MAX_PROCESSES} (default: the allowed cores)."),
    ] = None,
    zone: ZoneOpt = "auto",
    tol_deg: TolDegOpt = 0.1,
    allow_deviation: AllowDeviation = False,
    allow_outside: AllowOutside = False,
    no_cache: NoCache = False,
    allow_infeasible: AllowInfeasibleCell = False,
) -> None:
    """Plan one transfer per robot of a multi-robot cell jointly (no two robots collide).

    Writes per robot its trajectory (CSV, ROS) and RAPID module with synchronisation,
    the Gantt chart, the viewer of every robot, cell_plan.json and report.html. A plan
    that is not feasible gets no RAPID modules or ROS trajectories (exit 1) unless
    --allow-infeasible (then for simulation only: every procedure starts with EXIT).

    Example: [bold]cloudtraj plan-cell twin --task R1:R1.M4-R1.M1 --task R2:R2.M5-R2.M2[/]
    """
    console = _console()

    def body() -> None:
        if profile not in PROFILES:
            _bad("--profile", f"unknown profile; expected {', '.join(PROFILES)}", profile)
        _alpha(alpha)
        _int_in("--seed", seed, 0, MAX_SEED)
        _int_in("--joint-generations", joint_generations, 0, MAX_GENERATIONS)
        _int_in("--processes", processes, 1, MAX_PROCESSES)
        parsed = []
        for spec in task:
            robot, sep, rest = spec.partition(":")
            legs, _, delay = rest.partition("@")
            if not (sep and robot and "-" in legs.strip("-")):
                _bad("--task", "expected ROBOT:FROM-TO or ROBOT:FROM-TO@DELAY", spec)
            d = 0.0
            if delay:
                try:
                    d = float(delay)
                except ValueError:
                    _bad("--task", "the delay after @ must be a number of seconds", spec)
                if not (math.isfinite(d) and 0.0 <= d <= MAX_DELAY_S):
                    _bad("--task", f"the delay after @ must lie in [0, {MAX_DELAY_S:g}] s", spec)
            parsed.append((spec, robot, legs, d))
        names = _names(cell)  # a typo answered before anything heavy is imported or loaded
        if names.multi and names.complete:
            for spec, robot, legs, _d in parsed:
                names.check_robot(robot, "--task")
                for station in _split_leg(spec, legs, names.stations, names.file):
                    names.check_station(station, "--task", robot=robot)
        rapid = _rapid_options(zone=zone, tol_deg=tol_deg, allow_deviation=allow_deviation)
        opts = _options(pop_size, generations, jmax)
        _check_out_dir(out)
        c = _multi_cell(cell, allow_outside, no_cache)
        from cloudtraj.planning.multi import Task, plan_cell

        tasks = [
            Task(robot, *_split_leg(spec, legs, c.stations), delay_s=d)
            for spec, robot, legs, d in parsed
        ]
        with _progress_bar(console) as bar:
            shown = bar.add_task("planning every robot, then jointly", info="")

            tell = _step_progress(bar, shown)
            res = plan_cell(
                c, tasks, profile=profile, alpha=alpha, seed=seed, options=opts,
                joint_generations=joint_generations, processes=processes, progress=tell,
            )  # fmt: skip
        _write_multi(console, out, c, res, figures, rapid, allow_infeasible)

    _run(body)


@app.command("cycle", cls=_Command)
def cycle_cmd(
    cell: Annotated[
        str,
        typer.Argument(
            help="A cell YAML file: of one robot (a pick-and-place route) or with 'robots' "
            "(a route per robot); 'twin' for the built-in twin cell."
        ),
    ],
    route: Annotated[
        list[str],
        typer.Option(
            help="A cell of one robot: its stations in order, S1,S2,... (each with a "
            "process), e.g. M1,M2,M3,M4. Several robots: one per robot, ROBOT=S1,S2,..., "
            "e.g. R2=R2.M5,R2.M2,R2.M5."
        ),
    ],
    profile: Annotated[
        str, typer.Option(help="quintic | quintic-via | sextic-via | bspline")
    ] = "sextic-via",
    alpha: Annotated[float, typer.Option(help=_ALPHA_HELP)] = 0.5,
    seed: Annotated[int, typer.Option(help=_SEED_HELP)] = 0,
    dwell: Annotated[
        float, typer.Option(help=f"Stay at each station between legs, s, 0 to {MAX_DELAY_S:g}.")
    ] = 0.0,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("cycle_out"),
    pop_size: Annotated[
        int,
        typer.Option(
            help=f"GA population of each leg's search, 2 to {MAX_POP_SIZE:,} (16, not "
            "plan's 48: one search per leg of every robot, then the schedule)."
        ),
    ] = 16,
    generations: Annotated[
        int,
        typer.Option(
            help=f"GA generations of each leg, 1 to {MAX_GENERATIONS:,} (15, not plan's "
            "150: as above)."
        ),
    ] = 15,
    jmax: JerkLimit = None,
    figures: Annotated[bool, typer.Option(help="Write the Gantt chart and the viewer.")] = True,
    processes: Annotated[
        int | None,
        typer.Option(help=f"Processes, 1 to {MAX_PROCESSES} (default: the allowed cores)."),
    ] = None,
    zone: ZoneOpt = "auto",
    tol_deg: TolDegOpt = 0.1,
    allow_deviation: AllowDeviation = False,
    allow_outside: AllowOutside = False,
    no_cache: NoCache = False,
    allow_infeasible: AllowInfeasibleCell = False,
) -> None:
    """Plan a cycle. A cell of one robot: a pick-and-place route (each station's approach
    line, gripper action and retract line, the transfers between them with the load they
    carry), verified at 1 ms, written as plan files, a RAPID module and a summary. A
    multi-robot cell: every robot's route, with waits where a shared machine is busy or a
    robot must give way to another.

    A cycle that is not feasible, or was interrupted, gets no robot program (exit 1).

    Example: [bold]cloudtraj cycle examples/pick_and_place_cell.yaml --route M1,M2,M3,M4[/]

    Example: [bold]cloudtraj cycle twin --route R1=R1.M1,R1.M2,R1.M3 --route R2=R2.M5,R2.M2,R2.M5[/]
    """
    console = _console()

    def body() -> None:
        if profile not in PROFILES:
            _bad("--profile", f"unknown profile; expected {', '.join(PROFILES)}", profile)
        _alpha(alpha)
        _int_in("--seed", seed, 0, MAX_SEED)
        _float_in("--dwell", dwell, 0.0, MAX_DELAY_S)
        _int_in("--processes", processes, 1, MAX_PROCESSES)
        names = _names(cell)  # a typo answered before anything heavy is imported or loaded
        _check_route_names(names, route)
        rapid = _rapid_options(zone=zone, tol_deg=tol_deg, allow_deviation=allow_deviation)
        opts = _options(pop_size, generations, jmax)
        if not names.multi:
            _process_cycle(console, cell, route, out, profile, alpha, seed, dwell, opts,
                           processes, allow_outside, no_cache, rapid,
                           allow_infeasible)  # fmt: skip
            return
        routes: dict[str, list[str]] = {}
        for spec in route:
            robot, sep, rest = spec.partition("=")
            stations = [s.strip() for s in rest.split(",") if s.strip()]
            if not (sep and robot):
                _bad("--route", "expected ROBOT=S1,S2,...", spec)
            if robot in routes:
                _bad("--route", f"robot {robot} has two routes", spec)
            routes[robot] = stations
        _check_out_dir(out)
        c = _multi_cell(cell, allow_outside, no_cache)
        from cloudtraj.errors import InputError
        from cloudtraj.planning.multi_cycle import plan_cell_cycle

        try:
            with _progress_bar(console) as bar:
                shown = bar.add_task("planning and scheduling every robot's legs", info="")

                tell = _step_progress(bar, shown)
                res = plan_cell_cycle(
                    c, routes, profile=profile, alpha=alpha, seed=seed, options=opts,
                    dwell_s=dwell, processes=processes, progress=tell,
                )  # fmt: skip
        except InputError as exc:
            if not (exc.field or "").startswith("routes"):
                raise
            # the routes came from --route: name the option (and the stop in it)
            raise InputError(
                f"{exc.reason} ({exc.field})", field="--route", value=exc.value
            ) from None
        _write_multi(console, out, c, res, figures, rapid, allow_infeasible)

    _run(body)


def _check_route_names(names: Any, route: list[str]) -> None:
    """The stations (and robots) of a well-formed ``--route`` against the cell file's
    names; a malformed one is left to its own checks."""
    if not names.multi:
        if len(route) == 1 and "=" not in route[0]:
            for k, station in enumerate(route[0].split(",")):
                names.check_station(station.strip(), f"--route[{k}]")
        return
    for spec in route:
        robot, sep, rest = spec.partition("=")
        if sep and robot:
            names.check_robot(robot, "--route")
            for station in (s.strip() for s in rest.split(",")):
                if station:
                    names.check_station(station, "--route", robot=robot)


def _process_cycle(
    console: Any, cell: str, route: list[str], out: Path, profile: str, alpha: float,
    seed: int, dwell: float, opts: Any, processes: int | None, allow_outside: bool,
    no_cache: bool, rapid: Any, allow_infeasible: bool,
) -> None:  # fmt: skip
    """``cycle`` on a cell of one robot: plan, verify and write a pick-and-place route
    (``rapid``: the RAPID options, checked; the module is named PickAndPlace). A cycle
    that is not feasible gets no program, or with ``allow_infeasible`` one for simulation
    only (exit 1 either way); an interrupted one, nothing (exit 130/143)."""
    from dataclasses import replace

    from rich.markup import escape

    from cloudtraj.errors import DeviationError
    from cloudtraj.planning.process_cycle import plan_process_cycle, route_loads
    from cloudtraj.report.process import leg_rows, program_refused, write_process_outputs

    if len(route) != 1:
        _bad("--route", "a cell of one robot takes one route, S1,S2,...", route)
    spec = route[0]
    if "=" in spec:
        _bad(
            "--route",
            f"cell {cell!r} has one robot: its route is given bare, S1,S2,... (ROBOT=... "
            "names a robot of a multi-robot cell)",
            spec,
        )
    if dwell != 0.0:
        _bad(
            "--dwell",
            "a pick-and-place cycle waits at each station its process's dwell (the cell "
            "file's stations[i].process.dwell); expected 0",
            dwell,
        )
    stations = [s.strip() for s in spec.split(",")]
    _check_out_dir(out)
    c = _cell(cell, allow_outside, no_cache)
    jl = opts.jerk_limit
    if isinstance(jl, tuple) and len(jl) != c.robot.n_joints:
        _bad("--jmax", f"expected one number or {c.robot.n_joints} (one per joint)", jl)
    route_loads(c, stations, field="--route")  # the route's sense of the part, first
    with _progress_bar(console) as bar:
        task = bar.add_task("planning the pick-and-place cycle: lines, then transfers", info="")

        tell = _step_progress(bar, task)
        cyc = plan_process_cycle(
            c, stations, profile=profile, alpha=alpha, seed=seed, options=opts,
            processes=processes, progress=tell,
        )  # fmt: skip
    if cyc.status is Status.INTERRUPTED:
        _fail(_interrupt.exit_code(), "interrupted: nothing written")
    refused = program_refused(cyc)
    try:
        with _interrupt.deferred():  # the files are written whole
            files = write_process_outputs(
                out, c, cyc, program=refused is None or allow_infeasible,
                options=replace(rapid, module="PickAndPlace"),
                simulation_only=() if refused is None else _sim_banner(
                    [f"PLAN {out / 'process_cycle.json'}: {refused.upper()}."]),
            )  # fmt: skip
    except DeviationError as exc:
        raise _deviation(exc) from None
    _print_legs(console, leg_rows(c, cyc), c.collision_model.max_distance)
    lines = sum(s.approach.duration_s + s.retract.duration_s for s in cyc.steps)
    waits = sum(s.process.dwell_s for s in cyc.steps)
    console.print(
        f"{cyc.status.value}: {cyc.motion_s:.3f} s of motion (lines {lines:.3f} s, transfers "
        f"{cyc.motion_s - lines:.3f} s) + {waits:.3f} s of dwell + the gripper's "
        f"confirmations; wrote {escape(str(out))} ({escape(', '.join(files.values()))})",
        soft_wrap=True,
    )
    if refused is not None:
        what = (
            "the RAPID module written FOR SIMULATION ONLY (--allow-infeasible: it ends, EXIT, "
            "before its first move)"
            if allow_infeasible
            else "no RAPID module written (a program is written only from a cycle that is "
            "feasible at 1 ms; --allow-infeasible writes one for simulation only)"
        )
        _fail(EXIT_CODES[Status.INFEASIBLE], f"{out / 'process_cycle.json'}: {refused}; {what}")


def _print_legs(console: Any, rows: list[Any], cap_m: float) -> None:
    """The legs of a pick-and-place cycle as a table (names from the file: never markup;
    a clearance at the collision query's cap ``cap_m`` said so)."""
    from rich.table import Table
    from rich.text import Text

    table = Table(title="legs (1 ms verification)")
    for col, just in (("leg", "left"), ("load kg", "right"), ("time s", "right"),
                      ("peak torque ratio", "right"), ("least clearance m", "right"),
                      ("ok", "center")):  # fmt: skip
        table.add_column(col, justify=just)  # type: ignore[arg-type]
    for r in rows:
        table.add_row(
            Text(r.leg), f"{r.load_kg:g}", f"{r.time_s:.3f}", f"{r.torque_ratio:.3f}",
            clearance_text(r.clearance_m, cap_m).removesuffix(" m"), "yes" if r.feasible else "NO",
        )  # fmt: skip
    console.print(table)


def _floats(arg: str, text: str | None, n: int) -> list[float] | None:
    """``n`` comma-separated finite numbers of an option, or None when not given."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        _bad(arg, f"expected {n} comma-separated finite numbers", text)
    return vals


@app.command(cls=_Command)
def scan(
    scans: Annotated[
        list[Path], typer.Argument(help="Scan files: PLY, PCD, XYZ/TXT/CSV, NPY, E57, LAS/LAZ.")
    ],
    out: Annotated[Path, typer.Option(help="Cell folder to write.")] = Path("scan_cell"),
    scale: Annotated[
        float, typer.Option(help="Metres per scan unit (0.001 for a millimetre scan).")
    ] = 1.0,
    base: Annotated[
        str,
        typer.Option(help="Robot base pose in the scan's frame: X,Y,Z (m),ROLL,PITCH,YAW (deg)."),
    ] = "0,0,0,0,0,0",
    robot: Annotated[str, typer.Option(help="Built-in robot or robot YAML file.")] = "irb6640",
    tool: Annotated[
        str | None, typer.Option(help="Cell file to take the tool from (default: the demo's).")
    ] = None,
    scan_q_deg: Annotated[
        str | None, typer.Option(help="The robot's joints during the scan, deg (default 0).")
    ] = None,
    crop: Annotated[
        str | None, typer.Option(help="Keep a box X0,Y0,Z0,X1,Y1,Z1 (m, robot base frame).")
    ] = None,
    voxel: Annotated[
        float | None, typer.Option(help="Voxel edge, m [0.002, 0.25] (default spacing / 2).")
    ] = None,
    floor_tolerance: Annotated[
        float, typer.Option(help="Floor plane tolerance, m [0.001, 0.2].")
    ] = 0.02,
    floor_z: Annotated[
        float | None, typer.Option(help="Floor height, m, base frame (default: found by RANSAC).")
    ] = None,
    padding: Annotated[
        float, typer.Option(help="Padding of the robot's bodies, m [0, 0.5].")
    ] = 0.05,
    gap: Annotated[
        float, typer.Option(help="Closer voxels are one object, m [3.5 voxels, 2].")
    ] = 0.15,
    min_object: Annotated[
        int, typer.Option(help="Clusters of fewer voxels go to 'clutter' [1, 10^6].")
    ] = 30,
    keep_outliers: Annotated[
        bool, typer.Option(help="Keep statistical outliers as obstacles.")
    ] = False,
    walls: Annotated[
        bool,
        typer.Option(help="Find walls and fences (large vertical planes) first, as objects."),
    ] = True,
    wall_min_length: Annotated[
        float, typer.Option(help="A wall or fence face is at least this long, m [0.1, 100].")
    ] = 2.0,
    wall_min_height: Annotated[
        float, typer.Option(help="A wall or fence face is at least this high, m [0.1, 100].")
    ] = 1.5,
    names: Annotated[
        Path | None, typer.Option(help="YAML mapping renaming objects (M1: press).")
    ] = None,
    like: Annotated[
        Path | None,
        typer.Option(
            help="Cell file: name each object after its machine whose box it overlaps most "
            "(in the robot base frame); --names applies after."
        ),
    ] = None,
    spacing: Annotated[
        float, typer.Option(help="The written cell's collision spacing, m [0.005, 0.5].")
    ] = 0.03,
    margin: Annotated[float, typer.Option(help="The written cell's margin, m [0, 1].")] = 0.02,
    max_memory: Annotated[
        float, typer.Option(help="Bound on the scan points held at once, GiB [0.01, 64].")
    ] = 2.0,
) -> None:
    """Turn a scan of the whole cell into a cell file: floor and robot removed, the rest
    clustered into named objects, with a preview page.

    Example: [bold]cloudtraj scan cell.ply --scale 0.001 --base 1.2,-0.7,0,0,0,30 --out c[/]
    """
    console = _console()

    def body() -> None:
        import numpy as np

        from cloudtraj.scan import ScanOptions
        from cloudtraj.scan.pipeline import scan_to_cell

        _float_in("--scale", scale, 1e-6, 1e3)
        _float_in("--floor-tolerance", floor_tolerance, 0.001, 0.2)
        _float_in("--padding", padding, 0.0, 0.5)
        _float_in("--spacing", spacing, 0.005, 0.5)
        _float_in("--margin", margin, 0.0, 1.0)
        _float_in("--max-memory", max_memory, 0.01, 64.0)
        _int_in("--min-object", min_object, 1, 10**6)
        _float_in("--wall-min-length", wall_min_length, 0.1, 100.0)
        _float_in("--wall-min-height", wall_min_height, 0.1, 100.0)
        v = spacing / 2 if voxel is None else voxel
        _float_in("--voxel", v, 0.002, 0.25)
        _float_in("--gap", gap, 3.5 * v, 2.0)
        if floor_z is not None:
            _float_in("--floor-z", floor_z, -100.0, 100.0)
        b = _floats("--base", base, 6)
        box = _floats("--crop", crop, 6)
        if box is not None and not all(box[i] < box[i + 3] for i in range(3)):
            _bad("--crop", "expected X0,Y0,Z0 below X1,Y1,Z1", crop)
        _check_out_dir(out)
        opt = ScanOptions(
            voxel=v, floor_tolerance=floor_tolerance, floor_z=floor_z, robot_padding=padding,
            gap=gap, min_object_voxels=min_object, keep_outliers=keep_outliers, walls=walls,
            plane_min_length=wall_min_length, plane_min_height=wall_min_height,
        )  # fmt: skip
        with _progress_bar(console) as bar:
            task = bar.add_task("reading the scan", total=None, info="")

            def progress(step: str, done: int, total: int) -> None:
                bar.update(task, completed=done, total=total, info=f"{done:,} of {total:,} points")

            rep = scan_to_cell(
                [str(s) for s in scans], out, scale=scale, base=b or [0.0] * 6, robot_model=robot,
                tool_cell=tool, q_scan_deg=_floats("--scan-q-deg", scan_q_deg, 6),
                crop=None if box is None else np.array(box).reshape(2, 3), options=opt,
                names_file=None if names is None else str(names), spacing=spacing,
                like=None if like is None else str(like),
                margin=margin, max_bytes=int(max_memory * 2**30), progress=progress,
            )  # fmt: skip
        seg = rep.segmentation
        g = seg.grid
        console.print(
            f"read {g.n_points + g.n_cropped:,} points ({g.n_cropped:,} outside the crop) into "
            f"{len(g.keys):,} voxels of {g.size:g} m"
        )
        for st in seg.steps:
            console.print(
                f"  {st.name}: {st.points:,} points ({st.voxels:,} voxels): {st.why}",
                soft_wrap=True,
            )
        for line in rep.naming:
            console.print(line, soft_wrap=True, markup=False)
        for line in rep.warnings:
            console.print(f"warning: {line}", soft_wrap=True, markup=False)
        for o in seg.objects:
            size = " x ".join(f"{x:.2f}" for x in o.hi - o.lo)
            console.print(f"  object {o.name}: {o.n_points:,} points, {size} m")
        console.print("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in rep.seconds.items()))
        from cloudtraj.errors import printable
        from cloudtraj.scan.pipeline import BUILTIN_NAMES

        if robot not in BUILTIN_NAMES:  # a cell file's paths stay inside its folder
            console.print(
                f"copied the robot file {printable(robot)} into the cell folder as "
                f"{printable(str(rep.cell_file.with_name('robot.yaml')))}",
                soft_wrap=True, markup=False,
            )  # fmt: skip
        console.print(
            f"wrote {printable(str(rep.cell_file))} (no stations yet), objects/, preview.html",
            soft_wrap=True, markup=False,
        )  # fmt: skip

    _run(body)


def _exit_interrupted(signum: int | None = None) -> NoReturn:
    """Exit 130 / 143 at once (``signum``: default, the signal received): what is finished
    is written and closed; the interpreter's teardown (seconds on a loaded machine, with
    numba and the search's arrays) is skipped; the child processes and the named
    semaphores of a local Dask cluster are let go of (``_interrupt.let_go``: no traceback
    of a starting worker, no "leaked semaphore objects" warning)."""
    _interrupt.let_go()
    _flush_streams()
    os._exit(_interrupt.exit_code(signum))


def _flush_streams() -> None:
    """Flush stdout and stderr before ``os._exit`` (which skips it); a closed or broken
    stream is passed over."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: exits 0, 1, 2 (bad input, one line), 130 (Ctrl-C) or
    143 (SIGTERM).

    ``argv`` None (the program: the console script, ``python -m cloudtraj.cli``): the
    process ends through :func:`_end_program` once the command is done, so that a signal
    up to the last instant still gives 130 / 143 (the interpreter's own teardown resets
    the handlers, and a signal during it killed the process, exit -2 / -15). With an
    ``argv`` (in-process callers, the tests) it raises ``SystemExit`` as usual.
    """
    try:
        _run_app(argv)
    except SystemExit as exc:
        if argv is not None:
            raise
        code = exc.code
        if not isinstance(code, int):
            if code is not None:  # sys.exit("message"), as Python prints it
                print(code, file=sys.stderr)
            code = 0 if code is None else 1
        _end_program(code)


def _run_app(argv: list[str] | None) -> None:
    try:
        with _interrupt.handling():
            rv = app(args=argv, standalone_mode=False)
    except (KeyboardInterrupt, typer.Abort):
        _exit_interrupted()
    except Exception as exc:
        # a wrong option or value found by the parser (typer's vendored click UsageError,
        # exit code 2): one line instead of the usage panel
        if getattr(exc, "exit_code", None) != 2 or not hasattr(exc, "format_message"):
            raise
        from rich.console import Console

        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        msg = " ".join(str(exc.format_message()).split())
        from rich.markup import escape

        Console(stderr=True, highlight=False).print(
            f"[bold red]error:[/] {escape(msg + hint)}", soft_wrap=True
        )
        sys.exit(2)
    if _interrupt.pending() is not None:
        _exit_interrupted()
    sys.exit(rv if isinstance(rv, int) else 0)


def _end_program(code: int) -> NoReturn:
    """End the program with ``code``, a signal from now on ending it with 130 / 143: the
    exit handlers run (``atexit``: multiprocessing's and Dask's clean-up, logging), the
    streams are flushed, then ``os._exit``. What the interpreter's teardown would add
    (freeing modules and arrays: seconds on a loaded machine with numba loaded) changes
    nothing outside the process: every file is written and closed by then."""
    import atexit
    import signal

    def now(signum: int, frame: object) -> None:
        _exit_interrupted(signum)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, now)
    atexit._run_exitfuncs()
    _flush_streams()
    os._exit(code)


if __name__ == "__main__":
    main()
