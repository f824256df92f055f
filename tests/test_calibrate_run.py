"""What a calibration run writes about itself (its settings, its paths, whether its
standard errors are those of an optimum) and how Ctrl-C ends the command.

One tiny calibration (one grouted drained triaxial, 20 steps, two sand parameters; a few
seconds to compile, then shared by every run of the module: same shapes).
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calibrate.cli import run
from calibrate.data import DataError, LabTest, write_csv
from calibrate.result import read_json
from micromech.cli import HELD_CTRL_C

GROUT = {"fad0_n": 0.012, "xi": 20.0, "eta_b_mm": 0.0042, "delta_b_mm": 6e-05, "beta": 56.0}

CONFIG = """
fit = ["phi_0_deg", "k_p0"]

{tables}

[options]
max_iter = 30
profile = false
discretisation_check = false

[[tests]]
scene = "drained-triaxial"
data = "tx.csv"
columns = ["q_kPa", "eps_vol_pct"]
steps = 20
"""


def grout_table(preset=None, **values):
    lines = ["[grout]"] + ([f'preset = "{preset}"'] if preset else [])
    return "\n".join(lines + [f"{k} = {v!r}" for k, v in values.items()])


def write_config(folder, tables=None, name="cal.toml"):
    folder.mkdir(parents=True, exist_ok=True)
    strain = np.linspace(0.1, 8.0, 20)
    cols = {"eps_axial_pct": strain, "q_kPa": 300 * np.sqrt(strain), "eps_vol_pct": 0.1 * strain}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 300.0, "e0": 0.55}))
    path = folder / name
    path.write_text(CONFIG.format(tables=grout_table(**GROUT) if tables is None else tables))
    return path


def test_the_settings_say_what_grout_and_material_the_fit_started_from(tmp_path):
    # a [grout] table of values and no preset: the settings said grout_preset "clean"
    config = write_config(tmp_path / "custom")
    doc = run(str(config), str(tmp_path / "custom.json"), max_iter=1, progress=None)
    s = doc["settings"]
    assert s["grout_preset"] is None and s["grout_values"] == GROUT
    assert s["material_preset"] == "fontainebleau" and s["material_values"] == {}
    assert {n: doc["params"][n] for n in GROUT} == GROUT
    # a preset with a value laid over it
    tables = grout_table("intra-j-0.175", fad0_n=0.012) + "\n[material]\nphi_mu_deg = 31.0"
    config = write_config(tmp_path / "preset", tables)
    doc = run(str(config), str(tmp_path / "preset.json"), max_iter=1, progress=None)
    s = doc["settings"]
    assert s["grout_preset"] == "intra-j-0.175" and s["grout_values"] == {"fad0_n": 0.012}
    assert s["material_preset"] == "fontainebleau"
    assert s["material_values"] == {"phi_mu_deg": 31.0}
    assert doc["params"]["xi"] == pytest.approx(20.0)  # the preset's


def test_the_command_prints_each_fitted_value_with_its_standard_error(tmp_path):
    """The README says the command reports each fitted parameter with its standard
    error; its lines had the loss and the identifiability, and the values only in the
    JSON."""
    config = write_config(tmp_path / "cfg")
    lines = []
    doc = run(str(config), str(tmp_path / "r.json"), max_iter=3, progress=lines.append)
    (head,) = [i for i, ln in enumerate(lines) if ln.startswith("fitted parameters")]
    rows = lines[head + 1 : head + 1 + len(doc["fitted"])]
    for name, row in zip(doc["fitted"], rows, strict=True):
        cells = row.split()
        assert cells[0] == name
        assert float(cells[1]) == pytest.approx(doc["values"][name], rel=1e-5)
        assert cells[2] == "+-" and doc["std"][name] is not None
        assert float(cells[3]) == pytest.approx(doc["std"][name], rel=0.05)
        if doc["serial_correlation"]["material"]:  # (then the serial error follows)
            assert cells[4:6] == ["serial", "+-"]
            assert float(cells[6]) == pytest.approx(doc["std_serial"][name], rel=0.05)
            cells = cells[3:]
        assert cells[4] == doc["status"][name]
        lo, hi = doc["interval"][name]
        assert doc["interval_kind"][name] == "one-sigma"  # (no profiles here)
        assert f"1 sigma: {lo:.4g} to {hi:.4g}" in row


def test_a_result_is_evaluated_and_drawn_through_the_public_helpers(tmp_path):
    """The notebooks drew their fits through internals (``problem.objective.evaluate(
    problem.transform.to_z(...))`` and a list built by hand, a first-use audit):
    evaluate_result gives the fit's own loss from the result read back, fit_tests each
    test's data and its path there; a result of another fit is refused."""
    import jax

    from calibrate.cli import build_problem, evaluate_result
    from calibrate.config import load_config
    from calibrate.plots import fit_tests

    config = write_config(tmp_path / "cfg")
    out = tmp_path / "r.json"
    run(str(config), str(out), max_iter=3, progress=None)
    doc = read_json(out)
    cfg = load_config(config)
    with jax.enable_x64(True):
        problem = build_problem(cfg)
        ev = evaluate_result(problem, doc)
        assert ev.loss == pytest.approx(doc["loss"], rel=1e-9)
        (test,) = fit_tests(problem, ev)
        assert test["name"] == "tx" and test["model"] is ev.paths[0]
        assert set(test["data"]) == {"eps_axial_pct", "q_kPa", "eps_vol_pct"}
        np.testing.assert_array_equal(test["data"]["q_kPa"], cfg.tests[0].data.columns["q_kPa"])
        with pytest.raises(ValueError, match=r"the result fits \['k_p0'\], the configuration"):
            evaluate_result(problem, doc | {"fitted": ["k_p0"]})


