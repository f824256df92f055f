"""The contact law of one orientation (micromech/contact.py, MODEL.md section 4).

Forces in N, displacements in mm, compression positive. Derivatives are checked against
jax.grad and central finite differences in float64 (tests/conftest.py).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import contact as cl
from micromech.params import FONTAINEBLEAU, INTRA_J, GroutParams

SAND = FONTAINEBLEAU
GROUT = INTRA_J["intra-j-0.175"]


def kappa_formula(slip, f_hat, tan_p, k_p):
    """Eq. 7 written out: k_p tan(phi_p) Dp / (|f^_n| tan(phi_p) + k_p Dp)."""
    return k_p * tan_p * slip / (abs(f_hat) * tan_p + k_p * slip)


def k_p_formula(f_star, sand):
    """Our decision for eq. 7's sliding stiffness: k_p0 (f_n* / (G_g l^2))^n."""
    return sand.k_p0 * (f_star / (sand.g_grain * sand.d50**2)) ** sand.n_exp


def central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


# ---------------------------------------------------------------------- hardening, eq. 7

HARDENING_POINTS = [
    (1e-6, 0.01, 0.65, 10.0),
    (1e-4, 0.02, 0.80, 10.0),
    (3e-3, 0.005, 0.55, 10.0),
    (2e-2, 0.04, 0.70, 1e3),
    (1e-5, -0.01, 0.65, 10.0),  # a negative cohesive force enters through |f^_n|
]


@pytest.mark.parametrize("slip,f_hat,tan_p,k_p0", HARDENING_POINTS)
def test_hardening_value_and_partials(slip, f_hat, tan_p, k_p0):
    kappa, d_slip, d_fhat, d_tan, d_kp = cl.hardening(slip, f_hat, tan_p, k_p0)
    assert float(kappa) == pytest.approx(kappa_formula(slip, f_hat, tan_p, k_p0), rel=1e-14)

    def kap(s, a, t, k):  # a = |f^_n|
        return cl.hardening(s, a, t, k)[0]

    a = abs(f_hat)
    g = jax.grad(kap, argnums=(0, 1, 2, 3))(slip, a, tan_p, k_p0)
    assert float(d_slip) == pytest.approx(float(g[0]), rel=1e-12)
    assert float(d_fhat) == pytest.approx(float(g[1]), rel=1e-12)
    assert float(d_tan) == pytest.approx(float(g[2]), rel=1e-12)
    assert float(d_kp) == pytest.approx(float(g[3]), rel=1e-12)
    # and against finite differences of the written-out formula
    fd_s = central(lambda s: kappa_formula(s, a, tan_p, k_p0), slip, 1e-6 * slip)
    fd_a = central(lambda x: kappa_formula(slip, x, tan_p, k_p0), a, 1e-6 * a)
    fd_t = central(lambda t: kappa_formula(slip, a, t, k_p0), tan_p, 1e-6 * tan_p)
    assert float(d_slip) == pytest.approx(fd_s, rel=1e-7)
    assert float(d_fhat) == pytest.approx(fd_a, rel=1e-7)
    assert float(d_tan) == pytest.approx(fd_t, rel=1e-7)
    fd_k = central(lambda k: kappa_formula(slip, a, tan_p, k), k_p0, 1e-6 * k_p0)
    assert float(d_kp) == pytest.approx(fd_k, rel=1e-7)


def test_hardening_starts_at_zero_with_slope_k_p0_over_force():
    for f_hat in (0.003, 0.02):
        kappa, d_slip, d_fhat, d_tan, d_kp = cl.hardening(0.0, f_hat, 0.65, 10.0)
        assert float(kappa) == 0.0
        assert float(d_slip) == pytest.approx(10.0 / f_hat, rel=1e-14)
        assert float(d_fhat) == 0.0 and float(d_tan) == 0.0 and float(d_kp) == 0.0
    # Dp = 0 and f^_n = 0 together: kappa = 0 and everything finite
    out = cl.hardening(0.0, 0.0, 0.65, 10.0)
    assert all(np.isfinite(float(v)) for v in out)
    assert float(out[0]) == 0.0


