"""Scenes (micromech/scenes.py, MODEL.md section 6): every builder runs with its
defaults, the control rows hold what they promise, and bad input is refused with a
ValueError that names the field."""

import sys

import numpy as np
import pytest

import micromech as mm
from micromech import scenes
from micromech.homogenisation import AXISYM, VOIGT
from micromech.scenes import SCENES, Row, Scene, Segment, build_controls

SIM = sys.modules["micromech.simulate"]  # the package attribute is the function

CLEAN = mm.material()
GROUTED = mm.material("fontainebleau", "intra-j-0.175")
E0 = 0.6
E_GROUTED = mm.void_ratio_from_density_index(0.95)


@pytest.fixture(scope="module")
def default_runs():
    """Every scene of SCENES with its default arguments (grouted sand where clean sand
    is meaningless)."""
    out = {}
    for name, builder in SCENES.items():
        scene = builder()
        mat, e0 = (GROUTED, E_GROUTED) if scene.needs_bonds else (CLEAN, E0)
        out[name] = (scene, mm.simulate(scene, mat, e0))
    return out


@pytest.mark.parametrize("name", list(SCENES))
def test_every_scene_runs_with_its_defaults(default_runs, name):
    scene, res = default_runs[name]
    assert res.status == 0, res.message
    assert res.failed_step is None
    # a scene left at its default steps runs more when bonded (bonded_default_steps)
    # (unconfined compression always is)
    steps = SIM.bonded_default_steps(scene) if scene.needs_bonds else scene.steps
    assert scene.default_steps
    assert len(res["q_kPa"]) == steps + 1 == res.settings["steps"] + 1
    assert scene.steps == scenes.DEFAULT_STEPS[name] or name == "cyclic-triaxial"
    for col, values in res.columns.items():
        assert np.all(np.isfinite(values)), col
    # something happened: strains of at least 0.01 % somewhere
    strain = max(np.max(np.abs(res["eps_axial_pct"])), np.max(np.abs(res["eps_q_pct"])))
    assert strain > 0.01


def test_drained_triaxial_defaults(default_runs):
    _, res = default_runs["drained-triaxial"]
    np.testing.assert_allclose(res["sigma_radial_kPa"], 100.0, rtol=1e-12)
    assert res["eps_axial_pct"][-1] == pytest.approx(20.0, rel=1e-9)
    assert np.all(res["u_kPa"] == 0.0)


def test_oedometer_keeps_radial_strain_zero(default_runs):
    _, res = default_runs["oedometer"]
    assert res["sigma_axial_kPa"][-1] == pytest.approx(400.0, rel=1e-9)
    assert np.max(np.abs(res["eps_radial_pct"])) < 1e-10
    # K0 loading: the radial stress rises with the axial one, below it
    sr = res["sigma_radial_kPa"]
    assert sr[-1] > 2 * sr[0]
    assert np.all(sr[1:] < res["sigma_axial_kPa"][1:])


def test_isotropic_gives_zero_deviator(default_runs):
    _, res = default_runs["isotropic"]
    assert np.max(np.abs(res["q_kPa"])) < 1e-9
    assert res["p_kPa"][-1] == pytest.approx(1000.0, rel=1e-9)
    np.testing.assert_allclose(res["eps_axial_pct"], res["eps_radial_pct"], rtol=1e-10, atol=1e-14)
    assert np.all(np.diff(res["eps_vol_pct"]) > 0)  # compression all the way


def test_constant_p_keeps_p(default_runs):
    _, res = default_runs["constant-p"]
    np.testing.assert_allclose(res["p_kPa"], 100.0, rtol=1e-10)
    assert res["q_kPa"].max() > 50.0


def test_unconfined_has_no_confinement(default_runs):
    _, res = default_runs["unconfined"]
    assert np.max(np.abs(res["sigma_radial_kPa"])) < 1e-9
    assert res["q_kPa"].max() > 10.0  # the bonds carry it


