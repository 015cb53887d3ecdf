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


# configurations per pass of fk_principal and rnea (measured against one at a time, rnea:
# 8 lanes 1.4x, 32 2.5x)
LANES = 32


@nb.njit(cache=True, nogil=True)
def fk_principal(t, ax, sg, flange, base, s, c, out, slot):  # pragma: no cover
    """FK of an aligned chain whose joint axes are +-e_x, +-e_y or +-e_z.

    t (n, 3) joint offsets; ax (n,) axis index; sg (n,) axis sign; s, c (N, n) sin, cos of q.
    Frame f (0 base, 1..n links, n + 1 flange) is written to ``out[:, slot[f]]`` when
    ``slot[f] >= 0``; out is (N, max(slot) + 1, 4, 4). LANES configurations at a time,
    as :func:`rnea`.
    """
    N, n = s.shape
    L = LANES
    R = np.empty((3, 3, L))
    p = np.empty((3, L))
    sl = np.empty(L)
    cl = np.empty(L)
    G = out.shape[1]
    for m0 in range(0, N, L):
        cnt = min(L, N - m0)
        for r in range(3):
            for l in range(L):
                p[r, l] = base[r, 3]
                for k in range(3):
                    R[r, k, l] = base[r, k]
        if slot[0] >= 0:
            _store_frames(R, p, out, m0, cnt, slot[0])
        for i in range(n):
            for r in range(3):
                for l in range(L):
                    p[r, l] += R[r, 0, l] * t[i, 0] + R[r, 1, l] * t[i, 1] + R[r, 2, l] * t[i, 2]
            for l in range(L):
                mm = m0 + min(l, cnt - 1)
                sl[l] = sg[i] * s[mm, i]
                cl[l] = c[mm, i]
            a_i = (ax[i] + 1) % 3
            a_j = (ax[i] + 2) % 3
            for r in range(3):
                for l in range(L):
                    a = R[r, a_i, l]
                    b = R[r, a_j, l]
                    R[r, a_i, l] = a * cl[l] + b * sl[l]
                    R[r, a_j, l] = b * cl[l] - a * sl[l]
            if slot[i + 1] >= 0:
                _store_frames(R, p, out, m0, cnt, slot[i + 1])
        g = slot[n + 1]
        if g >= 0:
            for l in range(cnt):
                m = m0 + l
                for r in range(3):
                    out[m, g, r, 3] = (
                        p[r, l]
                        + R[r, 0, l] * flange[0, 3]
                        + R[r, 1, l] * flange[1, 3]
                        + R[r, 2, l] * flange[2, 3]
                    )
                    for k in range(3):
                        out[m, g, r, k] = (
                            R[r, 0, l] * flange[0, k]
                            + R[r, 1, l] * flange[1, k]
                            + R[r, 2, l] * flange[2, k]
                        )
        for l in range(cnt):
            for g in range(G):
                out[m0 + l, g, 3, 0] = 0.0
                out[m0 + l, g, 3, 1] = 0.0
                out[m0 + l, g, 3, 2] = 0.0
                out[m0 + l, g, 3, 3] = 1.0


@nb.njit(cache=True, nogil=True, inline="always")
def _store_frames(R, p, out, m0, cnt, g):  # pragma: no cover - compiled
    for l in range(cnt):
        for r in range(3):
            out[m0 + l, g, r, 3] = p[r, l]
            for k in range(3):
                out[m0 + l, g, r, k] = R[r, k, l]


@nb.njit(cache=True, nogil=True, inline="always")
def _lane_cross(a, b, out):  # pragma: no cover - compiled
    """out = a x b for (3, LANES) lanes."""
    for l in range(LANES):
        out[0, l] = a[1, l] * b[2, l] - a[2, l] * b[1, l]
        out[1, l] = a[2, l] * b[0, l] - a[0, l] * b[2, l]
        out[2, l] = a[0, l] * b[1, l] - a[1, l] * b[0, l]


