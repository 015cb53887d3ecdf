"""Plan the chapter's M1 -> M2 transfer on the built-in cell, and write its files.

Run: python examples/03_plan.py [OUT_DIR]
"""

import sys

from cloudtraj import PlanOptions, Workcell, plan

out = sys.argv[1] if len(sys.argv) > 1 else "example_plan"
cell = Workcell.demo()
print(cell)

# A small search so that the example runs in seconds; the defaults search longer.
res = plan(
    cell,
    "M1",
    "M2",
    profile="sextic-via",
    alpha=0.75,
    seed=1,
    options=PlanOptions(pop_size=24, generations=20),
)
print(res.status.value, "-", res.message)
print(
    f"time {res.execution_time_s:.3f} s, jerk {res.jerk_integral:.4g}, "
    f"clearance {res.min_clearance_m:.4f} m, via-point {res.via_points_xyz.round(3).tolist()}"
)
res.save(out)
print("wrote", out)
