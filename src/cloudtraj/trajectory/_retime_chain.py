"""Exact time-optimal jerk-limited segments chained through waypoint states (Ruckig).

Given the position, velocity and acceleration at every waypoint, the fastest motion
between two consecutive waypoints under ``|q̇| ≤ v``, ``|q̈| ≤ a``, ``|q⃛| ≤ j`` (all joints
arriving together) is Ruckig's (Berscheid & Kröger, *Jerk-limited real-time trajectory
generation with arbitrary target states*, RSS 2021): per joint a piecewise constant jerk
profile of at most 7 phases (plus a braking pre-phase when the start state would leave the
limits). Chaining those segments gives the minimum-time trajectory *for those waypoint
states*; :func:`improve_states` then moves the interior states to shorten the chain.

The chain is a :class:`~cloudtraj.trajectory.piecewise.PiecewisePolynomial` of degree 3
on the union of every joint's phase boundaries (C², jerk piecewise constant).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cloudtraj.trajectory.piecewise import PiecewisePolynomial

__all__ = ["Chain"]

#: The pattern search stops when every step is below this fraction of its limit.
TOL = 1e-3

FloatArray = NDArray[np.float64]


class Chain:
    """Ruckig segments through the waypoints ``q`` (m, n) under the limits ``lim`` (3, n)."""

    def __init__(self, q: FloatArray, lim: FloatArray) -> None:
        import ruckig

        self.q, self.lim = q, lim
        m, n = q.shape
        self.m, self.n = m, n
        self._rk = ruckig
        self.otg = ruckig.Ruckig(n)
        self.inp = ruckig.InputParameter(n)
        self.traj = ruckig.Trajectory(n)
        self.qlist = [row.tolist() for row in q]
        self.calls = 0
        self._set_lim = -1
        self.set_slow(np.ones(m - 1))

    def set_slow(self, lam: FloatArray) -> None:
        """Slow segment i by ``lam[i]`` ≥ 1: its limits become V/λ, A/λ², J/λ³ (a
        waypoint's state must suit both its segments: the slower one's limits)."""
        self.slow = np.asarray(lam, dtype=np.float64).copy()
        p = np.array([1.0, 2.0, 3.0])[:, None]
        self.seg_lim = [(self.lim / lam_i**p).tolist() for lam_i in self.slow]
        ends = np.concatenate([[self.slow[0]], np.maximum(self.slow[:-1], self.slow[1:]),
                               [self.slow[-1]]])  # fmt: skip
        self.wp_lim = [self.lim / lw**p for lw in ends]  # (m,) of (3, n)
        self.vlist = [(w[0] * (1.0 - 1e-12)).tolist() for w in self.wp_lim]
        self.alist = [w[1].tolist() for w in self.wp_lim]
        self.jlist = [w[2].tolist() for w in self.wp_lim]
        self.j2list = [(2.0 * w[2]).tolist() for w in self.wp_lim]
        self._uniform = bool(np.all(self.slow == self.slow[0]))
        self._set_lim = -1

    def _calc(self, i: int, x0: FloatArray, x1: FloatArray) -> bool:
        """Solve segment i from state x0 (n, 2: v, a) to x1; False if Ruckig refuses."""
        inp = self.inp
        if self._set_lim != i and not (self._uniform and self._set_lim >= 0):
            v, a, j = self.seg_lim[i]
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = v, a, j
            self._set_lim = i
        inp.current_position = self.qlist[i]
        inp.current_velocity = x0[:, 0].tolist()
        inp.current_acceleration = x0[:, 1].tolist()
        inp.target_position = self.qlist[i + 1]
        inp.target_velocity = x1[:, 0].tolist()
        inp.target_acceleration = x1[:, 1].tolist()
        self.calls += 1
        try:
            res = self.otg.calculate(inp, self.traj)
        except (RuntimeError, self._rk.RuckigError):
            return False
        return bool(res == self._rk.Result.Working or res == self._rk.Result.Finished)

    def safe_joint(self, i: int, j: int, v: float, a: float) -> bool:
        """Joint j's state (v, a) at waypoint i can be both left and reached within the
        limits: |a| ≤ A and the velocity after bringing a to zero at full jerk,
        v ± a|a|/(2J), within ±V."""
        V = self.vlist[i][j]
        over = a * abs(a) / (2.0 * self.jlist[i][j])
        return abs(a) <= self.alist[i][j] and abs(v + over) <= V and abs(v - over) <= V

    def safe_state(self, i: int, vs: list[float], accs: list[float]) -> bool:
        """:meth:`safe_joint` for every joint of waypoint i at once (vs, accs: (n,))."""
        for v, a, V, A, J2 in zip(
            vs, accs, self.vlist[i], self.alist[i], self.j2list[i], strict=True
        ):
            over = a * abs(a) / J2
            if abs(a) > A or abs(v + over) > V or abs(v - over) > V:
                return False
        return True

    def segment_time(self, i: int, x0: FloatArray, x1: FloatArray) -> float:
        """Minimum duration (s) of segment i between states x0 and x1 (n, 2); inf if none."""
        if not self._calc(i, x0, x1):
            return float("inf")
        return float(self.traj.duration)

    def times(self, X: FloatArray) -> FloatArray:
        """Segment durations (m-1,) for waypoint states X (m, n, 2) (v, a)."""
        return np.array([self.segment_time(i, X[i], X[i + 1]) for i in range(self.m - 1)])

    def _segment_pp(self, i: int, x0: FloatArray, x1: FloatArray) -> PiecewisePolynomial:
        if not self._calc(i, x0, x1):
            raise ValueError(f"ruckig found no segment {i} between the states")
        T = float(self.traj.duration)
        n = self.n
        phases: list[list[tuple[float, float, float, float, float]]] = []
        for d, prof in enumerate(self.traj.profiles[0]):
            rows: list[tuple[float, float, float, float, float]] = []
            t = 0.0
            for part in (prof.brake, getattr(prof, "accel", None)):
                if part is not None and part.duration > 0.0:
                    for k in range(2):
                        if part.t[k] > 0.0:
                            rows.append((t, part.p[k], part.v[k], part.a[k], part.j[k]))
                            t += part.t[k]
            for k in range(7):
                if prof.t[k] > 0.0:
                    rows.append((t, prof.p[k], prof.v[k], prof.a[k], prof.j[k]))
                    t += prof.t[k]
            if not rows:  # no motion at all
                rows.append((0.0, float(self.q[i, d]), 0.0, 0.0, 0.0))
            phases.append(rows)
        # Ruckig reaches its target to its position precision (about 1e-8): the end
        # error e is taken out by a rest-to-rest correction of jerk ±J_e on the segment's
        # quarters (+, -, -, +; displacement 2 J_e (T/4)³ = e), which keeps the position,
        # velocity and acceleration at both ends and the jerk piecewise constant.
        e = np.zeros(n)
        for d, rows in enumerate(phases):
            t0, p, v, a, jk = rows[-1]
            w = T - t0
            e[d] = self.q[i + 1, d] - (p + v * w + a * w**2 / 2.0 + jk * w**3 / 6.0)
        fix = bool(np.any(e != 0.0)) and T > 0.0
        quarters = np.array([0.0, 0.25 * T, 0.5 * T, 0.75 * T])
        extra = quarters[1:] if fix else np.zeros(0)
        starts = [r[0] for rows in phases for r in rows]
        cand = np.unique(np.concatenate([[0.0, T], starts, extra]))
        keep = [0.0]
        tol = 1e-12 * max(T, 1e-12)
        for tb in cand[1:]:
            if tb - keep[-1] > tol and tb < T - tol:
                keep.append(float(tb))
        keep.append(T)
        breaks = np.asarray(keep)
        left = breaks[:-1]
        mid = 0.5 * (breaks[:-1] + breaks[1:])
        S = left.shape[0]
        coeffs = np.zeros((S, n, 4))
        for d in range(n):
            tab = np.asarray(phases[d])  # (R, 5): start, p, v, a, j
            k = np.maximum(np.searchsorted(tab[:, 0], mid, side="right") - 1, 0)
            tau = left - tab[k, 0]
            p, v, a, jk = tab[k, 1], tab[k, 2], tab[k, 3], tab[k, 4]
            coeffs[:, d, 0] = p + v * tau + a * tau**2 / 2.0 + jk * tau**3 / 6.0
            coeffs[:, d, 1] = v + a * tau + jk * tau**2 / 2.0
            coeffs[:, d, 2] = (a + jk * tau) / 2.0
            coeffs[:, d, 3] = jk / 6.0
        if fix:
            h4 = 0.25 * T
            sgn = np.array([1.0, -1.0, -1.0, 1.0])
            st = np.zeros((4, 3))  # (p, v, a) per unit J_e at each quarter's start
            for k in range(3):
                p0, v0, a0 = st[k]
                jq = sgn[k]
                st[k + 1] = (p0 + v0 * h4 + a0 * h4**2 / 2 + jq * h4**3 / 6,
                             v0 + a0 * h4 + jq * h4**2 / 2, a0 + jq * h4)  # fmt: skip
            qk = np.clip(np.searchsorted(quarters, mid, side="right") - 1, 0, 3)
            w = left - quarters[qk]
            p0, v0, a0, jq = st[qk, 0], st[qk, 1], st[qk, 2], sgn[qk]
            c0 = p0 + v0 * w + a0 * w**2 / 2 + jq * w**3 / 6
            unit = np.stack([c0, v0 + a0 * w + jq * w**2 / 2, (a0 + jq * w) / 2, jq / 6], -1)
            Je = e / (2.0 * h4**3)  # (n,)
            coeffs += unit[:, None, :] * Je[None, :, None]
        coeffs[0, :, 0] = self.q[i]
        return PiecewisePolynomial._from_arrays(breaks, coeffs)

    def to_pp(self, X: FloatArray) -> tuple[PiecewisePolynomial, FloatArray]:
        """The chained trajectory for states X (m, n, 2) and its waypoint times (m,)."""
        br: list[FloatArray] = []
        cs: list[FloatArray] = []
        t0 = 0.0
        wt = [0.0]
        for i in range(self.m - 1):
            pp = self._segment_pp(i, X[i], X[i + 1])
            b = pp.breaks + t0
            br.append(b[:-1] if i < self.m - 2 else b)
            cs.append(pp.coeffs)
            t0 = float(b[-1])
            wt.append(t0)
        return PiecewisePolynomial._from_arrays(np.concatenate(br), np.concatenate(cs)), np.array(
            wt
        )

    def _seg(
        self, i: int, v0: list[float], a0: list[float], v1: list[float], a1: list[float]
    ) -> tuple[float, list[bool]]:
        """Segment i's time between (v0, a0) and (v1, a1) (lists), and per joint whether
        its state can change that time (it sets the duration, or the duration is not
        every joint's own minimum: a blocked interval). (inf, all True) if none."""
        inp = self.inp
        if self._set_lim != i and not (self._uniform and self._set_lim >= 0):
            v, a, j = self.seg_lim[i]
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = v, a, j
            self._set_lim = i
        inp.current_position = self.qlist[i]
        inp.current_velocity = v0
        inp.current_acceleration = a0
        inp.target_position = self.qlist[i + 1]
        inp.target_velocity = v1
        inp.target_acceleration = a1
        self.calls += 1
        try:
            res = self.otg.calculate(inp, self.traj)
        except (RuntimeError, self._rk.RuckigError):
            return float("inf"), [True] * self.n
        if not (res == self._rk.Result.Working or res == self._rk.Result.Finished):
            return float("inf"), [True] * self.n
        T = float(self.traj.duration)
        own = self.traj.independent_min_durations
        if T > max(own) * (1.0 + 1e-9):
            return T, [True] * self.n
        return T, [t >= T * (1.0 - 1e-3) for t in own]

    def improve_states(
        self, X: FloatArray, max_calls: int = 4000, tol: float = TOL
    ) -> tuple[FloatArray, FloatArray, bool, int]:
        """Coordinate pattern search on the interior states X (m, n, 2) for a shorter chain.

        Each interior waypoint's velocity and acceleration of one joint change two segment
        times only; a step is kept when the sum of those two drops. Joints that set
        neither segment's duration are skipped. Steps start at a tenth of the limit,
        double after a success and halve after a failure, down to ``tol`` of the limit
        (default :data:`TOL`).
        Deterministic. Returns (X, segment times, converged, sweeps): converged is False
        when the budget of ``max_calls`` Ruckig calls ran out first.
        """
        m, n = self.m, self.n
        S = [[X[i, :, 0].tolist(), X[i, :, 1].tolist()] for i in range(m)]
        segs = [self._seg(i, *S[i], *S[i + 1]) for i in range(m - 1)]
        T = [sg[0] for sg in segs]
        active = [sg[1] for sg in segs]
        if m <= 2 or not all(math.isfinite(t) for t in T):
            return X.copy(), np.array(T), True, 0
        lim2 = self.lim[:2].T.tolist()  # (n, 2)
        wlim = [w[:2].T.tolist() for w in self.wp_lim]  # per waypoint (n, 2)
        step = [[[0.1 * lim2[j][c] for c in range(2)] for j in range(n)] for _ in range(m)]
        floor = [[tol * lim2[j][c] for c in range(2)] for j in range(n)]
        rel = [[0.1, 0.1] for _ in range(m)]  # relative steps of the coupled moves
        glob = [0.1, 0.1]
        start = self.calls
        sweeps = 0
        conv = False
        while self.calls - start < max_calls:
            sweeps += 1
            moved = False
            # The most coupled move: every interior velocity (acceleration) scaled at once.
            for c in range(2):
                if glob[c] < tol:
                    continue
                total = sum(T)
                best_all = None
                for sgn in (1.0, -1.0):
                    f = 1.0 + sgn * glob[c]
                    S2 = [[S[i][0][:], S[i][1][:]] for i in range(m)]
                    for i in range(1, m - 1):
                        S2[i][c] = [x * f for x in S2[i][c]]
                    if not all(self.safe_state(i, S2[i][0], S2[i][1]) for i in range(1, m - 1)):
                        continue
                    segs2 = [self._seg(i, *S2[i], *S2[i + 1]) for i in range(m - 1)]
                    if sum(sg[0] for sg in segs2) < total - 1e-12 * total:
                        best_all = (S2, segs2)
                        break
                if best_all is None:
                    glob[c] *= 0.5
                else:
                    S = best_all[0]
                    T = [sg[0] for sg in best_all[1]]
                    active = [sg[1] for sg in best_all[1]]
                    glob[c] = min(2.0 * glob[c], 0.5)
                    moved = True
            for i in range(1, m - 1):
                # Coupled moves first: every joint's velocity (or acceleration) at the
                # waypoint scaled together (joints that share a segment's duration must
                # speed up together; one at a time none can).
                for c in range(2):
                    rs = rel[i][c]
                    if rs < tol:
                        continue
                    base = T[i - 1] + T[i]
                    best = None
                    for sgn in (1.0, -1.0):
                        f = 1.0 + sgn * rs
                        Y = [S[i][0][:], S[i][1][:]]
                        Y[c] = [x * f for x in Y[c]]
                        if not self.safe_state(i, Y[0], Y[1]):
                            continue
                        ta, acta = self._seg(i - 1, *S[i - 1], *Y)
                        tb, actb = self._seg(i, *Y, *S[i + 1])
                        if ta + tb < base - 1e-12 * base:
                            best = (Y, ta, tb, acta, actb)
                            break
                    if best is None:
                        rel[i][c] *= 0.5
                    else:
                        S[i], T[i - 1], T[i], active[i - 1], active[i] = best
                        rel[i][c] = min(2.0 * rs, 0.5)
                        moved = True
                for j in range(n):
                    for c in range(2):
                        st = step[i][j]
                        if st[c] < floor[j][c]:
                            continue
                        if not (active[i - 1][j] or active[i][j]):
                            st[c] *= 0.5
                            continue
                        base = T[i - 1] + T[i]
                        best = None
                        cur = S[i][c][j]
                        top = wlim[i][j][c]
                        for sgn in (1.0, -1.0):
                            val = cur + sgn * st[c]
                            if abs(val) > top:
                                val = top if val > 0.0 else -top
                            if val == cur:
                                continue
                            Y = [S[i][0][:], S[i][1][:]]
                            Y[c][j] = val
                            if not self.safe_joint(i, j, Y[0][j], Y[1][j]):
                                continue
                            ta, acta = self._seg(i - 1, *S[i - 1], *Y)
                            tb, actb = self._seg(i, *Y, *S[i + 1])
                            if ta + tb < base - 1e-12 * base:
                                best = (Y, ta, tb, acta, actb)
                                break
                        if best is None:
                            st[c] *= 0.5
                        else:
                            S[i], T[i - 1], T[i], active[i - 1], active[i] = best
                            st[c] = min(2.0 * st[c], 0.5 * lim2[j][c])
                            moved = True
            if (
                not moved
                and max(glob) < tol
                and all(rel[i][c] < tol for i in range(1, m - 1) for c in range(2))
                and all(
                    step[i][j][c] < floor[j][c]
                    for i in range(1, m - 1)
                    for j in range(n)
                    for c in range(2)
                )
            ):
                conv = True
                break
        Xo = np.array([[[S[i][0][j], S[i][1][j]] for j in range(n)] for i in range(m)])
        return Xo, np.array(T), conv, sweeps
