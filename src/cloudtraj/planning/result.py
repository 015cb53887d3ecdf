"""The result record of a plan, its JSON and its sampled CSV."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj._io import atomic_write_text
from cloudtraj.status import Status

Array = NDArray[np.float64]


PlanStatus = Status  # the name of round 1; one vocabulary now (cloudtraj.status)


def _clean(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, enum.Enum):
        return x.value
    return x


@dataclass
class PlanResult:
    """One planned transfer. Units: s, rad, m, N m; ratios are peak / limit per joint.

    ``trajectory`` is the joint-space profile (``sample(t)`` gives q, q', q'', q''').
    ``front`` holds the Pareto front (time s, jerk) rows when planned with ``pareto=True``.
    """

    status: PlanStatus
    message: str
    profile: str
    alpha: float
    start: str
    goal: str
    execution_time_s: float
    jerk_integral: float
    objective: float
    via_points_xyz: Array
    via_points_q: Array
    segment_times_s: Array
    velocity_ratio: Array
    acceleration_ratio: Array
    torque_ratio: Array
    min_clearance_m: float
    collision_free: bool
    feasible: bool
    tcp_path_length_m: float
    evaluations: int
    wall_time_s: float
    seed: int
    trajectory: Any = field(repr=False, default=None)
    lead: str = "wrist"
    cell: str = ""
    violations: list[str] = field(default_factory=list)
    front: Array | None = None
    front_x: Array | None = field(default=None, repr=False)
    generations: int = 0
    output_dt: float = 0.01

    def __post_init__(self) -> None:
        """Fail closed: a plan whose reported figures hold NaN or inf is not feasible."""
        if not self.feasible:
            return
        bad = [
            name
            for name, v in (
                ("execution_time_s", self.execution_time_s),
                ("jerk_integral", self.jerk_integral),
                ("objective", self.objective),
                ("min_clearance_m", self.min_clearance_m),
                ("velocity_ratio", self.velocity_ratio),
                ("acceleration_ratio", self.acceleration_ratio),
                ("torque_ratio", self.torque_ratio),
            )
            if not np.all(np.isfinite(np.asarray(v, dtype=np.float64)))
        ]
        if bad:
            self.feasible = False
            self.status = PlanStatus.INFEASIBLE
            self.violations = [f"non-finite {name} (NaN or inf)" for name in bad] + list(
                self.violations
            )
            self.message = "not feasible: " + "; ".join(self.violations[:3])

    def to_dict(self) -> dict[str, Any]:
        d = {
            "status": self.status,
            "message": self.message,
            "cell": self.cell,
            "start": self.start,
            "goal": self.goal,
            "profile": self.profile,
            "alpha": self.alpha,
            "lead_point": self.lead,
            "execution_time_s": self.execution_time_s,
            "jerk_integral": self.jerk_integral,
            "objective": self.objective,
            "via_points_xyz": self.via_points_xyz,
            "via_points_q": self.via_points_q,
            "segment_times_s": self.segment_times_s,
            "peak_ratios": {
                "velocity": self.velocity_ratio,
                "acceleration": self.acceleration_ratio,
                "torque": self.torque_ratio,
            },
            "min_clearance_m": self.min_clearance_m,
            "collision_free": self.collision_free,
            "feasible": self.feasible,
            "violations": self.violations,
            "tcp_path_length_m": self.tcp_path_length_m,
            "evaluations": self.evaluations,
            "generations": self.generations,
            "wall_time_s": self.wall_time_s,
            "seed": self.seed,
        }
        if self.front is not None:
            d["pareto_front"] = [{"execution_time_s": t, "jerk_integral": j} for t, j in self.front]
        return _clean(d)  # type: ignore[no-any-return]

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def sampled(self, dt: float | None = None) -> tuple[Array, Any]:
        """(t (K,), Samples) of the trajectory at ``dt`` (default: the plan's output step)."""
        step = self.output_dt if dt is None else dt
        T = float(self.trajectory.duration)
        t = np.linspace(0.0, T, int(np.ceil(T / step)) + 1)
        return t, self.trajectory.sample(t)

    def save(self, directory: str | Path) -> tuple[Path, Path]:
        """Write ``plan.json`` and ``trajectory.csv`` into ``directory`` (atomically)."""
        from cloudtraj.report.export import to_csv

        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "plan.json", self.to_json() + "\n")
        t, s = self.sampled()
        to_csv(out / "trajectory.csv", t, s.q, s.qd, s.qdd, s.qddd)
        return out / "plan.json", out / "trajectory.csv"


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def read_plan_json(path: str | Path) -> dict[str, Any]:
    """Read and check a ``plan.json`` written by :meth:`PlanResult.save`.

    Returns
    -------
    dict — the plan's fields.

    Raises
    ------
    InputError
        Naming the file and the field: a missing or unreadable file, not JSON, NaN or
        Infinity anywhere, not an object, or a missing or wrong ``profile``,
        ``execution_time_s`` or ``status``.
    """
    from cloudtraj.errors import InputError

    p = Path(path)
    file = str(p)
    if not p.is_file():
        raise InputError("file not found", file=file)
    try:
        meta = json.loads(p.read_text(encoding="utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise InputError("not UTF-8 text", file=file) from None
    except ValueError as exc:  # JSONDecodeError is a ValueError
        raise InputError(f"not a valid plan JSON: {exc}", file=file) from None
    if not isinstance(meta, dict):
        raise InputError(
            f"expected a JSON object (as 'cloudtraj plan' writes), got {type(meta).__name__}",
            file=file,
        )
    if not isinstance(meta.get("profile"), str):
        raise InputError("expected the profile's name", file=file, field="profile")
    if meta.get("status") not in [s.value for s in PlanStatus]:
        raise InputError(
            "expected feasible, infeasible or interrupted",
            file=file,
            field="status",
            value=meta.get("status"),
        )
    T = meta.get("execution_time_s")
    if isinstance(T, bool) or not isinstance(T, (int, float)) or not 0 < T < 1e6:
        raise InputError(
            "expected a positive duration in seconds", file=file, field="execution_time_s", value=T
        )
    return meta


def read_plan_files(path: str | Path) -> tuple[dict[str, Any], dict[str, Array]]:
    """Read and cross-check a ``plan.json`` and the ``trajectory.csv`` beside it.

    Returns
    -------
    meta : dict — :func:`read_plan_json`'s fields.
    blocks : dict — :func:`cloudtraj.report.export.read_trajectory_csv`'s ``t`` (K,) s,
        ``q`` (K, n) rad and the derivative blocks present; at least 2 rows, ending at the
        plan's ``execution_time_s``.

    Raises
    ------
    InputError
        As :func:`read_plan_json`, a missing or bad CSV, fewer than 2 rows, or a CSV that
        does not span the plan's duration.
    """
    from cloudtraj.errors import InputError
    from cloudtraj.report.export import read_trajectory_csv

    meta = read_plan_json(path)
    csv_path = Path(path).parent / "trajectory.csv"
    if not csv_path.is_file():
        raise InputError("the plan's trajectory.csv is missing beside it", file=str(csv_path))
    data = read_trajectory_csv(csv_path)
    t = data["t"]
    if len(t) < 2:
        raise InputError(f"holds {len(t)} row; a trajectory needs at least 2", file=str(csv_path))
    T = float(meta["execution_time_s"])
    if abs(t[0]) > 1e-9 or abs(t[-1] - T) > 1e-6 * max(1.0, T):
        raise InputError(
            f"spans {t[0]:.6g}..{t[-1]:.6g} s but plan.json says execution_time_s {T:.6g}: "
            "the two files are not of the same plan",
            file=str(csv_path),
            field="t",
        )
    return meta, data