def test_hardening_saturates_at_tan_phi_p():
    tan_p, f_hat, k_p0 = 0.7, 0.01, 10.0
    slips = np.logspace(-7, 6, 60)
    kap = np.array([float(cl.hardening(s, f_hat, tan_p, k_p0)[0]) for s in slips])
    assert np.all(np.diff(kap) > 0)  # rises monotonically
    assert np.all(kap < tan_p)  # never reaches
    assert kap[-1] == pytest.approx(tan_p, rel=1e-8)  # kappa -> tan(phi_p)
    # half of the limit at Dp = |f^_n| tan(phi_p) / k_p0
    half = f_hat * tan_p / k_p0
    assert float(cl.hardening(half, f_hat, tan_p, k_p0)[0]) == pytest.approx(tan_p / 2, rel=1e-14)


@pytest.mark.parametrize(
    "f_hat,tan_p,k_p0", [(0.01, 0.65, 10.0), (0.2, 0.9, 50.0), (1e-4, 0.5, 1e4)]
)
def test_slip_for_ratio_inverts_kappa(f_hat, tan_p, k_p0):
    for ratio in np.linspace(0.0, 0.999, 23) * tan_p:
        slip = cl.slip_for_ratio(ratio, f_hat, tan_p, k_p0)
        assert float(slip) >= 0
        kappa = cl.hardening(slip, f_hat, tan_p, k_p0)[0]
        assert float(kappa) == pytest.approx(ratio, rel=1e-12, abs=1e-15)
    # at and beyond the limit the answer stays finite (the gap is clamped)
    for ratio in (tan_p, 2 * tan_p):
        assert np.isfinite(float(cl.slip_for_ratio(ratio, f_hat, tan_p, k_p0)))


# ---------------------------------------------------------------------- adhesion, eq. 16


def test_adhesive_force_constant_then_exponential_decay():
    fad0, db, eta = GROUT.fad0, GROUT.delta_b, GROUT.eta_b
    for rho in (0.0, 0.3 * db, db):
        assert float(cl.adhesive_force(rho, GROUT)) == fad0
    for k in (0.1, 1.0, 2.5, 10.0):
        got = float(cl.adhesive_force(db + k * eta, GROUT))
        assert got == pytest.approx(fad0 * math.exp(-k), rel=1e-13)
    # decay length eta_b: d ln f_ad / d rho = -1 / eta_b beyond the onset, 0 before it
    dlog = jax.grad(lambda r: jnp.log(cl.adhesive_force(r, GROUT)))
    assert float(dlog(db + 0.5 * eta)) == pytest.approx(-1.0 / eta, rel=1e-12)
    assert float(dlog(0.5 * db)) == 0.0
    # continuous at the onset
    assert float(cl.adhesive_force(db * (1 + 1e-12), GROUT)) == pytest.approx(fad0, rel=1e-9)


def test_equivalent_displacement():
    n = jnp.array([1.0, 0.0, 0.0])
    # compression (delta_n > 0) does not count, opening does with weight beta
    assert float(cl.equivalent_displacement(n, jnp.array([1e-3, 0, 0]), 0.0, GROUT)) == 0.0
    rho = cl.equivalent_displacement(n, jnp.array([-1e-4, 0, 0]), 3e-4, GROUT)
    assert float(rho) == pytest.approx(math.hypot(GROUT.beta * 1e-4, 3e-4), rel=1e-14)
    # gradient finite at rho = 0
    g = jax.grad(lambda d: cl.equivalent_displacement(n, d, 0.0, GROUT))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))


# ---------------------------------------------------------------------- stiffness, eq. 14


def test_stiffness_power_law():
    scale = SAND.g_grain * SAND.d50**2
    for f in (1e-4, 3e-3, 0.05, 1.0):
        k_n, k_t = cl.stiffness(f, SAND)
        assert float(k_n) == pytest.approx(SAND.k_n0 * (f / scale) ** SAND.n_exp, rel=1e-13)
        assert float(k_t) == pytest.approx(SAND.k_t0 * (f / scale) ** SAND.n_exp, rel=1e-13)
        dk = jax.grad(lambda x: cl.stiffness(x, SAND)[0])(f)
        assert float(dk) == pytest.approx(SAND.n_exp * float(k_n) / f, rel=1e-12)


