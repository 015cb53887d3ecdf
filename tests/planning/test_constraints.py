"""The constraint objects, search side and verification side, each against an independent
reference (closed forms of the rest-to-rest quintic, brute force on dense samples, the
brute-force reference of ``tests/_reference.py``), and the optional jerk constraint."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from cloudtraj import CloudtrajError, InputError, PlanOptions, Workcell
from cloudtraj.planning.constraints import (
    Acceleration,
    Check,
    Collision,
    ConstraintName,
    Jerk,
    PositionBounds,
    Sampled,
    Torque,
    Velocity,
    verification_constraints,
)
from cloudtraj.planning.modes import Lead, Orientation, Profile, ViaSpace
from cloudtraj.planning.problem import CONSTRAINTS, PlanProblem
from cloudtraj.planning.verify import verify, verify_profile
from cloudtraj.trajectory.profiles import Quintic

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import _reference as ref_mod  # noqa: E402

# peaks of the rest-to-rest quintic q0 + dq (10 s^3 - 15 s^4 + 6 s^5), s = t / T
V_PEAK, A_PEAK, J_PEAK = 1.875, 10.0 / np.sqrt(3.0), 60.0  # x |dq| / T, / T^2, / T^3


@pytest.fixture(scope="module")
def cell() -> Workcell:
    return Workcell.demo()


@pytest.fixture(scope="module")
def reference(cell):
    return ref_mod.Reference(cell)


def _problem(cell, profile="quintic", n_via=0, start="M3", goal="M4", **kw):
    box = np.array([[-1.5, -2.8, 1.2], [1.8, -0.8, 2.8]])
    return PlanProblem(
        cell, cell.station_q(start), cell.station_q(goal), profile=profile, n_via=n_via,
        alpha=0.5, dt=0.025, lead="wrist", via_box=box, w_bounds=(0.05, 40.0), **kw,
    )  # fmt: skip


def _sampled(cell, traj, K=2001):
    t = np.linspace(0.0, float(traj.duration), K)
    s = traj.sample(t)
    return Sampled(cell, t, s.q, s.qd, s.qdd, s.qddd, traj)


# ---------------------------------------------------------------------- search side
def test_kinematic_columns_equal_the_quintics_closed_forms(cell):
    """Velocity, acceleration and jerk columns of G for the rest-to-rest quintic are
    max_j (c |dq_j| / T^k) / limit_j - 1 with c = 1.875, 10/sqrt(3), 60; reach is 0."""
    jl = np.array([400.0, 300.0, 500.0, 900.0, 800.0, 1200.0])
    P = _problem(cell, jerk_limit=jl)
    assert P.constraint_names[:5] == ("reach", "position", "velocity", "acceleration", "jerk")
    T = np.array([0.6, 1.0, 1.7, 3.0, 7.5])
    G = P.evaluate(T[:, None])["G"]
    dq = np.abs(P.q_goal - P.q_start)
    lim = cell.robot.limits
    for name, c, k, L in (
        ("velocity", V_PEAK, 1, lim.velocity),
        ("acceleration", A_PEAK, 2, lim.acceleration),
        ("jerk", J_PEAK, 3, jl),
    ):
        want = np.max(c * dq / T[:, None] ** k / L, axis=1) - 1.0
        np.testing.assert_allclose(G[:, P.column(name)], want, rtol=1e-12, atol=1e-12)
    assert np.all(G[:, P.column("reach")] == 0)


def test_position_and_torque_columns_against_brute_force(cell, reference):
    """Position: the largest excess over the bounds / span on the candidate's own grid,
    from the numpy sampling; torque: the peak |tau| / limit on that grid from the
    reference's pinocchio RNEA (with tool, gravity and balancer added apart): the search
    keeps the raw samples (the verification takes their envelope)."""
    P = _problem(cell, "sextic-via", 1, start="M1", goal="M2")
    X = P.seeds()[:6]
    r = P.evaluate(X)
    traj = P.decode(X).traj
    lim = cell.robot.limits
    for c in range(len(X)):
        T = float(traj.duration[c])
        K = int(np.ceil(T / P.dt)) + 1
        s = traj[c].sample(np.linspace(0.0, T, K))
        excess = np.maximum(s.q - lim.upper, lim.lower - s.q) / (lim.upper - lim.lower)
        assert r["G"][c, P.column("position")] == pytest.approx(excess.max(), abs=1e-12)
        tau = reference.torques(s.q, s.qd, s.qdd)
        want = np.max(np.abs(tau) / lim.torque) - 1.0
        assert r["G"][c, P.column("torque")] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_reach_counts_via_points_without_an_ik_solution(cell):
    """Reach: the number of via-points whose flange pose has no IK solution within the
    bounds, by the robot's analytic IK (every solution, not the nearest-branch path)."""
    P = _problem(cell, "bspline", 3, start="M1", goal="M2")
    X = np.random.default_rng(2).uniform(P.xl, P.xu, (40, P.n_var))
    X[:10, :3] = (6.0, 0.0, 1.0)  # far out of reach
    G = P.evaluate(X)["G"][:, P.column("reach")]
    xyz = P.split(X)[0]
    T = cell.flange_from_lead(xyz, P.R_via, "wrist")
    want = (~cell.robot.ik(T).valid.any(axis=-1)).sum(axis=1)
    np.testing.assert_array_equal(G, want.astype(float))
    assert G[:10].min() >= 1 and want.max() > want.min()


