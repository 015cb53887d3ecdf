"""The figures' text as drawn (issue 39, part 4): no raw mathtext anywhere (the Pareto
front's log axis printed ``$\\mathdefault{10^{2}}$``), user names literal, candidates
visible, and the Gantt chart's lanes in one order for every chart of a cell."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.text import Text

import cloudtraj.report.figures as figures

#: mathtext that was not parsed: a command between dollars (``$\mathdefault{...}$``)
RAW_MATH = re.compile(r"\$[^$]*\\[A-Za-z]+[^$]*\$|\\mathdefault")


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The figures each call draws, with their texts as drawn when saved (tick labels are
    made at drawing time, under the settings of that moment)."""
    figs: list[Any] = []
    save = figures._save_png

    def keep(fig: Any, path: Any) -> None:
        save(fig, path)
        fig._drawn_texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text()]
        figs.append(fig)

    monkeypatch.setattr(figures, "_save_png", keep)
    return figs


def _texts(fig: Any) -> list[Text]:
    return list(fig._drawn_texts)


def _all_figures(d: Path) -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 2.0, 201)
    jerk = np.stack([np.sin((j + 1) * np.pi * t) * (j + 1) for j in range(6)], axis=1)
    figures.jerk_profiles(d / "j.png", [("$x$ case", t, jerk)], title="jerk of $x$")
    cloud = rng.uniform(0, 1, (500, 3))
    for view in ("top", "iso"):
        figures.cloud_map(d / f"m_{view}.png", [("$M_1$", cloud, "k")], [], view=view)
    front = np.c_[rng.uniform(1.5, 4, 50), np.exp(rng.uniform(1, 7, 50))]
    figures.pareto_front(d / "p.png", front, [("α=$0.5$", 2.0, 30.0)], title="$front$")
    rows = [("R2", "move", "R2.M5 -> R2.M2", 0.0, 3.0), ("R1", "move", "$a$ -> b", 0.5, 2.0)]
    figures.gantt(d / "g.png", rows, 3.0)


def test_no_figure_draws_raw_mathtext_and_names_stay_literal(tmp_path: Path, drawn) -> None:
    _all_figures(tmp_path)
    assert len(drawn) == 5
    for fig in drawn:
        for text in _texts(fig):
            s = text.get_text()
            raw = RAW_MATH.search(s) is not None and not text.get_parse_math()
            assert not raw, f"raw mathtext drawn: {s!r}"
            if "$" in s:  # a user's dollar signs are drawn as written, never as math
                assert not text.get_parse_math(), s


def test_the_log_axis_labels_its_decades(tmp_path: Path, drawn) -> None:
    front = np.array([[1.0, 10.0], [2.0, 1000.0], [1.5, 5000.0], [3.0, 2.0]])
    figures.pareto_front(tmp_path / "p.png", front)
    (fig,) = drawn
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    labels = [t.get_text() for t in _texts(fig) if t in ax.get_yticklabels()]
    assert {"10¹", "10²", "10³"} <= set(labels), labels


def test_candidates_on_the_front_stay_visible(tmp_path: Path, drawn) -> None:
    """NSGA-II's front is all non-dominated: each candidate is a front point, and its
    marker must not be hidden under the front's (drawn above it, larger)."""
    front = np.array([[1.0, 5.0], [2.0, 3.0], [3.0, 1.0]])
    figures.pareto_front(tmp_path / "p.png", front)
    (fig,) = drawn
    ax = fig.axes[0]
    cand, dots = (c for c in ax.collections if len(c.get_offsets()) == 3)
    assert cand.get_label().startswith("candidates")
    assert cand.get_zorder() > dots.get_zorder()
    assert cand.get_sizes()[0] > dots.get_sizes()[0]


def test_the_gantt_lanes_are_the_cells_robots_in_order(tmp_path: Path, drawn) -> None:
    first = [("R2", "move", "a", 0.0, 1.0), ("R1", "move", "b", 0.5, 2.0)]
    second = [("R1", "move", "c", 0.0, 1.0), ("R2", "move", "d", 0.2, 2.0)]
    figures.gantt(tmp_path / "a.png", first, 2.0)
    figures.gantt(tmp_path / "b.png", second, 2.0)
    figures.gantt(tmp_path / "c.png", first, 2.0, robots=("R2", "R1"))
    lanes = [[t.get_text() for t in f.axes[0].get_yticklabels()][::-1] for f in drawn]
    assert lanes[0] == lanes[1] == ["R1", "R2"]  # top first, the same for both charts
    assert lanes[2] == ["R2", "R1"]
