"""Signals sent to a running ``cloudtraj`` command, and what it left: the runner shared by
``tests/cli/test_interrupt.py`` and ``benchmarks/bench_trust.py --section interrupts``.

A run is lost when the command does not exit within :data:`LIMIT_S` of the signal, exits
with another code than 128 + the signal, prints a traceback, leaves a temporary or partial
file in its output folder (every ``plan.json`` must be whole JSON with a status, marked
``interrupted`` if it was cut short, next to its ``trajectory.csv``), or leaves a process
of its own alive (a forked worker carries the parent's command line, the output folder's
unique path included).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

LIMIT_S = 2.0  # s, from the signal to the exit
#: s: a run that exits with its own code (0 or 1) this soon after the signal had finished as
#: the signal came (its handlers stay installed until ``os._exit``, so a signal that comes
#: any earlier gives 128 + the signal)
RACE_S = 0.05

SRC = str(Path(__file__).resolve().parents[1] / "src")


def plan_command(out: Path, processes: int, *extra: str) -> list[str]:
    """A small ``cloudtraj plan`` (bspline M1 -> M2: a sextic stage, a GA and a
    refinement) writing to ``out``."""
    return [
        sys.executable, "-m", "cloudtraj.cli", "plan", "demo", "--from", "M1", "--to", "M2",
        "--pop-size", "8", "--generations", "3", "--no-figures",
        "--processes", str(processes), "--out", str(out), *extra,
    ]  # fmt: skip


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = SRC + os.pathsep + e.get("PYTHONPATH", "")
    return e


@dataclass
class Outcome:
    at_s: float  # when the signal was sent, s after the start
    signum: int
    code: int | None  # exit code (None: still running at the limit)
    exit_s: float  # from the signal to the exit, s (inf: not within the limit)
    problems: list[str]  # why the run counts as lost (empty: obeyed)
    status: str  # the plan.json's status, "" if none was written
    #: the signal came while the interpreter itself was starting (``site``, before any
    #: line of cloudtraj ran: its traceback has no cloudtraj frame): not the project's
    startup: bool = False

    @property
    def lost(self) -> bool:
        return bool(self.problems)


def own_processes(tag: str) -> list[int]:
    """Pids of live processes whose command line or environment holds ``tag`` (zombies
    aside): :func:`send_at` runs a command with ``CLOUDTRAJ_TEST_TAG`` set to its output
    folder, which every process it starts inherits (Dask's spawned workers included,
    whose command line names no folder)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
            environ = (d / "environ").read_bytes()
        except OSError:
            continue
        mark = f"CLOUDTRAJ_TEST_TAG={tag}\0".encode()
        if (tag.encode() in cmd or mark in environ + b"\0") and state != "Z":
            pids.append(int(d.name))
    return pids


def check_output(out: Path) -> tuple[list[str], str]:
    """(problems, status) of what an interrupted run left in ``out``."""
    problems = []
    status = ""
    if not out.exists():
        return problems, status
    for p in out.rglob("*"):
        if p.name.endswith(".tmp"):
            problems.append(f"temporary file left: {p.name}")
    plan = out / "plan.json"
    if plan.exists():
        try:
            status = str(json.loads(plan.read_text())["status"])
        except (ValueError, KeyError) as exc:
            problems.append(f"plan.json not whole: {exc}")
        if not (out / "trajectory.csv").is_file():
            problems.append("plan.json without trajectory.csv")
    return problems, status


def send_at(cmd: list[str], at_s: float, signum: int, out: Path) -> Outcome:
    """Start ``cmd``, send ``signum`` ``at_s`` seconds in, and judge the result."""
    t0 = time.monotonic()
    proc = subprocess.Popen(
        cmd,
        env={**env(), "CLOUDTRAJ_TEST_TAG": str(out)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    ran_out = False
    while time.monotonic() - t0 < at_s:
        if proc.poll() is not None:
            ran_out = True
            break
        time.sleep(0.01)
    sent = time.monotonic()
    if not ran_out:
        proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=LIMIT_S)
        exit_s = time.monotonic() - sent
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        exit_s = float("inf")
    problems = []
    want = 128 + signum
    if not ran_out and proc.returncode in (0, 1) and exit_s < RACE_S:
        # the command's own code at once: the signal came as the process was ending
        # (after its last handler, in os._exit): any earlier one gives 128 + signal
        ran_out = True
    if ran_out:
        problems.append(f"finished (code {proc.returncode}) before the signal: no test")
    elif exit_s == float("inf"):
        problems.append(f"no exit within {LIMIT_S} s")
    elif proc.returncode != want:
        problems.append(f"exit code {proc.returncode}, expected {want}")
    startup = False
    if "Traceback" in err:
        if "cloudtraj" not in err and proc.returncode in (1, -signum):
            startup = True
            problems = [p for p in problems if not p.startswith("exit code")]
        else:
            problems.append("traceback: " + err.strip().splitlines()[-1][:200])
    if "leaked semaphore" in err:  # multiprocessing's resource tracker, at the exit
        problems.append("leaked semaphores: " + err.strip().splitlines()[-1][:200])
    files, status = check_output(out)
    problems += files
    if status and status not in ("interrupted", "feasible", "infeasible"):
        problems.append(f"plan.json status {status!r}")
    time.sleep(0.2)
    left = own_processes(str(out))
    if left:
        problems.append(f"{len(left)} process(es) left alive")
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
    code = None if exit_s == float("inf") else proc.returncode
    return Outcome(at_s, signum, code, exit_s, problems, status, startup)


def orphans_after_sigkill(cmd: list[str], at_s: float, out: Path) -> tuple[int, bool, float]:
    """SIGKILL ``cmd`` ``at_s`` s in: (its processes alive 2 s later, whether the caller's
    stdout pipe reached EOF within 2 s, s to EOF)."""
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    time.sleep(at_s)
    proc.kill()
    t = time.monotonic()
    assert proc.stdout is not None
    os.set_blocking(proc.stdout.fileno(), False)
    eof = False
    while time.monotonic() - t < LIMIT_S:
        try:
            chunk = os.read(proc.stdout.fileno(), 65536)
        except BlockingIOError:
            time.sleep(0.01)
            continue
        if chunk == b"":
            eof = True
            break
    eof_s = time.monotonic() - t
    proc.wait()
    while time.monotonic() - t < LIMIT_S and own_processes(str(out)):
        time.sleep(0.05)
    left = own_processes(str(out))
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return len(left), eof, eof_s


# ------------------------------------------------------------------ every long command
def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "cloudtraj.cli", *args]