def test_costly_collision_is_spared_by_the_prefilters(cell):
    """With cheap_first, a candidate beyond a prefilter limit (reach, velocity,
    acceleration) gets collision violation 1 and no clearance; without, it is tested."""
    P = _problem(cell, start="M1", goal="M2")
    Q = _problem(cell, start="M1", goal="M2", cheap_first=False)
    X = np.array([[0.3], [8.0]])  # far too fast, slow enough
    a, b = P.evaluate(X), Q.evaluate(X)
    col = P.column("collision")
    assert a["G"][0, P.column("velocity")] > 0 and a["G"][0, col] == 1.0
    assert np.isnan(a["clearance"][0]) and np.isfinite(b["clearance"][0])
    np.testing.assert_array_equal(a["G"][1], b["G"][1])
    # not imposed: -1 for every candidate, and no clearance
    off = _problem(cell, start="M1", goal="M2", collision=False)
    r = off.evaluate(X)
    assert np.all(r["G"][:, col] == -1.0) and np.all(np.isnan(r["clearance"]))
    assert not off.collision and P.collision


# ---------------------------------------------------------------------- verification side
def test_kinematic_checks_equal_the_quintics_closed_forms(cell):
    """On dense samples of a quintic, each joint limit's measure is the closed-form peak
    ratio (the exact peaks are checked with the samples), and a limit set 1e-6 below
    the peak is a violation of that constraint, in its unit, at the right joint."""
    q0 = cell.station_q("M1")
    dq = np.array([0.4, -0.3, 0.2, 0.5, -0.6, 0.7])
    T = 2.0
    traj = Quintic(q0, q0 + dq, T)
    s = _sampled(cell, traj)
    for con, c, k in (
        (Velocity.of(cell.robot), V_PEAK, 1),
        (Acceleration.of(cell.robot), A_PEAK, 2),
        (Jerk(50.0), J_PEAK, 3),
    ):
        chk = con.verify(s)
        L = con.limit(cell.robot)
        np.testing.assert_allclose(chk.measure, c * np.abs(dq) / T**k / L, rtol=1e-9)
        assert chk.passed == (chk.measure.max() <= 1 + 1e-9)
    peak = J_PEAK * np.abs(dq) / T**3
    tight = Jerk(peak * (1 - 1e-6))
    chk = tight.verify(s)
    assert not chk.passed
    (v,) = chk.violations
    assert v.constraint == ConstraintName.JERK == "jerk" and v.unit == "rad/s^3"
    assert v.where == f"joint {int(np.argmax(peak / tight.limit(cell.robot))) + 1}"
    assert "rad/s^3 exceeds" in v.message()
    assert Jerk(peak * (1 + 1e-6)).verify(s).passed


def test_position_check_against_brute_force(cell):
    """The position check's measure is each joint's largest excess over its bounds (rad,
    negative inside), and a bound moved inside the motion is violated at that joint."""
    q0 = cell.station_q("M1")
    traj = Quintic(q0, q0 + [0.3, 0, 0, 0, 0, 0], 1.0)
    s = _sampled(cell, traj, 501)
    lim = cell.robot.limits
    chk = PositionBounds.of(cell.robot).verify(s)
    want = np.maximum(s.q - lim.upper, lim.lower - s.q).max(axis=0)
    np.testing.assert_array_equal(chk.measure, want)
    assert chk.passed
    from dataclasses import replace

    up = lim.upper.copy()
    up[0] = q0[0] + 0.2
    other = _with_limits(cell, replace(lim, upper=up))
    bad = PositionBounds.of(other.robot).verify(_sampled(other, traj, 501))
    (v,) = bad.violations
    assert v.constraint == "position" and v.where == "joint 1" and v.limit == up[0]
    assert v.value == pytest.approx(q0[0] + 0.3, abs=1e-12)


