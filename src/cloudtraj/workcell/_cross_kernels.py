"""Compiled helper of :meth:`cloudtraj.workcell.multi.MultiCell.cross_sweeps`."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def cross_sweeps(T, K, sph, osph, pa, pb, infl, sweep, bound):  # pragma: no cover - compiled
    """Sweeps (N, P) and sphere lower bounds (N,) of robot-robot pairs along motions.

    T (N, B, 4, 4) poses, K samples per motion (N = M K, motions one after the other),
    sph (B, 4) body spheres (body frame), osph (O, 4) obstacle spheres (cell frame),
    pa, pb (P,) the pairs (pb < 0: obstacle -1 - pb), infl (P,) the pairs' inflation.
    """
    N, B = T.shape[0], T.shape[1]
    cen = np.empty((N, B, 3))
    for n in range(N):
        for k in range(B):
            for i in range(3):
                cen[n, k, i] = (
                    T[n, k, i, 0] * sph[k, 0]
                    + T[n, k, i, 1] * sph[k, 1]
                    + T[n, k, i, 2] * sph[k, 2]
                    + T[n, k, i, 3]
                )
    step = np.zeros((N, B))  # step[n]: from sample n to n + 1 of the same motion
    for n in range(N - 1):
        if (n + 1) % K == 0:
            continue
        for k in range(B):
            d = 0.0
            for i in range(3):
                d += (cen[n + 1, k, i] - cen[n, k, i]) ** 2
            f = 0.0
            for i in range(3):
                for j in range(3):
                    f += (T[n + 1, k, i, j] - T[n, k, i, j]) ** 2
            step[n, k] = math.sqrt(d) + sph[k, 3] * math.sqrt(f / 2.0)
    half = np.empty(B)
    for n in range(N):
        first = n % K == 0
        for k in range(B):
            h = step[n, k]
            if not first and step[n - 1, k] > h:
                h = step[n - 1, k]
            half[k] = 0.5 * h
        lo = np.inf
        for p in range(pa.shape[0]):
            a, b = pa[p], pb[p]
            d = 0.0
            if b >= 0:
                sw = half[a] + half[b]
                for i in range(3):
                    d += (cen[n, a, i] - cen[n, b, i]) ** 2
                gap = math.sqrt(d) - sph[a, 3] - sph[b, 3]
            else:
                o = -1 - b
                sw = half[a]
                for i in range(3):
                    d += (cen[n, a, i] - osph[o, i]) ** 2
                gap = math.sqrt(d) - sph[a, 3] - osph[o, 3]
            sweep[n, p] = sw
            v = gap - sw - infl[p]
            if v < lo:
                lo = v
        bound[n] = lo
