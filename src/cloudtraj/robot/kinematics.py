"""Batched forward kinematics and analytic OPW inverse kinematics.

A serial chain is stored the way URDF and pinocchio store it: joint ``i`` sits at a
fixed placement ``P[i]`` (4, 4) in the frame of joint ``i - 1`` and turns about the
unit ``axis[i]`` (3,) of its own frame; the flange sits at ``flange`` (4, 4) in the
last joint's frame. A standard DH table converts to this form exactly
(:func:`chain_from_dh`), so one FK, one Jacobian-free RNEA and one pinocchio model
serve both kinds of robot file.

The inverse kinematics is the closed form of Brandstötter, Angerer and Hofbaur,
"An analytical solution of the inverse kinematics problem of industrial serial
manipulators with an ortho-parallel basis and a spherical wrist" (2014), vectorized
over targets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import InputError

Array = NDArray[np.float64]


def _rot_axis(axis: Array, q: Array) -> Array:
    """Rotation matrices about a fixed unit axis (3,) for angles q (...,): (..., 3, 3)."""
    x, y, z = axis
    c = np.cos(q)
    s = np.sin(q)
    v = 1.0 - c
    R = np.empty(q.shape + (3, 3))
    R[..., 0, 0] = c + x * x * v
    R[..., 0, 1] = x * y * v - z * s
    R[..., 0, 2] = x * z * v + y * s
    R[..., 1, 0] = y * x * v + z * s
    R[..., 1, 1] = c + y * y * v
    R[..., 1, 2] = y * z * v - x * s
    R[..., 2, 0] = z * x * v - y * s
    R[..., 2, 1] = z * y * v + x * s
    R[..., 2, 2] = c + z * z * v
    return R


def dh_matrix(theta: float, d: float, a: float, alpha: float) -> Array:
    """Standard (distal) DH transform Rz(theta) Tz(d) Tx(a) Rx(alpha), (4, 4)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def chain_from_dh(
    d: Array, a: Array, alpha: Array, theta_offset: Array, sign: Array
) -> tuple[Array, Array, Array]:
    """Convert a standard DH table to fixed placements and joint axes.

    Joint ``i`` turns by ``theta_i = sign_i * q_i + theta_offset_i`` about the z axis of
    DH frame ``i - 1``. Its placement holds the previous row's ``Tz(d) Tx(a) Rx(alpha)``
    and its own ``Rz(theta_offset)``; the axis is ``sign_i * z``.

    Parameters
    ----------
    d, a : (n,) float, m
    alpha, theta_offset : (n,) float, rad
    sign : (n,) float, +1 or -1

    Returns
    -------
    placements : (n, 4, 4) float
    axes : (n, 3) float
    flange : (4, 4) float
        The last row's ``Tz(d) Tx(a) Rx(alpha)``: DH frame n in the last joint frame.
    """
    n = len(d)
    placements = np.empty((n, 4, 4))
    axes = np.zeros((n, 3))
    prev = np.eye(4)
    for i in range(n):
        placements[i] = prev @ dh_matrix(theta_offset[i], 0.0, 0.0, 0.0)
        axes[i, 2] = sign[i]
        prev = dh_matrix(0.0, d[i], a[i], alpha[i])
    return placements, axes, prev


def align_to_zero(placements: Array, axes: Array, flange: Array) -> tuple[Array, Array, Array]:
    """Re-express a chain so that every joint frame is aligned with the base at q = 0.

    The joint positions and the flange frame do not change; each link frame is turned by a
    constant rotation, the placements become pure translations and the axes are the joint
    axes in the base frame at q = 0 (for an industrial arm, +-x, +-y or +-z). Link geometry
    and inertia are then given "as seen with the robot at q = 0", and the FK kernel can use
    rotations about principal axes.

    Returns
    -------
    placements : (n, 4, 4) float, axes : (n, 3) float, flange : (4, 4) float
    """
    n = placements.shape[0]
    zero = forward_chain(placements, axes, flange, np.zeros(n))
    origins = zero[1 : n + 1, :3, 3]
    newP = np.tile(np.eye(4), (n, 1, 1))
    newP[:, :3, 3] = np.diff(np.vstack([np.zeros(3), origins]), axis=0)
    newA = np.einsum("nij,nj->ni", zero[1 : n + 1, :3, :3], axes)
    snapped = np.round(newA)
    principal = (np.abs(newA - snapped).max(axis=1) < 1e-12) & (np.abs(snapped).sum(axis=1) == 1)
    newA[principal] = snapped[principal]
    Z = zero[1 : n + 1, :3, :3]
    newF = np.eye(4)
    newF[:3, :3] = Z[-1] @ flange[:3, :3]
    newF[:3, 3] = Z[-1] @ flange[:3, 3]
    return newP, newA, newF


