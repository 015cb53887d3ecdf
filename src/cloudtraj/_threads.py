"""How many cores cloudtraj uses in one process tree: :func:`threads`."""

from __future__ import annotations

import os

from cloudtraj.errors import InputError

__all__ = ["ENV", "MAX_DEFAULT", "threads"]

#: the environment variable that sets the count
ENV = "CLOUDTRAJ_THREADS"
#: the most cores used when :data:`ENV` is not set
MAX_DEFAULT = 8


def threads() -> int:
    """Threads (or processes) for large computations: ``CLOUDTRAJ_THREADS`` if set, else
    the cores this process may run on (its CPU affinity), at most :data:`MAX_DEFAULT`.

    Raises
    ------
    InputError
        ``CLOUDTRAJ_THREADS`` is set but is not a whole number >= 1 (the message names
        the variable and its value).
    """
    env = os.environ.get(ENV, "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            raise InputError(f"{ENV} must be a whole number >= 1", field=ENV, value=env) from None
        if n < 1:
            raise InputError(f"{ENV} must be a whole number >= 1", field=ENV, value=env)
        return n
    try:
        return max(1, min(MAX_DEFAULT, len(os.sched_getaffinity(0))))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, min(MAX_DEFAULT, os.cpu_count() or 1))
