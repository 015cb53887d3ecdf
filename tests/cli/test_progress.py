"""Progress where the output is not a terminal (issue 39, part 2): a plain line at least
every 10 s, tables unwrapped; in a terminal, a count and an ETA."""

from __future__ import annotations

import io
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rich.console import Console

import cloudtraj.cli as cli


def _log_console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, width=cli.LOG_WIDTH, highlight=False), buf


def test_a_log_gets_a_line_per_step_and_a_heartbeat(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cli, "LOG_PERIOD_S", 0.2)
    console, buf = _log_console()
    assert not console.is_terminal
    with cli._progress_bar(console) as bar:
        task = bar.add_task("planning", total=4, info="")
        assert buf.getvalue() == ""  # a step done at once prints nothing
        bar.update(task, description="planning: quintic", completed=1)
        time.sleep(0.9)  # nothing reported: the heartbeat speaks
        bar.update(task, completed=2, info="gen 3")
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("[0 s] planning: quintic: 1/4"), lines
    assert len(lines) >= 3, lines  # the step's line and at least two beats
    assert all("\x1b" not in ln and "\r" not in ln for ln in lines)
    assert any("ETA" in ln for ln in lines), lines


def test_an_unknown_total_is_a_count_not_a_question_mark() -> None:
    console, buf = _log_console()
    with cli._progress_bar(console) as bar:
        task = bar.add_task("search", total=None, info="")
        bar.update(task, description="search: local", completed=71, info="gen 71")
    text = buf.getvalue()
    assert "71 done" in text and "?" not in text and "ETA" not in text, text


def test_the_terminal_bar_counts_and_has_an_eta() -> None:
    buf = io.StringIO()
    console = Console(file=buf, width=120, force_terminal=True)
    bar = cli._progress_bar(console)
    task = bar.add_task("plans", total=12, info="")
    bar.update(task, completed=0)
    t = bar.tasks[task]
    cols = [str(c.render(t)) for c in bar.columns if not isinstance(c, str)]
    assert "0/12" in cols and "71/?" not in cols
    local = bar.add_task("local search", total=None, info="")  # it stops on stagnation
    bar.update(local, completed=71)
    cols = [str(c.render(bar.tasks[local])) for c in bar.columns if not isinstance(c, str)]
    assert "71" in cols and not any("?" in c for c in cols)


@pytest.mark.slow
def test_demo_quick_into_a_log_is_never_silent_for_10_s(tmp_path: Path) -> None:
    """``cloudtraj demo --quick > log 2>&1``: no gap of more than 10 s between lines (the
    start and the exit included), and the results table printed unwrapped."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "cloudtraj.cli", "demo", "--quick", "--out", str(tmp_path / "d")],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    t0 = time.monotonic()
    stamped: list[tuple[float, str]] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            stamped.append((time.monotonic() - t0, line.rstrip("\n")))

    reader = threading.Thread(target=read)
    reader.start()
    code = proc.wait(timeout=900)
    reader.join(timeout=10)
    end = time.monotonic() - t0
    assert code == 0, "\n".join(s for _, s in stamped)
    times = [0.0] + [t for t, _ in stamped] + [end]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    worst = max(range(len(gaps)), key=gaps.__getitem__)
    after = stamped[worst - 1][1] if worst else "(the start)"
    print(
        f"demo --quick: {end:.0f} s, {len(stamped)} lines, longest silence {gaps[worst]:.1f} s"
        f" after {after!r}"
    )
    assert gaps[worst] <= 10.0, f"silent {gaps[worst]:.1f} s after {after!r}"
    # one line per case, every cell whole (the clearance's "(tool vs M2, t = 1.975 s)")
    rows = [s for _, s in stamped if s.startswith(("│ Original", "│ Single", "│ Multi"))]
    assert len(rows) == 10, [s for _, s in stamped][-30:]
    for row in rows:
        cells = [c.strip() for c in row.strip().strip("│").split("│")]
        assert len(cells) == 7 and cells[-1] in ("yes", "no") and cells[5].endswith(" s)"), row


@pytest.mark.slow
def test_batch_knows_its_job_count_before_the_first_job_ends(tmp_path: Path) -> None:
    """``main_batch`` tells the count once the jobs file is read (the bar showed 'jobs 0/?'
    until the first job finished): on_loaded(n) comes first, with n the jobs the file
    expands to (2 seeds x 1 transfer), then progress(done, n, result) for each."""
    (tmp_path / "jobs.yaml").write_text(
        "cell: demo\noptions: {pop_size: 4, generations: 1}\n"
        "jobs:\n  - {from: M3, to: M4, profile: quintic, seed: [1, 2]}\n"
    )
    calls: list[tuple[int, ...]] = []
    cli.main_batch(
        tmp_path / "jobs.yaml",
        tmp_path / "out",
        workers=0,
        progress=lambda done, n, r: calls.append((done, n)),
        on_loaded=lambda n: calls.append((n,)),
    )
    assert calls == [(2,), (1, 2), (2, 2)]
