"""The planning problem of the chapter (eq. 6.2-6.6), decoded and evaluated a population at a time.

Decision vector, per candidate (shape (n_var,)):

* ``quintic``: ``[T]`` — the original rest-to-rest trajectory, only its duration is free;
* ``quintic-via`` / ``sextic-via``: ``[x, y, z, w1, w2]`` — the lead point's via-point (m,
  robot base frame) and the two intervals (s), start to via and via to goal;
* ``bspline``: ``[x1, y1, z1, ..., xp, yp, zp, w1, ..., w_{p+1}]``.

The lead point is the wrist centre by default (the chapter's "last joint"; Tables 6.2 and
6.3's via-points are all reachable as wrist-centre positions with the tool down, while
three of the five are out of reach as flange positions). The flange orientation at via-point
i of p is, by default (``orientation="slerp"``), the spherical interpolation of the start and
goal orientations at ``s = i / (p + 1)``, so the tool turns evenly from pick to place; with
``orientation="joint"`` joints 1-3 are solved for the wrist centre and the wrist joints 4-6
sit on the straight joint-space line at ``s``.

Constraints (pymoo's rule: g > 0 is violated), each a normalized violation:

0. reach: 1 per via-point with no IK solution within the position bounds;
1. position bounds, on samples: max over joints and time of the excess over the bound / span;
2. velocity (eq. 6.3), exact peak / limit - 1;  3. acceleration (eq. 6.4), exact;
4. torque (eq. 6.5), on samples, through inverse dynamics with the tool and payload;
5. collision (eq. 6.6 and the precise phase, swept between samples; see ``_collision``):
   the fraction of samples in contact plus the missing swept clearance / 0.05 m.

The dense 1 ms check of :mod:`cloudtraj.planning.verify` decides on the returned plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cloudtraj.errors import InputError
from cloudtraj.trajectory.piecewise import PiecewisePolynomial

Array = NDArray[np.float64]

PROFILES = ("quintic", "quintic-via", "sextic-via", "bspline")
CONSTRAINTS = ("reach", "position", "velocity", "acceleration", "torque", "collision")


def n_via_for(profile: str, n_via: int) -> int:
    if profile not in PROFILES:
        raise InputError(
            f"unknown profile; expected one of {', '.join(PROFILES)}",
            field="profile",
            value=profile,
        )
    if profile == "quintic":
        return 0
    if profile in ("quintic-via", "sextic-via"):
        return 1
    if n_via < 1:
        raise InputError("a B-spline needs at least 1 via-point", field="n_via", value=n_via)
    return int(n_via)


def slerp(R0: Array, R1: Array, s: Array) -> Array:
    """Rotations (len(s), 3, 3) along the geodesic from R0 to R1 at fractions s."""
    from scipy.spatial.transform import Rotation, Slerp

    rots = Rotation.from_matrix(np.stack([R0, R1]))
    return Slerp([0.0, 1.0], rots)(np.asarray(s)).as_matrix()


@dataclass
class Decoded:
    """A decoded population (pop = batch size).

    xyz : (pop, p, 3) via-points, m;  w : (pop, p + 1) intervals, s;
    q_via : (pop, p, n) rad (NaN where unreachable);  reach_ok : (pop, p) bool;
    traj : PiecewisePolynomial with batch shape (pop,)
    """

    xyz: Array
    w: Array
    q_via: Array
    reach_ok: NDArray[np.bool_]
    traj: PiecewisePolynomial


@dataclass
class _Near:
    """A ``near`` candidate for :meth:`PlanProblem._collision`: its key (bytes), body poses
    (K, B, 4, 4), sweeps sw (K, m) and lower bounds of its swept clearances low (K,) (-inf
    at samples in contact)."""

    key: bytes
    poses: Array
    sw: Array
    low: Array


class PlanProblem:
    """Decode and evaluate candidate trajectories for one transfer.

    ``COARSE``: the stride of the coarse collision pass; ``NEAR_MARGIN`` (m): how far
    beyond the margin the clearances of a ``near`` candidate are computed exactly (see
    :meth:`_collision`).

    Parameters
    ----------
    cell : Workcell
    q_start, q_goal : (n,) float, rad
    profile : str, one of PROFILES
    n_via : int, via-points of the B-spline
    alpha : float in [0, 1], eq. 6.2's weight of time
    dt : float, s — sample step of the torque, position and collision constraints
    lead : "wrist" | "flange" | "tcp"
    via_box : (2, 3) float, m — bounds of the via-points in the robot base frame
    w_bounds : (2,) float, s — bounds of each interval
    precise : bool — the precise (point-distance) phase; False: the eq. 6.6 boxes alone
    collision : bool — impose the collision constraint at all
    cheap_first : bool — a candidate out of reach or beyond the velocity or acceleration
        limits skips the collision test (see :meth:`evaluate`)
    orientation : "slerp" | "joint" — the flange orientation at the via-points, as in
        :class:`~cloudtraj.planning.api.PlanOptions`
    """

    COARSE = 4
    NEAR_MARGIN = 0.02

    def __init__(
        self,
        cell: Any,
        q_start: Array,
        q_goal: Array,
        *,
        profile: str,
        n_via: int,
        alpha: float,
        dt: float,
        lead: str,
        via_box: Array,
        w_bounds: tuple[float, float],
        precise: bool = True,
        collision: bool = True,
        cheap_first: bool = True,
        orientation: str = "slerp",
    ) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise InputError("alpha must lie in [0, 1]", field="alpha", value=alpha)
        if not dt > 0:
            raise InputError("dt must be > 0 s", field="dt", value=dt)
        self.cell = cell
        self.robot = cell.robot
        self.q_start = np.asarray(q_start, dtype=float)
        self.q_goal = np.asarray(q_goal, dtype=float)
        self.profile = profile
        self.p = n_via_for(profile, n_via)
        self.alpha = float(alpha)
        self.dt = float(dt)
        self.lead = lead
        self.precise = precise
        self.collision = collision
        self.cheap_first = cheap_first
        if orientation not in ("joint", "slerp"):
            raise InputError("must be 'joint' or 'slerp'", field="orientation", value=orientation)
        self.orientation = orientation
        self.n = self.robot.n_joints
        F0 = self.robot.fk(self.q_start)
        F1 = self.robot.fk(self.q_goal)
        s = np.arange(1, self.p + 1) / (self.p + 1)
        self.R_via = slerp(F0[:3, :3], F1[:3, :3], s) if self.p else np.zeros((0, 3, 3))
        self.via_box = np.asarray(via_box, dtype=float)
        self.w_bounds = (float(w_bounds[0]), float(w_bounds[1]))
        lo = [*np.tile(self.via_box[0], self.p), *[self.w_bounds[0]] * (self.p + 1)]
        hi = [*np.tile(self.via_box[1], self.p), *[self.w_bounds[1]] * (self.p + 1)]
        self.xl = np.asarray(lo, dtype=float)
        self.xu = np.asarray(hi, dtype=float)
        self.n_var = self.xl.size
        self.n_constr = len(CONSTRAINTS)
        self.evaluations = 0
        self.extra_seeds = np.zeros((0, self.n_var))
        self._shared: Any = None
        self._near: _Near | None = None  # the last near candidate's samples and clearances

    # ------------------------------------------------------------------ decoding
    def split(self, X: Array) -> tuple[Array, Array]:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        xyz = X[:, : 3 * self.p].reshape(len(X), self.p, 3)
        w = X[:, 3 * self.p :]
        return xyz, w

    def decode(self, X: Array) -> Decoded:
        from cloudtraj.trajectory.bspline import QuinticBSpline
        from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics

        xyz, w = self.split(X)
        pop = len(w)
        # every via-point's flange pose at once, then IK along them, each solution nearest
        # the one before (the branch is kept; the start is the first reference)
        T = self.cell.flange_from_lead(xyz, self.R_via, self.lead)  # (pop, p, 4, 4)
        if self.orientation == "joint" and self.lead == "wrist":
            q_via = np.empty((pop, self.p, self.n))
            reach = np.ones((pop, self.p), dtype=bool)
            ref = np.broadcast_to(self.q_start, (pop, self.n))
            for i in range(self.p):
                q, ok = self.robot.ik_nearest_batch(T[:, i], ref)
                # the wrist centre depends on joints 1-3 only: keep them, and let the wrist
                # joints follow the straight joint-space line from start to goal
                s_i = (i + 1) / (self.p + 1)
                q = q.copy()
                q[:, 3:] = self.q_start[3:] + s_i * (self.q_goal[3:] - self.q_start[3:])
                q_via[:, i] = q
                reach[:, i] = ok
                ref = np.where(ok[:, None], q, ref)
        else:
            q_via, reach = self.robot.ik_nearest_path(T, self.q_start)
        # unreachable via-points are replaced by the straight-line joint interpolation, so the
        # candidate still has a trajectory (penalised by the reach constraint)
        for i in range(self.p):
            s = (i + 1) / (self.p + 1)
            fill = self.q_start + s * (self.q_goal - self.q_start)
            q_via[:, i] = np.where(reach[:, i, None], q_via[:, i], fill)
        q0 = np.broadcast_to(self.q_start, (pop, self.n))
        q1 = np.broadcast_to(self.q_goal, (pop, self.n))
        traj: PiecewisePolynomial
        if self.profile == "quintic":
            traj = Quintic(q0, q1, w[:, 0])
        elif self.profile == "quintic-via":
            traj = TwoQuintics(q0, q_via[:, 0], q1, w[:, 0], w[:, 0] + w[:, 1])
        elif self.profile == "sextic-via":
            traj = SexticVia(q0, q_via[:, 0], q1, w[:, 0] + w[:, 1], w[:, 0])
        else:
            wp = np.concatenate([q0[:, None], q_via, q1[:, None]], axis=1)
            traj = QuinticBSpline.from_intervals(wp, w)
        return Decoded(xyz, w, q_via, reach, traj)

    # ------------------------------------------------------------------ evaluation
    def objective_terms(self, traj: PiecewisePolynomial) -> tuple[Array, Array]:
        """(time, jerk) per candidate: Σ w_i (s) and Σ_j ∫ q⃛_j² dt (rad²/s⁵)."""
        return traj.duration, traj.jerk_integral().sum(axis=-1)

    def objective(self, time: Array, jerk: Array) -> Array:
        """Eq. 6.2: α N Σ w_i + (1 − α) Σ_j ∫ q⃛_j² dt."""
        return self.alpha * self.n * time + (1.0 - self.alpha) * jerk

    def evaluate(self, X: Array, near: Array | None = None) -> dict[str, Array]:
        """F (pop,), G (pop, 6), and the terms, for a population X (pop, n_var).

        Candidates are independent: each has its own sample grid, so a candidate's values do
        not depend on the rest of the batch (and a population may be shared by several
        processes, :class:`~cloudtraj.planning.parallel.SharedEvaluation`).

        ``near`` (n_var,), optional: a candidate close to those of X (the incumbent of a
        local search). Its clearances prove most samples of the candidates clear without a
        check (see :meth:`_collision`); the values are the same, to the bit, as without it.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if near is not None:
            near = np.asarray(near, dtype=float)
            if near.shape != (self.n_var,) or not np.all(np.isfinite(near)):
                raise InputError(f"near must be a finite ({self.n_var},) candidate", field="near")
        self.evaluations += len(X)
        if self._shared is not None:  # see cloudtraj.planning.parallel
            return self._shared.evaluate(self, X, near)
        return self._evaluate(X, near)

    def _samples(
        self, traj: Any
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], Array, Array, Array, Array]:
        """Each candidate of ``traj`` sampled on its own grid of step <= dt (K_i samples, so
        that its constraints do not depend on the other candidates of the batch), the
        candidates' samples stored one after the other: K (pop,), offs (pop + 1,), q, qd,
        qdd (sum K, n) and the position-bound excess (pop,)."""
        from cloudtraj.planning._kernels import grid_samples

        pop = traj.batch_shape[0]
        coeffs, breaks = np.ascontiguousarray(traj.coeffs), np.ascontiguousarray(traj.breaks)
        K = np.ceil(traj.duration / self.dt).astype(np.int64) + 1
        offs = np.zeros(pop + 1, dtype=np.int64)
        np.cumsum(K, out=offs[1:])
        q, qd, qdd = (np.empty((int(offs[-1]), self.n)) for _ in range(3))
        over = np.empty(pop)
        lim = self.robot.limits
        grid_samples(coeffs, breaks, K, offs, lim.lower, lim.upper, q, qd, qdd, over)
        return K, offs, q, qd, qdd, over

    def _evaluate(self, X: Array, near: Array | None = None) -> dict[str, Array]:
        from cloudtraj.planning._kernels import peak_ratios, velocity_acceleration_peaks

        d = self.decode(X)
        pop = len(d.w)
        time, jerk = self.objective_terms(d.traj)
        F = self.objective(time, jerk)
        lim = self.robot.limits
        G = np.zeros((pop, self.n_constr))
        G[:, 0] = (~d.reach_ok).sum(axis=1).astype(float)
        traj = d.traj
        coeffs, breaks = np.ascontiguousarray(traj.coeffs), np.ascontiguousarray(traj.breaks)
        vmax, amax = np.empty((pop, self.n)), np.empty((pop, self.n))
        velocity_acceleration_peaks(coeffs, breaks, vmax, amax)  # exact, as traj.peaks()
        G[:, 2] = np.max(vmax / lim.velocity, axis=-1) - 1.0
        G[:, 3] = np.max(amax / lim.acceleration, axis=-1) - 1.0
        K, offs, q, qd, qdd, over = self._samples(traj)
        G[:, 1] = over
        tau = self.robot.inverse_dynamics(q, qd, qdd)
        tau_peak = np.empty(pop)
        peak_ratios(tau, lim.torque, offs, tau_peak)
        G[:, 4] = tau_peak - 1.0
        clear = np.full(pop, np.nan)
        if not self.collision:
            G[:, 5] = -1.0
            return {"F": F, "G": G, "time": time, "jerk": jerk, "clearance": clear}
        # Cheap constraints first: a candidate already out of reach or beyond the velocity or
        # acceleration limits skips the collision test and gets a fixed collision violation
        # of 1 (its other violations still rank it among the infeasible).
        todo = np.ones(pop, dtype=bool)
        if self.cheap_first:
            todo = (G[:, 0] <= 0) & (G[:, 2] <= 0) & (G[:, 3] <= 0)
        G[:, 5] = 1.0
        if todo.any():
            q_c = q if todo.all() else q[np.repeat(todo, K)]
            # (point distances only: the boxes of eq. 6.6 alone decide by another rule)
            ref = None if near is None or not self.precise else self._near_samples(near)
            clear[todo], G[todo, 5] = self._collision(q_c, K[todo], ref)
        return {"F": F, "G": G, "time": time, "jerk": jerk, "clearance": clear}

    def _sweeps(
        self, q: Array, K: NDArray[np.int64]
    ) -> tuple[Array, NDArray[np.int64], Array, NDArray[np.int64], Array]:
        """Body poses (M, B, 4, 4), candidate offsets (C + 1,), per-sample sweeps sw (M, m),
        anchors (M,) and anchor sweeps swa (M, m) of samples q (M = sum K, n), per relative
        motion m (see :meth:`_collision`)."""
        from cloudtraj.planning._kernels import anchor_sweeps

        cell = self.cell
        model = cell.collision_model
        poses = self.robot.link_frames(q, cell.base, which=cell.body_frames)
        M = len(poses)
        offs = np.zeros(len(K) + 1, dtype=np.int64)
        np.cumsum(K, out=offs[1:])
        steps = model.pair_steps(poses, validate=False, per_motion=True)
        m = steps.shape[1]
        sw = np.empty((M, m))
        anchor = np.empty(M, dtype=np.int64)
        swa = np.empty((M, m))
        anchor_sweeps(steps, offs, self.COARSE, sw, anchor, swa)
        return poses, offs, sw, anchor, swa

    def _near_samples(self, x: Array) -> _Near:
        """The samples of candidate x and lower bounds of their swept clearances, kept for
        the next calls with the same ``near``."""
        key = x.tobytes()
        if self._near is not None and self._near.key == key:
            return self._near
        d = self.decode(x[None])
        K, _, q, _, _, _ = self._samples(d.traj)
        poses, _, sw, _, _ = self._sweeps(q, K)
        model = self.cell.collision_model
        # below the exact band (margin + tolerance) a clearance under `top` is exact, and
        # one at or above it means at least `top` (CollisionModel's guarantees)
        top = min(model.margin + self.NEAR_MARGIN, model.exact_band)
        rep = model.check(
            poses, self.precise, exact=False, at_least=top, sweep=sw, validate=False,
            exact_boxes=False, sweep_per_motion=True,
        )  # fmt: skip
        # nothing is proven at a sample in contact (its clearance is only an upper bound)
        low = np.where(rep.collision, -np.inf, np.minimum(rep.clearance_m, top))
        self._near = _Near(key, poses, sw, low)
        return self._near

    def _collision(
        self, q: Array, K: NDArray[np.int64], near: _Near | None = None
    ) -> tuple[Array, Array]:
        """Swept clearance and violation (each (C,)) of C candidates whose samples q
        (sum K, n) are stored one candidate after the other.

        A sample is clear when every checked pair is at least ``margin + sw_p`` apart, with
        ``sw_p`` half the larger of the pair's relative displacements (``pair_steps``) to
        the neighbouring samples: then the chord between two clear samples is clear too
        (the dense 1 ms verification decides on the real, curved motion). Coarse to fine:
        every ``COARSE``-th sample (an anchor) is checked first with the sweep grown by the
        path to the samples it anchors (``anchor_sweeps``); when that passes, they are all
        proven clear without a check; otherwise each of them is checked with its own sweep.
        Only "at least the margin" is asked of the kernel, so a clear sample costs only the
        proof of it, and a colliding one stops at the first contact.

        With a ``near`` candidate (its samples, sweeps ``sw'`` and lower bounds ``L`` of its
        swept clearances), each sample first tries a proof without a check against the
        near sample j at the same fraction of the motion: it is clear if
        ``L_j >= margin + max_p (delta_p + sw_p - sw'_p)``, with ``delta_p`` the pair's
        relative displacement between the two configurations (``motion_deltas``), as
        distance is 1-Lipschitz (any pairing of samples is sound; this one keeps delta
        small). Only the samples so left open go through the anchors and the fine checks. A
        proven sample is clear in the kernel's exact verdict too, so the result is the same
        to the bit; in a local search most samples are proven so.

        Returns the minimum over the samples of the swept clearance, capped at the margin
        (a clear candidate gets exactly the margin; a colliding one an upper bound of its
        deepest swept contact found), and the violation
        ``fraction of samples in contact + (margin - that) / 0.05`` (>= 1e-3 in contact).
        """
        model = self.cell.collision_model
        margin = model.margin
        poses, offs, sw, anchor, swa = self._sweeps(q, K)
        M = len(poses)
        open_ = np.ones(M, dtype=bool)  # samples not proven clear yet
        if near is not None:
            # sample k of K_i -> the near sample nearest k / (K_i - 1) of its motion
            k = np.arange(M) - np.repeat(offs[:-1], K)
            frac = k / np.maximum(np.repeat(K, K) - 1, 1)
            j = np.rint(frac * (len(near.low) - 1)).astype(np.int64)
            delta = model.motion_deltas(near.poses, poses, j, validate=False, per_motion=True)
            need = margin + np.max(delta + sw - near.sw[j], axis=1)
            open_ = near.low[j] < need

        def check(idx: NDArray[np.int64], sweep: Array) -> Any:
            return model.check(
                poses,
                self.precise,
                exact=False,
                at_least=margin,
                sweep=sweep,
                validate=False,
                exact_boxes=False,
                sweep_per_motion=True,
                rows=idx,
            )

        A = np.flatnonzero(anchor == np.arange(M))
        if not open_.all():  # only the anchors of samples left open
            wanted = np.zeros(M, dtype=bool)
            wanted[anchor[open_]] = True
            A = A[wanted[A]]
        redo = np.zeros(M, dtype=bool)
        redo[A[check(A, swa).collision]] = True
        fine = np.flatnonzero(redo[anchor] & open_)
        eff = np.full(M, margin)
        hit = np.zeros(M)
        if len(fine):
            rep = check(fine, sw)
            eff[fine] = np.minimum(rep.clearance_m, margin)
            hit[fine] = rep.collision
        cmin = np.minimum.reduceat(eff, offs[:-1])
        frac = np.add.reduceat(hit, offs[:-1]) / K
        g = frac + (margin - cmin) / 0.05
        return cmin, np.where(frac > 0, np.maximum(g, 1e-3), g)

    def seeds(self) -> Array:
        """Structured starting candidates (k, n_var): ``extra_seeds`` first, then the
        straight joint-space line, and detours with its via-points lifted by 0.2-0.6 m and
        pulled 0.3-0.6 m towards the robot's axis, each at the line's timing and 1.5 times it."""
        base = self.x0()
        if not self.p:
            return np.stack([base, np.clip(base * 1.5, self.xl, self.xu)])
        xyz, w = self.split(base)
        out = [base]
        for dz, pull in (
            (0.2, 0.0),
            (0.4, 0.0),
            (0.6, 0.0),
            (0.0, 0.3),
            (0.3, 0.3),
            (0.0, 0.6),
            (0.3, 0.6),
        ):
            v = xyz[0].copy()
            v[:, 2] += dz
            r = np.linalg.norm(v[:, :2], axis=1, keepdims=True)
            v[:, :2] *= np.maximum(r - pull, 0.3) / np.maximum(r, 1e-9)
            for scale in (1.0, 1.5):
                out.append(np.concatenate([v.ravel(), w[0] * scale]))
        return np.clip(np.vstack([self.extra_seeds, np.stack(out)]), self.xl, self.xu)

    def seed_from_path(self, traj: PiecewisePolynomial) -> Array:
        """A candidate (n_var,) whose via-points lie on a given (unbatched) trajectory's lead
        point path at evenly spaced times, with its duration split evenly."""
        T = float(traj.duration)
        t = T * np.arange(1, self.p + 1) / (self.p + 1)
        q = traj.sample(t).q
        xyz = self.cell.lead_point(q, self.lead)
        w = np.full(self.p + 1, T / (self.p + 1))
        return np.clip(np.concatenate([xyz.ravel(), w]), self.xl, self.xu)

    def x0(self) -> Array:
        """A sound initial candidate: via-points on the joint-space line, slow feasible timing."""
        lim = self.robot.limits
        dq = np.abs(self.q_goal - self.q_start)
        T = float(
            np.max(
                np.maximum.reduce(
                    [1.875 * dq / lim.velocity, np.sqrt(5.7735 * dq / lim.acceleration)]
                )
            )
        )
        T = max(T * 1.2, self.w_bounds[0] * (self.p + 1))
        xyz = []
        for i in range(self.p):
            s = (i + 1) / (self.p + 1)
            q = self.q_start + s * (self.q_goal - self.q_start)
            xyz.append(self.cell.lead_point(q, self.lead))
        w = np.full(self.p + 1, T / (self.p + 1))
        x = np.concatenate([np.ravel(xyz), w]) if self.p else w
        return np.clip(x, self.xl, self.xu)
