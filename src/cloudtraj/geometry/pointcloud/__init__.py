"""Point clouds: the value object, its file formats, and the sampling of primitives and meshes.

* :mod:`.cloud` — :class:`PointCloud`, the immutable (N, 3) set of points in metres;
* :mod:`.io` — the readers and writers (PLY, PCD, XYZ/TXT/CSV, NPY; STL/OBJ meshes);
* :mod:`.sampling` — box, cylinder, sphere and mesh samplers and their covering radii.
"""

from __future__ import annotations

from cloudtraj.geometry.pointcloud.cloud import MM_EXTENT_WARN_M, PointCloud
from cloudtraj.geometry.pointcloud.sampling import MAX_CLOUD_POINTS

__all__ = ["PointCloud", "MM_EXTENT_WARN_M", "MAX_CLOUD_POINTS"]