def test_cyclic_triaxial_reverses(default_runs):
    scene, res = default_runs["cyclic-triaxial"]
    ea = res["eps_axial_pct"]
    # the segment ends are the reversal points: +0.5, -0.5, +0.5, ... (percent)
    ends = np.cumsum([s.steps for s in scene.segments])
    targets = [0.5] + [-0.5, 0.5] * 3
    np.testing.assert_allclose(ea[ends], targets, rtol=1e-9, atol=1e-12)
    signs = np.sign(np.diff(ea))
    assert np.count_nonzero(np.diff(signs)) == len(targets) - 1  # six reversals
    # the deviator follows: compression at +0.5 %, extension at -0.5 %
    q = res["q_kPa"]
    assert np.all(q[ends[0::2]] > 0) and np.all(q[ends[1::2]] < 0)
    # hysteresis: the loops dissipate
    assert np.all(np.diff(res["w_plastic_kPa"]) >= -1e-12)
    assert res["w_plastic_kPa"][-1] > 0


def test_stress_controlled_cyclic():
    scene = scenes.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=50.0, cycles=1)
    scene = scene.with_steps(200)
    res = mm.simulate(scene, CLEAN, E0)
    assert res.status == 0
    ends = np.cumsum([s.steps for s in scene.segments])
    np.testing.assert_allclose(res["q_kPa"][ends], [50.0, -50.0, 50.0], rtol=1e-9)


def test_simple_shear_constant_volume(default_runs):
    _, res = default_runs["simple-shear"]
    assert np.max(np.abs(res["eps_vol_pct"])) < 1e-10
    for c in ("11", "22", "33"):
        assert np.max(np.abs(res[f"eps_{c}_pct"])) < 1e-10
    # gamma = 2 eps_12 reaches 10 %
    assert 2 * res["eps_12_pct"][-1] == pytest.approx(10.0, rel=1e-9)
    assert np.max(np.abs(res["sigma_12_kPa"])) > 10.0


def test_mixed_path_runs_and_holds_unnamed_stresses():
    scene = scenes.mixed_path(100.0, [{"steps": 200, "sigma_11_kpa": 180.0}])
    res = mm.simulate(scene, CLEAN, E0, rule="gauss-6x12")  # (the controls, not the rule)
    assert res.status == 0
    assert res["sigma_11_kPa"][-1] == pytest.approx(180.0, rel=1e-9)
    for c in ("22", "33"):
        np.testing.assert_allclose(res[f"sigma_{c}_kPa"], 100.0, rtol=1e-10)
    for c in ("23", "13", "12"):
        assert np.max(np.abs(res[f"sigma_{c}_kPa"])) < 1e-9


def test_mixed_path_rejects_bad_segments():
    with pytest.raises(ValueError, match="sigma_11_pa"):
        scenes.mixed_path(100.0, [{"steps": 10, "sigma_11_pa": 1.0}])
    with pytest.raises(ValueError, match="sigma_22_kpa or eps_22_pct"):
        scenes.mixed_path(100.0, [{"sigma_22_kpa": 1.0, "eps_22_pct": 1.0}])
    with pytest.raises(ValueError, match="at least one segment"):
        scenes.mixed_path(100.0, [])
    with pytest.raises(ValueError, match="sigma0_kpa"):
        scenes.mixed_path([100.0, 100.0], [{"steps": 10}])


def test_with_steps():
    scene = scenes.isotropic(10.0, 400.0, unload_to_kpa=50.0)  # two segments of 60
    s = scene.with_steps(30)
    assert s.steps == 30
    assert [seg.steps for seg in s.segments] == [15, 15]
    assert [seg.rows for seg in s.segments] == [seg.rows for seg in scene.segments]
    assert s.sigma0 == scene.sigma0 and s.name == scene.name
    t = scenes.drained_triaxial(100.0, 20.0).with_steps(77)
    assert t.steps == 77 and t.segments[0].grading == scenes.MONOTONIC_GRADING
    with pytest.raises(ValueError, match="steps=1"):
        scene.with_steps(1)
    # seven segments, of 1, 2, ..., 2 thirteenths: rounded, the first six took 11 of 10
    cyclic = scenes.cyclic_triaxial(cycles=3)
    for n in range(7, 40):
        c = cyclic.with_steps(n)
        assert c.steps == n and min(seg.steps for seg in c.segments) >= 1
        assert [seg.rows for seg in c.segments] == [seg.rows for seg in cyclic.segments]
    assert [seg.steps for seg in cyclic.with_steps(10).segments] == [1, 1, 1, 2, 2, 2, 1]