def forward_chain(
    placements: Array, axes: Array, flange: Array, q: Array, base: Array | None = None
) -> Array:
    """Frames of every joint and of the flange, batched.

    Parameters
    ----------
    placements : (n, 4, 4) float
    axes : (n, 3) float
    flange : (4, 4) float
    q : (..., n) float, rad
    base : (4, 4) float, optional
        Pose of the robot base in the world; identity if omitted.

    Returns
    -------
    frames : (..., n + 2, 4, 4) float, m
        Index 0 is the base, 1..n the joint (link) frames, n + 1 the flange.
    """
    batch = q.shape[:-1]
    n = placements.shape[0]
    out = np.empty(batch + (n + 2, 4, 4))
    out[..., :, 3, :] = (0.0, 0.0, 0.0, 1.0)
    R = np.broadcast_to(np.eye(3) if base is None else base[:3, :3], batch + (3, 3))
    p = np.broadcast_to(np.zeros(3) if base is None else base[:3, 3], batch + (3,))
    out[..., 0, :3, :3] = R
    out[..., 0, :3, 3] = p
    for i in range(n):
        Pr = placements[i, :3, :3]
        p = p + R @ placements[i, :3, 3]
        R = (R @ Pr) @ _rot_axis(axes[i], q[..., i])
        out[..., i + 1, :3, :3] = R
        out[..., i + 1, :3, 3] = p
    out[..., n + 1, :3, 3] = p + R @ flange[:3, 3]
    out[..., n + 1, :3, :3] = R @ flange[:3, :3]
    return out


@dataclass(frozen=True, kw_only=True)
class OPWParameters:
    """Geometry of an ortho-parallel 6R arm with a spherical wrist (Brandstötter 2014).

    Lengths in m. ``offsets`` (rad) and ``signs`` map the OPW joint angles ``theta`` to the
    robot's own joint angles: ``q = sign * theta + offset``. The flange frame is the OPW
    end-effector frame: at the OPW zero pose (both arms vertical) it is aligned with the base.
    """

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    offsets: tuple[float, ...] = (0.0,) * 6
    signs: tuple[float, ...] = (1.0,) * 6


