"""Geometry layer: point clouds (:mod:`.pointcloud`) and batched collision (:mod:`.collision`).

Names are imported lazily so that ``import cloudtraj.geometry`` stays cheap (numba, scipy
and trimesh load on first use).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "PointCloud": "cloudtraj.geometry.pointcloud",
    "CollisionModel": "cloudtraj.geometry.collision",
    "CollisionReport": "cloudtraj.geometry.collision",
}

__all__ = ["CollisionModel", "CollisionReport", "PointCloud"]

if TYPE_CHECKING:  # pragma: no cover
    from cloudtraj.geometry.collision import CollisionModel, CollisionReport
    from cloudtraj.geometry.pointcloud import PointCloud


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'cloudtraj.geometry' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
