"""Hard loading paths: each test says what a sensible answer is there and checks it.

The runs share compiles: axisymmetric scenes of the same step count and configuration
reuse one compiled programme, so the counts below (200, 410, 820) are chosen to be
shared. Tests marked ``xfail(strict=True)`` state a property the model does not have
today; each reason names the defect (reported), and the marker goes when it is fixed.
"""

import dataclasses

import numpy as np
import pytest

import micromech as mm
from micromech import integrator as itg
from micromech import scenes as S
from micromech.packing import E_MIN_PACKING
from micromech.simulate import bonded_default_steps

DENSE = mm.void_ratio_from_density_index(0.9)  # 0.547
GROUTED = mm.void_ratio_from_density_index(0.95)  # 0.5285
N = 200  # default steps of the triaxial scenes
N2 = 410  # a bit more than twice as fine; also 10 strain cycles of cyclic_triaxial(steps=410)
# the grouted triaxials' rule: these steps were chosen with it (simulate's default for a
# grouted drained triaxial is axisym-512, BONDED_DEFAULT_RULES), as fuzzing.hard_path_report
CHEAP = "axisym-32"


@pytest.fixture(scope="module")
def clean():
    return mm.material()


@pytest.fixture(scope="module")
def grout():
    return mm.material("fontainebleau", "intra-j-0.175")


@pytest.fixture(scope="module")
def dense_triaxial(clean):
    return mm.simulate(S.drained_triaxial(100.0, 20.0, steps=N), clean, DENSE)


@pytest.fixture(scope="module")
def grouted_triaxial(grout):
    return mm.simulate(S.drained_triaxial(100.0, 20.0, steps=N), grout, GROUTED, rule=CHEAP)


def _max_step(x, scale):
    return float(np.max(np.abs(np.diff(x))) / scale)


def _rate(y, x, i, back=10):
    """Secant slope dy/dx over the ``back`` steps before row i."""
    return (y[i] - y[i - back]) / (x[i] - x[i - back])


def _dissipation_ok(res, rel=1e-9):
    wp = res["w_plastic_kPa"]
    return float(np.min(np.diff(wp))) >= -rel * float(np.max(np.abs(wp)))


# ------------------------------------------------------------------ peak and softening
def test_peak_and_post_peak_softening_under_strain_control(dense_triaxial):
    """Dense sand at 100 kPa: a peak at a few percent, then softening; q stays positive
    and bounded, moves by less than 8 % of the peak in any step at the default steps,
    and the plastic work never decreases."""
    res = dense_triaxial
    assert res.status == 0 and len(res["q_kPa"]) == N + 1
    q, ea = res["q_kPa"], res["eps_axial_pct"]
    i = int(np.argmax(q))
    assert 0.3 < ea[i] < 8.0
    assert 1.2 < res["stress_ratio"][i] < 2.0  # peak friction angle 30-49 degrees
    assert q[-1] < 0.95 * q[i]  # softening
    assert np.all(q[1:] > 0) and q.max() < 10 * 100.0
    assert _max_step(q, q[i]) < 0.08
    assert _dissipation_ok(res)
    assert np.all(np.diff(q[i + 5 :]) < 0.01 * q[i])  # no re-hardening after the peak


@pytest.mark.parametrize("which", ["clean", "grout"])
def test_no_spurious_jumps_q_and_G_continuous(
    which, clean, grout, dense_triaxial, grouted_triaxial
):
    """G (bender-element modulus) and q change by a few percent per step at the default
    steps, and the largest step change halves when the steps are twice as fine: the
    curves are continuous, a jump would not shrink with the step."""
    mat, e0, coarse = (
        (clean, DENSE, dense_triaxial) if which == "clean" else (grout, GROUTED, grouted_triaxial)
    )
    fine = mm.simulate(S.drained_triaxial(100.0, 20.0, steps=N2), mat, e0, rule=CHEAP)
    assert fine.status == 0
    for col, limit in (("G_MPa", 0.2), ("q_kPa", 0.08)):
        jumps = []
        for res in (coarse, fine):
            x = res[col]
            scale = x[:-1] if col == "G_MPa" else np.max(np.abs(x))
            jumps.append(float(np.max(np.abs(np.diff(x)) / scale)))
        assert jumps[0] < limit, (col, jumps)
        assert jumps[1] < 0.65 * jumps[0], (col, jumps)  # ~ N / N2 = 0.49
    assert np.all(fine["G_MPa"] > 0)


# ------------------------------------------------------------------ critical state
@pytest.fixture(scope="module")
def large_strain(clean):
    """Constant-p' shear to 60 % axial strain from a dense and a medium-dense state."""
    return {e0: mm.simulate(S.constant_p(100.0, 60.0, steps=N2), clean, e0) for e0 in (DENSE, 0.75)}


def test_critical_state_stress_ratio_is_reached_from_both_sides(large_strain):
    """At large strain q/p' levels off (it changes by less than 2 % over the last 10 %
    of strain) toward a value that does not depend on the initial density (the dense
    and medium samples end within 5 %, closer than at 20 %), and dilation slows down."""
    ratios, early = [], []
    for res in large_strain.values():
        assert res.status == 0
        ea, eta, ev = res["eps_axial_pct"], res["stress_ratio"], res["eps_vol_pct"]
        assert np.allclose(res["p_kPa"], 100.0, rtol=1e-3)  # the path holds p'
        i20, i50 = np.searchsorted(ea, 20.0), np.searchsorted(ea, 50.0)
        assert abs(eta[-1] - eta[i50]) < 0.02 * eta[-1]
        assert abs(_rate(ev, ea, len(ea) - 1)) < 0.6 * abs(_rate(ev, ea, i20))
        ratios.append(eta[-1])
        early.append(eta[i20])
    assert abs(ratios[0] - ratios[1]) < 0.05 * ratios[1]
    assert abs(ratios[0] - ratios[1]) < abs(early[0] - early[1])
    assert 1.0 < min(ratios) and max(ratios) < 1.6