def _with_limits(cell, lim):
    import copy
    from dataclasses import replace

    other = copy.copy(cell)
    other.robot = replace(cell.robot, limits=lim)
    return other


def test_torque_and_collision_checks_against_the_reference(cell, reference):
    """Torque: the measure is the peak envelope (``sample_envelope``, a bound between the
    samples) / limit of the reference's RNEA on the same samples; collision: the least
    clearance lies between the reference's raw point distance less the largest sampling
    inflation and that distance, and the straight M1 -> M2 quintic's worst contact with
    M2's hood is reported with its pair and time."""
    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    traj = Quintic(q0, q1, 6.0)
    s = _sampled(cell, traj, 121)
    tau = reference.torques(s.q, s.qd, s.qdd)
    chk = Torque(cell.robot).verify(s)
    from cloudtraj.trajectory.envelope import sample_envelope

    np.testing.assert_allclose(
        chk.measure, sample_envelope(tau).max(0) / cell.robot.limits.torque, rtol=1e-9
    )
    # On a 121-sample grid the torque between the samples stays under the envelope: the
    # reference at 20 times the rate.
    fine = _sampled(cell, traj, 2401)
    tau_f = np.abs(reference.torques(fine.q, fine.qd, fine.qdd)).max(0)
    assert np.all(tau_f <= sample_envelope(tau).max(0))
    col = Collision(None, imposed=False, cell=cell).verify(s)
    raw, _, k = reference.clearance(s.q)
    infl = float(np.max(cell.collision_model.pair_inflation))
    assert raw - infl - 1e-9 <= float(col.measure) <= raw + 1e-9
    assert not col.passed and col.violations[0].constraint == "collision"
    v = col.violations[0]
    assert v.limit == cell.margin and v.value < cell.margin and " vs " in v.where
    rep = cell.check(s.q)
    # the worst contact is reported (the least clearance), not the first (issue 28)
    worst = int(np.argmin(np.where(rep.collision, rep.clearance_m, np.inf)))
    assert v.time_s == s.t[worst] and v.value == float(col.measure)
    assert int(np.argmax(rep.collision)) != worst  # here the first contact is not the worst


def test_verification_uses_the_constraint_objects(cell):
    """verify() reports each constraint's Check by name, its figures are their measures,
    and a list without a standard constraint is refused."""
    q0 = cell.station_q("M1")
    traj = Quintic(q0, q0 + [0, 0, 0, 0, 0, 0.3], 2.0)
    ver, (t, smp) = verify_profile(cell, traj)
    assert ver.feasible
    assert set(ver.checks) == {"position", "velocity", "acceleration", "torque", "collision"}
    assert all(isinstance(c, Check) and c.passed for c in ver.checks.values())
    np.testing.assert_array_equal(ver.velocity_ratio, ver.checks["velocity"].measure)
    assert ver.min_clearance_m == float(ver.checks["collision"].measure)
    with pytest.raises(InputError, match="missing position, acceleration, torque, collision"):
        verify(cell, t, smp.q, smp.qd, smp.qdd, constraints=[Velocity.of(cell.robot)])
    names = [c.name for c in verification_constraints(cell, jerk_limit=10.0)]
    assert names == ["position", "velocity", "acceleration", "jerk", "torque", "collision"]


