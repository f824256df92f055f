"""Checks of plain arguments at the library's boundary (no JAX): the scene builders',
and the calibration functions' (``calibrate._checks``). Each refuses by the argument's
name, with the value given and what is allowed."""

from __future__ import annotations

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
