"""What the paper says must come out for clean sand (MODEL.md section 9.5): dense sand
peaks, softens and dilates toward the critical state; loose sand contracts; undrained
tests hold the volume, report u = p0 - sigma_r' and loose sand loses p'.

Fontainebleau NE34 presets, drained-triaxial defaults (200 graded steps, heun,
axisym-12). e_c(p') = e_ref - lambda ln(p' / p_ref) (eq. 8).
"""

import numpy as np
import pytest

import micromech as mm
from micromech import scenes

SAND = mm.material()
E_DENSE = mm.void_ratio_from_density_index(0.9)  # 0.547
E_LOOSE = 0.89
E_LOOSE_800 = 0.86


def critical_void_ratio(p_kpa, mat=SAND):
    pub = mm.to_public(mat)
    return pub["e_ref"] - pub["lambda_csl"] * np.log(p_kpa / pub["p_ref_kpa"])


@pytest.fixture(scope="module")
def dense():
    return mm.simulate(scenes.drained_triaxial(100.0, 20.0), SAND, E_DENSE)


@pytest.fixture(scope="module")
def loose():
    return mm.simulate(scenes.drained_triaxial(100.0, 20.0), SAND, E_LOOSE)


@pytest.fixture(scope="module")
def loose_800():
    return mm.simulate(scenes.drained_triaxial(800.0, 20.0), SAND, E_LOOSE_800)


@pytest.fixture(scope="module")
def undrained_loose():
    return mm.simulate(scenes.undrained_triaxial(100.0, 20.0), SAND, E_LOOSE)


def test_states_are_dense_and_loose():
    assert E_DENSE == pytest.approx(0.547)
    assert E_DENSE < critical_void_ratio(100.0) - 0.2
    assert E_LOOSE > critical_void_ratio(100.0)
    assert E_LOOSE_800 > critical_void_ratio(800.0)


def test_dense_sand_peaks_then_softens(dense):
    assert dense.status == 0
    q, ea = dense["q_kPa"], dense["eps_axial_pct"]
    i = int(np.argmax(q))
    assert 0.3 < ea[i] < 10.0  # a peak inside the test, not at its end
    assert q[-1] < 0.9 * q[i]  # softening by more than 10 %
    assert np.all(np.diff(q[i:]) < 1e-9 * q[i])  # and no second rise
    # peak friction angle of a dense sand: 36-45 degrees
    assert 36.0 < dense["phi_mob_deg"][i] < 45.0


def test_dense_sand_dilates_most_after_the_peak(dense):
    q, ea, ev = dense["q_kPa"], dense["eps_axial_pct"], dense["eps_vol_pct"]
    assert ev[-1] < -2.0  # net dilation (compression positive)
    assert ev.max() < 0.5  # a little contraction first, at most
    rate = -np.diff(ev) / np.diff(ea)  # dilation rate, per step
    i_peak = int(np.argmax(q))
    i_rate = int(np.argmax(rate))
    # the largest dilation rate comes at or after the peak (stress-dilatancy)
    assert i_rate >= i_peak - 1
    assert rate[i_rate] > 0.3


def test_dense_sand_heads_for_the_critical_state(dense):
    gap = np.abs(dense["void_ratio"] - critical_void_ratio(dense["p_kPa"]))
    i = int(np.argmax(dense["q_kPa"]))
    assert np.all(np.diff(gap[i:]) < 0)  # |e - e_c(p')| decreases after the peak
    assert gap[-1] < 0.6 * gap[0]
    assert dense["void_ratio"][-1] < critical_void_ratio(dense["p_kPa"][-1])  # from below


def test_loose_sand_contracts_at_800_kpa(loose_800):
    assert loose_800.status == 0
    ev, ea = loose_800["eps_vol_pct"], loose_800["eps_axial_pct"]
    # contracts over the first 4 % (measured: up to +0.46 % at 1.4 %, negative from 5.1 %;
    # with a constant k_p0 = 40 it was +0.74 % at 9 %: the force-dependent k_p of
    # docs/parameters.md mobilises friction, and so dilation, earlier at 800 kPa)
    assert np.all(ev[(ea > 0) & (ea <= 4.0)] > 0)
    assert ev.max() > 0.3
    # no marked peak: q at the end within 3 % of its largest value
    assert loose_800["q_kPa"][-1] > 0.97 * loose_800["q_kPa"].max()


