"""Compiled (numba) evaluation of :func:`cloudtraj.trajectory.retime.retime`'s problem.

One call gives the objective, its gradient, the constraint values and their Jacobian for
the piecewise quintic Hermite trajectory (the numpy ``_Hermite.evaluate_numpy`` is its
reference in the tests). Layout as in :class:`cloudtraj.trajectory.retime._Hermite`.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.intp]


@nb.njit(cache=True, nogil=True)
def hermite_eval(
    z: Array, k: int, P: int, base: Array, varidx: IntArray, scale: Array, N: Array,
    G: Array, E: Array, inv_lim: Array, alpha: float, c: Array, jac: Array, grad: Array,
) -> tuple[float, float]:  # pragma: no cover - compiled  # fmt: skip
    """Fill ``c`` (3·K·n,), ``jac`` (3·K·n, nz) and ``grad`` (nz,); return (f, J).

    z (nz,): log interval durations, then the scaled free knot states. base, varidx,
    scale (K+1, n, 3): fixed states, variable index (-1 = fixed) and scale of every
    knot state. N (3, S, 6): derivatives 1-3 of the Hermite basis at the samples.
    G (6, 6): jerk Gram matrix. E (6,): powers of h in the Hermite data. inv_lim (3, n).
    Row (i, piece, joint) holds |q^(i+1)|/lim at the piece's sample of largest
    magnitude.
    """
    K = k * P
    n = base.shape[1]
    S = N.shape[1]
    jac[:, :] = 0.0
    grad[:] = 0.0
    x = np.empty(6)
    y = np.empty(6)
    gy = np.empty(6)
    hp = np.empty(6)
    vi = np.empty(6, dtype=np.intp)
    sc = np.empty(6)
    J = 0.0
    T_sum = 0.0
    for iv in range(k):
        T = np.exp(z[iv])
        T_sum += T
        grad[iv] += alpha * n * T
    for kk in range(K):
        iv = kk // P
        h = np.exp(z[iv]) / P
        for j in range(n):
            for l in range(6):
                knot = kk + (1 if l >= 3 else 0)
                comp = l % 3
                v = varidx[knot, j, comp]
                vi[l] = v
                sc[l] = scale[knot, j, comp]
                x[l] = z[v] * sc[l] if v >= 0 else base[knot, j, comp]
            for i in range(3):
                nu = i + 1
                for l in range(6):
                    hp[l] = h ** (E[l] - nu)
                best = -1.0
                arg = 0
                sval = 0.0
                for s in range(S):
                    val = 0.0
                    for l in range(6):
                        val += N[i, s, l] * hp[l] * x[l]
                    if abs(val) > best:
                        best = abs(val)
                        arg = s
                        sval = val
                row = (i * K + kk) * n + j
                il = inv_lim[i, j]
                c[row] = best * il
                sg = il if sval >= 0.0 else -il
                dh = 0.0
                for l in range(6):
                    nl = N[i, arg, l]
                    if vi[l] >= 0:
                        jac[row, vi[l]] = sg * nl * hp[l] * sc[l]
                    dh += nl * (E[l] - nu) * h ** (E[l] - nu - 1.0) * x[l]
                jac[row, iv] = sg * dh * h
            # Jerk integral of this piece and joint: h^-5 y^T G y, y = x h^E.
            for l in range(6):
                y[l] = x[l] * h ** E[l]
            yGy = 0.0
            for l in range(6):
                acc = 0.0
                for m in range(6):
                    acc += G[l, m] * y[m]
                gy[l] = acc
                yGy += y[l] * acc
            h5 = h**-5.0
            J += h5 * yGy
            dJdh = -5.0 * h**-6.0 * yGy
            for l in range(6):
                dJdh += 2.0 * h5 * gy[l] * E[l] * h ** (E[l] - 1.0) * x[l]
                if vi[l] >= 0:
                    grad[vi[l]] += (1.0 - alpha) * 2.0 * h5 * gy[l] * h ** E[l] * sc[l]
            grad[iv] += (1.0 - alpha) * dJdh * h
    f = alpha * n * T_sum + (1.0 - alpha) * J
    return f, J