def command_inputs(root: Path) -> None:
    """Write what :func:`command` needs in ``root``: a jobs file, retime waypoints, a
    small synthetic scan, a plan to export."""
    import numpy as np

    root.mkdir(parents=True, exist_ok=True)
    (root / "jobs.yaml").write_text(
        "cell: demo\noptions: {pop_size: 8, generations: 3}\n"
        "jobs:\n  - {from: M1, to: M2, profile: quintic}\n"
        "  - {from: M2, to: M3, profile: quintic}\n  - {from: M3, to: M4, profile: quintic}\n"
    )
    rng = np.random.default_rng(0)
    wp = np.cumsum(rng.uniform(-0.6, 0.6, (8, 6)), axis=0)
    (root / "wp.csv").write_text("\n".join(",".join(f"{v:.6f}" for v in row) for row in wp) + "\n")
    sys.path.insert(0, str(Path(__file__).resolve().parent / "scan"))
    import _synthetic as syn

    syn.write_ply(root / "scan.ply", syn.make_scan(400_000, seed=4).points)
    plan_out = root / "plan"  # a feasible plan (M3 -> M4, quintic): export takes it
    if not (plan_out / "plan.json").is_file():
        cmd = _cli(
            "plan", "demo", "--from", "M3", "--to", "M4", "--profile", "quintic",
            "--pop-size", "8", "--generations", "3", "--no-figures", "--processes", "1",
            "--out", str(plan_out),
        )  # fmt: skip
        subprocess.run(cmd, env=env(), check=True, capture_output=True)


def command(name: str, root: Path, out: Path) -> list[str]:
    """The command line of a small run of ``cloudtraj NAME`` writing to ``out`` (inputs
    from :func:`command_inputs` in ``root``)."""
    if name == "plan":
        return plan_command(out, 2)
    if name == "demo":
        return _cli("demo", "--quick", "--out", str(out))
    if name == "plan-cell":
        return _cli(
            "plan-cell", "twin", "--task", "R1:R1.M4-R1.M1", "--task", "R2:R2.M5-R2.M2",
            "--out", str(out),
        )  # fmt: skip
    if name == "cycle":
        return _cli(
            "cycle", "twin", "--route", "R1=R1.M1,R1.M2", "--route", "R2=R2.M5,R2.M2",
            "--out", str(out),
        )  # fmt: skip
    if name == "batch":
        return _cli("batch", str(root / "jobs.yaml"), "--workers", "2", "--out", str(out))
    if name == "retime":
        out.mkdir(parents=True, exist_ok=True)
        return _cli(
            "retime", str(root / "wp.csv"), "--vmax", "2,2,2,2,2,2", "--amax", "5,5,5,5,5,5",
            "--jmax", "40,40,40,40,40,40", "--alpha", "0.999", "--out", str(out / "r.csv"),
        )  # fmt: skip
    if name == "scan":
        from math import degrees

        q = ",".join(f"{degrees(v):.6f}" for v in (1.05, -0.3, 0.3, 0.0, 0.5, 0.0))
        return _cli(
            "scan", str(root / "scan.ply"), "--scale", "0.001", "--base", "1.2,-0.7,0,0,0,30",
            "--scan-q-deg", q, "--voxel", "0.04", "--out", str(out),
        )  # fmt: skip
    if name == "export":
        out.mkdir(parents=True, exist_ok=True)
        return _cli(
            "export", str(root / "plan" / "plan.json"), "--format", "rapid",
            "--out", str(out / "p.mod"),
        )  # fmt: skip
    if name == "check":
        out.mkdir(parents=True, exist_ok=True)
        return _cli("check", "demo", str(root / "plan" / "trajectory.csv"))
    if name == "cell":
        return _cli("cell", "demo", "--out", str(out))
    raise ValueError(f"no command {name!r}")


COMMANDS = (
    "plan",
    "plan-cell",
    "cycle",
    "batch",
    "demo",
    "scan",
    "retime",
    "export",
    "check",
    "cell",
)