def test_stiffness_floor_keeps_values_and_gradients_finite():
    scale = SAND.g_grain * SAND.d50**2
    k_floor = SAND.k_n0 * (cl.F_STAR_FLOOR / scale) ** SAND.n_exp
    for f in (0.0, -1e-12, -0.5):
        k_n, k_t = cl.stiffness(f, SAND)
        assert float(k_n) == pytest.approx(k_floor, rel=1e-13)
        assert float(k_t) == pytest.approx(k_floor * SAND.k_t0 / SAND.k_n0, rel=1e-13)
        g = jax.grad(lambda x: cl.stiffness(x, SAND)[0])(f)
        assert float(g) == 0.0
        # and the gradient with respect to every sand constant is finite
        gs = jax.grad(lambda s, x=f: cl.stiffness(x, s)[0] + cl.stiffness(x, s)[1])(SAND)
        assert all(np.isfinite(float(v)) for v in gs)


# ------------------------------------------------- plastic sliding stiffness (decision)


def test_plastic_stiffness_scales_like_the_elastic_ones():
    for f in (1e-4, 3e-3, 0.05, 1.0):
        k_p, dk = cl.plastic_stiffness(f, SAND)
        assert float(k_p) == pytest.approx(k_p_formula(f, SAND), rel=1e-13)
        # k_p / k_t = k_p0 / k_t0 at every force: one stiffness force for all three
        assert float(k_p / cl.stiffness(f, SAND)[1]) == pytest.approx(
            SAND.k_p0 / SAND.k_t0, rel=1e-13
        )
        assert float(dk) == pytest.approx(
            float(jax.grad(lambda x: cl.plastic_stiffness(x, SAND)[0])(f)), rel=1e-12
        )
        fd = central(lambda x: k_p_formula(x, SAND), f, 1e-6 * f)
        assert float(dk) == pytest.approx(fd, rel=1e-8)
    # the slip that mobilises half of tan(phi_p), |f| tan / k_p, grows as f^(1 - n)
    half = [0.7 * f / float(cl.plastic_stiffness(f, SAND)[0]) for f in (0.002, 0.008)]
    assert half[1] / half[0] == pytest.approx(4.0 ** (1 - SAND.n_exp), rel=1e-12)


def test_plastic_stiffness_floor_keeps_values_and_gradients_finite():
    k_floor = SAND.k_p0 * (cl.F_STAR_FLOOR / (SAND.g_grain * SAND.d50**2)) ** SAND.n_exp
    for f in (0.0, -1e-12, -0.5):
        k_p, dk = cl.plastic_stiffness(f, SAND)
        assert float(k_p) == pytest.approx(k_floor, rel=1e-13) and float(dk) == 0.0
        g = jax.grad(lambda x: cl.plastic_stiffness(x, SAND)[0])(f)
        assert float(g) == 0.0
        gs = jax.grad(lambda s, x=f: sum(cl.plastic_stiffness(x, s)))(SAND)
        assert all(np.isfinite(float(v)) for v in gs)


# ---------------------------------------------------------------------- tangent


def _state(d, slip, grout=None, disp=None, path_t=0.0, rho_max=0.0):
    if grout is None:
        return cl.ContactState(jnp.asarray(slip))
    disp = jnp.zeros(d) if disp is None else jnp.asarray(disp)
    return cl.ContactState(jnp.asarray(slip), disp, jnp.asarray(path_t), jnp.asarray(rho_max))


def _yield(n, f, slip, tan_p, sand, f_ad, xi):
    """F = T - f^_n kappa written independently of contact.tangent, with
    k_p = k_p0 (f_n*/(G_g l^2))^n and f_n* = f_n + xi f_ad."""
    f_n = jnp.dot(n, f)
    T = jnp.linalg.norm(f - f_n * n)
    f_hat = f_n + f_ad
    k_p = k_p_formula(f_n + xi * f_ad, sand)
    return T - f_hat * kappa_formula(slip, f_hat, tan_p, k_p)


# jitted once per signature (eager evaluation compiles every primitive separately)
_tangent = jax.jit(cl.tangent)
_grad_yield = jax.jit(jax.grad(_yield, argnums=(1, 2, 3)))

N3 = jnp.array([0.48, 0.6, 0.64])  # unit normal
T3 = jnp.array([0.8, -0.64 * 0.75, 0.0])
T3 = T3 - jnp.dot(T3, N3) * N3
T3 = T3 / jnp.linalg.norm(T3)


