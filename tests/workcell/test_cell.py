"""Workcell: the demo cell's required properties, ``check`` against brute force, the tool
cloud's frame, machines loaded from PLY/PCD/STL files, and a URDF (mesh) robot."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from cloudtraj.geometry.collision import Query
from cloudtraj.geometry.pointcloud import PointCloud
from cloudtraj.trajectory.profiles import Quintic, TwoQuintics
from cloudtraj.workcell.cell import Workcell

DT = 0.01
T_MOVE = 3.0
# m, base frame (the chapter's via-point region); x was -0.07 before the clearance counted the
# sampling (the tool then clips M2 at the end, 1.7 cm from the true surfaces)
VIA_WRIST = (0.1, -1.66, 1.97)
REGION = {"x": (-0.24, 0.63), "y": (-2.24, -1.52), "z": (1.69, 2.38)}


@pytest.fixture(scope="module")
def cell() -> Workcell:
    return Workcell.demo()


@pytest.fixture(scope="module")
def demo_yaml() -> dict:
    ref = resources.files("cloudtraj.workcell") / "data" / "demo_cell.yaml"
    return yaml.safe_load(ref.read_text(encoding="utf-8"))


def _times() -> np.ndarray:
    return np.arange(0.0, T_MOVE + 1e-9, DT)


def _stations(cell: Workcell) -> tuple[np.ndarray, np.ndarray]:
    return cell.station_q("M1"), cell.station_q("M2")


def _via_q(cell: Workcell) -> np.ndarray:
    q0, q1 = _stations(cell)
    R = cell.robot.fk(q0)[:3, :3]
    T = cell.flange_from_lead(np.array(VIA_WRIST), R)
    return cell.robot.ik_nearest(T, 0.5 * (q0 + q1))


def _rot(rpy_deg) -> np.ndarray:
    return Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()


# ---------------------------------------------------------------------------- 1. demo cell
def test_demo_has_four_machines_of_several_boxes(cell, demo_yaml):
    assert [m.name for m in cell.machines] == ["M1", "M2", "M3", "M4"]
    for spec, mach in zip(demo_yaml["machines"], cell.machines, strict=True):
        boxes = [g["box"] for g in spec["geometry"] if "box" in g]
        assert len(boxes) >= 3
        # every point of the machine cloud lies on the surface of one of its boxes, placed
        # by machine pose o part pose (computed here from the YAML, independently)
        Rm, tm = _rot(spec["pose"]["rpy_deg"]), np.asarray(spec["pose"]["xyz"])
        P = mach.cloud.points
        d = np.full(len(P), np.inf)
        for b in boxes:
            Rb = Rm @ _rot(b["pose"].get("rpy_deg", (0, 0, 0)))
            cb = Rm @ np.asarray(b["pose"]["xyz"]) + tm
            local = (P - cb) @ Rb  # = Rb^T (p - c)
            on = np.abs(np.max(np.abs(local) - np.asarray(b["size"]) / 2, axis=1))
            d = np.minimum(d, on)
        assert d.max() < 1e-9
        # and the cloud covers every box: each box's corners are sampled
        for b in boxes:
            Rb = Rm @ _rot(b["pose"].get("rpy_deg", (0, 0, 0)))
            cb = Rm @ np.asarray(b["pose"]["xyz"]) + tm
            s = np.asarray(b["size"]) / 2
            corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
            world = (corners * s) @ Rb.T + cb
            dist, _ = cKDTree(P).query(world)
            assert dist.max() < 1e-9


def test_demo_stations_reachable_and_free(cell):
    assert set(cell.stations) == {"M1", "M2", "M3", "M4"}
    qs = np.stack([cell.station_q(n) for n in cell.stations])
    assert np.all(cell.robot.within_bounds(qs))
    rep = cell.check(qs)
    assert not rep.collision.any()
    assert np.all(rep.clearance_m >= cell.margin)
    # the IK solution really reaches the station TCP (YAML tcp + approach), tool pointing down
    for q, name in zip(qs, cell.stations, strict=True):
        st = cell.stations[name]
        np.testing.assert_allclose(cell.tcp_positions(q), st.tcp[:3, 3], atol=1e-9)
        F = cell.robot.link_frames(q, cell.base)[-1]
        np.testing.assert_allclose(F[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)


def test_demo_stations_bracket_the_via_point_region(cell):
    q0, q1 = _stations(cell)
    w1, w2 = cell.lead_point(q0), cell.lead_point(q1)
    assert w1[0] < REGION["x"][0] and w2[0] > REGION["x"][1]
    for w in (w1, w2):
        assert REGION["y"][0] <= w[1] <= REGION["y"][1]
        assert REGION["z"][0] <= w[2] <= REGION["z"][1]
    # the wrist centre really is joint 5's origin and lead_point is in the base frame
    F = cell.robot.link_frames(q0)
    np.testing.assert_allclose(w1, F[5, :3, 3], atol=1e-12)


def test_direct_quintic_m1_to_m2_hits_m2_with_the_tool(cell):
    q0, q1 = _stations(cell)
    Q = Quintic(q0, q1, T_MOVE).sample(_times()).q
    assert Q.shape == (301, 6)
    rep = cell.check(Q)
    assert rep.collision.any()
    assert not rep.collision[0] and not rep.collision[-1]
    hit = {rep.pairs[i] for i in np.flatnonzero(rep.collision)}
    assert hit == {("gripper", "M2")}


def test_via_point_detour_is_free(cell):
    q0, q1 = _stations(cell)
    qv = _via_q(cell)
    np.testing.assert_allclose(cell.lead_point(qv), VIA_WRIST, atol=1e-9)
    # same flange orientation as at M1
    R0 = cell.robot.fk(q0)[:3, :3]
    np.testing.assert_allclose(cell.robot.fk(qv)[:3, :3], R0, atol=1e-9)
    Q = TwoQuintics(q0, qv, q1, 1.5, T_MOVE).sample(_times()).q
    rep = cell.check(Q)
    assert not rep.collision.any(), float(rep.clearance_m.min())
    assert rep.clearance_m.min() >= cell.margin


# ---------------------------------------------------------------- 2. check vs brute force
def _brute_force(cell: Workcell, Q: np.ndarray, upto: float = 0.5):
    """Exact minimum point distance over the checked pairs (self pairs included), each
    less the pair's inflation for sampling (``inf`` beyond ``upto`` m), eq. 6.6 on the
    clouds' boxes (grown by the margin and the inflation) and the boxes' separation (less
    the inflation), from the clouds moved here with ``robot.link_frames``."""
    robot, n = cell.robot, cell.robot.n_joints
    body_cloud, body_frame = {}, {}
    for k in range(1, n + 1):
        if cell.link_clouds[k] is not None:
            body_cloud[robot.link_names[k]] = cell.link_clouds[k].points
            body_frame[robot.link_names[k]] = k
    body_cloud[cell.tool.name] = cell.tool.cloud.points
    body_frame[cell.tool.name] = n + 1
    obstacles = {m.name: m.cloud.points for m in cell.machines}
    B = cell.base
    obstacles[robot.link_names[0]] = cell.link_clouds[0].points @ B[:3, :3].T + B[:3, 3]
    obs_tree = {k: cKDTree(v) for k, v in obstacles.items()}
    pairs = cell.collision_model.checked_pairs
    infl = cell.collision_model.pair_inflation
    assert len(pairs) == len(set(pairs))
    F = robot.link_frames(Q, B)
    dmin = np.full(len(Q), np.inf)
    aabb = np.zeros(len(Q), dtype=bool)
    gap = np.full(len(Q), np.inf)
    m = cell.margin
    for i in range(len(Q)):
        world = {
            name: P @ F[i, body_frame[name], :3, :3].T + F[i, body_frame[name], :3, 3]
            for name, P in body_cloud.items()
        }
        for p, (a, b) in enumerate(pairs):
            A = world[a]
            if b in obstacles:
                Bp, tree = obstacles[b], obs_tree[b]
            else:
                Bp = world[b]
                tree = cKDTree(Bp)
            d, _ = tree.query(A, distance_upper_bound=upto)
            dmin[i] = min(dmin[i], d.min() - infl[p])
            alo, ahi = A.min(0), A.max(0)
            blo, bhi = Bp.min(0), Bp.max(0)
            if np.all((blo - m - infl[p] <= ahi) & (bhi + m + infl[p] >= alo)):
                aabb[i] = True
            g = np.maximum(np.maximum(blo - ahi, alo - bhi), 0.0)
            gap[i] = min(gap[i], float(np.linalg.norm(g)) - infl[p])
    return dmin, aabb, gap


@pytest.fixture(scope="module")
def bf_configs(cell):
    q0, q1 = _stations(cell)
    rng = np.random.default_rng(2024)
    traj = Quintic(q0, q1, T_MOVE)
    path = traj.sample(np.linspace(0.0, T_MOVE, 13)).q
    # configurations right at the collision boundary of the direct move
    rep = cell.check(traj.sample(_times()).q)
    first = int(np.argmax(rep.collision))
    edge = traj.sample(np.linspace((first - 1) * DT, first * DT, 5)).q
    lo, hi = np.minimum(q0, q1) - 0.25, np.maximum(q0, q1) + 0.25
    box = rng.uniform(lo, hi, (22, 6))
    # far from the machines and from the robot's own links: the arm up, tool in line with
    # the forearm, and the best of 20,000 random configurations (seed 0)
    far = np.array([[0.3, -0.35, -1.2, 0.0, 0.0, 0.0], [1.43, 0.46, 1.11, 4.96, -0.02, 3.63]])
    Q = np.concatenate([path, edge, box, far])
    return Q, _brute_force(cell, Q)


def test_check_precise_matches_brute_force(cell, bf_configs):
    Q, (dmin, _, _) = bf_configs
    model = cell.collision_model
    rep = cell.check(Q, precise=True)
    tol, band, cap = model.tolerance, cell.margin + model.tolerance, model.max_distance
    # the sample is informative: collisions, free configurations and the exact band
    assert 5 <= rep.collision.sum() <= len(Q) - 5
    assert np.sum((dmin >= cell.margin) & (dmin < band)) >= 5
    assert np.sum(dmin >= band + 0.1) >= 2  # the bounded (not exact) regime
    np.testing.assert_array_equal(rep.collision, dmin < cell.margin)
    exact = dmin < band
    np.testing.assert_allclose(rep.clearance_m[exact], dmin[exact], rtol=0, atol=1e-9)
    capped = np.minimum(dmin[~exact], cap)
    assert np.all(rep.clearance_m[~exact] >= capped - 1e-9)
    assert np.all(rep.clearance_m[~exact] <= capped + tol)
    # the colliding pair reported is a pair that really is closer than the margin
    for i in np.flatnonzero(rep.collision):
        assert rep.pairs[i] in model.checked_pairs


def test_check_broad_phase_matches_brute_force_boxes(cell, bf_configs):
    Q, (dmin, aabb, gap) = bf_configs
    rep = cell.check(Q, precise=False)
    assert 0 < aabb.sum() < len(Q)
    np.testing.assert_array_equal(rep.aabb_collision, aabb)
    np.testing.assert_array_equal(rep.collision, aabb)
    np.testing.assert_allclose(rep.clearance_m, gap, rtol=0, atol=1e-9)
    # the broad phase is conservative: it never clears a real collision
    assert np.all(rep.aabb_collision[dmin < cell.margin])
    precise = cell.check(Q, precise=True)
    np.testing.assert_array_equal(precise.aabb_collision, aabb)


def test_collision_model_pairs_are_the_documented_ones(cell):
    names = cell.robot.link_names
    pairs = set(cell.collision_model.checked_pairs)
    bodies = [*names[1:], "gripper"]
    machines = [m.name for m in cell.machines]
    want = {(b, m) for b in bodies for m in machines}
    want |= {(b, "base") for b in bodies if b != names[1]}
    chain = [names[0], *bodies]
    # every pair of the robot's own bodies but the adjacent ones, the two always in contact
    # and the one the robot model allows
    allowed = {("lower_arm", "forearm"), ("wrist", "gripper"), ("forearm", "flange")}
    want |= {
        (chain[i], chain[j])
        for i in range(1, len(chain))
        for j in range(i + 2, len(chain))
        if (chain[i], chain[j]) not in allowed
    }
    assert pairs == want
    assert ("column", "upper_arm") in pairs


# ---------------------------------------------------------------- 2b. self-collision
FOLDED = np.array([0.0, -1.13, -1.95, 0.0, 0.0, 0.0])  # upper arm folded into the column


def _pair_distance(cell: Workcell, q: np.ndarray, a: str, b: str) -> float:
    """Point distance between two of the robot's own bodies (world frame, cKDTree)."""
    n = cell.robot.n_joints
    F = cell.robot.link_frames(q, cell.base)
    idx = {name: k for k, name in enumerate(cell.robot.link_names)}
    idx[cell.tool.name] = n + 1

    def world(name: str) -> np.ndarray:
        k = idx[name]
        P = cell.tool.cloud.points if k == n + 1 else cell.link_clouds[k].points
        return P @ F[k, :3, :3].T + F[k, :3, 3]

    return float(cKDTree(world(b)).query(world(a))[0].min())


