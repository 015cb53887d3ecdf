"""A population's evaluation shared by several processes of one machine (``plan()``).

Candidates are independent (each is sampled on its own grid), so a population can be cut
into contiguous chunks, evaluated apart and put back together, to the same bits as one
call. Threads do not pay here (the GIL and the numpy glue between the compiled kernels
serialise them: measured no faster on 2 cores); processes do. The children are *forked*
once the problems and the cell's collision model exist, so they share them copy-on-write
and nothing is pickled but the candidates and their results; they ignore Ctrl-C, which
the parent handles.

Forking is used only where it is safe and useful: on Linux, outside daemonic processes
(Dask's workers run one plan per core already) and with more than one core allowed
(``CLOUDTRAJ_THREADS`` or the process's CPU affinity).
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from cloudtraj.errors import InputError

_PROBLEMS: dict[int, Any] = {}  # what forked children evaluate, by id


def usable_processes(requested: int | None = None) -> int:
    """Processes for one plan: ``requested``, else the allowed cores (see the module)."""
    from cloudtraj.geometry.collision import _threads

    if requested is not None and (int(requested) != requested or requested < 1):
        raise InputError("must be a whole number >= 1", field="processes", value=requested)
    if sys.platform != "linux" or multiprocessing.current_process().daemon:
        return 1
    return _threads() if requested is None else int(requested)


def _child_init() -> None:  # pragma: no cover - runs in the children
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _child_evaluate(key: int, X: np.ndarray) -> dict[str, np.ndarray]:  # pragma: no cover
    return _PROBLEMS[key]._evaluate(X)


class SharedEvaluation:
    """While entered, ``problem.evaluate`` of each given problem splits populations of at
    least ``2 * MIN_CHUNK`` candidates over this process and ``processes - 1`` forked ones.

    Parameters
    ----------
    problems : sequence of PlanProblem
    processes : int, >= 1 (1: nothing is forked)
    """

    MIN_CHUNK = 8

    def __init__(self, problems: Sequence[Any], processes: int) -> None:
        self.problems = list(problems)
        self.processes = max(1, int(processes))
        self._pool: Any = None

    def __enter__(self) -> SharedEvaluation:
        if self.processes > 1:
            for p in self.problems:
                _PROBLEMS[id(p)] = p
            ctx = multiprocessing.get_context("fork")
            self._pool = ctx.Pool(self.processes - 1, initializer=_child_init)
            for p in self.problems:
                p._shared = self
        return self

    def __exit__(self, *exc: object) -> None:
        for p in self.problems:
            p._shared = None
            _PROBLEMS.pop(id(p), None)
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def evaluate(self, problem: Any, X: np.ndarray) -> dict[str, np.ndarray]:
        """``problem._evaluate(X)``, in chunks over the processes."""
        n = min(self.processes, len(X) // self.MIN_CHUNK)
        if n <= 1 or self._pool is None:
            return problem._evaluate(X)
        cuts = np.linspace(0, len(X), n + 1).astype(np.int64)
        chunks = [X[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        futures = [self._pool.apply_async(_child_evaluate, (id(problem), c)) for c in chunks[1:]]
        parts = [problem._evaluate(chunks[0])] + [f.get() for f in futures]
        return {k: np.concatenate([r[k] for r in parts]) for k in parts[0]}
