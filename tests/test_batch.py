"""Batch planning: sweeps, serial vs a real 2-process LocalCluster, failures, reruns."""

from __future__ import annotations

import csv
import json
import os
import signal
import time

import pytest

from cloudtraj import batch
from cloudtraj.errors import InputError

TINY = {"pop_size": 16, "generations": 4, "refine_iterations": 0}

SPEC = {
    "cell": "demo",
    "options": TINY,
    "jobs": [
        {"from": "M1", "to": ["M2", "M3"], "profile": ["bspline", "sextic-via"], "seed": [1, 2]},
        {"cycle": ["M1", "M2", "M3", "M1"], "profile": "sextic-via", "alpha": 0.75},
    ],
}


def _strip(d):
    if d is None:
        return None
    return {k: v for k, v in d.items() if k != "wall_time_s"}


def _plans(results):
    """Every plan dict (minus wall time), job by job and leg by leg."""
    out = []
    for r in results:
        if r.legs is not None:
            out.append([_strip(leg["result"]) for leg in r.legs])
        else:
            out.append(_strip(r.result))
    return out


@pytest.fixture(scope="module")
def cell():
    from cloudtraj import Workcell

    c = Workcell.demo()
    c.collision_model  # noqa: B018
    return c


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("distributed")
    with batch.local_client(2) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


@pytest.fixture(scope="module")
def serial(cell):
    jobs = batch.expand_jobs(SPEC)
    return jobs, batch.plan_many(jobs, cell=cell)


# ------------------------------------------------------------------ sweep expansion


def test_sweep_is_the_cartesian_product():
    jobs = batch.expand_jobs(
        {
            "options": TINY,
            "jobs": [
                {
                    "from": ["M1", "M2"],
                    "to": "M3",
                    "profile": ["quintic", "quintic-via", "sextic-via", "bspline"],
                    "alpha": [0.25, 0.5, 0.75],
                    "seed": [1, 2, 3],
                },
                {"cycle": [["M1", "M2", "M1"], ["M1", "M3", "M4", "M1"]], "n_via": [3, 5]},
                {"from": "M1", "to": "M2", "pareto": [False, True]},
            ],
        }
    )
    assert len(jobs) == 2 * 4 * 3 * 3 + 2 * 2 + 2
    combos = {(j.start, j.profile, j.alpha, j.seed) for j in jobs[:72]}
    assert len(combos) == 72
    assert jobs[72].cycle == ("M1", "M2", "M1") and jobs[72].n_via == 3
    assert jobs[75].cycle == ("M1", "M3", "M4", "M1") and jobs[75].n_via == 5
    assert [j.pareto for j in jobs[-2:]] == [False, True]
    assert len({j.key for j in jobs}) == len(jobs)
    assert len({j.name for j in jobs}) == len(jobs)
    j = batch.expand_jobs({"jobs": [{"from": "M1", "to": "M2", "seed": 1}]})[0]
    assert j.name == f"M1-M2_bspline_a0.5_s1_{j.key[:8]}"
    # the key is stable, and depends on the options and the cell
    again = batch.expand_jobs({"jobs": [{"from": "M1", "to": "M2", "seed": 1}]})[0]
    assert again.key == j.key
    other = batch.expand_jobs(
        {"options": {"pop_size": 17}, "jobs": [{"from": "M1", "to": "M2", "seed": 1}]}
    )[0]
    assert other.key != j.key
    assert len(jobs[72].legs()) == 2 and jobs[72].legs()[1].start == "M2"


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("jobs:\n  - {from: M1, to: M2, alpha: [0.5, 2.0]}\n", "jobs[0].alpha[1]"),
        ("jobs:\n  - {from: M1, to: M2}\n  - {from: M1, to: M2, speed: 3}\n", "jobs[1].speed"),
        ("jobs:\n  - {from: M1, to: M2, seed: [1, x]}\n", "jobs[0].seed[1]"),
        ("jobs:\n  - {from: M1}\n", "jobs[0]"),
        ("jobs:\n  - {from: M1, to: M2, cycle: [M1, M2]}\n", "jobs[0]"),
        ("jobs:\n  - {cycle: [M1]}\n", "jobs[0].cycle[0]"),
        ("options: {pop_size: 0}\njobs:\n  - {from: M1, to: M2}\n", "options.pop_size"),
        ("options: {popsize: 10}\njobs:\n  - {from: M1, to: M2}\n", "options.popsize"),
        ("cell: nowhere.yaml\njobs:\n  - {from: M1, to: M2}\n", "cell"),
        ("cell: demo\n", "jobs"),
    ],
)
def test_jobs_file_errors_name_the_field(tmp_path, body, field):
    p = tmp_path / "jobs.yaml"
    p.write_text(body)
    with pytest.raises(InputError) as ei:
        batch.load_jobs(p)
    assert ei.value.field == field, str(ei.value)
    if field != "cell":
        assert ei.value.file == str(p)