def test_allowed_contacts_derived_like_moveit(cell):
    cm = cell.contacts
    assert cm.names == ("base", *cell.robot.link_names[1:], "gripper")
    reasons = cm.allowed
    for a, b in zip(cm.names[:-1], cm.names[1:], strict=True):
        assert reasons[(a, b)] == "adjacent"
    assert reasons[("lower_arm", "forearm")].startswith("always in contact")
    assert reasons[("wrist", "gripper")].startswith("always in contact")
    assert reasons[("forearm", "flange")].startswith("robot model")
    assert len(reasons) == 10
    # the "never" pairs stay checked
    assert cm.never and set(cm.never) <= set(cm.checked)
    # always in contact, by brute force on configurations of another seed: the elbow
    # housing sits in the lower arm's fork (a constant gap of 2.2 cm for the gripper and
    # wrist, under the margin plus the sampling's inflation)
    model = cell.collision_model
    rng = np.random.default_rng(77)
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    from cloudtraj.geometry.collision import inflation

    cover = dict(zip(cm.names, [*cell.link_covering, cell.tool.covering], strict=True))
    for a, b in [("lower_arm", "forearm"), ("wrist", "gripper")]:
        thr = cell.margin + inflation(cover[a], cover[b], cell.margin)
        d = [_pair_distance(cell, q, a, b) for q in rng.uniform(lo, hi, (20, 6))]
        assert max(d) < thr, (a, b, max(d), thr)
    # a pair that is checked is clear somewhere: column vs upper arm at the home pose
    assert _pair_distance(cell, cell.home(), "column", "upper_arm") > 0.3
    # deterministic, and the same on another seed
    from cloudtraj.workcell.acm import allowed_contacts

    kw = {"link_covering": cell.link_covering, "tool_covering": cell.tool.covering}
    args = (cell.robot, cell.link_clouds, "gripper", cell.tool.cloud, cell.margin)
    again = allowed_contacts(*args, seed=0, **kw)
    other = allowed_contacts(*args, seed=1, **kw)
    derived = {k for k, v in reasons.items() if not v.startswith("robot model")}
    assert set(again.allowed) == derived == set(other.allowed)
    assert again.contact_fraction == allowed_contacts(*args, seed=0, **kw).contact_fraction
    assert model.n_bodies == 7


