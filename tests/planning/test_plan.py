"""The planner on the demo cell: detours, limits, alpha, reproducibility, verification."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from cloudtraj import InputError, NoPlanError, PlanOptions, Workcell, plan
from cloudtraj.planning.verify import verify_profile
from cloudtraj.trajectory.profiles import Quintic

FAST = PlanOptions(pop_size=24, generations=15, refine_iterations=10)


@pytest.fixture(scope="module")
def cell() -> Workcell:
    return Workcell.demo()


def _strip(d: dict) -> dict:
    d = dict(d)
    d.pop("wall_time_s")
    return d


def test_detour_avoids_the_planted_obstacle(cell):
    """The straight quintic hits M2's hood; the via-point plan goes around it, verified at 1 ms."""
    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    straight = Quintic(q0, q1, 3.0)
    t = np.linspace(0, 3.0, 3001)
    rep = cell.check(straight.sample(t).q)
    assert rep.collision.any()
    res = plan(cell, "M1", "M2", profile="sextic-via", alpha=0.5, seed=3, options=FAST)
    assert res.feasible and res.collision_free
    # independent re-check of the returned trajectory at 1 ms, brute force on samples
    T = float(res.trajectory.duration)
    tt = np.linspace(0, T, int(T / 0.001) + 1)
    again = cell.check(res.trajectory.sample(tt).q)
    assert not again.collision.any()
    assert again.clearance_m.min() >= cell.margin
    assert len(res.via_points_xyz) == 1


def test_lower_velocity_limit_slows_the_plan(cell):
    base = plan(cell, "M1", "M2", profile="sextic-via", alpha=0.9, seed=2, options=FAST)
    assert base.feasible
    slow_cell = Workcell.demo()
    lim = slow_cell.robot.limits
    v = lim.velocity.copy()
    v[0] = 0.4 * base.velocity_ratio[0] * v[0] if base.velocity_ratio[0] > 0.3 else 0.3
    slow_cell.robot = replace(slow_cell.robot, limits=replace(lim, velocity=v))
    slow = plan(slow_cell, "M1", "M2", profile="sextic-via", alpha=0.9, seed=2, options=FAST)
    assert slow.feasible
    assert slow.execution_time_s > base.execution_time_s
    peak = slow.trajectory.peaks().qd
    assert np.all(peak <= v * (1 + 1e-9))


def test_alpha_trades_time_for_jerk(cell):
    fast = plan(cell, "M1", "M2", profile="bspline", alpha=0.9, seed=1, options=FAST)
    smooth = plan(cell, "M1", "M2", profile="bspline", alpha=0.1, seed=1, options=FAST)
    assert fast.feasible and smooth.feasible
    assert fast.execution_time_s < smooth.execution_time_s
    assert fast.jerk_integral > smooth.jerk_integral


def test_same_seed_same_json(cell, tmp_path):
    a = plan(cell, "M1", "M2", profile="quintic-via", alpha=0.5, seed=7, options=FAST)
    b = plan(cell, "M1", "M2", profile="quintic-via", alpha=0.5, seed=7, options=FAST)
    assert json.dumps(_strip(a.to_dict())) == json.dumps(_strip(b.to_dict()))
    pj, pc = a.save(tmp_path)
    data = json.loads(pj.read_text())
    for key in (
        "profile",
        "alpha",
        "execution_time_s",
        "jerk_integral",
        "objective",
        "via_points_xyz",
        "via_points_q",
        "segment_times_s",
        "peak_ratios",
        "min_clearance_m",
        "collision_free",
        "feasible",
        "tcp_path_length_m",
        "evaluations",
        "wall_time_s",
        "seed",
    ):
        assert key in data
    rows = np.loadtxt(pc, delimiter=",", skiprows=1)
    assert rows.shape[1] == 1 + 4 * 6
    np.testing.assert_allclose(rows[-1, 0], a.execution_time_s, atol=1e-9)
    # the objective is eq. 6.2 of the reported terms
    assert a.objective == pytest.approx(0.5 * 6 * a.execution_time_s + 0.5 * a.jerk_integral)


