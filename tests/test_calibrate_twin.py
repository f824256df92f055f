"""The twin experiment end to end: known grout parameters, 1 % noise, start 40 % off.

One calibration (compiled once for the module) is shared by the tests; the gradient,
NaN and interruption tests reuse its compiled program (same shapes).
"""

import json
import math
import os
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from calibrate.cli import build_problem, run
from calibrate.config import load_config
from calibrate.objective import Evaluation, Objective
from calibrate.optimise import OptimiseOptions, optimise
from calibrate.result import read_json, write_json
from calibrate.twin import TRUTH, twin_start, write_twin
from micromech import complex_step
from micromech.params import PARAM_NAMES

NAN = float("nan")


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    folder = tmp_path_factory.mktemp("twin")
    path = write_twin(folder, max_iter=30)
    lines = []
    doc = run(str(path), str(folder / "result.json"), progress=lines.append)
    with jax.enable_x64(True):
        problem = build_problem(load_config(path))
        start = problem.objective.evaluate(problem.z0)
    return SimpleNamespace(
        folder=folder, path=path, doc=doc, lines=lines, problem=problem, start=start
    )


def test_identifiable_parameters_are_recovered_and_their_errors_cover_the_truth(twin):
    doc = twin.doc
    identified = [n for n, s in doc["status"].items() if s == "identified"]
    assert {"fad0_n", "xi", "eta_b_mm", "beta"} <= set(identified)
    for n in identified:
        assert abs(doc["values"][n] / TRUTH[n] - 1.0) < 0.05, (n, doc["values"][n], TRUTH[n])
    # every reported standard error (profile-widened: the others refitted along the
    # unidentifiable delta_b) covers the truth; a conditional one need not
    assert doc["status"]["delta_b_mm"] in ("weak", "unidentifiable")
    for n, std in doc["std"].items():
        if std is not None:
            value = doc["values"][n]
            assert abs(value - TRUTH[n]) < 3.0 * std, (n, value, TRUTH[n], std)
    if doc["status"]["delta_b_mm"] == "unidentifiable":
        summary = doc["identifiability"]["summary"]
        assert "profiles of the unidentifiable parameter(s) widen" in summary
    # the start was 40 % off for every parameter
    assert all(abs(twin_start()[n] / TRUTH[n] - 1.0) == pytest.approx(0.4) for n in TRUTH)


def test_the_twin_fit_ends_at_an_optimum(twin):
    # the profile of the unidentifiable delta_b finds a loss lower than LM's end point by
    # a few thousandths of s^2, and the result moves there: a refit of the others, from
    # which a Gauss-Newton step moves nothing by a tenth of a standard error (stol), so
    # its standard errors are those of an optimum
    doc = twin.doc
    assert "a profile found a lower loss and the result moved there" in doc["message"]
    assert doc["at_optimum"] is True and doc["at_optimum_reason"] is None, doc["message"]
    assert not any(line.startswith("not at an optimum") for line in twin.lines)


def test_the_residuals_end_at_the_noise_level(twin):
    doc = twin.doc
    assert 0.8 < doc["residual_variance"] < 1.2  # the data carry 1 % noise, r = 1 is 1 %
    check = doc["residual_check"]
    assert check["level"] == "noise" and abs(check["sds_from_1"]) <= 4.0
    assert check["sampling_sd"] == pytest.approx(math.sqrt(2.0 / doc["dof"]))
    assert any(line.startswith("residuals: the residuals are at the noise") for line in twin.lines)
    for t in doc["tests"]:
        for q, pct in t["rms_pct_of_max"].items():
            assert 0.7 < pct < 1.3, (t["name"], q, pct)


