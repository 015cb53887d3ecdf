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
from cloudtraj.trajectory.profiles import QUINTIC_PEAK_ACCELERATION_4DP as _KA
from cloudtraj.trajectory.profiles import QUINTIC_PEAK_VELOCITY as _KV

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
    dt : float, s — sample step (in time) of the torque and position constraints
    path_step : float, rad — the collision samples' spacing along the path, as the largest
        joint displacement between them (see :meth:`path_counts`); they are placed by path
        progress, not by time, and refined where a step exceeds its slack
    refine_levels : int — levels of that refinement (0: none)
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
        path_step: float = 0.02,
        refine_levels: int = 1,
        via_space: str = "cartesian",
        joint_margin: float = 0.8,
    ) -> None:
        if not 0.0 <= alpha <= 1.0:  # False for NaN too
            raise InputError("alpha must lie in [0, 1]", field="alpha", value=alpha)
        if not (dt > 0 and np.isfinite(dt)):
            raise InputError("dt must be a finite number > 0 (s)", field="dt", value=dt)
        if not (path_step > 0 and np.isfinite(path_step)):
            raise InputError(
                "path_step must be a finite number > 0 (rad)", field="path_step", value=path_step
            )
        if not 0 <= refine_levels <= 20:
            raise InputError(
                "refine_levels must lie in 0..20", field="refine_levels", value=refine_levels
            )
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
        self.path_step = float(path_step)
        self.refine_levels = int(refine_levels)
        if via_space not in ("cartesian", "joint"):
            raise InputError("must be 'cartesian' or 'joint'", field="via_space", value=via_space)
        self.via_space = via_space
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
        if via_space == "joint":
            # joint-space via-points: a box around the start and goal, within the bounds
            lim = self.robot.limits
            span = np.stack([self.q_start, self.q_goal])
            self.via_box = np.stack(
                [
                    np.maximum(lim.lower, span.min(0) - joint_margin),
                    np.minimum(lim.upper, span.max(0) + joint_margin),
                ]
            )
        lo = [*np.tile(self.via_box[0], self.p), *[self.w_bounds[0]] * (self.p + 1)]
        hi = [*np.tile(self.via_box[1], self.p), *[self.w_bounds[1]] * (self.p + 1)]
        self.xl = np.asarray(lo, dtype=float)
        self.xu = np.asarray(hi, dtype=float)
        self.n_var = self.xl.size
        self.n_constr = len(CONSTRAINTS)
        self.evaluations = 0
        self._shared: Any = None
        self._near: _Near | None = None  # the last near candidate's samples and clearances

    # ------------------------------------------------------------------ decoding
    @property
    def via_dim(self) -> int:
        """Decision variables per via-point: 3 (lead point xyz, m) or n (joints, rad)."""
        return self.n if self.via_space == "joint" else 3

    def split(self, X: Array) -> tuple[Array, Array]:
        """Via-points (pop, p, via_dim) and intervals (pop, p + 1) of candidates X."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        k = self.via_dim
        return X[:, : k * self.p].reshape(len(X), self.p, k), X[:, k * self.p :]

    def via_joints(self, xyz: Array) -> tuple[Array, NDArray[np.bool_]]:
        """Joints (pop, p, n) and reachability (pop, p) of lead-point via-points xyz
        (pop, p, 3), m, with the flange orientation of ``orientation``."""
        pop = len(xyz)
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
        return q_via, reach

    def decode(self, X: Array) -> Decoded:
        from cloudtraj.trajectory.bspline import QuinticBSpline
        from cloudtraj.trajectory.profiles import Quintic, SexticVia, TwoQuintics

        v, w = self.split(X)
        pop = len(w)
        if self.via_space == "joint":
            q_via = np.ascontiguousarray(v)
            reach = np.ones((pop, self.p), dtype=bool)
            xyz = self.cell.lead_point(q_via, self.lead) if self.p else v[..., :3]
        else:
            xyz = v
            q_via, reach = self.via_joints(xyz)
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
            sub = traj if todo.all() else traj[todo]
            Kp = self.path_counts(d.q_via[todo])
            qp = self._path_samples(sub, Kp)
            # (point distances only: the boxes of eq. 6.6 alone decide by another rule)
            ref = None if near is None or not self.precise else self._near_samples(near)
            clear[todo], G[todo, 5] = self._collision(qp, Kp, ref, sub)
        return {"F": F, "G": G, "time": time, "jerk": jerk, "clearance": clear}

    def path_counts(self, q_via: Array) -> NDArray[np.int64]:
        """Collision samples per candidate, from its geometric path alone: (C,) int.

        ``1 + ceil(L / path_step)`` (at least 9, at most 4,001), where L (rad) is the sum
        over the path's legs (start, via-points, goal) of the largest joint displacement.
        It does not depend on the timing, so a candidate and the same path traversed at
        another speed get the same samples (see :meth:`_collision`).

        q_via : (C, p, n) float, rad
        """
        q_via = np.asarray(q_via, dtype=float)
        C = len(q_via)
        wp = np.concatenate(
            [
                np.broadcast_to(self.q_start, (C, 1, self.n)),
                q_via,
                np.broadcast_to(self.q_goal, (C, 1, self.n)),
            ],
            axis=1,
        )
        L = np.abs(np.diff(wp, axis=1)).max(axis=2).sum(axis=1)
        return (1 + np.clip(np.ceil(L / self.path_step), 8, 4000)).astype(np.int64)

    def _path_samples(self, traj: PiecewisePolynomial, Kp: NDArray[np.int64]) -> Array:
        """Positions (sum Kp, n) of each candidate at ``Kp[c]`` evenly spaced fractions of
        its motion (not times), stored one candidate after the other."""
        offs = np.zeros(len(Kp) + 1, dtype=np.int64)
        np.cumsum(Kp, out=offs[1:])
        cand = np.repeat(np.arange(len(Kp), dtype=np.int64), Kp)
        k = np.arange(int(offs[-1])) - offs[:-1][cand]
        u = k / (Kp[cand] - 1.0)
        return self._positions(traj, cand, u)

    def _positions(self, traj: PiecewisePolynomial, cand: NDArray[np.int64], u: Array) -> Array:
        from cloudtraj.planning._kernels import fraction_positions

        coeffs = np.ascontiguousarray(traj.coeffs).reshape((-1,) + traj.coeffs.shape[-3:])
        breaks = np.ascontiguousarray(traj.breaks).reshape(-1, traj.breaks.shape[-1])
        q = np.empty((len(u), self.n))
        fraction_positions(coeffs, breaks, cand, np.ascontiguousarray(u), q)
        return q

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
        K = self.path_counts(d.q_via)
        q = self._path_samples(d.traj, K)
        poses, _, sw, _, _ = self._sweeps(q, K)
        from cloudtraj.geometry.collision import Query

        model = self.cell.collision_model
        # below the exact band (margin + tolerance) a clearance under `top` is exact, and
        # one at or above it means at least `top` (CollisionModel's guarantees)
        top = min(model.margin + self.NEAR_MARGIN, model.exact_band)
        spec = Query(
            precise=self.precise, exact=False, at_least=top, sweep=sw, validate=False,
            exact_boxes=False, sweep_per_motion=True,
        )  # fmt: skip
        rep = model.query(poses, spec)
        # nothing is proven at a sample in contact (its clearance is only an upper bound)
        low = np.where(rep.collision, -np.inf, np.minimum(rep.clearance_m, top))
        self._near = _Near(key, poses, sw, low)
        return self._near

    def _collision(
        self,
        q: Array,
        K: NDArray[np.int64],
        near: _Near | None = None,
        traj: PiecewisePolynomial | None = None,
    ) -> tuple[Array, Array]:
        """Swept clearance and violation (each (C,)) of C candidates whose path samples q
        (sum K, n; evenly spaced fractions of each motion, see :meth:`_path_samples`) are
        stored one candidate after the other; ``traj`` (batch (C,)) are their trajectories.

        A sample is clear when every checked pair is at least ``margin + sw_p`` apart, with
        ``sw_p`` half the larger of the pair's relative displacements (``pair_steps``) to
        the neighbouring samples: then the chord between two clear samples is clear too
        (the dense 1 ms verification decides on the real, curved motion). Coarse to fine:
        every ``COARSE``-th sample (an anchor) is checked first with the sweep grown by the
        path to the samples it anchors (``anchor_sweeps``); when that passes, they are all
        proven clear without a check; otherwise each of them is checked with its own sweep.
        Only "at least the margin" is asked of the kernel, so a clear sample costs only the
        proof of it, and a colliding one stops at the first contact.

        **The verdict belongs to the path, not the clock.** The samples are placed by path
        progress (their count from the path's joint displacement, :meth:`path_counts`),
        and a sample that fails only because its sweep exceeds its slack above the margin
        is not a contact: the motion around it is cut (:meth:`_refine`) into as many pieces
        as its slack needs for the steps to fit (at most ``MAX_SPLIT`` a side, for
        ``refine_levels`` levels; a sample still open then counts as a contact, so the rule
        is conservative). A sample whose pair is closer than the margin even
        without the sweep is a contact and is not refined. So the verdict of a candidate
        and of the same path traversed at any other speed are the same, and a path is
        called clear only if it is clear, chord by chord, at samples whose steps its
        clearances cover.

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

        A = np.flatnonzero(anchor == np.arange(M))
        if not open_.all():  # only the anchors of samples left open
            wanted = np.zeros(M, dtype=bool)
            wanted[anchor[open_]] = True
            A = A[wanted[A]]
        redo = np.zeros(M, dtype=bool)
        redo[A[self._check(poses, A, swa).collision]] = True
        fine = np.flatnonzero(redo[anchor] & open_)
        eff = np.full(M, margin)
        hit = np.zeros(M)
        refined = None
        if len(fine):
            rep = self._check(poses, fine, sw)
            bad = fine[rep.collision]
            c_bad = np.asarray(rep.clearance_m)[rep.collision]
            eff[bad] = np.minimum(c_bad, margin)
            hit[bad] = 1.0
            if traj is not None and self.refine_levels and len(bad):
                # a contact even without the sweep is final; the others may only need
                # finer steps: their candidates' motions are subdivided around them
                hard, _ = self._unswept(poses, bad, np.zeros(len(bad)))
                cand = np.repeat(np.arange(len(K)), K)
                soft = np.isin(cand[bad], cand[bad[~hard]])  # failures of refined candidates
                if soft.any():
                    sb = bad[soft]
                    refined = self._refine(
                        traj, cand[sb], sb - offs[cand[sb]], hard[soft], c_bad[soft], K, poses, sw
                    )
        cmin = np.minimum.reduceat(eff, offs[:-1])
        frac = np.add.reduceat(hit, offs[:-1]) / K
        if refined is not None:  # the refined candidates' verdicts replace their level-0 ones
            cs, frac[cs], cmin[cs] = refined
        g = frac + (margin - cmin) / 0.05
        return cmin, np.where(frac > 0, np.maximum(g, 1e-3), g)

    def _check(
        self,
        poses: Array,
        rows: NDArray[np.int64],
        sweep: Array | None,
        at_least: float | Array | None = None,
    ) -> Any:
        """The search's question to the kernel: is each row at least the margin plus its
        per-motion ``sweep`` clear? (``at_least``: as in ``collision.Query``, default
        the margin.)"""
        from cloudtraj.geometry.collision import Query

        model = self.cell.collision_model
        return model.query(
            poses,
            Query(
                precise=self.precise,
                exact=False,
                at_least=model.margin if at_least is None else at_least,
                sweep=sweep,
                validate=False,
                exact_boxes=False,
                sweep_per_motion=True,
                rows=rows,
            ),
        )

    def _unswept(
        self, poses: Array, rows: NDArray[np.int64], reach: Array
    ) -> tuple[NDArray[np.bool_], Array]:
        """Contact and clearance of ``rows`` without sweep: (len(rows),) bool and float, m.

        The clearance is exact where it is below ``margin + reach`` (reach (len(rows),),
        m, >= 0), and at least that elsewhere; for a contact it is only an upper bound."""
        rep = self._check(poses, rows, None, self.cell.collision_model.margin + reach)
        return np.asarray(rep.collision), np.asarray(rep.clearance_m)

    MAX_SPLIT = 8  # most pieces one interval is cut into at one level of refinement

    def _refine(
        self, traj: PiecewisePolynomial, cand: NDArray[np.int64], k: NDArray[np.int64],
        hard: NDArray[np.bool_], c: Array, K: NDArray[np.int64], poses0: Array, sw0: Array,
    ) -> tuple[NDArray[np.int64], Array, Array]:  # fmt: skip
        """Subdivide motions around samples that failed their swept check.

        ``cand`` (F,) and ``k`` (F,): the candidate (index in ``traj``'s batch) and the
        sample (of that candidate's ``K[cand]`` evenly spaced ones) of each failure, ``hard``
        (F,) whether it is a contact even without the sweep and ``c`` (F,) its swept
        clearance, m;
        ``poses0`` (sum K, B, 4, 4) and ``sw0`` (sum K, m): the level-0 body poses and the
        sweeps the other samples were proven with.

        Each level first measures each open sample's clearance without its sweep: a sample
        closer than the margin is a contact and is final. Otherwise its slack s above the
        margin tells how finely the intervals on both sides must be cut for the steps to
        fit in it: an interval of step delta is cut into ``ceil(delta / (1.6 s))`` pieces
        (at most ``MAX_SPLIT``; a sample that needs more counts as a contact). The new
        samples, the open ones and every sample proven before whose sweep has grown are
        then checked with their new sweeps, so that at the end each sample is proven with
        its final neighbours. After ``refine_levels`` levels the samples still open count
        as contacts.

        Returns
        -------
        cs : (R,) int — the refined candidates
        frac : (R,) float — the fraction of the candidate's samples in contact at the end
        c_min : (R,) float, m — the least swept clearance among them, capped at the margin
        """
        robot, cell = self.robot, self.cell
        model = cell.collision_model
        margin = model.margin
        cs, inv = np.unique(cand, return_inverse=True)
        R = len(cs)
        Kc = K[cs]
        offs = np.zeros(R + 1, dtype=np.int64)
        np.cumsum(Kc, out=offs[1:])
        own = np.repeat(np.arange(R), Kc)
        local = np.arange(int(offs[-1])) - offs[:-1][own]
        u = local / (Kc[own] - 1.0)
        start = np.zeros(len(K) + 1, dtype=np.int64)
        np.cumsum(K, out=start[1:])
        src = start[:-1][cs][own] + local
        poses = poses0[src]
        sw_ok = sw0[src]  # the sweep each proven sample was proven with
        sw = sw_ok.copy()
        status = np.ones(len(u), dtype=np.int8)  # 1 proven, 0 open, 2 contact
        status[offs[:-1][inv] + k] = np.where(hard, 2, 0)
        last = np.full(len(u), margin)  # the latest swept clearance of each failing sample
        last[offs[:-1][inv] + k] = np.minimum(c, margin)
        for _ in range(self.refine_levels):
            op = np.flatnonzero(status == 0)
            if not len(op):
                break
            # steps (max over motions) to the next sample of the same motion
            nxt = np.zeros(len(u))
            if len(u) > 1:
                st = model.pair_steps(poses, validate=False, per_motion=True).max(
                    axis=1, initial=0.0
                )
                nxt[:-1] = np.where(own[1:] == own[:-1], st, 0.0)
            reach = 2.0 * sw[op].max(axis=1, initial=0.0)
            hit, c0 = self._unswept(poses, op, reach)
            last[op[hit]] = np.minimum(c0[hit], margin)
            status[op[hit]] = 2
            op, c0 = op[~hit], c0[~hit]
            slack = np.maximum(c0 - margin, 0.0)
            # pieces wanted for the interval on each side (its left end's index)
            want = np.ones(len(u), dtype=np.int64)
            left = op > 0
            left &= own[np.maximum(op - 1, 0)] == own[op]
            right = op < len(u) - 1
            right &= own[np.minimum(op + 1, len(u) - 1)] == own[op]
            with np.errstate(divide="ignore", invalid="ignore"):
                nl = np.ceil(nxt[np.maximum(op - 1, 0)] / (1.6 * slack))
                nr = np.ceil(nxt[op] / (1.6 * slack))
            nl = np.where(left, nl, 1.0)
            nr = np.where(right, nr, 1.0)
            over = (nl > self.MAX_SPLIT) | (nr > self.MAX_SPLIT) | ~np.isfinite(nl + nr)
            status[op[over]] = 2
            last[op[over]] = margin
            keep = ~over
            np.maximum.at(
                want, op[keep & left] - 1, np.maximum(nl[keep & left], 2).astype(np.int64)
            )
            np.maximum.at(want, op[keep & right], np.maximum(nr[keep & right], 2).astype(np.int64))
            cut = np.flatnonzero(want > 1)
            if len(cut):
                reps = want[cut] - 1
                i = np.repeat(cut, reps)
                j = np.arange(int(reps.sum())) - np.repeat(np.cumsum(reps) - reps, reps) + 1
                u_new = u[i] + (u[i + 1] - u[i]) * (j / np.repeat(want[cut], reps))
                o_new = own[i]
                q_new = self._positions(traj, cs[o_new], u_new)
                p_new = robot.link_frames(q_new, cell.base, which=cell.body_frames)
                n_new = len(u_new)
                own = np.concatenate([own, o_new])
                u = np.concatenate([u, u_new])
                poses = np.concatenate([poses, p_new])
                status = np.concatenate([status, np.zeros(n_new, dtype=np.int8)])
                sw_ok = np.concatenate([sw_ok, np.full((n_new, sw_ok.shape[1]), np.inf)])
                last = np.concatenate([last, np.full(n_new, margin)])
                order = np.lexsort((u, own))
                own, u, poses, status = own[order], u[order], poses[order], status[order]
                sw_ok, last = sw_ok[order], last[order]
            steps = model.pair_steps(poses, validate=False, per_motion=True)  # (N - 1, m)
            steps = np.where((own[1:] == own[:-1])[:, None], steps, 0.0)
            sw = np.zeros(sw_ok.shape)
            sw[1:] = 0.5 * steps
            sw[:-1] = np.maximum(sw[:-1], 0.5 * steps)
            grown = (status == 1) & np.any(sw > sw_ok, axis=1)
            todo = np.flatnonzero((status == 0) | grown)
            rep = self._check(poses, todo, sw)
            col = np.asarray(rep.collision)
            ok = todo[~col]
            status[ok] = 1
            sw_ok[ok] = sw[ok]
            fail = todo[col]
            status[fail] = 0
            last[fail] = np.minimum(np.asarray(rep.clearance_m)[col], margin)
        bad = status != 1
        frac = np.bincount(own[bad], minlength=R) / np.bincount(own, minlength=R)
        c_min = np.full(R, margin)
        np.minimum.at(c_min, own[bad], last[bad])
        return cs, frac, c_min

    def seeds(self) -> Array:
        """Structured starting candidates (k, n_var): the straight joint-space line, and
        detours with its via-points lifted by 0.2-0.6 m and pulled 0.3-0.6 m towards the
        robot's axis, each at the line's timing and 1.5 times it (in joint space, the
        detours' via-points are their IK solutions where reachable). A warm start's
        candidates go to :func:`~cloudtraj.planning.optimize.genetic_search` as ``seeds``."""
        base = self.x0()
        if not self.p:
            return np.stack([base, np.clip(base * 1.5, self.xl, self.xu)])
        _, w = self.split(base)
        xyz = self.decode(base[None]).xyz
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
            if self.via_space == "joint":
                q, ok = self.via_joints(v[None])
                if not ok.all():
                    continue
                v = q[0]
            for scale in (1.0, 1.5):
                out.append(np.concatenate([v.ravel(), w[0] * scale]))
        return np.clip(np.stack(out), self.xl, self.xu)

    def seed_from_path(self, traj: PiecewisePolynomial) -> Array:
        """A candidate (n_var,) whose via-points lie on a given (unbatched) trajectory's path
        at evenly spaced times (its joints, or its lead point), with its duration split
        evenly. In joint space a B-spline so seeded reproduces a smooth trajectory closely
        (a sextic to about 1e-4 rad with 4 via-points, at a slightly lower jerk)."""
        T = float(traj.duration)
        t = T * np.arange(1, self.p + 1) / (self.p + 1)
        q = traj.sample(t).q
        v = q if self.via_space == "joint" else self.cell.lead_point(q, self.lead)
        w = np.full(self.p + 1, T / (self.p + 1))
        return np.clip(np.concatenate([v.ravel(), w]), self.xl, self.xu)

    def x0(self) -> Array:
        """A sound initial candidate: via-points on the joint-space line, slow feasible timing."""
        lim = self.robot.limits
        dq = np.abs(self.q_goal - self.q_start)
        T = float(
            np.max(
                np.maximum.reduce([_KV * dq / lim.velocity, np.sqrt(_KA * dq / lim.acceleration)])
            )
        )
        T = max(T * 1.2, self.w_bounds[0] * (self.p + 1))
        v = []
        for i in range(self.p):
            s = (i + 1) / (self.p + 1)
            q = self.q_start + s * (self.q_goal - self.q_start)
            v.append(q if self.via_space == "joint" else self.cell.lead_point(q, self.lead))
        w = np.full(self.p + 1, T / (self.p + 1))
        x = np.concatenate([np.ravel(v), w]) if self.p else w
        return np.clip(x, self.xl, self.xu)
