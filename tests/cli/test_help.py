"""Every command's help as printed (issue 39, part 5): nothing of its source text lost to
rich's markup (``[cf1,cf4,cf6,cfx]`` was), click-style metavars (CELL, not {cell}; TEXT,
not <str>; no type after a flag), and paragraphs re-flowed rather than hard-wrapped."""

from __future__ import annotations

import inspect
import re
import typing

import pytest
import typer.rich_utils
from typer.models import ArgumentInfo, OptionInfo
from typer.testing import CliRunner

from cloudtraj.cli import app

COMMANDS = [c.name or c.callback.__name__ for c in app.registered_commands if c.callback]
#: the markup the help texts mean (examples in bold); everything else must print as written
TAGS = ("[bold]", "[/bold]", "[/]")
WIDTH = 4000  # wide enough that no help line wraps: each text can be found whole


def _visible(text: str) -> str:
    """The source help text as it must read: the intended tags gone, whitespace one space."""
    for t in TAGS:
        text = text.replace(t, "")
    return " ".join(text.split())


def _source_texts(name: str) -> list[str]:
    """The command's docstring paragraphs and each parameter's help, as written in cli.py."""
    cmd = next(c for c in app.registered_commands if (c.name or c.callback.__name__) == name)
    doc = inspect.cleandoc(cmd.callback.__doc__ or "")
    texts = [p for p in doc.split("\n\n") if p.strip()]
    hints = typing.get_type_hints(cmd.callback, include_extras=True)
    for hint in hints.values():
        for meta in getattr(hint, "__metadata__", ()):
            if isinstance(meta, OptionInfo | ArgumentInfo) and meta.help:
                texts.append(meta.help)
    return texts


def _render(monkeypatch: pytest.MonkeyPatch, *args: str) -> str:
    monkeypatch.setattr(typer.rich_utils, "MAX_WIDTH", WIDTH)
    r = CliRunner().invoke(app, [*args, "--help"], prog_name="cloudtraj", catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r.output


def _flat(output: str) -> str:
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", output).split())


def test_the_commands_are_all_found() -> None:
    assert {"demo", "plan", "check", "export", "cell", "retime", "batch", "plan-cell"} <= set(
        COMMANDS
    )
    assert {"cycle", "scan"} <= set(COMMANDS)


@pytest.mark.parametrize("name", COMMANDS)
def test_every_help_text_prints_whole(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    out = _render(monkeypatch, name)
    flat = _flat(out)
    texts = _source_texts(name)
    assert len(texts) >= 2, texts
    for text in texts:
        want = _visible(text)
        assert want in flat, f"lost from {name} --help: {want!r}"
    for tag in ("[bold]", "[/]", "\\["):
        assert tag not in out, (tag, name)


@pytest.mark.parametrize("name", COMMANDS)
def test_usage_and_types_read_as_click_writes_them(
    monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    out = _render(monkeypatch, name)
    usage = next(line for line in out.splitlines() if "Usage:" in line)
    assert "{" not in usage and "<" not in usage, usage
    assert re.search(rf"cloudtraj {name} \[OPTIONS\]( [A-Z_]+(\.\.\.)?)*\s*$", usage), usage
    types = re.findall(r"<[a-zA-Z_\[\]]+>", out)
    assert not types, f"{name}: typer's raw types {types}"


def test_the_cell_help_keeps_the_abb_configuration(monkeypatch: pytest.MonkeyPatch) -> None:
    out = _flat(_render(monkeypatch, "cell"))
    assert "with their ABB configuration [cf1,cf4,cf6,cfx]." in out
    assert "Usage: cloudtraj cell [OPTIONS] CELL " in out


def test_the_top_level_help_is_not_hard_wrapped(monkeypatch: pytest.MonkeyPatch) -> None:
    out = _render(monkeypatch)
    # demo's first paragraph spans source lines; printed wide it is one line
    line = next(ln for ln in out.splitlines() if "The chapter's case study" in ln)
    assert "viewer." in line, line
    assert "<bool>" not in out