def test_mirrored_grading_puts_the_small_steps_last():
    """grading -g is grading g read backwards: the step sizes of one are those of the
    other reversed, both add up to the segment; a grading in (-1, 1) is refused."""
    rows = (Row("sig_a", 0.2, True), Row("sig_r", 0.2, True))

    def shares(g):
        scene = Scene("custom", True, (0.1, 0.1), (Segment(rows, 8, g),))
        return build_controls(scene, AXISYM)[4]

    first, last = shares(2.0), shares(-2.0)
    np.testing.assert_allclose(last, first[::-1], rtol=1e-14)
    np.testing.assert_allclose(np.sum(last), 1.0, rtol=1e-14)
    assert last[-1] < last[0] / 10
    with pytest.raises(ValueError, match="grading"):
        shares(0.5)


def test_isotropic_loading_and_unloading_graded_where_p_is_low():
    """Isotropic compression from 10 kPa is graded (small steps where p' is low: first
    when loading, last when unloading), and its default steps have settled: eps_v at
    the default 60 steps is within 0.1 % (RMS over the path, of its range) of 120 steps
    (measured 0.025 %; uniform steps 0.41 %), and a load-unload cycle of clean sand,
    elastic, comes back to within 2e-7 % of zero strain (2.7e-8 %; uniform 1.5e-6 %)."""
    scene = scenes.isotropic(10.0, 1000.0)
    assert scene.segments[0].grading == scenes.MONOTONIC_GRADING
    cycle = scenes.isotropic(10.0, 1000.0, unload_to_kpa=10.0)
    assert [s.grading for s in cycle.segments] == [2.0, -2.0]
    e0 = 0.6
    a = mm.simulate(scene, mm.material(), e0)
    b = mm.simulate(scene, mm.material(), e0, steps=2 * scene.steps)
    ev_a, ev_b = a["eps_vol_pct"], b["eps_vol_pct"][::2]
    rms = np.sqrt(np.mean((ev_a - ev_b) ** 2)) / np.ptp(ev_b)
    assert rms < 1e-3
    back = mm.simulate(cycle, mm.material(), e0)
    assert back.status == 0 and abs(back["eps_vol_pct"][-1]) < 2e-7


def _scene(rows, axisymmetric=True):
    s0 = (0.1, 0.1) if axisymmetric else (0.1, 0.1, 0.1, 0.0, 0.0, 0.0)
    return Scene("custom", axisymmetric, s0, (Segment(tuple(rows), 4),))


def test_build_controls_rejects_dependent_rows():
    with pytest.raises(ValueError, match="not independent"):
        build_controls(_scene([Row("sig_a"), Row("sig_a")]), AXISYM)
    with pytest.raises(ValueError, match="not independent"):
        build_controls(_scene([Row("vol"), Row("vol", 0.01, True)]), AXISYM)
    rows = [
        Row("eps_11"),
        Row("eps_11"),
        Row("sig_33"),
        Row("sig_23"),
        Row("sig_13"),
        Row("sig_12"),
    ]
    with pytest.raises(ValueError, match="not independent"):
        build_controls(_scene(rows, axisymmetric=False), VOIGT)
    # independent rows pass, including mixtures (mean stress and volume)
    A_s, A_e, *_ = build_controls(_scene([Row("mean"), Row("vol")]), AXISYM)
    assert A_s.shape == (4, 2, 2) and A_e.shape == (4, 2, 2)
    with pytest.raises(ValueError, match="'tau'"):
        build_controls(_scene([Row("tau"), Row("sig_r")]), AXISYM)
    with pytest.raises(ValueError, match="'sig_44'"):
        build_controls(_scene(rows[:5] + [Row("sig_44")], axisymmetric=False), VOIGT)


# ---------------------------------------------------------------------- bad input


@pytest.mark.parametrize("e0", [0.0, -0.3, 0.1, 1.66, 1.7, float("nan")])
def test_bad_void_ratio_is_refused(e0):
    with pytest.raises(ValueError, match="e0="):
        mm.simulate(scenes.drained_triaxial(100.0, 1.0, steps=4), CLEAN, e0)