# ---------------------------------------------------------------------- optional jerk
def test_jerk_is_off_by_default_and_adds_one_column(cell):
    """Without a limit, G has the six columns of CONSTRAINTS; with one, a jerk column
    after the acceleration's, and the other columns keep their values, to the bit (where
    jerk spares the collision test, that column is 1)."""
    plain = _problem(cell, "sextic-via", 1, start="M1", goal="M2")
    assert plain.constraint_names == CONSTRAINTS and plain.n_constr == 6
    jl = 20.0
    jerky = _problem(cell, "sextic-via", 1, start="M1", goal="M2", jerk_limit=jl)
    assert jerky.n_constr == 7 and jerky.column("jerk") == 4
    X = np.random.default_rng(6).uniform(plain.xl, plain.xu, (30, plain.n_var))
    X[:10] = plain.seeds()[:10]
    a, b = plain.evaluate(X), jerky.evaluate(X)
    gj = b["G"][:, 4]
    want = np.max(jerky.decode(X).traj.peaks().qddd / jl, axis=1) - 1.0
    np.testing.assert_allclose(gj, want, rtol=1e-12, atol=1e-12)
    assert (gj > 0).any() and (gj <= 0).any()
    rest = np.delete(b["G"], 4, axis=1)
    keep = gj <= 0
    np.testing.assert_array_equal(rest[keep], a["G"][keep])
    np.testing.assert_array_equal(rest[~keep, :5], a["G"][~keep, :5])
    np.testing.assert_array_equal(rest[~keep, 5], 1.0)
    np.testing.assert_array_equal(a["F"], b["F"])


def test_jerk_limit_is_verified_with_the_problems_constraints(cell):
    """The plan's own constraints verify it: a candidate within the jerk limit passes, one
    beyond it fails with a jerk violation (also found from the exact peaks alone)."""
    P = _problem(cell, jerk_limit=10.0)
    slow, fast = (P.decode(np.array([[T]])).traj[0] for T in (8.0, 1.5))
    ok, _ = verify_profile(cell, slow, constraints=P.constraints)
    assert ok.feasible and "jerk" in ok.checks, ok.summary()
    bad, (t, smp) = verify_profile(cell, fast, constraints=P.constraints)
    assert not bad.feasible
    assert any(v.constraint == "jerk" for v in bad.violations)
    assert bad.checks["jerk"].measure.max() > 1
    # with jerk samples that show nothing, the exact peaks still find it (no time: a peak)
    zero = np.zeros_like(smp.q)
    alone = verify(cell, t, smp.q, smp.qd, smp.qdd, fast, qddd=zero, constraints=P.constraints)
    (v,) = [v for v in alone.violations if v.constraint == "jerk"]
    assert np.isnan(v.time_s) and v.value > v.limit == 10.0
    default, _ = verify_profile(cell, fast)  # the same trajectory, no jerk limit
    assert "jerk" not in default.checks


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), [[1.0, 2.0]]])
def test_jerk_limit_is_validated(cell, bad):
    with pytest.raises(InputError, match="jerk_limit"):
        _problem(cell, jerk_limit=bad)
    with pytest.raises(InputError, match="jerk_limit"):  # wrong count for the robot
        Jerk([1.0, 2.0]).limit(cell.robot)


# ---------------------------------------------------------------------- modes and problem API
def test_string_modes_are_enums_that_equal_their_strings(cell):
    assert Profile.BSPLINE == "bspline" and Lead("tcp") is Lead.TCP
    opts = PlanOptions(lead="flange", orientation="joint", via_space="joint")
    assert opts.lead is Lead.FLANGE and opts.orientation is Orientation.JOINT
    assert opts.via_space is ViaSpace.JOINT
    assert PlanOptions().resolved_via_space("bspline") is ViaSpace.JOINT
    assert json.dumps({"lead": opts.lead}) == '{"lead": "flange"}'
    for field, value in (("lead", "elbow"), ("orientation", "up"), ("via_space", "polar")):
        with pytest.raises(InputError, match=field):
            PlanOptions(**{field: value})
    P = _problem(cell, profile="sextic-via", n_via=1)
    assert P.profile is Profile.SEXTIC_VIA and P.lead is Lead.WRIST
    with pytest.raises(InputError, match="via_space"):
        _problem(cell, via_space="auto")
    with pytest.raises(InputError, match="no such constraint"):
        P.column("jerk")


def test_evaluation_can_be_delegated(cell):
    """PlanProblem.delegated hands populations to an evaluator (counting them), and
    evaluates here again on leaving; delegations do not nest."""
    P = _problem(cell)
    X = np.array([[2.0], [5.0]])
    here = P.evaluate_here(X)
    seen = []

    class Recorder:
        def evaluate(self, problem, X, near=None):
            seen.append(len(X))
            return problem.evaluate_here(X, near)

    with P.delegated(Recorder()):
        r = P.evaluate(X)
        with pytest.raises(CloudtrajError, match="delegated already"), P.delegated(Recorder()):
            pass
    assert seen == [2] and P.evaluations == 2
    P.evaluate(X)
    assert seen == [2] and P.evaluations == 4
    for key in here:
        np.testing.assert_array_equal(r[key], here[key])
