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
5. collision (eq. 6.6 and the precise phase): (margin + sweep - clearance) / margin_scale.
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


class PlanProblem:
    COARSE = 4
    """Decode and evaluate candidate trajectories for one transfer.

    ``COARSE``: the stride of the coarse collision pass (see :meth:`evaluate`).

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
    """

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
        lim = self.robot.limits
        self._span = lim.upper - lim.lower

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
        q_via = np.empty((pop, self.p, self.n))
        reach = np.ones((pop, self.p), dtype=bool)
        ref = np.broadcast_to(self.q_start, (pop, self.n))
        for i in range(self.p):
            T = self.cell.flange_from_lead(xyz[:, i], self.R_via[i], self.lead)
            q, ok = self.robot.ik_nearest_batch(T, ref)
            if self.orientation == "joint" and self.lead == "wrist":
                # the wrist centre depends on joints 1-3 only: keep them, and let the wrist
                # joints follow the straight joint-space line from start to goal
                s_i = (i + 1) / (self.p + 1)
                q = q.copy()
                q[:, 3:] = self.q_start[3:] + s_i * (self.q_goal[3:] - self.q_start[3:])
            q_via[:, i] = q
            reach[:, i] = ok
            # keep the branch: the next via-point's reference is this one (or the start)
            ref = np.where(ok[:, None], q, ref)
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

    def evaluate(self, X: Array) -> dict[str, Array]:
        """F (pop,), G (pop, 6), and the terms, for a population X (pop, n_var)."""
        d = self.decode(X)
        pop = len(d.w)
        self.evaluations += pop
        time, jerk = self.objective_terms(d.traj)
        lim = self.robot.limits
        G = np.zeros((pop, self.n_constr))
        G[:, 0] = (~d.reach_ok).sum(axis=1).astype(float)
        pk = d.traj.peaks()
        G[:, 2] = np.max(pk.qd / lim.velocity, axis=-1) - 1.0
        G[:, 3] = np.max(pk.qdd / lim.acceleration, axis=-1) - 1.0
        # Each candidate is sampled on its own grid of step <= dt (K_i samples, so that its
        # constraints do not depend on the other candidates of the batch), padded to the
        # batch's longest grid by repeating its last sample; padding is never checked.
        T = d.traj.duration
        Ki = np.ceil(T / self.dt).astype(np.int64) + 1
        Kmax = int(Ki.max())
        k = np.arange(Kmax)
        valid = k[None, :] < Ki[:, None]  # (pop, Kmax)
        t = np.minimum(k[None, :], Ki[:, None] - 1) * (T / (Ki - 1))[:, None]
        s = d.traj.sample(t)
        over = np.maximum(s.q - lim.upper, lim.lower - s.q) / self._span
        G[:, 1] = over.max(axis=(1, 2))
        rows, cols = np.nonzero(valid)
        tau = self.robot.inverse_dynamics(s.q[rows, cols], s.qd[rows, cols], s.qdd[rows, cols])
        ratio = np.zeros((pop, Kmax))
        ratio[rows, cols] = (np.abs(tau) / lim.torque).max(axis=1)
        G[:, 4] = ratio.max(axis=1) - 1.0
        if not self.collision:
            G[:, 5] = -1.0
            F = self.objective(time, jerk)
            return {"F": F, "G": G, "time": time, "jerk": jerk, "clearance": np.full(pop, np.nan)}
        # Cheap constraints first: a candidate already out of reach or beyond the velocity or
        # acceleration limits skips the collision test and gets a fixed collision violation
        # of 1 (its other violations still rank it among the infeasible).
        todo = np.ones(pop, dtype=bool)
        if self.cheap_first:
            todo = (G[:, 0] <= 0) & (G[:, 2] <= 0) & (G[:, 3] <= 0)
        clear = np.full(pop, np.nan)
        G[:, 5] = 1.0
        sel = valid & todo[:, None]
        if sel.any():
            r_i, c_i = np.nonzero(sel)
            frames = self.robot.link_frames(s.q[r_i, c_i], self.cell.base)
            # Between two samples a body point moves at most about the TCP's displacement (the
            # tool is the farthest body from the base); half of it is added to the margin so
            # that a contact between samples is not missed. The dense 1 ms check decides.
            tcp = np.full((pop, Kmax, 3), np.nan)
            tcp[r_i, c_i] = (frames[:, -1] @ self.cell.tool.tcp)[:, :3, 3]
            step = np.linalg.norm(np.diff(tcp, axis=1), axis=-1)
            sweep = np.max(np.where(np.isnan(step), 0.0, step), axis=1) * 0.5
            need = self.cell.margin + sweep
            # Feasibility needs every sample at least `need` away; above that the exact
            # clearance does not change the ranking (feasible candidates compete on F alone).
            # Coarse to fine: every COARSE-th sample is checked first; a fine sample whose
            # TCP path distance D to its coarse neighbour leaves that neighbour's proven
            # clearance (a lower bound, see `lower`) minus D >= need is certified without a
            # check (the TCP displacement bounds the bodies' as above); only the others are
            # checked.
            m = self.COARSE
            cum = np.zeros((pop, Kmax))
            cum[:, 1:] = np.cumsum(np.where(np.isnan(step), 0.0, step), axis=1)
            j = np.minimum(np.round(k / m).astype(np.int64) * m, Kmax - 1)  # coarse neighbour
            j = np.minimum(j[None, :], Ki[:, None] - 1)  # (pop, Kmax)
            D = np.abs(cum - np.take_along_axis(cum, j, axis=1))
            coarse = sel & (((k % m) == 0)[None, :] | (k[None, :] == Ki[:, None] - 1))
            Dmax = np.zeros((pop, Kmax))
            np.maximum.at(Dmax, (np.nonzero(sel)[0], j[sel]), D[sel])
            pos = np.full((pop, Kmax), -1, dtype=np.int64)
            pos[r_i, c_i] = np.arange(len(r_i))
            cl = np.full((pop, Kmax), np.inf)
            hit = np.zeros((pop, Kmax), dtype=bool)
            model = self.cell.collision_model
            band, tol = model.exact_band, model.tolerance

            def lower(c: Array, q: Array) -> Array:
                # A proven lower bound of the true clearance from a query's answer: exact
                # below the model's exact band; above it the truth is at least the band, and
                # at least min(q, c - tol) (c is an upper bound within tol).
                return np.where(c < band, c, np.maximum(band, np.minimum(q, c - tol)))

            rc, cc = np.nonzero(coarse)
            fr = frames[pos[rc, cc]]
            q_c = need[rc] + Dmax[rc, cc]
            rep = self.cell.check_frames(fr, precise=self.precise, exact=False, at_least=q_c)
            cl[rc, cc] = lower(rep.clearance_m, q_c)
            hit[rc, cc] = rep.collision
            bound = np.take_along_axis(cl, j, axis=1) - D
            rest = sel & ~coarse & ~(bound >= need[:, None])
            rf, cf = np.nonzero(rest)
            if len(rf):
                rep = self.cell.check_frames(
                    frames[pos[rf, cf]], precise=self.precise, exact=False, at_least=need[rf]
                )
                cl[rf, cf] = lower(rep.clearance_m, need[rf])
                hit[rf, cf] = rep.collision
            certified = sel & ~coarse & ~rest
            cl[certified] = bound[certified]
            idx = np.flatnonzero(todo)
            cmin = cl[idx].min(axis=1)
            clear[idx] = cmin
            # violation: the fraction of samples in contact, plus the missing clearance
            frac = hit[idx].sum(axis=1) / Ki[idx]
            G[idx, 5] = frac + (need[idx] - cmin) / 0.05
            G[idx, 5] = np.where(frac > 0, np.maximum(G[idx, 5], 1e-3), G[idx, 5])
        F = self.objective(time, jerk)
        return {
            "F": F,
            "G": G,
            "time": time,
            "jerk": jerk,
            "clearance": clear,
        }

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