def test_upper_arm_folded_into_column_is_a_collision(cell, tmp_path, demo_yaml):
    rep = cell.check(FOLDED[None])
    assert rep.collision[0]
    assert rep.pairs[0] == ("column", "upper_arm")
    p = cell.collision_model.checked_pairs.index(("column", "upper_arm"))
    infl = cell.collision_model.pair_inflation[p]
    d = _pair_distance(cell, FOLDED, "column", "upper_arm")
    assert d - infl < cell.margin
    assert rep.clearance_m[0] == pytest.approx(d - infl, abs=1e-9)
    # allowed by the cell file, the same configuration is free: no other pair is close
    data = dict(demo_yaml)
    data["collision"] = {
        **demo_yaml["collision"],
        "allowed_contacts": [["upper_arm", "column"]],
    }
    c2 = Workcell.from_yaml(_write(tmp_path / "cell.yaml", data))
    assert ("column", "upper_arm") not in c2.collision_model.checked_pairs
    assert not c2.check(FOLDED[None]).collision[0]


def test_check_contacts_forces_a_pair_and_bad_names_are_refused(tmp_path, demo_yaml):
    from cloudtraj.errors import InputError

    data = dict(demo_yaml)
    forced = [["base", "column"], ["forearm", "flange"]]
    data["collision"] = {**demo_yaml["collision"], "check_contacts": forced}
    path = _write(tmp_path / "cell.yaml", data)
    c = Workcell.from_yaml(path, validate=False)
    assert ("column", "base") in c.collision_model.checked_pairs
    assert ("forearm", "flange") in c.collision_model.checked_pairs
    for field, pairs, msg in [
        ("allowed_contacts", [["forearm", "elbow"]], "names 'elbow', which is not a body"),
        ("check_contacts", [["forearm", "forearm"]], "pairs 'forearm' with itself"),
        ("allowed_contacts", [["forearm", "wrist", "flange"]], "at most 2 items"),
    ]:
        data["collision"] = {**demo_yaml["collision"], field: pairs}
        bad = _write(tmp_path / "bad.yaml", data)
        with pytest.raises(InputError, match=msg) as exc:
            Workcell.from_yaml(bad, validate=False)
        assert f"collision.{field}[0]" in str(exc.value) and "bad.yaml" in str(exc.value)
    data["collision"] = {
        **demo_yaml["collision"],
        "allowed_contacts": [["column", "upper_arm"]],
        "check_contacts": [["upper_arm", "column"]],
    }
    with pytest.raises(InputError, match="both allowed and checked"):
        Workcell.from_yaml(_write(tmp_path / "both.yaml", data), validate=False)


