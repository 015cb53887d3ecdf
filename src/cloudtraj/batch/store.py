"""Stored results of a batch: the files of each job, reading them back, and the summary.

Layout under the output folder ``out``::

    out/<job.name>/plan.json, trajectory.csv           a transfer
    out/<job.name>/leg_<i>_<from>-<to>/plan.json, ...  each leg of a cycle
    out/<job.name>/cycle.json                          a cycle (written after its legs)
    out/<job.name>/error.json                          a job without a plan (not reused)
    out/summary.csv, out/summary.md

``plan.json`` is the plan's record plus ``batch: {key, job}``; it is written after
``trajectory.csv``, so a ``plan.json`` means a complete result. A job that was interrupted
writes nothing. Statuses are written as :class:`~cloudtraj.status.Status` values
("feasible", ...); results stored before that vocabulary say "ok", read as FEASIBLE.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from cloudtraj._io import atomic_write_text
from cloudtraj.batch.jobs import Job, leg_dir
from cloudtraj.batch.result import JobResult, JSONRecord
from cloudtraj.errors import InputError
from cloudtraj.status import Status

if TYPE_CHECKING:
    from cloudtraj.planning.multi import CellPlan
    from cloudtraj.planning.multi_cycle import CellCycle
    from cloudtraj.planning.result import PlanResult

__all__ = ["read_stored", "write_job", "write_plan", "write_summary"]

#: the status word of the results stored before the Status vocabulary
_OLD_FEASIBLE = "ok"


# ---------------------------------------------------------------------------- writing


def write_plan(
    directory: Path,
    plan: PlanResult | CellPlan | CellCycle,
    record: JSONRecord,
    key: str,
    job: dict[str, object],
) -> None:
    """``trajectory.csv`` then ``plan.json`` (``record`` with ``batch: {key, job}``), so a
    ``plan.json`` means a complete result."""
    directory.mkdir(parents=True, exist_ok=True)
    from cloudtraj.planning.result import PlanResult
    from cloudtraj.report.export import to_csv

    if not isinstance(plan, PlanResult):  # a multi-robot plan: each robot on the cell's clock
        t, q = plan.sample(0.01)
        for r, qr in q.items():
            to_csv(directory / f"{r}_trajectory.csv", t, qr)
    elif plan.trajectory is not None:
        t, s = plan.sampled()
        to_csv(directory / "trajectory.csv", t, s.q, s.qd, s.qdd, s.qddd)
    atomic_write_text(
        directory / "plan.json",
        json.dumps({**record, "batch": {"key": key, "job": job}}, indent=2) + "\n",
    )


def _write_record(path: Path, record: JSONRecord) -> None:
    atomic_write_text(path, json.dumps(record, indent=2) + "\n")


def write_job(out: Path, r: JobResult) -> None:
    """Write the files of a job's result into ``out / r.job.name`` (nothing if interrupted)."""
    if r.status is Status.INTERRUPTED:
        return  # not a result to reuse: a rerun plans it again
    job = r.job
    jdir = out / job.name
    error = {"key": job.key, "job": job.describe(), "status": r.status.value, "reason": r.reason}
    if not job.is_cycle:
        plan = r.plans[0] if r.plans else None
        if r.result is None or plan is None:
            _write_record(jdir / "error.json", error)
        else:
            write_plan(jdir, plan, r.result, job.key, job.describe())
        return
    for i, (leg, lr, plan) in enumerate(zip(job.legs(), r.legs or [], r.plans, strict=True)):
        if plan is not None:
            write_plan(jdir / leg_dir(i, leg), plan, lr["result"], leg.key, leg.describe())
    if r.result is None:
        _write_record(jdir / "error.json", error)
    else:
        _write_record(jdir / "cycle.json", r.result)


# ---------------------------------------------------------------------------- reading


def _no_constant(name: str) -> NoReturn:
    raise ValueError(f"{name} is not a number JSON allows")


