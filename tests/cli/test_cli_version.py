"""`cloudtraj --version` and the help's plain-words alpha."""

from __future__ import annotations

from typer.testing import CliRunner

import cloudtraj
from cloudtraj.cli import app


def test_version() -> None:
    r = CliRunner().invoke(app, ["--version"])
    assert r.exit_code == 0
    assert r.output.strip() == f"cloudtraj {cloudtraj.__version__}"


def test_help_says_what_alpha_trades() -> None:
    for args in (["--help"], ["plan", "--help"], ["retime", "--help"]):
        r = CliRunner().invoke(app, args, terminal_width=200)
        text = " ".join(r.output.split())
        assert r.exit_code == 0
        assert "0 = smoothest" in text and "1 = fastest" in text, args