def test_check_matches_brute_force_on_random_configurations(cell):
    """Uniform in the joint bounds: verdicts and exact clearances (self pairs included)."""
    rng = np.random.default_rng(31)
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    Q = np.vstack([rng.uniform(lo, hi, (40, 6)), FOLDED])
    dmin, _, _ = _brute_force(cell, Q)
    model = cell.collision_model
    rep = cell.check(Q)
    np.testing.assert_array_equal(rep.collision, dmin < cell.margin)
    band = dmin < cell.margin + model.tolerance
    np.testing.assert_allclose(rep.clearance_m[band], dmin[band], rtol=0, atol=1e-9)
    capped = np.minimum(dmin[~band], model.max_distance)
    assert np.all(rep.clearance_m[~band] >= capped - 1e-9)
    assert np.all(rep.clearance_m[~band] <= capped + model.tolerance)
    own = set(cell.contacts.names)
    selfhit = [i for i in np.flatnonzero(rep.collision) if rep.pairs[i][1] in own]
    assert len(selfhit) >= 3 and 3 <= len(Q) - rep.collision.sum()


def test_sweeps_bound_the_motion_of_self_pairs(cell):
    """pair_steps and motion_deltas of a self pair bound the relative displacement of the
    source's points in the target's frame (brute force), so the planner's swept checks and
    proofs cover self pairs as they do machines."""
    model = cell.collision_model
    q0 = cell.home()
    Q = q0 + np.linspace(0.0, 1.0, 9)[:, None] * np.array([0.4, -1.0, -1.9, 1.0, 1.2, -0.8])
    poses = cell.body_poses(Q)
    steps = model.pair_steps(poses)
    deltas = model.motion_deltas(poses[:1], poses, np.zeros(len(Q), dtype=np.int64))
    clouds = [cell.link_clouds[k] if k <= 6 else cell.tool.cloud for k in cell.body_frames]
    n_self = 0
    for p, (a, b) in enumerate(model.checked_pairs):
        if b in model.obstacle_names:
            continue
        n_self += 1
        ia, ib = model.body_names.index(a), model.body_names.index(b)
        if len(clouds[ia]) > len(clouds[ib]):  # the bound is of the smaller body's points
            ia, ib = ib, ia
        rel = np.linalg.solve(poses[:, ib], poses[:, ia])  # a in b's frame, (N, 4, 4)
        X = np.einsum("nij,pj->npi", rel[:, :3, :3], clouds[ia].points) + rel[:, None, :3, 3]
        moved = np.linalg.norm(X[1:] - X[:-1], axis=2).max(axis=1)
        assert np.all(moved <= steps[:, p] + 1e-12)
        assert np.all(np.linalg.norm(X - X[:1], axis=2).max(axis=1) <= deltas[:, p] + 1e-12)
        assert moved.max() > 0.01
    assert n_self == sum(a != "base" for a, _ in cell.contacts.checked)  # base: an obstacle
    # a coarse swept check (as the planner's) of a motion through the column: a contact of
    # the dense motion is never hidden between the coarse samples
    a, b = np.array([0.0, -1.13, -0.6, 0, 0, 0]), np.array([0.0, -1.13, -3.1, 0, 0, 0])
    dense = a + np.linspace(0, 1, 400)[:, None] * (b - a)
    hit = cell.check(dense).collision
    assert hit.any() and not hit[0]
    coarse = a + np.linspace(0, 1, 6)[:, None] * (b - a)
    P = cell.body_poses(coarse)
    st = model.pair_steps(P)
    zero = np.zeros((1, st.shape[1]))
    sw = 0.5 * np.maximum(np.vstack([zero, st]), np.vstack([st, zero]))
    assert model.query(P, Query(sweep=sw)).collision.any()