def test_the_table_gives_a_profiled_parameter_its_bounds_and_no_error():
    from calibrate.result import parameter_table

    doc = {
        "fitted": ["a", "b"],
        "values": {"a": 1.5, "b": 2e-5},
        "std": {"a": 0.25, "b": None},
        "status": {"a": "weak", "b": "unidentifiable"},
        "interval": {"a": [1.3, 1.8], "b": [None, 3.81e-4]},
        "profiles": [{"name": "b"}],
    }
    _, a, b = parameter_table(doc)
    assert a.split()[:5] == ["a", "1.5", "+-", "0.25", "weak"]
    assert a.endswith("1 sigma: 1.3 to 1.8")  # (a result without interval_kind)
    assert b.split()[:3] == ["b", "2e-05", "unidentifiable"] and "+-" not in b
    assert b.endswith("profile (95 %): below 0.000381")
    # the kind of each interval, where the result gives it: a's joined with b's profile
    doc["interval_kind"] = {"a": "one-sigma-and-profiles", "b": "profile-95"}
    _, a, b = parameter_table(doc)
    assert a.endswith("1 sigma and profiles: 1.3 to 1.8")
    assert b.endswith("profile (95 %): below 0.000381")


def test_the_table_gives_the_serial_errors_where_the_residuals_are_correlated():
    """Where the residuals are serially correlated (the Karlsruhe tests: 9 to 12 times),
    the Gauss-Newton error alone understates the uncertainty: the table gives std_serial
    beside it; where they are not (the twin), the table is as it was."""
    from calibrate.result import parameter_table

    doc = {
        "fitted": ["a", "b"],
        "values": {"a": 1.5, "b": 2e-5},
        "std": {"a": 0.25, "b": None},
        "std_serial": {"a": 2.5, "b": None},
        "status": {"a": "weak", "b": "unidentifiable"},
        "interval": {"a": [1.3, 1.8], "b": [None, 3.81e-4]},
        "profiles": [{"name": "b"}],
        "serial_correlation": {"material": True},
    }
    head, a, b = parameter_table(doc)
    assert "serial correlation" in head
    assert a.split()[:8] == ["a", "1.5", "+-", "0.25", "serial", "+-", "2.5", "weak"]
    assert "serial" not in b and b.split()[2] == "unidentifiable"
    # the status column lines up with and without the serial cell
    assert a.index("weak") == b.index("unidentifiable")
    # (a whole number of three digits as it is, not 1e+02)
    doc["std_serial"]["a"] = 103.4
    assert parameter_table(doc)[1].split()[4:7] == ["serial", "+-", "103"]
    doc["serial_correlation"]["material"] = False
    head, a, _ = parameter_table(doc)
    assert "serial" not in head + a and a.split()[:5] == ["a", "1.5", "+-", "0.25", "weak"]


def test_a_resume_from_another_configuration_is_said(tmp_path):
    """--resume takes any result that fits the same names as its start; one written by a
    run with other tests or settings was taken without a word, its loss quoted as if it
    were this run's."""
    config = write_config(tmp_path / "cfg")
    out = tmp_path / "r.json"
    run(str(config), str(out), max_iter=1, progress=None)
    lines = []
    same = run(str(config), str(out), max_iter=1, progress=lines.append, resume=True)
    assert not [ln for ln in lines if "another configuration" in ln]
    assert "configuration_differed" not in same["resumed_from"]
    assert "_written_for" not in same["resumed_from"]
    config.write_text(config.read_text().replace("steps = 20", "steps = 20\nweight = 2.0"))
    lines = []
    other = run(str(config), str(out), max_iter=1, progress=lines.append, resume=True)
    (note,) = [ln for ln in lines if "another configuration" in ln]
    assert "note: r.json was written by a run of another configuration (its tests differ" in note
    assert other["resumed_from"]["configuration_differed"] == ["tests"]
    assert other["start"] == {n: same["params"][n] for n in same["fitted"]}