@pytest.mark.xfail(
    strict=True,
    reason=(
        "critical state void ratio: with phi_0 (29 deg) < phi_mu (33 deg) a contact sliding "
        "at e = e_c still dilates (tan phi_mu - tan phi_0 > 0), so samples dilate past "
        "e_c(p') (dense e0 0.547 -> e 0.95 at 60 %, e_c 0.881) and even a sample looser "
        "than e_c dilates; reported"
    ),
)
def test_critical_state_void_ratio_tends_to_e_c(large_strain, clean):
    sand = mm.to_public(clean)
    for res in large_strain.values():
        p = res["p_kPa"][-1]
        e_c = sand["e_ref"] - sand["lambda_csl"] * np.log(p / sand["p_ref_kpa"])
        assert abs(res["void_ratio"][-1] - e_c) < 0.03 * e_c
        ev = res["eps_vol_pct"]
        assert abs(ev[-1] - ev[-11]) / (res["eps_axial_pct"][-1] - res["eps_axial_pct"][-11]) < 0.02


# ------------------------------------------------------------------ cycles
def test_ten_strain_cycles_bounded_and_dissipative(clean, dense_triaxial):
    """10 drained strain cycles of +-0.5 % (20 steps per quarter cycle): the run
    completes, the strain stays within the amplitude and the plastic work never
    decreases (dissipation >= 0). Cycling compacts the sample, so |q| may grow above the
    monotonic peak of the initial state (cyclic hardening), but not above the monotonic
    peak (+10 %) of a sample at the densest void ratio the cycles reached."""
    res = mm.simulate(S.cyclic_triaxial(100.0, 0.5, cycles=10, steps=820), clean, DENSE)
    assert res.status == 0, res.message
    q, ea = res["q_kPa"], res["eps_axial_pct"]
    e_densest = float(res["void_ratio"].min())
    assert e_densest < DENSE  # the cycles compact
    densest = mm.simulate(S.drained_triaxial(100.0, 20.0), clean, e_densest)
    assert np.max(np.abs(q)) < 1.1 * densest["q_kPa"].max()
    assert np.max(np.abs(ea)) <= 0.5 + 1e-9
    assert _dissipation_ok(res)
    assert np.all(np.isfinite(res["G_MPa"])) and np.all(res["G_MPa"] > 0)
    assert q.max() > 0 > q.min()  # every cycle reverses the deviator


def test_ten_strain_cycles_at_default_steps(clean):
    """10 steps per quarter cycle: the elastic Euler predictor of the first unloading
    step overshoots into tension; the step must take its second tangent inside the step
    (integrator.step, defect D3 of docs/stability.md) and complete, not be refused."""
    res = mm.simulate(S.cyclic_triaxial(100.0, 0.5, cycles=10, steps=410), clean, DENSE)
    assert len(res["q_kPa"]) == N2 + 1
    assert res.status == 0
    assert _dissipation_ok(res)


def test_a_coarse_reversal_from_failure_unloads_before_it_slides_back(clean):
    """Compressed to 5 % (failure, q about 320 kPa), then eps_11 driven back 2 % in 5
    steps of 0.4 %, eight times the elastic unloading range: the first step's elastic
    predictor would put contacts in tension, so Heun takes its second tangent a quarter
    of the way, on the extension side, where the sample slides at constant stress. That
    tangent used alone over the step (the rule before session 31) kept q at 274 kPa in
    compression for the whole reversal; the step must follow the elastic tangent to the
    quarter point and the second from there (integrator._step, D14 of
    docs/stability.md), so that q falls to the extension side in its first step and
    ends near the converged extension strength (-76 kPa at 400 steps; 5 coarse steps
    are first order across the kink, -30 kPa measured)."""

    def run(steps):
        scene = S.mixed_path(
            100.0, [{"steps": N, "eps_11_pct": 5.0}, {"steps": steps, "eps_11_pct": 3.0}]
        )
        res = mm.simulate(scene, clean, DENSE)
        assert res.status == 0
        return res["q_kPa"]

    coarse, fine = run(5), run(400)
    peak = float(np.max(fine))
    assert coarse[N] > 0.9 * peak  # the reversal starts from the compression side
    assert np.all(coarse[N + 1 :] < 0)  # ... and its first step unloads through q = 0
    assert fine[-1] < -0.2 * peak  # (the converged path ends in extension)
    assert abs(coarse[-1] - fine[-1]) < 0.2 * peak


@pytest.fixture(scope="module")
def stress_cycles(clean):
    scene = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=50.0, cycles=3, steps=400)
    return scene, mm.simulate(scene, clean, DENSE, history=True)


def test_stress_reversals_unload_some_contacts_and_load_others(stress_cycles):
    """Cyclic deviator +-50 kPa (within the strength in compression and extension):
    q reaches each target, strains stay small (no ratcheting beyond 0.1 %), and a
    reversal makes some orientations slide while others stay elastic."""
    scene, res = stress_cycles
    assert res.status == 0
    ends = np.cumsum([s.steps for s in scene.segments])
    targets = [50.0 if k % 2 == 0 else -50.0 for k in range(len(ends))]
    np.testing.assert_allclose(res["q_kPa"][ends], targets, rtol=1e-3)
    assert np.max(np.abs(res["eps_axial_pct"])) < 0.1
    assert _dissipation_ok(res)
    slip = np.asarray(res.frames.contacts.slip)  # (steps + 1, orientations)
    assert np.all(np.diff(slip, axis=0) >= 0)  # sliding is irreversible
    starts = np.concatenate([[0], ends[:-1]])
    sliding = [(slip[b] - slip[a]) > 1e-9 * slip.max() for a, b in zip(starts, ends, strict=True)]
    assert sliding[0].all()  # first loading: every contact with a tangential force slides
    mixed = [s for s in sliding[1:] if 0 < s.sum() < s.size]
    assert mixed, "no reversal where some contacts slide and others stay elastic"
    # shakedown: the unloading half-cycles slide less and less (each at most a fifth of
    # the one before; measured about a tenth) and the last one hardly at all
    grown = [
        float(np.max(slip[b] - slip[a])) / slip.max() for a, b in zip(starts, ends, strict=True)
    ]
    unloading = grown[2::2]
    assert all(b < 0.2 * a for a, b in zip(unloading, unloading[1:], strict=False)), grown
    assert unloading[-1] < 1e-4, grown


