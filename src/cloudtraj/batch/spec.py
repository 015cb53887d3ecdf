"""The jobs file: its schema, the cell reference, and the expansion of sweeps into jobs.

A jobs file (YAML) names a cell and a list of jobs; a list in any job field expands into a
sweep (the cartesian product of every listed field)::

    cell: demo            # or a path to a cell file (relative to the jobs file)
    options: {pop_size: 48, generations: 40}   # optional PlanOptions fields for all jobs
    jobs:
      - {from: M1, to: M2, profile: [quintic, bspline], alpha: [0.25, 0.75], seed: [1, 2]}
      - {cycle: [M1, M2, M3, M4, M1], profile: bspline, alpha: 0.75}
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from cloudtraj._io import read_yaml, validate_model
from cloudtraj._limits import MAX_DT, MAX_GENERATIONS, MAX_POP_SIZE, MAX_SEED, MAX_VIA, MIN_DT
from cloudtraj.batch.jobs import Job, option_items, sha256_hex
from cloudtraj.errors import InputError
from cloudtraj.planning.api import PlanOptions

__all__ = ["JobEntry", "JobsFile", "OptionsSpec", "cell_ref", "expand_jobs", "load_jobs"]

_Alpha = Annotated[float, Field(ge=0.0, le=1.0)]
_Station = Annotated[str, Field(min_length=1)]
_Cycle = Annotated[list[_Station], Field(min_length=2)]


def _listify(v: object) -> object:
    return v if isinstance(v, list) else [v]


class JobEntry(BaseModel):
    """One entry of ``jobs:``; a list in a field is a sweep over its values."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    from_: Annotated[list[_Station], Field(min_length=1)] | None = Field(None, alias="from")
    to: Annotated[list[_Station], Field(min_length=1)] | None = None
    cycle: Annotated[list[_Cycle], Field(min_length=1)] | None = None
    #: a multi-robot cell: each robot's stations (two: a joint transfer; more: a cycle)
    robots: Annotated[dict[str, _Cycle], Field(min_length=1)] | None = None
    profile: Annotated[list[str], Field(min_length=1)] = ["bspline"]
    alpha: Annotated[list[_Alpha], Field(min_length=1)] = [0.5]
    seed: Annotated[list[Annotated[int, Field(ge=0, le=MAX_SEED)]], Field(min_length=1)] = [0]
    n_via: Annotated[list[Annotated[int, Field(ge=0, le=MAX_VIA)]], Field(min_length=1)] = [4]
    pareto: Annotated[list[bool], Field(min_length=1)] = [False]

    @field_validator("from_", "to", "profile", "alpha", "seed", "n_via", "pareto", mode="before")
    @classmethod
    def _sweep(cls, v: object) -> object:
        return v if v is None else _listify(v)

    @field_validator("cycle", mode="before")
    @classmethod
    def _cycles(cls, v: object) -> object:
        # a list of station names is one cycle; a list of such lists is a sweep of cycles
        if isinstance(v, list) and v and not any(isinstance(x, list) for x in v):
            return [v]
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> JobEntry:
        has_ft = self.from_ is not None or self.to is not None
        if self.robots is not None:
            if has_ft or self.cycle is not None:
                raise ValueError("give one of from/to, cycle or robots")
            return self
        if self.cycle is not None and has_ft:
            raise ValueError("give either from/to or cycle, not both")
        if self.cycle is None and (self.from_ is None or self.to is None):
            raise ValueError("a job needs both 'from' and 'to' (or a 'cycle')")
        return self


def _options_model() -> type[BaseModel]:
    """A pydantic model of PlanOptions' fields (same names, types and defaults)."""
    hints = typing.get_type_hints(PlanOptions)
    flds: dict[str, tuple[object, object]] = {
        f.name: (hints[f.name], f.default) for f in dataclasses.fields(PlanOptions)
    }
    model: type[BaseModel] = create_model(  # type: ignore[call-overload]
        "OptionsSpec", __config__=ConfigDict(extra="forbid"), **flds
    )
    return model


if TYPE_CHECKING:
    OptionsSpec = BaseModel
else:
    #: the ``options:`` of a jobs file: PlanOptions' fields, none other
    OptionsSpec = _options_model()


