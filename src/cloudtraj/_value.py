"""Equality and hashing of frozen dataclasses that hold numpy arrays.

A dataclass's generated ``__eq__`` compares its fields as a tuple, which for an array field
asks for the truth value of an elementwise comparison and raises; its ``__hash__`` hashes
the arrays and raises too. :class:`ArrayValue` gives such a class value semantics instead:
two instances are equal when they are of the same class and every field is equal, arrays
exactly (same shape, same values; ``-0.0 == 0.0``, and NaN equals NaN so that a value equals
itself), and the hash is consistent with that equality.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["ArrayValue", "value_equal", "value_hash"]


def _float_array(a: np.ndarray[Any, Any]) -> bool:
    return a.dtype.kind in "fc"


def value_equal(a: object, b: object) -> bool:
    """Whether ``a`` and ``b`` are equal, comparing arrays exactly and containers by item.

    Arrays: same shape and the same values (``np.array_equal``, NaN equal to NaN).
    Lists and tuples: same type, same length, items equal by this rule. Floats: ``==``, or
    both NaN. Anything else: ``==``.
    """
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.shape != b.shape:
            return False
        nan = _float_array(a) and _float_array(b)
        return bool(np.array_equal(a, b, equal_nan=nan))
    if isinstance(a, list | tuple):
        if type(a) is not type(b) or not isinstance(b, list | tuple) or len(a) != len(b):
            return False
        return all(value_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def value_hash(x: object) -> int:
    """A hash consistent with :func:`value_equal`: equal values hash alike.

    Arrays hash by shape and bytes after ``+ 0.0`` (so ``-0.0`` and ``0.0`` agree) with
    every NaN replaced by one NaN; containers by their items; NaN floats alike.
    """
    if isinstance(x, np.ndarray):
        a = x
        if _float_array(a):
            a = np.where(np.isnan(a), np.nan, a + 0.0)
        return hash((a.shape, a.dtype.str, np.ascontiguousarray(a).tobytes()))
    if isinstance(x, list | tuple):
        return hash((type(x).__name__, tuple(value_hash(v) for v in x)))
    if isinstance(x, float) and math.isnan(x):
        return hash("nan")
    if isinstance(x, float):
        return hash(x + 0.0)
    return hash(x)


class ArrayValue:
    """Mixin of value equality and hashing for a ``@dataclass(frozen=True, eq=False)``.

    Every dataclass field takes part, compared by :func:`value_equal`; instances of
    different classes are never equal. The hash follows :func:`value_hash` of the fields:
    the arrays must not be changed in place while an instance serves as a key.
    """

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        if other is self:
            return True
        if type(other) is not type(self):
            return NotImplemented
        return all(
            value_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        )

    def __hash__(self) -> int:
        return hash(
            (
                type(self).__qualname__,
                tuple(
                    value_hash(getattr(self, f.name))
                    for f in dataclasses.fields(self)  # type: ignore[arg-type]
                ),
            )
        )