def test_stress_cycles_near_the_extension_strength(clean):
    """q = +-75 kPa: in extension 3.5 % below the strength (-77.7 kPa at the
    strain-controlled plateau). At 124 steps per half cycle the path is converged: the
    targets are met, the strain stays bounded and its ratchet decays, and the plastic
    work never decreases (no contact of the plastic set keeps a negative slip: the
    active set is verified, defect D2)."""
    scene = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=75.0, cycles=3, steps=1600)
    res = mm.simulate(scene, clean, DENSE)
    assert res.status == 0
    ends = np.cumsum([s.steps for s in scene.segments])
    np.testing.assert_allclose(res["q_kPa"][ends], [75.0, -75.0] * 3 + [75.0], rtol=1e-3)
    ea = res["eps_axial_pct"]
    assert np.max(np.abs(ea)) < 2.0
    # so close to the strength every extension slides again, and the sample ratchets
    # towards extension, by less each cycle (measured: -0.0067 % then -0.0041 % at the
    # extensions; the compressions lag the same)
    ratchet = [ea[ends[i + 2]] - ea[ends[i]] for i in (1, 3)]
    assert -1e-2 < ratchet[0] < 0 and 0 < ratchet[1] / ratchet[0] < 0.75
    assert _dissipation_ok(res)


def test_stress_cycles_past_the_extension_strength_are_refused(clean):
    """q = +-80 kPa asks for more than the extension strength, which the first
    compression does not raise (the strength is set by tan phi_p, not by the contacts'
    hardening). The run stops as SINGULAR in the first extension, where the
    strain-controlled test of the same sample levels off. It used to go on (D12 of
    docs/stability.md): the contacts past their friction were taken as elastic, and the
    sample reached -80 kPa and shook down."""
    ext = mm.simulate(S.drained_triaxial(100.0, -3.0, steps=800), clean, DENSE)
    plateau = float(ext["q_kPa"].min())
    assert -79.0 < plateau < -76.0
    scene = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=80.0, cycles=3, steps=1600)
    res = mm.simulate(scene, clean, DENSE, refine=0)
    assert res.status == itg.SINGULAR
    ends = np.cumsum([s.steps for s in scene.segments])
    assert ends[0] < res.failed_step < ends[1]  # in the first extension
    # the stress-controlled test stops within one step (0.65 kPa) of the strain-controlled
    # plateau
    assert plateau - 0.01 * abs(plateau) < res["q_kPa"].min() < plateau + 0.01 * abs(plateau)
    assert _dissipation_ok(res)


def test_strain_and_stress_targets_are_reached(dense_triaxial, stress_cycles):
    """Absolute targets are met at the end of each segment: 20 % axial strain, and
    +-50 kPa at every reversal of the stress cycles (both Heun stages aim at the
    increment fixed at the start of the step)."""
    assert dense_triaxial["eps_axial_pct"][-1] == pytest.approx(20.0, abs=1e-3)
    scene, res = stress_cycles
    ends = np.cumsum([s.steps for s in scene.segments])
    np.testing.assert_allclose(np.abs(res["q_kPa"][ends]), 50.0, rtol=1e-3)


# ------------------------------------------------------------------ low stress
def test_near_zero_mean_stress_clean(clean, dense_triaxial):
    """Clean sand from p0 = 1 kPa: completes, finite; the peak stress ratio is that of
    100 kPa within 25 % (e_c is higher at low p', so a little higher) and G0 scales as
    p'^n (eq. 3), i.e. G0(1 kPa) / G0(100 kPa) = 0.01 ** n. At 1 kPa the peak comes at
    0.27 % axial strain, so it needs finer steps than the default 0.2 % per step (there
    the peak ratio was 2.7 % high before D11's fix and is 7.5 % low after it; 400 steps
    are converged to 1e-5)."""
    res = mm.simulate(S.drained_triaxial(1.0, 20.0, steps=400), clean, DENSE)
    assert res.status == 0
    assert all(np.all(np.isfinite(v)) for v in res.columns.values())
    low, high = res["stress_ratio"].max(), dense_triaxial["stress_ratio"].max()
    assert high <= low < 1.25 * high
    n = mm.to_public(clean)["n_exp"]
    ratio = res["G_MPa"][0] / dense_triaxial["G_MPa"][0]
    assert ratio == pytest.approx(0.01**n, rel=1e-6)


def test_unconfined_compression_of_grouted_sand_to_failure(grout):
    """Grouted sand at zero confinement (p0 = 0): finite stiffness from the bonds
    alone; q rises to a peak within a few percent, then falls below half of it as the
    bonds break, and the bond ratio never increases. With no confinement left the
    broken sample dilates without bound (it falls apart): the run either completes or
    ends with the documented VOID_RATIO refusal, and only after q has fallen below a
    tenth of its peak, at more than 10 % strain."""
    res = mm.simulate(S.unconfined(30.0), grout, GROUTED)
    assert res.status in (0, itg.VOID_RATIO), res.message
    q, ea, bond = res["q_kPa"], res["eps_axial_pct"], res["bond_ratio"]
    if res.status == itg.VOID_RATIO:
        assert ea[-1] > 10.0 and q[-1] < 0.1 * q.max()
    assert res["p_kPa"][0] == 0.0 and np.isfinite(res["G_MPa"][0]) and res["G_MPa"][0] > 0
    i = int(np.argmax(q))
    assert 0.1 < ea[i] < 5.0
    assert q[-1] < 0.5 * q[i]
    assert np.all(np.diff(bond) <= 0) and bond[-1] < bond[0]
    # damage softens G while the sample carries load; once q is below a tenth of its
    # peak (12.97 % strain; measured) the broken sample falls apart and G, from the
    # contact forces of a dilating skeleton, is no longer monotonic (it rises from 8 to
    # 23 MPa at 18.5-19 %, q at 2 % of the peak, with the 20 % saturation fade)
    j = i + int(np.argmax(q[i:] < 0.1 * q[i])) if np.any(q[i:] < 0.1 * q[i]) else len(q)
    assert j > i + 10
    assert np.all(np.diff(res["G_MPa"][i:j]) <= 1e-9 * res["G_MPa"][0])


