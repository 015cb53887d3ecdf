"""cloudtraj._threads.threads: CLOUDTRAJ_THREADS, or the cores allowed."""

from __future__ import annotations

import os

import pytest

from cloudtraj._threads import MAX_DEFAULT, threads
from cloudtraj.errors import InputError


def test_the_variable_sets_the_count(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CLOUDTRAJ_THREADS", "3")
    assert threads() == 3
    monkeypatch.setenv("CLOUDTRAJ_THREADS", " 12 ")
    assert threads() == 12


def test_unset_or_empty_is_the_allowed_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    want = max(1, min(MAX_DEFAULT, len(os.sched_getaffinity(0))))
    monkeypatch.delenv("CLOUDTRAJ_THREADS", raising=False)
    assert threads() == want
    monkeypatch.setenv("CLOUDTRAJ_THREADS", "")
    assert threads() == want


@pytest.mark.parametrize("bad", ["0", "-2", "two", "1.5"])
def test_a_bad_value_is_an_input_error_naming_it(monkeypatch: pytest.MonkeyPatch, bad: str) -> None:
    """Regression: a bad value used to turn quietly into 1."""
    monkeypatch.setenv("CLOUDTRAJ_THREADS", bad)
    with pytest.raises(InputError, match=rf"CLOUDTRAJ_THREADS.*whole number >= 1.*'{bad}'"):
        threads()