def test_zero_confinement_refused_for_clean_sand():
    seg = scenes.drained_triaxial(100.0, 1.0, steps=4).segments
    with pytest.raises(ValueError, match="p0_kpa=0"):
        mm.simulate(Scene("triaxial", True, (0.0, 0.0), seg), CLEAN, E0)
    scene = scenes.mixed_path([0.0, 100.0, 100.0, 0.0, 0.0, 0.0], [{"steps": 4}])
    with pytest.raises(ValueError, match="sigma0_kpa's normal stress 0 is not allowed"):
        mm.simulate(scene, CLEAN, E0)  # (a mixed path's start is its sigma0_kpa)
    with pytest.raises(ValueError, match="p0_kpa"):
        scenes.drained_triaxial(0.0)
    with pytest.raises(ValueError, match="p0_kpa"):
        scenes.undrained_triaxial(-5.0)


@pytest.mark.parametrize(
    "builder,kwargs,field",
    [
        (scenes.drained_triaxial, {"axial_strain_pct": 0.0}, "axial_strain_pct"),
        (scenes.drained_triaxial, {"steps": 0}, "steps"),
        (scenes.isotropic, {"stress_end_kpa": -1.0}, "stress_end_kpa"),
        (scenes.oedometer, {"unload_to_kpa": 0.0}, "unload_to_kpa"),
        (scenes.cyclic_triaxial, {"cycles": 0}, "cycles"),
        (scenes.cyclic_triaxial, {"control": "stress"}, "q_amplitude_kpa"),
        (scenes.cyclic_triaxial, {"control": "mixed"}, "control"),
        # an amplitude the programme would not use (strain cycles ran where q was asked)
        (
            scenes.cyclic_triaxial,
            {"q_amplitude_kpa": 50.0},
            "q_amplitude_kpa=50.0 is not allowed with control='strain'",
        ),
        (
            scenes.cyclic_triaxial,
            {"control": "stress", "q_amplitude_kpa": 50.0, "mean_pct": 1.0},
            "mean_pct=1.0 is not allowed with control='stress'",
        ),
        (scenes.simple_shear, {"shear_strain_pct": float("inf")}, "shear_strain_pct"),
        (scenes.simple_shear, {"k0": 0.0}, "k0"),
        # counts: whole numbers within the limits (a mistyped count would fill the memory
        # or run for days before anything was written)
        (scenes.drained_triaxial, {"steps": 2.7}, "steps=2.7"),
        (scenes.drained_triaxial, {"steps": True}, "steps=True"),
        (scenes.drained_triaxial, {"steps": 10**11}, "from 1 to 1000000"),
        (scenes.cyclic_triaxial, {"cycles": 10**8}, "cycles=100000000"),
        # an unloading that would load further
        (scenes.oedometer, {"stress_end_kpa": 400.0, "unload_to_kpa": 500.0}, "unload_to_kpa"),
        (scenes.isotropic, {"stress_end_kpa": 400.0, "unload_to_kpa": 400.0}, "unload_to_kpa"),
    ],
)
def test_bad_scene_arguments_name_the_field(builder, kwargs, field):
    with pytest.raises(ValueError, match=field):
        builder(**kwargs)


@pytest.mark.parametrize(
    "sigma0,segment,fragment",
    [
        (100, {"steps": "fifty", "eps_11_pct": 1}, "segment 1 of 1: steps='fifty'"),
        (100, {"steps": 2.7, "eps_11_pct": 1}, "segment 1 of 1: steps=2.7"),
        (100, {"steps": True, "eps_11_pct": 1}, "segment 1 of 1: steps=True"),
        (100, {"steps": 5, "eps_11_pct": "x"}, "segment 1 of 1: eps_11_pct='x' is not allowed"),
        (100, {"steps": 5, "sigma_22_kpa": False}, "segment 1 of 1: sigma_22_kpa=False"),
        ("100", {"steps": 5, "eps_11_pct": 1}, "sigma0_kpa='100' is not allowed"),
        (-100, {"steps": 5, "eps_11_pct": 1}, "sigma0_kpa=-100 is not allowed"),
    ],
)
def test_mixed_path_takes_numbers_only(sigma0, segment, fragment):
    """A TOML string or bool is refused, not converted, and a count is whole."""
    with pytest.raises(ValueError) as info:
        scenes.mixed_path(sigma0, [segment])
    assert fragment in str(info.value)