# ------------------------------------------------------------------ extension
def test_extension_opens_contacts_and_damages_bonds_through_beta(grout):
    """Drained extension of grouted sand: the axial stress goes into tension, carried
    by the bonds, until a contact's cohesive force f_n + f_ad reaches 0 (a documented
    refusal, in real tension). The opening term beta of eq. 17 damages bonds: with
    beta = 40 the bond ratio is lower than with beta = 0 at the same step."""
    scene = S.drained_triaxial(100.0, -5.0)
    res = mm.simulate(scene, grout, GROUTED)
    assert res.status == itg.CONTACT_LOST
    # a real failure: twice the steps meet it at the same strain, so simulate's
    # refinement returns the first run as it was
    n = bonded_default_steps(scene)
    assert "refined_from" not in res.settings and res.settings["steps"] == n
    assert res["sigma_axial_kPa"][-1] < 0  # the sample is in tension at failure
    assert res["q_kPa"].min() < -100.0
    # (refine=0: at the same steps, so that row k is the same strain in both; refined,
    # the beta = 0 run went to 4 times the steps and its row k to a quarter the strain)
    no_beta = mm.simulate(
        S.drained_triaxial(100.0, -5.0),
        mm.material("fontainebleau", "intra-j-0.175", beta=0.0),
        GROUTED,
        refine=0,
    )
    assert no_beta.settings["steps"] == n
    k = len(res["bond_ratio"]) - 1
    np.testing.assert_allclose(no_beta["eps_axial_pct"][: k + 1], res["eps_axial_pct"])
    assert len(no_beta["bond_ratio"]) > k + 1  # without opening damage it lasts longer
    assert res["bond_ratio"][k] < no_beta["bond_ratio"][k] - 0.005
    assert np.all(np.diff(res["bond_ratio"]) <= 0)


def test_clean_extension_reaches_failure_at_the_friction_angle_of_compression(
    clean, dense_triaxial
):
    """Clean dense sand in drained extension completes; its largest mobilised friction
    angle is that of compression within 3 degrees, and q/p' levels off."""
    res = mm.simulate(S.drained_triaxial(100.0, -5.0), clean, DENSE)
    assert res.status == 0
    assert np.all(res["q_kPa"][1:] < 0) and np.all(res["sigma_axial_kPa"] > 0)
    assert abs(res["phi_mob_deg"].max() - dense_triaxial["phi_mob_deg"].max()) < 3.0
    eta = res["stress_ratio"]
    assert abs(eta[-1] - eta[-11]) < 0.01 * abs(eta[-1])
    assert _dissipation_ok(res)


# ------------------------------------------------------------------ bonds fully broken
def _unload_then_shear():
    """Isotropic unloading 800 -> 50 kPa (contacts open: rho = beta * opening), then
    drained compression to 10 % (an axisymmetric scene built from segments)."""
    unload = S.Segment((S.Row("sig_a", 0.05, True), S.Row("sig_r", 0.05, True)), 60)
    shear = S.Segment((S.Row("eps_a", 0.10, True), S.Row("sig_r", 0.0)), N - 60, 2.0)
    return S.Scene("unload-shear", True, (0.8, 0.8), (unload, shear))


def test_fully_damaged_adhesion_tends_to_clean_sand(clean):
    """When the bonds are broken (bond ratio -> 0) the grouted sample responds as clean
    sand on the same path: q, eps_v and G within 1 %; with more bond left the gap is
    larger (the limit is approached, not jumped to)."""
    scene = _unload_then_shear()
    ref = mm.simulate(scene, clean, GROUTED)
    gaps = {}
    for beta in (100.0, 300.0):
        res = mm.simulate(scene, mm.material("fontainebleau", "intra-j-0.175", beta=beta), GROUTED)
        assert res.status == 0 and ref.status == 0
        gaps[beta] = {
            k: abs(res[k][-1] / ref[k][-1] - 1.0) for k in ("q_kPa", "eps_vol_pct", "G_MPa")
        }
        gaps[beta]["bond"] = res["bond_ratio"][-1]
    assert gaps[300.0]["bond"] < 1e-6
    assert all(gaps[300.0][k] < 0.01 for k in ("q_kPa", "eps_vol_pct", "G_MPa"))
    assert gaps[100.0]["bond"] > 1e-3
    assert all(gaps[100.0][k] > gaps[300.0][k] for k in ("q_kPa", "eps_vol_pct", "G_MPa"))


# ------------------------------------------------------------------ precision
# float32 agrees with float64 within PRECISION_RTOL of each curve's largest magnitude on
# these paths (docs/stability.md section 3: 1e-7 to 1.4e-3 in session 23; a grouted
# sample far past its peak does not, test_float32_fails_far_past_a_grouted_peak).
PRECISION_RTOL = 5e-3


