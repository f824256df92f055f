"""micromech.analysis on inputs with known answers, and one small model run."""

import math
import re

import jax.numpy as jnp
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
    """The vmapped batch gives the same peaks as one simulate() per test on its rule
    (axisym-32, not simulate's finer default for grouted sand), and more cement gives
    more cohesion and a stiffer start (xi f_ad0 in f_n*)."""
    steps, strain = 40, 6.0
    props = an.grout_properties(
        [0.08, 0.2], pressures_kpa=(100.0, 400.0), steps=steps, axial_strain_pct=strain
    )
    assert props.status.tolist() == [[0, 0], [0, 0]]
    e0 = mm.void_ratio_from_density_index(0.95)
    base = mm.material("fontainebleau", "intra-j-0.175")
    mat = mm.Material(base.sand, base.grout._replace(fad0=0.15 * 0.2))
    scene = scenes.drained_triaxial(400.0, strain, steps=steps)
    res = mm.simulate(scene, mat, e0, rule="axisym-32")
    assert props.peak_q_kpa[1, 1] == pytest.approx(res.peak()["q_kPa"], rel=1e-9)
    assert props.G0_mpa[1, 1] == pytest.approx(res["G_MPa"][0], rel=1e-9)
    assert props.c_kpa[1] > props.c_kpa[0] > 0
    assert np.all(props.G0_mpa[1] > props.G0_mpa[0])
    assert np.all(props.fad0_n == pytest.approx([0.012, 0.03]))


def test_peak_rows_tell_a_peak_from_the_load_a_run_stopped_at():
    q = np.array(
        [
            [0.0, 5.0, 9.0, 7.0, 7.0],  # completed, peak inside
            [0.0, 5.0, 9.0, 7.0, 7.0],  # stopped at row 4, after its peak at row 2
            [0.0, 5.0, 9.0, 9.0, 9.0],  # stopped at row 3 while rising: no peak
            [0.0, 5.0, 9.0, 12.0, 12.0],  # completed, peak in the last row
            [3.0, 3.0, 3.0, 3.0, 3.0],  # stopped at its first step
        ]
    )
    status = np.array([[0] * 5, [0, 0, 0, 0, 2], [0, 0, 0, 1, 1], [0] * 5, [0, 2, 2, 2, 2]])
    i, reached = an._peak_rows(q, status)
    assert i.tolist() == [2, 2, 2, 3, 0]
    assert reached.tolist() == [True, True, False, True, False]


def test_a_test_stopped_before_its_peak_is_left_out_of_the_envelope(monkeypatch):
    """Its q at the stop is no strength: the envelope is that of the others (it was
    fitted with it, and came out too low)."""
    real = an.make_simulator

    def stopping_at_400_kpa(scene, cfg):
        sim = real(scene, cfg)
        if scene.sigma0[0] != 0.4:
            return sim

        def stopped(mat, e0):  # status 2 from step 5 on, well before the peak
            obs = sim(mat, e0)
            late = jnp.arange(obs["status"].shape[-1]) >= 5
            return {**obs, "status": jnp.where(late, 2, obs["status"])}

        return stopped

    monkeypatch.setattr(an, "make_simulator", stopping_at_400_kpa)
    kw = {"steps": 40, "axial_strain_pct": 6.0}
    props = an.grout_properties([0.1], pressures_kpa=(100.0, 200.0, 400.0), **kw)
    assert props.status.tolist() == [[0, 0, 2]]
    assert np.isnan(props.peak_q_kpa[0, 2]) and np.isnan(props.sigma1_kpa[0, 2])
    two = an.grout_properties([0.1], pressures_kpa=(100.0, 200.0), **kw)
    assert props.c_kpa[0] == pytest.approx(two.c_kpa[0], rel=1e-12)
    assert props.phi_deg[0] == pytest.approx(two.phi_deg[0], rel=1e-12)
    assert props.peak_q_kpa[0, :2] == pytest.approx(two.peak_q_kpa[0], rel=1e-12)
    one = an.grout_properties([0.1], pressures_kpa=(400.0, 100.0), **kw)
    assert np.isnan(one.c_kpa[0]) and np.isnan(one.phi_deg[0])  # one peak: no envelope