def test_independent_noise_leaves_the_serial_errors_at_the_gauss_newton_ones(twin):
    """The twin's noise is independent: the residuals' lag-1 autocorrelation is within
    sampling of 0 (9 series of 100), the serial (Newey-West) standard errors within
    sampling of the conditional Gauss-Newton ones, and nothing is said of it."""
    doc = twin.doc
    serial = doc["serial_correlation"]
    assert len(serial["series"]) == 9 and abs(serial["lag1"]) < 4.0 / math.sqrt(900)
    for n, s in doc["std_serial"].items():
        if doc["std"][n] is None:
            assert s is None and serial["inflation"][n] is None
        else:
            assert 0.8 < serial["inflation"][n] < 1.25, (n, serial["inflation"][n])
            assert s == pytest.approx(serial["inflation"][n] * doc["std_conditional"][n])
    assert serial["material"] is False
    assert "serially correlated" not in doc["identifiability"]["summary"]
    assert "no material serial correlation" in serial["summary"]


def test_unidentifiable_parameters_are_reported_as_such(twin):
    doc = twin.doc
    ident = doc["identifiability"]
    for n, s in doc["status"].items():
        if s == "unidentifiable":
            assert doc["std"][n] is None
            assert n in ident["summary"]
            assert any(n in w for w in ident["weak_combinations"])
        else:
            assert doc["std"][n] > 0
    assert len(ident["singular_values"]) == 5
    assert ident["singular_values"] == sorted(ident["singular_values"], reverse=True)
    # the profiles' progress says what the rises in loss are measured in
    (said,) = {ln for ln in twin.lines if ln.startswith("profiling delta_b_mm")}
    assert "rise in loss is in units of s^2, the residual variance" in said
    assert "a point above 1.92 s^2 is excluded (95 %)" in said
    # each interval says what it is: the profiled parameter's its profile's bounds
    profiled = {p["name"] for p in doc["profiles"]}
    for n, kind in doc["interval_kind"].items():
        assert (kind == "profile-95") == (n in profiled), (n, kind)
        if n not in profiled:
            assert kind == ("one-sigma-and-profiles" if profiled else "one-sigma")
    # delta_b_mm is the weakest: never reported as precise (std of log above 0.1, about
    # 10 %), and profiled when the linearised analysis cannot bound it at all
    assert doc["status"]["delta_b_mm"] != "identified"
    weakest = min(ident["directions"], key=lambda d: d["singular_value"])
    assert max(weakest["vector"], key=lambda n: abs(weakest["vector"][n])) == "delta_b_mm"
    if doc["status"]["delta_b_mm"] == "weak":
        assert doc["std_z"]["delta_b_mm"] > 0.1
        assert any("delta_b_mm" in w for w in ident["weak_combinations"])
    else:
        (prof,) = doc["profiles"]
        assert prof["name"] == "delta_b_mm"
        others = [p for p in prof["points"] if p["value"] != doc["values"]["delta_b_mm"]]
        assert any(p["compatible"] for p in others)


def test_result_file_holds_the_documented_keys(twin):
    on_disk = read_json(twin.folder / "result.json")
    assert on_disk == json.loads(json.dumps(twin.doc))
    assert set(on_disk["params"]) == set(PARAM_NAMES)
    assert on_disk["fitted"] == list(TRUTH)
    assert set(on_disk["std"]) == set(TRUTH)
    corr = on_disk["correlation"]
    assert corr["names"] == list(TRUTH)
    m = np.array([[np.nan if v is None else v for v in row] for row in corr["matrix"]])
    assert m.shape == (5, 5)
    np.testing.assert_allclose(np.diag(m), 1.0)
    np.testing.assert_allclose(m, m.T, equal_nan=True)
    assert on_disk["converged"] is True and on_disk["message"].startswith("converged")
    assert 1 <= on_disk["iterations"] <= 30 and on_disk["evaluations"] >= on_disk["iterations"]
    assert on_disk["wall_s"] > 0 and on_disk["compile_s"] >= 0
    assert math.isfinite(on_disk["loss"])
    assert [t["name"] for t in on_disk["tests"]] == ["tx100", "tx300", "tx800"]
    assert set(on_disk["tests"][0]["rms"]) == {"q_kPa", "eps_vol_pct", "G_MPa"}
    iteration_lines = [line for line in twin.lines if line.startswith("lm start")]
    assert len(iteration_lines) == on_disk["iterations"]
    assert all("loss" in line and "step" in line for line in iteration_lines)
    assert not [p for p in os.listdir(twin.folder) if p.endswith(".tmp")]