@nb.njit(cache=True, nogil=True, inline="always")
def _lane_cross_c(a, v, out):  # pragma: no cover - compiled
    """out = a x v for (3, LANES) lanes a and a constant (3,) vector v."""
    for l in range(LANES):
        out[0, l] = a[1, l] * v[2] - a[2, l] * v[1]
        out[1, l] = a[2, l] * v[0] - a[0, l] * v[2]
        out[2, l] = a[0, l] * v[1] - a[1, l] * v[0]


@nb.njit(cache=True, nogil=True, inline="always")
def _cross_c_lane(v, a, out):  # pragma: no cover - compiled
    """out = v x a for a constant (3,) vector v and (3, LANES) lanes a."""
    for l in range(LANES):
        out[0, l] = v[1] * a[2, l] - v[2] * a[1, l]
        out[1, l] = v[2] * a[0, l] - v[0] * a[2, l]
        out[2, l] = v[0] * a[1, l] - v[1] * a[0, l]


@nb.njit(cache=True, nogil=True)
def rnea(A, B, C, t, axes, mass, com, inertia, gravity, q, qd, qdd, tau):  # pragma: no cover
    """Recursive Newton-Euler in link frames: (N, n) states -> tau (N, n), N m.

    LANES configurations at a time: every quantity is a (..., LANES) array with the
    configurations innermost, so that the compiler keeps them in SIMD registers (each
    configuration's sums are still taken in the same order as one at a time)."""
    N, n = q.shape
    L = LANES
    sn = np.empty((n, L))
    cs = np.empty((n, L))
    qv = np.empty((n, L))
    qdv = np.empty((n, L))
    qddv = np.empty((n, L))
    R = np.empty((n, 3, 3, L))
    w = np.zeros((n, 3, L))
    dw = np.zeros((n, 3, L))
    a = np.zeros((n, 3, L))
    F = np.zeros((n, 3, L))
    Nm = np.zeros((n, 3, L))
    wp = np.empty((3, L))
    dwp = np.empty((3, L))
    ap = np.empty((3, L))
    tmp = np.empty((3, L))
    tmp2 = np.empty((3, L))
    nn = np.empty((3, L))
    f = np.empty((3, L))
    mom = np.empty((3, L))
    for m0 in range(0, N, L):
        cnt = min(L, N - m0)
        for i in range(n):
            for l in range(L):
                mm = m0 + min(l, cnt - 1)  # the last pass repeats its last configuration
                qv[i, l] = q[mm, i]
                qdv[i, l] = qd[mm, i]
                qddv[i, l] = qdd[mm, i]
        sincos(qv, sn, cs)
        for i in range(n):
            for r in range(3):
                for c in range(3):
                    for l in range(L):
                        R[i, r, c, l] = (
                            A[i, r, c] + sn[i, l] * B[i, r, c] + (1.0 - cs[i, l]) * C[i, r, c]
                        )
        # forward pass, in link frames
        for i in range(n):
            if i == 0:
                for r in range(3):
                    for l in range(L):
                        wp[r, l] = 0.0
                        dwp[r, l] = 0.0
                        ap[r, l] = -gravity[r]
            else:
                _lane_cross_c(dw[i - 1], t[i], tmp)
                _lane_cross_c(w[i - 1], t[i], tmp2)
                _lane_cross(w[i - 1], tmp2, nn)
                for r in range(3):
                    for l in range(L):
                        wp[r, l] = w[i - 1, r, l]
                        dwp[r, l] = dw[i - 1, r, l]
                        ap[r, l] = a[i - 1, r, l] + tmp[r, l] + nn[r, l]
            for r in range(3):
                for l in range(L):
                    w_r = 0.0
                    dw_r = 0.0
                    a_r = 0.0
                    for k in range(3):
                        w_r += R[i, k, r, l] * wp[k, l]
                        dw_r += R[i, k, r, l] * dwp[k, l]
                        a_r += R[i, k, r, l] * ap[k, l]
                    w[i, r, l] = w_r
                    dw[i, r, l] = dw_r
                    a[i, r, l] = a_r
            _lane_cross_c(w[i], axes[i], tmp)
            for r in range(3):
                for l in range(L):
                    dw[i, r, l] += axes[i, r] * qddv[i, l] + tmp[r, l] * qdv[i, l]
                    w[i, r, l] += axes[i, r] * qdv[i, l]
            _lane_cross_c(dw[i], com[i], tmp)
            _lane_cross_c(w[i], com[i], tmp2)
            _lane_cross(w[i], tmp2, nn)
            for r in range(3):
                for l in range(L):
                    F[i, r, l] = mass[i] * (a[i, r, l] + tmp[r, l] + nn[r, l])
            for r in range(3):
                for l in range(L):
                    acc1 = 0.0
                    acc2 = 0.0
                    for k in range(3):
                        acc1 += inertia[i, r, k] * dw[i, k, l]
                        acc2 += inertia[i, r, k] * w[i, k, l]
                    tmp[r, l] = acc1
                    tmp2[r, l] = acc2
            _lane_cross(w[i], tmp2, nn)
            for r in range(3):
                for l in range(L):
                    Nm[i, r, l] = tmp[r, l] + nn[r, l]
        # backward pass
        for r in range(3):
            for l in range(L):
                f[r, l] = 0.0
                mom[r, l] = 0.0
        for i in range(n - 1, -1, -1):
            if i < n - 1:
                for r in range(3):
                    for l in range(L):
                        acc1 = 0.0
                        acc2 = 0.0
                        for k in range(3):
                            acc1 += R[i + 1, r, k, l] * f[k, l]
                            acc2 += R[i + 1, r, k, l] * mom[k, l]
                        tmp[r, l] = acc1
                        tmp2[r, l] = acc2
                _cross_c_lane(t[i + 1], tmp, wp)
                for r in range(3):
                    for l in range(L):
                        f[r, l] = tmp[r, l]
                        mom[r, l] = tmp2[r, l] + wp[r, l]
            _cross_c_lane(com[i], F[i], tmp)
            for r in range(3):
                for l in range(L):
                    mom[r, l] += Nm[i, r, l] + tmp[r, l]
                    f[r, l] += F[i, r, l]
            for l in range(cnt):
                tau[m0 + l, i] = (
                    mom[0, l] * axes[i, 0] + mom[1, l] * axes[i, 1] + mom[2, l] * axes[i, 2]
                )


