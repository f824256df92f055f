"""Contacts to continuum (micromech/homogenisation.py, MODEL.md sections 5 and 7).

Energy identity, the reduced (Voigt, axisymmetric) kinematics, the elastic closed forms
of an isotropic packing and the isotropy/objectivity of the orientation rules.

Closed forms for an isotropic state (all contacts carry f_n = 3 p / (N_V l), T = 0):
the elastic compliance is C = 9 / (N_V l^2) sum_a w n (x) Ce (x) n with
Ce = n n / k_n + (I - n n) / k_t, so with the sphere means <n1^4> = 1/5,
<n1^2 n3^2> = 1/15, <n1^2> = 1/3:

    C1111 = 9 / (N_V l^2) [(1/k_n - 1/k_t) / 5 + 1 / (3 k_t)]
    C1313 = 9 / (N_V l^2) [(1/k_n - 1/k_t) / 15 + 1 / (6 k_t)]
    C_iijj = 9 / (N_V l^2 k_n)            (bulk compliance, 1 / K)

and G = 1 / (4 C1313), E = 1 / C1111.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import contact as cl
from micromech import integrator as itg
from micromech import scenes
from micromech.homogenisation import (
    AXISYM,
    VOIGT,
    from_tensor,
    shear_compliance_1313,
    strain_matrix,
    to_tensor,
    traction_matrix,
)
from micromech.orientations import get_rule
from micromech.packing import contact_density, dlog_density_dvol
from micromech.scenes import MONOTONIC_GRADING, Row, Scene, Segment

CLEAN = mm.material()
GROUTED = mm.material("fontainebleau", "intra-j-0.175")
STEPS = 200  # the session-1 drained-triaxial default; every run here uses it explicitly


def elastic_constants(mat, e0, p_mpa, bonded=False):
    """(N_V, l, k_n, k_t) of an isotropic state at mean stress p (MPa)."""
    sand = mat.sand
    l = sand.d50
    N_V = float(contact_density(e0, l))
    f_n = 3.0 * p_mpa / (N_V * l)
    f_star = f_n + (mat.grout.xi * mat.grout.fad0 if bonded else 0.0)
    k_n, k_t = (float(k) for k in cl.stiffness(f_star, sand))
    return N_V, l, k_n, k_t


def c1313(N_V, l, k_n, k_t):
    return 9.0 / (N_V * l**2) * ((1 / k_n - 1 / k_t) / 15 + 1 / (6 * k_t))


def c1111(N_V, l, k_n, k_t):
    return 9.0 / (N_V * l**2) * ((1 / k_n - 1 / k_t) / 5 + 1 / (3 * k_t))


def c1122(N_V, l, k_n, k_t):
    return 9.0 / (N_V * l**2) * (1 / k_n - 1 / k_t) / 15


def axis3_triaxial(p0_kpa, axial_strain_pct, steps):
    """Drained triaxial compression along axis 3, written in Voigt rows."""
    rows = (
        Row("sig_11", 0.0),
        Row("sig_22", 0.0),
        Row("eps_33", axial_strain_pct / 100, True),
        Row("sig_23", 0.0),
        Row("sig_13", 0.0),
        Row("sig_12", 0.0),
    )
    s0 = (p0_kpa / 1000,) * 3 + (0.0, 0.0, 0.0)
    return Scene("drained-triaxial-axis-3", False, s0, (Segment(rows, steps, MONOTONIC_GRADING),))


# ---------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("rule_name", ["bazant-oh-74", "axisym-12", "gauss-4x8"])
def test_energy_identity_to_round_off(rule_name):
    """sigma : d eps = N_V sum_a w_a f_a . d delta_a for random sigma and d delta."""
    rule = get_rule(rule_name)
    kin = AXISYM if rule.axisymmetric else VOIGT
    geo = itg.geometry(rule, kin, jnp.float64)
    T, S, w = np.asarray(geo.T), np.asarray(geo.S), np.asarray(geo.weights)
    rng = np.random.default_rng(7)
    l = 0.21
    for trial in range(5):
        N_V = float(rng.uniform(50.0, 500.0))
        sigma = rng.normal(size=kin.k)
        ddelta = rng.normal(size=(len(w), kin.d)) * 1e-4
        f = 3.0 / (N_V * l) * np.einsum("adk,k->ad", T, sigma)  # static hypothesis
        deps = (3.0 / l) * np.einsum("a,akd,ad->k", w, S, ddelta)  # kinematics
        work_stress = np.sum(np.asarray(kin.W) * sigma * deps)
        work_contacts = N_V * np.sum(w * np.einsum("ad,ad->a", f, ddelta))
        scale = N_V * np.sum(w * np.abs(np.einsum("ad,ad->a", f, ddelta)))
        assert abs(work_stress - work_contacts) <= 1e-14 * scale, trial


def test_voigt_matrices_are_the_tensor_operations():
    rng = np.random.default_rng(3)
    for _ in range(5):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        sigma = rng.normal(size=6)
        dd = rng.normal(size=3)
        st = np.asarray(to_tensor(sigma, VOIGT))
        np.testing.assert_allclose(
            np.asarray(traction_matrix(n, VOIGT)) @ sigma, st @ n, atol=1e-14
        )
        sym = 0.5 * (np.outer(n, dd) + np.outer(dd, n))
        np.testing.assert_allclose(
            np.asarray(strain_matrix(n, VOIGT)) @ dd, np.asarray(from_tensor(sym)), atol=1e-14
        )
        eps = rng.normal(size=6)
        et = np.asarray(to_tensor(eps, VOIGT))
        assert np.sum(np.asarray(VOIGT.W) * sigma * eps) == pytest.approx(
            np.sum(st * et), rel=1e-13
        )


def test_axisym_matrices_are_azimuthal_averages():
    """A meridian contact (c, s) stands for the ring n = (c, s cos phi, s sin phi)."""
    phi = (np.arange(64) + 0.5) * 2 * math.pi / 64
    rng = np.random.default_rng(5)
    for theta in (0.2, 0.9, 1.4):
        c, s = math.cos(theta), math.sin(theta)
        sa, sr = rng.normal(size=2)
        da, dr = rng.normal(size=2)
        n3 = np.stack([np.full_like(phi, c), s * np.cos(phi), s * np.sin(phi)], axis=1)
        dd3 = np.stack([np.full_like(phi, da), dr * np.cos(phi), dr * np.sin(phi)], axis=1)
        sym = 0.5 * (n3[:, :, None] * dd3[:, None, :] + dd3[:, :, None] * n3[:, None, :])
        mean = sym.mean(axis=0)
        got = np.asarray(strain_matrix(jnp.array([c, s]), AXISYM)) @ np.array([da, dr])
        assert got[0] == pytest.approx(mean[0, 0], rel=1e-13)
        assert got[1] == pytest.approx(mean[1, 1], rel=1e-13)
        assert got[1] == pytest.approx(mean[2, 2], rel=1e-13)
        tr = np.asarray(traction_matrix(jnp.array([c, s]), AXISYM)) @ np.array([sa, sr])
        np.testing.assert_allclose(tr, [sa * c, sr * s], rtol=1e-14)
        # the bender-element compliance contribution, averaged in closed form
        k_n, k_t = 30.0, 14.0
        c3 = np.mean([float(shear_compliance_1313(jnp.asarray(v), k_n, k_t, VOIGT)) for v in n3])
        ca = float(shear_compliance_1313(jnp.array([c, s]), k_n, k_t, AXISYM))
        assert ca == pytest.approx(c3, rel=1e-13)


# ---------------------------------------------------------------------- closed forms


@pytest.mark.parametrize("p0_kpa,e0", [(50.0, 0.55), (100.0, 0.547), (300.0, 0.7), (800.0, 0.86)])
def test_bender_G_closed_form_axisym(p0_kpa, e0):
    res = mm.simulate(scenes.drained_triaxial(p0_kpa, 20.0), CLEAN, e0)
    G_model = res["G_MPa"][0]
    G_closed = 1.0 / (4.0 * c1313(*elastic_constants(CLEAN, e0, p0_kpa / 1000)))
    assert G_model == pytest.approx(G_closed, rel=1e-10)


@pytest.mark.parametrize("p0_kpa,e0", [(100.0, 0.547), (400.0, 0.8)])
def test_bender_G_closed_form_bazant_oh_74(p0_kpa, e0):
    # degree 11 integrates the quartic n1^2 n3^2 exactly
    res = mm.simulate(
        scenes.isotropic(p0_kpa, 2 * p0_kpa, steps=STEPS), CLEAN, e0, rule="bazant-oh-74"
    )
    G_closed = 1.0 / (4.0 * c1313(*elastic_constants(CLEAN, e0, p0_kpa / 1000)))
    assert res["G_MPa"][0] == pytest.approx(G_closed, rel=1e-10)


def test_bender_G_closed_form_grouted():
    # bonds intact at the start: stiffness force f_n* = f_n + xi f_ad0 (eq. 15)
    e0 = mm.void_ratio_from_density_index(0.95)
    for p0_kpa in (100.0, 800.0):
        res = mm.simulate(scenes.drained_triaxial(p0_kpa, 20.0), GROUTED, e0)
        consts = elastic_constants(GROUTED, e0, p0_kpa / 1000, bonded=True)
        assert res["G_MPa"][0] == pytest.approx(1.0 / (4.0 * c1313(*consts)), rel=1e-10)
        clean = 1.0 / (4.0 * c1313(*elastic_constants(GROUTED, e0, p0_kpa / 1000)))
        assert res["G_MPa"][0] > 1.2 * clean  # grouting stiffens


@pytest.mark.parametrize("p0_kpa,e0", [(100.0, 0.547), (400.0, 0.75)])
def test_bulk_modulus_small_isotropic_increment(p0_kpa, e0):
    dp_kpa = 1e-5 * p0_kpa
    res = mm.simulate(scenes.isotropic(p0_kpa, p0_kpa + dp_kpa, steps=STEPS), CLEAN, e0)
    assert res.status == 0
    deps_v = res["eps_vol_pct"][-1] / 100
    p, dp = p0_kpa / 1000, dp_kpa / 1000
    N_V, l, k_n, _ = elastic_constants(CLEAN, e0, p)
    B = 9.0 / (N_V * l**2 * k_n)  # bulk compliance C_iijj (1/MPa)
    # elastic: nothing slides under isotropic stress
    assert np.all(res["w_plastic_kPa"] == 0.0)
    # leading order d eps_v = 9 dp / (N_V l^2 k_n); the model also lets N_V follow the void
    # ratio (contact forces drop as the packing densifies): d eps_v = B dp / (1 + gamma p B)
    gamma = float(dlog_density_dvol(e0))
    exact = B * dp / (1.0 + gamma * p * B)
    assert deps_v == pytest.approx(exact, rel=2e-5)  # the increment's own nonlinearity
    assert deps_v == pytest.approx(B * dp, rel=2 * gamma * p * B)
    assert abs(deps_v / (B * dp) - 1) > 0.2 * gamma * p * B  # the N_V(e) term is there


@pytest.mark.parametrize("p0_kpa,e0", [(100.0, 0.6), (300.0, 0.8)])
def test_young_modulus_without_plastic_sliding(p0_kpa, e0):
    mat = mm.material(k_p0=1e15)  # sliding stiffness so high that the response is elastic
    res = mm.simulate(scenes.drained_triaxial(p0_kpa, 1e-3, steps=100), mat, e0)
    q = res["q_kPa"] / 1000
    ea = res["eps_axial_pct"] / 100
    p = p0_kpa / 1000
    consts = elastic_constants(mat, e0, p)
    C11, C12 = c1111(*consts), c1122(*consts)
    N_V, l, k_n, _ = consts
    B = 9.0 / (N_V * l**2 * k_n)
    assert C11 + 2 * C12 == pytest.approx(B / 3, rel=1e-13)  # consistent compliances
    gamma = float(dlog_density_dvol(e0))
    E_closed = 1.0 / C11
    # with the N_V(e) term: d eps_a = C1111 dq - gamma p (B/3)^2 dq / (1 + gamma p B)
    E_exact = 1.0 / (C11 - gamma * p * (B / 3) ** 2 / (1 + gamma * p * B))
    # the first step (axial strain 2.5e-10); the next ones drift by the nonlinearity of
    # the stiffness (k ~ f^n), about 1e-6 by step 5
    assert q[1] / ea[1] == pytest.approx(E_exact, rel=1e-6)
    tangent = q[1:6] / ea[1:6]
    np.testing.assert_allclose(tangent, E_exact, rtol=1e-5)
    np.testing.assert_allclose(tangent, E_closed, rtol=2 * gamma * p * B)
    assert abs(q[1] / ea[1] / E_closed - 1) > 0.2 * gamma * p * B  # the N_V(e) term
    assert np.max(res["w_plastic_kPa"]) < 1e-9 * np.max(res["q_kPa"])


# ---------------------------------------------------------------------- isotropy, objectivity


def test_isotropic_loading_bazant_oh_74_stays_isotropic():
    res = mm.simulate(scenes.isotropic(100.0, 400.0, steps=STEPS), CLEAN, 0.6, rule="bazant-oh-74")
    e11, e22, e33 = (res[f"eps_{c}_pct"] for c in ("11", "22", "33"))
    assert e11[-1] > 0.01
    np.testing.assert_allclose(e22, e11, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(e33, e11, rtol=1e-12, atol=1e-16)
    for c in ("23", "13", "12"):
        assert np.max(np.abs(res[f"eps_{c}_pct"])) < 1e-12 * e11[-1]


# gauss_product once kept a quarter sphere (eps_23 = 0.041 % beside eps_11 = 0.064 % here).
def test_isotropic_loading_gauss_8x16_stays_isotropic():
    res = mm.simulate(scenes.isotropic(100.0, 400.0, steps=STEPS), CLEAN, 0.6, rule="gauss-8x16")
    e11, e22, e33 = (res[f"eps_{c}_pct"] for c in ("11", "22", "33"))
    assert e11[-1] > 0.01
    np.testing.assert_allclose(e22, e11, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(e33, e11, rtol=1e-12, atol=1e-16)
    for c in ("23", "13", "12"):
        assert np.max(np.abs(res[f"eps_{c}_pct"])) < 1e-12 * e11[-1]


def _q_axis3(res):
    return res["sigma_33_kPa"] - 0.5 * (res["sigma_11_kPa"] + res["sigma_22_kPa"])


E_DENSE = 0.547


@pytest.fixture(scope="module")
def axisym_dense():
    return mm.simulate(scenes.drained_triaxial(100.0, 20.0, steps=STEPS), CLEAN, E_DENSE)


def test_objectivity_bazant_oh_74(axisym_dense):
    """The 74-point rule has the cube's symmetry: axis 1 and axis 3 give the same test."""
    r1 = mm.simulate(
        scenes.drained_triaxial(100.0, 20.0, steps=STEPS), CLEAN, E_DENSE, rule="bazant-oh-74"
    )
    r3 = mm.simulate(axis3_triaxial(100.0, 20.0, STEPS), CLEAN, E_DENSE, rule="bazant-oh-74")
    assert r1.status == 0 and r3.status == 0
    np.testing.assert_allclose(_q_axis3(r3), r1["q_kPa"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r3["eps_vol_pct"], r1["eps_vol_pct"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(r1["eps_22_pct"], r1["eps_33_pct"], rtol=1e-9, atol=1e-9)
    for c in ("23", "13", "12"):
        assert np.max(np.abs(r1[f"eps_{c}_pct"])) < 1e-9
    # against the exact azimuthal average (the default axisym rule): the paper's rule is
    # stiff in peak q at I_D 0.9 (5.4 % in session 1; MODEL.md section 3 expects errors
    # of a few percent)
    qa = axisym_dense["q_kPa"]
    rel_peak = r1["q_kPa"].max() / qa.max() - 1
    assert 0.0 < rel_peak < 0.07


# Tolerances measured with a corrected product rule (full azimuth circle) on the
# pre-peak range eps_a <= 1 %: q differs from axisym-12 by 0.66 % of the peak and eps_v
# by 1.3e-3 % strain when the axis is 1 (loading along the rule's own axis 3 agrees to
# 1e-13). With the shipped quarter-sphere rule, shear strains of 0.4 % appear by 1 %.
def test_axisym_agrees_with_fine_3d_rule_and_objectivity(axisym_dense):
    r1 = mm.simulate(
        scenes.drained_triaxial(100.0, 20.0, steps=STEPS), CLEAN, E_DENSE, rule="gauss-12x24"
    )
    r3 = mm.simulate(axis3_triaxial(100.0, 20.0, STEPS), CLEAN, E_DENSE, rule="gauss-12x24")
    ca = axisym_dense
    pre = ca["eps_axial_pct"] <= 1.0
    q_scale = ca["q_kPa"][pre].max()
    for q, ev, res in ((r1["q_kPa"], r1["eps_vol_pct"], r1), (_q_axis3(r3), r3["eps_vol_pct"], r3)):
        assert res.status == 0
        for c in ("23", "13", "12"):
            assert np.max(np.abs(res[f"eps_{c}_pct"][pre])) < 1e-9
        assert np.max(np.abs(q - ca["q_kPa"])[pre]) < 0.01 * q_scale
        assert np.max(np.abs(ev - ca["eps_vol_pct"])[pre]) < 0.005


# Beyond the rule error: along axis 1 of a product rule the two radial strains part
# (eps_22 - eps_33 = 0.28 % at eps_a = 1 % and 13 % at 20 % on a corrected gauss-12x24,
# 100 % on gauss-12x48): the post-yield response is not unique and the integrator follows
# a non-axisymmetric branch. MODEL ISSUE, reported.
@pytest.mark.xfail(strict=True, reason="radial strains part on a product rule loaded along x1")
def test_triaxial_on_3d_rule_keeps_radial_symmetry():
    r1 = mm.simulate(
        scenes.drained_triaxial(100.0, 20.0, steps=STEPS), CLEAN, E_DENSE, rule="gauss-12x24"
    )
    rad = np.abs(r1["eps_22_pct"] - r1["eps_33_pct"])
    assert np.max(rad) < 1e-3 * np.max(r1["eps_axial_pct"])


def test_contact_density_and_force_factor():
    # N_V = 3 n_c / (pi d50^3 (1 + e)), n_c = 13.28 - 8 e
    e, d = 0.6, 0.21
    N_V = float(contact_density(e, d))
    assert N_V == pytest.approx(3 * (13.28 - 8 * e) / (math.pi * d**3 * (1 + e)), rel=1e-14)
    # gamma = d ln N_V / d eps_v with de = -(1 + e) d eps_v
    g = jax.grad(lambda ev: jnp.log(contact_density((1 + e) * jnp.exp(-ev) - 1, d)))(0.0)
    assert float(dlog_density_dvol(e)) == pytest.approx(float(g), rel=1e-12)
