"""Checks of the calibration functions' arguments at their boundary (plain Python, no JAX).

Each raises a ValueError (a TypeError for an argument of the wrong kind) whose message
names the argument, the value given and what is allowed.
"""

from __future__ import annotations

import math

from micromech._checks import as_float, is_number, whole  # noqa: F401 (shared)


def positive(name: str, value, *, inf: bool = False) -> float:
    """A number > 0, finite unless ``inf`` (not a bool, a string or NaN)."""
    ok = is_number(value) and as_float(value) > 0 and (inf or math.isfinite(as_float(value)))
    if not ok:
        what = "a number > 0" if inf else "a finite number > 0"
        raise ValueError(f"{name}={value!r} is not allowed; it must be {what}")
    return as_float(value)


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
