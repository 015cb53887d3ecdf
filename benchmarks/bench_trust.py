"""Benchmark: trust in ``feasible`` (issue 13's target: 0 false-feasible plans over at
least 1,000 random plans).

Random plans (station pair, profile, α, seed; cheap search options ``pop_size=8,
generations=2, refine_iterations=2``, the dense check at the default 1 ms) in randomly
perturbed copies of the demo cell (every machine moved by up to 5 cm and turned by up to
5°, its station with it plus up to 2 cm; perturbations that make a station invalid are
skipped and counted). Every plan the library calls feasible is re-checked by the
brute-force reference of ``tests/_reference.py``: its own DH forward kinematics, scipy
KD-tree distances over every checked pair at every 1 ms sample, pinocchio's RNEA with the
tool and gravity added by hand, the balancer from the robot file, the position bounds,
velocities and accelerations from the samples and from finite differences of q.

A feasible plan is false-feasible if the reference finds clearance < margin - 1e-6 m,
a limit ratio > 1 + 1e-6, a position outside its bounds, anything non-finite, or end
TCP poses off the stations by more than 10 µm.

Run: ``python benchmarks/bench_trust.py`` (1,000 plans, 10 per cell) or ``--quick``
(100); ``--plans N``, ``--processes P``, ``--time-limit S`` (stop starting cells after S
seconds and report what was run).

``--cache`` (issue 23, part 3): instead, forged but CRC-valid collision-cache files of the
demo cell, one of each kind of ``tests/_forgeries.py`` (20), each loaded by a fresh demo
cell that then verifies a clear and a colliding motion and plans a small search: the
verdicts, clearances and the plan must be those of the sound file ("changed verdicts",
target 0). It also prints the spot check's CPU time on a sound cached load and the
verification's KD-tree recheck's.

``--section cells`` (issue 32's target: 0 false feasible over 200 ``plan_cell`` plans):
random joint plans of perturbed copies of the twin cell (every machine moved by up to 5 cm
and turned by up to 5°, its stations with it, R2's base moved by up to 5 cm), one random
transfer per robot, a random via-point profile, α and seed, on the library's default
options and search; each feasible plan is re-checked by ``tests/_reference.py``: every
robot's own trajectory by the single-robot reference, and robot against robot by
``CrossReference`` (each robot's own DH kinematics, KD-tree distances over every pair of
bodies of two robots) at every 1 ms sample of the cell's clock, waits held. ``--plans``
(default 200 here), ``--per-cell`` (default 5 here), ``--processes``.

``--section commands`` (issue 32's target: 0 lost of >= 20 signals for every command that
runs longer than a second): each command of ``--commands`` (``tests/_signals.py``:
``plan``, ``plan-cell``, ``cycle``, ``batch`` on 2 Dask workers, ``demo --quick``, ``scan``
of a 400,000-point synthetic scan, ``retime``, ``export``, ``check``, ``cell``) is run
twice (the second run timed: the first fills the caches), then sent SIGINT and SIGTERM
alternately at ``--moments`` moments spread over that time, each judged as below; a
command that takes under a second is named and not swept.

``--section interrupts`` (issue 23's targets: 0 lost of >= 40 on a quiet machine, 0 lost
of 20 while loaded, 0 orphans): a small ``cloudtraj plan`` (``tests/_signals.py``) is
run once per process count to time it, then sent SIGINT or SIGTERM (alternately) at
``--moments`` moments spread over that time, with ``--processes-list`` 1 and 2; then
again with 2 processes while a second plan loads the machine; then SIGKILLed at 5
moments, counting the workers left alive 2 s later and whether the caller's pipe closed.
A signal is lost when the run does not exit 128 + signal within 2 s, prints a traceback,
or leaves a temporary or partial file or a live process (see ``tests/_signals.py``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("CLOUDTRAJ_THREADS", "1")

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import _reference as ref_mod  # noqa: E402
from _signals import COMMANDS  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=None, help="default 1000 (cells: 200)")
    ap.add_argument("--quick", action="store_true", help="100 plans")
    ap.add_argument(
        "--per-cell", type=int, default=None, help="plans per perturbed cell (10; cells: 5)"
    )
    ap.add_argument("--processes", type=int, default=1)
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--time-limit", type=float, default=float("inf"), help="s")
    ap.add_argument("--cache", action="store_true", help="the forged cache files instead")
    ap.add_argument(
        "--section", choices=("plans", "cells", "interrupts", "commands"), default="plans"
    )
    ap.add_argument(
        "--commands", default=",".join(COMMANDS), help="commands: which (comma separated)"
    )
    ap.add_argument("--moments", type=int, default=20, help="interrupts: moments per run")
    args = ap.parse_args()
    if args.cache:
        return bench_cache()
    if args.section == "interrupts":
        return interrupts(args.moments)
    if args.section == "commands":
        return commands(args.commands.split(","), args.moments)
    if args.section == "cells":
        return cells(args.plans or 200, args.per_cell or 5, args.processes, args.seed)
    n_plans = 100 if args.quick else (args.plans or 1000)
    args.per_cell = args.per_cell or 10
    n_cells = -(-n_plans // args.per_cell)
    sizes = [min(args.per_cell, n_plans - i * args.per_cell) for i in range(n_cells)]
    t0 = time.perf_counter()
    cases: list[ref_mod.Case] = []
    skipped = 0
    done_cells = 0

    def take(result: tuple[list[ref_mod.Case], int]) -> None:
        nonlocal skipped, done_cells
        cs, sk = result
        cases.extend(cs)
        skipped += sk
        done_cells += 1
        _progress(done_cells, n_cells, cases, cs, t0)

    print(
        f"bench_trust: {n_plans} plans in {n_cells} perturbed cells, seed {args.seed}, "
        f"{args.processes} process(es)"
    )
    if args.processes <= 1:
        for i, n in enumerate(sizes):
            if time.perf_counter() - t0 > args.time_limit:
                break
            take(ref_mod.run_cell(i, args.seed, n))
    else:
        with ProcessPoolExecutor(args.processes, mp_context=mp.get_context("fork")) as ex:
            pending = set()
            nxt = 0
            while nxt < n_cells or pending:
                while (
                    nxt < n_cells
                    and len(pending) < args.processes
                    and time.perf_counter() - t0 <= args.time_limit
                ):
                    pending.add(ex.submit(ref_mod.run_cell, nxt, args.seed, sizes[nxt]))
                    nxt += 1
                if not pending:
                    break
                fin, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in fin:
                    take(f.result())
    wall = time.perf_counter() - t0
    feas = [c for c in cases if c.feasible and c.ref is not None]
    bad = [c for c in feas if c.false_feasible]
    errors = [c for c in cases if c.error]
    gap = min((c.ref.min_clearance_m - c.margin for c in feas), default=float("nan"))
    worst: dict[str, float] = {}
    for c in feas:
        for k, v in c.ref.ratios.items():
            worst[k] = max(worst.get(k, 0.0), v)
    end_err = max((c.ref.endpoint_error_m for c in feas), default=float("nan"))
    print()
    print(f"plans                       {len(cases)} (asked {n_plans}) in {done_cells} cells")
    print(f"skipped perturbations       {skipped} (a station out of reach or in collision)")
    print(f"refused (NoPlanError, ...)  {len(errors)}")
    print(f"feasible                    {len(feas)}")
    print(f"false-feasible              {len(bad)}   (target 0)")
    near = "none within margin + 5 cm" if not np.isfinite(gap) else f"{gap * 1e3:.4f} mm"
    print(f"worst clearance - margin    {near}   (reference, feasible plans)")
    print(
        "worst limit ratio           " + ", ".join(f"{k} {v:.9f}" for k, v in sorted(worst.items()))
    )
    print(f"worst end TCP error         {end_err:.2e} m")
    print(f"time                        {wall:.1f} s ({wall / max(len(cases), 1):.2f} s a plan)")
    return 1 if bad else 0


def bench_cache() -> int:
    """Forged cache files of every kind: changed verdicts (target 0)."""
    import tempfile
    import warnings

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests._forgeries import FORGERIES, forge

    from cloudtraj import PlanOptions, Workcell, plan
    from cloudtraj.geometry import cache as mc
    from cloudtraj.geometry.cache_audit import audit
    from cloudtraj.planning.verify import verify
    from cloudtraj.trajectory.profiles import Quintic

    tmp = Path(tempfile.mkdtemp(prefix="bench-trust-cache-"))
    os.environ["CLOUDTRAJ_CACHE_DIR"] = str(tmp)
    os.environ["CLOUDTRAJ_NO_CACHE"] = "0"
    opts = PlanOptions(pop_size=4, generations=1, refine_iterations=0)

    def motions(cell: Workcell) -> list[tuple[object, np.ndarray, object]]:
        out = []
        q0 = cell.station_q("M3")
        q1 = cell.station_q("M1").copy()
        for _ in range(20):  # the tool lowered into M1's table
            q1[1] += 0.02
            q1[2] += 0.02
            if cell.check(q1[None]).collision[0]:
                break
        for qa in (q0, q1):
            tr = Quintic(qa, qa + [0, 0, 0, 0, 0, 0.1], 0.5)
            t = np.linspace(0.0, 0.5, 501)
            out.append((tr, t, tr.sample(t)))
        return out

    def verdicts(cell: Workcell) -> tuple[object, ...]:
        vs = []
        for tr, t, s in motions(cell):
            v = verify(cell, t, s.q, s.qd, s.qdd, traj=tr)
            vs.append((v.feasible, v.collision_free, round(v.min_clearance_m, 12)))
        res = plan(cell, "M1", "M2", profile="quintic", seed=5, options=opts, processes=1)
        d = res.to_dict()
        d.pop("wall_time_s", None)
        return (tuple(vs), res.status.value, d)

    ref_cell = Workcell.demo()
    ref = verdicts(ref_cell)
    (f,) = sorted(tmp.glob("*.npz"))
    a, kw = ref_cell._collision_inputs
    key = mc.model_key(*a, **kw)
    sound = f.read_bytes()
    loaded = mc.load_model(f, key)
    t0 = time.process_time()
    for _ in range(5):
        assert audit(loaded, *a, **kw) is None
    t_audit = (time.process_time() - t0) / 5
    changed = detected = 0
    print(f"bench_trust --cache: {len(FORGERIES)} forged, CRC-valid cache files of the demo cell")
    for kind, edit in FORGERIES.items():
        f.write_bytes(sound)
        forge(f, key, edit)
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            got = verdicts(Workcell.demo())
        seen = any("disagrees with its sources" in str(w.message) for w in rec)
        detected += seen
        same = got == ref
        changed += not same
        print(
            f"  {kind:40s} detected {'yes' if seen else 'NO '}  "
            f"verdict {'same' if same else 'CHANGED'}"
        )
    f.write_bytes(sound)
    cell = Workcell.demo()
    tr, t, s = motions(cell)[0]
    verify(cell, t, s.q, s.qd, s.qdd, traj=tr)  # the KD-trees built
    from cloudtraj.planning.constraints import recheck_rows

    rep = cell.check(s.q)
    rows = recheck_rows(np.asarray(rep.clearance_m), cell.margin)
    t0 = time.process_time()
    cell.exact_clearance(s.q[rows], np.asarray(rep.clearance_m)[rows])
    t_exact = time.process_time() - t0
    print()
    print(f"forged cache files          {len(FORGERIES)}")
    print(f"detected on load            {detected}")
    print(f"changed verdicts            {changed}   (target 0)")
    print(f"spot check of a cached load {t_audit * 1e3:.1f} ms CPU (demo cell)")
    print(
        f"KD-tree recheck             {t_exact * 1e3:.1f} ms CPU "
        f"({len(rows)} samples of {len(s.q)})"
    )
    return 1 if changed else 0


def _progress(done: int, n_cells: int, cases: list, new: list, t0: float) -> None:
    """One line a finished cell: the counts so far, and each new false-feasible plan."""
    nf = sum(c.feasible for c in cases)
    nb = sum(bool(c.false_feasible) for c in cases)
    print(
        f"  {done:4d}/{n_cells} cells, {len(cases):5d} plans, {nf:5d} feasible, "
        f"{nb} false-feasible, {time.perf_counter() - t0:7.1f} s",
        flush=True,
    )
    for c in new:
        if c.false_feasible:
            print(f"  FALSE-FEASIBLE {c.describe()}: {c.false_feasible}", flush=True)


def _pool_map(fn: object, jobs: list[tuple[object, ...]], processes: int) -> object:
    """Results of ``fn(*job)`` in order of completion, on ``processes`` forked processes."""
    if processes <= 1:
        for j in jobs:
            yield fn(*j)  # type: ignore[operator]
        return
    with ProcessPoolExecutor(processes, mp_context=mp.get_context("fork")) as ex:
        futures = {ex.submit(fn, *j) for j in jobs}  # type: ignore[arg-type]
        while futures:
            fin, futures = wait(futures, return_when=FIRST_COMPLETED)
            for f in fin:
                yield f.result()


def cells(n_plans: int, per_cell: int, processes: int, seed: int) -> int:
    """The ``--section cells`` figures (see the module)."""
    n_cells = -(-n_plans // per_cell)
    sizes = [min(per_cell, n_plans - i * per_cell) for i in range(n_cells)]
    print(
        f"bench_trust cells: {n_plans} plan_cell plans in {n_cells} perturbed twin cells, "
        f"seed {seed}, {processes} process(es)",
        flush=True,
    )
    t0 = time.perf_counter()
    cases: list[ref_mod.CellCase] = []
    skipped = 0
    jobs = [(i, seed, n) for i, n in enumerate(sizes)]
    for k, (cs, sk) in enumerate(_pool_map(ref_mod.run_twin_cell, jobs, processes)):  # type: ignore[attr-defined]
        cases.extend(cs)
        skipped += sk
        _progress(k + 1, n_cells, cases, cs, t0)
    wall = time.perf_counter() - t0
    feas = [c for c in cases if c.feasible]
    bad = [c for c in feas if c.false_feasible]
    errors = [c for c in cases if c.error]
    cross_gap = min((c.cross_m - c.margin for c in feas), default=float("nan"))
    own_gap = min(
        (r.min_clearance_m - c.margin for c in feas for r in c.refs.values()),
        default=float("nan"),
    )
    worst: dict[str, float] = {}
    for c in feas:
        for r in c.refs.values():
            for k, v in r.ratios.items():
                worst[k] = max(worst.get(k, 0.0), v)
    print()
    print(f"plan_cell plans             {len(cases)} (asked {n_plans}) in {n_cells} cells")
    print(f"skipped perturbations       {skipped} (a station out of reach or in collision)")
    print(f"refused (NoPlanError, ...)  {len(errors)}")
    print(f"feasible                    {len(feas)}")
    print(f"false-feasible              {len(bad)}   (target 0)")
    print(
        f"worst robot-robot - margin  {cross_gap * 1e3:.4f} mm   (CrossReference at 1 ms, "
        f"capped at margin + {ref_mod.NEAR * 1e3:.0f} mm)"
    )
    print(f"worst machine/self - margin {own_gap * 1e3:.4f} mm   (reference, each robot)")
    print(
        "worst limit ratio           " + ", ".join(f"{k} {v:.9f}" for k, v in sorted(worst.items()))
    )
    print(f"samples re-checked          {sum(c.samples for c in feas)} cell instants at 1 ms")
    print(f"time                        {wall:.1f} s ({wall / max(len(cases), 1):.2f} s a plan)")
    return 1 if bad else 0


def commands(names: list[str], n_moments: int) -> int:
    """The ``--section commands`` figures (see the module)."""
    import signal
    import subprocess
    import tempfile

    import _signals as sg

    root = Path(tempfile.mkdtemp(prefix="bench_commands_"))
    sg.command_inputs(root / "in")
    print(f"bench_trust commands: {n_moments} moments a command, in {root}", flush=True)
    rows = []
    total_sent = total_lost = 0
    for name in names:
        full = root / f"{name}_full"
        # timed on its second run: the first pays for the caches (collision models, numba's
        # compiled kernels) that every interrupted run then finds, and would spread the
        # moments over a span that the runs no longer last
        for k in range(2):
            t = time.monotonic()
            r = subprocess.run(
                sg.command(name, root / "in", full / str(k)), env=sg.env(), capture_output=True
            )
            span = time.monotonic() - t
        if r.returncode not in (0, 1):
            raise SystemExit(f"{name}: the uninterrupted run failed: {r.stderr[-500:]!r}")
        if span < 1.0:
            rows.append((name, span, 0, 0, 0.0, "runs in under a second: not swept"))
            continue
        sent = lost = 0
        slowest = 0.0
        why: list[str] = []
        for i, at in enumerate(np.linspace(0.2, 0.97 * span, n_moments)):
            sig = signal.SIGINT if i % 2 == 0 else signal.SIGTERM
            out = root / f"{name}_{i}"
            o = sg.send_at(sg.command(name, root / "in", out), float(at), sig, out)
            if o.problems and o.problems[0].startswith("finished"):
                continue
            if o.startup and not o.lost:
                continue  # the interpreter's own start-up, before any line of cloudtraj
            sent += 1
            lost += o.lost
            slowest = max(slowest, o.exit_s)
            if o.lost:
                why.append(f"{at:.2f} s {sig.name}: {'; '.join(o.problems)}")
        total_sent += sent
        total_lost += lost
        rows.append((name, span, sent, lost, slowest, "; ".join(why[:3]) or "ok"))
        print(f"  {name:10s} run {span:6.1f} s: {lost} lost of {sent}, slowest exit "
              f"{slowest:.2f} s  {rows[-1][-1]}", flush=True)  # fmt: skip
    print()
    print(f"{'command':10s} {'run s':>7s} {'sent':>5s} {'lost':>5s} {'slowest exit s':>15s}")
    for name, span, sent, lost, slowest, note in rows:
        print(f"{name:10s} {span:7.1f} {sent:5d} {lost:5d} {slowest:15.2f}  {note}")
    short = [r[0] for r in rows if r[2] < 20 and not r[5].startswith("runs in under")]
    print(f"signals sent {total_sent}, lost {total_lost}   (target 0, >= 20 per command)")
    if short:
        print(f"fewer than 20 counted for: {', '.join(short)} (raise --moments)")
    print(f"load average {os.getloadavg()[0]:.1f}")
    return 1 if total_lost or short else 0


def interrupts(n_moments: int) -> int:
    """The ``--section interrupts`` figures (see the module)."""
    import signal
    import subprocess
    import tempfile

    import _signals as sg

    root = Path(tempfile.mkdtemp(prefix="bench_interrupts_"))
    lost_total = sent_total = 0

    def span_of(processes: int) -> float:
        out = root / f"full{processes}"
        t = time.monotonic()
        r = subprocess.run(sg.plan_command(out, processes), env=sg.env(), capture_output=True)
        if r.returncode not in (0, 1):
            raise SystemExit(f"the uninterrupted plan failed: {r.stderr[-500:]!r}")
        return time.monotonic() - t

    def sweep(label: str, processes: int, span: float) -> tuple[int, int]:
        moments = np.linspace(0.2, 0.97 * span, n_moments)
        sent = lost = 0
        rows = []
        for i, at in enumerate(moments):
            sig = signal.SIGINT if i % 2 == 0 else signal.SIGTERM
            out = root / f"{label}_{processes}_{i}"
            o = sg.send_at(sg.plan_command(out, processes), float(at), sig, out)
            if o.problems and o.problems[0].startswith("finished"):
                rows.append(f"    {at:6.2f} s {sig.name:7s} (finished before the signal)")
                continue
            if o.startup and not o.lost:
                rows.append(
                    f"    {at:6.2f} s {sig.name:7s} (in the interpreter's own start-up, before"
                    " any line of cloudtraj: not counted)"
                )
                continue
            sent += 1
            lost += o.lost
            exit_s = f"{o.exit_s:5.2f} s" if np.isfinite(o.exit_s) else "  >2 s"
            rows.append(
                f"    {at:6.2f} s {sig.name:7s} exit {o.code} after {exit_s}"
                f" {o.status or '-':12s} {'LOST: ' + '; '.join(o.problems) if o.lost else 'ok'}"
            )
        print(f"  {label}, {processes} process(es), run {span:.1f} s: {lost} lost of {sent}")
        print("\n".join(rows), flush=True)
        return sent, lost

    print(f"bench_trust interrupts: {n_moments} moments a run, in {root}", flush=True)
    spans = {p: span_of(p) for p in (1, 2)}
    for p in (1, 2):
        s, lo = sweep("quiet", p, spans[p])
        sent_total += s
        lost_total += lo
    # loaded: a second plan runs alongside
    load_out = root / "load"
    load_cmd = sg.plan_command(load_out, 2)
    load_cmd[load_cmd.index("--generations") + 1] = "150"
    loader = subprocess.Popen(
        load_cmd, env=sg.env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        time.sleep(3.0)
        s_l, lost_l = sweep("loaded", 2, spans[2] * 1.5)
    finally:
        loader.kill()
        loader.wait()
        for pid in sg.own_processes(str(load_out)):
            os.kill(pid, signal.SIGKILL)
    orphans = eof_fail = 0
    kills = np.linspace(1.0, 0.9 * spans[2], 5)
    for i, at in enumerate(kills):
        out = root / f"kill_{i}"
        left, eof, eof_s = sg.orphans_after_sigkill(sg.plan_command(out, 2), float(at), out)
        orphans += left
        eof_fail += not eof
        print(f"    SIGKILL at {at:5.2f} s: {left} worker(s) left, pipe EOF {eof} ({eof_s:.2f} s)")
    print()
    print(f"signals sent, quiet         {sent_total}, lost {lost_total}   (target 0 of >= 40)")
    print(f"signals sent, loaded        {s_l}, lost {lost_l}   (target 0 of 20)")
    print(f"orphans after SIGKILL       {orphans} of 5 kills, pipe not closed {eof_fail}")
    print(f"load average                {os.getloadavg()[0]:.1f}")
    return 1 if (lost_total or lost_l or orphans or eof_fail) else 0


if __name__ == "__main__":
    raise SystemExit(main())
