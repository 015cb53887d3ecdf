"""Running a batch: plan the legs serially or on a Dask cluster, assemble and store the jobs.

:func:`plan_many` plans the jobs (one task per distinct transfer; a ``cycle`` job is one
task per leg, assembled after), writes each job's files as it completes and then the
summary (:mod:`cloudtraj.batch.store`). A rerun skips the jobs whose result is stored under
the same key.

On a cluster, each task carries only the leg (no cell, no arrays) with the cell's
reference and hash; each worker process loads and precomputes the cell once and keeps it
in a module-level cache.

Failures: a leg that fails is a result (status FAILED or NO_PLAN, with the error's type
and message), and the other jobs go on; see :func:`run_leg`. A Ctrl-C stops the batch:
the jobs not finished are INTERRUPTED, the summary is written, nothing of theirs is
stored, and a rerun plans them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cloudtraj._interrupt as _interrupt
from cloudtraj.batch.jobs import Job, Leg, option_items, sha256_hex
from cloudtraj.batch.result import JobResult, LegOutcome, assemble
from cloudtraj.batch.spec import cell_ref, expand_jobs
from cloudtraj.batch.store import read_stored, write_job, write_summary
from cloudtraj.errors import (
    CloudtrajError,
    CollisionError,
    InputError,
    NoPlanError,
    UnreachableError,
)
from cloudtraj.planning.api import PlanOptions
from cloudtraj.status import Status

if TYPE_CHECKING:
    from distributed import Client

    from cloudtraj.planning.multi import CellPlan
    from cloudtraj.planning.multi_cycle import CellCycle
    from cloudtraj.workcell.cell import Workcell
    from cloudtraj.workcell.multi import MultiCell

__all__ = [
    "Progress",
    "cell_loads",
    "last_run",
    "local_client",
    "plan_many",
    "run_leg",
    "warm",
]

log = logging.getLogger(__name__)

#: ``progress(done, total, job_result)``, called after each job
Progress = Callable[[int, int, JobResult], None]

# ---------------------------------------------------------------------------- worker side

_CELLS: dict[str, Workcell] = {}
_CELL_LOADS: dict[str, int] = {}
_CELL_LOCK = threading.Lock()
#: transfers planned in this process (tests use it to check that a rerun plans nothing)
PLANS_RUN = 0


def _load_cell(ref: str, h: str, allow_outside: bool = False) -> Workcell:
    """The cell of ``(ref, hash)`` from this process's cache, loaded and precomputed once.

    Raises InputError when the cell file changed since the jobs were made (another hash)
    or does not load; OSError when it cannot be read.
    """
    cached = _CELLS.get(h)
    if cached is not None:
        return cached
    with _CELL_LOCK:
        cached = _CELLS.get(h)
        if cached is not None:
            return cached
        from cloudtraj.workcell.cell import Workcell

        if ref == "demo":
            cell = Workcell.demo()
        else:
            _same_file(ref, h)
            cell = Workcell.from_yaml(ref, allow_outside=allow_outside)
        cell.collision_model  # noqa: B018 - precompute the cached grids
        _CELLS[h] = cell
        _CELL_LOADS[h] = _CELL_LOADS.get(h, 0) + 1
        return cell


def _same_file(ref: str, h: str) -> None:
    """Raise InputError when the cell file ``ref`` no longer has the hash ``h`` the jobs were
    made with (OSError when it cannot be read)."""
    if sha256_hex(Path(ref).read_bytes()) != h:
        raise InputError(
            "the cell file changed since the jobs were made (hash mismatch)",
            file=ref,
            field="cell",
        )


_MULTI: dict[str, MultiCell] = {}


def _load_multi(ref: str, h: str, allow_outside: bool = False) -> MultiCell:
    """The multi-robot cell of ``(ref, hash)`` ("twin" or a file), loaded once per process.

    Raises InputError as :func:`_load_cell` does, and when the file is of one robot."""
    cached = _MULTI.get(h)
    if cached is not None:
        return cached
    with _CELL_LOCK:
        cached = _MULTI.get(h)
        if cached is not None:
            return cached
        from cloudtraj.workcell.multi import MultiCell

        if ref == "twin":
            cell = MultiCell.demo("twin")
        elif ref == "demo":
            raise InputError(
                "the demo cell has one robot; a job with 'robots' needs a cell with robots "
                "(cell: twin, or a cell file with 'robots')",
                field="cell",
            )
        else:
            _same_file(ref, h)
            cell = MultiCell.from_yaml(ref, allow_outside=allow_outside)
        _MULTI[h] = cell
        _CELL_LOADS[h] = _CELL_LOADS.get(h, 0) + 1
        return cell


def _run_multi(leg: Leg) -> CellPlan | CellCycle:
    """A multi-robot job: ``plan_cell`` when every robot has two stations (one joint
    transfer), else ``plan_cell_cycle``; the job's options are each robot's search's."""
    from cloudtraj.planning.multi import Task, plan_cell
    from cloudtraj.planning.multi_cycle import plan_cell_cycle

    assert leg.robots is not None
    cell = _load_multi(leg.cell, leg.cell_hash, leg.allow_outside)
    kw = {
        "profile": leg.profile, "n_via": leg.n_via, "alpha": leg.alpha, "seed": leg.seed,
        "options": leg.plan_options(), "processes": 1,
    }  # fmt: skip
    if all(len(st) == 2 for _, st in leg.robots):
        return plan_cell(cell, [Task(r, st[0], st[1]) for r, st in leg.robots], **kw)  # type: ignore[arg-type]
    return plan_cell_cycle(cell, {r: list(st) for r, st in leg.robots}, **kw)  # type: ignore[arg-type]


