"""Shared helpers for the benchmark scripts: best-of timing and a one-core setting."""

from __future__ import annotations

import os
import time
from collections.abc import Callable


def one_core() -> None:
    """Pin BLAS and numba to one thread (call before importing numpy-heavy modules)."""
    for var in (
        "OMP_NUM_THREADS",
        "OPENBLAS_NUM_THREADS",
        "MKL_NUM_THREADS",
        "NUMBA_NUM_THREADS",
        "CLOUDTRAJ_THREADS",
    ):
        os.environ.setdefault(var, "1")


def best_of(
    fn: Callable[[], object], repeat: int = 5, clock: Callable[[], float] = time.perf_counter
) -> float:
    """Best time of ``repeat`` calls, in s (after one warm-up call), by ``clock``: wall
    time by default; ``time.process_time`` gives a one-thread kernel's one-core time even
    on a shared machine."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def row(what: str, ours: float, theirs: float, unit: str) -> str:
    """One line: our rate, the alternative's, and the ratio."""
    return (
        f"{what:<34} ours {ours:>14,.0f} {unit}   alternative {theirs:>12,.0f} {unit}"
        f"   ratio {ours / theirs:>7.1f}x"
    )
