"""A clearance said as what it is: a distance query stops at its cap (``max_distance``,
0.25 m by default), so a figure at the cap means "at least the cap", not the cap itself.

``clearance_text(0.25, 0.25)`` is ``"≥ 0.25 m (the query's cap)"``; below the cap it is the
figure, ``"0.0720 m"``.
"""

from __future__ import annotations

import math

#: how the CLI, the reports and the plan files say that a figure is the query's cap
CAP_NOTE = "(the query's cap)"


def at_cap(value: float, cap: float) -> bool:
    """Whether a clearance ``value`` (m) is the query's ``cap`` (m): at or above it (a cap
    that is not finite is never reached)."""
    return math.isfinite(cap) and math.isfinite(value) and value >= cap


def clearance_text(value: float, cap: float, digits: int = 4, unit: str = "m") -> str:
    """``value`` m with ``digits`` decimals, or ``"≥ {cap:g} m (the query's cap)"`` at the cap."""
    if at_cap(value, cap):
        return f"≥ {cap:g} {unit} {CAP_NOTE}"
    return f"{value:.{digits}f} {unit}"