def cell_loads() -> dict[str, int]:
    """How many times this process loaded each cell (by hash)."""
    return dict(_CELL_LOADS)


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def warm(ref: str, h: str, allow_outside: bool = False) -> str:
    """Load a cell into this process's cache and load the compiled kernels (run on every
    worker before the tasks, so that no task pays for them).

    Returns
    -------
    str
        "" when a tiny plan between the cell's first two stations went through every
        kernel; otherwise why it did not (a cell with fewer than two stations, or the
        plan's ``"ErrorType: message"``): the warm-up is then partial, and each job still
        reports its own outcome.

    Raises
    ------
    InputError, OSError
        The cell does not load (see ``_load_cell``).
    """
    cell = _load_cell(ref, h, allow_outside)
    from cloudtraj.planning.api import plan

    stations = list(cell.stations)
    if len(stations) < 2:
        return f"the cell has {len(stations)} station(s); no warm-up plan"
    tiny = PlanOptions(
        pop_size=16, generations=1, refine_iterations=1, verify_dt=0.01, search="global"
    )
    try:
        plan(cell, stations[0], stations[1], profile="bspline", n_via=1, options=tiny, processes=1)
    except CloudtrajError as exc:  # e.g. a station out of reach: nothing to warm up with
        return _describe(exc)
    return ""


def _one_thread_per_task() -> None:
    """On a Dask worker, each task keeps to one core: the worker processes already use them
    all, so the collision kernel's own threads would only oversubscribe."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return
    os.environ.setdefault("CLOUDTRAJ_THREADS", "1")


def _expected_cost(leg: Leg) -> int:
    """A rough relative cost of planning a leg: candidates x (1 + decision variables)."""
    o = leg.plan_options()
    p = 0 if leg.profile == "quintic" else (leg.n_via if leg.profile == "bspline" else 1)
    return int(o.pop_size * o.generations * (2 + 4 * p) * (3 if leg.pareto else 1))


#: errors that mean there is nothing to plan (a start or goal out of reach or in collision)
_NOTHING_TO_PLAN = (NoPlanError, UnreachableError, CollisionError)


def _where(exc: BaseException, frames: int = 4) -> str:
    """The last ``frames`` frames of the error's traceback, outermost first."""
    tb = traceback.extract_tb(exc.__traceback__)[-frames:]
    return " > ".join(f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in tb)