def opw_ik(par: OPWParameters, T: Array) -> tuple[Array, NDArray[np.bool_]]:
    """All 8 OPW solutions for flange poses, batched.

    Parameters
    ----------
    par : OPWParameters
    T : (..., 4, 4) float
        Flange poses in the robot base frame, m.

    Returns
    -------
    q : (..., 8, 6) float, rad
        Joint angles in the robot's convention (offsets and signs applied), not yet
        wrapped or bounded. Rows of unreachable arm branches hold NaN.
    ok : (..., 8) bool
        Whether each branch exists (the wrist centre is within the arm's reach).
    """
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    C = p - par.c4 * R[..., :, 2]
    cx, cy, cz = C[..., 0], C[..., 1], C[..., 2]
    a1, a2, b, c1, c2, c3 = par.a1, par.a2, par.b, par.c1, par.c2, par.c3
    nx1 = np.sqrt(np.maximum(cx * cx + cy * cy - b * b, 0.0)) - a1
    s1_2 = nx1**2 + (cz - c1) ** 2
    s2_2 = (nx1 + 2 * a1) ** 2 + (cz - c1) ** 2
    k_2 = a2 * a2 + c3 * c3
    s1 = np.sqrt(s1_2)
    s2 = np.sqrt(s2_2)
    tol = 1e-9

    def _acos(x: Array) -> tuple[Array, NDArray[np.bool_]]:
        ok = np.abs(x) <= 1.0 + tol
        return np.arccos(np.clip(x, -1.0, 1.0)), ok

    base = np.arctan2(cy, cx)
    off1 = np.arctan2(b, nx1 + a1)
    t1_i = base - off1
    t1_ii = base + off1 - np.pi
    with np.errstate(divide="ignore", invalid="ignore"):
        A1, ok1 = _acos((s1_2 + c2 * c2 - k_2) / (2 * s1 * c2))
        A2, ok2 = _acos((s2_2 + c2 * c2 - k_2) / (2 * s2 * c2))
        B1, okb1 = _acos((s1_2 - c2 * c2 - k_2) / (2 * c2 * np.sqrt(k_2)))
        B2, okb2 = _acos((s2_2 - c2 * c2 - k_2) / (2 * c2 * np.sqrt(k_2)))
    phi1 = np.arctan2(nx1, cz - c1)
    phi2 = np.arctan2(nx1 + 2 * a1, cz - c1)
    g = np.arctan2(a2, c3)
    t1 = np.stack([t1_i, t1_i, t1_ii, t1_ii], axis=-1)
    t2 = np.stack([-A1 + phi1, A1 + phi1, -A2 - phi2, A2 - phi2], axis=-1)
    t3 = np.stack([B1 - g, -B1 - g, B2 - g, -B2 - g], axis=-1)
    arm_ok = np.stack([ok1 & okb1, ok1 & okb1, ok2 & okb2, ok2 & okb2], axis=-1)

    s1p, c1p = np.sin(t1), np.cos(t1)
    s23, c23 = np.sin(t2 + t3), np.cos(t2 + t3)
    r = R[..., None, :, :]  # (..., 1, 3, 3) broadcast over the 4 arm branches
    u = np.stack([s23 * c1p, s23 * s1p, c23], axis=-1)  # wrist axis at theta4..6 = 0
    ze = R[..., None, :, 2]
    m = np.sum(ze * u, axis=-1)
    # |z x u| rather than sqrt(1 - m^2): exact near the wrist singularity theta5 ~ 0.
    t5 = np.arctan2(np.linalg.norm(np.cross(ze, u), axis=-1), m)
    t4 = np.arctan2(
        r[..., 1, 2] * c1p - r[..., 0, 2] * s1p,
        r[..., 0, 2] * c23 * c1p + r[..., 1, 2] * c23 * s1p - r[..., 2, 2] * s23,
    )
    t6 = np.arctan2(
        r[..., 0, 1] * s23 * c1p + r[..., 1, 1] * s23 * s1p + r[..., 2, 1] * c23,
        -r[..., 0, 0] * s23 * c1p - r[..., 1, 0] * s23 * s1p - r[..., 2, 0] * c23,
    )
    # The second wrist solution: theta4 + pi, -theta5, theta6 - pi.
    theta = np.empty(t1.shape[:-1] + (8, 6))
    for k, (sgn5, d46) in enumerate(((1.0, 0.0), (-1.0, np.pi))):
        sl = slice(k, 8, 2)
        theta[..., sl, 0] = t1
        theta[..., sl, 1] = t2
        theta[..., sl, 2] = t3
        theta[..., sl, 3] = t4 + d46
        theta[..., sl, 4] = sgn5 * t5
        theta[..., sl, 5] = t6 - d46
    ok = np.repeat(arm_ok, 2, axis=-1)
    sign = np.asarray(par.signs)
    offset = np.asarray(par.offsets)
    q = sign * theta + offset
    q = np.where(ok[..., None], q, np.nan)
    return q, ok


def wrap_pi(x: Array) -> Array:
    """Wrap angles to [-pi, pi)."""
    return (x + np.pi) % (2 * np.pi) - np.pi


