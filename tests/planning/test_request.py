"""PlanRequest: one clear InputError per bad field, resolved endpoints, a stable key."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cloudtraj import InputError, NoPlanError, PlanOptions, PlanRequest, Workcell, plan
from cloudtraj.planning.request import cell_identity, request_key


@pytest.fixture(scope="module")
def cell() -> Workcell:
    return Workcell.demo()


def _req(cell, **over):
    args = {"start": "M1", "goal": "M2"} | over
    return PlanRequest(cell, args.pop("start"), args.pop("goal"), **args)


def test_a_request_resolves_its_stations(cell):
    r = _req(cell, profile="sextic-via", alpha=1, seed=np.int64(3))
    np.testing.assert_array_equal(r.q_start, cell.station_q("M1"))
    np.testing.assert_array_equal(r.q_goal, cell.station_q("M2"))
    assert (r.start_name, r.goal_name, r.cell_name) == ("M1", "M2", cell.name)
    assert r.alpha == 1.0 and isinstance(r.alpha, float)
    assert r.seed == 3 and type(r.seed) is int
    with pytest.raises(ValueError, match="read-only"):
        r.q_start[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.alpha = 0.2  # type: ignore[misc]
    q0 = cell.station_q("M1")
    j = PlanRequest(cell, list(q0), "M2")
    assert j.start == tuple(float(v) for v in q0) and j.start_name.startswith("q=")
    np.testing.assert_array_equal(j.q_start, q0)


@pytest.mark.parametrize(
    ("over", "field", "match"),
    [
        ({"start": "M9"}, "start", "no station named 'M9'"),
        ({"start": np.zeros(5)}, "start", "6 joint angles"),
        ({"start": ["a"] * 6}, "start", "6 joint angles"),
        ({"start": [0.0, 0, 0, 0, np.nan, 0]}, "start", "6 joint angles"),
        ({"goal": {"x": 1}}, "goal", "a station name or 6 joint angles"),
        ({"goal": "M1"}, "goal", "the goal is the start"),
        ({"profile": "cubic"}, "profile", "unknown profile"),
        ({"alpha": 1.5}, "alpha", "alpha must lie in"),
        ({"alpha": float("nan")}, "alpha", "alpha must lie in"),
        ({"alpha": True}, "alpha", "alpha must lie in"),
        ({"alpha": "0.5"}, "alpha", "alpha must lie in"),
        ({"n_via": 0}, "n_via", "at least 1 via-point"),
        ({"n_via": -1, "profile": "quintic"}, "n_via", "integer >= 0"),
        ({"n_via": 2.5}, "n_via", "integer >= 0"),
        ({"options": {"pop_size": 4}}, "options", "must be a PlanOptions"),
        ({"seed": -1}, "seed", "integer in"),
        ({"seed": 2**32}, "seed", "integer in"),
        ({"seed": 1.0}, "seed", "integer in"),
        ({"seed": False}, "seed", "integer in"),
        ({"pareto": "yes"}, "pareto", "True or False"),
    ],
)
def test_each_bad_field_is_one_named_input_error(cell, over, field, match):
    with pytest.raises(InputError, match=match) as info:
        _req(cell, **over)
    assert info.value.field == field


def test_a_bad_cell_and_bad_options(cell):
    for bad in (None, "demo", object()):
        with pytest.raises(InputError, match="must be a Workcell") as info:
            PlanRequest(bad, "M1", "M2")  # type: ignore[arg-type]
        assert info.value.field == "cell"
    with pytest.raises(InputError, match=">= 1") as info:
        PlanOptions(pop_size=0)
    assert info.value.field == "pop_size"


def test_nothing_to_plan_is_no_plan_error(cell):
    with pytest.raises(NoPlanError, match="outside the joint position bounds"):
        PlanRequest(cell, np.full(6, 9.0), "M2")


def test_plan_takes_a_request_or_its_fields(cell):
    """plan(request) refuses fields beside it (they would be silently ignored)."""
    r = _req(cell)
    with pytest.raises(InputError, match="takes the request alone") as info:
        plan(r, profile="quintic")
    assert info.value.field == "profile"
    with pytest.raises(InputError, match="takes the request alone"):
        plan(r, "M1", "M2")


# ---------------------------------------------------------------------------- the key


def test_same_request_same_key(cell):
    a = _req(cell, alpha=0.25, seed=4)
    b = _req(Workcell.demo(), alpha=0.25, seed=4)  # another load of the same cell
    assert a.key() == b.key() and len(a.key()) == 64
    assert a == b and hash(a) == hash(b)
    assert cell_identity(cell) == a.identity and a.cell_id is None


@pytest.mark.parametrize(
    "over",
    [
        {"start": "M3"},
        {"goal": "M3"},
        {"profile": "sextic-via"},
        {"alpha": 0.5000000000000001},
        {"n_via": 3},
        {"seed": 1},
        {"pareto": True},
        {"options": PlanOptions(pop_size=47)},
        {"options": PlanOptions(output_dt=0.02)},
        {"cell_id": "another cell"},
    ],
)
def test_any_field_changes_the_key(cell, over):
    assert _req(cell, **over).key() != _req(cell).key()


def test_the_cell_is_part_of_the_key(cell):
    """A cell changed in memory (other limits) has another identity, so another key."""
    other = Workcell.demo()
    lim = other.robot.limits
    other.robot = dataclasses.replace(
        other.robot, limits=dataclasses.replace(lim, velocity=lim.velocity * 0.5)
    )
    assert cell_identity(other) != cell_identity(cell)
    assert _req(other).key() != _req(cell).key()
    r = _req(cell)
    r.key()  # the identity is computed and kept, but not carried to another cell
    assert dataclasses.replace(r, cell=other).key() == _req(other).key()
    # a joint-angle start equal to the station's is another request than the station
    assert _req(cell, start=list(cell.station_q("M1"))).key() != _req(cell).key()


def test_request_key_needs_no_cell(cell):
    """A batch names its jobs before it loads their cell: request_key with the cell's
    identity gives the request's key."""
    r = _req(cell, profile="bspline", n_via=3, seed=2, cell_id="sha-of-the-cell-file")
    fields = dict(start="M1", goal="M2", profile="bspline", alpha=0.5, n_via=3, seed=2)
    key = request_key(cell_id="sha-of-the-cell-file", pareto=False, options=PlanOptions(), **fields)
    assert r.key() == key


