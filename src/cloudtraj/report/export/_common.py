"""Validation shared by the exporters, and resampling of a sampled trajectory."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cloudtraj.errors import InputError

FloatArray = NDArray[np.float64]
PathLike = str | os.PathLike[str]

#: Longest identifier RAPID accepts.
RAPID_MAX_IDENT = 32
_RAPID_IDENT = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


def _vector(value: Any, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape (K,)") from exc
    if arr.ndim != 1:
        raise InputError(f"{name} must have shape (K,), got {arr.shape}")
    return arr


def _matrix(value: Any, name: str, k: int, n: int | None) -> FloatArray:
    want = f"({k}, {'n' if n is None else n})"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape {want}") from exc
    if arr.ndim != 2 or arr.shape[0] != k or (n is not None and arr.shape[1] != n):
        raise InputError(f"{name} must have shape {want} (K from t), got {arr.shape}")
    if arr.shape[1] == 0:
        raise InputError(f"{name} must have at least one joint column, got {arr.shape}")
    return arr


def _finite(arr: FloatArray, name: str) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"[{idx[0]}]" if len(idx) == 1 else f"[{idx[0]}, {idx[1]}]"
        raise InputError(f"{name} contains NaN or inf at {name}{where}")


def _check_tq(
    t: Any,
    q: Any,
    blocks: Sequence[tuple[str, Any]] = (),
    *,
    n: int | None = None,
    min_points: int = 1,
) -> tuple[FloatArray, FloatArray, list[FloatArray | None]]:
    """Validate ``t`` (K,) strictly increasing, ``q`` (K, n) and optional (K, n) blocks."""
    tt = _vector(t, "t")
    if tt.shape[0] < min_points:
        raise InputError(f"t needs at least {min_points} sample(s), got {tt.shape[0]}")
    _finite(tt, "t")
    steps = np.diff(tt)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise InputError(
            f"t must be strictly increasing: t[{k}] = {float(tt[k])!r} <= "
            f"t[{k - 1}] = {float(tt[k - 1])!r}"
        )
    qq = _matrix(q, "q", tt.shape[0], n)
    _finite(qq, "q")
    out: list[FloatArray | None] = []
    for name, value in blocks:
        if value is None:
            out.append(None)
            continue
        arr = _matrix(value, name, tt.shape[0], qq.shape[1])
        _finite(arr, name)
        out.append(arr)
    return tt, qq, out


def _joint_names(value: Any, n: int, *, required: bool) -> list[str] | None:
    if value is None:
        if required:
            raise InputError(f"joint_names is required ({n} names)")
        return None
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise InputError(f"joint_names must be a list of {n} str", value=value)
    names = list(value)
    if len(names) != n or not all(isinstance(x, str) and x for x in names):
        raise InputError(f"joint_names must hold {n} non-empty str (one per joint)", value=value)
    if len(set(names)) != n:
        raise InputError("joint_names must be unique", value=value)
    bad = [x for x in names if any(c in x for c in ",\n\r")]
    if bad:
        raise InputError("joint names must not contain ',' or line breaks", value=bad[0])
    return names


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

    tt, qq, (vd, vdd) = _check_tq(t, q, [("qd", qd), ("qdd", qdd)], min_points=2)
    if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
        raise InputError("dt must be a positive number of seconds", value=dt)
    m = int(np.ceil((tt[-1] - tt[0]) / dt - 1e-9))
    tn = np.minimum(tt[0] + dt * np.arange(m + 1), tt[-1])
    tn[-1] = tt[-1]
    if vd is not None and vdd is not None:
        out = np.empty((tn.shape[0], qq.shape[1]))
        for j in range(qq.shape[1]):
            y = np.stack([qq[:, j], vd[:, j], vdd[:, j]], axis=1)
            out[:, j] = BPoly.from_derivatives(tt, y)(tn)
        return tn, out
    k = 5 if tt.shape[0] >= 6 else min(3, tt.shape[0] - 1)
    return tn, np.asarray(make_interp_spline(tt, qq, k=k)(tn), dtype=np.float64)