class JobsFile(BaseModel):
    """A jobs file: the cell, options for every job, and the jobs."""

    model_config = ConfigDict(extra="forbid")

    cell: Annotated[str, Field(min_length=1)] = "demo"
    options: OptionsSpec = Field(default_factory=OptionsSpec)
    jobs: Annotated[list[JobEntry], Field(min_length=1)]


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

    Raises
    ------
    InputError
        Field ``cell`` (in ``file``): the path is outside ``base_dir`` (unless
        ``allow_outside``) or is not a file.
    """
    if str(cell) in ("demo", "twin"):
        return str(cell), str(cell)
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
    return str(p), sha256_hex(p.read_bytes())


def _plan_options(spec_opts: dict[str, object], file: str | None) -> PlanOptions:
    try:
        opts = PlanOptions(**spec_opts)  # type: ignore[arg-type]
    except InputError as exc:
        raise InputError(
            exc.reason, file=file, field=f"options.{exc.field}", value=exc.value
        ) from None
    _check_options(opts, file)
    return opts


def _check_options(opts: PlanOptions, file: str | None) -> None:
    """The bounds of :mod:`cloudtraj._limits` on the options' work."""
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


def _check_route(e: JobEntry, i: int, file: str | None) -> None:
    """Refuse a transfer from a station to itself (nothing to plan)."""
    if e.robots is not None:
        for r, c in e.robots.items():
            for a, b in zip(c[:-1], c[1:], strict=True):
                if a == b:
                    raise InputError(
                        f"goes from station '{a}' to itself; consecutive stations must differ",
                        file=file,
                        field=f"jobs[{i}].robots.{r}",
                    )
        return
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
    assert e.from_ is not None and e.to is not None  # JobEntry._one_kind
    same = sorted(set(e.from_) & set(e.to))
    if same:
        raise InputError(
            f"a transfer from station '{same[0]}' to itself; list the pairs as separate jobs",
            file=file,
            field=f"jobs[{i}].to",
        )


def expand_jobs(
    spec: Mapping[str, object] | JobsFile,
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
    js = spec if isinstance(spec, JobsFile) else validate_model(JobsFile, dict(spec), file=file)
    opts = options or _plan_options(js.options.model_dump(exclude_unset=True), file)
    opt_items = option_items(opts)
    # a cell path of a jobs file must stay in its folder; a spec without one names any path
    ref, h = cell_ref(js.cell, base_dir, file, allow_outside=allow_outside or base_dir is None)
    out: list[Job] = []
    for i, e in enumerate(js.jobs):
        _check_route(e, i, file)
        if e.robots is not None:
            if any(e.pareto):
                raise InputError(
                    "pareto is not available for multi-robot jobs",
                    file=file,
                    field=f"jobs[{i}].pareto",
                )
            routes_m = tuple((r, tuple(st)) for r, st in e.robots.items())
            for prof, alpha, seed, nv in itertools.product(e.profile, e.alpha, e.seed, e.n_via):
                out.append(
                    Job(
                        None, None, None, prof, float(alpha), int(seed), int(nv), False, ref,
                        h, opt_items, allow_outside, routes_m,
                    )
                )  # fmt: skip
            continue
        common = itertools.product(e.profile, e.alpha, e.seed, e.n_via, e.pareto)
        routes: list[tuple[str | None, str | None, tuple[str, ...] | None]]
        if e.cycle is not None:
            routes = [(None, None, tuple(c)) for c in e.cycle]
        else:
            assert e.from_ is not None and e.to is not None  # JobEntry._one_kind
            routes = [(a, b, None) for a, b in itertools.product(e.from_, e.to)]
        for (a, b, c), (prof, alpha, seed, nv, par) in itertools.product(routes, list(common)):
            out.append(
                Job(
                    a, b, c, prof, float(alpha), int(seed), int(nv), bool(par), ref, h,
                    opt_items, allow_outside,
                )
            )  # fmt: skip
    return out


def load_jobs(
    path: str | os.PathLike[str],
    options: PlanOptions | None = None,
    *,
    allow_outside: bool = False,
) -> list[Job]:
    """Read, validate and expand a jobs file.

    The cell path is taken from the jobs file's folder and must stay in it (as must the
    files the cell names, in its own folder) unless ``allow_outside``.

    Raises
    ------
    InputError
        Naming the file and the field path (``jobs[1].alpha[0]``, ``options.pop_size``...).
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