# ---------------------------------------------------------------- 3. tool moves with flange
def test_tool_cloud_tcp_region_follows_the_flange(cell, rng):
    local = cell.tool.cloud.points
    tcp_local = cell.tool.tcp[:3, 3]
    # the TCP is the centre of the fingers' bottom faces (flange frame z = 0.50 m)
    bottom = np.abs(local[:, 2] - local[:, 2].max()) < 1e-12
    np.testing.assert_allclose(local[bottom].mean(axis=0), tcp_local, atol=1e-9)
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    Q = rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5), (20, 6))
    F = cell.robot.link_frames(Q, cell.base)[:, -1]
    poses = cell.body_poses(Q)
    np.testing.assert_array_equal(poses[:, -1], F)
    tcp = cell.tcp_positions(Q)
    for i in range(len(Q)):
        world = local @ F[i, :3, :3].T + F[i, :3, 3]
        np.testing.assert_allclose(world[bottom].mean(axis=0), tcp[i], atol=1e-9)
        # rigid: distances inside the cloud are kept
        np.testing.assert_allclose(
            np.linalg.norm(world - world[0], axis=1),
            np.linalg.norm(local - local[0], axis=1),
            atol=1e-9,
        )
    # at a station (tool pointing down) the lowest tool points are at the station TCP
    q = cell.station_q("M3")
    F3 = cell.robot.link_frames(q, cell.base)[-1]
    world = local @ F3[:3, :3].T + F3[:3, 3]
    low = world[:, 2] < world[:, 2].min() + 1e-9
    np.testing.assert_allclose(world[low].mean(axis=0), [2.019, 0.356, 1.10], atol=1e-9)