def test_request_key_is_the_batch_job_key():
    """A batch job's key (round 1's stored results) is the request key of its transfer."""
    from cloudtraj.batch import Job

    job = Job(start="M1", goal="M2", cycle=None, profile="sextic-via", alpha=0.75, seed=3)
    leg = job.legs()[0]
    key = request_key(
        cell_id=leg.cell_hash, start="M1", goal="M2", profile="sextic-via", alpha=0.75,
        n_via=job.n_via, seed=3, pareto=False, options=leg.plan_options(),
    )  # fmt: skip
    assert job.key == key


def test_the_key_is_the_same_in_another_process(cell, tmp_path):
    """No hash() randomisation or object identity in the key: a fresh interpreter with
    another PYTHONHASHSEED gives the same key."""
    code = (
        "from cloudtraj import PlanOptions, PlanRequest, Workcell\n"
        "r = PlanRequest(Workcell.demo(), 'M1', 'M2', profile='quintic-via', seed=9,\n"
        "                options=PlanOptions(pop_size=20))\n"
        "print(r.key())\n"
    )
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = os.environ | {"PYTHONHASHSEED": "12345", "PYTHONPATH": src}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    here = _req(cell, profile="quintic-via", seed=9, options=PlanOptions(pop_size=20))
    assert out.stdout.strip() == here.key()


def test_a_record_round_trips(cell):
    r = _req(cell, profile="sextic-via", alpha=0.75, seed=5, pareto=True)
    rec = json.loads(json.dumps(r.to_dict()))
    back = PlanRequest.from_dict(rec)
    assert back.cell is None and back.key() == r.key() == rec["key"]
    assert back.q_start.tobytes() == r.q_start.tobytes()
    assert (back.profile, back.alpha, back.seed, back.pareto) == ("sextic-via", 0.75, 5, True)
    assert PlanRequest.from_dict(rec, cell).cell is cell
    with pytest.raises(InputError, match="another cell") as info:
        PlanRequest.from_dict(rec | {"cell_id": "x"}, cell)
    assert info.value.field == "cell"
    with pytest.raises(InputError) as info:
        PlanRequest.from_dict(rec | {"alpha": 2.0}, file="p.json")
    assert info.value.field == "request.alpha" and info.value.file == "p.json"
    with pytest.raises(InputError) as info:
        PlanRequest.from_dict({k: v for k, v in rec.items() if k != "q_goal"})
    assert info.value.field == "request.q_goal"