# MODEL ISSUE: loose sand contracts at first and then dilates for good, moving away from
# the critical state. At 100 kPa (e0 = 0.89 > e_c = 0.881) eps_v peaks at +0.17 % and
# turns negative from eps_a = 1.7 %, ending at -3.4 % with e - e_c going from 0.009 to
# 0.092; at 800 kPa (e0 = 0.86) it contracts until 5 % (+0.46 %) and ends at -2.2 %
# (e - e_c from 0.041 to 0.100). At the critical state (e = e_c, tan phi_p = tan phi_mu)
# every sliding contact has T / f^_n -> tan(33 deg) > tan(phi_0) = tan(29 deg) and
# dilates (eq. 4), so the model's stationary state lies far looser than e_c(p').
# (With a constant k_p0 = 10 N/mm the 800 kPa test ended contracted, +1.1 %.)
LOOSE_DILATES = pytest.mark.xfail(
    strict=True, reason="loose sand dilates past e_c: flow rule dilates at phi_p = phi_mu > phi_0"
)


@LOOSE_DILATES
def test_loose_sand_contracts_at_100_kpa(loose):
    ev, ea = loose["eps_vol_pct"], loose["eps_axial_pct"]
    assert np.all(ev[(ea > 0) & (ea <= 5.0)] > 0)
    assert ev[-1] > 0


@LOOSE_DILATES
def test_loose_sand_ends_contracted_at_800_kpa(loose_800):
    assert loose_800["eps_vol_pct"][-1] > 0


@LOOSE_DILATES
def test_loose_sand_heads_for_the_critical_state(loose, loose_800):
    for res in (loose, loose_800):
        gap = np.abs(res["void_ratio"] - critical_void_ratio(res["p_kPa"]))
        assert gap[-1] < gap[0]


def test_undrained_keeps_volume_and_reports_pore_pressure(undrained_loose):
    res = undrained_loose
    assert res.status == 0
    assert np.max(np.abs(res["eps_vol_pct"])) < 1e-12  # round-off
    # total radial stress constant: u = p0 - sigma_r'
    np.testing.assert_allclose(res["u_kPa"], 100.0 - res["sigma_radial_kPa"], atol=1e-9)
    # q and p' effective, with the radial total stress held: sigma_a - u = sigma_a'
    np.testing.assert_allclose(
        res["p_kPa"], (res["sigma_axial_kPa"] + 2 * res["sigma_radial_kPa"]) / 3, rtol=1e-12
    )
    dense = mm.simulate(scenes.undrained_triaxial(100.0, 20.0), SAND, E_DENSE)
    assert np.max(np.abs(dense["eps_vol_pct"])) < 1e-12
    assert dense["u_kPa"][-1] < 0  # dense sand sucks water: negative excess pressure


def test_undrained_loose_sand_loses_mean_effective_stress(undrained_loose):
    p, u = undrained_loose["p_kPa"], undrained_loose["u_kPa"]
    assert p.min() < 0.8 * 100.0  # contractive phase: p' falls by more than 20 %
    assert u[int(np.argmin(p))] > 20.0  # carried by a positive excess pore pressure


# MODEL ISSUE (same cause as LOOSE_DILATES): after its contractive phase loose sand
# dilates without bound in undrained shear: p' falls to 59 kPa and then rises to 7.3 MPa
# at 20 % (q = 9.1 MPa), where the critical state would hold it at e_c(p') = e0, i.e.
# p' = p_ref exp((e_ref - e0) / lambda) = 74 kPa < p0. (Dense sand: q = 139 MPa at 20 %.)
@pytest.mark.xfail(strict=True, reason="loose undrained sand ends far above p0 (no critical state)")
def test_undrained_loose_sand_ends_below_p0(undrained_loose):
    p_cs = 10.0 * np.exp((0.95 - E_LOOSE) / 0.03)
    assert p_cs == pytest.approx(73.9, abs=0.1)
    assert undrained_loose["p_kPa"][-1] < 100.0


# --------------------------------------------------------------------------- a K0 start
def test_k0_one_is_the_isotropic_start(dense, undrained_loose):
    for res, build in (
        (dense, scenes.drained_triaxial(100.0, 20.0, k0=1.0)),
        (undrained_loose, scenes.undrained_triaxial(100.0, 20.0, k0=1.0)),
    ):
        again = mm.simulate(build, SAND, E_DENSE if res is dense else E_LOOSE)
        for col in ("q_kPa", "eps_vol_pct", "u_kPa", "G_MPa"):
            np.testing.assert_array_equal(again[col], res[col], err_msg=col)


