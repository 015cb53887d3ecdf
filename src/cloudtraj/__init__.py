"""cloudtraj: offline trajectory planning for industrial robot workcells modelled as point clouds.

The public API is re-exported here and imported lazily, so that ``import cloudtraj``
(and ``cloudtraj --help``) stays fast.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS: dict[str, str] = {
    "Robot": "cloudtraj.robot.model",
    "PointCloud": "cloudtraj.geometry.pointcloud",
    "Workcell": "cloudtraj.workcell.cell",
    "MultiCell": "cloudtraj.workcell.multi",
    "load_cell": "cloudtraj.workcell.multi",
    "plan_cell": "cloudtraj.planning.multi",
    "Task": "cloudtraj.planning.multi",
    "CellPlan": "cloudtraj.planning.multi",
    "Status": "cloudtraj.status",
    "Quintic": "cloudtraj.trajectory.profiles",
    "TwoQuintics": "cloudtraj.trajectory.profiles",
    "SexticVia": "cloudtraj.trajectory.profiles",
    "QuinticBSpline": "cloudtraj.trajectory.bspline",
    "PiecewisePolynomial": "cloudtraj.trajectory.piecewise",
    "retime": "cloudtraj.trajectory.retime",
    "plan": "cloudtraj.planning.api",
    "PlanOptions": "cloudtraj.planning.request",
    "PlanRequest": "cloudtraj.planning.request",
    "PlanResult": "cloudtraj.planning.result",
    "plan_many": "cloudtraj.batch",
    "CloudtrajError": "cloudtraj.errors",
    "InputError": "cloudtraj.errors",
    "NoPlanError": "cloudtraj.errors",
    "UnreachableError": "cloudtraj.errors",
    "CollisionError": "cloudtraj.errors",
}

__all__ = [
    "CellPlan",
    "CloudtrajError",
    "CollisionError",
    "InputError",
    "MultiCell",
    "NoPlanError",
    "PiecewisePolynomial",
    "PlanOptions",
    "PlanRequest",
    "PlanResult",
    "PointCloud",
    "Quintic",
    "QuinticBSpline",
    "Robot",
    "SexticVia",
    "Status",
    "Task",
    "TwoQuintics",
    "UnreachableError",
    "Workcell",
    "load_cell",
    "plan",
    "plan_cell",
    "plan_many",
    "retime",
    "__version__",
]

if TYPE_CHECKING:  # pragma: no cover
    from cloudtraj.batch import plan_many
    from cloudtraj.errors import (
        CloudtrajError,
        CollisionError,
        InputError,
        NoPlanError,
        UnreachableError,
    )
    from cloudtraj.geometry.pointcloud import PointCloud
    from cloudtraj.planning.api import plan
    from cloudtraj.planning.multi import CellPlan, Task, plan_cell
    from cloudtraj.planning.request import PlanOptions, PlanRequest
    from cloudtraj.planning.result import PlanResult
    from cloudtraj.robot.model import Robot
    from cloudtraj.status import Status
    from cloudtraj.trajectory.bspline import QuinticBSpline
    from cloudtraj.trajectory.piecewise import PiecewisePolynomial
    from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics
    from cloudtraj.trajectory.retime import retime
    from cloudtraj.workcell.cell import Workcell
    from cloudtraj.workcell.multi import MultiCell, load_cell


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cloudtraj' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
