"""Batch planning: sweeps of jobs over one workcell, serially or on a Dask cluster.

A jobs file (YAML) names a cell and a list of jobs; a list in any job field expands into a
sweep (the cartesian product of every listed field)::

    cell: demo            # or a path to a cell file (relative to the jobs file)
    options: {pop_size: 48, generations: 40}   # optional PlanOptions fields for all jobs
    jobs:
      - {from: M1, to: M2, profile: [quintic, bspline], alpha: [0.25, 0.75], seed: [1, 2]}
      - {cycle: [M1, M2, M3, M4, M1], profile: bspline, alpha: 0.75}

:func:`plan_many` plans the jobs (one task per transfer; a ``cycle`` job is one task per leg,
assembled after) and writes ``out/<job.name>/plan.json`` (+ ``trajectory.csv``), or for a
cycle ``out/<job.name>/leg_<i>_<from>-<to>/plan.json`` and ``cycle.json``, then
``out/summary.csv`` and ``out/summary.md``. A rerun skips the jobs whose result is stored
under the same key.

On a cluster, each task carries only the job description and the cell reference ("demo" or
a path) with the hash of the cell file; each worker process loads and precomputes the cell
once and keeps it in a module-level cache.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import os
import re
import threading
import time
import typing
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from cloudtraj._io import atomic_write_text, read_yaml, validate_model
from cloudtraj._limits import MAX_DT, MAX_GENERATIONS, MAX_POP_SIZE, MAX_SEED, MAX_VIA, MIN_DT
from cloudtraj.errors import CloudtrajError, InputError
from cloudtraj.planning.api import PlanOptions

__all__ = [
    "Job",
    "JobResult",
    "expand_jobs",
    "plan_many",
    "local_client",
    "main_batch",
    "load_jobs",
]

Progress = Callable[[int, int, "JobResult"], None]

# ---------------------------------------------------------------------------- jobs file schema

_Alpha = Annotated[float, Field(ge=0.0, le=1.0)]
_Station = Annotated[str, Field(min_length=1)]
_Cycle = Annotated[list[_Station], Field(min_length=2)]


def _listify(v: Any) -> Any:
    return v if isinstance(v, list) else [v]


class JobEntry(BaseModel):
    """One entry of ``jobs:``; a list in a field is a sweep over its values."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    from_: Annotated[list[_Station], Field(min_length=1)] | None = Field(None, alias="from")
    to: Annotated[list[_Station], Field(min_length=1)] | None = None
    cycle: Annotated[list[_Cycle], Field(min_length=1)] | None = None
    profile: Annotated[list[str], Field(min_length=1)] = ["bspline"]
    alpha: Annotated[list[_Alpha], Field(min_length=1)] = [0.5]
    seed: Annotated[list[Annotated[int, Field(ge=0, le=MAX_SEED)]], Field(min_length=1)] = [0]
    n_via: Annotated[list[Annotated[int, Field(ge=0, le=MAX_VIA)]], Field(min_length=1)] = [4]
    pareto: Annotated[list[bool], Field(min_length=1)] = [False]

    @field_validator("from_", "to", "profile", "alpha", "seed", "n_via", "pareto", mode="before")
    @classmethod
    def _sweep(cls, v: Any) -> Any:
        return v if v is None else _listify(v)

    @field_validator("cycle", mode="before")
    @classmethod
    def _cycles(cls, v: Any) -> Any:
        # a list of station names is one cycle; a list of such lists is a sweep of cycles
        if isinstance(v, list) and v and not any(isinstance(x, list) for x in v):
            return [v]
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> JobEntry:
        has_ft = self.from_ is not None or self.to is not None
        if self.cycle is not None and has_ft:
            raise ValueError("give either from/to or cycle, not both")
        if self.cycle is None and (self.from_ is None or self.to is None):
            raise ValueError("a job needs both 'from' and 'to' (or a 'cycle')")
        return self