def test_a_bad_segment_is_counted_from_1_as_the_path_file_s_tables():
    """A path file's third [[segments]] table was "segment 2" (from 0), while calibrate
    counts its [[tests]] from 1 (a first-use audit)."""
    good = {"steps": 5, "eps_11_pct": 1}
    with pytest.raises(ValueError) as info:
        scenes.mixed_path(100, [good, good, {"steps": 0, "eps_11_pct": 2}])
    assert str(info.value).startswith("segment 3 of 3: steps=0 is not allowed")


@pytest.mark.parametrize(
    "builder,kwargs,fragment",
    [
        (scenes.drained_triaxial, {"p0_kpa": 1e200}, "p0_kpa=1e+200 is not allowed"),
        (scenes.undrained_triaxial, {"p0_kpa": 1.0000001e6}, "p0_kpa=1000000.1"),
        (scenes.isotropic, {"stress_end_kpa": 2e6}, "stress_end_kpa=2000000.0"),
        (scenes.oedometer, {"stress_end_kpa": 5e6}, "stress_end_kpa=5000000.0"),
        (scenes.unconfined, {"p0_kpa": 1e7}, "p0_kpa=10000000.0"),
        (
            scenes.cyclic_triaxial,
            {"control": "stress", "q_amplitude_kpa": 1e9},
            "q_amplitude_kpa=1000000000.0",
        ),
        (scenes.simple_shear, {"k0": 1e5}, "k0=100000.0 with p0_kpa=100.0"),
        (scenes.simple_shear, {"shear_strain_pct": 100.0}, "shear_strain_pct=100.0"),
        (scenes.cyclic_triaxial, {"amplitude_pct": 60, "mean_pct": -40}, "amplitude_pct=60"),
    ],
)
def test_stresses_and_strains_beyond_what_a_sample_takes_are_refused(builder, kwargs, fragment):
    """Far beyond grain crushing the model's numbers are round-off: at p0 = 1e200 kPa a
    drained triaxial to 20 % reported q = 0 as "completed" (session 22)."""
    with pytest.raises(ValueError) as info:
        builder(**kwargs)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    "sigma0,segment,fragment",
    [
        ([100, 100, 100, 0, 0, -2e6], {"steps": 5, "eps_11_pct": 1}, "sigma0_kpa=[100"),
        (100, {"steps": 5, "sigma_11_kpa": -1.5e6}, "segment 1 of 1: sigma_11_kpa=-1500000.0"),
        (100, {"steps": 5, "eps_22_pct": -100.0}, "segment 1 of 1: eps_22_pct=-100.0"),
    ],
)
def test_a_mixed_path_beyond_what_a_sample_takes_is_refused(sigma0, segment, fragment):
    with pytest.raises(ValueError) as info:
        scenes.mixed_path(sigma0, [segment])
    assert fragment in str(info.value)


def test_the_largest_stress_and_strain_are_still_taken():
    """The bounds are inclusive of 1 GPa and exclusive of 100 % strain."""
    assert scenes.drained_triaxial(p0_kpa=scenes.MAX_STRESS_KPA).sigma0 == (1000.0, 1000.0)
    assert scenes.simple_shear(p0_kpa=1e5, k0=10.0).sigma0[0] == pytest.approx(1000.0)
    assert scenes.cyclic_triaxial(amplitude_pct=49.0, mean_pct=-50.0).segments
    path = scenes.mixed_path(100, [{"steps": 5, "sigma_11_kpa": -1e6, "eps_22_pct": 99.9}])
    assert path.segments[0].rows[0].value == pytest.approx(-1000.0)