def test_a_resume_onto_the_result_of_another_fit_is_refused_and_leaves_it(tmp_path):
    """--resume onto a result that fits other parameters started from the configuration
    and wrote its checkpoints over that result (a first-use audit: a finished
    calibration lost to a mistyped --out, without a word under --quiet)."""
    from calibrate.config import ConfigError

    config = write_config(tmp_path / "cfg")
    out = tmp_path / "r.json"
    run(str(config), str(out), max_iter=1, progress=None)
    before = out.read_bytes()
    config.write_text(config.read_text().replace('fit = ["phi_0_deg", "k_p0"]', 'fit = ["k_p0"]'))
    with pytest.raises(ConfigError) as err:
        run(str(config), str(out), max_iter=1, progress=None, resume=True)
    text = str(err.value)
    assert "--resume: " in text and "['phi_0_deg', 'k_p0']" in text and "['k_p0']" in text
    assert "give another --out" in text
    assert out.read_bytes() == before
    # without --resume the same --out is replaced, as any output is
    assert run(str(config), str(out), max_iter=1, progress=None)["fitted"] == ["k_p0"]


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda s: s.replace("steps = 20", "steps = 20\nnoise = {q_kPa = 50.0}"), "tests"),
        (lambda s: s.replace("[options]", "[options]\nrobust = 'huber'"), "settings"),
    ],
)
def test_a_resume_from_another_noise_or_robust_loss_is_said(tmp_path, edit, key):
    """The noise of a series and the robust loss weigh the residuals and make the loss as
    much as a test's weight does; neither was recorded in the result (its tests' noise
    nowhere, robust beside the settings), so a resume from a result of another noise or
    loss was taken without a word and its loss quoted as if it were this run's."""
    config = write_config(tmp_path / "cfg")
    out = tmp_path / "r.json"
    plain = run(str(config), str(out), max_iter=1, progress=None)
    assert plain["tests"][0]["noise"] == {} and plain["settings"]["robust"] == "none"
    config.write_text(edit(config.read_text()))
    lines = []
    other = run(str(config), str(out), max_iter=1, progress=lines.append, resume=True)
    (note,) = [ln for ln in lines if "another configuration" in ln]
    assert f"(its {key} differ from this one's)" in note
    assert other["resumed_from"]["configuration_differed"] == [key]
    if key == "tests":
        assert other["tests"][0]["noise"] == {"q_kPa": 50.0}
    else:
        assert other["settings"]["robust"] == other["robust"] == "huber"


def test_a_point_whose_tied_parameter_leaves_its_range_is_rejected(tmp_path):
    """The fitted values' coordinates keep them in their ranges, a tied value only its
    source's: phi_mu_deg tied to phi_0_deg (ratio 33 / 29) was simulated at 96.7 degrees
    for phi_0_deg = 85, out of its range (0, 90), and gave a finite loss (a q of 77 kPa
    where 60 degrees give 9.7 MPa), a point the optimiser could accept and a result that
    micromech simulate --params refuses. It is now NaN, like a failed simulation, and
    said."""
    import jax

    from calibrate.cli import build_problem
    from calibrate.config import load_config

    config = write_config(tmp_path)
    config.write_text(config.read_text() + '\n[ties]\nphi_mu_deg = "phi_0_deg"\n')
    with jax.enable_x64(True):
        problem = build_problem(load_config(config))
        obj, tr = problem.objective, problem.transform
        ratio = 33.0 / 29.0  # (fontainebleau's phi_mu_deg / phi_0_deg)
        inside = obj.evaluate(tr.to_z([60.0, 13500.0]))  # phi_mu_deg 68.3
        assert inside.finite and np.all(np.isfinite(inside.r)) and obj.failure(inside) == ""
        outside = obj.evaluate(tr.to_z([85.0, 13500.0]))
        assert not outside.finite and np.all(np.isnan(outside.r))
        assert np.all(outside.status == 0)  # (its simulation ran to the end)
        why = obj.failure(outside)
        assert f"the tied phi_mu_deg = {ratio:g} x phi_0_deg = {ratio * 85.0:g}" in why
        assert "outside its range (0, 90)" in why