def run_leg(leg: Leg) -> LegOutcome:
    """Plan one transfer (the task function); a failure is returned as the outcome.

    The status is the plan's (FEASIBLE, INFEASIBLE or INTERRUPTED), or

    - NO_PLAN: nothing to plan (NoPlanError, UnreachableError, CollisionError);
    - FAILED: any other error, with ``reason`` ``"ErrorType: message"``. The errors to
      expect are cloudtraj's own (bad input, a changed cell file), bad data (ValueError,
      ArithmeticError) and the machine (OSError, MemoryError). Any other error is a bug;
      its reason then ends with where it was raised (``[bug at api.py:250 plan > ...]``)
      and it is logged with its traceback.

    A bug is caught too, on purpose: one job of a sweep that hits one must not stop the
    others (a rerun would stop at the same job again), and the summary lists it.
    KeyboardInterrupt and SystemExit are not caught.
    """
    global PLANS_RUN
    from cloudtraj.planning.api import plan

    _one_thread_per_task()

    t0 = time.perf_counter()
    try:
        if leg.robots is not None:
            PLANS_RUN += 1
            multi = _run_multi(leg)
            why = "" if multi.status is Status.FEASIBLE else str(multi.message)
            return LegOutcome(multi.status, why, multi, time.perf_counter() - t0)
        cell = _load_cell(leg.cell, leg.cell_hash, leg.allow_outside)
        PLANS_RUN += 1
        res = plan(
            cell,
            leg.start,
            leg.goal,
            profile=leg.profile,
            n_via=leg.n_via,
            alpha=leg.alpha,
            seed=leg.seed,
            pareto=leg.pareto,
            options=leg.plan_options(),
        )
    except _NOTHING_TO_PLAN as exc:
        return LegOutcome(Status.NO_PLAN, _describe(exc), None, time.perf_counter() - t0)
    except (CloudtrajError, ValueError, ArithmeticError, OSError, MemoryError) as exc:
        return LegOutcome(Status.FAILED, _describe(exc), None, time.perf_counter() - t0)
    except Exception as exc:  # a bug: recorded with where it was raised; the batch goes on
        log.error("planning %s-%s hit a bug", leg.start, leg.goal, exc_info=exc)
        reason = f"{_describe(exc)} [bug at {_where(exc)}]"
        return LegOutcome(Status.FAILED, reason, None, time.perf_counter() - t0)
    reason = "" if res.status is Status.FEASIBLE else str(res.message)
    return LegOutcome(res.status, reason, res, time.perf_counter() - t0)


# ---------------------------------------------------------------------------- plan_many


def _resolve_cell(
    cell: Workcell | str | os.PathLike[str] | None,
) -> tuple[Workcell | None, str | None, str | None]:
    """(Workcell or None, ref, hash) of the ``cell`` argument of plan_many."""
    if cell is None:
        return None, None, None
    if isinstance(cell, (str, os.PathLike)):
        ref, h = cell_ref(cell)
        return None, ref, h
    if not cell.source:
        return cell, None, None
    ref, h = cell_ref(cell.source)
    return cell, ref, h


def _reusable(job: Job, out: Path) -> JobResult | None:
    """The stored result of ``job`` (SKIPPED), or None to plan it: none stored, or a damaged
    one (logged with the file and what is wrong; planning the job again replaces it)."""
    try:
        return read_stored(job, out)
    except InputError as exc:
        log.warning("%s; planning job %s again", exc, job.name)
        return None


_NOT_PLANNED = "not planned: the batch was interrupted"


