"""Dense verification of a joint trajectory: 1 ms sampling, precise collision, every limit.

A plan is called feasible only when this passes. Velocity and acceleration are also checked
exactly, from the polynomial peaks.

Verification fails closed: a NaN or inf anywhere (a sample of t, q, q', q'', a torque, a
limit ratio, a clearance, an exact peak) is a violation of its own, ``"non-finite"``, that
names the quantity and where it is, never a silent pass (``nan > limit`` is False).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Violation:
    """One failed constraint: what, where (time s, joint 1-based or pair), value and limit."""

    constraint: str
    time_s: float
    where: str
    value: float
    limit: float

    @property
    def ratio(self) -> float:
        return self.value / self.limit if self.limit else float("inf")

    def message(self) -> str:
        if self.constraint == "non-finite":
            at = "" if not np.isfinite(self.time_s) else f" at t = {self.time_s:.3f} s"
            return (
                f"non-finite {self.where}{at}: {self.value} (NaN or inf cannot be verified, "
                "so the plan is not feasible)"
            )
        unit = {
            "position": "rad",
            "velocity": "rad/s",
            "acceleration": "rad/s^2",
            "torque": "N m",
            "collision": "m clearance",
        }[self.constraint]
        if self.constraint == "collision":
            return (
                f"collision at t = {self.time_s:.3f} s: {self.where}, clearance "
                f"{self.value:.4f} m < margin {self.limit:.4f} m"
            )
        return (
            f"{self.constraint} at t = {self.time_s:.3f} s, {self.where}: |{self.value:.4g}| "
            f"{unit} exceeds {self.limit:.4g} {unit} ({100 * (self.ratio - 1):.2f} % over)"
        )


@dataclass(frozen=True)
class Verification:
    """Result of :func:`verify`. Ratios are per joint: peak |value| / limit."""

    feasible: bool
    collision_free: bool
    min_clearance_m: float
    velocity_ratio: Array
    acceleration_ratio: Array
    torque_ratio: Array
    position_ok: bool
    violations: list[Violation] = field(default_factory=list)
    dt: float = 0.001

    def summary(self) -> str:
        if self.feasible:
            return "feasible: every limit holds and no collision at 1 ms sampling"
        return "; ".join(v.message() for v in self.violations[:5])


def verify(
    cell: Any, t: Array, q: Array, qd: Array, qdd: Array, traj: Any = None, dt: float = 0.001
) -> Verification:
    """Check sampled states (K,) t, (K, n) q, qd, qdd against the cell's robot and machines.

    When ``traj`` (a profile) is given, velocity and acceleration peaks come from its exact
    ``peaks()`` as well as from the samples.
    """
    robot = cell.robot
    lim = robot.limits
    viols: list[Violation] = []
    tol = 1e-9
    n = robot.n_joints
    t = np.asarray(t, dtype=np.float64)
    samples = {
        name: np.asarray(v, dtype=np.float64) for name, v in (("q", q), ("qd", qd), ("qdd", qdd))
    }

    def time_at(k: int) -> float:
        return float(t[k]) if 0 <= k < t.size else float("nan")

    def non_finite(what: str, vals: Array, per_sample: bool = False) -> bool:
        """Record the first NaN/inf of ``vals``: (K, n) per sample and joint, (K,) per sample
        (``per_sample``) or (n,) per joint. True if there is one."""
        bad = ~np.isfinite(vals)
        if not bad.any():
            return False
        idx = np.unravel_index(int(np.argmax(bad)), vals.shape)
        v = float(vals[idx])
        if vals.ndim == 2:
            k, j = int(idx[0]), int(idx[1])
            where, tk = f"{what} (sample {k}, joint {j + 1})", time_at(k)
        elif per_sample:
            k = int(idx[0])
            where, tk = f"{what} (sample {k})", (float("nan") if what == "t" else time_at(k))
        else:
            where, tk = f"{what} (joint {int(idx[0]) + 1})", float("nan")
        count = int(bad.sum())
        if count > 1:
            where += f" and {count - 1} more"
        viols.append(Violation("non-finite", tk, where, v, float("nan")))
        return True

    # the samples themselves: nothing else can be judged on NaN or inf states
    bad_samples = non_finite("t", t.reshape(-1), per_sample=True)
    for name, arr in samples.items():
        bad_samples |= non_finite(name, arr)
    if bad_samples:
        unknown = np.full(n, np.nan)
        return Verification(
            feasible=False,
            collision_free=False,
            min_clearance_m=float("nan"),
            velocity_ratio=unknown,
            acceleration_ratio=unknown.copy(),
            torque_ratio=unknown.copy(),
            position_ok=False,
            violations=viols,
            dt=dt,
        )
    q, qd, qdd = samples["q"], samples["qd"], samples["qdd"]

    def worst(name: str, vals: Array, limit: Array) -> Array:
        ratio = np.abs(vals) / limit
        if non_finite(f"{name} ratio", ratio):
            return np.max(ratio, axis=0)  # NaN where unknown: reported as such
        peak = ratio.max(axis=0)
        if peak.max() > 1.0 + tol:
            k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
            viols.append(
                Violation(
                    name, float(t[k]), f"joint {j + 1}", float(abs(vals[k, j])), float(limit[j])
                )
            )
        return peak

    pos_ok = True
    above = q - lim.upper
    below = lim.lower - q
    exc = np.maximum(above, below)
    # infinite bounds are legitimate (not limited); a NaN bound leaves the margin NaN
    if non_finite("position limit", np.where(np.isnan(exc), np.nan, 0.0)):
        pos_ok = False
    elif exc.max() > tol:
        pos_ok = False
        k, j = np.unravel_index(int(np.argmax(exc)), exc.shape)
        bound = lim.upper[j] if above[k, j] > below[k, j] else lim.lower[j]
        viols.append(
            Violation("position", float(t[k]), f"joint {j + 1}", float(q[k, j]), float(bound))
        )
    v_ratio = worst("velocity", qd, lim.velocity)
    a_ratio = worst("acceleration", qdd, lim.acceleration)
    if traj is not None:
        pk = traj.peaks()
        for name, peak, L in (
            ("velocity", np.asarray(pk.qd, dtype=np.float64), lim.velocity),
            ("acceleration", np.asarray(pk.qdd, dtype=np.float64), lim.acceleration),
        ):
            r = peak / L
            if non_finite(f"exact {name} peak ratio", r):
                pass
            elif r.max() > 1 + tol and not any(v.constraint == name for v in viols):
                jj = int(np.argmax(r))
                viols.append(
                    Violation(
                        name, float("nan"), f"joint {jj + 1}", float(r[jj] * L[jj]), float(L[jj])
                    )
                )
            if name == "velocity":  # np.maximum propagates NaN: an unknown peak stays unknown
                v_ratio = np.maximum(v_ratio, r)
            else:
                a_ratio = np.maximum(a_ratio, r)
    tau = robot.inverse_dynamics(q, qd, qdd)
    if non_finite("torque", tau):
        t_ratio = np.max(np.abs(tau) / lim.torque, axis=0)  # NaN on the joints concerned
    else:
        t_ratio = worst("torque", tau, lim.torque)
    rep = cell.check(q, precise=True)
    clear = np.asarray(rep.clearance_m, dtype=np.float64)
    clear_bad = non_finite("clearance", clear.reshape(-1), per_sample=True)
    free = not bool(rep.collision.any()) and not clear_bad
    if rep.collision.any():
        kc = int(np.argmax(rep.collision))
        a, b = rep.pairs[kc] or ("?", "?")
        viols.append(
            Violation(
                "collision",
                float(t[kc]),
                f"{a} vs {b}",
                float(rep.clearance_m[kc]),
                float(cell.margin),
            )
        )
    return Verification(
        feasible=not viols,
        collision_free=free,
        min_clearance_m=float(np.nan if clear_bad else clear.min()),
        velocity_ratio=v_ratio,
        acceleration_ratio=a_ratio,
        torque_ratio=t_ratio,
        position_ok=pos_ok,
        violations=viols,
        dt=dt,
    )


def verify_profile(cell: Any, traj: Any, dt: float = 0.001) -> tuple[Verification, Any]:
    """Sample a single (unbatched) profile at ``dt`` and :func:`verify` it.

    A NaN or infinite duration cannot be sampled: the profile is then checked at t = 0
    only and the verification fails with a ``"non-finite"`` violation naming the duration.
    """
    T = float(traj.duration)
    if not np.isfinite(T):
        t = np.zeros(1)
        s = traj.sample(t)
        ver = verify(cell, t, s.q, s.qd, s.qdd, dt=dt)
        bad = Violation("non-finite", float("nan"), "duration", T, float("nan"))
        return replace(ver, feasible=False, violations=[bad, *ver.violations]), (t, s)
    K = int(np.ceil(T / dt)) + 1
    t = np.linspace(0.0, T, K)
    s = traj.sample(t)
    return verify(cell, t, s.q, s.qd, s.qdd, traj=traj, dt=dt), (t, s)
