"""Ortho-parallel arms with a spherical wrist (OPW): parameters, closed-form IK, detection.

:class:`OPWParameters` is the one type of the OPW geometry: the ``kinematics.opw`` block of a
robot file validates into it (:mod:`cloudtraj.robot.schema`), :func:`opw_from_chain`
recognises it in a chain, and :func:`opw_ik` solves with it.

The inverse kinematics is the closed form of Brandstötter, Angerer and Hofbaur,
"An analytical solution of the inverse kinematics problem of industrial serial
manipulators with an ortho-parallel basis and a spherical wrist" (2014), vectorized
over targets.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pydantic import ConfigDict, model_validator
from pydantic.dataclasses import dataclass

from cloudtraj._fields import AngleRad, Coord, Unit

if TYPE_CHECKING:  # pragma: no cover
    from cloudtraj.robot.model import Robot

__all__ = ["OPWParameters", "opw_ik", "opw_from_chain", "detect_opw"]

Array = NDArray[np.float64]
log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True, config=ConfigDict(extra="forbid"))
class OPWParameters:
    """Geometry of an ortho-parallel 6R arm with a spherical wrist (Brandstötter 2014).

    A frozen dataclass validated on construction by pydantic (the bounds of
    :mod:`cloudtraj._fields`), so that the ``kinematics.opw`` block of a robot file and a
    detected chain give the same type.

    Attributes
    ----------
    a1, a2, b, c1, c2, c3, c4 : float, m
        The seven lengths of the OPW model.
    offsets : (6,) tuple of float, rad
    signs : (6,) tuple of float, +1 or -1
        Map the OPW joint angles ``theta`` to the robot's own joint angles:
        ``q = sign * theta + offset``. The flange frame is the OPW end-effector frame: at
        the OPW zero pose (both arms vertical) it is aligned with the base.
    """

    a1: Coord
    a2: Coord
    b: Coord
    c1: Coord
    c2: Coord
    c3: Coord
    c4: Coord
    offsets: tuple[AngleRad, ...] = (0.0,) * 6
    signs: tuple[Unit, ...] = (1.0,) * 6

    @model_validator(mode="after")
    def _signs(self) -> OPWParameters:
        if len(self.offsets) != 6 or len(self.signs) != 6:
            raise ValueError("OPW 'offsets' and 'signs' need 6 entries each")
        if any(s not in (1.0, -1.0) for s in self.signs):
            raise ValueError("OPW 'signs' entries must be +1 or -1")
        return self

    @property
    def lengths(self) -> Array:
        """(7,) float, m: ``a1, a2, b, c1, c2, c3, c4`` (the compiled IK's table)."""
        return np.array([self.a1, self.a2, self.b, self.c1, self.c2, self.c3, self.c4])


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
    q: Array = sign * theta + offset
    q = np.where(ok[..., None], q, np.nan)
    return q, ok


def opw_from_chain(placements: Array, axes: Array, flange: Array) -> OPWParameters | None:
    """OPW parameters of an aligned chain, when it is one; None when it is not.

    The chain is aligned (:func:`cloudtraj.robot.kinematics.align_to_zero`). Recognises the
    common industrial layout (ABB, KUKA-like with sign changes): axis 1 along +-z, axes 2,
    3 and 5 along +-y, axes 4 and 6 along +-x at q = 0, with axes 4-6 meeting in one point
    (a spherical wrist), the flange on axis 6 and its z axis along axis 6. The zero pose is
    taken as ABB's (upper arm horizontal), so joint 3 gets an OPW offset of -pi/2. None is
    an answer here (the chain is not of this layout), not a failure; :func:`detect_opw`
    verifies a match by a round trip.

    Parameters
    ----------
    placements : (n, 4, 4) float, axes : (n, 3) float, flange : (4, 4) float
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


def detect_opw(robot: Robot) -> OPWParameters | None:
    """The OPW parameters of ``robot``'s chain, verified; None when it has none.

    :func:`opw_from_chain` proposes them, and an FK -> IK round trip on 64 seeded random
    configurations (q5 kept away from the wrist singularity) must reproduce every pose to
    1e-8 from every valid solution, with a solution for each. A chain that looks
    ortho-parallel but fails the trip is logged and gets no analytic IK.
    """
    from dataclasses import replace

    par = opw_from_chain(robot.placements, robot.axes, robot.flange)
    if par is None:
        return None
    cand = replace(robot, opw=par)
    rng = np.random.default_rng(0)
    q = rng.uniform(
        np.maximum(robot.limits.lower, -2.5),
        np.minimum(robot.limits.upper, 2.5),
        (64, robot.n_joints),
    )
    q[:, 4] = np.where(np.abs(q[:, 4]) < 0.05, 0.5, q[:, 4])
    T = cand.fk(q)
    sols = cand.ik(T)
    qs = np.where(sols.valid[..., None], sols.q, 0.0)
    err = np.abs(cand.fk(qs) - T[:, None]).max(axis=(-1, -2))
    if not sols.valid.any(-1).all() or err[sols.valid].max() > 1e-8:
        log.info("chain of %s looks ortho-parallel but fails the IK round trip", robot.name)
        return None
    return par
