"""From a scan of the cell to a cell file: read, voxelize, remove the floor and the robot,
set the walls apart, cluster the rest into named objects, and write ``cell.yaml`` with one
cloud per object.

The library behind ``cloudtraj scan``: :func:`read_voxels` (every scan format, in chunks),
:func:`segment` (the steps, with :class:`ScanOptions`), :func:`write_scan_cell` (the cell
file, the object clouds and the preview page).
"""

from cloudtraj.scan.read import SCAN_SUFFIXES, VoxelGrid, read_voxels, scan_point_count
from cloudtraj.scan.segment import ScanObject, ScanOptions, Segmentation, renamed, segment

__all__ = [
    "SCAN_SUFFIXES",
    "ScanObject",
    "ScanOptions",
    "Segmentation",
    "VoxelGrid",
    "read_voxels",
    "renamed",
    "scan_point_count",
    "segment",
]
