"""Guarded elementary functions: finite values *and* finite gradients at singular points.

Each uses the double-``where`` pattern: the unsafe branch is evaluated on a harmless
stand-in value where the guard fails, so its (discarded) derivative cannot be NaN.
"""

from __future__ import annotations

import jax.numpy as jnp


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
    small = jnp.abs(den) < tiny
    den_safe = jnp.where(small, jnp.where(den < 0, -tiny, tiny), den)
    return num / den_safe


def safe_log(x, floor):
    ok = x > floor
    return jnp.where(ok, jnp.log(jnp.where(ok, x, 1.0)), jnp.log(floor))