def test_the_params_reproduce_the_fit_through_simulate(twin):
    doc = twin.doc
    mat = mm.from_public(doc["params"])
    test = twin.problem.config.tests[2]
    # (on the calibration's rule: simulate's default for grouted sand is finer)
    res = mm.simulate(test.build_scene(), mat, test.e0, rule="axisym-32")
    data = test.data
    model = np.interp(data.strain, res["eps_axial_pct"], res["q_kPa"])
    rms = float(np.sqrt(np.mean((model - data.columns["q_kPa"]) ** 2)))
    assert rms == pytest.approx(doc["tests"][2]["rms"]["q_kPa"], rel=1e-6)


def test_residuals_are_the_interpolated_model_minus_data_over_the_noise(twin):
    obj, ev = twin.problem.objective, twin.start
    assert obj.model.n_compiled_groups() == 1  # three confining stresses, one program
    for s, part in zip(obj.series, obj.split(ev.r), strict=True):
        path = ev.paths[s.test]
        model = np.interp(s.strain_pct, path["eps_axial_pct"], path[s.quantity])
        sigma = 0.01 * np.max(np.abs(s.values))
        np.testing.assert_allclose(part, (model - s.values) / sigma, rtol=1e-9, atol=1e-9)


def test_the_jacobian_matches_finite_differences(twin):
    obj, ev = twin.problem.objective, twin.start
    h = 1e-6
    with jax.enable_x64(True):
        for j, name in enumerate(obj.transform.names):
            e = np.zeros(ev.z.size)
            e[j] = h
            fd = (obj.evaluate(ev.z + e).r - obj.evaluate(ev.z - e).r) / (2 * h)
            err = np.linalg.norm(fd - ev.J[:, j]) / np.linalg.norm(ev.J[:, j])
            assert err < 1e-5, (name, err)


def test_the_jacobian_matches_complex_steps(twin):
    """The calibration's Jacobian (jax.jacfwd of the residuals, the interpolation onto
    the data included) against complex steps, which take no differentiation rule: to
    1e-11 of each column, where the finite differences above can show 1e-5."""
    obj, ev = twin.problem.objective, twin.start
    cobj = Objective(obj.model.astype(jnp.complex128), obj.series, obj.transform)
    with jax.enable_x64(True):
        arrays = cobj.arrays()

        def residuals(z):
            return cobj.residuals(z, arrays, unroll=False)[0]

        r, J = mm.jit(lambda z: complex_step.jacobian(residuals, z))(jnp.asarray(ev.z))
    np.testing.assert_allclose(r, ev.r, rtol=1e-11, atol=1e-11)
    for j, name in enumerate(obj.transform.names):
        err = np.linalg.norm(J[:, j] - ev.J[:, j]) / np.linalg.norm(ev.J[:, j])
        assert err < 1e-11, (name, err)


class NanRegion:
    """The twin objective, but NaN inside a ball of coordinates."""

    def __init__(self, obj, centre, radius):
        self.obj, self.centre, self.radius = obj, centre, radius
        self.robust, self.robust_scale = obj.robust, obj.robust_scale
        self.log = []

    def inside(self, z):
        return float(np.linalg.norm(np.asarray(z) - self.centre)) < self.radius

    def evaluate(self, z):
        ev = self.obj.evaluate(z)
        if self.inside(z):
            nan = np.full_like(ev.r, np.nan)
            ev = Evaluation(ev.z, nan, ev.J, ev.paths, ev.status, math.nan, False)
        self.log.append((np.array(z), ev.finite))
        return ev