def test_a_column_read_at_some_strains_only_is_compared_there(tmp_path):
    """Bender G is read at a few strains of a test whose stresses are read at many; an
    empty field (a reading not taken) was refused as "not a number", so such data had to
    be interpolated (readings made up) or split into a second test simulated again. Each
    column is now compared at the strains where it was read: the sparse column's
    residuals are those of the full column at its readings' strains."""
    import jax

    from calibrate.cli import build_problem
    from calibrate.config import load_config

    full = write_config(tmp_path / "full")
    sparse = write_config(tmp_path / "sparse")
    text = (sparse.parent / "tx.csv").read_text().splitlines()
    header = text.index("eps_axial_pct,q_kPa,eps_vol_pct")
    kept = [3, 7, 11, 15, 19]  # (the largest eps_v among them: the same default noise)
    for i in range(20):
        if i not in kept:
            line = text[header + 1 + i].split(",")
            text[header + 1 + i] = ",".join(line[:2] + [""])
    (sparse.parent / "tx.csv").write_text("\n".join(text) + "\n")
    with jax.enable_x64(True):
        a = build_problem(load_config(full))
        b = build_problem(load_config(sparse))
        assert [len(s) for s in a.objective.series] == [20, 20]
        assert [len(s) for s in b.objective.series] == [20, 5]
        np.testing.assert_array_equal(
            b.objective.series[1].strain_pct, a.objective.series[1].strain_pct[kept]
        )
        ra, rb = a.objective.evaluate(a.z0).r, b.objective.evaluate(b.z0).r
    assert rb.shape == (25,) and np.all(np.isfinite(rb))
    np.testing.assert_allclose(rb[:20], ra[:20], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(rb[20:], ra[20:][kept], rtol=1e-12, atol=1e-12)


def test_a_triaxial_extension_from_a_data_file_is_calibrated(tmp_path):
    """An extension test's axial strain falls from 0, and LabTest took only a rising
    strain, so no extension data file could be read (the objective reads a falling
    series as extension, but only the twin's Series could use it); written in rising
    order, its readings were refused against a compression path. A strain never above 0
    may now fall, its default axial_strain_pct is 1.03 x its most negative strain, and a
    fit from 30 % off recovers the sand's parameters; rising negative strains are
    refused before any compile, saying to reverse the rows."""
    import jax

    import micromech as mm
    from calibrate.config import ConfigError, load_config

    with jax.enable_x64(True):
        scene = mm.scenes.drained_triaxial(100.0, -2.0, steps=40)
        res = mm.simulate(scene, mm.material("fontainebleau"), 0.6, rule="axisym-32")
    assert res.status == 0
    cols = {k: np.asarray(res[k])[1:] for k in ("eps_axial_pct", "q_kPa", "eps_vol_pct")}
    assert cols["eps_axial_pct"][-1] == pytest.approx(-2.0) and cols["q_kPa"][-1] < 0
    folder = tmp_path / "ext"
    folder.mkdir()
    write_csv(folder / "ext.csv", LabTest("ext", cols, {"p0_kpa": 100.0, "e0": 0.6}))
    config = folder / "cal.toml"
    text = (
        'fit = ["k_p0", "phi_mu_deg"]\n[material]\npreset = "fontainebleau"\n'
        "k_p0 = 9450.0\nphi_mu_deg = 23.1\n[options]\nmax_iter = 15\nprofile = false\n"
        "discretisation_check = false\n[[tests]]\nscene = 'drained-triaxial'\n"
        "data = 'ext.csv'\ncolumns = ['q_kPa', 'eps_vol_pct']\nsteps = 40\n"
    )
    config.write_text(text)
    (t,) = load_config(config).tests
    assert t.scene_args["axial_strain_pct"] == pytest.approx(-2.0 * 1.03)
    doc = run(str(config), str(folder / "r.json"), progress=None)
    assert doc["values"]["k_p0"] == pytest.approx(13500.0, rel=0.02)
    assert doc["values"]["phi_mu_deg"] == pytest.approx(33.0, rel=0.01)
    assert doc["tests"][0]["points"] == {"q_kPa": 40, "eps_vol_pct": 40}
    rising = {k: v[::-1] for k, v in cols.items()}
    write_csv(folder / "ext.csv", LabTest("ext", rising, {"p0_kpa": 100.0, "e0": 0.6}))
    with pytest.raises(ConfigError, match="no axial strain is above 0.*reverse the rows"):
        load_config(config)
    # (a rising record that ends at exactly 0, the extension's start last, is the same
    # reversal: LabTest takes a strain never above 0 as extension, so must the check)
    to_zero = {k: np.append(v, 0.0) for k, v in rising.items()}
    write_csv(folder / "ext.csv", LabTest("ext", to_zero, {"p0_kpa": 100.0, "e0": 0.6}))
    with pytest.raises(ConfigError, match="no axial strain is above 0.*reverse the rows"):
        load_config(config)
    with pytest.raises(DataError, match="strictly increasing \\(or, for an extension test"):
        LabTest("unload", {"eps_axial_pct": [3.0, 2.9, 2.5]})


def test_the_same_point_is_not_run_twice(tmp_path):
    """The command line evaluates the start and the optimiser starts from it: the model
    ran twice there, one evaluation of the fit's handful counted twice."""
    import jax

    from calibrate.cli import build_problem
    from calibrate.config import load_config

    with jax.enable_x64(True):
        obj = (problem := build_problem(load_config(write_config(tmp_path)))).objective
        z = np.array(problem.z0, float)
        first = obj.evaluate(z)
        assert obj.evaluate(z.copy()) is first and obj.evaluations == 1
        z[0] += 0.1  # (the caller's array changed after the call: another point)
        moved = obj.evaluate(z)
        assert obj.evaluations == 2 and not np.allclose(moved.r, first.r)
        assert np.array_equal(first.z, problem.z0)
        again = obj.evaluate(z, rerun=True)  # (to time an evaluation)
        assert obj.evaluations == 3 and again is not moved
        np.testing.assert_array_equal(again.r, moved.r)


def test_the_paths_in_a_result_are_relative_to_its_folder(tmp_path, monkeypatch):
    # config and data in one folder, the result in another, run from a third: `config`
    # was relative to the working directory, each test's `data` to the result's folder
    config = write_config(tmp_path / "inputs" / "cfg")
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    out = tmp_path / "results" / "run1" / "r.json"
    given = os.path.relpath(config)  # ../inputs/cfg/cal.toml, as a user types it
    doc = run(given, os.path.relpath(out), max_iter=1, progress=None)
    assert doc["config"] == os.path.join("..", "..", "inputs", "cfg", "cal.toml")
    assert doc["tests"][0]["data"] == os.path.join("..", "..", "inputs", "cfg", "tx.csv")
    # the tree moves as a whole: both still name the files, read from the result's folder
    moved = tmp_path / "elsewhere"
    moved.mkdir()
    shutil.move(tmp_path / "inputs", moved / "inputs")
    shutil.move(tmp_path / "results", moved / "results")
    folder = moved / "results" / "run1"
    assert (folder / doc["config"]).resolve() == (moved / "inputs" / "cfg" / "cal.toml")
    assert (folder / doc["tests"][0]["data"]).resolve() == (moved / "inputs" / "cfg" / "tx.csv")
    # --resume reads the result where the command line names it, from any directory
    monkeypatch.chdir(moved / "inputs")
    again = run("cfg/cal.toml", "../results/run1/r.json", max_iter=1, progress=None, resume=True)
    assert again["start"] == {n: doc["params"][n] for n in doc["fitted"]}
    assert again["resumed_from"]["file"] == "r.json"  # itself, from its own folder
    # a configuration loaded in one directory and run from another (a notebook that
    # changes directory in between): still named from the result's folder
    from calibrate.cli import run_config
    from calibrate.config import load_config

    cfg = load_config("cfg/cal.toml")
    monkeypatch.chdir(tmp_path)
    (moved / "results" / "run2").mkdir()
    third = run_config(cfg, str(moved / "results" / "run2" / "r.json"), max_iter=1, progress=None)
    assert third["config"] == os.path.join("..", "..", "inputs", "cfg", "cal.toml")
    assert again["config"] == os.path.join("..", "..", "inputs", "cfg", "cal.toml")


def test_a_result_says_whether_its_standard_errors_are_those_of_an_optimum(tmp_path):
    config = write_config(tmp_path)
    lines = []
    doc = run(str(config), str(tmp_path / "done.json"), progress=lines.append)
    assert doc["converged"] and doc["at_optimum"] is True and doc["at_optimum_reason"] is None
    assert not [line for line in lines if "optimum" in line]
    # a checkpoint (read while the fit runs), then Ctrl-C
    out, seen, lines = tmp_path / "stopped.json", {}, []

    def progress(line):
        lines.append(line)
        if line.startswith("lm start 0 iter   2"):
            seen["checkpoint"] = read_json(out)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(str(config), str(out), progress=progress)
    checkpoint, stopped = seen["checkpoint"], read_json(out)
    assert checkpoint["message"].startswith("checkpoint") and checkpoint["std"]
    assert checkpoint["at_optimum"] is False
    assert checkpoint["at_optimum_reason"].startswith("a checkpoint, written during the fit")
    assert stopped["at_optimum"] is False and "interrupted" in stopped["at_optimum_reason"]
    assert "not of an optimum" in stopped["at_optimum_reason"] and stopped["std"]
    assert "not of an optimum" in lines[-1] and lines[-1].startswith("interrupted")
    # an error during the fit
    out = tmp_path / "failed.json"

    def fails(line):
        if line.startswith("lm start 0 iter   2"):
            raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        run(str(config), str(out), progress=fails)
    failed = read_json(out)
    assert failed["at_optimum"] is False
    assert failed["at_optimum_reason"].startswith("the fit failed (RuntimeError)")
    # a finished fit that did not converge: the summary says so too
    lines = []
    doc = run(str(config), str(tmp_path / "short.json"), max_iter=1, progress=lines.append)
    assert doc["converged"] is False and doc["at_optimum"] is False
    reason = doc["at_optimum_reason"]
    assert reason.startswith("the fit ended without converging (stopped: max_iter")
    (said,) = [line for line in lines if line.startswith("not at an optimum: ")]
    assert "not of an optimum" in said
    assert lines.index(said) < lines.index(f"identifiability: {doc['identifiability']['summary']}")


def test_an_interrupted_multistart_counts_its_iterations(tmp_path):
    """An interrupted run's iterations were its progress lines, and a start skipped for
    NaN says so in one: Ctrl-C after three iterations and a skipped start wrote 4."""
    config = write_config(tmp_path)
    text = config.read_text().replace("max_iter = 30", "max_iter = 3")
    # (one start at a time: how far the others got is then fixed; in threads, below)
    options = "[options]\nmultistart = 4\nspread = 40.0\nworkers = 1"
    config.write_text(text.replace("[options]", options))
    lines = []

    def progress(line):
        lines.append(line)
        if "skipped" in line:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(str(config), str(tmp_path / "r.json"), progress=progress)
    iterations = [line for line in lines if " iter " in line]
    assert "lm start 3: the starting point gives NaN; skipped" in lines
    doc = read_json(tmp_path / "r.json")
    assert doc["message"].startswith("interrupted")
    # 3 for each start run (starts 1 and 2, a factor e**40 off, said "converged (stol)"
    # at their start, with losses 1e10 and 1e8 against start 0's 5e5, before session 23)
    assert doc["iterations"] == len(iterations) == 9


def test_a_multistart_in_threads_counts_what_it_did(tmp_path):
    """The starts in threads (``workers``): a finished run has the evaluations and
    iterations of the same run one start at a time, and an interrupted one the
    iterations of its progress lines, however far each start got."""
    config = write_config(tmp_path)
    text = config.read_text().replace("max_iter = 30", "max_iter = 3")
    for workers in (1, 3):
        options = f"[options]\nmultistart = 4\nspread = 0.5\nworkers = {workers}"
        config.write_text(text.replace("[options]", options))
        run(str(config), str(tmp_path / f"r{workers}.json"), progress=None)
    one, three = (read_json(tmp_path / f"r{w}.json") for w in (1, 3))
    assert three["workers"] == 3 and one["workers"] == 1
    for key in ("evaluations", "iterations", "loss", "values", "starts", "std"):
        assert three[key] == one[key], key
    lines = []

    def progress(line):
        lines.append(line)
        if sum(" iter " in line for line in lines) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(str(config), str(tmp_path / "r.json"), progress=progress)
    doc = read_json(tmp_path / "r.json")
    assert doc["message"].startswith("interrupted")
    assert doc["iterations"] == sum(" iter " in line for line in lines) >= 5


def test_data_that_go_back_over_the_loading_are_refused(tmp_path):
    # an unloading branch (axial strain falling from 8 to 0.1 %, the file indexed by
    # another column) of a test simulated in compression: read as extension, every
    # reading fell before the path's start and was compared with the initial state; the
    # fit "converged" at its start (gradient 0) with the data nowhere near the model
    config = write_config(tmp_path)
    strain = np.linspace(8.0, 0.1, 20)
    cols = {"eps_axial_pct": strain, "q_kPa": 300 * np.sqrt(strain), "eps_vol_pct": 8.1 - strain}
    meta = {"p0_kpa": 300.0, "e0": 0.55, "abscissa": "eps_vol_pct"}
    write_csv(tmp_path / "tx.csv", LabTest("tx", cols, meta))
    # (refused at load since session 26, before any compile, naming the file and key)
    with pytest.raises(ValueError) as err:
        run(str(config), str(tmp_path / "r.json"), max_iter=1, progress=None)
    text = str(err.value)
    assert "key 'tests[1].data': tx.csv: the axial strain falls, from 8 to 0.1 %" in text, text
    assert "an unloading branch" in text, text
    assert not (tmp_path / "r.json").exists()
    # (and by the objective, for series built without a configuration)
    from types import SimpleNamespace

    from calibrate.objective import Objective, Series
    from micromech.scenes import SCENES

    series = Series(0, "q_kPa", strain, cols["q_kPa"], label="tx")
    spec = SimpleNamespace(name="tx", scene=SCENES["drained-triaxial"]())
    fake = SimpleNamespace(series=[series], model=SimpleNamespace(specs=[spec]))
    ev = SimpleNamespace(paths=[{"eps_axial_pct": np.linspace(0.0, 8.3, 60)}])
    with pytest.raises(ValueError) as err:
        Objective.check_coverage(fake, ev)
    text = str(err.value)
    assert text.startswith("test tx: the data's axial strain decreases (8 to 0.1 %)"), text
    assert "below the simulated path's start (0 %); none lies there" in text, text
    # the same data loading (strain rising from 0.1 to 8 %) are read
    loading = {k: v[::-1] for k, v in cols.items()}
    write_csv(tmp_path / "tx.csv", LabTest("tx", loading, {"p0_kpa": 300.0, "e0": 0.55}))
    doc = run(str(config), str(tmp_path / "r.json"), max_iter=1, progress=None)
    assert doc["tests"][0]["points"] == {"q_kPa": 20, "eps_vol_pct": 20}


@pytest.mark.parametrize("scene", ["oedometer", "drained-triaxial", "cyclic-triaxial"])
def test_data_beyond_the_path_are_said_in_the_scene_s_terms(scene):
    # a Karlsruhe oedometer's loading (OE3, loose: 3.19 % at 407 kPa) on the preset's
    # stiff contacts ends at 0.33 %, and the error said "raise axial_strain_pct", a key
    # the oedometer scene refuses (it ends at its stress_end_kpa); a stress-controlled
    # cycle's first quarter (session 27) was said in an oedometer's terms
    from types import SimpleNamespace

    from calibrate.objective import Objective, Series
    from micromech.scenes import SCENES

    strain = np.linspace(0.0, 3.192, 28)
    series = Series(0, "void_ratio", strain, 0.99 - 0.02 * strain, label="OE3_load")
    spec = SimpleNamespace(name="OE3_load", scene=SCENES[scene]())
    fake = SimpleNamespace(series=[series], model=SimpleNamespace(specs=[spec]))
    ev = SimpleNamespace(paths=[{"eps_axial_pct": np.linspace(0.0, 0.325417, 120)}])
    with pytest.raises(ValueError) as err:
        Objective.check_coverage(fake, ev)
    text = str(err.value)
    assert text.startswith(
        "test OE3_load: data reach axial strain 3.192 % but the simulation stops at 0.325417 %; "
    ), text
    if scene == "oedometer":
        assert "raise axial_strain_pct" not in text
        assert "scene 'oedometer' takes no axial_strain_pct" in text
        assert "stress_end_kpa" in text and "strain_range_pct" in text
    elif scene == "cyclic-triaxial":
        assert "oedometer" not in text and "stress_end_kpa" not in text, text
        assert "first quarter cycle, which ends at q_amplitude_kpa in stress control" in text
    else:
        assert text.endswith("raise axial_strain_pct or drop the data beyond it")


ROOT = Path(__file__).resolve().parents[1]
# what python -m micromech does, plus an exit handler that says whether the interpreter
# shut down (leave_interrupted ends the process without)
ENTRY = (
    "import atexit, sys; atexit.register(print, 'exit handlers ran', file=sys.stderr); "
    "from micromech.cli import main; raise SystemExit(main())"
)


# the child's signal state at its start, its first line on stderr
SIGNAL_STATE = (
    "import os, signal, sys; p = '/proc/self/status'; "
    "st = [l.strip() for l in open(p) if l.startswith(('SigBlk', 'SigIgn'))] "
    "if os.path.exists(p) else []; "
    "print('signals at start:', repr(signal.getsignal(signal.SIGINT)), *st, "
    "file=sys.stderr, flush=True); "
    "signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT]); "
    "signal.signal(signal.SIGINT, signal.default_int_handler); "
)


def test_ctrl_c_during_the_compile_exits_130_without_a_shutdown(tmp_path):
    """Ctrl-C in XLA's compile: the message came, then the interpreter's shutdown crashed
    (exit 139 in a shell, -11 here; seen at 1-4 s into a 6 s compile). The compile is
    found by JAX's own log line before it; the signal comes 0.5 s into it.

    jaxlib let the SIGINT end the wait for the compile while XLA went on compiling in its
    threads, and the process still crashed (-11, in libjax_common.so or an LLVM worker)
    before its exit in 3 of 18 tries on a loaded machine (session 25): the command now
    holds the Ctrl-C until the compile has returned (micromech.cli.ctrl_c_after_compiles),
    which JAX's log line of the finished compile shows."""
    config = write_config(tmp_path)
    out = tmp_path / "r.json"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path, "JAX_LOG_COMPILES": "1"}
    argv = ["calibrate", str(config), "--out", str(out), "--no-compile-cache"]
    # (the child handles SIGINT as Python does by default in a shell's command, whatever
    # it inherited: a blocked or ignored SIGINT from the test process would make the run
    # ignore it; it once ended with rc 0 in the full suite, session 24, and the child's
    # first line says what it inherited)
    entry = SIGNAL_STATE + ENTRY
    proc = subprocess.Popen(
        [sys.executable, "-c", entry, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    try:
        before = []
        for line in proc.stderr:
            before.append(line)
            if line.startswith("Finished jaxpr to MLIR module conversion jit(residuals)"):
                break
        else:
            pytest.fail(f"no compile log line: {''.join(before)}")
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, (proc.returncode, before[0], stderr[-2000:])
    assert "interrupted before the first evaluation; nothing was written" in stderr
    assert "Traceback" not in stderr
    assert "exit handlers ran" not in stderr  # no interpreter shutdown to crash in
    assert stdout.startswith("compiling residuals and Jacobian") and not out.exists()
    # the compile ran to its end after the Ctrl-C, which was said
    held = stderr.index(HELD_CTRL_C)
    assert stderr.index("Finished XLA compilation of jit(residuals)") > held


# a process that ends (an error after the fit, a script's Ctrl-C) while the check's
# program is traced and compiled in its background thread: it leaves `delay` seconds
# after the thread has built the reference problem (a wrapper of _problem_at says when)
EXIT_DURING_COMPILE = """
import sys, threading, time
import jax
jax.config.update("jax_enable_x64", True)
from calibrate import discretisation
from calibrate.cli import build_problem
from calibrate.config import load_config
built, real = threading.Event(), discretisation._problem_at
def _problem_at(*args, **kwargs):
    out = real(*args, **kwargs)
    built.set()
    return out
discretisation._problem_at = _problem_at
cfg = load_config(sys.argv[1])
prepared = discretisation.prepare(cfg, build_problem(cfg))
assert built.wait(300)
time.sleep(float(sys.argv[2]))
print("leaving", prepared._thread.is_alive(), flush=True)
sys.exit(2)
"""


def test_a_process_ending_while_the_check_compiles_exits_cleanly(tmp_path):
    """The interpreter's shutdown with XLA tracing or compiling in a daemon thread
    aborted the process ('FATAL: exception not rethrown', exit 134) after the error it
    was leaving with, in about half the tries; the thread is no daemon, so the shutdown
    waits for it. Two tries, 0 and 0.8 s into the trace."""
    config = write_config(tmp_path)
    config.write_text(
        config.read_text().replace("discretisation_check = false", "discretisation_check = true")
    )
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    for delay in ("0", "0.8"):
        proc = subprocess.run(
            [sys.executable, "-c", EXIT_DURING_COMPILE, str(config), delay],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": path},
            cwd=tmp_path,
            timeout=300,
        )
        assert proc.stdout.startswith("leaving"), (delay, proc.stdout, proc.stderr)
        assert proc.returncode == 2, (delay, proc.returncode, proc.stderr)
        assert "FATAL" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_the_residual_check_counts_only_the_starts_that_ran(tmp_path):
    """A result above the noise level says how many starts "ended no lower": a start
    skipped for NaN (start 3 of these four, a factor e**40 off) was counted, "4 starts
    ended no lower" of a fit whose three starts alone ran."""
    config = write_config(tmp_path)
    text = config.read_text().replace("max_iter = 30", "max_iter = 3")
    options = "[options]\nmultistart = 4\nspread = 40.0\nworkers = 1"
    config.write_text(text.replace("[options]", options))
    doc = run(str(config), str(tmp_path / "r.json"), progress=None)
    assert [s["z"] is None for s in doc["starts"]] == [False, False, False, True]
    check = doc["residual_check"]
    assert check["level"] == "above" and check["sds_from_1"] > 1e4
    assert "a local minimum (3 starts ended no lower)" in check["summary"]