def test_a_programme_of_more_than_the_most_steps_is_refused():
    """Segments each within the limit, their sum beyond it (before any array is made)."""
    scene = scenes.drained_triaxial(100.0, 5.0, steps=scenes.MAX_STEPS // 2)
    longer = Scene(scene.name, scene.axisymmetric, scene.sigma0, scene.segments * 3)
    with pytest.raises(ValueError, match="1500000 steps; at most 1000000"):
        build_controls(longer, AXISYM)


def test_unknown_scene_refused_by_the_command_line(tmp_path, capsys):
    from micromech import cli

    with pytest.raises(SystemExit) as err:
        cli.main(["simulate", "--scene", "no-such-test", "--out", str(tmp_path / "x.csv")])
    assert err.value.code != 0
    assert "no-such-test" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_unknown_preset_and_parameter():
    with pytest.raises(ValueError, match="'hostun'"):
        mm.material("hostun")
    with pytest.raises(ValueError, match="'intra-j-0.5'"):
        mm.material("fontainebleau", "intra-j-0.5")
    with pytest.raises(ValueError, match="'k_p'"):
        mm.material(k_p=3.0)
    with pytest.raises(ValueError, match="'phi_mu'"):
        mm.from_public({"phi_mu": 30.0})


@pytest.mark.parametrize("name", ["phi_mu_deg", "phi_0_deg"])
@pytest.mark.parametrize("value", [0.0, -5.0, 90.0, 120.0, float("nan")])
def test_friction_angles_must_lie_in_0_90(name, value):
    with pytest.raises(ValueError, match=name) as err:
        mm.material(**{name: value})
    # (the dilatancy angle up to 89.9: tan(phi_0) grows without bound towards 90)
    assert ("(0, 90)" if name == "phi_mu_deg" else "(0, 89.9]") in str(err.value)


def test_parameter_ranges_are_enforced_by_simulate():
    bad = CLEAN._replace(sand=CLEAN.sand._replace(k_n0=-1.0))
    with pytest.raises(ValueError, match="k_n0"):
        mm.simulate(scenes.drained_triaxial(100.0, 1.0, steps=4), bad, E0)
    with pytest.raises(ValueError, match="needs adhesion"):
        mm.simulate(scenes.unconfined(steps=4), CLEAN, E0)


HELD_11 = {"sigma_11_kpa": 100.0, "eps_22_pct": 1.0}  # sigma_11 at its start, eps_22 driven


@pytest.mark.parametrize(
    "scene,reverses",
    [
        (scenes.cyclic_triaxial(), True),
        (scenes.cyclic_triaxial(control="stress", q_amplitude_kpa=50.0), True),
        (scenes.cyclic_triaxial(cycles=1, mean_pct=1.0), True),
        (scenes.oedometer(unload_to_kpa=50.0), True),
        (scenes.isotropic(unload_to_kpa=100.0), True),
        (scenes.isotropic(), False),
        (scenes.oedometer(), False),
        (scenes.drained_triaxial(100.0, 20.0), False),
        (scenes.drained_triaxial(100.0, -5.0), False),  # extension only: no reversal
        (scenes.undrained_triaxial(100.0, 20.0), False),
        (scenes.simple_shear(), False),
        # a component loaded by its stress, then driven back by its strain, or the reverse
        (scenes.mixed_path(100.0, [{"sigma_11_kpa": 300.0}, {"eps_11_pct": -0.5}]), True),
        (scenes.mixed_path(100.0, [{"eps_11_pct": 0.5}, {"sigma_11_kpa": 100.0}]), True),
        (scenes.mixed_path(100.0, [{"eps_11_pct": 0.5}, {"eps_22_pct": 0.5}]), False),
        # (sigma_11 held at its start: nothing moved it before its strain is driven)
        (scenes.mixed_path(100.0, [HELD_11, {"eps_11_pct": 1.0}]), False),
    ],
    ids=lambda x: x if isinstance(x, bool) else x.name,
)
def test_reversals_are_found_and_choose_the_reloading_step(scene, reverses):
    assert scene.reverses is reverses
    assert mm.config_for(scene, CLEAN if not scene.needs_bonds else GROUTED).reloading is reverses


def test_reversal_of_a_stress_row_counts_from_the_initial_stress():
    # loading to 400 kPa from 100 then to 200: a reversal; to 50 from 100: none
    seg = lambda v: Segment((Row("sig_a", v, True), Row("eps_r", 0.0)), 10)  # noqa: E731
    up_down = Scene("oedometer", True, (0.1, 0.1), (seg(0.4), seg(0.2)))
    down = Scene("oedometer", True, (0.1, 0.1), (seg(0.05),))
    down_further = Scene("oedometer", True, (0.1, 0.1), (seg(0.05), seg(0.02)))
    assert up_down.reverses and not down.reverses and not down_further.reverses


def test_simple_shear_defaults_to_a_fine_3d_rule_and_calibration_to_the_cheap_one():
    """Simple shear's rule error is large on coarse 3D rules (peak q -10 % on
    gauss-6x12 against gauss-32x256; docs/performance-history.md, session 7): mm.simulate runs it on
    SIM.SCENE_DEFAULT_RULES' rule, a calibration on the cheapest."""
    from calibrate.model import BatchedModel, TestSpec

    scene = scenes.simple_shear(steps=20)
    assert mm.config_for(scene, CLEAN).rule == SIM.SCENE_DEFAULT_RULES["simple-shear"]
    assert SIM.default_rule(scene, cheap=True) == SIM.DEFAULT_GENERAL_RULE
    model = BatchedModel([TestSpec("ss", scene, 0.6)], CLEAN, ())
    assert {g.cfg.rule for g in model.groups} == {SIM.DEFAULT_GENERAL_RULE}
    # a general scene without its own default keeps the cheap rule
    general = Scene("general", False, (0.1,) * 3 + (0.0,) * 3, scene.segments)
    assert mm.config_for(general, CLEAN).rule == SIM.DEFAULT_GENERAL_RULE


def test_a_mixed_path_on_its_default_rule_keeps_the_readme_example_axisymmetric():
    """The README's mixed path (axial strain to 0.5 % with the other stresses held, then
    the axial stress back to 100 kPa) loads x1 with x2 and x3 alike, so the exact path
    has eps_22 = eps_33, the radial strain of the same programme on the axisymmetric
    kinematics. On gauss-6x12, the old default, they parted by 27 and 24 % of that
    strain's range (eps_22 -0.163, eps_33 -0.276 % at 0.5 %: a product rule's poles are
    on x3) and peak q was 2.5 % high; on the mixed default (gauss-24x96) the rule's
    error is below 0.1 % of each range, at the same steps (no step error)."""
    path = scenes.mixed_path(
        100, [{"steps": 50, "eps_11_pct": 0.5}, {"steps": 50, "sigma_11_kpa": 100.0}]
    )
    res = mm.simulate(path, CLEAN, 0.57)
    axial = Scene(
        "axisymmetric",
        True,
        (0.1, 0.1),
        (
            Segment((Row("eps_a", 0.005, True), Row("sig_r")), 50),
            Segment((Row("sig_a", 0.1, True), Row("sig_r")), 50),
        ),
    )
    ref = mm.simulate(axial, CLEAN, 0.57, rule="axisym-128")
    radial = np.asarray(ref["eps_radial_pct"])
    assert radial.min() < -0.2  # (the sample expands radially, by 0.22 % at the peak)
    for c in ("22", "33"):
        off = np.max(np.abs(np.asarray(res[f"eps_{c}_pct"]) - radial)) / np.ptp(radial)
        assert off < 1e-3, (c, off)
    q, q_ref = np.asarray(res["q_kPa"]), np.asarray(ref["q_kPa"])
    assert np.max(np.abs(q - q_ref)) < 1e-3 * np.ptp(q_ref)
    assert res.settings["rule"] == SIM.SCENE_DEFAULT_RULES["mixed"]


def test_describe_gives_stress_targets_in_kpa():
    """Scene.describe (the CSV's programme line) printed a deviator target as a strain:
    "q to 5 %" for stress cycles of q = +-50 kPa (session 16)."""
    scene = scenes.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=50.0, steps=52)
    assert scene.describe().startswith("4 steps: q to 50 kPa, sig_r held; 8 steps: q to -50 kPa")
    assert "eps_a to 20 %" in scenes.drained_triaxial(100.0, 20.0).describe()