def test_a_calibration_never_takes_a_nan_step(twin):
    obj, start = twin.problem.objective, twin.start
    opts = OptimiseOptions("lm", 6)
    with jax.enable_x64(True):
        clean = NanRegion(obj, start.z, 0.0)
        optimise(clean, start.z, opts, progress=None)
        first_trial = clean.log[1][0]
        radius = 0.5 * np.linalg.norm(first_trial - start.z)
        wrapped = NanRegion(obj, first_trial, radius)
        res = optimise(wrapped, start.z, opts, progress=None)
    assert sum(not finite for _, finite in wrapped.log) >= 1
    assert any("NaN" in h["note"] for h in res.history)
    assert all(finite != wrapped.inside(z) for z, finite in wrapped.log)
    assert res.best.finite and not wrapped.inside(res.best.z)
    assert res.loss < start.loss


def test_ctrl_c_keeps_the_best_result_so_far_on_disk(twin):
    out = twin.folder / "interrupted.json"
    seen = []

    def progress(line):
        if line.startswith("lm start"):
            seen.append(line)
            if len(seen) == 2:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(str(twin.path), str(out), progress=progress)
    doc = read_json(out)
    assert doc["message"].startswith("interrupted")
    assert doc["converged"] is False
    assert doc["loss"] < twin.start.loss
    assert doc["iterations"] == 2
    assert set(doc["params"]) == set(PARAM_NAMES)
    assert not [p for p in os.listdir(twin.folder) if p.endswith(".tmp")]
    # --resume restarts from the interrupted run's best point and keeps improving
    again = run(str(no_profile(twin)), str(out), max_iter=2, progress=None, resume=True)
    assert again["start"] == {n: doc["params"][n] for n in doc["fitted"]}
    assert again["start_loss"] == pytest.approx(doc["loss"], rel=1e-9)
    assert again["resumed_from"]["message"].startswith("interrupted")
    assert again["resumed_from"]["loss"] == doc["loss"]
    assert again["loss"] <= doc["loss"]


def no_profile(twin):
    config = twin.folder / "no-profile.toml"
    text = twin.path.read_text()
    assert "profile_steps = 3" in text
    config.write_text(text.replace("profile_steps = 3", "profile = false"))
    return config


def test_json_is_written_whole_or_not_at_all(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"loss": 1.0, "bad": float("nan")})
    assert read_json(path) == {"loss": 1.0, "bad": None}
    with pytest.raises(TypeError):
        write_json(path, {"loss": 2.0, "oops": object()})
    assert read_json(path) == {"loss": 1.0, "bad": None}
    assert os.listdir(tmp_path) == ["r.json"]


def test_resume_starts_from_the_file_on_disk(twin):
    out = twin.folder / "resumed.json"
    config = no_profile(twin)
    first = run(str(config), str(out), max_iter=2, progress=None)
    again = run(str(config), str(out), max_iter=1, progress=None, resume=True)
    assert again["start"] == {n: first["params"][n] for n in first["fitted"]}
    assert again["start_loss"] == pytest.approx(first["loss"], rel=1e-9)


