"""Close matches of a mistyped name (a station, robot or machine): the hint of a message.

``did_you_mean("m1", ["M1", "M2"])`` is ``" (did you mean 'M1'?)"``: a name that differs
only in case first, else the close matches of :func:`difflib.get_close_matches` (at most
three, ratio >= 0.6), else nothing. Standard library only, so that a typo is answered
before anything heavy is imported.
"""

from __future__ import annotations

from collections.abc import Iterable

from cloudtraj.errors import printable


def close_matches(name: str, known: Iterable[str], n: int = 3) -> list[str]:
    """The names of ``known`` that ``name`` was most likely meant to be, best first.

    Parameters
    ----------
    name : str
        The name given (not one of ``known``).
    known : iterable of str
        The names that exist, in their order.
    n : int
        At most this many matches.

    Returns
    -------
    list of str
        The names equal to ``name`` but for case (in ``known``'s order), else the close
        matches by :class:`difflib.SequenceMatcher` ratio >= 0.6 (compared case-blind),
        best first; empty when none is close.
    """
    import difflib

    names = [k for k in known if isinstance(k, str)]
    same_case = [k for k in names if k.casefold() == name.casefold()]
    if same_case:
        return same_case[:n]
    folded = {k.casefold(): k for k in reversed(names)}  # the first of equal foldings
    hits = difflib.get_close_matches(name.casefold(), list(folded), n=n, cutoff=0.6)
    return [folded[h] for h in hits]


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'M1'?)"`` (or ``'M1' or 'M2'``) for a mistyped ``name``, or ``""``."""
    hits = close_matches(name, known)
    if not hits:
        return ""
    return " (did you mean " + " or ".join(f"'{printable(h)}'" for h in hits) + "?)"
