"""Fast sample of the fuzzing study (micromech.fuzzing; the 2000-case run is on demand).

24 random cases over every axisymmetric scene (axisymmetric, 40 steps, float64, bonded)
run on three programs, each compiled once: strain-driven, with reversals (strain cycles)
and with reversals under stress control (the Config ``config_for`` gives each scene).
Each case must complete with finite outputs and finite gradients of all parameters, or
stop with a documented status.
"""

import dataclasses
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from micromech import fuzzing
from micromech import integrator as itg
from micromech.params import PARAM_NAMES, RANGES, check_value
from micromech.simulate import _arrays, config_for

SEED = 20260614
SAMPLE = dict(scenes=fuzzing.AXISYM_SCENES, steps=(40,), dtypes=("float64",), bonded=(True,))


@pytest.fixture(scope="module")
def sample():
    """24 cases: the first three of every axisymmetric scene in the study with SEED,
    then the next ones (three batches of eight); of isotropic and oedometric loading
    those with an unloading (a monotonic stress-controlled programme would be one
    compile more; the study runs them)."""
    pool = [c for c in fuzzing.sample_cases(200, SEED, **SAMPLE) if c.key[4:] != (False, True)]
    cases = [c for s in fuzzing.AXISYM_SCENES for c in [c for c in pool if c.scene == s][:3]]
    cases += [c for c in pool if c not in cases][: 24 - len(cases)]
    return cases, fuzzing.run_cases(cases, batch=8)


def test_sampling_ranges_are_inside_the_admissible_ranges():
    for name, (lo, hi, scale) in fuzzing.SAMPLING.items():
        assert scale in ("log", "lin")
        assert RANGES[name][0] <= lo < hi <= RANGES[name][1]
        check_value(name, lo)
        check_value(name, hi)
    for case in fuzzing.sample_cases(300, 1):
        for name, value in case.params.items():
            check_value(name, value)
            if name == "k_t0":
                ratio = value / case.params["k_n0"]
                assert fuzzing.K_T_RATIO[0] <= ratio <= fuzzing.K_T_RATIO[1]
            else:
                lo, hi, _ = fuzzing.SAMPLING[name]
                assert lo <= value <= hi, name
        assert fuzzing.E0_RANGE[0] <= case.e0 <= fuzzing.E0_RANGE[1]
        assert case.bonded or "fad0_n" not in case.params
        assert case.bonded or case.scene != "unconfined"
        assert fuzzing.build_scene(case).steps == case.steps


def test_cases_are_reproducible_and_cover_every_scene_and_setting():
    a = fuzzing.sample_cases(400, 3)
    assert a[:50] == fuzzing.sample_cases(50, 3)  # a longer study extends a shorter one
    assert fuzzing.sample_case(3, 17) == a[17]
    assert {c.scene for c in a} == set(fuzzing.ALL_SCENES)
    assert {c.dtype for c in a} == set(fuzzing.DTYPES)
    assert {c.bonded for c in a} == {False, True}
    axisym = {c.steps for c in a if c.axisymmetric}
    assert axisym == set(fuzzing.STEP_LEVELS["axisym"])
    assert min(axisym) == 10 and max(axisym) == 800


def test_sample_completes_finite_or_refuses_with_a_documented_status(sample):
    cases, records = sample
    assert [r["index"] for r in records] == [c.index for c in cases] and len(cases) == 24
    assert {r["scene"] for r in records} == set(fuzzing.AXISYM_SCENES)
    outcomes = [r["outcome"] for r in records]
    assert set(outcomes) <= {"ok", "refused"}, [
        (r["scene"], r["outcome"], r["message"]) for r in records if r["outcome"] != "ok"
    ]
    assert outcomes.count("ok") >= 0.6 * len(records)
    documented = set(itg.STATUS_TEXT.values())
    for r in records:
        if r["outcome"] == "ok":
            assert r["status"] == 0 and r["grad_finite"] and r["failed_step"] is None
        else:
            assert r["status"] in itg.STATUS_TEXT and r["status"] != 0
            assert r["message"].split(": ", 1)[1] in documented
            assert 0 <= r["failed_step"] <= r["steps"]
    summary = fuzzing.summarise(records)
    assert summary["defects"] == 0 and summary["cases"] == len(records)
    assert json.loads(json.dumps(summary)) == summary  # the report is plain JSON


def _programs(steps=40, dtype="float64"):
    return {k: v for k, v in fuzzing._COMPILED.items() if k[1:] == (steps, dtype)}