def test_the_fit_is_checked_at_the_simulate_defaults(twin):
    """The standard errors cover the data's noise, not the model's discretisation error.
    The twin's data and its fit share 400 steps on axisym-32, so the fit recovers the
    truth; the check simulates the fit again at micromech.simulate's defaults for a
    grouted drained triaxial (1600 steps, axisym-512) and estimates, by one Gauss-Newton
    step, where a fit there would move. That move must take away most of the loss the
    finer settings add, and at 400 steps the model is coarse enough for it to exceed a standard
    error (measured: xi -1.4, eta_b +2.3, beta +4.6)."""
    from calibrate import discretisation

    d = twin.doc["discretisation"]
    names = ["tx100", "tx300", "tx800"]
    assert d["checked"] and d["finite"]
    assert d["calibration"] == {"steps": dict.fromkeys(names, 400), "rule": "axisym-32"}
    assert d["reference"] == {"steps": dict.fromkeys(names, 1600), "rule": "axisym-512"}
    assert d["limits_fit"] and "calibrate at finer settings" in d["summary"]
    assert twin.doc["status"]["delta_b_mm"] == "unidentifiable"
    assert d["shift_std"]["delta_b_mm"] is None and d["shift"]["delta_b_mm"] is None
    assert max(abs(v) for v in d["shift_std"].values() if v is not None) > 1.0
    assert any(line.startswith("discretisation: ") for line in twin.lines)
    on_disk = read_json(twin.folder / "result.json")
    assert on_disk["discretisation"] == json.loads(json.dumps(d))
    # the estimated move, checked at the reference settings
    ref = discretisation.reference_problem(load_config(twin.path), twin.problem, twin.doc)
    values = twin.doc["values"]
    moved = [values[n] * (1.0 + (d["shift"][n] or 0.0)) for n in values]
    with jax.enable_x64(True):
        obj = ref.objective
        fn = mm.jit(lambda z, a: obj.residuals(z, a)[0])

        def loss(z):
            return 0.5 * float(np.sum(np.asarray(fn(jnp.asarray(z), obj.arrays())) ** 2))

        at_fit, at_moved = loss(ref.z0), loss(obj.transform.to_z(moved))
    assert at_fit == pytest.approx(d["loss_reference"], rel=1e-9)
    # the loss the coarser model leaves at the fit is the noise's: the finer model's is
    # higher there (measured 494 against 423), and the move takes most of the excess
    # away (to 447)
    excess = at_fit - twin.doc["loss"]
    assert excess > 0.05 * twin.doc["loss"]
    assert at_moved - twin.doc["loss"] < 0.5 * excess


def test_the_check_s_verdict_does_not_follow_the_unidentified_direction(twin):
    """Two points of the fit 0.1 apart along its unidentified direction (delta_b) fit
    the data as well (0.012 apart in loss). The check's step (what the finer settings
    move) must be the same at both. It followed the fit's own gradient along that
    direction (a first-use audit: fad0_n +0.1 and +3.9 standard errors at two optima
    0.0013 apart in loss; here measured +0.11 and -4.6 before, +0.30 and +0.29 after)."""
    from calibrate import discretisation

    cfg = load_config(twin.path)
    obj = twin.problem.objective
    names = list(obj.transform.names)
    z = np.asarray(obj.transform.to_z([twin.doc["values"][n] for n in names]), float)
    weak = twin.doc["identifiability"]["directions"][-1]["vector"]
    assert abs(weak["delta_b_mm"]) > 0.99
    dz = 0.1 * np.array([weak[n] for n in names])
    with jax.enable_x64(True):
        at, beside = obj.evaluate(z), obj.evaluate(z + dz)
        assert abs(beside.loss - at.loss) < 0.05 * twin.doc["residual_variance"]
        prepared = discretisation.prepare(cfg, twin.problem)
        one, two = (
            discretisation.check(cfg, twin.problem, e, twin.doc, prepared) for e in (at, beside)
        )
    assert one["limits_fit"] == two["limits_fit"]
    for n in names:
        if n == "delta_b_mm":
            assert one["shift_std"][n] is None and two["shift_std"][n] is None
        else:
            assert abs(one["shift_std"][n] - two["shift_std"][n]) < 0.3, (n, one, two)


def test_the_check_is_skipped_at_the_defaults_or_finer(twin):
    from calibrate import discretisation

    cfg = load_config(twin.path)
    for t in cfg.tests:
        t.steps = 1600
    cfg.options["rule"] = "axisym-512"
    with jax.enable_x64(True):
        d = discretisation.check(cfg, twin.problem, None, twin.doc)
    assert d["checked"] is False and "default settings or finer" in d["summary"]
    cfg.options["rule"] = "axisym-128"  # a coarser rule is checked, at the finer one
    _, rule, ref_steps, ref_rule = discretisation.reference_settings(cfg, bonded=True)
    assert rule == "axisym-128" and ref_rule == "axisym-512" and set(ref_steps.values()) == {1600}