def plan_many(
    jobs: Sequence[Job] | Mapping[str, object],
    *,
    cell: Workcell | str | os.PathLike[str] | None = None,
    client: Client | None = None,
    out: str | os.PathLike[str] | None = None,
    options: PlanOptions | None = None,
    progress: Progress | None = None,
) -> list[JobResult]:
    """Plan many jobs; the results come back in job order.

    Parameters
    ----------
    jobs : list of Job, or a jobs spec dict (expanded by :func:`expand_jobs`)
    cell : Workcell, a cell path, "demo" or None — the cell of the jobs. A Workcell is used
        as-is in the serial run (no reload); with a client, workers load it from its file.
        A cell given here replaces the jobs' own cell reference.
    client : dask.distributed.Client or None (None: serial, in this process)
    out : folder for plan.json / trajectory.csv / cycle.json and summary.csv / summary.md;
        jobs already stored there under the same key are skipped (status SKIPPED); a
        damaged stored file is logged and its job planned again
    options : PlanOptions for every job (overrides the jobs' options)
    progress : callback ``progress(done, total, job_result)`` after each job

    Returns
    -------
    list of JobResult, one per job. A job that fails is a result (FAILED or NO_PLAN, see
    :func:`run_leg`), not an exception. After a Ctrl-C, the jobs not finished are
    INTERRUPTED (and not stored).

    Raises
    ------
    InputError
        A bad jobs spec or cell; a Workcell without a source file with a ``client``.
    """
    wc, ref, h = _resolve_cell(cell)
    if isinstance(jobs, Mapping):
        spec = dict(jobs)
        if ref is not None:
            spec["cell"] = ref
        job_list = expand_jobs(spec, options=options)
    else:
        job_list = list(jobs)
        if options is not None:
            opt_items = option_items(options)
            job_list = [dataclasses.replace(j, options=opt_items) for j in job_list]
        if ref is not None and h is not None:
            job_list = [dataclasses.replace(j, cell=ref, cell_hash=h) for j in job_list]
    if wc is not None:
        # the in-process cache serves the serial run without reloading the given cell
        _CELLS.setdefault(h or f"obj-{id(wc)}", wc)
        if h is None:
            job_list = [
                dataclasses.replace(j, cell="<object>", cell_hash=f"obj-{id(wc)}") for j in job_list
            ]
            if client is not None:
                raise InputError(
                    "a Workcell without a source file cannot be sent to workers; pass its path",
                    field="cell",
                )
    out_dir = None if out is None else Path(out)
    total = len(job_list)
    results: list[JobResult | None] = [None] * total
    done = 0

    def finish(i: int, r: JobResult) -> None:
        nonlocal done
        results[i] = r
        done += 1
        if progress is not None:
            progress(done, total, r)

    todo: list[int] = []
    for i, job in enumerate(job_list):
        stored = None if out_dir is None else _reusable(job, out_dir)
        if stored is not None:
            finish(i, stored)
        else:
            todo.append(i)
    _LAST_RUN.update(jobs=total, skipped=total - len(todo), tasks=0)

    # one task per distinct leg (a leg shared by several jobs is planned once)
    legs_of = {i: job_list[i].legs() for i in todo}
    unique: dict[str, Leg] = {}
    users: dict[str, list[int]] = {}
    for i in todo:
        for leg in legs_of[i]:
            unique.setdefault(leg.key, leg)
            users.setdefault(leg.key, []).append(i)
    _LAST_RUN["tasks"] = len(unique)
    outcomes: dict[str, LegOutcome] = {}

    def leg_done(k: str, o: LegOutcome) -> None:
        outcomes[k] = o
        for i in users[k]:
            if results[i] is None and all(lg.key in outcomes for lg in legs_of[i]):
                r = assemble(job_list[i], [outcomes[lg.key] for lg in legs_of[i]])
                if out_dir is not None:
                    write_job(out_dir, r)
                finish(i, r)

    try:
        if client is None:
            for k, leg in unique.items():
                o = run_leg(leg)
                leg_done(k, o)
                if o.status is Status.INTERRUPTED:  # a Ctrl-C that the search turned into
                    raise KeyboardInterrupt  # a result: stop here, as for any other
        else:
            _run_on_cluster(client, unique, leg_done)
    except KeyboardInterrupt:
        log.warning("interrupted: %d of %d jobs finished", done, total)
        for i, job in enumerate(job_list):
            if results[i] is None:
                results[i] = JobResult(job, Status.INTERRUPTED, _NOT_PLANNED)
    final = [r for r in results if r is not None]
    assert len(final) == total
    if out_dir is not None:
        write_summary(final, out_dir)
    return final


