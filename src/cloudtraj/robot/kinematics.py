"""Batched forward kinematics of a serial chain, and the 2*pi copies of IK solutions.

A serial chain is stored the way URDF and pinocchio store it: joint ``i`` sits at a
fixed placement ``P[i]`` (4, 4) in the frame of joint ``i - 1`` and turns about the
unit ``axis[i]`` (3,) of its own frame; the flange sits at ``flange`` (4, 4) in the
last joint's frame. A standard DH table converts to this form exactly
(:func:`chain_from_dh`), so one FK, one Jacobian-free RNEA and one pinocchio model
serve both kinds of robot file.

The closed-form inverse kinematics of ortho-parallel arms lives in :mod:`cloudtraj.robot.opw`
(its names are re-exported here for the import paths of earlier versions).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cloudtraj.robot.opw import OPWParameters, opw_from_chain, opw_ik

__all__ = [
    "OPWParameters",
    "align_to_zero",
    "chain_from_dh",
    "dh_matrix",
    "expand_turns",
    "forward_chain",
    "opw_from_chain",
    "opw_ik",
    "wrap_pi",
]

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
