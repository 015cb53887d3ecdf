"""The numbered examples run, and say what they should."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("[0-9][0-9]_*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path, tmp_path):
    r = subprocess.run(
        [sys.executable, str(path), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    expect = {
        "01_robot.py": "round trip error",
        "02_profiles.py": "retimed duration",
        "03_plan.py": "feasible",
    }[path.name]
    assert expect in r.stdout


def test_there_are_examples():
    assert len(EXAMPLES) >= 3