def _run_on_cluster(
    client: Client, unique: dict[str, Leg], leg_done: Callable[[str, LegOutcome], None]
) -> None:
    """Plan the legs on the cluster, longest first; ``leg_done(key, outcome)`` for each."""
    from distributed import CancelledError, KilledWorker, as_completed

    cells = {
        (leg.cell, leg.cell_hash, leg.allow_outside)
        for leg in unique.values()
        if leg.robots is None  # a multi-robot job loads its cell in its own task
    }
    for c in cells:  # load the cell on every worker up front, once per process
        try:
            partial = client.run(warm, *c)
        except (CloudtrajError, OSError) as exc:  # each of its tasks records it as well
            log.warning("the workers could not load the cell %s: %s", c[0], _describe(exc))
        else:
            for worker, why in partial.items():
                if why:
                    log.warning("warm-up on %s incomplete: %s", worker, why)
    run_id = uuid.uuid4().hex[:8]
    # Longest first: a task's priority is its expected cost (candidates times decision
    # variables), so that a long B-spline job does not start last and leave one worker
    # idle at the end.
    futures = {
        client.submit(
            run_leg, leg, key=f"cloudtraj-leg-{k[:16]}-{run_id}", pure=False, retries=2,
            priority=_expected_cost(leg),
        ): k
        for k, leg in unique.items()
    }  # fmt: skip
    try:
        for fut in as_completed(futures):  # type: ignore[no-untyped-call]
            k = futures[fut]
            try:
                o = fut.result()
            except (KilledWorker, CancelledError, OSError) as exc:  # a worker died, or the
                # scheduler lost the task or its connection, after the retries
                o = LegOutcome(Status.FAILED, _describe(exc), None, 0.0)
            leg_done(k, o)
    except KeyboardInterrupt:
        client.cancel(list(futures))  # type: ignore[no-untyped-call]
        raise


#: counts of the last plan_many call in this process: jobs, skipped, tasks submitted
_LAST_RUN: dict[str, int] = {"jobs": 0, "skipped": 0, "tasks": 0}


def last_run() -> dict[str, int]:
    """Counts of the last :func:`plan_many` call: jobs, skipped, tasks (legs planned)."""
    return dict(_LAST_RUN)


# ---------------------------------------------------------------------------- clients


@contextlib.contextmanager
def local_client(workers: int | None = None, *, scheduler: str | None = None) -> Iterator[Client]:
    """A Dask client: on ``scheduler`` if given, else on a new local cluster of ``workers``
    single-threaded worker processes (default: one per CPU). Closed on exit.

    The local workers are this process's children as the forked ones of a plan are
    (:func:`cloudtraj._interrupt.child_started`): they die with it, leave Ctrl-C to it and
    hold none of the caller's pipes. When the block ends on a signal that the CLI handles,
    the cluster is not closed: the process ends next and kills the workers
    (:func:`cloudtraj._interrupt.let_go`), where a close waits for a worker inside a
    compiled planning call to answer (0.9-2.8 s measured; the command must end within
    2 s)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:  # type: ignore[no-untyped-call]
            yield client
        return
    # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which also turns off
    # glibc's adaptive mmap threshold: every array above 128 kB is then mapped and unmapped
    # anew, and planning runs 18 % slower (measured). Unset it for our workers.
    with contextlib.ExitStack() as stack:
        stack.enter_context(
            dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None})
        )
        cluster = stack.enter_context(
            LocalCluster(  # type: ignore[no-untyped-call]
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # no "Worker process still alive ... killing" on a clean close: errors only
                silence_logs=logging.ERROR,
            )
        )
        client = stack.enter_context(Client(cluster))  # type: ignore[no-untyped-call]
        try:
            client.run(_worker_started, os.getpid())
            yield client
        finally:
            if _interrupt.stopping():
                # the process ends next and kills the workers (_interrupt.let_go): no
                # graceful close, and no complaint of the scheduler's about them
                logging.getLogger("distributed").setLevel(logging.CRITICAL + 1)
                stack.pop_all()


def _worker_started(parent: int) -> None:
    """Run on each local worker: :func:`cloudtraj._interrupt.child_started`."""
    _interrupt.child_started(parent)