@pytest.mark.parametrize(
    "grout,rho_max", [(None, 0.0), (GROUT, 0.0), (GROUT, 5e-4)], ids=["clean", "bonded", "damaged"]
)
def test_tangent_pieces_match_the_yield_function(grout, rho_max):
    f = 0.02 * N3 + 0.006 * T3
    slip, tan_p = 2e-4, 0.72
    state = _state(3, slip, grout, disp=[1e-4, -2e-4, 5e-5], path_t=3e-4, rho_max=rho_max)
    tg = _tangent(N3, f, state, tan_p, SAND, grout)
    f_ad = 0.0 if grout is None else float(cl.adhesive_force(rho_max, grout))
    assert float(tg.f_ad) == pytest.approx(f_ad, rel=1e-14, abs=0)
    assert float(tg.f_hat) == pytest.approx(0.02 + f_ad, rel=1e-14)
    # elastic compliance with the stiffness force f_n* = f_n + xi f_ad (eq. 15)
    xi = 0.0 if grout is None else grout.xi
    k_n, k_t = cl.stiffness(0.02 + xi * f_ad, SAND)
    nn = np.outer(N3, N3)
    Ce = nn / float(k_n) + (np.eye(3) - nn) / float(k_t)
    np.testing.assert_allclose(np.asarray(cl.compliance(N3, tg.c_n, tg.c_t)), Ce, rtol=1e-13)
    df = jnp.asarray([0.3, -0.2, 0.5])
    np.testing.assert_allclose(
        np.asarray(cl.elastic_displacement(N3, tg.c_n, tg.c_t, df)), Ce @ np.asarray(df), rtol=1e-13
    )
    # F, its gradient g along df, c_tau = dF/dtan_p and H = -dF/dDp (f_ad held: damage
    # is explicit within a step)
    F = _yield(N3, f, slip, tan_p, SAND, f_ad, xi)
    assert float(tg.yield_f) == pytest.approx(float(F), rel=1e-12)
    g, dF_dslip, c_tau = _grad_yield(N3, f, slip, tan_p, SAND, f_ad, xi)
    np.testing.assert_allclose(np.asarray(tg.g), np.asarray(g), rtol=1e-11, atol=1e-14)
    assert float(tg.c_tau) == pytest.approx(float(c_tau), rel=1e-11)
    assert float(tg.H) == pytest.approx(-float(dF_dslip), rel=1e-11)
    # flow rule: sliding along t, dilatancy tan(phi_0) - T / f^_n (compression positive)
    T = 0.006
    np.testing.assert_allclose(float(jnp.dot(tg.m, T3)), 1.0, rtol=1e-12)
    assert float(jnp.dot(tg.m, N3)) == pytest.approx(
        math.tan(SAND.phi_0) - T / float(tg.f_hat), rel=1e-12
    )


def _all_outputs_sum(n, f, slip, tan_p, sand, grout, disp, path_t, rho_max):
    state = _state(n.shape[0], slip, grout, disp, path_t, rho_max)
    tg = cl.tangent(n, f, state, tan_p, sand, grout)
    return sum(jnp.sum(jnp.asarray(x)) for x in tg)


# force, slip, tan(phi_p), sand constants, grout constants, bond state (one compile per
# contact dimension and clean/grouted)
_grad_all = jax.jit(jax.grad(_all_outputs_sum, argnums=(1, 2, 3, 4, 5, 6, 7, 8)))

TANGENT_CASES = {
    # name: (normal, force, slip)
    "T=0, Dp=0": (N3, 0.02 * N3, 0.0),
    "T=0, Dp>0": (N3, 0.02 * N3, 1e-4),
    "T>0": (N3, 0.02 * N3 + 0.01 * T3, 1e-4),
    "f_n tiny": (N3, 1e-14 * N3 + 1e-15 * T3, 1e-4),
    "f_n=0": (N3, 0.0 * N3, 0.0),
    "meridian T=0": (jnp.array([0.6, 0.8]), 0.02 * jnp.array([0.6, 0.8]), 0.0),
    "meridian T>0": (jnp.array([0.6, 0.8]), jnp.array([0.02, 0.001]), 3e-4),
}