def test_one_compile_serves_every_scene_of_a_configuration(sample):
    cases, _ = sample
    keys = {c.key for c in cases}
    assert {k[4:] for k in keys} == {(False, False), (True, False), (True, True)}
    programs = _programs()
    assert len(programs) == len(keys) == 3
    assert all(fn._cache_size() == 1 for fn, _ in programs.values())


def test_each_case_runs_with_the_configuration_simulate_uses(sample):
    """The program a case ran is the one ``mm.simulate`` runs for its scene and material
    (``config_for``: the reloading step for reversals, the checks of stress control for
    stress-driven steps, bond arithmetic); the fuzzer ran every case of a configuration
    on the Config of one strain-controlled triaxial probe, without either, and, bonded,
    on the rule of a bonded triaxial with its default steps (axisym-512). The study's
    rule is axisym-32, for bonded cases too (where simulate's default for a grouted
    drained triaxial or unconfined test is finer, BONDED_DEFAULT_RULES). 3D cases keep
    the study's two choices: the general default rule, and no symmetry reduction."""
    cases, _ = sample
    for case in cases:
        scene, mat = fuzzing.build_scene(case), fuzzing.build_material(case)
        _, cfg = fuzzing._COMPILED[(fuzzing.case_config(case), case.steps, case.dtype)]
        assert cfg == config_for(scene, mat, rule="axisym-32"), case.index
    general = [c for c in fuzzing.sample_cases(200, 0) if not c.axisymmetric]
    assert {c.scene for c in general} == set(fuzzing.GENERAL_SCENES)
    flags = set()
    for case in general:
        scene, mat = fuzzing.build_scene(case), fuzzing.build_material(case)
        want = config_for(scene, mat, rule="gauss-6x12")
        want = dataclasses.replace(want, mirror=False, symmetric=(), reduce=False)
        assert fuzzing.case_config(case) == want, case.index
        flags.add((want.reloading, want.stress_control))
    assert (True, True) in flags and (False, False) in flags


def test_outcome_agrees_with_simulate_on_reversals_and_stress_control(sample):
    """Two cases of the sample's configuration that the fuzzer ran on other programs
    than simulate's until session 24: a stress cycle (q = +-375 kPa at p0 380 kPa) that
    simulate stops as SINGULAR at step 7 ran to a contact lost at step 18, and strain
    cycles that lose a contact at step 12 lost it at step 21. Their status and failing
    step are now simulate's (``refine=0``: the fuzzer runs the steps it is given), on
    the sample's programs. (Since session 31 the strain cycles are case 190, which
    loses a contact at step 8. Case 170's contact lost at step 12 came from the coarse
    reversal of D14, docs/stability.md; it now completes, with q far from the
    converged cycles at two steps per quarter cycle: about 215 kPa, against +27 and
    -9 kPa at 64 times the steps.)"""
    pool = fuzzing.sample_cases(200, SEED, **SAMPLE)
    cases = [pool[57], pool[190]]
    assert [c.scene_args["control"] for c in cases] == ["stress", "strain"]
    compiled = len(fuzzing._COMPILED)
    records = fuzzing.run_cases(cases)
    assert len(fuzzing._COMPILED) == compiled
    for case, rec in zip(cases, records, strict=True):
        res = mm.simulate(
            fuzzing.build_scene(case), fuzzing.build_material(case), case.e0, refine=0
        )
        assert (rec["status"], rec["failed_step"]) == (res.status, res.failed_step), case.index
        assert rec["outcome"] == "refused" and rec["message"] == res.message
    assert [r["status"] for r in records] == [itg.SINGULAR, itg.CONTACT_LOST]
    assert [c.key[4:] for c in cases] == [(True, True), (True, False)]  # (reloading, stress)


def test_fuzz_path_is_make_simulator_and_its_gradient_matches_finite_differences(sample):
    """The batched function equals make_simulator's output for the same case, and its
    gradient matches a central difference of the same compiled function."""
    cases, _ = sample
    case = cases[0]
    scene = fuzzing.build_scene(case)
    mat = fuzzing.build_material(case)
    fn, cfg = fuzzing._COMPILED[(fuzzing.case_config(case), 40, "float64")]
    sigma0, controls = _arrays(scene, cfg, jnp.float64)
    v = np.array([{**mm.to_public(mat), **case.params}[n] for n in PARAM_NAMES])
    name = "phi_mu_deg"
    j = PARAM_NAMES.index(name)
    h = 1e-4 * v[j]
    V = np.stack([v] * 8)
    V[1, j] += h
    V[2, j] -= h
    E0 = np.full(8, case.e0)
    und = np.full(8, 0.0 if scene.drained else 1.0)
    batch = lambda a: jnp.stack([a] * 8)  # noqa: E731
    (s, obs), (gv, ge) = fn(
        jnp.asarray(V),
        jnp.asarray(E0),
        batch(sigma0),
        tuple(batch(c) for c in controls),
        jnp.asarray(und),
    )
    direct = mm.make_simulator(scene, cfg)(mat, case.e0)
    for key in ("q", "p", "eps_vol", "void_ratio", "G", "bond_ratio"):
        np.testing.assert_allclose(
            np.asarray(obs[key][0]), np.asarray(direct[key]), rtol=1e-10, atol=1e-12, err_msg=key
        )
    assert int(np.asarray(obs["status"][0])[-1]) == 0
    fd = (float(s[1]) - float(s[2])) / (2 * h)
    assert math.isfinite(fd) and abs(fd) > 0
    assert float(gv[0, j]) == pytest.approx(fd, rel=2e-3)


