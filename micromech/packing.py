"""Packing geometry: coordination number and contact density (MODEL.md section 2)."""

from __future__ import annotations

import contextlib
import math

import jax
import jax.numpy as jnp
import numpy as np


def coordination_number(e):
    """n_c(e) = 13.28 - 8 e (the Chang-Hicher packing relation); positive for e < 1.66."""
    return 13.28 - 8.0 * e


E_MAX_PACKING = 13.28 / 8.0  # n_c(e) = 0 there
# n_c(e) = 12 there: below it a grain would touch more than 12 others, more than a sphere
# can touch spheres of its size (the kissing number), and the model's grains are spheres
# of one diameter, d50 (the branch length). The densest packing of such spheres has
# e = 0.35; real sands, graded, go lower (well-graded ones to e_min of about 0.2-0.3), so
# the bound is the relation's, not a sand's.
E_MIN_PACKING = (13.28 - 12.0) / 8.0


def check_void_ratio(e0) -> None:
    """Refuse an initial void ratio the packing relation cannot represent, naming ``e0``:
    not a finite number > 0, more than 12 contacts per grain (e < 0.16) or none
    (e >= 1.66). A void ratio merely unusual for a sand (below its index e_min, which
    dense samples pass, and which a Material does not carry) is allowed."""
    # one number: not None, a bool (float(True) is 1.0), a list or a batch of them, nor a
    # text ("0.6" and b"0.6" ran as 0.6) or a complex number (its real part ran)
    value = None
    if not isinstance(e0, (bool, np.bool_)):
        with contextlib.suppress(TypeError, ValueError):  # (a traced e0: TypeError)
            if np.asarray(e0).dtype.kind in "iuf":
                value = float(e0)
    if value is None:
        raise ValueError(f"e0={e0!r} is not allowed: the void ratio must be one number > 0")
    e0 = value
    if not math.isfinite(e0) or e0 <= 0:
        raise ValueError(f"e0={e0:g} is not allowed: the void ratio must be > 0")
    if e0 < E_MIN_PACKING:
        raise ValueError(
            f"e0={e0:g} is not allowed: the packing relation n_c = 13.28 - 8 e gives "
            f"{13.28 - 8.0 * e0:.3g} contacts per grain, more than the 12 a sphere can have "
            "with spheres of its size (the model's grains, of diameter d50); the void "
            f"ratio must be within [{E_MIN_PACKING:.2f}, {E_MAX_PACKING:.3f})"
        )
    if e0 >= E_MAX_PACKING:
        raise ValueError(
            f"e0={e0:g} is not allowed: the packing relation n_c = 13.28 - 8 e needs "
            f"e < {E_MAX_PACKING:.3f}"
        )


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
