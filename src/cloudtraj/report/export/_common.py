"""Validation shared by the exporters, and resampling of a sampled trajectory."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cloudtraj._joint_csv import FloatArray, PathLike, check_tq
from cloudtraj.errors import InputError

__all__ = ["FloatArray", "PathLike", "RAPID_MAX_IDENT", "resample", "step_grid"]

#: Longest identifier RAPID accepts.
RAPID_MAX_IDENT = 32
_RAPID_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def _rapid_ident(value: Any, name: str) -> str:
    if (
        not isinstance(value, str)
        or len(value) > RAPID_MAX_IDENT
        or not _RAPID_IDENT.fullmatch(value)
    ):
        raise InputError(
            "must be a RAPID identifier: a letter then letters, digits or '_', "
            f"at most {RAPID_MAX_IDENT} characters",
            field=name,
            value=value,
        )
    return value


def step_grid(t0: float, t1: float, dt: float) -> FloatArray:
    """Times (M,) s from ``t0`` at step ``dt`` (s), the last one at ``t1`` exactly
    (``M = ceil((t1 - t0) / dt) + 1``, the last step shorter when it does not divide)."""
    m = int(np.ceil((t1 - t0) / dt - 1e-9))
    tn = np.minimum(t0 + dt * np.arange(m + 1), t1)
    tn[-1] = t1
    return tn


def resample(
    t: ArrayLike,
    q: ArrayLike,
    qd: ArrayLike | None = None,
    qdd: ArrayLike | None = None,
    *,
    dt: float = 0.001,
) -> tuple[FloatArray, FloatArray]:
    """Resample a sampled joint trajectory at a finer step.

    With ``qd`` and ``qdd``, each interval is the quintic Hermite polynomial that matches
    q, q' and q'' at both ends (``scipy.interpolate.BPoly.from_derivatives``): exact for a
    piecewise quintic sampled at its knots, and within O(h⁶) otherwise. Without them, an
    interpolating quintic spline (cubic for fewer than 6 samples).

    Parameters
    ----------
    t : (K,) float, s
        Strictly increasing, K >= 2.
    q : (K, n) float, rad
    qd : (K, n) float, rad/s, optional
    qdd : (K, n) float, rad/s², optional
    dt : float, s
        New step; the last sample is ``t[-1]`` exactly.

    Returns
    -------
    t : (M,) float, s
    q : (M, n) float, rad
    """
    from scipy.interpolate import BPoly, make_interp_spline

    tt, qq, (vd, vdd) = check_tq(t, q, [("qd", qd), ("qdd", qdd)], min_points=2)
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise InputError("dt must be a positive number of seconds", value=dt)
    tn = step_grid(float(tt[0]), float(tt[-1]), dt)
    if vd is not None and vdd is not None:
        out = np.empty((tn.shape[0], qq.shape[1]))
        for j in range(qq.shape[1]):
            y = np.stack([qq[:, j], vd[:, j], vdd[:, j]], axis=1)
            out[:, j] = BPoly.from_derivatives(tt, y)(tn)
        return tn, out
    k = 5 if tt.shape[0] >= 6 else min(3, tt.shape[0] - 1)
    return tn, np.asarray(make_interp_spline(tt, qq, k=k)(tn), dtype=np.float64)
