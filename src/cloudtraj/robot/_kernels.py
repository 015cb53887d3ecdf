"""Compiled (numba) kernels for the hot paths of the robot layer: FK and RNEA.

FK runs on a chain aligned to the base at q = 0
(:func:`cloudtraj.robot.kinematics.align_to_zero`) with principal joint axes. RNEA takes
the chain in a precomputed form (:func:`chain_terms`): for joint i,
``P_i Rot(axis_i, q) = A_i + sin(q) B_i + (1 - cos(q)) C_i`` (Rodrigues), with
``A = P``, ``B = P K`` and ``C = P K^2`` for the axis' skew matrix K. The numpy versions
in :mod:`cloudtraj.robot.kinematics` and :mod:`cloudtraj.robot.dynamics` are their
references in the tests.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def chain_terms(placements: Array, axes: Array) -> tuple[Array, Array, Array, Array]:
    """Rodrigues terms of each joint: A, B, C (n, 3, 3) and the placement offsets t (n, 3)."""
    n = placements.shape[0]
    A = np.ascontiguousarray(placements[:, :3, :3])
    B = np.empty((n, 3, 3))
    C = np.empty((n, 3, 3))
    for i in range(n):
        x, y, z = axes[i]
        K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        B[i] = A[i] @ K
        C[i] = A[i] @ K @ K
    return A, B, C, np.ascontiguousarray(placements[:, :3, 3])


@nb.njit(cache=True, fastmath=False, nogil=True)
def _step(R, p, A, B, C, t, s, omc, Rn, pn):  # pragma: no cover - compiled
    for r in range(3):
        acc = p[r]
        for k in range(3):
            acc += R[r, k] * t[k]
        pn[r] = acc
    for r in range(3):
        for c in range(3):
            acc = 0.0
            for k in range(3):
                acc += R[r, k] * (A[k, c] + s * B[k, c] + omc * C[k, c])
            Rn[r, c] = acc


# fdlibm's kernels of sin and cos on [-pi/4, pi/4] and its two-part pi/2 (Cody-Waite
# reduction): accurate to 1 ulp for the angles of a robot (|q| < 1e5 rad), and, unlike a
# call into libm, cheap enough that FK is no longer bound by its 12 transcendentals.
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_PIO2_1, _PIO2_1T = 1.57079632673412561417e00, 6.07710050650619224932e-11
_INVPIO2 = 6.36619772367581382433e-01


@nb.njit(cache=True, nogil=True)
def sincos(x, s, c):  # pragma: no cover - compiled
    """s, c = sin(x), cos(x) elementwise for C-contiguous arrays of one shape."""
    xf = x.ravel()
    sf = s.ravel()
    cf = c.ravel()
    for i in range(xf.size):
        v = xf[i]
        k = np.floor(v * _INVPIO2 + 0.5)
        r = (v - k * _PIO2_1) - k * _PIO2_1T
        z = r * r
        sp = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
        hz = 0.5 * z
        w = 1.0 - hz
        cp = w + (
            ((1.0 - w) - hz)
            + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
        )
        quad = int(k) & 3
        a = cp if quad & 1 else sp
        b = sp if quad & 1 else cp
        sf[i] = -a if quad & 2 else a
        cf[i] = -b if (quad + 1) & 2 else b


@nb.njit(cache=True, nogil=True, inline="always")
def _turn(R, ax, s, c):  # pragma: no cover - compiled
    """R <- R @ Rot(e_ax, angle) for a principal axis, in place (two columns change)."""
    i = (ax + 1) % 3
    j = (ax + 2) % 3
    for r in range(3):
        a = R[r, i]
        b = R[r, j]
        R[r, i] = a * c + b * s
        R[r, j] = b * c - a * s


@nb.njit(cache=True, nogil=True)
def fk_principal(t, ax, sg, flange, base, s, c, out, all_frames):  # pragma: no cover
    """FK of an aligned chain whose joint axes are +-e_x, +-e_y or +-e_z.

    t (n, 3) joint offsets; ax (n,) axis index; sg (n,) axis sign; s, c (N, n) sin, cos of q.
    out is (N, n + 2, 4, 4) when ``all_frames`` (base, links, flange), else (N, 1, 4, 4).
    """
    N, n = s.shape
    R = np.empty((3, 3))
    p = np.empty(3)
    for m in range(N):
        for r in range(3):
            p[r] = base[r, 3]
            for k in range(3):
                R[r, k] = base[r, k]
        f = 0
        if all_frames:
            for r in range(3):
                out[m, 0, r, 3] = p[r]
                for k in range(3):
                    out[m, 0, r, k] = R[r, k]
        for i in range(n):
            for r in range(3):
                p[r] += R[r, 0] * t[i, 0] + R[r, 1] * t[i, 1] + R[r, 2] * t[i, 2]
            _turn(R, ax[i], sg[i] * s[m, i], c[m, i])
            if all_frames:
                for r in range(3):
                    out[m, i + 1, r, 3] = p[r]
                    for k in range(3):
                        out[m, i + 1, r, k] = R[r, k]
        f = n + 1 if all_frames else 0
        for r in range(3):
            out[m, f, r, 3] = (
                p[r] + R[r, 0] * flange[0, 3] + R[r, 1] * flange[1, 3] + R[r, 2] * flange[2, 3]
            )
            for k in range(3):
                out[m, f, r, k] = (
                    R[r, 0] * flange[0, k] + R[r, 1] * flange[1, k] + R[r, 2] * flange[2, k]
                )
        for g in range(out.shape[1]):
            out[m, g, 3, 0] = 0.0
            out[m, g, 3, 1] = 0.0
            out[m, g, 3, 2] = 0.0
            out[m, g, 3, 3] = 1.0


@nb.njit(cache=True, nogil=True, inline="always")
def _cross(a, b, out):  # pragma: no cover - compiled
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@nb.njit(cache=True, nogil=True)
def rnea(A, B, C, t, axes, mass, com, inertia, gravity, q, qd, qdd, tau):  # pragma: no cover
    """Recursive Newton-Euler in link frames: (N, n) states -> tau (N, n), N m."""
    N, n = q.shape
    Rrel = np.empty((n, 3, 3))  # rotation of link i in link i-1
    w = np.zeros((n, 3))
    dw = np.zeros((n, 3))
    a = np.zeros((n, 3))
    F = np.zeros((n, 3))
    Nm = np.zeros((n, 3))
    eye = np.eye(3)
    zero = np.zeros(3)
    tmp = np.empty(3)
    tmp2 = np.empty(3)
    wp = np.empty(3)
    dwp = np.empty(3)
    ap = np.empty(3)
    f = np.empty(3)
    nn = np.empty(3)
    for m in range(N):
        for i in range(n):
            s = np.sin(q[m, i])
            omc = 1.0 - np.cos(q[m, i])
            _step(eye, zero, A[i], B[i], C[i], zero, s, omc, Rrel[i], tmp)
        # forward pass, in link frames
        for i in range(n):
            R = Rrel[i]
            if i == 0:
                for r in range(3):
                    wp[r] = 0.0
                    dwp[r] = 0.0
                    ap[r] = -gravity[r]
            else:
                for r in range(3):
                    wp[r] = w[i - 1, r]
                    dwp[r] = dw[i - 1, r]
                # acceleration of this origin, in the parent frame
                _cross(dw[i - 1], t[i], tmp)
                _cross(w[i - 1], t[i], tmp2)
                _cross(w[i - 1], tmp2, nn)
                for r in range(3):
                    ap[r] = a[i - 1, r] + tmp[r] + nn[r]
            # into this frame: x_i = R^T x_{i-1}
            for r in range(3):
                w_r = 0.0
                dw_r = 0.0
                a_r = 0.0
                for k in range(3):
                    w_r += R[k, r] * wp[k]
                    dw_r += R[k, r] * dwp[k]
                    a_r += R[k, r] * ap[k]
                w[i, r] = w_r
                dw[i, r] = dw_r
                a[i, r] = a_r
            if i == 0:
                pass
            # joint motion
            _cross(w[i], axes[i], tmp)
            for r in range(3):
                dw[i, r] += axes[i, r] * qdd[m, i] + tmp[r] * qd[m, i]
                w[i, r] += axes[i, r] * qd[m, i]
            # com acceleration and forces
            _cross(dw[i], com[i], tmp)
            _cross(w[i], com[i], tmp2)
            _cross(w[i], tmp2, nn)
            for r in range(3):
                F[i, r] = mass[i] * (a[i, r] + tmp[r] + nn[r])
            for r in range(3):
                acc1 = 0.0
                acc2 = 0.0
                for k in range(3):
                    acc1 += inertia[i, r, k] * dw[i, k]
                    acc2 += inertia[i, r, k] * w[i, k]
                tmp[r] = acc1
                tmp2[r] = acc2
            _cross(w[i], tmp2, nn)
            for r in range(3):
                Nm[i, r] = tmp[r] + nn[r]
        # backward pass
        for r in range(3):
            f[r] = 0.0
            nn[r] = 0.0
        for i in range(n - 1, -1, -1):
            if i < n - 1:
                # child force/moment (in child frame) into this frame, about this origin
                R = Rrel[i + 1]
                for r in range(3):
                    acc1 = 0.0
                    acc2 = 0.0
                    for k in range(3):
                        acc1 += R[r, k] * f[k]
                        acc2 += R[r, k] * nn[k]
                    tmp[r] = acc1
                    tmp2[r] = acc2
                _cross(t[i + 1], tmp, wp)
                for r in range(3):
                    f[r] = tmp[r]
                    nn[r] = tmp2[r] + wp[r]
            _cross(com[i], F[i], tmp)
            for r in range(3):
                nn[r] += Nm[i, r] + tmp[r]
                f[r] += F[i, r]
            tau[m, i] = nn[0] * axes[i, 0] + nn[1] * axes[i, 1] + nn[2] * axes[i, 2]