@nb.njit(cache=True, nogil=True)
def _rot_principal(t, ax, sg, flange, q, R):  # pragma: no cover - compiled
    """Flange rotation (3, 3) of one configuration of an aligned principal-axis chain."""
    for r in range(3):
        for k in range(3):
            R[r, k] = 1.0 if r == k else 0.0
    for i in range(q.shape[0]):
        _turn(R, ax[i], sg[i] * np.sin(q[i]), np.cos(q[i]))
    out = np.empty((3, 3))
    for r in range(3):
        for k in range(3):
            out[r, k] = R[r, 0] * flange[0, k] + R[r, 1] * flange[1, k] + R[r, 2] * flange[2, k]
    return out


@nb.njit(cache=True, nogil=True)
def opw_nearest(par, offsets, signs, t, ax, sg, flange, a6, lower, upper, T, qref, out_q, out_ok):
    """Analytic OPW IK, nearest valid solution to ``qref``, per target (compiled twin of
    ``Robot.ik`` + ``ik_nearest_batch``): the 8 branches, the joint-6 polish, every 2*pi copy
    of the joints whose span exceeds 2*pi, the bounds (1e-9 rad slack), the Euclidean nearest.

    par = (a1, a2, b, c1, c2, c3, c4); T (N, 4, 4); qref (N, 6) -> out_q (N, 6), out_ok (N,).
    """  # pragma: no cover - compiled
    a1, a2, b, c1, c2, c3, c4 = par[0], par[1], par[2], par[3], par[4], par[5], par[6]
    N = T.shape[0]
    tol = 1e-9
    k_2 = a2 * a2 + c3 * c3
    g = np.arctan2(a2, c3)
    Rtmp = np.empty((3, 3))
    qc = np.empty(6)
    best_q = np.empty(6)
    wide = np.empty(6, dtype=np.bool_)
    widx = np.empty(6, dtype=np.int64)
    nw = 0
    for j in range(6):
        wide[j] = (upper[j] - lower[j]) > 2 * np.pi + 1e-9
        if wide[j]:
            widx[nw] = j
            nw += 1
    qk = np.empty(6)
    E = np.empty((3, 3))
    for m in range(N):
        Rm = T[m]
        cx = Rm[0, 3] - c4 * Rm[0, 2]
        cy = Rm[1, 3] - c4 * Rm[1, 2]
        cz = Rm[2, 3] - c4 * Rm[2, 2]
        nx1 = np.sqrt(max(cx * cx + cy * cy - b * b, 0.0)) - a1
        s1_2 = nx1 * nx1 + (cz - c1) ** 2
        s2_2 = (nx1 + 2 * a1) ** 2 + (cz - c1) ** 2
        s1 = np.sqrt(s1_2)
        s2 = np.sqrt(s2_2)
        base = np.arctan2(cy, cx)
        off1 = np.arctan2(b, nx1 + a1)
        x_a1 = (s1_2 + c2 * c2 - k_2) / (2 * s1 * c2) if s1 > 0 else 2.0
        x_a2 = (s2_2 + c2 * c2 - k_2) / (2 * s2 * c2) if s2 > 0 else 2.0
        x_b1 = (s1_2 - c2 * c2 - k_2) / (2 * c2 * np.sqrt(k_2))
        x_b2 = (s2_2 - c2 * c2 - k_2) / (2 * c2 * np.sqrt(k_2))
        ok1 = abs(x_a1) <= 1 + tol and abs(x_b1) <= 1 + tol
        ok2 = abs(x_a2) <= 1 + tol and abs(x_b2) <= 1 + tol
        A1 = np.arccos(min(max(x_a1, -1.0), 1.0))
        A2 = np.arccos(min(max(x_a2, -1.0), 1.0))
        B1 = np.arccos(min(max(x_b1, -1.0), 1.0))
        B2 = np.arccos(min(max(x_b2, -1.0), 1.0))
        phi1 = np.arctan2(nx1, cz - c1)
        phi2 = np.arctan2(nx1 + 2 * a1, cz - c1)
        best_d = np.inf
        for br in range(4):
            if br < 2:
                t1 = base - off1
                t2 = -A1 + phi1 if br == 0 else A1 + phi1
                t3 = B1 - g if br == 0 else -B1 - g
                okk = ok1
            else:
                t1 = base + off1 - np.pi
                t2 = -A2 - phi2 if br == 2 else A2 - phi2
                t3 = B2 - g if br == 2 else -B2 - g
                okk = ok2
            if not okk:
                continue
            s1p, c1p = np.sin(t1), np.cos(t1)
            s23, c23 = np.sin(t2 + t3), np.cos(t2 + t3)
            ux, uy, uz = s23 * c1p, s23 * s1p, c23
            zx, zy, zz = Rm[0, 2], Rm[1, 2], Rm[2, 2]
            mm = zx * ux + zy * uy + zz * uz
            crx = zy * uz - zz * uy
            cry = zz * ux - zx * uz
            crz = zx * uy - zy * ux
            t5 = np.arctan2(np.sqrt(crx * crx + cry * cry + crz * crz), mm)
            t4 = np.arctan2(
                Rm[1, 2] * c1p - Rm[0, 2] * s1p,
                Rm[0, 2] * c23 * c1p + Rm[1, 2] * c23 * s1p - Rm[2, 2] * s23,
            )
            t6 = np.arctan2(
                Rm[0, 1] * s23 * c1p + Rm[1, 1] * s23 * s1p + Rm[2, 1] * c23,
                -Rm[0, 0] * s23 * c1p - Rm[1, 0] * s23 * s1p - Rm[2, 0] * c23,
            )
            for w in range(2):
                d46 = 0.0 if w == 0 else np.pi
                th = (t1, t2, t3, t4 + d46, t5 if w == 0 else -t5, t6 - d46)
                for j in range(6):
                    qc[j] = signs[j] * th[j] + offsets[j]
                # polish joint 6: remove the residual rotation about its axis
                F = _rot_principal(t, ax, sg, flange, qc, Rtmp)
                for r in range(3):
                    for k in range(3):
                        E[r, k] = F[0, r] * Rm[0, k] + F[1, r] * Rm[1, k] + F[2, r] * Rm[2, k]
                vx = 0.5 * (E[2, 1] - E[1, 2])
                vy = 0.5 * (E[0, 2] - E[2, 0])
                vz = 0.5 * (E[1, 0] - E[0, 1])
                qc[5] += np.arctan2(
                    vx * a6[0] + vy * a6[1] + vz * a6[2], 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
                )
                for j in range(6):  # wrap to [-pi, pi)
                    qc[j] = (qc[j] + np.pi) % (2 * np.pi) - np.pi
                # the joints with a span under 2*pi must be inside their bounds as they are
                inside = True
                for j in range(6):
                    if not wide[j] and (qc[j] < lower[j] - 1e-9 or qc[j] > upper[j] + 1e-9):
                        inside = False
                if not inside:
                    continue
                # every 2*pi copy of the wide joints: 3 ** n_wide candidates
                for c0 in range(3**nw):
                    code = c0
                    cand_ok = True
                    for j in range(6):
                        qk[j] = qc[j]
                    for w2 in range(nw):
                        j = widx[w2]
                        qk[j] = qc[j] + 2 * np.pi * (code % 3 - 1)
                        code //= 3
                        if qk[j] < lower[j] - 1e-9 or qk[j] > upper[j] + 1e-9:
                            cand_ok = False
                    if not cand_ok:
                        continue
                    dist = 0.0
                    for j in range(6):
                        dv = qk[j] - qref[m, j]
                        dist += dv * dv
                    if dist < best_d:
                        best_d = dist
                        for j in range(6):
                            best_q[j] = min(max(qk[j], lower[j]), upper[j])
        if best_d < np.inf:
            out_ok[m] = True
            for j in range(6):
                out_q[m, j] = best_q[j]
        else:
            out_ok[m] = False
            for j in range(6):
                out_q[m, j] = np.nan


@nb.njit(cache=True, nogil=True)
def opw_nearest_path(
    par, offsets, signs, t, ax, sg, flange, a6, lower, upper, T, qref, out_q, out_ok
):  # pragma: no cover - compiled
    """:func:`opw_nearest` along a path of targets: T (N, P, 4, 4), qref (N, 6) ->
    out_q (N, P, 6), out_ok (N, P). Target k's reference is the solution of the last
    reachable target before it (``qref`` for the first), so that the path keeps its branch.
    """
    N, P = T.shape[0], T.shape[1]
    Tk = np.empty((N, 4, 4))
    ref = qref.copy()
    qk = np.empty((N, 6))
    ok = np.empty(N, dtype=np.bool_)
    for k in range(P):
        for m in range(N):
            for r in range(4):
                for c in range(4):
                    Tk[m, r, c] = T[m, k, r, c]
        opw_nearest(par, offsets, signs, t, ax, sg, flange, a6, lower, upper, Tk, ref, qk, ok)
        for m in range(N):
            out_ok[m, k] = ok[m]
            for j in range(6):
                out_q[m, k, j] = qk[m, j]
                if ok[m]:
                    ref[m, j] = qk[m, j]