# ------------------------------------------------------------------ peak_state on results

NAN, INF = float("nan"), float("inf")
PEAKS = [(100.0, 420.0), (300.0, 1010.0), (800.0, 2480.0)]  # (sigma_3', q at peak), kPa


def triaxial_result(q_kpa, *, p0=100.0, status=0, scene="drained-triaxial", **extra):
    """A drained triaxial Result built by hand: radial stress p0, axial p0 + q."""
    q = np.asarray(q_kpa, float)
    n = q.size
    cols = {
        "eps_axial_pct": np.linspace(0.0, 5.0, n),
        "eps_vol_pct": np.linspace(0.0, -1.0, n),
        "q_kPa": q,
        "p_kPa": p0 + q / 3.0,
        "sigma_axial_kPa": p0 + q,
        "sigma_radial_kPa": np.full(n, p0),
        "void_ratio": np.full(n, 0.6),
        "G_MPa": np.linspace(100.0, 60.0, n),
        "bond_ratio": np.ones(n),
        "step": np.arange(n, dtype=float),
        **extra,
    }
    message = "completed" if status == 0 else f"stopped at step {n}: no finite response"
    return mm.Result(scene, cols, status, message, None if status == 0 else n)


def test_peak_state_is_the_row_of_largest_q_with_its_s_and_t():
    res = triaxial_result([0.0, 120.0, 310.0, 290.0, 280.0])
    pk = an.peak_state(res)
    assert pk["step"] == 2 and pk["q_kPa"] == 310.0
    assert pk["sigma1_kPa"] == 410.0 and pk["sigma3_kPa"] == 100.0
    assert pk["s_kPa"] == pytest.approx((410.0 + 100.0) / 2)
    assert pk["t_kPa"] == pytest.approx((410.0 - 100.0) / 2)
    assert pk["p_kPa"] == pytest.approx(100.0 + 310.0 / 3)
    # extension: the largest |q| is negative; sigma_1' is then the radial stress
    ext = an.peak_state(triaxial_result([0.0, -40.0, -70.0, -60.0]))
    assert ext["sigma1_kPa"] == 100.0 and ext["sigma3_kPa"] == 30.0 and ext["t_kPa"] == 35.0
    # a test that stopped after its peak still has that peak
    late = an.peak_state(triaxial_result([0.0, 300.0, 250.0], status=2))
    assert late["q_kPa"] == 300.0


def test_envelope_of_peak_states_equals_fit_envelope_of_their_stresses():
    peaks = [an.peak_state(triaxial_result([0.0, q, 0.9 * q], p0=p)) for p, q in PEAKS]
    env = an.envelope_of(peaks)
    s1 = [p + q for p, q in PEAKS]
    s3 = [p for p, _ in PEAKS]
    assert env == an.fit_envelope(s1, s3)
    # by hand: t = a + s tan(alpha), least squares through the three (s, t)
    s = np.array([(a + b) / 2 for a, b in zip(s1, s3, strict=True)])
    t = np.array([(a - b) / 2 for a, b in zip(s1, s3, strict=True)])
    slope, a = np.polyfit(s, t, 1)
    assert env.phi_deg == pytest.approx(math.degrees(math.asin(slope)))
    assert env.c_kpa == pytest.approx(a / math.cos(math.asin(slope)))


def simple_shear_result():
    n = 4
    tau = np.array([0.0, 40.0, 70.0, 80.0])
    cols = triaxial_result(np.array([0.0, 5.0, 9.0, 10.0])).columns
    cols.update(
        {f"sigma_{c}_kPa": np.full(n, 100.0) for c in ("11", "22", "33")},
        sigma_12_kPa=tau,
        sigma_13_kPa=np.zeros(n),
        sigma_23_kPa=np.zeros(n),
    )
    return mm.Result("simple-shear", cols, 0, "completed", None)


