"""Compiled (numba) kernel of the mesh sampler: greedy thinning on a voxel grid."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["greedy_thin_kernel"]


@numba.njit(cache=True)
def greedy_thin_kernel(
    pts: NDArray[np.float64],
    order: NDArray[np.int64],
    cell: NDArray[np.int64],
    ukeys: NDArray[np.int64],
    radius: float,
    dims: NDArray[np.int64],
) -> NDArray[np.bool_]:  # pragma: no cover - compiled
    n = pts.shape[0]
    nk = ukeys.shape[0]
    # kept points per cell as linked lists
    head = np.full(nk, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    kept = np.zeros(n, np.bool_)
    r2 = radius * radius
    for i in range(n):
        ix, iy, iz = cell[i, 0], cell[i, 1], cell[i, 2]
        ok = True
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    jx, jy, jz = ix + dx, iy + dy, iz + dz
                    if jx < 0 or jy < 0 or jz < 0 or jx >= dims[0] or jy >= dims[1]:
                        continue
                    if jz >= dims[2]:
                        continue
                    key = (jx * dims[1] + jy) * dims[2] + jz
                    pos = np.searchsorted(ukeys, key)
                    if pos >= nk or ukeys[pos] != key:
                        continue
                    j = head[pos]
                    while j >= 0:
                        d0 = pts[i, 0] - pts[j, 0]
                        d1 = pts[i, 1] - pts[j, 1]
                        d2 = pts[i, 2] - pts[j, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 < r2:
                            ok = False
                            break
                        j = nxt[j]
                    if not ok:
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            kept[i] = True
            pos = order[i]
            nxt[i] = head[pos]
            head[pos] = i
    return kept