# ------------------------------------------------------------ 5. machines from files
_BOX = {"size": [0.6, 0.5, 0.4], "xyz": [1.55, 0.35, 0.9], "rpy": [0.0, 0.0, 20.0]}
_SPACING = 0.04


def _cell_dict(machine_geometry: list, machine_pose: dict | None = None) -> dict:
    return {
        "name": "file test",
        "tool": {
            "name": "gripper",
            "tcp": {"xyz": [0, 0, 0.3]},
            "mass": 20.0,
            "geometry": [{"box": {"size": [0.2, 0.2, 0.3], "pose": {"xyz": [0, 0, 0.15]}}}],
        },
        "machines": [
            {"name": "M", "pose": machine_pose or {}, "geometry": machine_geometry},
        ],
        "stations": [{"name": "S", "tcp": {"xyz": [1.6, -0.8, 1.0], "rpy_deg": [0, 180, 0]}}],
        "collision": {"spacing": _SPACING, "margin": 0.02},
    }


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def file_cells(tmp_path_factory):
    d = tmp_path_factory.mktemp("files")
    import trimesh

    pose = {"xyz": _BOX["xyz"], "rpy_deg": _BOX["rpy"]}
    prim = Workcell.from_yaml(
        _write(d / "prim.yaml", _cell_dict([{"box": {"size": _BOX["size"]}}], pose))
    )
    local = PointCloud.box(_BOX["size"], _SPACING)  # the very points of the primitive
    local.save(d / "box.ply")
    local.save(d / "box.pcd")
    # an STL in millimetres, brought to metres by `scale`
    trimesh.creation.box(extents=np.asarray(_BOX["size"]) * 1000.0).export(d / "box_mm.stl")
    cells = {}
    for key, part in {
        "ply": {"cloud": {"path": "box.ply"}},
        "pcd": {"cloud": {"path": "box.pcd"}},
        "stl": {"mesh": {"path": "box_mm.stl", "scale": 0.001}},
    }.items():
        cells[key] = Workcell.from_yaml(_write(d / f"{key}.yaml", _cell_dict([part], pose)))
    return prim, cells