def test_cell_path_relative_to_jobs_file(tmp_path):
    demo = batch._demo_path()
    rel = os.path.relpath(demo, tmp_path)
    p = tmp_path / "jobs.yaml"
    p.write_text(f"cell: {rel}\njobs:\n  - {{from: M1, to: M2}}\n")
    assert batch.load_jobs(p)[0].cell == "demo"  # the packaged demo is recognised


# ------------------------------------------------------------------ serial vs cluster


def test_cluster_equals_serial_to_the_bit(serial, client):
    jobs, ref = serial
    assert [r.status for r in ref].count("failed") == 0
    got = batch.plan_many(jobs, client=client)
    assert [r.job for r in got] == jobs
    assert [r.status for r in got] == [r.status for r in ref]
    assert _plans(got) == _plans(ref)
    # a cycle's time is the sum of its legs
    cyc = got[-1]
    assert cyc.job.is_cycle and len(cyc.legs) == 3
    assert cyc.cycle_time_s == pytest.approx(
        sum(leg["result"]["execution_time_s"] for leg in cyc.legs)
    )
    # each worker loaded the cell once, not once per task
    loads = client.run(batch.cell_loads)
    assert all(v == {"demo": 1} for v in loads.values()), loads


def test_failing_jobs_are_reported_and_others_go_on(cell, client, serial):
    jobs, ref = serial
    bad = batch.expand_jobs(
        {
            "options": TINY,
            "jobs": [
                {"from": "M1", "to": "NOPE", "seed": 1},
                {"from": "M1", "to": "M2", "profile": "wobbly", "seed": 1},
                {"cycle": ["M1", "M2", "NOWHERE"], "seed": 1},
            ],
        }
    )
    mixed = [jobs[0], bad[0], jobs[1], bad[1], bad[2], jobs[2]]
    for c in (None, client):
        res = batch.plan_many(mixed, cell=cell if c is None else None, client=c)
        assert res[1].status == "failed" and "NOPE" in res[1].reason
        assert res[3].status == "failed" and "profile" in res[3].reason
        assert res[4].status == "failed" and "leg 1" in res[4].reason
        assert "NOWHERE" in res[4].reason
        good = [res[0], res[2], res[5]]
        assert all(r.status in ("ok", "infeasible") for r in good)
        assert _plans(good) == _plans(ref[:3])


def test_rerun_skips_done_jobs(tmp_path, cell, client, serial):
    jobs, ref = serial
    out = tmp_path / "out"
    first = batch.plan_many(jobs, cell=cell, out=out)
    assert _plans(first) == _plans(ref)
    for j in jobs:
        d = out / j.name
        if j.is_cycle:
            rec = json.loads((d / "cycle.json").read_text())
            assert rec["key"] == j.key and len(rec["legs"]) == 3
            assert rec["cycle_time_s"] == pytest.approx(
                sum(leg["execution_time_s"] for leg in rec["legs"])
            )
            assert (d / "leg_1_M2-M3" / "plan.json").is_file()
        else:
            assert json.loads((d / "plan.json").read_text())["batch"]["key"] == j.key
            assert (d / "trajectory.csv").is_file()
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["name"] for r in rows] == [j.name for j in jobs]
    assert "| job |" in (out / "summary.md").read_text()

    n0 = batch.PLANS_RUN
    t0 = time.perf_counter()
    again = batch.plan_many(jobs, cell=cell, out=out)
    assert time.perf_counter() - t0 < 1.0
    assert batch.PLANS_RUN == n0 and batch.last_run()["tasks"] == 0
    assert [r.status for r in again] == ["skipped"] * len(jobs)
    assert _plans(again) == _plans(ref)
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["status"] for r in rows] == ["skipped"] * len(jobs)
    assert float(rows[0]["execution_time_s"]) == ref[0].execution_time_s
    assert float(rows[-1]["execution_time_s"]) == pytest.approx(ref[-1].cycle_time_s)

    # on the cluster too: nothing submitted; a removed result is planned again
    (out / jobs[0].name / "plan.json").unlink()
    third = batch.plan_many(jobs, client=client, out=out)
    assert batch.last_run()["tasks"] == 1
    assert [r.status for r in third][1:] == ["skipped"] * (len(jobs) - 1)
    assert third[0].status == ref[0].status and _plans(third) == _plans(ref)