@pytest.mark.parametrize(
    "given, error, fragment",
    [
        ({"q_kPa": [1.0]}, TypeError, "result must be a micromech Result (what simulate"),
        (None, TypeError, "got a NoneType"),
        # q rising to the last row of a stopped test: a stress-controlled test past its
        # strength gave the load it stopped at as its 'peak'
        (
            triaxial_result([0.0, 100.0, 200.0, 300.0], status=1, scene="cyclic-triaxial"),
            ValueError,
            "with |q| = 300 kPa still at its largest in its last row: the test ended before",
        ),
        # no deviator: an isotropic test's 'peak' was its first row
        (triaxial_result(np.zeros(4), scene="isotropic"), ValueError, "q_kPa = 0 at every row"),
        # simple shear: sigma_1' is not the 'axial' stress (it was given as 110 kPa here,
        # where the principal stresses are 100 +- 80 kPa)
        (simple_shear_result(), ValueError, "not axisymmetric about axis 1 (sigma_12 = 80 kPa)"),
        (triaxial_result([]), ValueError, "this 'drained-triaxial' result has no rows"),
        (triaxial_result([NAN, NAN]), ValueError, "q_kPa is not finite at any of its 2 rows"),
    ],
)
def test_peak_state_refuses_what_has_no_triaxial_peak(given, error, fragment):
    with pytest.raises(error, match=re.escape(fragment)):
        an.peak_state(given)


@pytest.mark.parametrize(
    "call, error, fragment",
    [
        (lambda: an.envelope_of([triaxial_result([0.0, 1.0])] * 2), TypeError, "give peak_state"),
        (lambda: an.envelope_of({"sigma1_kPa": 1.0}), TypeError, "got a dict"),
        (lambda: an.envelope_of([{"q_kPa": 1.0}] * 2), TypeError, "peaks[0] is a dict with no"),
        # strings and booleans were read as numbers; None as nan
        (lambda: an.fit_envelope("400", [100.0]), ValueError, "sigma1_kpa='400' is not allowed"),
        (lambda: an.fit_envelope(None, [1.0]), ValueError, "sigma1_kpa=None is not allowed"),
        (lambda: an.linear_fit([True, False], [1.0, 2.0]), ValueError, "x=[True, False]"),
        # swapped arguments (or tension positive) gave a negative friction angle
        (
            lambda: an.fit_envelope([100.0, 300.0], [400.0, 1200.0]),
            ValueError,
            "sigma1_kpa[0]=100 is below sigma3_kpa[0]=400",
        ),
        (lambda: an.stiffness_decay([], []), ValueError, "are empty: a stiffness decay needs"),
        (lambda: an.stiffness_decay([0, 1], [1, -1]), ValueError, "G_mpa[1]=-1 is not allowed"),
        (lambda: an.damage_onset([0, 1], [1, 0.5], tol="0.1"), ValueError, "tol='0.1' is not"),
        # a negative tol put the onset at the first row
        (lambda: an.bond_break_onset([0, 1], [1, 0.5], tol=-1), ValueError, "tol=-1 must be"),
        (lambda: an.bond_break_onset([0, 1], "ab"), ValueError, "bond_ratio='ab' is not"),
        (lambda: an.bond_ratio([[1.0, 1.0]], [1.0, 1.0, 1.0], 1.0), ValueError, "weights has 3"),
        (lambda: an.bond_ratio([[1.0, 1.0]], [1.0, -1.0], 1.0), ValueError, "each must be >= 0"),
        (lambda: an.bond_ratio([[1.0, 1.0]], [1.0, 1.0], INF), ValueError, "fad0=inf must be"),
        (lambda: an.fad0_from_zeta("a"), ValueError, "zeta='a' is not allowed"),
        (lambda: an.grout_properties([]), ValueError, "zeta is empty"),
        # an extension gave q = 0 'peaks' and a zero envelope
        (lambda: an.grout_properties([0.1], axial_strain_pct=-5.0), ValueError, "must be > 0"),
        (lambda: an.grout_properties([0.1], e0="0.6"), ValueError, "e0='0.6' is not allowed"),
        # one stress given twice ran both tests, then the fit said "the peak states all
        # have the same s", naming no argument
        (
            lambda: an.grout_properties([0.1], pressures_kpa=(200.0, 200.0), steps=10),
            ValueError,
            "pressures_kpa=(200.0, 200.0): give at least 2 values, each > 0, not all the same",
        ),
    ],
)
def test_analysis_refuses_bad_arguments_by_name(call, error, fragment):
    with pytest.raises(error, match=re.escape(fragment)):
        call()