def expand_turns(
    q: Array, ok: NDArray[np.bool_], lower: Array, upper: Array
) -> tuple[Array, NDArray[np.bool_]]:
    """Every 2*pi copy of each solution's joints that fits the position bounds.

    Parameters
    ----------
    q : (..., K, n) float, rad
    ok : (..., K) bool
    lower, upper : (n,) float, rad

    Returns
    -------
    q : (..., K * 3**n_wide, n) float
        Joints whose span exceeds 2*pi (joints 4 and 6 on the IRB 6640) are tried at
        their wrapped value and at +-2*pi; the others at their wrapped value only.
    valid : (..., K * 3**n_wide) bool
        The copy exists and lies within the bounds (with 1e-9 rad of slack).
    """
    base = wrap_pi(q)
    wide = np.flatnonzero((upper - lower) > 2 * np.pi + 1e-9)
    cands = [base]
    valids = [ok]
    for j in wide:
        new_c, new_v = [], []
        for c, v in zip(cands, valids, strict=True):
            for k in (-1.0, 0.0, 1.0):
                cc = c.copy()
                cc[..., j] += 2 * np.pi * k
                new_c.append(cc)
                new_v.append(v)
        cands, valids = new_c, new_v
    qs = np.concatenate(cands, axis=-2)
    vs = np.concatenate(valids, axis=-1)
    with np.errstate(invalid="ignore"):
        inside = np.all((qs >= lower - 1e-9) & (qs <= upper + 1e-9), axis=-1)
    vs = vs & inside
    qs = np.clip(qs, lower, upper)
    return qs, vs


def check_q(q: object, n: int, name: str = "q") -> Array:
    """Validate a joint array of shape (..., n) and return it as float64."""
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array of shape (..., {n})") from exc
    if arr.ndim == 0 or arr.shape[-1] != n:
        raise InputError(f"{name} must have shape (..., {n}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} contains NaN or inf")
    return arr


def opw_from_chain(placements: Array, axes: Array, flange: Array) -> OPWParameters | None:
    """OPW parameters of an aligned chain (see :func:`align_to_zero`), when it is one.

    Recognises the common industrial layout (ABB, KUKA-like with sign changes): axis 1 along
    +-z, axes 2, 3 and 5 along +-y, axes 4 and 6 along +-x at q = 0, with axes 4-6 meeting
    in one point (a spherical wrist), the flange on axis 6 and its z axis along axis 6.
    The zero pose is taken as ABB's (upper arm horizontal), so joint 3 gets an OPW offset of
    -pi/2. Returns None when the chain does not fit; callers should verify by a round trip.
    """
    if placements.shape[0] != 6:
        return None
    want = ("z", "y", "y", "x", "y", "x")
    signs = []
    for a, w in zip(axes, want, strict=True):
        k = "xyz".index(w)
        if abs(abs(a[k]) - 1.0) > 1e-9 or np.abs(np.delete(a, k)).max() > 1e-9:
            return None
        signs.append(float(np.sign(a[k])))
    p = np.cumsum(placements[:, :3, 3], axis=0)  # joint origins at q = 0
    p6 = p[5] + flange[:3, 3]
    # joint 4 and 6 axes are lines along x; the wrist centre is joint 5's origin
    wc = p[4]
    if abs(p[3, 1] - wc[1]) > 1e-9 or abs(p[3, 2] - wc[2]) > 1e-9:
        return None
    if abs(p6[1] - wc[1]) > 1e-9 or abs(p6[2] - wc[2]) > 1e-9 or abs(p[5, 1] - wc[1]) > 1e-9:
        return None
    if np.abs(flange[:3, 2] - np.array([1.0, 0.0, 0.0])).max() > 1e-9:
        return None
    a1 = float(p[1, 0] - p[0, 0])
    b = float(p[1, 1] - p[0, 1])
    if abs(wc[1] - p[1, 1]) > 1e-9 or abs(p[2, 1] - p[1, 1]) > 1e-9:
        return None
    c1 = float(p[1, 2])
    if abs(p[2, 0] - p[1, 0]) > 1e-9:
        return None
    c2 = float(p[2, 2] - p[1, 2])
    c3 = float(wc[0] - p[2, 0])
    a2 = float(-(wc[2] - p[2, 2]))
    c4 = float(p6[0] - wc[0])
    off = (0.0, 0.0, -np.pi / 2 * signs[2], 0.0, 0.0, 0.0)
    return OPWParameters(
        a1=a1, a2=a2, b=b, c1=c1, c2=c2, c3=c3, c4=c4, offsets=off, signs=tuple(signs)
    )