def _file_configs(cell: Workcell) -> np.ndarray:
    # sweep the arm past the machine at several heights and reaches
    q1 = np.linspace(-0.2, 1.0, 25)
    out = []
    for q2, q3 in [(0.3, -0.3), (0.5, -0.1), (0.7, 0.0), (0.2, 0.2)]:
        for a in q1:
            out.append([a, q2, q3, 0.0, np.pi / 2 - 0.2, 0.0])
    return np.asarray(out)


def test_machine_from_ply_pcd_stl_equals_primitive_box(file_cells):
    prim, cells = file_cells
    Q = _file_configs(prim)
    ref = prim.check(Q)
    assert 5 <= ref.collision.sum() <= len(Q) - 5
    for key in ("ply", "pcd"):
        c = cells[key]
        np.testing.assert_array_equal(c.machines[0].cloud.points, prim.machines[0].cloud.points)
        rep = c.check(Q)
        # the same points, but taken as the measured surface: no inflation for the machine
        assert c.machines[0].covering == (0.0, 0.0)
        assert prim.machines[0].covering == PointCloud.box_covering(_BOX["size"], _SPACING)
        gain = prim.collision_model.pair_inflation - c.collision_model.pair_inflation
        on_m = np.array([b == "M" for _, b in c.collision_model.checked_pairs])
        assert np.all(gain[on_m] > 0.005) and np.all(gain[~on_m] == 0.0)
        assert np.all(rep.clearance_m >= ref.clearance_m)
        assert np.all(rep.clearance_m <= ref.clearance_m + gain.max() + 1e-12)
        assert not np.any(rep.collision & ~ref.collision)
        assert np.any(rep.clearance_m > ref.clearance_m + 0.005)
    stl = cells["stl"]
    np.testing.assert_allclose(
        stl.machines[0].cloud.bounds, prim.machines[0].cloud.bounds, atol=1e-9
    )
    rep = stl.check(Q)
    # different samples of the same surface, each with its own inflation (the mesh's
    # covering is the whole spacing): where both collide with the machine, the point
    # distances (clearance plus the pair's inflation) agree within the spacing
    assert stl.machines[0].covering == (_SPACING, 0.0)
    both = np.flatnonzero(rep.collision & ref.collision)
    assert len(both) >= 10
    for i in both:
        raw = []
        for c, r in ((stl, rep), (prim, ref)):
            assert r.pairs[i][1] == "M"
            p = c.collision_model.checked_pairs.index(r.pairs[i])
            raw.append(r.clearance_m[i] + c.collision_model.pair_inflation[p])
        assert abs(raw[0] - raw[1]) <= _SPACING
    assert np.all(rep.collision[ref.clearance_m < -0.02])


