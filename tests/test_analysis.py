"""micromech.analysis on inputs with known answers, and one small model run."""

import math

import numpy as np
import pytest

import micromech as mm
from micromech import analysis as an
from micromech import scenes


def mohr_coulomb_sigma1(sigma3, c, phi_deg):
    """Exact peak sigma_1 of a Mohr-Coulomb material (kPa)."""
    s = math.sin(math.radians(phi_deg))
    return (np.asarray(sigma3) * (1 + s) + 2 * c * math.cos(math.radians(phi_deg))) / (1 - s)


@pytest.mark.parametrize("c, phi", [(0.0, 36.0), (50.0, 30.0), (350.0, 28.5), (12.0, 41.0)])
def test_envelope_recovers_exact_mohr_coulomb_peaks(c, phi):
    s3 = np.array([100.0, 300.0, 800.0, 1500.0])
    env = an.fit_envelope(mohr_coulomb_sigma1(s3, c, phi), s3)
    assert env.c_kpa == pytest.approx(c, abs=1e-8)
    assert env.phi_deg == pytest.approx(phi, abs=1e-10)
    assert env.a_kpa == pytest.approx(c * math.cos(math.radians(phi)), abs=1e-8)
    assert math.tan(math.radians(env.alpha_deg)) == pytest.approx(math.sin(math.radians(phi)))
    assert env.r2 == pytest.approx(1.0, abs=1e-12)
    assert env.n == 4


def test_envelope_is_least_squares_in_s_t():
    # three points off a line: the fit must equal numpy's least squares of t on s
    s3 = np.array([100.0, 300.0, 800.0])
    s1 = np.array([420.0, 1150.0, 2900.0])
    s, t = an.s_t(s1, s3)
    slope, intercept = np.polyfit(s, t, 1)
    env = an.fit_envelope(s1, s3)
    assert math.sin(math.radians(env.phi_deg)) == pytest.approx(slope)
    assert env.a_kpa == pytest.approx(intercept)
    assert 0.99 < env.r2 < 1.0


def test_envelope_two_points_has_no_r2():
    env = an.fit_envelope([400.0, 1200.0], [100.0, 300.0])
    assert math.isnan(env.r2)


@pytest.mark.parametrize(
    "s1, s3, match",
    [
        ([400.0], [100.0], "at least 2"),
        ([400.0, 900.0], [100.0], "sigma3_kpa has 1"),
        ([400.0, float("nan")], [100.0, 300.0], "not finite"),
        ([400.0, 400.0], [100.0, 100.0], "same s"),
        ([100.0, 5000.0], [100.0, 50.0], r"outside \(-1, 1\)"),
    ],
)
def test_envelope_rejects_bad_input(s1, s3, match):
    with pytest.raises(ValueError, match=match):
        an.fit_envelope(s1, s3)


def test_linear_fit_of_a_line_and_bad_input():
    x = np.array([0.075, 0.11, 0.15, 0.18, 0.22])
    fit = an.linear_fit(x, 1200.0 * x + 15.0)
    assert fit.slope == pytest.approx(1200.0)
    assert fit.intercept == pytest.approx(15.0)
    assert fit.r2 == pytest.approx(1.0)
    with pytest.raises(ValueError, match="x values are equal"):
        an.linear_fit([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])


def test_damage_onset_of_an_exponential_decay():
    eps0, scale = 0.05, 0.4  # %
    eps = np.linspace(0.0, 3.0, 3001)
    G = 900.0 * np.where(eps < eps0, 1.0, np.exp(-(eps - eps0) / scale))
    expected = eps0 - scale * math.log(0.99)
    assert an.damage_onset(eps, G) == pytest.approx(expected, abs=1e-5)
    assert an.damage_onset(eps, G, tol=0.2) == pytest.approx(eps0 - scale * math.log(0.8), abs=1e-4)
    x, ratio = an.stiffness_decay(eps, G)
    assert ratio[0] == 1.0 and ratio[-1] == pytest.approx(G[-1] / 900.0)
    assert math.isnan(an.damage_onset(eps, np.full_like(eps, 100.0)))
    with pytest.raises(ValueError, match="tol"):
        an.damage_onset(eps, G, tol=1.5)


def test_bond_break_onset_extrapolates_to_the_crossing():
    eps = np.array([0.0, 0.01, 0.02, 0.04, 0.07, 0.11, 0.16])
    onset = 0.031
    br = np.where(eps <= onset, 1.0, 1.0 - 2.0 * (eps - onset))
    assert an.bond_break_onset(eps, br) == pytest.approx(onset)
    assert math.isnan(an.bond_break_onset(eps, np.ones_like(eps)))
    assert math.isnan(an.bond_break_onset(eps, np.zeros_like(eps)))  # clean sand: no bonds


def test_bond_ratio_from_forces():
    w = np.array([0.25, 0.25, 0.5])
    f_ad = np.array([[0.01, 0.01, 0.01], [0.0, 0.01, 0.005]])
    assert an.bond_ratio(f_ad, w, 0.01) == pytest.approx([1.0, 0.5])
    with pytest.raises(ValueError, match="fad0"):
        an.bond_ratio(f_ad, w, 0.0)


def test_fad0_from_zeta_is_eq_18():
    assert an.fad0_from_zeta([0.22, 0.075]) == pytest.approx([0.033, 0.01125])
    with pytest.raises(ValueError, match="zeta"):
        an.fad0_from_zeta(-0.1)


def test_injection_profile_checks_lengths():
    with pytest.raises(ValueError, match="distance has 2 values but zeta has 3"):
        an.injection_profile([0.0, 1.0], [0.2, 0.1, 0.05])
    with pytest.raises(ValueError, match="every cement content must be > 0"):
        an.grout_properties([0.1, 0.0])


def test_grout_properties_batched_equals_a_loop_and_grows_with_zeta():
    """The vmapped batch gives the same peaks as one simulate() per test, and more
    cement gives more cohesion and a stiffer start (xi f_ad0 in f_n*)."""
    steps, strain = 40, 6.0
    props = an.grout_properties(
        [0.08, 0.2], pressures_kpa=(100.0, 400.0), steps=steps, axial_strain_pct=strain
    )
    assert props.status.tolist() == [[0, 0], [0, 0]]
    e0 = mm.void_ratio_from_density_index(0.95)
    base = mm.material("fontainebleau", "intra-j-0.175")
    mat = mm.Material(base.sand, base.grout._replace(fad0=0.15 * 0.2))
    res = mm.simulate(scenes.drained_triaxial(400.0, strain, steps=steps), mat, e0)
    assert props.peak_q_kpa[1, 1] == pytest.approx(res.peak()["q_kPa"], rel=1e-9)
    assert props.G0_mpa[1, 1] == pytest.approx(res["G_MPa"][0], rel=1e-9)
    assert props.c_kpa[1] > props.c_kpa[0] > 0
    assert np.all(props.G0_mpa[1] > props.G0_mpa[0])
    assert np.all(props.fad0_n == pytest.approx([0.012, 0.03]))
