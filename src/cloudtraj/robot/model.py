"""The robot model: a 6R serial chain with limits, inertia, payload and balancer, built from data.

Examples
--------
>>> import numpy as np
>>> from cloudtraj import Robot
>>> robot = Robot.irb6640()
>>> T = robot.fk(np.zeros(6))          # flange pose (4, 4), m
>>> q = robot.ik_nearest(T, np.zeros(6))  # back to q = 0
"""

from __future__ import annotations

import logging
import math
import os
import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from cloudtraj._io import load_yaml_model
from cloudtraj.errors import InputError, UnreachableError
from cloudtraj.robot import dynamics as _dyn
from cloudtraj.robot.kinematics import (
    OPWParameters,
    align_to_zero,
    chain_from_dh,
    check_q,
    expand_turns,
    forward_chain,
    opw_ik,
)

Array = NDArray[np.float64]
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Limits:
    """Joint limits, each (n,): position bounds in rad, velocity rad/s, acceleration
    rad/s^2, torque N m. ``inf`` means not limited."""

    lower: Array
    upper: Array
    velocity: Array
    acceleration: Array
    torque: Array

    @classmethod
    def checked(
        cls,
        lower: Any,
        upper: Any,
        velocity: Any,
        acceleration: Any,
        torque: Any,
        n: int,
        file: str | None = None,
    ) -> Limits:
        vals: dict[str, Array] = {}
        for name, v in (
            ("lower", lower),
            ("upper", upper),
            ("velocity", velocity),
            ("acceleration", acceleration),
            ("torque", torque),
        ):
            field_name = f"limits.{'position' if name in ('lower', 'upper') else name}"
            try:
                arr = np.asarray(v, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise InputError("must be numeric", file=file, field=field_name, value=v) from None
            if arr.shape != (n,):
                raise InputError(
                    f"needs {n} entries, one per joint, got {arr.size}",
                    file=file,
                    field=field_name,
                )
            if np.any(np.isnan(arr)):
                raise InputError("contains NaN", file=file, field=field_name)
            vals[name] = arr
        for name in ("velocity", "acceleration", "torque"):
            bad = np.flatnonzero(vals[name] <= 0)
            if bad.size:
                j = int(bad[0])
                raise InputError(
                    f"joint {j + 1} limit must be > 0",
                    file=file,
                    field=f"limits.{name}[{j}]",
                    value=float(vals[name][j]),
                )
        bad = np.flatnonzero(vals["lower"] >= vals["upper"])
        if bad.size:
            j = int(bad[0])
            raise InputError(
                "position bounds are inverted or empty: expected [lower, upper] with lower < upper",
                file=file,
                field=f"limits.position[{j}]",
                value=[float(vals["lower"][j]), float(vals["upper"][j])],
            )
        return cls(**vals)


@dataclass(frozen=True)
class LinkShape:
    """A solid attached to a link, for collision clouds. ``pose`` (4, 4) is in the link frame.

    ``kind`` is ``"box"`` (``size`` (3,) m), ``"cylinder"`` (``radius``, ``length`` m, axis
    along the local z), or ``"mesh"`` (``path`` of a mesh file, scaled by ``scale``).
    """

    kind: str
    pose: Array
    size: tuple[float, ...] = ()
    path: str = ""
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


class IKSolutions(NamedTuple):
    """Inverse kinematics of a batch of targets.

    q : (..., K, n) float, rad — candidate solutions (every branch and 2*pi copy).
    valid : (..., K) bool — the candidate exists and lies within the position bounds.
    """

    q: Array
    valid: NDArray[np.bool_]


_AXES = {
    "x": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
    "y": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "z": np.eye(3),
}  # noqa: E501


@dataclass(frozen=True)
class Robot:
    """A serial robot arm: kinematic chain, limits, inertia, payload, balancer, link shapes.

    Build one with :meth:`irb6640`, :meth:`from_yaml` or :meth:`from_urdf`.

    Attributes
    ----------
    name : str
    joint_names : list of str, length n
    placements : (n, 4, 4) float
        Fixed placement of each joint in the previous joint's frame (m).
    axes : (n, 3) float
        Unit rotation axis of each joint in its own frame.
    flange : (4, 4) float
        The flange (tool mounting) frame in the last joint's frame.
    limits : Limits
    mass : (n,) float, kg;  com : (n, 3) float, m;  inertia : (n, 3, 3) float, kg m^2
        Link inertial parameters in the link frames, without the payload.
    payload : (mass kg, com (3,) m in the flange frame, inertia (3, 3) kg m^2 about the com)
    balancer_joint : int (0-based) and balancer_k : float, N m
        Gravity-balancing torque ``-k sin(q_j)`` supplied on joint ``j`` (a spring: it does
        not turn with the mounting).
    shapes : list (n + 1) of list of LinkShape
        Index 0 is the fixed base, index i the shapes of moving link i.
    link_names : list (n + 1) of str
    opw : OPWParameters or None
        Enables the analytic inverse kinematics.
    gravity : (3,) float, m/s^2
        Gravity's acceleration in the robot's base frame; (0, 0, -9.81) for a floor mount.
        A cell sets it from its base orientation (:meth:`with_gravity`), so that wall and
        ceiling mounts get their true static torques.
    """

    name: str
    joint_names: list[str]
    placements: Array
    axes: Array
    flange: Array
    limits: Limits
    mass: Array
    com: Array
    inertia: Array
    payload: tuple[float, Array, Array] = field(
        default_factory=lambda: (0.0, np.zeros(3), np.zeros((3, 3)))
    )
    balancer_joint: int = 1
    balancer_k: float = 0.0
    shapes: list[list[LinkShape]] = field(default_factory=list)
    link_names: list[str] = field(default_factory=list)
    opw: OPWParameters | None = None
    source: str = ""
    gravity: Array = field(default_factory=lambda: _dyn.GRAVITY.copy())

    # ------------------------------------------------------------------ construction
    @classmethod
    def irb6640(cls) -> Robot:
        """The chapter's ABB IRB 6640-235/2.55 (Table 6.1), from the package data file."""
        ref = resources.files("cloudtraj.robot") / "data" / "irb6640.yaml"
        with resources.as_file(ref) as path:
            return cls.from_yaml(path)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> Robot:
        """Load a 6R robot from a DH-table robot file (see ``data/irb6640.yaml``)."""
        from cloudtraj.robot.schema import RobotSpec

        file = str(path)
        spec = load_yaml_model(RobotSpec, path)
        dh = spec.kinematics.dh
        n = len(dh.d)
        if n != 6:
            raise InputError(
                f"the DH table must have 6 rows (one per joint), got {n}",
                file=file,
                field="kinematics.dh.d",
            )
        off = np.asarray(dh.theta_offset if dh.theta_offset is not None else [0.0] * n)
        sign = np.asarray(dh.sign if dh.sign is not None else [1.0] * n)
        placements, axes, flange = align_to_zero(
            *chain_from_dh(np.asarray(dh.d), np.asarray(dh.a), np.asarray(dh.alpha), off, sign)
        )
        lim = spec.limits
        if len(lim.position) != n:
            raise InputError(
                f"needs {n} [lower, upper] pairs, got {len(lim.position)}",
                file=file,
                field="limits.position",
            )
        limits = Limits.checked(
            [p[0] for p in lim.position],
            [p[1] for p in lim.position],
            lim.velocity,
            lim.acceleration,
            lim.torque,
            n,
            file=file,
        )
        names = spec.joint_names or [f"joint_{i + 1}" for i in range(n)]
        if len(names) != n:
            raise InputError(f"needs {n} names", file=file, field="joint_names")
        zero = forward_chain(placements, axes, flange, np.zeros(n))  # (n + 2, 4, 4)
        if spec.links and len(spec.links) != n + 1:
            raise InputError(
                f"needs {n + 1} entries (the base, then one per joint), got {len(spec.links)}",
                file=file,
                field="links",
            )
        mass = np.zeros(n)
        com = np.zeros((n, 3))
        inertia = np.zeros((n, 3, 3))
        shapes: list[list[LinkShape]] = [[] for _ in range(n + 1)]
        link_names = ["base"] + [f"link_{i + 1}" for i in range(n)]
        for k, link in enumerate(spec.links):
            link_names[k] = link.name
            Tinv = np.linalg.inv(zero[k])
            parts_m, parts_c, parts_I = [], [], []
            for prim in link.geometry:
                pose = np.eye(4)
                if prim.box is not None:
                    pose[:3, 3] = prim.box.center
                    dims = np.asarray(prim.box.size)
                    vol = float(np.prod(dims))
                    I_unit = _dyn.solid_inertia("box", dims, 1.0)
                    shapes[k].append(LinkShape("box", Tinv @ pose, size=tuple(dims)))
                else:
                    cyl = prim.cylinder
                    assert cyl is not None  # guaranteed by the schema
                    pose[:3, :3] = _AXES[cyl.axis]
                    pose[:3, 3] = cyl.center
                    vol = float(np.pi * cyl.radius**2 * cyl.length)
                    I_unit = _dyn.solid_inertia(
                        "cylinder", np.array([cyl.radius, cyl.length]), 1.0, axis=2
                    )
                    I_unit = pose[:3, :3] @ I_unit @ pose[:3, :3].T
                    shapes[k].append(
                        LinkShape("cylinder", Tinv @ pose, size=(cyl.radius, cyl.length))
                    )
                parts_m.append(vol)
                parts_c.append(pose[:3, 3])
                parts_I.append(I_unit * vol)
            if k == 0:
                continue
            i = k - 1
            if link.mass > 0 and parts_m:
                vols = np.asarray(parts_m)
                scale = link.mass / vols.sum()
                _, c_w, I_w = _dyn.combine_inertias(
                    vols * scale, np.asarray(parts_c), np.asarray(parts_I) * scale
                )
            else:
                c_w, I_w = zero[k, :3, 3], np.zeros((3, 3))
            R0 = zero[k, :3, :3]
            mass[i] = link.mass
            com[i] = R0.T @ (c_w - zero[k, :3, 3]) if link.com is None else link.com
            inertia[i] = R0.T @ I_w @ R0 if link.inertia is None else np.asarray(link.inertia)
        opw = None
        if spec.kinematics.opw is not None:
            o = spec.kinematics.opw
            opw = OPWParameters(
                a1=o.a1,
                a2=o.a2,
                b=o.b,
                c1=o.c1,
                c2=o.c2,
                c3=o.c3,
                c4=o.c4,
                offsets=tuple(o.offsets),
                signs=tuple(o.signs),
            )
        bal_j, bal_k = 1, 0.0
        if spec.balancer is not None:
            if spec.balancer.joint > n:
                raise InputError(
                    f"must be a joint number 1..{n}",
                    file=file,
                    field="balancer.joint",
                    value=spec.balancer.joint,
                )
            bal_j, bal_k = spec.balancer.joint - 1, spec.balancer.k_Nm
        payload = (0.0, np.zeros(3), np.zeros((3, 3)))
        if spec.payload is not None:
            pl = spec.payload
            payload = (
                pl.mass,
                np.asarray(pl.com),
                np.zeros((3, 3)) if pl.inertia is None else np.asarray(pl.inertia),
            )
        return cls(
            name=spec.name,
            joint_names=list(names),
            placements=placements,
            axes=axes,
            flange=flange,
            limits=limits,
            mass=mass,
            com=com,
            inertia=inertia,
            payload=payload,
            balancer_joint=bal_j,
            balancer_k=bal_k,
            shapes=shapes,
            link_names=link_names,
            opw=opw,
            source=file,
        )

    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        *,
        tip: str = "tool0",
        package_dirs: list[str] | None = None,
        acceleration: Any = None,
        torque: Any = None,
        velocity: Any = None,
        opw: OPWParameters | None = None,
    ) -> Robot:
        """Load the serial chain from the root to ``tip`` of a URDF, through pinocchio.

        Joints off that chain (for example the IRB 6640's balancing cylinder and piston) are
        dropped. Collision meshes become :class:`LinkShape` ``"mesh"`` entries; visual meshes
        are never loaded, so a URDF whose visual files are missing loads fine.

        URDFs carry no acceleration limit and often a zero ``effort``: give ``acceleration``
        and ``torque`` (n,) here, or they are taken as unlimited (``inf``).
        """
        import pinocchio as pin

        p = Path(path)
        if not p.is_file():
            raise InputError("file not found", file=str(p))
        try:
            full = pin.buildModelFromUrdf(str(p))
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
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
        vel = np.where(vel > 0, vel, np.inf) if velocity is None else velocity
        eff = np.where(eff > 0, eff, np.inf) if torque is None else torque
        acc = np.full(n, np.inf) if acceleration is None else acceleration
        limits = Limits.checked(lower, upper, vel, acc, eff, n, file=str(p))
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
        except Exception as exc:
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
            shapes[k].append(
                LinkShape(
                    "mesh",
                    turn @ go.placement.homogeneous,
                    path=go.meshPath,
                    scale=tuple(float(s) for s in go.meshScale),  # type: ignore[arg-type]
                )
            )
            link_names[k] = go.name.rsplit("_", 1)[0] if k else link_names[k]
        robot = cls(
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
            robot = robot._with_detected_opw()
        return robot

    def _with_detected_opw(self) -> Robot:
        """Enable the analytic IK when the chain is ortho-parallel with a spherical wrist,
        checked by an FK -> IK round trip on random configurations; else return self."""
        from cloudtraj.robot.kinematics import opw_from_chain

        par = opw_from_chain(self.placements, self.axes, self.flange)
        if par is None:
            return self
        cand = replace(self, opw=par)
        rng = np.random.default_rng(0)
        q = rng.uniform(
            np.maximum(self.limits.lower, -2.5),
            np.minimum(self.limits.upper, 2.5),
            (64, self.n_joints),
        )
        q[:, 4] = np.where(np.abs(q[:, 4]) < 0.05, 0.5, q[:, 4])
        T = cand.fk(q)
        sols = cand.ik(T)
        qs = np.where(sols.valid[..., None], sols.q, 0.0)
        err = np.abs(cand.fk(qs) - T[:, None]).max(axis=(-1, -2))
        if not sols.valid.any(-1).all() or err[sols.valid].max() > 1e-8:
            log.info("chain of %s looks ortho-parallel but fails the IK round trip", self.name)
            return self
        return cand

    # ------------------------------------------------------------------ properties
    @property
    def n_joints(self) -> int:
        return int(self.placements.shape[0])

    def with_payload(self, mass: float, com: Any = (0.0, 0.0, 0.0), inertia: Any = None) -> Robot:
        """A copy carrying a tool and payload on the flange.

        Parameters
        ----------
        mass : float, kg
        com : (3,) float, m, in the flange frame
        inertia : (3, 3) float, kg m^2, about the centre of mass, in the flange frame
        """
        if not np.isfinite(mass) or mass < 0:
            raise InputError("payload mass must be >= 0 kg", field="mass", value=mass)
        c = np.asarray(com, dtype=float)
        I = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError("payload com must be a finite (3,) vector, m", field="com", value=com)
        if I.shape != (3, 3) or not np.all(np.isfinite(I)):
            raise InputError(
                "payload inertia must be a finite (3, 3) matrix, kg m^2", field="inertia"
            )
        return replace(self, payload=(float(mass), c, I))

    def with_gravity(self, gravity: Any) -> Robot:
        """A copy whose dynamics use ``gravity`` (3,) m/s^2, given in the base frame.

        For a base turned by ``R`` (base frame -> world) in a world with gravity ``g_w``,
        pass ``R.T @ g_w`` (:func:`cloudtraj.robot.dynamics.gravity_in_base`).
        """
        g = np.asarray(gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) > 1e3:
            raise InputError(
                "gravity must be a finite (3,) vector of at most 1000 m/s^2",
                field="gravity",
                value=gravity,
            )
        return replace(self, gravity=g + 0.0)  # + 0.0: no negative zeros

    @cached_property
    def _principal(self) -> tuple[Array, Array, Array] | None:
        """(offsets (n, 3), axis index (n,), axis sign (n,)) when the FK kernel applies."""
        rot_free = np.allclose(self.placements[:, :3, :3], np.eye(3), atol=0, rtol=0)
        ax = np.argmax(np.abs(self.axes), axis=1)
        sg = self.axes[np.arange(self.n_joints), ax]
        if not rot_free or not np.all(np.abs(sg) == 1.0):
            return None
        return np.ascontiguousarray(self.placements[:, :3, 3]), ax.astype(np.int64), sg.copy()

    def _fk(self, q: Array, base: Array | None, frames: Any) -> Array:
        """Frames (..., len(frames), 4, 4) of the given indices (0 base, 1..n links,
        n + 1 flange), or the flange alone (..., 4, 4) for ``frames=None``."""
        n = self.n_joints
        idx = [n + 1] if frames is None else [int(f) for f in frames]
        if any(not 0 <= f <= n + 1 for f in idx):
            raise InputError(f"frame indices must lie in 0..{n + 1}", value=frames)
        fast = self._principal
        if fast is None:
            out = forward_chain(self.placements, self.axes, self.flange, q, base)[..., idx, :, :]
        else:
            from cloudtraj.robot import _kernels

            if len(set(idx)) != len(idx):
                raise InputError("frame indices must be distinct", value=frames)
            flat = np.ascontiguousarray(q.reshape(-1, n))
            s = np.empty_like(flat)
            c = np.empty_like(flat)
            _kernels.sincos(flat, s, c)
            slot = np.full(n + 2, -1, dtype=np.int64)
            slot[idx] = np.arange(len(idx))
            out = np.empty((flat.shape[0], len(idx), 4, 4))
            b = np.eye(4) if base is None else np.ascontiguousarray(base, dtype=np.float64)
            _kernels.fk_principal(*fast, self.flange, b, s, c, out, slot)
            out = out.reshape(q.shape[:-1] + (len(idx), 4, 4))
        return out[..., 0, :, :] if frames is None else out

    @cached_property
    def _dyn_params(self) -> tuple[Array, Array, Array]:
        """Link inertias with the payload merged into the last link."""
        mass, com, inertia = self.mass.copy(), self.com.copy(), self.inertia.copy()
        pm, pc, pI = self.payload
        if pm > 0:
            c_last = self.flange[:3, :3] @ pc + self.flange[:3, 3]
            I_last = self.flange[:3, :3] @ pI @ self.flange[:3, :3].T
            m, c, Ic = _dyn.combine_inertias(
                np.array([mass[-1], pm]),
                np.stack([com[-1], c_last]),
                np.stack([inertia[-1], I_last]),
            )
            mass[-1], com[-1], inertia[-1] = m, c, Ic
        return mass, com, inertia

    # ------------------------------------------------------------------ kinematics
    def fk(self, q: Any) -> Array:
        """Flange poses.

        Parameters
        ----------
        q : (..., n) float, rad

        Returns
        -------
        T : (..., 4, 4) float, m, in the base frame
        """
        return self._fk(check_q(q, self.n_joints), None, None)

    def link_frames(self, q: Any, base: Array | None = None, which: Any = None) -> Array:
        """Frames of the base, every link and the flange.

        Parameters
        ----------
        q : (..., n) float, rad
        base : (4, 4) float, optional, pose of the base in the world
        which : sequence of int, optional
            Only these frames, in this order (0 base, 1..n links, n + 1 flange); the
            compiled path then computes the chain once and writes only them.

        Returns
        -------
        frames : (..., n + 2, 4, 4) float, m — base, links 1..n, flange (or (..., len(which),
        4, 4)).
        """
        n = self.n_joints
        return self._fk(check_q(q, n), base, range(n + 2) if which is None else which)

    def ik(self, T: Any) -> IKSolutions:
        """Every analytic IK solution within the position bounds, batched.

        Parameters
        ----------
        T : (..., 4, 4) float, flange poses in the base frame, m

        Returns
        -------
        IKSolutions with ``q`` (..., K, n) and ``valid`` (..., K). Unreachable targets have
        no valid row; callers must check ``valid.any(-1)``.
        """
        if self.opw is None:
            raise InputError(
                f"robot '{self.name}' has no OPW parameters, so no analytic IK; "
                "add 'kinematics.opw' to its file"
            )
        Ta = np.asarray(T, dtype=np.float64)
        if Ta.shape[-2:] != (4, 4):
            raise InputError(f"T must have shape (..., 4, 4), got {Ta.shape}")
        if not np.all(np.isfinite(Ta)):
            raise InputError("T contains NaN or inf")
        q8, ok8 = opw_ik(self.opw, Ta)
        q8 = self._polish_last_joint(q8, Ta)
        q, valid = expand_turns(q8, ok8, self.limits.lower, self.limits.upper)
        return IKSolutions(q, valid)

    def _polish_last_joint(self, q: Array, T: Array) -> Array:
        """Remove the residual rotation about the last joint's axis.

        Near the wrist singularity (q5 ~ 0) the closed form gets q4 and q6 separately from
        tiny, noisy numbers, while only q4 + q6 is defined; their sum then carries an error
        of ~1e-6 rad. One FK finds the residual rotation, which is about joint 6's axis, and
        joint 6 absorbs it, exactly. Away from the singularity the correction is ~1e-16.
        """
        qq = np.where(np.isfinite(q), q, 0.0)
        F = self._fk(qq, None, None)[..., :3, :3]
        Rerr = np.swapaxes(F, -1, -2) @ T[..., None, :3, :3]
        a = self.flange[:3, :3].T @ self.axes[-1]  # joint 6 axis in the flange frame
        vee = 0.5 * np.stack(
            [
                Rerr[..., 2, 1] - Rerr[..., 1, 2],
                Rerr[..., 0, 2] - Rerr[..., 2, 0],
                Rerr[..., 1, 0] - Rerr[..., 0, 1],
            ],
            axis=-1,
        )
        d = np.arctan2(vee @ a, 0.5 * (np.trace(Rerr, axis1=-2, axis2=-1) - 1.0))
        out = q.copy()
        out[..., -1] += d
        return out

    def ik_nearest(self, T: Any, q_ref: Any) -> Array:
        """The valid IK solution nearest ``q_ref`` (Euclidean in joint space).

        Parameters
        ----------
        T : (4, 4) float, m
        q_ref : (n,) float, rad

        Returns
        -------
        q : (n,) float, rad

        Raises
        ------
        UnreachableError
            No solution within the position bounds.
        """
        q, ok = self.ik_nearest_batch(np.asarray(T)[None], np.asarray(q_ref, dtype=float)[None])
        if not ok[0]:
            p = np.asarray(T)[:3, 3]
            raise UnreachableError(
                f"target at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach of "
                f"{self.name} within its joint bounds"
            )
        return q[0]

    def ik_nearest_batch(self, T: Any, q_ref: Any) -> tuple[Array, NDArray[np.bool_]]:
        """Batch twin of :meth:`ik_nearest`: failures come back as a mask.

        Parameters
        ----------
        T : (..., 4, 4) float, m
        q_ref : (..., n) float, rad (broadcast against the batch)

        Returns
        -------
        q : (..., n) float, rad (NaN where unreachable)
        ok : (...,) bool
        """
        fast = self._principal
        if self.opw is not None and fast is not None and self.n_joints == 6:
            return self._ik_nearest_compiled(T, q_ref, fast)
        sols = self.ik(T)
        qr = check_q(q_ref, self.n_joints, "q_ref")
        d = np.linalg.norm(sols.q - qr[..., None, :], axis=-1)
        d = np.where(sols.valid, d, np.inf)
        k = np.argmin(d, axis=-1)
        q = np.take_along_axis(sols.q, k[..., None, None], axis=-2)[..., 0, :]
        ok = np.isfinite(np.take_along_axis(d, k[..., None], axis=-1)[..., 0])
        q = np.where(ok[..., None], q, np.nan)
        return q, ok

    def ik_nearest_path(self, T: Any, q_ref: Any) -> tuple[Array, NDArray[np.bool_]]:
        """IK along a path of targets, each solution nearest the one before it.

        Target k's solution is the valid one nearest the solution of the last reachable
        target before it (``q_ref`` for the first), so that the path stays on one branch:
        the rule of :meth:`ik_nearest_batch`, chained.

        Parameters
        ----------
        T : (..., P, 4, 4) float, m
        q_ref : (..., n) float, rad (broadcast against the batch ...)

        Returns
        -------
        q : (..., P, n) float, rad (NaN where unreachable)
        ok : (..., P) bool
        """
        Ta = np.asarray(T, dtype=np.float64)
        if Ta.ndim < 3 or Ta.shape[-2:] != (4, 4):
            raise InputError(f"T must have shape (..., P, 4, 4), got {Ta.shape}")
        fast = self._principal
        if self.opw is None or fast is None or self.n_joints != 6:
            ref = check_q(q_ref, self.n_joints, "q_ref")
            batch = np.broadcast_shapes(Ta.shape[:-3], ref.shape[:-1])
            q = np.full(batch + Ta.shape[-3:-2] + (self.n_joints,), np.nan)
            ok = np.zeros(batch + Ta.shape[-3:-2], dtype=bool)
            for k in range(Ta.shape[-3]):
                q[..., k, :], ok[..., k] = self.ik_nearest_batch(Ta[..., k, :, :], ref)
                ref = np.where(ok[..., k, None], q[..., k, :], ref)
            return q, ok
        return self._ik_nearest_compiled(Ta, q_ref, fast, path=True)

    def _ik_nearest_compiled(
        self, T: Any, q_ref: Any, fast: tuple[Array, Array, Array], path: bool = False
    ) -> tuple[Array, NDArray[np.bool_]]:
        """The compiled twin of ``ik`` + nearest selection (same candidates, same rule);
        with ``path``, of :meth:`ik_nearest_path` (T then has a path axis before (4, 4))."""
        from cloudtraj.robot import _kernels

        assert self.opw is not None  # checked by the caller
        Ta = np.asarray(T, dtype=np.float64)
        if Ta.shape[-2:] != (4, 4):
            raise InputError(f"T must have shape (..., 4, 4), got {Ta.shape}")
        if not np.all(np.isfinite(Ta)):
            raise InputError("T contains NaN or inf")
        qr = check_q(q_ref, self.n_joints, "q_ref")
        tail = Ta.shape[-3:-2] if path else ()
        batch = np.broadcast_shapes(Ta.shape[: Ta.ndim - 2 - len(tail)], qr.shape[:-1])
        Tf = np.ascontiguousarray(np.broadcast_to(Ta, batch + tail + (4, 4)))
        Tf = Tf.reshape((math.prod(batch),) + tail + (4, 4))
        qf = np.ascontiguousarray(np.broadcast_to(qr, batch + (6,)).reshape(-1, 6))
        o = self.opw
        par = np.array([o.a1, o.a2, o.b, o.c1, o.c2, o.c3, o.c4])
        a6 = self.flange[:3, :3].T @ self.axes[-1]
        out_q = np.empty(Tf.shape[:-2] + (6,))
        out_ok = np.empty(Tf.shape[:-2], dtype=np.bool_)
        lim = self.limits
        kernel = _kernels.opw_nearest_path if path else _kernels.opw_nearest
        kernel(
            par, np.asarray(o.offsets, float), np.asarray(o.signs, float), *fast,
            self.flange, a6, lim.lower, lim.upper, Tf, qf, out_q, out_ok,
        )  # fmt: skip
        return out_q.reshape(batch + tail + (6,)), out_ok.reshape(batch + tail)

    def within_bounds(self, q: Any) -> Array:
        """(..., n) -> (...,) bool: every joint inside its position bounds."""
        qa = check_q(q, self.n_joints)
        return np.all((qa >= self.limits.lower) & (qa <= self.limits.upper), axis=-1)

    # ------------------------------------------------------------------ dynamics
    def balancer_torque(self, q: Any) -> Array:
        """Torque (..., n) N m that the balancing cylinder applies: ``-k sin(q_j)`` on joint j.

        Gravity's moment on axis 2 grows like ``-sin(q2)`` as the lower arm tilts (the
        joint must push back); the cylinder supplies a share of it, so that the motor's
        torque is ``tau_rnea - balancer_torque``.
        """
        qa = np.asarray(q, dtype=np.float64)
        out = np.zeros(qa.shape)
        if self.balancer_k:
            out[..., self.balancer_joint] = -self.balancer_k * np.sin(qa[..., self.balancer_joint])
        return out

    def inverse_dynamics(self, q: Any, qd: Any, qdd: Any) -> Array:
        """Motor torques of eq. 6.1 with the payload, minus the balancer's share, batched.

        Parameters
        ----------
        q : (..., n) float, rad
        qd : (..., n) float, rad/s
        qdd : (..., n) float, rad/s^2

        Returns
        -------
        tau : (..., n) float, N m
        """
        n = self.n_joints
        qa = check_q(q, n)
        qda = check_q(qd, n, "qd")
        qdda = check_q(qdd, n, "qdd")
        qa, qda, qdda = np.broadcast_arrays(qa, qda, qdda)
        from cloudtraj.robot import _kernels

        mass, com, inertia = self._dyn_params
        shape = qa.shape
        flat = [np.ascontiguousarray(x.reshape(-1, n)) for x in (qa, qda, qdda)]
        tau = np.empty_like(flat[0])
        A, B, C, t = self._rnea_terms
        q_f, qd_f, qdd_f = flat
        _kernels.rnea(
            A, B, C, t, self.axes, mass, com, inertia, self.gravity, q_f, qd_f, qdd_f, tau
        )
        return tau.reshape(shape) - self.balancer_torque(qa)

    @cached_property
    def _rnea_terms(self) -> tuple[Array, Array, Array, Array]:
        from cloudtraj.robot import _kernels

        return _kernels.chain_terms(self.placements, self.axes)

    def gravity_torque(self, q: Any) -> Array:
        """Static motor torques (..., n) N m holding the arm at ``q``."""
        qa = check_q(q, self.n_joints)
        z = np.zeros_like(qa)
        return self.inverse_dynamics(qa, z, z)

    def pinocchio_model(self) -> Any:
        """A ``pinocchio.Model`` of this chain with the payload merged and this robot's
        gravity (no balancer)."""
        mass, com, inertia = self._dyn_params
        return _dyn.build_pinocchio_model(
            self.placements,
            self.axes,
            self.flange,
            mass,
            com,
            inertia,
            self.joint_names,
            gravity=self.gravity,
        )

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, {self.n_joints} joints)"

    def describe(self) -> str:
        """A multi-line human summary of the model (limits per joint)."""
        lim = self.limits
        lines = [f"{self.name}  ({self.n_joints} joints, source {self.source or 'built-in'})"]
        lines.append("joint  lower/rad  upper/rad  vmax/(rad/s)  amax/(rad/s^2)  tmax/(N m)")
        for j in range(self.n_joints):
            lines.append(
                f"{j + 1:>5}  {lim.lower[j]:>9.3f}  {lim.upper[j]:>9.3f}  {lim.velocity[j]:>12.3f}"
                f"  {lim.acceleration[j]:>14.2f}  {lim.torque[j]:>10.0f}"
            )
        total = float(self.mass.sum())
        lines.append(f"moving mass {total:.0f} kg; payload {self.payload[0]:.1f} kg")
        if not np.array_equal(self.gravity, _dyn.GRAVITY):
            g = self.gravity
            lines.append(f"gravity in the base frame ({g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}) m/s^2")
        return "\n".join(lines)
