"""A clearance at the distance query's cap is said as "at least the cap" (issue 39, part 6)."""

from __future__ import annotations

import math

from cloudtraj._capped import at_cap, clearance_text
from cloudtraj.report.casestudy import markdown_table


def test_a_figure_at_the_cap_reads_as_at_least_the_cap() -> None:
    assert clearance_text(0.25, 0.25) == "≥ 0.25 m (the query's cap)"
    assert clearance_text(0.2499, 0.25) == "0.2499 m"
    assert clearance_text(0.072014, 0.25, 3) == "0.072 m"
    assert clearance_text(0.3, math.inf) == "0.3000 m"  # no cap: never reached
    assert not at_cap(math.nan, 0.25) and at_cap(0.25, 0.25) and not at_cap(-0.01, 0.25)


def test_the_reports_table_says_the_cap() -> None:
    row = {
        "case": "B-spline", "alpha": 0.5, "jerk_rad2_s5": 3.0, "execution_time_s": 2.0,
        "via_points": "-", "min_clearance_m": 0.25, "min_clearance_pair": ["tool", "M1"],
        "min_clearance_time_s": 1.0, "min_clearance_cap_m": 0.25, "collision_free": True,
        "feasible": True,
    }  # fmt: skip
    assert "| ≥ 0.25 (the query's cap) (tool vs M1, t = 1.000 s) |" in markdown_table([row])
    below = markdown_table([{**row, "min_clearance_m": 0.0232}])
    assert "| 0.0232 (tool vs M1" in below and "cap" not in below
