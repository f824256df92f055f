"""Packing geometry: coordination number and contact density (MODEL.md section 2)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def coordination_number(e):
    """n_c(e) = 13.28 - 8 e (the Chang-Hicher packing relation); positive for e < 1.66."""
    return 13.28 - 8.0 * e


E_MAX_PACKING = 13.28 / 8.0  # n_c(e) = 0 there


def contact_density(e, d50, coordination=coordination_number):
    """N_V = 3 n_c / (pi d50^3 (1 + e)): contacts per unit volume (1/mm^3)."""
    return 3.0 * coordination(e) / (math.pi * d50**3 * (1.0 + e))


def dlog_density_dvol(e, coordination=coordination_number):
    """d ln N_V / d eps_v, with de = -(1 + e) d eps_v (compression positive)."""
    nc, dnc = jax.jvp(coordination, (e,), (jnp.ones_like(e),))
    return -(1.0 + e) * dnc / nc + 1.0


def void_ratio(e0, eps_vol):
    """Void ratio after volumetric strain eps_vol (compression positive), integrating
    de = -(1 + e) d eps_v exactly: 1 + e = (1 + e0) exp(-eps_v)."""
    return (1.0 + e0) * jnp.exp(-eps_vol) - 1.0