def _read_record(path: Path) -> JSONRecord:
    """A stored JSON object (without NaN or Infinity).

    Raises InputError naming the file when it is not UTF-8, not JSON, holds NaN or
    Infinity, or is not an object; OSError when it cannot be read.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError("a stored result that is not UTF-8 text", file=str(path)) from None
    try:
        d = json.loads(text, parse_constant=_no_constant)
    except ValueError as exc:  # JSONDecodeError is a ValueError
        raise InputError(f"a stored result that is not valid JSON: {exc}", file=str(path)) from None
    if not isinstance(d, dict):
        raise InputError(
            f"a stored result must be a JSON object, not {type(d).__name__}", file=str(path)
        )
    return d


def _field(rec: JSONRecord, name: str, types: tuple[type, ...], path: Path, where: str = "") -> Any:
    """``rec[name]``, checked to be of ``types`` (a bool is not a number); ``where`` is the
    field path of ``rec`` in the file (``legs[1].``)."""
    v = rec.get(name)
    ok = isinstance(v, types) and not (isinstance(v, bool) and bool not in types)
    if not ok:
        want = " or ".join("null" if t is type(None) else t.__name__ for t in types)
        raise InputError(f"expected {want}", file=str(path), field=where + name, value=v)
    return v


_STATUS_WORDS = frozenset(s.value for s in Status)


def _status(rec: JSONRecord, name: str, path: Path, where: str = "") -> Status:
    """A stored status; "ok" (written before the Status vocabulary) is FEASIBLE."""
    v = rec.get(name)
    if v == _OLD_FEASIBLE:
        return Status.FEASIBLE
    if isinstance(v, str) and v in _STATUS_WORDS:
        return Status(v)
    raise InputError(
        "expected a status: " + ", ".join(s.value for s in Status),
        file=str(path),
        field=where + name,
        value=v,
    )


_NUMBER = (int, float)
_NUMBER_OR_NULL = (int, float, type(None))


def _check_plan(rec: JSONRecord, path: Path) -> None:
    """The fields of a stored plan that a JobResult reads."""
    _field(rec, "feasible", (bool,), path)
    _field(rec, "message", (str,), path)
    _field(rec, "execution_time_s", _NUMBER, path)
    for name in ("jerk_integral", "min_clearance_m", "wall_time_s"):
        _field(rec, name, _NUMBER_OR_NULL, path)


def _batch_key(rec: JSONRecord, path: Path) -> str:
    b = rec.get("batch")
    if not isinstance(b, dict) or not isinstance(b.get("key"), str):
        raise InputError(
            "not a batch result: expected a 'batch' object with the job's 'key'",
            file=str(path),
            field="batch.key",
        )
    key: str = b["key"]
    return key


def _strip(d: JSONRecord) -> JSONRecord:
    return {k: v for k, v in d.items() if k != "batch"}


def _stored_plan(path: Path, key: str) -> tuple[Status, JSONRecord] | None:
    """(status, record without ``batch``) of a stored plan.json of ``key``, or None when
    there is none to reuse (no file, another key, an interrupted plan)."""
    if not path.is_file():
        return None
    rec = _read_record(path)
    if _batch_key(rec, path) != key:
        return None
    status = _status(rec, "status", path)
    if status is Status.INTERRUPTED:
        return None
    _check_plan(rec, path)
    return status, _strip(rec)


def read_stored(job: Job, out: str | os.PathLike[str]) -> JobResult | None:
    """The stored result of ``job`` under ``out``, as a JobResult of status SKIPPED.

    Returns
    -------
    JobResult or None
        None when there is no result to reuse, so the job is to be planned: no
        ``plan.json`` (or ``cycle.json``) in the job's folder (never planned, failed,
        interrupted, or removed), a file recorded under another key, an interrupted plan,
        or a cycle of which a leg's ``plan.json`` was removed.

    Raises
    ------
    InputError
        Naming the file (and the field) when a stored file is there but damaged: not
        UTF-8, not JSON, NaN or Infinity, not an object, or a missing or ill-typed field
        (``batch.key``, ``status``, ``feasible``, the figures; a cycle's ``legs``).
    OSError
        A stored file that cannot be read.
    """
    d = Path(out) / job.name
    if not job.is_cycle:
        got = _stored_plan(d / "plan.json", job.key)
        if got is None:
            return None
        _, r = got
        why = "" if r["feasible"] else str(r["message"])
        return JobResult(job, Status.SKIPPED, why, r, None, float(r["wall_time_s"] or 0.0))
    path = d / "cycle.json"
    if not path.is_file():
        return None
    rec = _read_record(path)
    if _field(rec, "key", (str,), path) != job.key:
        return None
    status = _status(rec, "status", path)
    if status is Status.INTERRUPTED:
        return None
    rec["status"] = status.value
    _field(rec, "feasible", (bool,), path)
    _field(rec, "reason", (str,), path)
    for name in ("cycle_time_s", "jerk_integral", "min_clearance_m", "wall_time_s"):
        _field(rec, name, _NUMBER_OR_NULL, path)
    recs = _field(rec, "legs", (list,), path)
    job_legs = job.legs()
    if len(recs) != len(job_legs) or not all(isinstance(x, dict) for x in recs):
        raise InputError(
            f"expected {len(job_legs)} leg records (objects), one per leg of the cycle",
            file=str(path),
            field="legs",
        )
    legs = []
    for i, leg in enumerate(job_legs):
        lstatus = _status(recs[i], "status", path, f"legs[{i}].")
        recs[i]["status"] = lstatus.value
        got = _stored_plan(d / leg_dir(i, leg) / "plan.json", leg.key)
        if got is None:
            return None
        legs.append(
            {
                "from": leg.start,
                "to": leg.goal,
                "status": lstatus,
                "reason": str(recs[i].get("reason", "")),
                "result": got[1],
            }
        )
    return JobResult(
        job, Status.SKIPPED, rec["reason"], rec, legs, float(rec["wall_time_s"] or 0.0)
    )


# ---------------------------------------------------------------------------- summary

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


def _summary_rows(results: Sequence[JobResult]) -> list[dict[str, object]]:
    return [
        {
            "name": r.name,
            "kind": "cell" if r.job.is_multi else ("cycle" if r.job.is_cycle else "plan"),
            "status": r.status.value,
            "feasible": "" if r.feasible is None else str(r.feasible).lower(),
            "execution_time_s": r.execution_time_s,
            "jerk_integral": r.jerk_integral,
            "min_clearance_m": r.min_clearance_m,
            "wall_time_s": r.wall_time_s,
            "reason": r.reason,
        }
        for r in results
    ]


def _md_cell(v: object, digits: int = 4) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def write_summary(results: Sequence[JobResult], out: str | os.PathLike[str]) -> None:
    """``summary.csv`` and ``summary.md`` (execution time: the cycle time for a cycle).

    Columns: name, kind (plan | cycle), status (a Status value), feasible (true | false |
    empty without a plan), execution_time_s, jerk_integral, min_clearance_m, wall_time_s
    (empty where there is no figure), reason.
    """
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
            str(row["name"]),
            str(row["kind"]),
            str(row["status"]),
            str(row["feasible"]),
            _md_cell(row["execution_time_s"]),
            _md_cell(row["jerk_integral"], 2),
            _md_cell(row["min_clearance_m"]),
            _md_cell(row["wall_time_s"], 2),
            str(row["reason"]).replace("|", "\\|").replace("\n", " ")[:200],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    n = {s.value: sum(r.status is s for r in results) for s in Status}
    lines += ["", f"{len(results)} jobs: " + ", ".join(f"{v} {k}" for k, v in n.items())]
    atomic_write_text(o / "summary.md", "# Batch summary\n\n" + "\n".join(lines) + "\n")