def test_the_check_compiles_in_a_background_thread_and_says_why_it_failed(twin, monkeypatch):
    # the command line starts the check's compile when the fit starts (prepare) and the
    # check waits for it; a failure there is the check's, raised where it is asked for
    from calibrate import discretisation

    def broken(*args, **kwargs):
        raise RuntimeError("no reference model here")

    monkeypatch.setattr(discretisation, "_problem_at", broken)
    cfg = load_config(twin.path)
    with jax.enable_x64(True):
        prepared = discretisation.prepare(cfg, twin.problem)
        assert not prepared._thread.daemon and prepared.skip is None  # (shutdown waits)
        with pytest.raises(RuntimeError, match="no reference model here"):
            discretisation.check(cfg, twin.problem, None, twin.doc, prepared)
    # a second calibration of the same shapes in the process reuses the compiled program
    monkeypatch.undo()
    with jax.enable_x64(True):
        first = discretisation.prepare(cfg, twin.problem).get()[0]
        again = discretisation.prepare(cfg, twin.problem).get()[0]
    assert again is first
    # where the check does not run, nothing is started
    for t in cfg.tests:
        t.steps = 1600
    cfg.options["rule"] = "axisym-512"
    skipped = discretisation.prepare(cfg, twin.problem)
    assert skipped._thread is None and "default settings or finer" in skipped.skip


TWIN_CASES = [
    # (function, keyword arguments, error, expected message fragment); none simulates
    ("tests", dict(points=0), ValueError, "points=0 is not allowed; it must be a whole number"),
    ("tests", dict(points=-3), ValueError, "points=-3 is not allowed"),
    ("tests", dict(points=10**10), ValueError, "points=10000000000 is not allowed"),
    ("tests", dict(noise=NAN), ValueError, "noise=nan is not allowed; it must be a finite"),
    ("tests", dict(noise=-0.01), ValueError, "noise=-0.01 is not allowed"),
    ("tests", dict(seed=-1), ValueError, "seed=-1 is not allowed; it must be a whole number >= 0"),
    ("tests", dict(p0_kpa=()), ValueError, "p0_kpa=() is not allowed; it must be a sequence"),
    ("tests", dict(p0_kpa=100.0), ValueError, "p0_kpa=100.0 is not allowed"),
    (
        "tests",
        dict(p0_kpa=(100.0, 100.0)),
        ValueError,
        "p0_kpa=[100.0, 100.0] is not allowed: two tests would be named tx100",
    ),
    (
        "tests",
        dict(strains_pct=[1.0, 12.0]),
        ValueError,
        "strains_pct[1]=12 is not allowed; the readings must lie within [0, 10] %",
    ),
    ("tests", dict(strains_pct=[-5.0, 1.0]), ValueError, "strains_pct[0]=-5 is not allowed"),
    ("tests", dict(strains_pct=[1.0, NAN]), ValueError, "strains_pct[1]=nan is not allowed"),
    ("tests", dict(strains_pct=[]), ValueError, "strains_pct has the shape (0,); it must be"),
    ("start", dict(off=1.0), ValueError, "off=1.0 is not allowed; it must be a number from 0"),
    ("start", dict(off=NAN), ValueError, "off=nan is not allowed"),
    ("start", dict(truth={"bogus": 1.0}), ValueError, "truth: unknown parameter 'bogus'"),
    ("start", dict(truth={"xi": -1.0}), ValueError, "truth: parameter xi=-1 is outside"),
    ("write", dict(fit="xi"), TypeError, "fit='xi' must be a sequence of names, e.g. ['xi']"),
    ("write", dict(fit=["xi", "xi"]), ValueError, "fit=['xi', 'xi'] names a parameter twice"),
    ("write", dict(fit=["bogus"]), ValueError, "fit: unknown parameter 'bogus'"),
    ("write", dict(max_iter=0), ValueError, "max_iter=0 is not allowed; it must be a whole"),
    ("write", dict(points=0), ValueError, "points=0 is not allowed"),
    ("write", dict(directory="a file"), NotADirectoryError, "is not a directory: write_twin"),
]


