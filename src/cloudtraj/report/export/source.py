"""A saved plan as the exporters read it: the exact polynomial when ``plan.json`` holds it,
else (a plan saved before plans kept their polynomial) the ``trajectory.csv`` beside it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cloudtraj._joint_csv import FloatArray, PathLike
from cloudtraj.planning.result import PlanResult, read_plan_files, read_plan_json
from cloudtraj.report.export._common import resample, step_grid

__all__ = ["PlanSource", "read_plan_source"]


@dataclass(frozen=True, eq=False)
class PlanSource:
    """A saved plan for export.

    meta : dict — ``plan.json``'s fields (:func:`~cloudtraj.planning.result.read_plan_json`).
    result : PlanResult or None — the plan loaded with its polynomial; None for a plan
        saved without it, whose trajectory is then ``csv``.
    csv : dict or None — ``trajectory.csv``'s blocks (``t`` (K,) s, ``q`` (K, n) rad,
        ``qd``, ``qdd``, ...), read only when there is no polynomial.
    """

    meta: dict[str, Any]
    result: PlanResult | None
    csv: dict[str, FloatArray] | None

    @property
    def exact(self) -> bool:
        """True when the exports come from the exact polynomial."""
        return self.result is not None

    def samples(self) -> dict[str, FloatArray]:
        """``t`` (K,) s and ``q``, ``qd``, ``qdd``, ``qddd`` (K, n) at the plan's output
        step (``linspace(0, T, ceil(T / output_dt) + 1)``): the polynomial's own values, or
        the CSV's rows (written to 9 significant digits)."""
        if self.result is not None:
            t, s = self.result.sampled()
            return {"t": t, "q": s.q, "qd": s.qd, "qdd": s.qdd, "qddd": s.qddd}
        return dict(self.csv or {})

    def resampled(self, dt: float = 0.001) -> tuple[FloatArray, FloatArray]:
        """``t`` (M,) s from 0 to the duration T at step ``dt`` (the last sample at T
        exactly) and ``q`` (M, n) rad there: the polynomial sampled, or the CSV's rows
        resampled (:func:`~cloudtraj.report.export.resample`, quintic Hermite)."""
        if self.result is not None:
            T = float(self.result.trajectory.duration)
            t = step_grid(0.0, T, dt)
            return t, self.result.trajectory.sample(t).q
        c = self.csv or {}
        return resample(c["t"], c["q"], c.get("qd"), c.get("qdd"), dt=dt)


def read_plan_source(path: PathLike) -> PlanSource:
    """Read a ``plan.json`` (and, without a polynomial in it, the ``trajectory.csv``
    beside it) for export.

    Raises
    ------
    InputError
        As :func:`~cloudtraj.planning.result.read_plan_json` and
        :meth:`~cloudtraj.planning.result.PlanResult.load` (a malformed request or
        polynomial), or :func:`~cloudtraj.planning.result.read_plan_files` (a missing or
        bad CSV) for a plan without a polynomial.
    """
    p = Path(path)
    meta = read_plan_json(p)
    if "trajectory" in meta:
        return PlanSource(meta, PlanResult.from_dict(meta, file=str(p)), None)
    meta, data = read_plan_files(p)
    return PlanSource(meta, None, data)
