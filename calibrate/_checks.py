"""Checks of the calibration functions' arguments at their boundary (plain Python, no JAX).

Each raises a ValueError (a TypeError for an argument of the wrong kind) whose message
names the argument, the value given and what is allowed.
"""

from __future__ import annotations

import math

import numpy as np


def is_number(value) -> bool:
    """An int or float (NumPy's too), not a bool or a string."""
    return not isinstance(value, (bool, np.bool_)) and isinstance(
        value, (int, float, np.integer, np.floating)
    )


def _float(value) -> float:
    try:
        return float(value)
    except OverflowError:  # an int too large for a float
        return math.inf if value > 0 else -math.inf


def whole(name: str, value, lo: int, hi: int | None = None) -> int:
    """A whole number from ``lo`` to ``hi`` (an integral float too; not a bool or a string)."""
    ok = is_number(value) and math.isfinite(_float(value)) and value == int(value)
    if not ok or value < lo or (hi is not None and value > hi):
        allowed = f"from {lo} to {hi}" if hi is not None else f">= {lo}"
        raise ValueError(f"{name}={value!r} is not allowed; it must be a whole number {allowed}")
    return int(value)


def positive(name: str, value, *, inf: bool = False) -> float:
    """A number > 0, finite unless ``inf`` (not a bool, a string or NaN)."""
    ok = is_number(value) and _float(value) > 0 and (inf or math.isfinite(_float(value)))
    if not ok:
        what = "a number > 0" if inf else "a finite number > 0"
        raise ValueError(f"{name}={value!r} is not allowed; it must be {what}")
    return _float(value)


def names(name: str, value, allowed, *, what: str = "parameter") -> list[str]:
    """A non-empty sequence of distinct names out of ``allowed`` (a string is refused:
    ``list('xi')`` is ``['x', 'i']``)."""
    allowed = tuple(allowed)
    if isinstance(value, str):
        raise TypeError(f"{name}={value!r} must be a sequence of names, e.g. [{value!r}]")
    try:
        out = list(value)
    except TypeError:
        raise TypeError(
            f"{name}={value!r} must be a sequence of names, e.g. [{allowed[0]!r}]"
        ) from None
    if not out:
        raise ValueError(f"{name} is empty; give at least one {what}: {', '.join(allowed)}")
    for n in out:
        if not isinstance(n, str) or n not in allowed:
            raise ValueError(f"{name}: unknown {what} {n!r}; allowed: {', '.join(allowed)}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}={out!r} names a {what} twice")
    return out