@pytest.mark.parametrize(("function", "kwargs", "error", "fragment"), TWIN_CASES)
def test_the_twin_refuses_bad_input(tmp_path, function, kwargs, error, fragment):
    """points=0 died in NumPy ('zero-size array to reduction operation maximum'), -3 and
    10**10 likewise or with a MemoryError, a negative noise and p0_kpa=() were taken, a
    repeated p0 gave two tests named tx100, strains beyond the simulated 10.3 % read the
    last q again (np.interp clamps), off=1 gave starting values 0 or below, and
    write_twin wrote fit names and a max_iter that the configuration then refused (fit
    'xi' as ['x', 'i']), a directory that is a file gave 'File exists'; nothing written."""
    from calibrate.twin import twin_tests

    if function == "tests":
        call, args = twin_tests, dict(steps=20, points=3)
    elif function == "start":
        call, args = twin_start, {}
    else:
        (tmp_path / "a file").write_text("x")
        call, args = write_twin, dict(directory=tmp_path / "twin", steps=20, points=3)
        if "directory" in kwargs:
            kwargs = dict(directory=tmp_path / kwargs["directory"])
    args.update(kwargs)
    with pytest.raises(error) as info:
        call(**args)
    assert fragment in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == (["a file"] if function == "write" else [])


def test_python_m_calibrate_twin_reports_bad_input_without_a_traceback(tmp_path, capsys):
    from calibrate.twin import main

    with pytest.raises(SystemExit) as info:
        main(["--write", str(tmp_path / "twin"), "--steps", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "python -m calibrate.twin: error: steps=0 is not allowed" in err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (None, "not valid JSON (Unterminated string starting at: line "),  # cut short
        ("", "not valid JSON (Expecting value: line 1 column 1 (char 0))"),
        (b"\xff\xfe{}", "not valid JSON ('utf-8' codec can't decode byte 0xff"),
        ("[" * 100000 + "]" * 100000, "not valid JSON (nested too deeply)"),
        ("[1, 2]", "a calibration result is a JSON object, this file holds a list"),
    ],
    ids=["truncated", "empty", "not-utf8", "deep", "list"],
)
def test_read_json_names_the_file_it_cannot_read(tmp_path, content, fragment):
    """A result cut short or edited by hand raised json's JSONDecodeError without the
    file's name (or UnicodeDecodeError, RecursionError), and a list was returned as a
    result."""
    path = tmp_path / "result.json"
    write_json(path, {"format": "micromech-calibration/1", "params": {"xi": 1.0}})
    if content is None:
        text = path.read_text()
        path.write_text(text[: len(text) // 2])
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(ValueError) as info:
        read_json(path)
    assert str(info.value).startswith(f"{str(path)!r}: ")
    assert fragment in str(info.value)


def test_write_twin_writes_short_decimals(tmp_path):
    """The start 1.4 x 0.01 was written fad0_n = 0.013999999999999999 (the float's repr),
    which the notebook printed; at 12 significant digits it reads 0.014, within 1e-12 of
    twin_start's value."""
    path = write_twin(tmp_path / "twin", steps=20, points=3)
    text = path.read_text()
    assert "fad0_n = 0.014\n" in text and "9999" not in text, text
    cfg = load_config(path)
    for n, v in twin_start().items():
        assert cfg.grout_values[n] == pytest.approx(v, rel=1e-12), n
