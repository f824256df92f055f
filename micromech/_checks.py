"""Checks of plain arguments at the library's boundary (no JAX): the scene builders',
and the calibration functions' (``calibrate._checks``). Each refuses by the argument's
name, with the value given and what is allowed."""

from __future__ import annotations

import json
import math

import numpy as np


def is_number(value) -> bool:
    """An int or float (NumPy's too), not a bool or a string."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(
        value, (int, float, np.integer, np.floating)
    )


def as_float(value) -> float:
    try:
        return float(value)
    except OverflowError:  # an int too large for a float
        return math.inf if value > 0 else -math.inf


def whole(name: str, value, lo: int, hi: int | None = None) -> int:
    """A whole number from ``lo`` to ``hi`` (an integral float too; not a bool or a string)."""
    ok = is_number(value) and math.isfinite(as_float(value)) and value == int(value)
    if not ok or value < lo or (hi is not None and value > hi):
        allowed = f"from {lo} to {hi}" if hi is not None else f">= {lo}"
        raise ValueError(f"{name}={value!r} is not allowed; it must be a whole number {allowed}")
    return int(value)


class NotFiniteJSON(ValueError):
    """A NaN, Infinity or -Infinity in a JSON text: no JSON (its numbers are finite), which
    Python's json module reads as floats by default."""


def loads_finite(text: str, **kwargs):
    """``json.loads(text, **kwargs)`` that refuses NaN, Infinity and -Infinity with a
    :class:`NotFiniteJSON` naming where the first is (``params.k_p0 = NaN``): a file of
    the program's holds null where a value is not finite, so such a file was written by
    something else or edited since."""
    seen = []

    class Token(str):
        pass

    def constant(token):
        seen.append(token)
        return Token(token)

    doc = json.loads(text, parse_constant=constant, **kwargs)
    if not seen:
        return doc
    # (none found where a later key of the same name replaced it)
    where, token = _where(doc, Token) or ("", seen[0])
    raise NotFiniteJSON(
        f"{where + ' = ' if where else ''}{token} is not allowed: JSON numbers are finite "
        "(a value that is not finite is null in micromech's files)"
    )


def _where(doc, kind) -> tuple[str, object] | None:
    """(path, value) of the first value of type ``kind`` in ``doc`` (its path as
    ``params.k_p0`` or ``starts[0].loss``), depth first in the document's order; None
    where there is none."""
    stack = [("", doc)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, kind):
            return where or "the document", value
        if isinstance(value, dict):
            items = [(f"{where}.{k}" if where else str(k), v) for k, v in value.items()]
        elif isinstance(value, list):
            items = [(f"{where}[{i}]", v) for i, v in enumerate(value)]
        else:
            continue
        stack.extend(reversed(items))
    return None
