"""The contact law of one orientation: Chang & Hicher (2005) with grout adhesion.

Everything here acts on **one** contact plane (normal ``n`` in a d-dimensional contact
space, d = 3, or d = 2 on a meridian for axisymmetric scenes) and is lifted to all
orientations with ``jax.vmap`` by the integrator. Forces in N, displacements in mm,
compression positive (MODEL.md section 4).

The law is stress-driven, as the static hypothesis makes it: the contact receives a
force increment ``df`` (and the change ``dtau`` of tan(phi_p), which depends on the void
ratio and p' of the whole packing) and returns the displacement increment

    d(delta) = Ce df + m dDp,   dDp = (g . df + c_tau dtau) / H   (plastic loading),

from the consistency condition dF = 0 of the yield function F = T - f^_n kappa (eq. 6).
:func:`tangent` returns these pieces; the integrator solves the global system.

Bond damage enters explicitly: within a step f_ad is the value reached at its start
(from rho_max), and the integrator's end-of-step consistency correction returns each
contact to its yield surface after the bond force has dropped. Putting d f_ad / d rho
into the consistency condition instead makes the plastic modulus change sign as bonds
soften, and the explicit tangent scheme then failed to converge with step size
(measured: peak q of a grouted triaxial wandering by 40 % between 50 and 400 steps);
the explicit treatment converges (0.3 % over the same range, docs/numerics.md).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ._safe import abs_value, safe_norm, safe_pow, safe_sqrt, safe_unit
from .params import GroutParams, SandParams

# Smallest stiffness force f_n* (N) used in the power law (eq. 14); forces that would go
# below are held there so stiffness and its gradient stay finite (a contact carrying no
# load is then very soft rather than singular).
F_STAR_FLOOR = 1e-9
# Relative floor on |H|, the plastic modulus, in units of the contact's k_p.
H_FLOOR = 1e-10


class ContactState(NamedTuple):
    """State of one contact plane. Bond fields are ``None`` for clean sand."""

    slip: jnp.ndarray  # accumulated plastic sliding Delta^p (mm), ()
    disp: jnp.ndarray | None = None  # relative displacement since bonding (mm), (d,)
    path_t: jnp.ndarray | None = None  # tangential path length D_t (mm), ()
    rho_max: jnp.ndarray | None = None  # largest equivalent displacement rho (mm), ()


class Tangent(NamedTuple):
    """Linearised contact response: d(delta) = Ce df + m dDp, dDp = (g.df + c_tau dtau)/H,
    with the elastic compliance Ce = c_n n n^T + c_t (I - n n^T) (:func:`compliance`)."""

    c_n: jnp.ndarray  # normal compliance 1 / k_n (mm/N), ()
    c_t: jnp.ndarray  # tangential compliance 1 / k_t (mm/N), ()
    m: jnp.ndarray  # plastic flow direction (tangential unit part + dilatancy), (d,)
    g: jnp.ndarray  # gradient of F along df, (d,)
    c_tau: jnp.ndarray  # dF / d tan(phi_p) (N), ()
    H: jnp.ndarray  # plastic modulus f^_n d kappa / d Dp (N/mm), > 0, ()
    yield_f: jnp.ndarray  # F = T - f^_n kappa (N), ()
    f_hat: jnp.ndarray  # cohesive normal force f_n + f_ad (N), ()
    f_ad: jnp.ndarray  # adhesive force (N), ()
    # no shear force (T below round-off), so no sliding direction of its own: m and g
    # lack their tangential part t, which the integrator takes from the direction of
    # the shear-force increment (yield cone's apex, docs/stability.md D11), ()
    free: jnp.ndarray
    # |H| was raised to its floor H_FLOOR k_p: the contact's own modulus is below it, ()
    floored: jnp.ndarray


def hardening(slip, f_hat, tan_p, k_p):
    """kappa(Dp) of eq. 7 and its partial derivatives.

    kappa = k_p tan(phi_p) Dp / (|f^_n| tan(phi_p) + k_p Dp), with k_p the contact's
    current plastic sliding stiffness (:func:`plastic_stiffness`).

    Returns (kappa, d kappa/d Dp, d kappa/d |f^_n|, d kappa/d tan(phi_p), d kappa/d k_p).
    """
    a = abs_value(f_hat) * tan_p
    kd = k_p * slip
    den = a + kd
    den = jnp.where(den > 0, den, 1.0)  # Dp = 0 and f^ = 0 together: kappa = 0
    kappa = tan_p * kd / den
    d_slip = k_p * tan_p * a / den**2
    d_fhat = -kappa * tan_p / den
    d_tan = (kd / den) ** 2
    d_kp = tan_p * slip * a / den**2
    return kappa, d_slip, d_fhat, d_tan, d_kp


def adhesive_force(rho_max, grout: GroutParams):
    """Eq. 16 with eta_b a decay length: f_ad0 until rho_max > delta_b, then
    f_ad0 exp(-(rho_max - delta_b) / eta_b).

    At rho_max = delta_b (every contact at the start of a test with delta_b = 0) the
    derivatives are those of the intact side: jnp.maximum would give the mean of the two
    one-sided slopes there, which neither side has (and delta_b < 0 is not admissible)."""
    over = rho_max > grout.delta_b
    excess = jnp.where(over, rho_max - grout.delta_b, 0.0)
    return grout.fad0 * jnp.exp(-excess / grout.eta_b)


def equivalent_displacement(n, disp, path_t, grout: GroutParams):
    """rho = sqrt((beta delta_n^t)^2 + D_t^2) of eq. 17; delta_n^t = max(0, -delta_n)."""
    opening = jnp.maximum(-jnp.sum(n * disp), 0.0)
    return safe_sqrt((grout.beta * opening) ** 2 + path_t**2)


def stiffness(f_star, sand: SandParams):
    """k_n, k_t of eqs. 3 and 14 with the stiffness force f_n* (N); (N/mm)."""
    ratio = safe_pow(
        f_star / (sand.g_grain * sand.d50**2),
        sand.n_exp,
        F_STAR_FLOOR / (sand.g_grain * sand.d50**2),
    )
    return sand.k_n0 * ratio, sand.k_t0 * ratio


def plastic_stiffness(f_star, sand: SandParams):
    """k_p = k_p0 (f_n* / (G_g l^2))^n, the sliding stiffness of eq. 7, and d k_p / d f_n*.

    **Decision** (docs/parameters.md): eq. 7 writes a constant k_p0; we let it scale with
    the stiffness force like k_n and k_t of eqs. 3 and 14 (same force, same exponent), so
    k_p / k_t = k_p0 / k_t0 at every contact. The slip a contact needs to mobilise its
    friction then grows as f^(1-n) instead of f, and at high confinement the grout bonds
    still stand at the peak, which keeps the envelopes nearly parallel (section 9 point 2).
    """
    scale = sand.g_grain * sand.d50**2
    floor = F_STAR_FLOOR / scale
    x = f_star / scale
    ratio = safe_pow(x, sand.n_exp, floor)
    k_p = sand.k_p0 * ratio
    ok = x > floor
    dk = jnp.where(ok, sand.n_exp * k_p / jnp.where(ok, f_star, 1.0), 0.0)
    return k_p, dk


SHEAR_ROUNDOFF = 64.0  # ulps of the force: a shear force below is round-off


def shear_is_real(f_n, T):
    """Whether a shear force T (or its increment) beside the normal force f_n is more
    than round-off."""
    return T > SHEAR_ROUNDOFF * jnp.finfo(T.dtype).eps * (abs_value(f_n) + T)


def shear_force(f_n, f_t):
    """T = |f_t| (eq. 5) and its direction t, with round-off taken as zero.

    Under an isotropic stress f_t is exactly zero in exact arithmetic but round-off
    (|f_t| ~ 1e-7 f_n in float32) would give it a direction, and the contact would
    slide; a shear force below a few ulps of the force is treated as none."""
    T = safe_norm(f_t)
    real = shear_is_real(f_n, T)
    return jnp.where(real, T, 0.0), jnp.where(real[..., None], safe_unit(f_t), 0.0)


def tangent(
    n,
    f,
    state: ContactState,
    tan_p,
    sand: SandParams,
    grout: GroutParams | None,
    flow_at_yield: bool = False,
):
    """Linearised response of one contact with normal ``n`` (d,) carrying force ``f`` (d,).

    ``grout`` is None for clean sand: no bond arithmetic at all.

    ``flow_at_yield``: the dilatancy of the flow direction (eq. 4) is taken at the
    stress ratio where the contact slides, max(T / f^_n, kappa), rather than at its
    present ratio. The two are the same on the yield surface (T / f^_n = kappa); a
    contact inside it, which an explicit step takes to the surface part-way through,
    slides with the dilatancy of the surface, not that of its start (after a reversal
    the start's low ratio would give it far too much contraction).
    """
    f_n = jnp.sum(n * f)
    f_t = f - f_n * n
    T, t = shear_force(f_n, f_t)

    if grout is None:
        f_ad = jnp.zeros_like(f_n)
        f_star = f_n
    else:
        f_ad = adhesive_force(state.rho_max, grout)
        f_star = f_n + grout.xi * f_ad
    f_hat = f_n + f_ad
    k_n, k_t = stiffness(f_star, sand)

    k_p, dkp_df = plastic_stiffness(f_star, sand)  # d f_n* / d f_n = 1
    kappa, k_slip, k_fhat, k_tan, k_kp = hardening(state.slip, f_hat, tan_p, k_p)
    yield_f = T - f_hat * kappa
    ratio = jnp.where(f_hat > 0, T / jnp.where(f_hat > 0, f_hat, 1.0), 0.0)
    if flow_at_yield:
        ratio = jnp.maximum(ratio, kappa)
    dil = jnp.tan(sand.phi_0) - ratio  # d(delta_n^p)/dDp, eq. 4, compression positive
    m = t + dil * n
    mu = kappa + f_hat * (k_fhat + k_kp * dkp_df)  # d(f^_n kappa)/d f_n, k_p(f_n*) included
    g = t - mu * n
    H = f_hat * k_slip
    h_min = H_FLOOR * k_p
    floored = abs_value(H) < h_min
    H = jnp.where(floored, jnp.where(H < 0, -h_min, h_min), H)
    c_tau = -f_hat * k_tan
    return Tangent(1.0 / k_n, 1.0 / k_t, m, g, c_tau, H, yield_f, f_hat, f_ad, T <= 0.0, floored)


def compliance(n, c_n, c_t):
    """The elastic compliance matrix Ce = c_n n n^T + c_t (I - n n^T) (d, d) of a contact
    with normal ``n`` (d,)."""
    nn = jnp.outer(n, n)
    return c_n * nn + c_t * (jnp.eye(n.shape[-1], dtype=n.dtype) - nn)


def elastic_displacement(n, c_n, c_t, df):
    """Ce df without the matrix: c_t df + (c_n - c_t) (n . df) n (contact space, (..., d))."""
    df_n = jnp.sum(n * df, axis=-1, keepdims=True)
    return c_t[..., None] * df + (c_n - c_t)[..., None] * df_n * n


def slip_for_ratio(ratio, f_hat, tan_p, k_p):
    """Inverse of eq. 7: the Dp at which kappa equals ``ratio`` (< tan phi_p), for the
    contact's current sliding stiffness ``k_p`` (:func:`plastic_stiffness`).

    Used to start a test from an anisotropic stress state on the yield surface."""
    a = abs_value(f_hat) * tan_p
    gap = jnp.maximum(tan_p - ratio, 1e-12 * tan_p)
    return jnp.maximum(a * ratio / (k_p * gap), 0.0)
