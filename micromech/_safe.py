"""Guarded elementary functions: finite values *and* finite gradients at singular points.

Each uses the double-``where`` pattern: the unsafe branch is evaluated on a harmless
stand-in value where the guard fails, so its (discarded) derivative cannot be NaN.
"""

from __future__ import annotations

import jax.numpy as jnp


def real_part(x):
    """The real part of ``x`` (``x`` itself, untouched, for a real array)."""
    return jnp.real(x) if jnp.iscomplexobj(x) else x


# The two below are jnp.abs and jnp.clip for real arrays (the same program). For the
# complex arrays of a complex-step derivative (micromech.complex_step) they follow the
# branch the real part takes, so that the imaginary part carries the derivative:
# jnp.abs would take the modulus, and jnp.clip refuses complex numbers.


def abs_value(x):
    """``|x|``; for complex ``x``, ``x`` or ``-x`` by the sign of its real part (at 0,
    ``x``: slope 1, as jax.jvp of jnp.abs gives)."""
    if jnp.iscomplexobj(x):
        return jnp.where(jnp.real(x) < 0, -x, x)
    return jnp.abs(x)


def clip(x, lo, hi):
    """``jnp.clip(x, lo, hi)``; for complex ``x`` the bounds are compared with its real
    part."""
    if jnp.iscomplexobj(x):
        x = jnp.where(jnp.real(x) < real_part(jnp.asarray(lo)), lo, x)
        return jnp.where(jnp.real(x) > real_part(jnp.asarray(hi)), hi, x)
    return jnp.clip(x, lo, hi)


def safe_norm(x, axis=-1, eps=1e-30):
    """Euclidean norm of ``x`` along ``axis``; 0 with zero gradient at x = 0."""
    sq = jnp.sum(x * x, axis=axis)
    ok = sq > eps
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_unit(x, axis=-1, eps=1e-30):
    """``x / |x|`` along ``axis``; the zero vector where |x| = 0."""
    sq = jnp.sum(x * x, axis=axis, keepdims=True)
    ok = sq > eps
    return jnp.where(ok, x / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_sqrt(x, eps=0.0):
    ok = x > eps
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def safe_pow(x, a, floor):
    """``max(x, floor) ** a`` for a floor > 0, differentiable everywhere."""
    ok = x > floor
    return jnp.where(ok, jnp.where(ok, x, 1.0) ** a, floor**a)


def safe_div(num, den, tiny):
    """``num / den`` with ``|den|`` kept at least ``tiny`` (sign preserved, 0 -> +tiny)."""
    small = abs_value(den) < tiny
    den_safe = jnp.where(small, jnp.where(den < 0, -tiny, tiny), den)
    return num / den_safe


def safe_log(x, floor):
    ok = x > floor
    return jnp.where(ok, jnp.log(jnp.where(ok, x, 1.0)), jnp.log(floor))