def test_verification_catches_an_infeasible_trajectory(cell):
    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    too_fast = Quintic(q0, q1, 0.4)  # far beyond the velocity limits, and through the hood
    ver, _ = verify_profile(cell, too_fast)
    assert not ver.feasible
    kinds = {v.constraint for v in ver.violations}
    assert {"velocity", "acceleration", "collision"} <= kinds
    v = next(v for v in ver.violations if v.constraint == "velocity")
    assert v.ratio > 1 and "joint" in v.where
    # a slow straight quintic is within the limits but still collides
    ver2, _ = verify_profile(cell, Quintic(q0, q1, 6.0))
    assert [x.constraint for x in ver2.violations] == ["collision"]
    assert not ver2.collision_free


def test_original_quintic_collides(cell):
    res = plan(
        cell,
        "M1",
        "M2",
        profile="quintic",
        alpha=0.5,
        seed=0,
        options=replace(FAST, collision=False),
    )
    assert not res.feasible and not res.collision_free
    assert any("collision" in v and "M2" in v for v in res.violations)


def test_pareto_front_is_non_dominated(cell):
    res = plan(cell, "M1", "M2", profile="sextic-via", seed=0, pareto=True, options=FAST)
    F = res.front
    assert F is not None and len(F) >= 2
    for i in range(len(F)):
        dominated = np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)
        assert not dominated.any()
    # each member's intervals add up to its time, and the time scaling spreads the front
    # well beyond the search's own members
    assert res.front_x is not None and len(res.front_x) == len(F)
    assert F[-1, 0] > 1.5 * F[0, 0]
    for k in (0, len(F) // 2, len(F) - 1):
        x = res.front_x[k]
        w = x[-2:]
        assert sum(w) == pytest.approx(F[k, 0], rel=1e-12)


def test_bad_input(cell):
    with pytest.raises(InputError, match="no station named 'M9'"):
        plan(cell, "M1", "M9", options=FAST)
    with pytest.raises(InputError, match="unknown profile"):
        plan(cell, "M1", "M2", profile="cubic", options=FAST)
    with pytest.raises(InputError, match="alpha must lie in"):
        plan(cell, "M1", "M2", alpha=1.5, options=FAST)
    with pytest.raises(InputError, match="alpha must lie in"):
        plan(cell, "M1", "M2", alpha=float("nan"), options=FAST)
    with pytest.raises(InputError, match="the goal is the start"):
        plan(cell, "M1", "M1", options=FAST)
    with pytest.raises(InputError, match="dt"):
        PlanOptions(dt=float("nan"))
    with pytest.raises(NoPlanError, match="outside the joint position bounds"):
        plan(cell, np.full(6, 9.0), "M2", options=FAST)


def test_ctrl_c_returns_the_best_so_far(cell):
    calls = []

    def progress(gen, n, f, feas):
        calls.append(gen)
        if gen == 3:
            raise KeyboardInterrupt

    res = plan(cell, "M1", "M2", profile="sextic-via", seed=0, options=FAST, progress=progress)
    assert calls == [1, 2, 3]
    assert res.status.value == "interrupted" and not res.feasible
    assert res.generations == 3 and res.trajectory is not None


def _m1_m2_problem(cell, profile, n_via, w_bounds, start="M1", goal="M2", **kw):
    """The M1 -> M2 problem (or start -> goal) with a fixed via-point box, for tests of the
    evaluator (``kw``: more PlanProblem arguments)."""
    from cloudtraj.planning.problem import PlanProblem

    box = np.array([[-1.5, -2.8, 1.2], [1.8, -0.8, 2.8]])
    return PlanProblem(
        cell, cell.station_q(start), cell.station_q(goal), profile=profile, n_via=n_via,
        alpha=0.5, dt=0.025, lead="wrist", via_box=box, w_bounds=w_bounds, **kw,
    )  # fmt: skip


@pytest.mark.parametrize("orientation", ["slerp", "joint"])
def test_decoded_via_points_put_the_lead_point_where_the_candidate_says(cell, orientation):
    """Decoding, checked by FK: each reachable via-point's wrist centre is at the candidate's
    xyz; with "slerp" the flange has the via-point's interpolated orientation, with "joint"
    the wrist joints are on the straight joint-space line; unreachable via-points take the
    line's joints and are flagged."""
    from cloudtraj.planning.problem import PlanProblem

    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    box = np.array([[-1.5, -2.8, 1.2], [1.8, -0.8, 2.8]])
    P = PlanProblem(
        cell, q0, q1, profile="bspline", n_via=4, alpha=0.5, dt=0.025, lead="wrist",
        via_box=box, w_bounds=(0.1, 2.0), orientation=orientation,
    )  # fmt: skip
    X = np.random.default_rng(5).uniform(P.xl, P.xu, (60, P.n_var))
    X[:, :3] = (6.0, 0.0, 1.0)  # first via-point out of reach
    d = P.decode(X)
    assert not d.reach_ok[:, 0].any() and d.reach_ok[:, 1:].sum() > 60
    line = q0 + np.arange(1, 5)[:, None] / 5 * (q1 - q0)
    np.testing.assert_allclose(d.q_via[:, 0], np.broadcast_to(line[0], (60, 6)), atol=0)
    F = cell.robot.link_frames(d.q_via[:, 1:])  # (60, 3, frames, 4, 4)
    ok = d.reach_ok[:, 1:]
    np.testing.assert_allclose(F[..., 5, :3, 3][ok], d.xyz[:, 1:][ok], atol=1e-9)
    if orientation == "slerp":
        R = np.broadcast_to(P.R_via[1:], (60, 3, 3, 3))
        np.testing.assert_allclose(F[..., -1, :3, :3][ok], R[ok], atol=1e-9)
    else:
        wrist = np.broadcast_to(line[1:, 3:], (60, 3, 3))
        np.testing.assert_array_equal(d.q_via[:, 1:, 3:][ok], wrist[ok])


def test_evaluation_does_not_depend_on_the_batch(cell):
    """A candidate's constraints are the same alone or among others (regression: the sample
    grid once followed the longest candidate of the batch)."""
    P = _m1_m2_problem(cell, "bspline", 4, (0.1, 2.0))
    rng = np.random.default_rng(4)
    X = rng.uniform(P.xl, P.xu, (30, P.n_var))
    X[:8] = P.seeds()[:8]
    together = P.evaluate(X)
    for i in range(len(X)):
        alone = P.evaluate(X[i : i + 1])
        np.testing.assert_array_equal(alone["G"][0], together["G"][i])
        assert alone["F"][0] == together["F"][i]


def test_near_clearances_are_lower_bounds(cell):
    """The swept clearances kept for a ``near`` candidate never exceed the true ones:
    brute force (a KD-tree per target) over every checked pair at every 4th sample."""
    from scipy.spatial import cKDTree

    P = _m1_m2_problem(cell, "bspline", 4, (0.1, 2.0))
    x = P.seeds()[9]
    ref = P.swept.near_samples(x.tobytes(), P.decode(x[None]))
    model = cell.collision_model
    n = cell.robot.n_joints
    clouds = cell.link_clouds
    bodies = [clouds[k] if k <= n else cell.tool.cloud for k in cell.body_frames]
    obstacles = [m.cloud for m in cell.machines] + [clouds[0].transform(cell.base)]
    trees = [cKDTree(o.points) for o in obstacles]
    ks = np.arange(0, len(ref.low), 4)
    assert np.isfinite(ref.low[ks]).sum() > 10
    for k in ks:
        world = [
            b.points @ ref.poses[k, i, :3, :3].T + ref.poses[k, i, :3, 3]
            for i, b in enumerate(bodies)
        ]
        swept = np.inf
        for p, (a, b) in enumerate(model.checked_pairs):
            i = model.body_names.index(a)
            if b in model.obstacle_names:
                d = trees[model.obstacle_names.index(b)].query(world[i])[0].min()
            else:
                d = cKDTree(world[model.body_names.index(b)]).query(world[i])[0].min()
            swept = min(swept, d - model.pair_inflation[p] - ref.sw[k, model.pair_motion[p]])
        assert ref.low[k] <= swept + 1e-12, (k, ref.low[k], swept)
        if ref.low[k] > -np.inf:  # and close to them where they are exact
            assert swept >= model.margin
            assert ref.low[k] >= min(swept, model.margin + P.swept.NEAR_MARGIN) - 1e-9


def test_near_candidate_proofs_change_no_bit(cell, monkeypatch):
    """evaluate(X, near=x) gives the same values, to the bit, as evaluate(X), for polls
    around x (same and other timings, clear and colliding ones, x itself in contact or
    not), while it checks far fewer configurations with the kernel."""
    # every candidate gets the collision test
    P = _m1_m2_problem(cell, "bspline", 4, (0.1, 2.0), cheap_first=False)
    col = P.column("collision")
    model = cell.collision_model
    checked = []
    real_query = type(model).query

    def counting(self, poses, spec):
        checked.append(len(poses) if spec.rows is None else len(spec.rows))
        return real_query(self, poses, spec)

    monkeypatch.setattr(type(model), "query", counting)
    rng = np.random.default_rng(3)
    seeds = P.seeds()
    r0 = P.evaluate(seeds)
    clear = seeds[r0["G"][:, col] <= 0]
    hit = seeds[r0["G"][:, col] > 0]
    assert len(clear) and len(hit)
    span = P.xu - P.xl
    verdicts = []
    for x in (clear[0], hit[0]):
        polls = [x + h * span * e for h in (0.002, -0.002, 0.05) for e in np.eye(P.n_var)]
        X = np.clip(np.vstack([*polls, rng.uniform(P.xl, P.xu, (6, P.n_var))]), P.xl, P.xu)
        checked.clear()
        plain = P.evaluate(X)
        n_plain = sum(checked)
        checked.clear()
        fast = P.evaluate(X, near=x)
        n_fast = sum(checked[1:])  # the first check is near's own
        for key in plain:
            np.testing.assert_array_equal(fast[key], plain[key], err_msg=key)
        verdicts.append(plain["G"][:, col] > 0)
        if x is clear[0]:
            assert n_fast < 0.5 * n_plain, (n_fast, n_plain)
    verdicts = np.concatenate(verdicts)
    assert verdicts.any() and not verdicts.all()
    with pytest.raises(InputError, match="near"):
        P.evaluate(X, near=x[:-1])


def test_search_clearance_is_a_lower_bound_of_the_exact_one(cell):
    """The coarse-to-fine, 'at least' collision pass of the search never overstates the
    clearance: per candidate it is <= the exact minimum over the same samples."""
    P = _m1_m2_problem(cell, "sextic-via", 1, (0.5, 3.0))
    rng = np.random.default_rng(11)
    X = rng.uniform(P.xl, P.xu, (40, P.n_var))
    X[:10] = P.seeds()[:10]
    r = P.evaluate(X)
    d = P.decode(X)
    checked = 0
    for i in np.flatnonzero(np.isfinite(r["clearance"])):
        traj = d.traj[i]
        K = int(np.ceil(float(traj.duration) / P.dt)) + 1
        t = np.linspace(0.0, float(traj.duration), K)
        exact = cell.check(traj.sample(t).q).clearance_m.min()
        if exact >= cell.margin:
            assert r["clearance"][i] <= exact + 1e-12
            checked += 1
        else:  # a contact: the search stops at the first one, but it does find it
            assert r["clearance"][i] < cell.margin and r["G"][i, P.column("collision")] > 0
    assert checked >= 5


def test_search_samples_and_position_column_match_the_profile(cell):
    """The search's grid samples (each candidate on its own grid of step <= dt) against
    the profile's numpy sampling, and the position column of G against the excess over
    the bounds on those samples, brute force."""
    P = _m1_m2_problem(cell, "bspline", 4, (0.1, 2.0))
    X = P.seeds()
    traj = P.decode(X).traj
    g = traj.sample_grids(P.dt)
    K, offs = g.counts, g.offsets
    np.testing.assert_array_equal(K, np.ceil(traj.duration / P.dt).astype(np.int64) + 1)
    lim = cell.robot.limits
    over = P.evaluate(X)["G"][:, P.column("position")]
    for c in range(len(K)):
        s = traj[c].sample(np.linspace(0.0, float(traj.duration[c]), K[c]))
        rows = slice(offs[c], offs[c + 1])
        for ours, ref in ((g.q, s.q), (g.qd, s.qd), (g.qdd, s.qdd)):
            np.testing.assert_allclose(ours[rows], ref, rtol=0, atol=1e-9)
        excess = np.maximum(s.q - lim.upper, lim.lower - s.q) / (lim.upper - lim.lower)
        assert over[c] == pytest.approx(excess.max(), abs=1e-12)


def test_anchor_sweeps_against_a_loop():
    """The anchors' sweeps against a plain loop (a deliberate test of a private kernel:
    the swept test's bookkeeping has no public face)."""
    from cloudtraj.planning._kernels import anchor_sweeps

    rng = np.random.default_rng(2)
    K = np.array([1, 2, 5, 9, 13])
    offs = np.concatenate([[0], np.cumsum(K)]).astype(np.int64)
    M, P, m = int(offs[-1]), 3, 4
    S = rng.uniform(0, 1, (M - 1, P))
    sw, swa = np.empty((M, P)), np.empty((M, P))
    anchor = np.empty(M, dtype=np.int64)
    anchor_sweeps(S, offs, m, sw, anchor, swa)
    for c in range(len(K)):
        e0, k_c = offs[c], K[c]
        steps = S[e0 : e0 + k_c - 1]
        anchors = sorted({*range(0, k_c, m), k_c - 1})
        for k in range(k_c):
            lo = steps[k - 1] if k > 0 else 0.0
            hi = steps[k] if k < k_c - 1 else 0.0
            np.testing.assert_array_equal(sw[e0 + k], 0.5 * np.maximum(lo, hi))
            near = min(anchors, key=lambda a, k=k: (abs(a - k), a))
            assert anchor[e0 + k] == e0 + near
        for a in anchors:
            mine = [k for k in range(k_c) if anchor[e0 + k] == e0 + a]
            want = np.max(
                [sw[e0 + k] + steps[min(a, k) : max(a, k)].sum(axis=0) for k in mine], axis=0
            )
            np.testing.assert_allclose(swa[e0 + a], want, rtol=1e-15, atol=0)


def _brute_clearances(cell, poses):
    """Per configuration and checked pair, the exact point distance less the pair's
    inflation for sampling (K, P) by KD-trees."""
    from scipy.spatial import cKDTree

    model = cell.collision_model
    n = cell.robot.n_joints
    clouds = [cell.link_clouds[k] if k <= n else cell.tool.cloud for k in cell.body_frames]
    obstacles = [m.cloud.points for m in cell.machines]
    obstacles.append(cell.link_clouds[0].transform(cell.base).points)
    assert len(obstacles) == len(model.obstacle_names)
    trees = [cKDTree(o) for o in obstacles]
    body_trees = [cKDTree(c.points) for c in clouds]
    out = np.empty((len(poses), len(model.checked_pairs)))
    for p, (a_name, b_name) in enumerate(model.checked_pairs):
        a = model.body_names.index(a_name)
        for k in range(len(poses)):
            W = clouds[a].points @ poses[k, a, :3, :3].T + poses[k, a, :3, 3]
            if b_name in model.obstacle_names:
                tree = trees[model.obstacle_names.index(b_name)]
            else:  # self pair: the source in the target body's frame
                b = model.body_names.index(b_name)
                Tb = poses[k, b]
                W = (W - Tb[:3, 3]) @ Tb[:3, :3]
                tree = body_trees[b]
            out[k, p] = tree.query(W)[0].min() - model.pair_inflation[p]
    return out


@pytest.mark.slow  # minutes of real plans or brute force; run with -m slow
def test_search_collision_verdict_against_brute_force(cell):
    """The search's collision verdict against brute force (KD-trees, every sample, every
    pair), on the path samples it uses (evenly spaced fractions of the motion):

    * a candidate whose every sample has every pair at least margin + sweep apart (the
      sweep being half the larger of the pair's steps to the neighbouring samples) is
      called clear;
    * a candidate called clear is clear on a path sampled 8 times more finely;
    * a candidate with a sample closer than the margin is called in contact.
    """
    P = _m1_m2_problem(cell, "sextic-via", 1, (0.5, 3.0), path_step=0.05)
    model = cell.collision_model
    margin = cell.margin
    X = P.seeds()
    r = P.evaluate(X)
    d = P.decode(X)
    tested = np.flatnonzero(np.isfinite(r["clearance"]))  # the others failed cheap limits
    verdicts = {"rule": 0, "clear": 0, "contact": 0}
    for i in tested[:8]:
        traj = d.traj[i]
        T = float(traj.duration)
        K = int(P.swept.path_counts(d.q_via[i : i + 1])[0])
        poses = cell.body_poses(traj.sample(np.linspace(0.0, 1.0, K) * T).q)
        steps = model.pair_steps(poses)
        zero = np.zeros((1, steps.shape[1]))
        sw = 0.5 * np.maximum(np.vstack([zero, steps]), np.vstack([steps, zero]))
        dist = _brute_clearances(cell, poses)
        called_clear = r["G"][i, P.column("collision")] <= 0
        if np.all(dist >= margin + sw):
            assert called_clear, i
            verdicts["rule"] += 1
        if called_clear:
            fine = cell.body_poses(traj.sample(np.linspace(0.0, 1.0, 8 * (K - 1) + 1) * T).q)
            assert _brute_clearances(cell, fine).min() >= margin - 1e-9, i
            verdicts["clear"] += 1
        if dist.min() < margin:
            assert not called_clear, i
            verdicts["contact"] += 1
    assert verdicts["clear"] >= 2 and verdicts["contact"] >= 1, verdicts


@pytest.mark.parametrize("profile", ["quintic", "sextic-via", "bspline"])
def test_collision_verdict_belongs_to_the_path(cell, profile):
    """A candidate and the same path traversed 2x faster or slower (every interval scaled)
    get the same collision verdict and clearance: samples sit at fractions of the motion."""
    # M3 -> M4: the clear straight line since clearances count the sampling (M2 -> M3 was)
    fr, to = ("M3", "M4") if profile == "quintic" else ("M1", "M2")
    # (cheap_first off: the limits depend on the speed; the collision must not)
    P = _m1_m2_problem(cell, profile, 4, (0.05, 40.0), start=fr, goal=to, cheap_first=False)
    col = P.column("collision")
    X = P.seeds()
    n_w = P.p + 1
    r = P.evaluate(X)
    verdicts = r["G"][:, col] <= 0
    for scale in (2.0, 0.5):
        Y = X.copy()
        Y[:, -n_w:] *= scale
        ry = P.evaluate(Y)
        np.testing.assert_array_equal(ry["G"][:, col] <= 0, verdicts)
        np.testing.assert_allclose(ry["clearance"], r["clearance"], rtol=0, atol=1e-9)
    assert verdicts.any() and (profile == "quintic" or not verdicts.all())


@pytest.mark.slow  # minutes of real plans or brute force; run with -m slow
def test_fast_clear_line_is_called_clear(cell):
    """M3 -> M4's straight joint-space line is clear by 27 mm (margin 20 mm; M2 -> M3's,
    26.5 mm before clearances counted the sampling, is 9.8 mm now). At the
    default path step, neighbouring samples move more than that slack near M4: without
    refinement the line is not proven clear; with it, the motion around those samples is
    subdivided and the line is called clear, in 1 s as in 10 s (the old time-step rule
    charged the fast line for its speed). Brute force on a dense sampling confirms it."""
    # (cheap_first off: 1 s is beyond the velocity limits: test the collision alone)
    P0, P = (
        _m1_m2_problem(
            cell, "quintic", 0, (0.05, 40.0), start="M3", goal="M4", cheap_first=False,
            refine_levels=levels,
        )
        for levels in (0, 1)
    )  # fmt: skip
    X = np.array([[1.0], [10.0]])
    assert np.all(P0.evaluate(X)["G"][:, P0.column("collision")] > 0)
    assert np.all(P.evaluate(X)["G"][:, P.column("collision")] <= 0)
    traj = P.decode(X[:1]).traj[0]
    poses = cell.body_poses(traj.sample(np.linspace(0.0, 1.0, 400)).q)
    assert _brute_clearances(cell, poses).min() > cell.margin


@pytest.mark.parametrize("profile", ["quintic", "quintic-via", "sextic-via", "bspline"])
def test_compiled_peaks_equal_the_profile_peaks(cell, profile):
    """The search's compiled derivative peaks (PiecewisePolynomial.derivative_peaks)
    against PiecewisePolynomial.peaks (closed forms and companion matrices), on random
    candidates of every profile, and the velocity and acceleration columns of G from
    them."""
    P = _m1_m2_problem(cell, profile, 4, (0.05, 2.0))
    X = np.random.default_rng(9).uniform(P.xl, P.xu, (60, P.n_var))
    traj = P.decode(X).traj
    ref = traj.peaks()
    v, a, j = traj.derivative_peaks((1, 2, 3))
    np.testing.assert_allclose(v, ref.qd, rtol=1e-12, atol=0)
    np.testing.assert_allclose(a, ref.qdd, rtol=1e-12, atol=0)
    np.testing.assert_allclose(j, ref.qddd, rtol=1e-12, atol=1e-12 * ref.qddd.max())
    G = P.evaluate(X)["G"]
    lim = cell.robot.limits
    for name, peak, L in (
        ("velocity", ref.qd, lim.velocity),
        ("acceleration", ref.qdd, lim.acceleration),
    ):
        want = np.max(peak / L, axis=-1) - 1.0
        np.testing.assert_allclose(G[:, P.column(name)], want, rtol=1e-12, atol=1e-12)


def test_processes_give_the_same_plan(cell, monkeypatch):
    """Populations shared by forked processes give the same plan, to the bit, as one
    process; inside a daemonic process (a Dask worker) nothing is forked."""
    from cloudtraj.planning import parallel

    shared = []
    original = parallel.SharedEvaluation.evaluate

    def spy(self, problem, X, near=None):
        shared.append(bool(self.pids) and len(X) >= 2 * self.MIN_CHUNK)
        return original(self, problem, X, near)

    monkeypatch.setattr(parallel.SharedEvaluation, "evaluate", spy)
    runs = [
        plan(cell, "M1", "M2", profile="bspline", n_via=3, seed=3, options=FAST, processes=n)
        for n in (1, 2)
    ]
    assert any(shared)  # the second run did share its populations
    assert json.dumps(_strip(runs[0].to_dict())) == json.dumps(_strip(runs[1].to_dict()))
    assert parallel.usable_processes(2) == 2
    with pytest.raises(InputError, match="processes"):
        plan(cell, "M1", "M2", options=FAST, processes=0)
    monkeypatch.setattr(parallel.multiprocessing.current_process(), "daemon", True)
    assert parallel.usable_processes(2) == 1


@pytest.mark.parametrize("processes", [2, 3])
def test_shared_evaluation_deals_out_the_same_bits(cell, processes):
    """Shares dealt out over processes (every n-th candidate, odd sizes, a near candidate
    passed along) come back in order, to the same bits as one process."""
    from cloudtraj.planning.parallel import SharedEvaluation

    P = _m1_m2_problem(cell, "sextic-via", 1, (0.5, 3.0))
    X = np.random.default_rng(8).uniform(P.xl, P.xu, (37, P.n_var))
    near = X[5]
    alone = P.evaluate_here(X, near)
    with SharedEvaluation([P], processes) as shared:
        assert len(shared.pids) == processes - 1
        together = [P.evaluate(X, near=near)]
        shared.shares[:] = [0.6, 0.3, 0.1][:processes]  # other shares: the same bits
        assert np.bincount(shared.deal(37, processes))[1] < 37 // processes
        together.append(P.evaluate(X, near=near))
    for r in together:
        assert set(r) == set(alone)
        for key in alone:
            np.testing.assert_array_equal(r[key], alone[key], err_msg=key)


def test_shared_evaluation_learns_the_shares_and_deals_evenly():
    """Shares move towards equal finishing times (a running average, each within [1/2, 2]
    of an equal one) and are dealt out along the population, each process's candidates
    evenly spread."""
    from cloudtraj.planning.parallel import SharedEvaluation

    shared = SharedEvaluation([], 2)
    owner = shared.deal(40, 2)
    assert owner.tolist() == [0, 1] * 20
    for _ in range(40):  # the child takes 1.5 times as long per candidate
        count = np.bincount(owner, minlength=2)
        shared.learn(owner, count * np.array([1.0, 1.5]))
        owner = shared.deal(40, 2)
    # equal finishing times: 24 x 1 = 16 x 1.5
    assert np.bincount(owner).tolist() == [24, 16]
    gaps = np.diff(np.flatnonzero(owner == 1))
    assert gaps.min() >= 2 and gaps.max() <= 3  # spread out, not in a run
    for _ in range(40):  # much slower: the share stops at half an equal one
        shared.learn(owner, np.bincount(owner, minlength=2) * np.array([1.0, 10.0]))
        owner = shared.deal(40, 2)
    assert shared.shares[1] == pytest.approx(0.25, abs=1e-3)
    assert np.bincount(shared.deal(40, 2)).tolist() == [30, 10]


def test_shared_evaluation_survives_a_killed_child(cell):
    """A forked child that dies (killed, out of memory) is not waited for: the population
    is evaluated in the parent, to the same bits."""
    import os
    import signal

    from cloudtraj.planning.parallel import SharedEvaluation

    P = _m1_m2_problem(cell, "sextic-via", 1, (0.5, 3.0))
    X = np.random.default_rng(3).uniform(P.xl, P.xu, (32, P.n_var))
    alone = P.evaluate_here(X)
    with SharedEvaluation([P], 2) as shared:
        first = P.evaluate(X)
        (pid,) = shared.pids
        os.kill(pid, signal.SIGKILL)  # the pool notices when it next waits for it
        after = P.evaluate(X)
        assert not shared.pids  # given up; the rest runs here
    for r in (first, after):
        for key in ("F", "G"):
            np.testing.assert_array_equal(r[key], alone[key])


def test_torque_scale_is_exact_on_the_verification_samples(cell):
    """torque_scale's s against brute force: the candidate scaled by s meets the torque
    limits on the 1 ms verification's own samples under its between-samples rule (the
    envelope, issue 37 part 5) with equality (to 1e-6), and scaled by 0.999 s it does not:
    tau = g + d / s^2 is exact, and the envelope's bound is found to 1e-13 in 1 / s^2. The
    raw samples at s stay strictly below the limit (the envelope is stricter)."""
    from cloudtraj.planning.optimize import torque_scale
    from cloudtraj.planning.verify import verify_profile

    P = _m1_m2_problem(cell, "sextic-via", 1, (0.05, 40.0))
    x = P.x0()
    x[-2:] = [0.3, 0.3]  # far too fast: torque-limited
    s = torque_scale(P, x, 0.001)
    assert 1.0 < s < 10.0
    ratios = []
    for f in (1.0, 0.999):
        y = x.copy()
        y[-2:] *= s * f
        ver, _ = verify_profile(cell, P.decode(y[None]).traj[0], 0.001)
        ratios.append(float(ver.torque_ratio.max()))
    assert abs(ratios[0] - 1.0) < 1e-6
    assert ratios[1] > 1.0 + 1e-4
    # At s the torque holds between the 1 ms samples too: 0.1 ms samples, raw, within it.
    y = x.copy()
    y[-2:] *= s
    tr = P.decode(y[None]).traj[0]
    fine = tr.sample(np.linspace(0.0, float(tr.duration), int(float(tr.duration) / 1e-4) + 2))
    tau = cell.robot.inverse_dynamics(fine.q, fine.qd, fine.qdd)
    assert np.max(np.abs(tau) / cell.robot.limits.torque) <= 1.0


def test_alpha_one_plan_is_feasible(cell):
    """alpha = 1 (time alone): the final time scaling is exact against the 1 ms check, so
    a plan the search calls feasible passes verification, at its limits."""
    res = plan(cell, "M1", "M2", profile="sextic-via", alpha=1.0, seed=1, options=FAST)
    assert res.feasible, res.message
    peak = max(res.velocity_ratio.max(), res.acceleration_ratio.max(), res.torque_ratio.max())
    assert 0.999 <= peak <= 1.0 + 1e-9


@pytest.mark.parametrize("alpha", [0.25, 0.75])
def test_bspline_is_never_worse_than_the_sextic(cell, alpha):
    """The B-spline starts from the sextic's plan (searched with the same options and
    seed), reproduced by joint-space via-points: on the same task and alpha its objective
    is no worse."""
    rs = plan(cell, "M1", "M2", profile="sextic-via", alpha=alpha, seed=2, options=FAST)
    rb = plan(cell, "M1", "M2", profile="bspline", alpha=alpha, seed=2, options=FAST)
    assert rs.feasible and rb.feasible
    assert rb.objective <= rs.objective


def test_joint_space_seed_reproduces_a_sextic(cell):
    """seed_from_path in joint space: the B-spline through 4 of a sextic's configurations
    at its times stays within 1e-3 rad of it (a closed-form reference: the sextic itself)
    and has no more jerk."""
    from cloudtraj.planning.problem import PlanProblem
    from cloudtraj.trajectory.profiles import SexticVia

    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    qv = 0.5 * (q0 + q1) + np.array([0.2, -0.1, 0.1, 0.3, 0.1, 0.2])
    sx = SexticVia(q0[None], qv[None], q1[None], np.array([2.8]), np.array([1.4]))[0]
    P = PlanProblem(
        cell, q0, q1, profile="bspline", n_via=4, alpha=0.5, dt=0.025, lead="wrist",
        via_box=np.zeros((2, 3)), w_bounds=(0.1, 5.0), via_space="joint",
    )  # fmt: skip
    b = P.decode(P.seed_from_path(sx)[None]).traj[0]
    t = np.linspace(0.0, 2.8, 300)
    assert np.abs(b.sample(t).q - sx.sample(t).q).max() < 1e-3
    assert b.jerk_integral().sum() <= sx.jerk_integral().sum() * (1 + 1e-9)