@pytest.mark.parametrize("case", list(TANGENT_CASES))
@pytest.mark.parametrize("grouted", [False, True])
def test_tangent_values_and_gradients_finite(case, grouted):
    n, f, slip = TANGENT_CASES[case]
    d = n.shape[0]
    grout = GROUT if grouted else None
    disp = jnp.zeros(d)
    args = (n, f, jnp.asarray(slip), jnp.asarray(0.7), SAND, grout, disp, 0.0, 0.0)
    tg = _tangent(n, f, _state(d, slip, grout, disp), 0.7, SAND, grout)
    for name, value in tg._asdict().items():
        assert np.all(np.isfinite(np.asarray(value))), name
    grads = _grad_all(*args)
    leaves = jax.tree_util.tree_leaves(grads)
    assert len(leaves) == 3 + len(SAND) + (len(GROUT) + 3 if grouted else 3)
    for leaf in leaves:
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_tangent_grouted_cohesive_force_tiny_and_bonds_broken():
    # f_n = -f_ad + 1e-15: the cohesive force f^_n is tiny but positive
    grout = GROUT
    f = (-grout.fad0 + 1e-15) * N3 + 1e-16 * T3
    state = _state(3, 1e-5, grout, jnp.zeros(3))
    tg = _tangent(N3, f, state, 0.7, SAND, grout)
    assert 0 < float(tg.f_hat) < 1e-14
    assert all(np.all(np.isfinite(np.asarray(v))) for v in tg)
    args = (N3, f, jnp.asarray(1e-5), jnp.asarray(0.7), SAND, grout, jnp.zeros(3), 0.0, 0.0)
    for leaf in jax.tree_util.tree_leaves(_grad_all(*args)):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # bonds fully damaged (rho_max far beyond delta_b): f_ad underflows to 0, finite
    f = 0.01 * N3 + 0.002 * T3
    args = (N3, f, jnp.asarray(1e-4), jnp.asarray(0.7), SAND, grout, jnp.zeros(3), 0.0, 10.0)
    tg = _tangent(N3, f, _state(3, 1e-4, grout, rho_max=10.0), 0.7, SAND, grout)
    assert float(tg.f_ad) == 0.0
    for leaf in jax.tree_util.tree_leaves(_grad_all(*args)):
        assert np.all(np.isfinite(np.asarray(leaf)))


def test_plastic_modulus_positive_and_floored():
    # at saturation (huge slip) d kappa / d Dp -> 0: H is held at H_FLOOR k_p, not 0
    tg = _tangent(N3, 0.02 * N3 + 0.01 * T3, _state(3, 1e12), 0.7, SAND, None)
    k_p = float(cl.plastic_stiffness(0.02, SAND)[0])
    assert float(tg.H) == pytest.approx(cl.H_FLOOR * k_p, rel=1e-12)
    for slip in (0.0, 1e-6, 1e-3):
        tg = _tangent(N3, 0.02 * N3 + 0.01 * T3, _state(3, slip), 0.7, SAND, None)
        assert float(tg.H) > 0


def test_material_presets_feed_the_contact_law():
    mat = mm.material("fontainebleau", "intra-j-0.23")
    assert isinstance(mat.grout, GroutParams)
    assert mat.grout.fad0 == pytest.approx(0.015)
    assert mat.sand.phi_mu == pytest.approx(math.radians(33.0))


def test_flow_at_yield_takes_the_dilatancy_of_the_surface():
    """flow_at_yield: a contact inside its yield surface slides (when a step takes it
    there) with the dilatancy tan(phi_0) - kappa of the surface; on the surface it is
    the same flow direction, and nothing else of the tangent changes."""
    slip, tan_p = 2e-4, 0.72
    state = _state(3, slip)
    k_p = k_p_formula(0.02, SAND)
    kappa = float(kappa_formula(slip, 0.02, tan_p, k_p))
    inside = 0.02 * N3 + 0.2 * kappa * 0.02 * T3  # T / f_n = kappa / 5
    at = _tangent(N3, inside, state, tan_p, SAND, None)
    ay = jax.jit(lambda *a: cl.tangent(*a, flow_at_yield=True))(
        N3, inside, state, tan_p, SAND, None
    )
    tan0 = math.tan(SAND.phi_0)
    assert float(jnp.dot(at.m, N3)) == pytest.approx(tan0 - 0.2 * kappa, rel=1e-12)
    assert float(jnp.dot(ay.m, N3)) == pytest.approx(tan0 - kappa, rel=1e-12)
    for name in ("c_n", "c_t", "g", "c_tau", "H", "yield_f", "f_hat"):
        np.testing.assert_array_equal(getattr(at, name), getattr(ay, name))
    # on the surface (T = f_n kappa) both flow directions agree to rounding
    on = 0.02 * N3 + kappa * 0.02 * T3
    a, b = (
        _tangent(N3, on, state, tan_p, SAND, None),
        cl.tangent(N3, on, state, tan_p, SAND, None, flow_at_yield=True),
    )
    np.testing.assert_allclose(a.m, b.m, rtol=1e-12, atol=1e-15)