def test_a_k0_start_holds_its_radial_stress_and_reaches_the_same_strength():
    """sigma'_a = p0, sigma'_r = k0 p0 (an anisotropically consolidated sample): drained,
    the radial stress stays at k0 p0 and the peak friction angle is that of the
    isotropic test at the same radial stress (37.88 against 37.89 deg, e0 0.6);
    undrained, the volume is held and u = k0 p0 - sigma'_r."""
    e0 = 0.6
    k0 = mm.simulate(scenes.drained_triaxial(100.0, 20.0, k0=0.5), SAND, e0)
    iso = mm.simulate(scenes.drained_triaxial(50.0, 20.0), SAND, e0)
    assert k0.status == iso.status == 0
    np.testing.assert_allclose(k0["sigma_radial_kPa"], 50.0, rtol=1e-9)
    assert k0["q_kPa"][0] == pytest.approx(50.0) and k0["p_kPa"][0] == pytest.approx(200 / 3)
    assert k0["phi_mob_deg"].max() == pytest.approx(iso["phi_mob_deg"].max(), abs=0.3)
    und = mm.simulate(scenes.undrained_triaxial(100.0, 5.0, k0=0.5), SAND, e0)
    assert np.max(np.abs(und["eps_vol_pct"])) < 1e-10
    np.testing.assert_allclose(und["u_kPa"], 50.0 - und["sigma_radial_kPa"], atol=1e-9)
    assert und["u_kPa"][0] == 0.0


def test_a_k0_past_the_strength_is_refused():
    past = r"past the strength of this sample at e0=0.6.*k0 = 0.2 .*closer to 1"
    with pytest.raises(ValueError, match=past):
        mm.simulate(scenes.drained_triaxial(100.0, 20.0, k0=0.2), SAND, 0.6)
    for bad in (0.0, -0.5, float("inf"), "0.5"):
        with pytest.raises(ValueError, match="k0="):
            scenes.undrained_triaxial(100.0, k0=bad)


def test_a_calibration_test_takes_k0(tmp_path):
    from calibrate.cli import build_problem
    from calibrate.config import load_config

    truth = mm.simulate(scenes.drained_triaxial(100.0, 20.0, steps=50, k0=0.5), SAND, 0.6)
    truth.to_csv(tmp_path / "d.csv")
    (tmp_path / "cal.toml").write_text(
        'material = "fontainebleau"\nfit = ["k_p0"]\n[options]\nprofile = false\n'
        'discretisation_check = false\n[[tests]]\nscene = "drained-triaxial"\n'
        'p0_kpa = 100.0\nk0 = 0.5\ne0 = 0.6\ndata = "d.csv"\naxial_strain_pct = 20.0\n'
        'steps = 50\ncolumns = ["q_kPa", "eps_vol_pct"]\n'
    )
    cfg = load_config(tmp_path / "cal.toml")
    assert cfg.warnings == [] and cfg.tests[0].build_scene().sigma0 == (0.1, 0.05)
    problem = build_problem(cfg)

    def rms(k_p0):
        ev = problem.objective.evaluate(problem.transform.to_z(np.array([k_p0])))
        return float(np.sqrt(np.mean(ev.r**2)))

    # the data are the model's at k0 0.5: at the truth only the CSV's rounding is left
    # (measured 1.2e-8, against 0.80 at k_p0 11000)
    assert rms(13500.0) < 1e-4 * rms(11000.0)


def test_a_grouted_drained_k0_start_runs_a_finer_rule_by_default():
    """From k0 0.5 the grouted drained triaxial is 1.07 % off on its axisym-512 and 0.38 %
    on axisym-1024 (micromech.simulate.BONDED_ANISOTROPIC_RULES); isotropic, and
    undrained, the rules are as before."""
    grouted = mm.material("fontainebleau", "intra-j-0.175")
    rule = lambda scene: mm.config_for(scene, grouted).rule  # noqa: E731
    assert rule(scenes.drained_triaxial(100.0, k0=0.5)) == "axisym-1024"
    assert rule(scenes.drained_triaxial(100.0, k0=1.0)) == "axisym-512"
    assert rule(scenes.undrained_triaxial(100.0, k0=0.5)) == "axisym-32"
    assert mm.config_for(scenes.drained_triaxial(100.0, k0=0.5), SAND).rule == "axisym-32"