def test_main_batch_serial(tmp_path):
    p = tmp_path / "jobs.yaml"
    p.write_text(
        "options: {pop_size: 16, generations: 4, refine_iterations: 0}\n"
        "jobs:\n  - {from: M1, to: M2, profile: sextic-via, seed: [1, 2]}\n"
    )
    seen = []
    res = batch.main_batch(
        p, tmp_path / "out", workers=0, progress=lambda d, n, r: seen.append((d, n))
    )
    assert len(res) == 2 and seen == [(1, 2), (2, 2)]
    assert (tmp_path / "out" / "summary.csv").is_file()


# ------------------------------------------------------------------ fault tolerance (last)


def test_worker_killed_mid_run_loses_no_job(client, serial):
    jobs, ref = serial
    killed = []

    def kill_one(done, total, r):
        if killed:
            return
        busy = [a for a, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
            killed.append(busy[0])
            os.kill(pid, signal.SIGKILL)  # the nanny restarts it; its tasks are rerun

    # new seeds so nothing is shared with earlier runs; eight jobs keep both workers busy
    spec = {
        **SPEC,
        "jobs": [
            {
                "from": "M1",
                "to": "M2",
                "profile": "sextic-via",
                "seed": [7, 8, 9, 10, 11, 12, 13, 14],
            }
        ],
    }
    jobs2 = batch.expand_jobs(spec)
    got = batch.plan_many(jobs2, client=client, progress=kill_one)
    assert killed, "no worker was busy to kill"
    assert all(r.status in ("ok", "infeasible") for r in got), [r.reason for r in got]
    want = batch.plan_many(jobs2)  # serial, in-process
    assert _plans(got) == _plans(want)


# ------------------------------------------------------------------ degenerate and bounded jobs


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ("jobs:\n  - {from: M1, to: M1}\n", "jobs[0].to"),
        ("jobs:\n  - {from: M2, to: M3}\n  - {from: [M1, M2], to: [M2, M3]}\n", "jobs[1].to"),
        ("jobs:\n  - {cycle: [M1, M2, M2, M1]}\n", "jobs[0].cycle"),
        ("jobs:\n  - {cycle: [[M1, M2, M1], [M3, M3]]}\n", "jobs[0].cycle[1]"),
        ("jobs:\n  - {from: M1, to: M2, n_via: 17}\n", "jobs[0].n_via[0]"),
        ("options: {pop_size: 1000000}\njobs:\n  - {from: M1, to: M2}\n", "options.pop_size"),
        ("options: {generations: 0}\njobs:\n  - {from: M1, to: M2}\n", "options.generations"),
        ("options: {dt: 1.0e-9}\njobs:\n  - {from: M1, to: M2}\n", "options.dt"),
        ("options: {w_max: .inf}\njobs:\n  - {from: M1, to: M2}\n", "options.w_max"),
    ],
)
def test_degenerate_or_unbounded_jobs_are_refused(tmp_path, body, field):
    p = tmp_path / "jobs.yaml"
    p.write_text(body)
    with pytest.raises(InputError) as ei:
        batch.load_jobs(p)
    assert ei.value.field == field and ei.value.file == str(p), str(ei.value)


def test_cell_outside_the_jobs_folder_needs_allow_outside(tmp_path):
    cell = tmp_path / "cells" / "c.yaml"
    cell.parent.mkdir()
    cell.write_text(batch._demo_path().read_text())
    jobs = tmp_path / "run" / "jobs.yaml"
    jobs.parent.mkdir()
    jobs.write_text("cell: ../cells/c.yaml\njobs:\n  - {from: M1, to: M2}\n")
    with pytest.raises(InputError, match="outside the jobs file's folder") as ei:
        batch.load_jobs(jobs)
    assert ei.value.field == "cell"
    (job,) = batch.load_jobs(jobs, allow_outside=True)
    assert job.cell == str(cell.resolve()) and job.allow_outside
    assert all(leg.allow_outside for leg in job.legs())
    # the flag is not part of the key: the same job either way
    inside = tmp_path / "cells" / "jobs.yaml"
    inside.write_text("cell: c.yaml\njobs:\n  - {from: M1, to: M2}\n")
    (same,) = batch.load_jobs(inside)
    assert same.key == job.key and not same.allow_outside