def _fake_record(case):
    rec = fuzzing._record(
        case,
        "ok",
        0,
        "completed",
        None,
        True,
        {"dissipation_ok": True, "dwp_min_rel": 0.0, "max_strain_pct": 1.0},
    )
    return rec


def test_long_job_resumes_from_its_output(tmp_path, capsys):
    """Finished cases in the output file are not run again; another seed is refused."""
    out = tmp_path / "fuzz.json"
    cases = fuzzing.sample_cases(5, 7)
    fuzzing._write_json_atomic(
        str(out), {"settings": {"seed": 7}, "records": [_fake_record(c) for c in cases]}
    )
    code = fuzzing.main(["--cases", "5", "--seed", "7", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "5 cases done, 0 to run" in text
    assert json.loads(text[text.index("{") :])["outcomes"] == {"ok": 5}
    with pytest.raises(SystemExit, match="another seed"):
        fuzzing.main(["--cases", "5", "--seed", "8", "--out", str(out)])
    fuzzing._write_json_atomic(
        str(out),
        {"settings": {"seed": 7, "source": "0" * 16}, "records": [_fake_record(c) for c in cases]},
    )
    with pytest.raises(SystemExit, match="other model code"):
        fuzzing.main(["--cases", "5", "--seed", "7", "--out", str(out)])


def test_a_step_study_reports_each_multiple_as_simulate_ends_it(capsys):
    """``--study INDEX --multiples 1,2``: one line per multiple of the case's steps,
    with the status and the strains simulate ends at (float64, refine=0); bad
    multiples are refused by name."""
    case = fuzzing.sample_cases(12, 0)[11]  # a clean oedometer of 10 steps
    assert (case.scene, case.steps) == ("oedometer", 10)
    assert fuzzing.main(["--seed", "0", "--study", "11", "--multiples", "1,2"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("case 11 x")]
    assert [ln.split(":")[0] for ln in lines] == ["case 11 x1 (10 steps)", "case 11 x2 (20 steps)"]
    res = mm.simulate(
        fuzzing.build_scene(case).with_steps(20),
        fuzzing.build_material(case),
        case.e0,
        refine=0,
    )
    assert lines[1].split(": ")[1].startswith(itg.STATUS_NAME[res.status])
    assert f"eps_axial_pct {float(res['eps_axial_pct'][-1]):.4g}" in lines[1]
    for bad in ("0", "1,x"):
        with pytest.raises(SystemExit) as err:
            fuzzing.main(["--study", "11", "--multiples", bad])
        assert err.value.code == 2
    assert "--multiples" in capsys.readouterr().err


def test_the_strain_check_reads_every_component_of_a_3d_run():
    """``max_strain_pct`` read the axial and volumetric strains only, so a 3D run whose
    shear strain ran away (seed 29's case 145 on gauss-24x96: eps_12 -81.5 % with
    eps_11 under 1 %) passed the check."""
    case = fuzzing.sample_cases(1, 0)[0]
    steps = 4
    obs = {
        "w_plastic": np.linspace(0.0, 1.0, steps + 1)[None],
        "eps_axial": np.full((1, steps + 1), 0.005),
        "eps_vol": np.full((1, steps + 1), -0.002),
    }
    assert fuzzing._physics(case, obs, 0, steps)["max_strain_pct"] == pytest.approx(0.5)
    eps = np.zeros((1, steps + 1, 6))
    eps[0, :, 5] = np.linspace(0.0, -0.815, steps + 1)  # (eps_12)
    eps[0, -1, 5] = -5.0  # (past the last step read: not counted)
    three_d = {**obs, "eps": eps}
    got = fuzzing._physics(case, three_d, 0, steps - 1)["max_strain_pct"]
    assert got == pytest.approx(100.0 * 0.815 * 3 / 4)