@pytest.mark.parametrize(
    "case", ["dense-drained", "grouted-drained", "loose-undrained", "oedometer-unload"]
)
def test_float32_agrees_with_float64(case, clean, grout, dense_triaxial, grouted_triaxial):
    import jax.numpy as jnp

    scene, mat, e0, ref = {
        "dense-drained": (S.drained_triaxial(100.0, 20.0, steps=N), clean, DENSE, dense_triaxial),
        "grouted-drained": (
            S.drained_triaxial(100.0, 20.0, steps=N),
            grout,
            GROUTED,
            grouted_triaxial,
        ),
        "loose-undrained": (S.undrained_triaxial(100.0, 20.0), clean, 0.85, None),
        "oedometer-unload": (S.oedometer(10.0, 400.0, 50.0, steps=N // 2), clean, 0.7, None),
    }[case]
    ref = ref or mm.simulate(scene, mat, e0, rule=CHEAP)
    if mat.grout.fad0 > 0:  # (float32 past a grouted peak is not reliable: it says so)
        with pytest.warns(UserWarning, match="float32 is not reliable for grouted sand"):
            single = mm.simulate(scene, mat, e0, dtype=jnp.float32, rule=CHEAP)
    else:
        single = mm.simulate(scene, mat, e0, dtype=jnp.float32, rule=CHEAP)
    assert single.status == ref.status == 0
    assert single["q_kPa"].dtype == np.float64  # user columns are float64 either way
    floors = {"eps_vol_pct": 1e-2, "eps_axial_pct": 1e-2, "bond_ratio": 1e-2}
    for col in (
        "q_kPa",
        "p_kPa",
        "eps_vol_pct",
        "eps_axial_pct",
        "G_MPa",
        "void_ratio",
        "bond_ratio",
    ):
        a, b = ref[col], single[col]
        scale = max(float(np.max(np.abs(a))), floors.get(col, 0.0))
        assert np.max(np.abs(a - b)) <= PRECISION_RTOL * scale, col


def test_simulate_computes_in_float64_whatever_jax_defaults_to(grout):
    # An unconfined grouted test to 30 % in float32 (JAX's default without its 64-bit
    # types, what mm.simulate took until session 23) ended at q = 62 MPa with status 0,
    # against 146 kPa in float64: mm.simulate computes in float64 within
    # jax.enable_x64(True) and leaves JAX's configuration as it was
    import jax

    scene = S.unconfined(30.0)
    ref = mm.simulate(scene, grout, GROUTED)
    with jax.enable_x64(False):
        res = mm.simulate(scene, grout, GROUTED)
        assert not jax.config.jax_enable_x64
    assert ref.status == res.status == 0
    np.testing.assert_array_equal(res["q_kPa"], ref["q_kPa"])
    assert res["q_kPa"][-1] < 0.2 * res["q_kPa"].max()  # the bonds broken, unconfined


@pytest.mark.xfail(
    strict=True,
    reason="float32 is not reliable far past a grouted peak (docs/stability.md section 3)",
)
def test_float32_fails_far_past_a_grouted_peak(grout):
    import jax.numpy as jnp

    scene = S.unconfined(30.0)
    ref = mm.simulate(scene, grout, GROUTED)
    with pytest.warns(UserWarning, match="float32 is not reliable for grouted sand"):
        single = mm.simulate(scene, grout, GROUTED, dtype=jnp.float32)
    assert np.max(np.abs(single["q_kPa"] - ref["q_kPa"])) <= PRECISION_RTOL * ref["q_kPa"].max()


# float32 isotropic paths once slid on round-off shear forces (eps_v -7.2 % after
# 10 -> 1000 -> 10 kPa); contact.shear_force now treats them as none.
def test_float32_isotropic_load_unload_is_elastic_and_reversible(clean):
    """Isotropic stress gives no tangential contact force, so no sliding: no plastic
    work, and loading then unloading to the start returns the strain to 0."""
    import jax.numpy as jnp

    scene = S.isotropic(10.0, 1000.0, 10.0, steps=N // 2)
    for dtype in (jnp.float64, jnp.float32):
        res = mm.simulate(scene, clean, 0.6, dtype=dtype)
        assert res.status == 0
        assert np.max(res["w_plastic_kPa"]) < 1e-6
        assert abs(res["eps_vol_pct"][-1]) < 1e-3


# ------------------------------------------------------------------ refinement
def test_soft_contacts_follow_the_converged_path_at_coarse_steps():
    """D8 / D11: with k_p0 at 1 % of the preset, 50 Heun steps of a compression at 50 kPa
    drove the axial stress into tension (q -57 kPa, a contact opened at step 11). The
    cause was the first step from the isotropic state: a contact without a shear force
    took it elastically, although it sits on the apex of its yield cone. Now q rises
    from the first step and 20 and 50 steps follow the converged path."""
    pub = mm.to_public(mm.material())
    soft = mm.with_public(mm.material(), {"k_p0": 0.01 * pub["k_p0"]})
    runs = {
        n: mm.simulate(S.drained_triaxial(50.0, 20.0, steps=n), soft, 0.65, refine=0)
        for n in (20, 50, 800)
    }
    fine = runs[800]
    for n in (20, 50):
        res = runs[n]
        assert res.status == 0 and "refined_from" not in res.settings
        assert np.all(np.diff(res["q_kPa"]) > 0)  # a loose sample hardens throughout
        q_ref = np.interp(res["eps_axial_pct"], fine["eps_axial_pct"], fine["q_kPa"])
        assert np.max(np.abs(res["q_kPa"] - q_ref)) < 0.01 * fine["q_kPa"].max()
        assert abs(res["eps_vol_pct"][-1] - fine["eps_vol_pct"][-1]) < 0.02 * abs(
            fine["eps_vol_pct"][-1]
        )


@pytest.mark.parametrize("case", ["contact lost", "singular", "void ratio"])
def test_a_stopped_run_ends_with_the_last_state_the_model_admits(case):
    """A stopped run's rows end with the last state the model admits. A refused step
    leaves the state as it was, and its frame, a copy of that row, used to be written
    after it: the CSV's last two rows were the same state under two step numbers (found
    in session 16's review). Where the step was refused (singular: the stress cycles
    past the extension strength) its start state is the last row, failed_step - 1;
    where its start state failed the check itself (a contact in tension, a void ratio
    out of range) that state was the last row (sigma_a < 0 of clean sand; e = -1 and q
    = 8e32 kPa after an overshooting step, the summary's peak q): now the one before
    it, failed_step - 2."""
    if case == "contact lost":  # the coarse cycles of the next test: tension at step 4
        scene = S.cyclic_triaxial(100.0, 0.5, cycles=10, steps=100)
        status = itg.CONTACT_LOST
    elif case == "singular":  # stress cycles past the extension strength
        scene = S.cyclic_triaxial(
            100.0, control="stress", q_amplitude_kpa=90.0, cycles=1, steps=400
        )
        status = itg.SINGULAR
    else:  # a dense packing pressed to 1 GPa: e below 0.16 at step 5
        scene = S.isotropic(100.0, 1e6, steps=20)
        status = itg.VOID_RATIO
    e0 = 0.2 if case == "void ratio" else DENSE
    res = mm.simulate(scene, mm.material(), e0, refine=0)
    assert res.status == status and res.failed_step > 2
    kept = res.failed_step - (1 if status == itg.SINGULAR else 2)
    rows = np.column_stack([res[k] for k in res.columns if k != "step"])
    assert len(rows) == kept + 1 and np.all(res["step"] == np.arange(kept + 1))
    assert np.any(rows[-1] != rows[-2]) and np.all(np.isfinite(rows))
    # every row a state the model admits (clean sand: no principal stress in tension)
    assert np.all(res["void_ratio"] >= E_MIN_PACKING)
    assert np.all(res["sigma_axial_kPa"] > 0) and np.all(res["sigma_radial_kPa"] > 0)


def test_an_overshooting_coarse_step_is_refined_by_simulate():
    """Ten strain cycles of +-0.5 % in 82 steps (2 per quarter cycle): at the first
    reversal the explicit step overshoots into tension (sigma_a < 0, a contact opens at
    step 4); simulate runs the test again with twice the steps, which complete, and says
    so."""
    scene = S.cyclic_triaxial(100.0, 0.5, cycles=10, steps=100)
    n = sum(seg.steps for seg in scene.segments)
    coarse = mm.simulate(scene, mm.material(), DENSE, refine=0)
    assert coarse.status == itg.CONTACT_LOST and coarse.failed_step == 4
    # (its rows end before the state in tension)
    assert len(coarse["q_kPa"]) == 3 and np.all(coarse["sigma_axial_kPa"] > 0)
    res = mm.simulate(scene, mm.material(), DENSE)
    assert res.ok and res.settings["steps"] == 2 * n and res.settings["refined_from"] == n
    assert f"{n} stopped at step 4" in res.message and "doubled" in res.message
    assert len(res["q_kPa"]) == 2 * n + 1 and np.all(res["sigma_axial_kPa"] > 0)
    assert np.max(np.abs(res["eps_axial_pct"])) == pytest.approx(0.5, rel=1e-3)
    with pytest.raises(ValueError, match="refine=-1 is not allowed"):
        mm.simulate(scene, mm.material(), DENSE, refine=-1)


def test_stress_driven_step_past_a_limit_point_is_refused(clean):
    """D9: the same cycles at 31 steps per half cycle crossed to a spurious branch and
    reported success (eps_a +17 % at q = -80 kPa). A stress-driven step with negative
    second-order work is now refused (SINGULAR) and the state kept, so the run stops
    with bounded strains at the reversal it could not follow; strain-driven softening
    is never refused (the dense triaxial of this module runs past its peak)."""
    scene = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=80.0, cycles=3, steps=400)
    res = mm.simulate(scene, clean, DENSE, refine=0)
    assert res.status == itg.SINGULAR
    ends = np.cumsum([s.steps for s in scene.segments])
    assert res.failed_step > ends[0]  # the first loading and unloading are followed
    q = res["q_kPa"]
    assert np.all(q[1:] <= 80.0 + 1e-6) and np.all(q >= -80.0 - 1e-6)
    assert _dissipation_ok(res)
    # no step of the run moved to a compressive strain under an extension load
    assert not np.any((res["eps_axial_pct"] > 1.0) & (q < 0))


@pytest.fixture(scope="module")
def peak_3d(clean):
    """The strain-controlled peak q of the sample of the D12 test (e0 0.57, gauss-6x12)."""
    strain = mm.simulate(S.drained_triaxial(100.0, 5.0, steps=200), clean, 0.57, rule="gauss-6x12")
    return float(np.max(strain["q_kPa"]))


@pytest.mark.parametrize("steps", [50, 200])
def test_stress_controlled_compression_past_the_strength_is_refused(clean, peak_3d, steps):
    """D12 (docs/stability.md, found in session 15): a stress-controlled compression that
    asks for more than the strength (the axial stress from 100 to 800 kPa, the others
    held) went on to q = 700 kPa with eps_a 1.4 %, status 0, where the strain-controlled
    test of the same sample peaks at 325 kPa. Past the peak the plastic solution of a
    step reverses every sliding contact, and the active set took them all as elastic:
    the sample stiffened, with contacts carrying up to 1.56 times their friction. Such
    a stress-driven step is now refused (no consistent active set, or a contact past
    its friction at its start or, since session 17, at its end), so the run stops at
    its last state below the peak, within one step (700 kPa / steps) of it. (Before the
    end check it stopped one step later, past the peak: 336 kPa at 50 steps.)"""
    peak = peak_3d
    scene = S.mixed_path(100.0, [{"steps": steps, "sigma_11_kpa": 800.0}])
    # (the rule of peak_3d: a mixed path's default is a finer one)
    res = mm.simulate(scene, clean, 0.57, rule="gauss-6x12", refine=0)
    assert res.settings["rule"] == "gauss-6x12"
    assert res.status == itg.SINGULAR
    assert peak - 700.0 / steps - 1.0 < np.max(res["q_kPa"]) < peak + 1.0


def test_an_oedometer_from_an_isotropic_start_on_a_soft_slip_is_not_refused():
    """D12's active-set check refused this oedometer as SINGULAR at its first step, at
    q = 0 (fuzz pool case 71 of docs/stability.md section 1, session 24: a sand with
    stiff elastic contacts and a soft sliding stiffness, k_t0 / k_p0 about 380). Every
    contact sits on the apex of its yield cone: pass 1 slides all of them, their soft
    slip reverses their shear increments, and the elastic solution without them loads
    them all again. No consistent active set, as past a limit point, but with every
    contact far from its friction. Only a dropped contact whose shear force is above
    half its friction counts now; the stops of D12 (the tests around this one) are the
    same to every digit shown in docs/stability.md."""
    sand = {
        "d50_mm": 0.5541, "k_n0": 461000.0, "k_t0": 388900.0, "k_p0": 1020.5,
        "n_exp": 0.351, "g_grain_mpa": 6471.5, "e_ref": 1.1209, "p_ref_kpa": 3.885,
        "lambda_csl": 0.0176, "phi_mu_deg": 29.77, "phi_0_deg": 34.99, "m": 0.4543,
    }  # fmt: skip
    soft = mm.with_public(mm.material(), sand)
    res = mm.simulate(S.oedometer(19.9, 63.1, steps=40), soft, 0.827, refine=0)
    assert res.status == 0
    assert res["sigma_axial_kPa"][-1] == pytest.approx(63.1)
    assert np.all(np.diff(res["eps_axial_pct"]) > 0)
    assert np.all(np.abs(res["eps_radial_pct"]) < 1e-12)
    # K0 loading: the radial stress grows with the axial one, and stays below it
    sr = res["sigma_radial_kPa"]
    assert np.all(np.diff(sr) > 0) and np.all(sr[1:] < res["sigma_axial_kPa"][1:])
    assert _dissipation_ok(res)


def test_grouted_stress_controlled_compression_stops_near_the_strength(grout):
    """D12 with bonds: the axial stress of grouted sand raised to 3 MPa (q = 3000 kPa,
    the radial stress held) went on to the target with status 0 (q 2900 kPa against a
    strain-controlled peak of 1439 kPa). It now stops as SINGULAR. Bond damage enters
    each step explicitly, outside the tangent that shows the limit point, so it stops
    later than clean sand does: measured 1537.5 kPa at 400 steps (+6.9 %) and 1490.6 at
    1600 (+4.1 %)."""
    triaxial = S.drained_triaxial(100.0, 5.0, steps=400)
    strain = mm.simulate(triaxial, grout, GROUTED, rule="axisym-32")
    peak = float(np.max(strain["q_kPa"]))
    scene = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=3000.0, cycles=1, steps=400)
    res = mm.simulate(scene, grout, GROUTED, refine=0, rule="axisym-32")
    assert res.status == itg.SINGULAR and res.failed_step < scene.segments[0].steps
    assert peak < np.max(res["q_kPa"]) < 1.1 * peak


@pytest.fixture(scope="module")
def strengths_200(clean):
    """The strain-controlled compression peak and extension plateau q (kPa) of the dense
    sample at 200 kPa, 800 steps each (the same for every steps of the test below)."""
    comp = mm.simulate(S.drained_triaxial(200.0, 10.0, steps=800), clean, DENSE)
    ext = mm.simulate(S.drained_triaxial(200.0, -10.0, steps=800), clean, DENSE)
    return float(comp["q_kPa"].max()), float(ext["q_kPa"].min())


@pytest.mark.parametrize("steps", [100, 400])
def test_stress_control_close_to_the_strength_is_not_refused(clean, strengths_200, steps):
    """The other side of D12's refusal: a stress-controlled compression to 0.97 of the
    strain-controlled peak completes (here as the first quarter of a cycle whose
    extension, to -0.97 of the compression peak, is beyond the extension strength and
    stops at its last state before it, within one step), and stress cycles at 0.9 of the
    extension strength complete (measured at 200 kPa: peak 653.6 kPa, extension
    -154.7 kPa). Before session 17 the extension stopped one step later, past the
    strength (-181.1 kPa at 100 steps)."""
    peak, plateau = strengths_200
    scene = S.cyclic_triaxial(200.0, control="stress", q_amplitude_kpa=0.97 * peak, steps=steps)
    res = mm.simulate(scene, clean, DENSE, refine=0)
    ends = np.cumsum([s.steps for s in scene.segments])
    assert res.status == itg.SINGULAR and ends[0] < res.failed_step < ends[1]
    assert res["q_kPa"][ends[0]] == pytest.approx(0.97 * peak, rel=1e-3)
    one_step = 2 * 0.97 * peak / scene.segments[1].steps
    assert plateau < res["q_kPa"].min() < plateau + one_step
    amp = 0.9 * abs(plateau)
    cycles = S.cyclic_triaxial(200.0, control="stress", q_amplitude_kpa=amp, cycles=2, steps=steps)
    res = mm.simulate(cycles, clean, DENSE, refine=0)
    assert res.status == 0 and res["q_kPa"].min() == pytest.approx(-amp, rel=1e-3)


def test_compression_stops_where_a_grain_would_have_more_than_12_contacts():
    """The packing relation n_c = 13.28 - 8 e gives a grain more than 12 contacts below
    e = 0.16, more than a sphere can have among spheres of its size (the model's grains);
    an initial e0 there is refused (packing.check_void_ratio), and since session 17 a
    run that gets there stops with VOID_RATIO. Isotropic compression of dense sand to
    10 GPa completed with e = 0.027 (n_c 13.06); 1 GPa (e 0.32) completes. (Since
    session 22 a scene's stresses are at most 1 GPa: contacts four times softer take
    the sample below e = 0.16 there.)"""
    with pytest.raises(ValueError, match="stress_end_kpa=10000000.0 is not allowed"):
        S.isotropic(100.0, 1e7)
    soft = mm.material(k_n0=27000.0 / 4, k_t0=13500.0 / 4)
    res = mm.simulate(S.isotropic(100.0, 1e6), soft, DENSE)
    assert res.status == itg.VOID_RATIO and "[0.16, 1.66)" in res.message
    e = res["void_ratio"]
    # the rows end before the state refused (e < 0.16, whose row used to be the last),
    # with the last state the model admits
    assert np.all(e >= 0.16) and e[-1] < 0.17 and len(e) == res.failed_step - 1
    ok = mm.simulate(S.isotropic(100.0, 1e6), mm.material(), DENSE)
    assert ok.status == 0 and ok["void_ratio"].min() == pytest.approx(0.321, abs=1e-3)


#: seed 29's fuzz case 145 (docs/stability.md section 1, session 29): a bonded sand
SEED29_CASE145 = {
    "d50_mm": 0.205993,
    "k_n0": 30823.51,
    "k_t0": 28072.59,
    "k_p0": 5239.929,
    "n_exp": 0.670557,
    "g_grain_mpa": 10524.79,
    "e_ref": 0.717322,
    "p_ref_kpa": 38.2882,
    "lambda_csl": 0.0675775,
    "phi_mu_deg": 22.76451,
    "phi_0_deg": 23.02747,
    "m": 0.430317,
    "fad0_n": 0.00528759,
    "xi": 44.13283,
    "eta_b_mm": 0.000403099,
    "delta_b_mm": 0.000759116,
    "beta": 82.48453,
}


def _bonded_mixed_case(params, e0, sigma0_kpa, *segments):
    """A fuzz case's mixed path with its parameters (to 6-7 digits), on simulate's rule
    for it (gauss-24x96), float64, the steps as given (``refine=0``)."""
    mat = mm.from_public(params, mm.material("fontainebleau", "intra-j-0.175"))
    return mm.simulate(S.mixed_path(sigma0_kpa, list(segments)), mat, e0, refine=0)


def test_a_held_shear_stress_past_its_strength_stops_and_never_reverses_its_strain():
    """Seed 29's fuzz case 145 (D13 of docs/stability.md): a mixed path whose shear
    stress is held at +217.8 kPa while the breaking bonds lower the strength. On
    gauss-24x96 the shear strain reversed to -12.4 % at the end and the run completed:
    past the loss of control of the held directions the explicit step had crossed to
    a spurious branch of its linearised problem. Now the step that crosses it is
    refused (integrator._lost_control) and the run stops as SINGULAR, where the shear
    strain has grown under the held stress."""
    # segment 1 shears to eps_12 1.03 % (sigma_12 then 217.8 kPa); segment 2 unloads
    # eps_11 and raises sigma_33 with sigma_22 and sigma_12 held
    res = _bonded_mixed_case(
        SEED29_CASE145,
        0.713434,
        366.1651,
        {"steps": 80, "eps_11_pct": 0.728914, "eps_12_pct": 1.029474},
        {"steps": 80, "eps_11_pct": -0.144186, "sigma_33_kpa": 619.6464},
    )
    held = np.asarray(res["sigma_12_kPa"][80:], float)
    assert np.allclose(held, held[0]) and held[0] > 200.0  # (the shear stress is held)
    assert res.status == itg.SINGULAR
    # the stop is in segment 2, past a growth of the shear strain under its held stress
    eps_12 = np.asarray(res["eps_12_pct"][80:], float)
    assert 20 < eps_12.size - 1 < 80
    assert np.all(np.diff(eps_12) > 0.0) and eps_12[-1] > 3.0


SEED0_CASE60 = {
    "d50_mm": 0.108141,
    "k_n0": 146847.7,
    "k_t0": 67653.97,
    "k_p0": 36765.39,
    "n_exp": 0.313731,
    "g_grain_mpa": 37945.32,
    "e_ref": 0.8640806,
    "p_ref_kpa": 3.831678,
    "lambda_csl": 0.06520195,
    "phi_mu_deg": 41.96656,
    "phi_0_deg": 38.10235,
    "m": 0.609976,
    "fad0_n": 0.000308197,
    "xi": 18.1164,
    "eta_b_mm": 0.0004089971,
    "delta_b_mm": 0.0002999004,
    "beta": 61.09733,
}


def test_a_held_stress_whose_strain_only_the_floor_on_h_sets_is_refused():
    """Seed 0's fuzz case 60 (D15 of docs/stability.md): a bonded mixed path sheared by
    eps_11 and eps_12 with the other stresses held, then eps_11 driven back and
    sigma_33 lowered with sigma_22 and sigma_12 held. At extension failure the shear
    strain and the lateral strains ran away under the held stresses (eps_12 1.08 to
    297 %, eps_22 to +4986 %) and the run completed: the step's strain was set by the
    floor on the contacts' plastic modulus (contact.H_FLOOR), which has no finite
    limit. Now the step is refused (integrator._set_by_the_floor) and the run stops
    as SINGULAR before any of it."""
    res = _bonded_mixed_case(
        SEED0_CASE60,
        0.8001535,
        68.74502,
        {"steps": 400, "eps_11_pct": 2.790373, "eps_12_pct": 1.084059},
        {"steps": 400, "eps_11_pct": -0.3361742, "sigma_33_kpa": 60.6711},
    )
    assert res.status == itg.SINGULAR
    for comp in ("11", "22", "33", "12"):  # (no strain ran away before the stop)
        assert np.max(np.abs(res[f"eps_{comp}_pct"])) < 10.0
    assert res.failed_step > 400  # (segment 1, strain-driven in eps_11 and eps_12, runs)


def _strain_segment_then_stress(seg: dict, steps: int = 200):
    """A 3D strain-driven segment ``seg`` from 100 kPa, then a stress-driven one (sigma_33
    to 120 kPa), which gives the whole programme the checks of stress control."""
    return S.mixed_path(100.0, [{"steps": steps, **seg}, {"steps": 20, "sigma_33_kpa": 120.0}])


def _runs_its_strain_segment_as_unchecked(seg: dict, rule=None, steps: int = 200):
    scene = _strain_segment_then_stress(seg, steps)
    assert scene.stress_controlled
    cfg = mm.config_for(scene, mm.material(), rule=rule)
    checked, unchecked = (
        mm.make_simulator(scene, c)(mm.material(), DENSE)
        for c in (cfg, dataclasses.replace(cfg, stress_control=False))
    )
    # the strain segment is not refused, and its path is the one without the checks
    assert np.all(np.asarray(checked["status"][: steps + 1]) == 0)
    for name in ("sigma", "eps", "q", "eps_vol"):
        a, b = (np.asarray(r[name][: steps + 1]) for r in (checked, unchecked))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_the_loss_of_control_check_leaves_a_pure_strain_step_alone():
    """D13's check (integrator._lost_control) skips a step without a stress row: under
    pure strain control its matrix is singular where the compliance is (an infinitely
    stiff mode), which this strain path passes at step 150 of 200 on simulate's rule
    (gauss-24x96), where the check refused it."""
    _runs_its_strain_segment_as_unchecked(
        {
            "eps_11_pct": 1.0,
            "eps_22_pct": -0.3,
            "eps_33_pct": -0.3,
            "eps_23_pct": 0.0,
            "eps_13_pct": 0.0,
            "eps_12_pct": 5.0,
        }
    )


def test_the_loss_of_control_check_follows_the_symmetric_path_through_a_bifurcation():
    """D13's check is made on the Voigt vectors the programme's symmetries leave
    unchanged: simple shear at a held sigma_33 passes D10's bifurcation into the
    sigma_11 - sigma_22 mode, where the check on every vector refused it (gauss-8x32:
    step 10 of 200), and the symmetric path goes on, as without the check."""
    _runs_its_strain_segment_as_unchecked(
        {
            "eps_11_pct": 0.0,
            "eps_22_pct": 0.0,
            "eps_23_pct": 0.0,
            "eps_13_pct": 0.0,
            "eps_12_pct": 5.0,
        },
        rule="gauss-8x32",
    )


def test_the_loss_of_control_check_leaves_a_step_of_pure_strain_on_the_symmetric_subspace():
    """The strain path above with sigma_13 and sigma_23 held (at zero) instead of their
    strains: the same path by the mirror symmetry, whose check is on the Voigt vectors
    that mirror-3 leaves unchanged, where those rows have no stress part. The step is
    under pure strain control there and is not checked; counted as stress rows, the
    check refused it at step 151 of 200 (gauss-24x96)."""
    seg = {"eps_11_pct": 1.0, "eps_22_pct": -0.3, "eps_33_pct": -0.3, "eps_12_pct": 5.0}
    assert _strain_segment_then_stress(seg).symmetries == ("mirror-3",)
    _runs_its_strain_segment_as_unchecked(seg)


@pytest.mark.xfail(
    strict=True,
    reason=(
        "a small shear stress held while the sample is compressed to its critical state "
        "is a near-singular control that D13's check does not see (its determinant comes "
        "within 2.6e-7 of zero and keeps its sign): the shear strain's sign depends on "
        "the steps (grouted: -0.25 % at 200 steps, +0.10 % at 800 on gauss-12x48, "
        "-0.31 and +0.27 % on simulate's gauss-24x96; "
        "docs/stability.md D13, session 30's audit; found, not fixed)"
    ),
)
def test_a_small_held_shear_stress_at_the_critical_state_converges_in_the_steps(grout):
    ends = []
    for steps in (200, 800):
        scene = S.mixed_path(
            100.0, [{"steps": 50, "sigma_12_kpa": 10.0}, {"steps": steps, "eps_11_pct": 5.0}]
        )
        res = mm.simulate(scene, grout, GROUTED, refine=0, rule="gauss-12x48")
        assert res.status == 0
        assert np.allclose(res["sigma_12_kPa"][50:], 10.0)  # (the shear stress is held)
        ends.append(float(res["eps_12_pct"][-1]))
    # converged in the steps: the same sign, and within a fifth of each other
    assert ends[0] * ends[1] > 0 and abs(ends[0] - ends[1]) < 0.2 * abs(ends[1])