def _options_model() -> type[BaseModel]:
    hints = typing.get_type_hints(PlanOptions)
    flds: dict[str, Any] = {
        f.name: (hints[f.name], f.default) for f in dataclasses.fields(PlanOptions)
    }
    return create_model(  # type: ignore[call-overload, no-any-return]
        "OptionsSpec", __config__=ConfigDict(extra="forbid"), **flds
    )


OptionsSpec = _options_model()


class JobsFile(BaseModel):
    """A jobs file: the cell, options for every job, and the jobs."""

    model_config = ConfigDict(extra="forbid")

    cell: Annotated[str, Field(min_length=1)] = "demo"
    options: OptionsSpec = Field(default_factory=OptionsSpec)  # type: ignore[valid-type]
    jobs: Annotated[list[JobEntry], Field(min_length=1)]


# ---------------------------------------------------------------------------- jobs


def _canon(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _sha(text: str | bytes) -> str:
    data = text.encode() if isinstance(text, str) else text
    return hashlib.sha256(data).hexdigest()


def _demo_path() -> Path:
    from importlib import resources

    return Path(str(resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"))


def cell_ref(
    cell: str | os.PathLike[str],
    base_dir: str | os.PathLike[str] | None = None,
    file: str | None = None,
    allow_outside: bool = True,
) -> tuple[str, str]:
    """(reference, hash) of a cell: ``("demo", "demo")`` or (absolute path, sha256 of bytes).

    A relative path is taken from ``base_dir`` (a jobs file's folder). Unless
    ``allow_outside``, a path outside ``base_dir`` (absolute or ``../``) is refused; the
    packaged demo cell is always accepted.
    """
    if str(cell) == "demo":
        return "demo", "demo"
    p = Path(cell)
    if not p.is_absolute():
        p = Path(base_dir or ".") / p
    p = p.resolve()
    if p == _demo_path().resolve():
        return "demo", "demo"
    folder = Path(base_dir or ".").resolve()
    if not allow_outside and not p.is_relative_to(folder):
        raise InputError(
            f"is outside the jobs file's folder {folder}; paths in a jobs file are taken from "
            "its folder and must stay in it (pass --allow-outside to allow it)",
            file=file,
            field="cell",
            value=str(cell),
        )
    if not p.is_file():
        raise InputError("cell file not found", file=file, field="cell", value=str(cell))
    return str(p), _sha(p.read_bytes())


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", s).strip("_") or "x"


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Leg:
    """One transfer to plan: what a task carries (no cell, no arrays)."""

    cell: str
    cell_hash: str
    start: str
    goal: str
    profile: str
    alpha: float
    seed: int
    n_via: int
    pareto: bool
    options: tuple[tuple[str, Any], ...]
    #: the cell file may name files outside its folder (not part of the key)
    allow_outside: bool = False

    def fields(self) -> dict[str, Any]:
        return {
            "from": self.start,
            "to": self.goal,
            "profile": self.profile,
            "alpha": self.alpha,
            "seed": self.seed,
            "n_via": self.n_via,
            "pareto": self.pareto,
        }

    @property
    def key(self) -> str:
        return _sha(
            _canon({"job": self.fields(), "cell": self.cell_hash, "options": dict(self.options)})
        )

    def plan_options(self) -> PlanOptions:
        return PlanOptions(**dict(self.options))


@dataclass(frozen=True)
class Job:
    """One job: a transfer (``start``/``goal``) or a ``cycle`` of stations.

    ``key`` is a stable sha256 of the job fields, the cell (file hash or "demo") and the
    options; ``name`` a readable folder name ending in ``key[:8]``.
    """

    start: str | None
    goal: str | None
    cycle: tuple[str, ...] | None
    profile: str = "bspline"
    alpha: float = 0.5
    seed: int = 0
    n_via: int = 4
    pareto: bool = False
    cell: str = "demo"
    cell_hash: str = "demo"
    options: tuple[tuple[str, Any], ...] = field(
        default_factory=lambda: tuple(sorted(dataclasses.asdict(PlanOptions()).items()))
    )
    #: the cell file may name files outside its folder (not part of the key)
    allow_outside: bool = False

    @property
    def is_cycle(self) -> bool:
        return self.cycle is not None

    def fields(self) -> dict[str, Any]:
        d: dict[str, Any] = (
            {"cycle": list(self.cycle)}
            if self.cycle is not None
            else {"from": self.start, "to": self.goal}
        )
        d.update(
            profile=self.profile,
            alpha=self.alpha,
            seed=self.seed,
            n_via=self.n_via,
            pareto=self.pareto,
        )
        return d

    def describe(self) -> dict[str, Any]:
        return {
            **self.fields(),
            "cell": self.cell,
            "cell_hash": self.cell_hash,
            "options": dict(self.options),
        }

    @property
    def key(self) -> str:
        return _sha(
            _canon({"job": self.fields(), "cell": self.cell_hash, "options": dict(self.options)})
        )

    @property
    def name(self) -> str:
        route = (
            ("cycle_" + "-".join(self.cycle))
            if self.cycle is not None
            else (f"{self.start}-{self.goal}")
        )
        extra = f"_v{self.n_via}" if self.n_via != 4 else ""
        extra += "_pareto" if self.pareto else ""
        return (
            _slug(f"{route}_{self.profile}_a{_fmt(self.alpha)}_s{self.seed}{extra}")
            + f"_{self.key[:8]}"
        )

    def legs(self) -> list[Leg]:
        pairs = (
            list(zip(self.cycle[:-1], self.cycle[1:], strict=True))
            if self.cycle is not None
            else [(self.start, self.goal)]
        )
        return [
            Leg(
                self.cell,
                self.cell_hash,
                str(a),
                str(b),
                self.profile,
                self.alpha,
                self.seed,
                self.n_via,
                self.pareto,
                self.options,
                self.allow_outside,
            )
            for a, b in pairs
        ]


def _plan_options(spec_opts: dict[str, Any], file: str | None) -> PlanOptions:
    try:
        opts = PlanOptions(**spec_opts)
    except InputError as exc:
        raise InputError(
            exc.reason, file=file, field=f"options.{exc.field}", value=exc.value
        ) from None
    _check_options(opts, file)
    return opts


def _check_options(opts: PlanOptions, file: str | None) -> None:
    """The bounds of :mod:`cloudtraj._limits` on the options' work."""
    import math

    for name, lo, hi in (
        ("pop_size", 2, MAX_POP_SIZE),
        ("generations", 1, MAX_GENERATIONS),
        ("dt", MIN_DT, MAX_DT),
        ("verify_dt", 1e-4, MAX_DT),
        ("output_dt", 1e-4, MAX_DT),
    ):
        v = getattr(opts, name)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise InputError(
                f"must lie in [{lo:g}, {hi:g}]", file=file, field=f"options.{name}", value=v
            )
    for name in ("w_min", "w_max", "via_margin"):
        v = getattr(opts, name)
        if v is not None and not (math.isfinite(v) and 0 < v <= 1e3):
            raise InputError(
                "must be a finite number in (0, 1000]", file=file, field=f"options.{name}", value=v
            )


def expand_jobs(
    spec: dict[str, Any] | JobsFile,
    *,
    base_dir: str | os.PathLike[str] | None = None,
    file: str | None = None,
    options: PlanOptions | None = None,
    allow_outside: bool = False,
) -> list[Job]:
    """The jobs of a jobs spec, each list field expanded into the cartesian product.

    ``base_dir`` resolves a relative cell path (the jobs file's folder; default: cwd);
    ``file`` names the jobs file in errors; ``options`` overrides the spec's options;
    ``allow_outside``: the cell may lie outside ``base_dir`` (checked only with a
    ``base_dir``) and name files outside its own folder. Raises InputError naming the file
    and the field path, also for a transfer from a station to itself (in a sweep too: list
    the pairs as separate jobs).
    """
    js = spec if isinstance(spec, JobsFile) else validate_model(JobsFile, spec, file=file)
    opts = options or _plan_options(js.options.model_dump(exclude_unset=True), file)  # type: ignore[attr-defined]
    opt_items = tuple(sorted(dataclasses.asdict(opts).items()))
    # a cell path of a jobs file must stay in its folder; a spec without one names any path
    ref, h = cell_ref(js.cell, base_dir, file, allow_outside=allow_outside or base_dir is None)
    out: list[Job] = []
    for i, e in enumerate(js.jobs):
        _check_route(e, i, file)
        common = itertools.product(e.profile, e.alpha, e.seed, e.n_via, e.pareto)
        routes: list[tuple[str | None, str | None, tuple[str, ...] | None]]
        if e.cycle is not None:
            routes = [(None, None, tuple(c)) for c in e.cycle]
        else:
            assert e.from_ is not None and e.to is not None
            routes = [(a, b, None) for a, b in itertools.product(e.from_, e.to)]
        for (a, b, c), (prof, alpha, seed, nv, par) in itertools.product(routes, list(common)):
            out.append(
                Job(
                    a, b, c, prof, float(alpha), int(seed), int(nv), bool(par), ref, h,
                    opt_items, allow_outside,
                )
            )  # fmt: skip
    return out


def _check_route(e: JobEntry, i: int, file: str | None) -> None:
    """Refuse a transfer from a station to itself (nothing to plan)."""
    if e.cycle is not None:
        for k, c in enumerate(e.cycle):
            for a, b in zip(c[:-1], c[1:], strict=True):
                if a == b:
                    raise InputError(
                        f"goes from station '{a}' to itself; consecutive stations must differ",
                        file=file,
                        field=f"jobs[{i}].cycle" + (f"[{k}]" if len(e.cycle) > 1 else ""),
                    )
        return
    assert e.from_ is not None and e.to is not None
    same = sorted(set(e.from_) & set(e.to))
    if same:
        raise InputError(
            f"a transfer from station '{same[0]}' to itself; list the pairs as separate jobs",
            file=file,
            field=f"jobs[{i}].to",
        )


def load_jobs(
    path: str | os.PathLike[str],
    options: PlanOptions | None = None,
    *,
    allow_outside: bool = False,
) -> list[Job]:
    """Read, validate and expand a jobs file.

    The cell path is taken from the jobs file's folder and must stay in it (as must the
    files the cell names, in its own folder) unless ``allow_outside``.
    """
    p = Path(path)
    data = read_yaml(p)
    if data is None:
        data = {}
    return expand_jobs(
        validate_model(JobsFile, data, file=str(p)),
        base_dir=p.parent,
        file=str(p),
        options=options,
        allow_outside=allow_outside,
    )


# ---------------------------------------------------------------------------- worker side

_CELLS: dict[str, Any] = {}
_CELL_LOADS: dict[str, int] = {}
_CELL_LOCK = threading.Lock()
#: transfers planned in this process (tests use it to check that a rerun plans nothing)
PLANS_RUN = 0


def _load_cell(ref: str, h: str, allow_outside: bool = False) -> Any:
    """The cell of ``(ref, hash)`` from this process's cache, loaded and precomputed once."""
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
            got = _sha(Path(ref).read_bytes())
            if got != h:
                raise InputError(
                    "the cell file changed since the jobs were made (hash mismatch)",
                    file=ref,
                    field="cell",
                )
            cell = Workcell.from_yaml(ref, allow_outside=allow_outside)
        cell.collision_model  # noqa: B018 - precompute the cached grids
        _CELLS[h] = cell
        _CELL_LOADS[h] = _CELL_LOADS.get(h, 0) + 1
        return cell


def cell_loads() -> dict[str, int]:
    """How many times this process loaded each cell (by hash)."""
    return dict(_CELL_LOADS)


def warm(ref: str, h: str, allow_outside: bool = False) -> bool:
    """Load a cell into this process's cache and load the compiled kernels (run on every
    worker before the tasks, so that no task pays for them)."""
    cell = _load_cell(ref, h, allow_outside)
    with contextlib.suppress(Exception):
        from cloudtraj.planning.api import PlanOptions, plan

        # a tiny plan between the first two stations goes through every kernel of a plan
        a, b = list(cell.stations)[:2]
        tiny = PlanOptions(pop_size=16, generations=1, refine_iterations=1, verify_dt=0.01)
        plan(cell, a, b, profile="bspline", n_via=1, options=tiny, processes=1)
    return True


@dataclass
class LegOutcome:
    status: str  # "ok" | "infeasible" | "failed"
    reason: str
    plan: Any  # PlanResult | None
    wall_time_s: float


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


def run_leg(leg: Leg) -> LegOutcome:
    """Plan one transfer (the task function); failures are returned, not raised."""
    global PLANS_RUN
    from cloudtraj.planning.api import plan

    _one_thread_per_task()

    t0 = time.perf_counter()
    try:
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
    except CloudtrajError as exc:
        return LegOutcome("failed", f"{type(exc).__name__}: {exc}", None, time.perf_counter() - t0)
    except Exception as exc:  # a bug must not sink the batch; report it as the reason
        return LegOutcome("failed", f"{type(exc).__name__}: {exc}", None, time.perf_counter() - t0)
    status = "ok" if res.feasible else "infeasible"
    reason = "" if res.feasible else str(res.message)
    return LegOutcome(status, reason, res, time.perf_counter() - t0)


# ---------------------------------------------------------------------------- results


@dataclass
class JobResult:
    """The outcome of one job.

    status : "ok" (feasible) | "infeasible" | "failed" | "skipped" (stored result reused)
    reason : why a job failed or is infeasible ("" otherwise)
    result : the plan's ``to_dict()`` (a transfer) or the cycle record (``cycle.json``)
    legs : for a cycle, one dict per leg: from, to, status, reason, result
    wall_time_s : planning wall time (for a skipped job: the stored one)
    """

    job: Job
    status: str
    reason: str = ""
    result: dict[str, Any] | None = None
    legs: list[dict[str, Any]] | None = None
    wall_time_s: float = 0.0
    plans: list[Any] = field(default_factory=list, repr=False)

    @property
    def name(self) -> str:
        return self.job.name

    @property
    def feasible(self) -> bool | None:
        return None if self.result is None else bool(self.result.get("feasible"))

    def _get(self, k: str) -> float | None:
        return None if self.result is None else self.result.get(k)

    @property
    def execution_time_s(self) -> float | None:
        """The transfer's execution time, or a cycle's cycle time (sum of the legs)."""
        return self._get("cycle_time_s" if self.job.is_cycle else "execution_time_s")

    @property
    def cycle_time_s(self) -> float | None:
        return self._get("cycle_time_s") if self.job.is_cycle else None

    @property
    def jerk_integral(self) -> float | None:
        return self._get("jerk_integral")

    @property
    def min_clearance_m(self) -> float | None:
        return self._get("min_clearance_m")


def _strip(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "batch"}


def _write_plan(directory: Path, res: Any, key: str, desc: dict[str, Any]) -> dict[str, Any]:
    """trajectory.csv then plan.json (with the batch key), so plan.json means complete."""
    directory.mkdir(parents=True, exist_ok=True)
    from cloudtraj.report.export import to_csv

    if res.trajectory is not None:
        t, s = res.sampled()
        to_csv(directory / "trajectory.csv", t, s.q, s.qd, s.qdd, s.qddd)
    d = res.to_dict()
    atomic_write_text(
        directory / "plan.json",
        json.dumps({**d, "batch": {"key": key, "job": desc}}, indent=2) + "\n",
    )
    return d


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} in a stored result")


def _read_json(path: Path) -> dict[str, Any] | None:
    """A stored result (a JSON object without NaN or Infinity), or None: a damaged file is
    not a result, and its job is planned again."""
    try:
        with path.open(encoding="utf-8") as fh:
            d = json.load(fh, parse_constant=_no_constant)
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def _stored_key(rec: dict[str, Any] | None) -> Any:
    b = None if rec is None else rec.get("batch")
    return b.get("key") if isinstance(b, dict) else None


def _leg_dir(i: int, leg: Leg) -> str:
    return _slug(f"leg_{i}_{leg.start}-{leg.goal}")


def _stored(job: Job, out: Path) -> JobResult | None:
    """The stored result of a job whose recorded key matches, or None (also for a stored
    file that is damaged: the job is then planned again)."""
    try:
        return _stored_or_raise(job, out)
    except (KeyError, IndexError, TypeError, AttributeError, ValueError):
        return None


def _stored_or_raise(job: Job, out: Path) -> JobResult | None:
    d = out / job.name
    if not job.is_cycle:
        rec = _read_json(d / "plan.json")
        if rec is None or _stored_key(rec) != job.key:
            return None
        r = _strip(rec)
        why = "" if r.get("feasible") else str(r.get("message", ""))
        return JobResult(job, "skipped", why, r, None, float(r.get("wall_time_s") or 0.0))
    rec = _read_json(d / "cycle.json")
    if rec is None or rec.get("key") != job.key:
        return None
    legs = []
    for i, leg in enumerate(job.legs()):
        lr = _read_json(d / _leg_dir(i, leg) / "plan.json")
        if lr is None or _stored_key(lr) != leg.key:
            return None
        legs.append(
            {
                "from": leg.start,
                "to": leg.goal,
                "status": rec["legs"][i]["status"],
                "reason": rec["legs"][i].get("reason", ""),
                "result": _strip(lr),
            }
        )
    return JobResult(
        job, "skipped", str(rec.get("reason", "")), rec, legs, float(rec.get("wall_time_s") or 0.0)
    )


def _assemble(job: Job, outcomes: list[LegOutcome], out: Path | None) -> JobResult:
    """The JobResult of a job from its legs' outcomes; write its files when ``out`` is set."""
    legs = job.legs()
    wall = float(sum(o.wall_time_s for o in outcomes))
    plans = [o.plan for o in outcomes]
    jdir = None if out is None else out / job.name
    if not job.is_cycle:
        o = outcomes[0]
        if o.plan is None:
            if jdir is not None:
                atomic_write_text(
                    jdir / "error.json",
                    json.dumps(
                        {
                            "key": job.key,
                            "job": job.describe(),
                            "status": o.status,
                            "reason": o.reason,
                        },
                        indent=2,
                    )
                    + "\n",
                )
            return JobResult(job, "failed", o.reason, None, None, wall)
        d: dict[str, Any] | None
        if jdir is not None:
            d = _write_plan(jdir, o.plan, job.key, job.describe())
        else:
            d = o.plan.to_dict()
        return JobResult(job, o.status, o.reason, d, None, wall, plans)
    # a cycle: the legs, then cycle.json with the cycle time
    leg_recs: list[dict[str, Any]] = []
    status, reason = "ok", ""
    for i, (leg, o) in enumerate(zip(legs, outcomes, strict=True)):
        d = None
        if o.plan is not None:
            d = (
                _write_plan(
                    jdir / _leg_dir(i, leg),
                    o.plan,
                    leg.key,
                    {
                        **leg.fields(),
                        "cell": leg.cell,
                        "cell_hash": leg.cell_hash,
                        "options": dict(leg.options),
                    },
                )
                if jdir is not None
                else o.plan.to_dict()
            )
        leg_recs.append(
            {"from": leg.start, "to": leg.goal, "status": o.status, "reason": o.reason, "result": d}
        )
        if o.status == "failed" and status != "failed":
            status, reason = "failed", f"leg {i} {leg.start}-{leg.goal}: {o.reason}"
        elif o.status == "infeasible" and status == "ok":
            status, reason = "infeasible", f"leg {i} {leg.start}-{leg.goal}: {o.reason}"
    if status == "failed":
        if jdir is not None:
            atomic_write_text(
                jdir / "error.json",
                json.dumps(
                    {"key": job.key, "job": job.describe(), "status": status, "reason": reason},
                    indent=2,
                )
                + "\n",
            )
        return JobResult(job, status, reason, None, leg_recs, wall, plans)
    rs = [r["result"] for r in leg_recs]
    rec = {
        "key": job.key,
        "job": job.describe(),
        "cycle": list(job.cycle or ()),
        "status": status,
        "reason": reason,
        "feasible": status == "ok",
        "cycle_time_s": float(sum(r["execution_time_s"] for r in rs)),
        "jerk_integral": float(sum(r["jerk_integral"] for r in rs)),
        "min_clearance_m": min(
            (r["min_clearance_m"] for r in rs if r["min_clearance_m"] is not None), default=None
        ),
        "wall_time_s": wall,
        "legs": [
            {
                "dir": _leg_dir(i, leg),
                "from": leg.start,
                "to": leg.goal,
                "status": lr["status"],
                "reason": lr["reason"],
                "key": leg.key,
                "execution_time_s": lr["result"]["execution_time_s"],
                "jerk_integral": lr["result"]["jerk_integral"],
                "min_clearance_m": lr["result"]["min_clearance_m"],
            }
            for i, (leg, lr) in enumerate(zip(legs, leg_recs, strict=True))
        ],
    }
    if jdir is not None:
        atomic_write_text(jdir / "cycle.json", json.dumps(rec, indent=2) + "\n")
    return JobResult(job, status, reason, rec, leg_recs, wall, plans)


_COLUMNS = [
    "name",
    "kind",
    "status",
    "feasible",
    "execution_time_s",
    "jerk_integral",
    "min_clearance_m",
    "wall_time_s",
    "reason",
]


def _summary_rows(results: Sequence[JobResult]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        rows.append(
            {
                "name": r.name,
                "kind": "cycle" if r.job.is_cycle else "plan",
                "status": r.status,
                "feasible": "" if r.feasible is None else str(r.feasible).lower(),
                "execution_time_s": r.execution_time_s,
                "jerk_integral": r.jerk_integral,
                "min_clearance_m": r.min_clearance_m,
                "wall_time_s": r.wall_time_s,
                "reason": r.reason,
            }
        )
    return rows


def _cell(v: Any, digits: int = 4) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def write_summary(results: Sequence[JobResult], out: str | os.PathLike[str]) -> None:
    """``summary.csv`` and ``summary.md`` (execution time: the cycle time for a cycle)."""
    o = Path(out)
    rows = _summary_rows(results)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=_COLUMNS, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow(
            {
                k: ("" if v is None else (repr(v) if isinstance(v, float) else v))
                for k, v in row.items()
            }
        )
    atomic_write_text(o / "summary.csv", buf.getvalue())
    head = [
        "job",
        "kind",
        "status",
        "feasible",
        "execution / cycle time (s)",
        "jerk integral",
        "min clearance (m)",
        "wall time (s)",
        "reason",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [
            row["name"],
            row["kind"],
            row["status"],
            row["feasible"],
            _cell(row["execution_time_s"]),
            _cell(row["jerk_integral"], 2),
            _cell(row["min_clearance_m"]),
            _cell(row["wall_time_s"], 2),
            str(row["reason"]).replace("|", "\\|").replace("\n", " ")[:200],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    n = {s: sum(r.status == s for r in results) for s in ("ok", "infeasible", "failed", "skipped")}
    lines += ["", f"{len(results)} jobs: " + ", ".join(f"{v} {k}" for k, v in n.items())]
    atomic_write_text(o / "summary.md", "# Batch summary\n\n" + "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------- plan_many


def _resolve_cell(cell: Any) -> tuple[Any, str | None, str | None]:
    """(Workcell or None, ref, hash) of the ``cell`` argument of plan_many."""
    if cell is None:
        return None, None, None
    if isinstance(cell, (str, os.PathLike)):
        ref, h = cell_ref(cell)
        return None, ref, h
    src = getattr(cell, "source", "")
    if not src:
        return cell, None, None
    ref, h = cell_ref(src)
    return cell, ref, h


def plan_many(
    jobs: Sequence[Job] | dict[str, Any],
    *,
    cell: Any = None,
    client: Any = None,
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
        jobs already stored there under the same key are skipped (status "skipped")
    options : PlanOptions for every job (overrides the jobs' options)
    progress : callback ``progress(done, total, job_result)`` after each job
    """
    wc, ref, h = _resolve_cell(cell)
    if isinstance(jobs, dict):
        spec = dict(jobs)
        if ref is not None:
            spec["cell"] = ref
        job_list = expand_jobs(spec, options=options)
    else:
        job_list = list(jobs)
        if options is not None or ref is not None:
            opt_items = (
                tuple(sorted(dataclasses.asdict(options).items())) if options is not None else None
            )
            changes: dict[str, Any] = {}
            if ref is not None:
                changes.update(cell=ref, cell_hash=h)
            if opt_items is not None:
                changes["options"] = opt_items
            job_list = [dataclasses.replace(j, **changes) for j in job_list]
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
        stored = None if out_dir is None else _stored(job, out_dir)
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
                finish(i, _assemble(job_list[i], [outcomes[lg.key] for lg in legs_of[i]], out_dir))

    if client is None:
        for k, leg in unique.items():
            leg_done(k, run_leg(leg))
    else:
        from distributed import as_completed

        cells = {(leg.cell, leg.cell_hash, leg.allow_outside) for leg in unique.values()}
        for c in cells:  # load the cell on every worker up front, once per process
            with contextlib.suppress(Exception):
                client.run(warm, *c)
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
        for fut in as_completed(futures):
            k = futures[fut]
            try:
                o = fut.result()
            except Exception as exc:  # e.g. KilledWorker after the retries
                o = LegOutcome("failed", f"{type(exc).__name__}: {exc}", None, 0.0)
            leg_done(k, o)
    final = [r for r in results if r is not None]
    assert len(final) == total
    if out_dir is not None:
        write_summary(final, out_dir)
    return final


#: counts of the last plan_many call in this process: jobs, skipped, tasks submitted
_LAST_RUN: dict[str, int] = {"jobs": 0, "skipped": 0, "tasks": 0}


def last_run() -> dict[str, int]:
    """Counts of the last :func:`plan_many` call: jobs, skipped, tasks (legs planned)."""
    return dict(_LAST_RUN)


# ---------------------------------------------------------------------------- clients


@contextlib.contextmanager
def local_client(workers: int | None = None, *, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: on ``scheduler`` if given, else on a new local cluster of ``workers``
    single-threaded worker processes (default: one per CPU). Closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    # Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which also turns off
    # glibc's adaptive mmap threshold: every array above 128 kB is then mapped and unmapped
    # anew, and planning runs 18 % slower (measured). Unset it for our workers.
    with (
        dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}),
        LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def main_batch(
    jobs_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    *,
    allow_outside: bool = False,
) -> list[JobResult]:
    """Plan a jobs file into ``out`` (the CLI's ``cloudtraj batch``).

    ``scheduler``: the address of a running Dask scheduler; otherwise a local cluster of
    ``workers`` processes (default: one per CPU); ``workers=0`` plans serially in-process.
    ``allow_outside``: see :func:`load_jobs`. Failed jobs are results (status "failed",
    with the reason); the CLI exits 1 when there is any.
    """
    jobs = load_jobs(jobs_path, allow_outside=allow_outside)
    if workers == 0 and not scheduler:
        return plan_many(jobs, out=out, progress=progress)
    with local_client(workers, scheduler=scheduler) as client:
        return plan_many(jobs, client=client, out=out, progress=progress)
