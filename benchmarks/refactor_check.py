"""Before/after proof for refactors: the same numbers, to the bit, on fixed inputs.

    python benchmarks/refactor_check.py dump before.npz     # on the old commit
    python benchmarks/refactor_check.py dump after.npz      # on the new one
    python benchmarks/refactor_check.py compare before.npz after.npz

``dump`` records, on the demo cell with fixed seeds:

* ``cell.check`` (collision, clearance, broad-phase verdict) of 400 seeded configurations,
  exact and not;
* for each profile and two transfers, ``F``, ``G`` and every other array that
  ``PlanProblem.evaluate`` returns for 48 fixed candidates in the problem's bounds;
* the plan of each case with a small budget (seed 0, one process): objective, time, jerk,
  clearance, verdict, violations, segment times, via-points, evaluations, and the
  trajectory sampled at 301 instants.

``compare`` prints every key that differs (by bits, NaN equal to NaN) and exits 1 if any
does. The problems are captured from inside ``plan`` (the first problem handed to the
genetic search), so the candidate sets are those the planner itself would evaluate.
"""

from __future__ import annotations

import sys

import _common

_common.one_core()

import numpy as np  # noqa: E402

CASES = [("M1", "M2"), ("M3", "M4")]
PROFILES = ["quintic", "quintic-via", "sextic-via", "bspline"]


def _capture() -> list[object]:
    """Record every problem the planner's genetic search sees."""
    from cloudtraj.planning import api

    seen: list[object] = []
    orig = api.genetic_search

    def spy(problem, *a, **k):  # type: ignore[no-untyped-def]
        seen.append(problem)
        return orig(problem, *a, **k)

    api.genetic_search = spy
    return seen


def dump(out: str) -> None:
    from cloudtraj import PlanOptions, Workcell, plan

    cell = Workcell.demo()
    rec: dict[str, np.ndarray] = {}
    rng = np.random.default_rng(7)
    lim = cell.robot.limits
    q = lim.lower + rng.random((400, cell.robot.n_joints)) * (lim.upper - lim.lower)
    for exact in (True, False):
        c = cell.check(q, exact=exact)
        rec[f"check/{exact}/collision"] = np.asarray(c.collision)
        rec[f"check/{exact}/clearance"] = np.asarray(c.clearance_m)
        rec[f"check/{exact}/aabb"] = np.asarray(c.aabb_collision)
        rec[f"check/{exact}/pairs"] = np.array([str(p) for p in c.pairs])
    seen = _capture()
    opts = PlanOptions(pop_size=12, generations=2, refine_iterations=2)
    for a, b in CASES:
        for prof in PROFILES:
            key = f"{a}-{b}/{prof}"
            n0 = len(seen)
            r = plan(cell, a, b, profile=prof, n_via=3, seed=0, options=opts, processes=1)
            for name in (
                "objective",
                "execution_time_s",
                "jerk_integral",
                "min_clearance_m",
                "tcp_path_length_m",
                "evaluations",
                "segment_times_s",
                "via_points_q",
                "via_points_xyz",
                "velocity_ratio",
                "acceleration_ratio",
                "torque_ratio",
            ):
                rec[f"plan/{key}/{name}"] = np.asarray(getattr(r, name), dtype=float)
            rec[f"plan/{key}/status"] = np.array(str(getattr(r.status, "value", r.status)))
            rec[f"plan/{key}/violations"] = np.array([str(v) for v in r.violations])
            t = np.linspace(0, r.execution_time_s, 301)
            for i, arr in enumerate(r.trajectory.sample(t)):
                rec[f"plan/{key}/sample{i}"] = np.asarray(arr)
            for j, problem in enumerate(seen[n0:]):
                xl, xu = problem.xl, problem.xu  # type: ignore[attr-defined]
                X = xl + np.random.default_rng(11).random((48, xl.size)) * (xu - xl)
                for name, v in problem.evaluate(X).items():  # type: ignore[attr-defined]
                    rec[f"eval/{key}/{j}/{name}"] = np.asarray(v)
            print(key, r.status, f"{r.objective:.6f}", flush=True)
    np.savez(out, **rec)
    print(f"wrote {len(rec)} arrays to {out}")


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal by bits (floats compared as their bytes, so NaN equals NaN and -0 is not 0)."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return a.tobytes() == b.tobytes()
    return bool(np.array_equal(a, b))


def compare(before: str, after: str) -> int:
    A, B = np.load(before), np.load(after)
    bad = sorted(set(A.files) ^ set(B.files))
    for k in bad:
        print("only in one:", k)
    diff = [k for k in sorted(set(A.files) & set(B.files)) if not _same(A[k], B[k])]
    for k in diff:
        print("differs:", k)
    n = len(set(A.files) & set(B.files))
    print(f"{n - len(diff)} of {n} arrays bit-identical; {len(bad)} keys in one file only")
    return 1 if (diff or bad) else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "dump":
        dump(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        sys.exit(__doc__)