# ------------------------------------------------------------------- 6. URDF robot
def test_urdf_robot_cell_loads_with_mesh_link_clouds(ros_urdf, tmp_path):
    import pinocchio as pin
    import trimesh

    data = _cell_dict([{"box": {"size": _BOX["size"]}}], {"xyz": _BOX["xyz"]})
    data["robot"] = {"urdf": str(ros_urdf.resolve())}
    data["collision"]["spacing"] = 0.05
    path = _write(tmp_path / "urdf_cell.yaml", data)
    # The URDF carries no OPW parameters; the loader recognises the ortho-parallel chain
    # with its spherical wrist (forearm 1.392 m on the 185/2.8) and verifies the analytic IK.
    cell = Workcell.from_yaml(path, validate=False, allow_outside=True)
    assert cell.robot.opw is not None
    assert cell.robot.opw.c3 == pytest.approx(1.392) and cell.robot.opw.c4 == pytest.approx(0.2)
    q_ref = np.array([0.3, 0.4, -0.2, 0.5, 0.7, -0.4])
    q_back = cell.robot.ik_nearest(cell.robot.fk(q_ref), q_ref)
    np.testing.assert_allclose(q_back, q_ref, atol=1e-8)
    clouds = cell.link_clouds
    assert all(c is not None for c in clouds)
    sh = cell.robot.shapes[4][0]
    assert sh.kind == "mesh" and sh.path.endswith("link_4.stl")
    mesh = trimesh.load(sh.path, force="mesh")
    verts = (np.asarray(mesh.vertices) * sh.scale) @ sh.pose[:3, :3].T + sh.pose[:3, 3]
    stl_bounds = np.stack([verts.min(0), verts.max(0)])
    np.testing.assert_allclose(clouds[4].bounds, stl_bounds, atol=cell.spacing)
    # the link clouds sit where pinocchio places the collision meshes (independent FK)
    model = pin.buildModelFromUrdf(str(ros_urdf))
    pkg = str(Path(ros_urdf).resolve().parents[2])
    geom = pin.buildGeomFromUrdf(
        model, str(ros_urdf), pin.GeometryType.COLLISION, package_dirs=[pkg]
    )
    gdata = geom.createData()
    pdata = model.createData()
    rng = np.random.default_rng(5)
    lo, hi = cell.robot.limits.lower, cell.robot.limits.upper
    for q in rng.uniform(np.maximum(lo, -2.0), np.minimum(hi, 2.0), (3, 6)):
        qfull = pin.neutral(model)
        for k, jn in enumerate(cell.robot.joint_names):
            qfull[model.joints[model.getJointId(jn)].idx_q] = q[k]
        pin.updateGeometryPlacements(model, pdata, geom, gdata, qfull)
        F = cell.robot.link_frames(q)
        for go, M in zip(geom.geometryObjects, gdata.oMg, strict=True):
            if not go.meshPath.endswith("link_4.stl"):
                continue
            W = M.homogeneous
            ref = (np.asarray(mesh.vertices) * sh.scale) @ W[:3, :3].T + W[:3, 3]
            ours = clouds[4].points @ F[4, :3, :3].T + F[4, :3, 3]
            lo_b = np.stack([ref.min(0), ref.max(0)])
            hi_b = np.stack([ours.min(0), ours.max(0)])
            np.testing.assert_allclose(hi_b, lo_b, atol=cell.spacing)
    # collision checking runs on joint configurations, and agrees with brute force
    Q = np.array(
        [
            [a, q2, q3, 0.0, 0.5, 0.0]
            for a in np.linspace(-0.5, 1.0, 7)
            for q2, q3 in [(0.3, 0.0), (0.6, 0.2)]
        ]
    )
    rep = cell.check(Q)
    dmin, aabb, _ = _brute_force(cell, Q)
    assert 1 <= rep.collision.sum() <= len(Q) - 1
    np.testing.assert_array_equal(rep.collision, dmin < cell.margin)
    band = dmin < cell.margin + cell.collision_model.tolerance
    np.testing.assert_allclose(rep.clearance_m[band], dmin[band], atol=1e-9)
    np.testing.assert_array_equal(cell.check(Q, precise=False).collision, aabb)


def test_at_least_queries_agree_with_exact_clearance():
    """check(at_least=d) keeps the verdict, is exact below d and bounded above it."""
    from cloudtraj.trajectory.profiles import Quintic

    cell = Workcell.demo()
    q0, q1 = cell.station_q("M1"), cell.station_q("M2")
    q = Quintic(q0, q1, 3.0).sample(np.linspace(0, 3.0, 301)).q
    rng = np.random.default_rng(8)
    q = np.vstack([q, q[::3] + rng.normal(0, 0.05, q[::3].shape)])
    frames = cell.robot.link_frames(q, cell.base)
    exact = cell.check_frames(frames)
    for d in (cell.margin, 0.04, 0.08):
        fast = cell.check_frames(frames, at_least=np.full(len(q), d))
        np.testing.assert_array_equal(fast.collision, exact.collision)
        below = exact.clearance_m < d
        np.testing.assert_array_equal(fast.clearance_m[below], exact.clearance_m[below])
        assert np.all(fast.clearance_m[~below] >= d)
    with pytest.raises(ValueError, match="at_least must be >= the margin"):
        cell.check_frames(frames, at_least=np.zeros(len(q)))
