"""Dense verification of a joint trajectory: 1 ms sampling, precise collision, every limit.

A plan is called feasible only when this passes. Velocity and acceleration are also checked
exactly, from the polynomial peaks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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

    def worst(name: str, vals: Array, limit: Array) -> Array:
        ratio = np.abs(vals) / limit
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
    if exc.max() > tol:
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
        v_ratio = np.maximum(v_ratio, pk.qd / lim.velocity)
        a_ratio = np.maximum(a_ratio, pk.qdd / lim.acceleration)
        for name, r, L in (
            ("velocity", pk.qd / lim.velocity, lim.velocity),
            ("acceleration", pk.qdd / lim.acceleration, lim.acceleration),
        ):
            if r.max() > 1 + tol and not any(v.constraint == name for v in viols):
                jj = int(np.argmax(r))
                viols.append(
                    Violation(
                        name, float("nan"), f"joint {jj + 1}", float(r[jj] * L[jj]), float(L[jj])
                    )
                )
    tau = robot.inverse_dynamics(q, qd, qdd)
    t_ratio = worst("torque", tau, lim.torque)
    rep = cell.check(q, precise=True)
    free = not bool(rep.collision.any())
    if not free:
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
        min_clearance_m=float(rep.clearance_m.min()),
        velocity_ratio=v_ratio,
        acceleration_ratio=a_ratio,
        torque_ratio=t_ratio,
        position_ok=pos_ok,
        violations=viols,
        dt=dt,
    )


def verify_profile(cell: Any, traj: Any, dt: float = 0.001) -> tuple[Verification, Any]:
    """Sample a single (unbatched) profile at ``dt`` and :func:`verify` it."""
    T = float(traj.duration)
    K = int(np.ceil(T / dt)) + 1
    t = np.linspace(0.0, T, K)
    s = traj.sample(t)
    return verify(cell, t, s.q, s.qd, s.qdd, traj=traj, dt=dt), (t, s)
