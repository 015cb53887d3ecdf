"""The URDF loader: the serial chain from a URDF's root to a tip frame, through pinocchio.

The chain is re-expressed aligned to the base at q = 0
(:func:`~cloudtraj.robot.kinematics.align_to_zero`), its collision meshes become
:class:`~cloudtraj.robot.model.LinkShape` entries, and its OPW parameters, when none are
given, are recognised from the chain and verified (:func:`~cloudtraj.robot.opw.detect_opw`).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from cloudtraj.errors import InputError
from cloudtraj.robot.kinematics import align_to_zero, forward_chain
from cloudtraj.robot.model import Limits, LinkShape, Robot, ShapeKind
from cloudtraj.robot.opw import OPWParameters, detect_opw

__all__ = ["load_urdf"]


def load_urdf(
    path: str | os.PathLike[str],
    *,
    tip: str = "tool0",
    package_dirs: list[str] | None = None,
    acceleration: ArrayLike | None = None,
    torque: ArrayLike | None = None,
    velocity: ArrayLike | None = None,
    opw: OPWParameters | None = None,
) -> Robot:
    """Load the serial chain from the root to ``tip`` of a URDF, through pinocchio.

    Joints off that chain (for example the IRB 6640's balancing cylinder and piston) are
    dropped. Collision meshes become :class:`LinkShape` ``"mesh"`` entries; visual meshes
    are never loaded, so a URDF whose visual files are missing loads fine.

    URDFs carry no acceleration limit and often a zero ``effort``: give ``acceleration``
    and ``torque`` (n,) here, or they are taken as unlimited (``inf``).

    Parameters
    ----------
    path : str or os.PathLike
    tip : str
        The frame that becomes the flange.
    package_dirs : list of str, optional
        Folders to resolve ``package://`` mesh paths in (the folder above the URDF's
        ``package.xml`` is always tried).
    acceleration, torque, velocity : (n,) float, optional
        rad/s^2, N m, rad/s; velocity and torque default to the URDF's (``inf`` where 0).
    opw : OPWParameters, optional
        The analytic IK's parameters; by default recognised from the chain.

    Raises
    ------
    InputError
        Missing or unparsable file, no frame ``tip``, a chain of other than 6 revolute
        joints, bad limits, or unloadable collision meshes.
    """
    import pinocchio as pin

    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", file=str(p))
    try:
        full = pin.buildModelFromUrdf(str(p))
    except (RuntimeError, ValueError) as exc:  # what pinocchio's parser raises
        raise InputError(f"pinocchio cannot parse the URDF: {exc}", file=str(p)) from exc
    if not full.existFrame(tip):
        raise InputError(f"no frame named '{tip}'", file=str(p), field="tip", value=tip)
    fid = full.getFrameId(tip)
    frame = full.frames[fid]
    chain = []
    j = frame.parentJoint
    while j > 0:
        chain.append(j)
        j = full.parents[j]
    chain.reverse()
    n = len(chain)
    if n != 6:
        raise InputError(
            f"expected 6 revolute joints from the root to '{tip}', found {n}", file=str(p)
        )
    placements = np.empty((n, 4, 4))
    axes = np.zeros((n, 3))
    names = []
    lower = np.empty(n)
    upper = np.empty(n)
    vel = np.empty(n)
    eff = np.empty(n)
    mass = np.zeros(n)
    com = np.zeros((n, 3))
    inertia = np.zeros((n, 3, 3))
    for k, jid in enumerate(chain):
        jm = full.joints[jid]
        short = jm.shortname()
        if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            axes[k, "XYZ".index(short[-1])] = 1.0
        elif short == "JointModelRevoluteUnaligned":
            axes[k] = np.asarray(jm.extract().axis).reshape(3)
        else:
            raise InputError(
                f"joint '{full.names[jid]}' is {short}; only revolute joints are supported",
                file=str(p),
            )
        placements[k] = full.jointPlacements[jid].homogeneous
        names.append(full.names[jid])
        iq = jm.idx_q
        lower[k] = full.lowerPositionLimit[iq]
        upper[k] = full.upperPositionLimit[iq]
        vel[k] = full.velocityLimit[jm.idx_v]
        eff[k] = full.effortLimit[jm.idx_v]
        I = full.inertias[jid]
        mass[k] = I.mass
        com[k] = I.lever
        inertia[k] = I.inertia
    flange = frame.placement.homogeneous
    # Align every link frame with the base at q = 0 (see align_to_zero); move the
    # inertias and, below, the collision shapes into the turned frames.
    zero = forward_chain(placements, axes, flange, np.zeros(n))
    Z = zero[1 : n + 1, :3, :3]
    placements, axes, flange = align_to_zero(placements, axes, flange)
    com = np.einsum("nij,nj->ni", Z, com)
    inertia = Z @ inertia @ np.swapaxes(Z, -1, -2)
    vel_lim = np.where(vel > 0, vel, np.inf) if velocity is None else velocity
    eff_lim = np.where(eff > 0, eff, np.inf) if torque is None else torque
    acc_lim = np.full(n, np.inf) if acceleration is None else acceleration
    limits = Limits.checked(lower, upper, vel_lim, acc_lim, eff_lim, n, file=str(p))
    shapes: list[list[LinkShape]] = [[] for _ in range(n + 1)]
    link_names = ["base"] + [f"link_{k + 1}" for k in range(n)]
    dirs = list(package_dirs or [])
    # package://pkg/... resolves against the folder that holds the package.
    for parent in p.resolve().parents:
        if (parent / "package.xml").is_file():
            dirs.append(str(parent.parent))
            break
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            geom = pin.buildGeomFromUrdf(full, str(p), pin.GeometryType.COLLISION, dirs)
    except (RuntimeError, ValueError, OSError) as exc:  # what pinocchio's loader raises
        raise InputError(f"cannot load the collision meshes: {exc}", file=str(p)) from exc
    for go in geom.geometryObjects:
        pj = go.parentJoint
        k = chain.index(pj) + 1 if pj in chain else (0 if pj == 0 else -1)
        if k < 0:
            continue
        if not go.meshPath:
            continue
        turn = np.eye(4)
        if k:
            turn[:3, :3] = Z[k - 1]
        sx, sy, sz = (float(s) for s in go.meshScale)
        shapes[k].append(
            LinkShape(
                ShapeKind.MESH,
                turn @ go.placement.homogeneous,
                path=go.meshPath,
                scale=(sx, sy, sz),
            )
        )
        link_names[k] = go.name.rsplit("_", 1)[0] if k else link_names[k]
    robot = Robot(
        name=full.name or p.stem,
        joint_names=names,
        placements=placements,
        axes=axes,
        flange=flange,
        limits=limits,
        mass=mass,
        com=com,
        inertia=inertia,
        shapes=shapes,
        link_names=link_names,
        opw=opw,
        source=str(p),
    )
    if opw is None:
        found = detect_opw(robot)
        if found is not None:
            robot = replace(robot, opw=found)
    return robot
