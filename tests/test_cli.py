"""The ``micromech`` command line: the documented example, parameter layering, loading
flags, exit codes and bad input rejected with a message naming the field (no traceback).

Runs in-process through ``micromech.cli.main`` (the jit cache is shared, so the same
scene shapes compile once) and, for the no-traceback checks, as ``python -m micromech``.
"""

from __future__ import annotations

import inspect
import io
import json
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import micromech as mm
from micromech import program_cache
from micromech.cli import SCENE_FLAGS, main
from micromech.observables import REQUIRED_CSV
from micromech.params import PARAM_NAMES
from micromech.scenes import SCENES

TRIAX = ["simulate", "--scene", "drained-triaxial", "--p0-kpa", "100"]
EXAMPLE = [*TRIAX, "--material", "fontainebleau", "--e0", "0.57", "--axial-strain-pct", "20"]
STEPS = ["--steps", "60"]
# Every clean axisymmetric run has 60 steps: the control arrays then have one shape and
# each (scheme, bonded) configuration compiles once for the whole module.
ISO = ["simulate", "--scene", "isotropic", "--e0", "0.57", "--p0-kpa", "100", *STEPS]


TWIN = Path(__file__).resolve().parents[1] / "data" / "twin" / "calibrate.toml"


def cli(argv, capsys):
    """(exit code, stdout, stderr) of an in-process run."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def read(path):
    """The CSV columns as a dict of arrays (comment lines skipped)."""
    with open(path) as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    names = lines[0].strip().split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The README/issue example, clean sand, 60 steps: its CSV columns."""
    out = tmp_path_factory.mktemp("example") / "result.csv"
    code = main([*EXAMPLE, "--out", str(out), *STEPS])
    assert code == 0
    return read(out)


@pytest.fixture(scope="module")
def grouted(tmp_path_factory):
    out = tmp_path_factory.mktemp("grouted") / "grouted.csv"
    assert main([*EXAMPLE, "--grout", "intra-j-0.175", "--out", str(out), *STEPS]) == 0
    return read(out)


def test_example_writes_required_columns_and_summary(tmp_path, capsys):
    out = tmp_path / "result.csv"
    code, stdout, err = cli([*EXAMPLE, "--out", out, *STEPS], capsys)
    assert code == 0, err
    cols = read(out)
    assert list(cols)[: len(REQUIRED_CSV)] == list(REQUIRED_CSV)
    assert len(cols["q_kPa"]) == 61  # initial state plus one row per step
    q = cols["q_kPa"]
    assert q.max() > 100.0  # dense sand at 100 kPa: peak stress ratio well above 1
    assert q[-1] < q.max()  # softening after the peak
    assert cols["eps_vol_pct"][-1] < 0  # dense sand dilates
    assert cols["p_kPa"][0] == pytest.approx(100.0)
    assert cols["void_ratio"][0] == pytest.approx(0.57)
    assert np.all(cols["bond_ratio"] == 0)  # clean sand
    line = stdout.strip().splitlines()
    assert len(line) == 1
    assert line[0].startswith("drained-triaxial, 60 steps on axisym-32 (heun): status 0")
    assert "status 0" in line[0] and f"peak q {q.max():.4g} kPa" in line[0]
    assert f"final eps_vol {cols['eps_vol_pct'][-1]:.4g} %" in line[0] and "wall" in line[0]


@pytest.mark.parametrize("scheme", ["euler", "heun"])
def test_axial_strain_reaches_target(scheme, example, tmp_path):
    if scheme == "heun":
        cols = example
    else:
        out = tmp_path / "euler.csv"
        assert main([*EXAMPLE, "--out", str(out), *STEPS, "--scheme", "euler"]) == 0
        cols = read(out)
    assert cols["eps_axial_pct"][-1] == pytest.approx(20.0, abs=0.01)


def test_grout_raises_peak(example, grouted):
    assert grouted["q_kPa"].max() > 1.3 * example["q_kPa"].max()
    assert grouted["bond_ratio"][0] == pytest.approx(1.0)
    # damage is irreversible: the bond ratio never rises, and shearing to 20 % breaks
    # a large part of the bonds
    assert np.all(np.diff(grouted["bond_ratio"]) <= 1e-12)
    assert grouted["bond_ratio"][-1] < 0.8


def test_steps_given_as_the_grouted_default_run_as_the_default(tmp_path, capsys):
    """--steps 1600 on a grouted drained triaxial, the default count, ran axisym-32
    (2.5 % off its converged path) where the same command without it ran axisym-512
    (0.40 %): both now run the default rule, give the same CSV, and say which rule ran.
    --rule still picks another."""
    args = [*TRIAX, "--grout", "intra-j-0.175", "--e0", "0.57", "--axial-strain-pct", "2"]
    runs = {}
    for label, extra in (("default", []), ("given", ["--steps", "1600"])):
        out = tmp_path / f"{label}.csv"
        code, stdout, err = cli([*args, *extra, "--out", out], capsys)
        assert code == 0, err
        assert "drained-triaxial, 1600 steps on axisym-512 (heun): status 0" in stdout
        runs[label] = out.read_text()
    assert runs["given"] == runs["default"]
    code, stdout, err = cli(
        [*args, "--steps", "1600", "--rule", "axisym-32", "--out", tmp_path / "cheap.csv"], capsys
    )
    assert code == 0, err
    assert "1600 steps on axisym-32 (heun)" in stdout
    assert (
        read(tmp_path / "cheap.csv")["eps_vol_pct"][-1]
        != read(tmp_path / "given.csv")["eps_vol_pct"][-1]
    )


def test_grout_flags_default_to_intra_j_and_override_preset(grouted, tmp_path):
    same = tmp_path / "same.csv"
    assert main([*EXAMPLE, "--fad0-n", "0.01", "--out", str(same), *STEPS]) == 0
    for k in REQUIRED_CSV:  # fad0_n alone: the other four from intra-j-0.175
        np.testing.assert_array_equal(read(same)[k], grouted[k])
    # flags over a preset: intra-j-0.175 with the C/W 0.23 adhesion is intra-j-0.23
    flags, preset = tmp_path / "flags.csv", tmp_path / "preset.csv"
    args = ["--grout", "intra-j-0.175", "--fad0-n", "0.015", "--xi", "25"]
    assert main([*EXAMPLE, *args, "--out", str(flags), *STEPS]) == 0
    assert main([*EXAMPLE, "--grout", "intra-j-0.23", "--out", str(preset), *STEPS]) == 0
    for k in REQUIRED_CSV:
        np.testing.assert_array_equal(read(flags)[k], read(preset)[k])
    assert read(flags)["q_kPa"].max() > grouted["q_kPa"].max()  # more grout, stronger


def test_set_changes_result_and_is_recorded(example, tmp_path):
    out = tmp_path / "soft.csv"
    assert main([*EXAMPLE, "--set", "k_p0=5000", "--out", str(out), *STEPS]) == 0
    soft = read(out)
    # a smaller plastic sliding stiffness: less stress for the same early strain
    assert soft["q_kPa"][5] < 0.98 * example["q_kPa"][5]
    with open(out) as fh:
        assert "# k_p0 = 5000\n" in fh.read()


def test_a_bond_set_on_clean_sand_needs_its_other_grout_constants(tmp_path, capsys):
    """--set fad0_n alone on clean sand would bond it with the clean preset's
    placeholders (xi 0, eta_b 1 mm, beta 0): refused, where --fad0-n fills them in."""
    out = tmp_path / "r.csv"
    code, _, err = cli([*EXAMPLE, "--set", "fad0_n=0.01", "--out", out, *STEPS], capsys)
    assert code == 2 and "--set fad0_n=0.01" in err and "xi" in err and "--fad0-n" in err
    assert not out.exists()
    every = ["fad0_n=0.01", "xi=20", "eta_b_mm=0.004", "delta_b_mm=0", "beta=2"]
    sets = [a for kv in every for a in ("--set", kv)]
    assert cli([*EXAMPLE, *sets, "--out", out, *STEPS], capsys)[0] == 0


def test_very_coarse_steps_get_a_note_and_still_run(tmp_path, capsys):
    code, _, err = cli([*EXAMPLE, "--out", tmp_path / "r.csv", "--steps", "12"], capsys)
    assert code == 0 and "note: --steps 12 is fewer than 1/4 of this scene's default 50" in err
    code, _, err = cli([*EXAMPLE, "--out", tmp_path / "r.csv", *STEPS], capsys)
    assert code == 0 and "note" not in err


def test_params_round_trip(grouted, tmp_path):
    params = tmp_path / "calibrated.json"
    pub = mm.to_public(mm.material("fontainebleau", "intra-j-0.175"))
    params.write_text(json.dumps({"params": pub, "loss": 0.0}))
    out = tmp_path / "from_params.csv"
    args = [*TRIAX, "--e0", "0.57", "--axial-strain-pct", "20", "--params", str(params)]
    args += ["--out", str(out), *STEPS]
    assert main(args) == 0
    for k in REQUIRED_CSV:
        np.testing.assert_array_equal(read(out)[k], grouted[k])


def test_params_then_set(example, tmp_path):
    params = tmp_path / "calibrated.json"
    params.write_text(json.dumps({"params": {"k_p0": 5000.0}}))
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main([*EXAMPLE, "--params", str(params), "--out", str(a), *STEPS]) == 0
    assert main([*EXAMPLE, "--set", "k_p0=5000", "--out", str(b), *STEPS]) == 0
    np.testing.assert_array_equal(read(a)["q_kPa"], read(b)["q_kPa"])
    c = tmp_path / "c.csv"
    preset_kp0 = mm.to_public(mm.material())["k_p0"]
    override = ["--params", str(params), "--set", f"k_p0={preset_kp0!r}"]
    assert main([*EXAMPLE, *override, "--out", str(c), *STEPS]) == 0  # --set wins
    np.testing.assert_array_equal(read(c)["q_kPa"], example["q_kPa"])


def test_extension_with_negative_axial_strain(tmp_path):
    out = tmp_path / "ext.csv"
    args = [*TRIAX, "--e0", "0.57", "--axial-strain-pct", "-5", "--out", str(out), *STEPS]
    assert main(args) == 0
    cols = read(out)
    assert cols["q_kPa"].min() < -30.0 and cols["q_kPa"].max() <= 1e-9
    assert cols["eps_axial_pct"][-1] < -4.5
    assert cols["sigma_radial_kPa"] == pytest.approx(100.0)


@pytest.mark.parametrize("scheme", ["euler", "heun"])
def test_stress_end_isotropic(scheme, tmp_path):
    out = tmp_path / "iso.csv"
    assert main([*ISO, "--stress-end-kpa", "500", "--scheme", scheme, "--out", str(out)]) == 0
    cols = read(out)
    assert cols["p_kPa"][-1] == pytest.approx(500.0, rel=1e-6)
    assert cols["q_kPa"] == pytest.approx(0.0, abs=1e-6)
    assert cols["void_ratio"][-1] < cols["void_ratio"][0]


@pytest.mark.parametrize("scene", ["oedometer", "isotropic"])
def test_unloading_from_the_default_stress_end(scene, tmp_path):
    # --unload-to-kpa alone was refused ("needs --stress-end-kpa"), while micromech info
    # lists the stress end a scene takes without the flag (400 and 1000 kPa): the test
    # now loads there and unloads, as the scene does in Python
    import inspect

    from micromech.scenes import SCENES

    end = inspect.signature(SCENES[scene]).parameters["stress_end_kpa"].default
    out = tmp_path / "un.csv"
    args = [*ISO, "--unload-to-kpa", "50", "--out", str(out)]
    args[2] = scene
    assert main(args) == 0
    sa = read(out)["sigma_axial_kPa"]
    assert sa.max() == pytest.approx(end, rel=1e-6) and sa[-1] == pytest.approx(50.0, rel=1e-6)
    err = tmp_path / "no.csv"  # above the default end: refused as an unloading that rises
    args = [*ISO, "--unload-to-kpa", str(2 * end), "--out", str(err)]
    args[2] = scene
    assert main(args) == 2 and not err.exists()


@pytest.mark.parametrize("scheme", ["euler", "heun"])
def test_stress_end_oedometer_and_unloading(scheme, tmp_path):
    out = tmp_path / "oed.csv"
    args = [*ISO, "--stress-end-kpa", "400", "--unload-to-kpa", "200"]
    args[2] = "oedometer"
    assert main([*args, "--scheme", scheme, "--out", str(out)]) == 0
    cols = read(out)
    sa = cols["sigma_axial_kPa"]
    assert sa.max() == pytest.approx(400.0, rel=1e-6)
    assert sa[-1] == pytest.approx(200.0, rel=1e-6)
    assert cols["eps_radial_pct"] == pytest.approx(0.0, abs=1e-9)
    # the file says what was run: the start and the programme, not only the scene's name
    meta = dict(
        ln[2:].strip().split(" = ", 1) for ln in out.read_text().splitlines() if " = " in ln
    )
    assert meta["sigma0_kpa"] == "100, 100" and meta["e0"] == "0.57"
    assert meta["programme"] == (
        "30 steps: sig_a to 400 kPa, eps_r held; 30 steps: sig_a to 200 kPa, eps_r held"
    )


def test_mixed_path_from_toml(tmp_path):
    path = tmp_path / "path.toml"
    path.write_text(
        "sigma0_kpa = 100\n"
        "[[segments]]\nsteps = 10\neps_11_pct = 0.5\n"
        "[[segments]]\nsteps = 10\nsigma_11_kpa = 100.0\n"
    )
    out = tmp_path / "mixed.csv"
    args = ["simulate", "--scene", "mixed", "--path", str(path), "--e0", "0.57"]
    assert main([*args, "--out", str(out)]) == 0
    cols = read(out)
    assert len(cols["q_kPa"]) == 21
    assert cols["q_kPa"][10] > 50.0  # sheared by the strain-controlled segment
    assert abs(cols["q_kPa"][-1]) < 0.2 * cols["q_kPa"][10]  # and unloaded toward q = 0


@pytest.mark.parametrize(
    ("scene", "flags", "said", "unsaid"),
    [
        ("isotropic", [], ["final p' {p_kPa}", "eps_vol {eps_vol_pct}", "void ratio {void_ratio}"],
         "peak q"),
        ("oedometer", [], ["final sigma_axial {sigma_axial_kPa} kPa at eps_axial {eps_axial_pct}",
         "(K0 = sigma_radial / sigma_axial {K0})", "void ratio {void_ratio}"], "peak q"),
        ("undrained-triaxial", ["--axial-strain-pct", "2"],
         ["peak q", "final p' {p_kPa} kPa, u {u_kPa} kPa"], "eps_vol"),
    ],
)  # fmt: skip
def test_the_summary_gives_the_quantities_of_the_scene(
    scene, flags, said, unsaid, tmp_path, capsys
):
    """A first-use audit: the summary said "peak q 0 kPa at eps_axial 0 %" of an
    isotropic test, the peak q of an oedometer's K0 loading, and "final eps_vol 8.6e-14 %"
    of an undrained one; each now gives what its test measures, at the CSV's last row."""
    out = tmp_path / "r.csv"
    argv = ["simulate", "--scene", scene, "--e0", "0.6", *STEPS, *flags, "--out", out]
    code, stdout, _ = cli(argv, capsys)
    assert code == 0
    cols = read(out)
    last = {k: f"{v[-1]:.4g}" for k, v in cols.items()}
    last["K0"] = f"{cols['sigma_radial_kPa'][-1] / cols['sigma_axial_kPa'][-1]:.3g}"
    for text in said:
        assert text.format(**last) in stdout, (text, stdout)
    assert unsaid not in stdout


def test_a_stopped_run_writes_no_row_of_a_state_the_model_refuses(tmp_path, capsys):
    """A dense packing (e0 0.2) pressed isotropically to 1 GPa leaves the packing
    relation's range (e < 0.16) at step 5: the check of that state stops the run
    (status 3). Its row was written, the CSV's last (and with --rule gauss-2x2, a
    rule refused since, a drained triaxial's step 1, e = -1 and q = 8e32 kPa, was the
    summary's peak q); the
    rows now end with the state before it, and the summary speaks of those."""
    out = tmp_path / "dense.csv"
    args = ["simulate", "--scene", "isotropic", "--e0", "0.2", "--p0-kpa", "100"]
    args += ["--stress-end-kpa", "1000000", "--steps", "20", "--refine", "0"]
    code, stdout, err = cli([*args, "--out", out], capsys)
    assert code == 3 and "status 3 (void ratio), stopped at step 6" in stdout
    cols = read(out)
    assert len(cols["q_kPa"]) == 5 and cols["step"][-1] == 4  # states 0-4; 5 refused
    assert np.all(cols["void_ratio"] >= 0.16) and np.all(np.diff(cols["p_kPa"]) > 0)
    assert f"{len(cols['q_kPa'])} rows, to step 4" in stdout
    assert f"eps_vol {cols['eps_vol_pct'][-1]:.4g} %" in stdout
    assert f"void ratio {cols['void_ratio'][-1]:.4g};" in stdout


def test_stopped_run_writes_rows_and_exits_3(tmp_path, capsys):
    """Drained extension of grouted sand goes into real tension at -0.05 % axial strain
    (a documented refusal, status 2): the CLI writes the rows computed and exits 3.
    (Isotropic compression to 10 GPa, the case used before, now completes: the Heun
    step no longer overshoots the void ratio below 0 on its predictor.)"""
    out = tmp_path / "stopped.csv"
    args = [
        "simulate",
        "--scene",
        "drained-triaxial",
        "--grout",
        "intra-j-0.175",
        "--e0",
        "0.5285",
        "--p0-kpa",
        "100",
        "--axial-strain-pct",
        "-5",
        *STEPS,
    ]
    code, stdout, err = cli([*args, "--out", out], capsys)
    assert code == 3
    assert "tension" in err and "status 2" in stdout
    cols = read(out)
    assert 1 <= len(cols["q_kPa"]) < 61
    assert cols["q_kPa"][-1] < 0  # it stopped in extension
    # how it ended, as key = value lines for a script (session 25: only the first line's
    # words said it): the step refused, whose start state, a contact in tension, is not
    # written: the last row is the state before it
    meta = dict(ln[2:].split(" = ", 1) for ln in out.read_text().splitlines()[1:3])
    assert meta["status"] == "contact lost"
    assert int(meta["failed_step"]) == int(cols["step"][-1]) + 2
    assert f"stopped at step {meta['failed_step']}:" in out.read_text().splitlines()[0]
    ok = ["simulate", "--scene", "drained-triaxial", "--e0", "0.6", "--p0-kpa", "100", *STEPS]
    code, _, _ = cli([*ok, "--out", out], capsys)
    lines = out.read_text().splitlines()
    assert code == 0 and "# status = ok" in lines and not any("failed_step" in x for x in lines)


def test_refine_flag(tmp_path, capsys):
    """Ten strain cycles in 82 steps (2 per quarter cycle) overshoot into tension at the
    first reversal; by default the command runs the test again with 164 steps and says
    so; --refine 0 reports the stop (exit 3)."""
    args = [
        "simulate",
        "--scene",
        "cyclic-triaxial",
        "--p0-kpa",
        "100",
        "--material",
        "fontainebleau",
        "--e0",
        "0.547",
        "--cycles",
        "10",
        "--amplitude-pct",
        "0.5",
        "--steps",
        "82",
    ]
    code, stdout, _ = cli([*args, "--out", tmp_path / "a.csv"], capsys)
    assert code == 0 and "165 rows" in stdout and "doubled" in stdout
    code, stdout, err = cli([*args, "--refine", "0", "--out", tmp_path / "b.csv"], capsys)
    assert code == 3 and "status 2" in stdout
    code, _, err = cli([*args, "--refine", "-1", "--out", tmp_path / "c.csv"], capsys)
    assert code == 2 and "must be >= 0" in err


def test_density_index(example, tmp_path):
    out = tmp_path / "id.csv"
    i_d = (0.88 - 0.57) / (0.88 - 0.51)
    args = [*TRIAX, "--density-index", repr(i_d), "--axial-strain-pct", "20"]
    assert main([*args, "--out", str(out), *STEPS]) == 0
    np.testing.assert_allclose(read(out)["q_kPa"], example["q_kPa"], rtol=1e-9)


def test_info_lists_presets_scenes_and_ranges(capsys):
    code, out, _ = cli(["info"], capsys)
    assert code == 0
    for name in [*PARAM_NAMES, *SCENES, "mixed", "intra-j-0.175", "fontainebleau"]:
        assert name in out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("phi_mu_deg"))
    assert "deg" in line and "(0, 90)" in line
    line = next(ln for ln in out.splitlines() if "grouted (f_ad0 > 0)" in ln)
    assert "drained-triaxial 1600 with axisym-512" in line
    assert "the rule also with --steps, unless --rule is given" in line


def test_info_and_help_say_simple_shear_is_at_constant_volume(capsys):
    """simple-shear holds eps_11, eps_22 and eps_33 (its p' went 100 -> 2523 kPa at 5 %
    shear strain), but --help, info and the README said only "simple shear"."""
    code, out, _ = cli(["info"], capsys)
    line = next(ln for ln in out.splitlines() if ln.startswith("  simple-shear:"))
    assert code == 0 and "constant volume" in line and "eps_22" in line
    code, out, _ = cli(["simulate", "--help"], capsys)
    assert code == 0 and out.count("constant volume") >= 2  # --scene, --shear-strain-pct
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "simple shear (at constant volume" in readme
    # the documented numbers are the model's (ten steps: the run holds the strains)
    scene = mm.scenes.simple_shear(100.0, 5.0, steps=10)
    res = mm.simulate(scene, mm.material(), 0.57, rule="gauss-6x12")
    for k in ("eps_11_pct", "eps_22_pct", "eps_33_pct"):
        assert np.max(np.abs(res[k])) < 1e-9
    assert res["p_kPa"][-1] > 10 * res["p_kPa"][0]


def test_info_shows_each_loading_flag_with_the_value_a_run_takes_without_it(capsys, tmp_path):
    """The loading flags' defaults were nowhere to be read (neither --help nor info): a
    drained triaxial run without --p0-kpa and --axial-strain-pct ran at 100 kPa to 20 %
    unsaid. info's scenes table now gives each flag its default, and a run without the
    flags takes those values."""
    code, out, _ = cli(["info"], capsys)
    assert code == 0
    rows = {ln.split()[0]: ln.split()[2:] for ln in out.splitlines() if ln.startswith("  ")}
    shown = {n: dict(zip(rows[n][::2], rows[n][1::2], strict=True)) for n in SCENES}
    for name, builder in SCENES.items():
        takes = inspect.signature(builder).parameters
        want = {f: takes[k].default for k, f in SCENE_FLAGS.items() if k in takes}
        assert set(shown[name]) == set(want), name
        for flag, value in want.items():
            text = "(none)" if value is None else f"{value:g}"
            assert shown[name][flag] == text, (name, flag)
    assert shown["drained-triaxial"] == {"--p0-kpa": "100", "--axial-strain-pct": "20", "--k0": "1"}
    path = tmp_path / "tx.csv"
    argv = ["simulate", "--scene", "drained-triaxial", "--e0", "0.6", "--steps", "10"]
    assert cli([*argv, "--out", path], capsys)[0] == 0
    cols = read(path)
    assert cols["eps_axial_pct"][-1] == pytest.approx(20.0, rel=1e-9)
    assert cols["sigma_radial_kPa"][0] == pytest.approx(100.0, rel=1e-9)


# ------------------------------------------------------------------------ bad input

BAD_IN_PROCESS = [
    (["--e0", "0"], "e0"),
    (["--e0", "1.7"], "e0"),
    (["--e0", "0.57", "--p0-kpa", "0"], "--p0-kpa=0.0"),
    (["--e0", "0.57", "--set", "phi_mu_deg=90"], "phi_mu_deg"),
    (["--e0", "0.57", "--set", "phi_0_deg=-5"], "phi_0_deg"),
    (["--e0", "0.57", "--set", "nonsense=1"], "nonsense"),
    (["--e0", "0.57", "--set", "k_p0=abc"], "k_p0"),
    (["--e0", "0.57", "--rule", "gauss-zero"], "rule"),
    (["--e0", "0.57", "--material", "quartz"], "material"),
    (["--e0", "0.57", "--grout", "epoxy"], "grout"),
    (["--e0", "0.57", "--xi", "10"], "--fad0-n"),
    (["--e0", "0.57", "--fad0-n", "-1"], "fad0_n"),
    (["--e0", "0.57", "--stress-end-kpa", "300"], "--stress-end-kpa"),
    (["--density-index", "1.5"], "--density-index=1.5 is not allowed; it must be within [0, 1]"),
    (["--e0", "inf"], "--e0"),
    (["--e0", "0.57", "--steps", "0"], "--steps"),
    # empty names (an unset variable): were read as the defaults
    (["--e0", "0.57", "--material", ""], "unknown material preset ''; allowed: fontainebleau"),
    (["--e0", "0.57", "--grout", ""], "unknown grout preset ''; allowed: clean"),
    (["--e0", "0.57", "--params", ""], "--params '': cannot read the file"),
    (["--e0", "0.57", "--set", "phi_0_deg=89.95"], "phi_0_deg=89.95 is outside its allowed range"),
]


@pytest.mark.parametrize("extra,field", BAD_IN_PROCESS)
def test_bad_input_in_process(extra, field, tmp_path, capsys):
    out = tmp_path / "never.csv"
    base = ["simulate", "--scene", "drained-triaxial"]
    if "--p0-kpa" not in extra:  # (an option given twice is refused)
        base += ["--p0-kpa", "100"]
    code, _, err = cli([*base, *extra, "--out", out, *STEPS], capsys)
    assert code == 2
    assert field in err and "error" in err and "Traceback" not in err
    assert not out.exists()
    assert os.listdir(tmp_path) == []  # no temporary file left either


# A value each scene flag refuses, whichever scene takes it (the unloading after a loading)
BAD_SCENE_VALUES = {
    "p0_kpa": ["-1"],
    "axial_strain_pct": ["0"],
    "stress_end_kpa": ["0"],
    "unload_to_kpa": ["0", "--stress-end-kpa", "100"],
    "shear_strain_pct": ["0"],
    "cycles": ["20000"],
    "amplitude_pct": ["0"],
    "q_amplitude_kpa": ["-5"],
    "cavitation_kpa": ["-3"],
    "k0": ["0"],
}
FLAG_CASES = [
    (scene, keyword)
    for scene, builder in SCENES.items()
    for keyword in SCENE_FLAGS
    if keyword in inspect.signature(builder).parameters
]


@pytest.mark.parametrize(("scene", "keyword"), FLAG_CASES)
def test_a_refused_scene_value_is_named_by_its_flag(scene, keyword, tmp_path, capsys):
    """The builders' messages name their keywords (amplitude_pct=0.0, for Python); the
    command line's name the flag typed (--amplitude-pct=0.0)."""
    assert set(BAD_SCENE_VALUES) == set(SCENE_FLAGS)
    flag = SCENE_FLAGS[keyword]
    argv = ["simulate", "--scene", scene, "--e0", "0.57", "--out", tmp_path / "r.csv"]
    code, out, err = cli([*argv, flag, *BAD_SCENE_VALUES[keyword]], capsys)
    assert code == 2 and out == "" and "Traceback" not in err
    assert err.startswith(f"micromech: error: {flag}={BAD_SCENE_VALUES[keyword][0]}")
    assert f"{keyword}=" not in err.replace(f"{flag}=", "")
    assert os.listdir(tmp_path) == []


def test_unknown_scene_rejected(tmp_path, capsys):
    code, _, err = cli(
        ["simulate", "--scene", "triaxial", "--e0", "0.57", "--out", "r.csv"], capsys
    )
    assert code == 2 and "--scene" in err and "drained-triaxial" in err


USAGE_ERRORS = [  # (arguments, the message's start after "micromech: error: ", its --help)
    (["bogus"], "argument COMMAND: invalid choice: 'bogus'", "micromech"),
    (["--bogus"], "unrecognized arguments: --bogus", "micromech"),
    (["info", "--bogus"], "unrecognized arguments: --bogus", "micromech info"),
    (
        ["simulate", "--scene", "isotropic", "--e0", "0.6", "--out", "r.csv", "--bogus"],
        "unrecognized arguments: --bogus",
        "micromech simulate",
    ),
    (
        ["simulate", "--e0", "0.6"],
        "the following arguments are required: --scene, --out",
        "micromech simulate",
    ),
    (
        ["simulate", "--scheme", "rk4"],
        "argument --scheme: invalid choice: 'rk4'",
        "micromech simulate",
    ),
    (
        ["simulate", "--refine", "-1"],
        "argument --refine: -1 is not allowed; it must be >= 0",
        "micromech simulate",
    ),
    (["simulate", "--cycles"], "argument --cycles: expected one argument", "micromech simulate"),
    (
        ["reproduce-paper"],
        "the following arguments are required: --out",
        "micromech reproduce-paper",
    ),
    (
        # (the last, kept, is refused by the command: no paper is run without the check)
        ["reproduce-paper", "--out", "a", "--out", ""],
        "--out given twice: 'a' and ''; give it once",
        "micromech reproduce-paper",
    ),
    (
        ["reproduce-paper", "--out", "a", "--quick=1"],
        "argument --quick: ignored explicit argument '1'",
        "micromech reproduce-paper",
    ),
    (
        ["calibrate"],
        "the following arguments are required: CONFIG.toml, --out",
        "micromech calibrate",
    ),
    (
        ["calibrate", "c.toml", "d.toml", "--out", "r.json"],
        "unrecognized arguments: d.toml",
        "micromech calibrate",
    ),
    (
        ["calibrate", "c.toml", "--out", "r.json", "--max-iter", "x"],
        "argument --max-iter: 'x' is not an integer",
        "micromech calibrate",
    ),
    (
        ["calibrate", "c.toml", "--out", "r.json", "--max-iter", "5", "--max-iter", "9"],
        "--max-iter given twice: 5 and 9",
        "micromech calibrate",
    ),
]


@pytest.mark.parametrize(("argv", "start", "prog"), USAGE_ERRORS)
def test_usage_errors_are_one_line_of_micromech_error(tmp_path, capsys, argv, start, prog):
    """argparse printed its usage, then "micromech simulate: error: ...", where every
    other error of the command line is one line "micromech: error: ..."; and it kept the
    last of an option given twice."""
    code, out, err = cli(argv, capsys)
    assert code == 2 and out == ""
    assert err.startswith(f"micromech: error: {start}"), err
    assert err.endswith(f" ('{prog} --help' lists the options)\n") and err.count("\n") == 1, err


def test_options_meant_to_repeat_still_do():
    from micromech.cli import _parser

    argv = ["simulate", "--scene", "isotropic", "--e0", "0.6", "--out", "r.csv"]
    args = _parser().parse_args([*argv, "--set", "k_p0=5000", "--set", "m=0.5", "--steps", "5"])
    assert args.set == ["k_p0=5000", "m=0.5"] and args.steps == 5
    assert not hasattr(args, "_given_once")  # (the bookkeeping of options given)


def test_unconfined_clean_sand_rejected(tmp_path, capsys):
    out = tmp_path / "never.csv"
    code, _, err = cli(["simulate", "--scene", "unconfined", "--e0", "0.57", "--out", out], capsys)
    assert code == 2 and "fad0_n" in err and not out.exists()


@pytest.mark.parametrize(
    "content,field",
    [
        ("{not json", "JSON"),
        ('{"k_p0": 5}', '"params"'),
        ('{"params": {"phi_mu_deg": 99}}', "phi_mu_deg"),
        # read as k_p0 = 1
        ('{"params": {"k_p0": true}}', "k_p0=True is not a number"),
        # read as k_p0 = 5000
        ('{"params": {"k_p0": "5e3"}}', "k_p0='5e3' is a text; give it as a JSON number"),
        # tracebacks: an OverflowError, a RecursionError
        ('{"params": {"k_p0": 1' + "0" * 400 + "}}", "k_p0=inf is outside its allowed range"),
        ("[" * 100_000 + "]" * 100_000, "not valid JSON (nested too deeply)"),
        # no JSON: NaN read as a float ("k_p0=nan is outside its allowed range"), and one
        # beside the parameters not seen at all
        ('{"params": {"k_p0": NaN}}', "params.k_p0 = NaN is not allowed: JSON numbers are"),
        ('{"params": {"k_p0": 5000}, "loss": -Infinity}', "loss = -Infinity is not allowed"),
        # refused without the file's name, once every layer was merged
        ('{"params": {"phi_0_deg": 89.95}}', "phi_0_deg=89.95 is outside its allowed range"),
        # the first k_p0 was silently dropped for the last
        (
            '{"params": {"k_p0": 5000, "m": 0.5, "k_p0": 6000}}',
            "--params '{path}': 'k_p0' given more than once in one object; give each once",
        ),
    ],
)
def test_bad_params_file(content, field, tmp_path, capsys):
    params = tmp_path / "bad.json"
    params.write_text(content)
    code, _, err = cli([*EXAMPLE, "--params", params, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and field.replace("{path}", str(params)) in err and "--params" in err
    assert not (tmp_path / "r.csv").exists()


def test_bad_path_file(tmp_path, capsys):
    path = tmp_path / "path.toml"
    path.write_text("sigma0_kpa = 100\n[[segments]]\nsteps = 5\neps_11 = 1.0\n")
    args = ["simulate", "--scene", "mixed", "--path", path, "--e0", "0.57"]
    code, _, err = cli([*args, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and "eps_11" in err and "--path" in err


def test_files_saved_with_a_byte_order_mark_are_read(tmp_path, capsys):
    """Windows editors write UTF-8 with a BOM: the path TOML was refused as "not valid
    TOML (Invalid statement (at line 1, column 1))" and the params JSON as invalid, where
    calibrate's TOML was read."""
    bom = b"\xef\xbb\xbf"
    path = tmp_path / "path.toml"
    path.write_bytes(bom + b"sigma0_kpa = 100\n[[segments]]\nsteps = 60\neps_11_pct = 0.5\n")
    params = tmp_path / "p.json"
    params.write_bytes(bom + b'{"params": {"k_p0": 6543.0}}')
    argv = ["simulate", "--scene", "mixed", "--path", path, "--e0", "0.57", "--params", params]
    code, _, err = cli([*argv, "--out", tmp_path / "r.csv"], capsys)
    assert code == 0, err
    text = (tmp_path / "r.csv").read_text()
    assert "# k_p0 = 6543\n" in text
    assert read(tmp_path / "r.csv")["eps_11_pct"][-1] == pytest.approx(0.5)


def test_a_path_file_that_is_not_utf8_is_refused_by_name(tmp_path, capsys):
    path = tmp_path / "path.toml"
    path.write_bytes(b"\xff\xfesigma0_kpa = 100\n")
    args = ["simulate", "--scene", "mixed", "--path", path, "--e0", "0.57"]
    code, stdout, err = cli([*args, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert f"--path {str(path)!r}: not UTF-8 text (invalid start byte at byte 0)" in err


def test_a_stress_far_beyond_grain_crushing_is_refused_by_its_flag(tmp_path, capsys):
    """--p0-kpa 1e200 ran to "completed" with q = 0 all the way to 20 % (round-off)."""
    argv = [*EXAMPLE[:3], "--p0-kpa", "1e200", *EXAMPLE[5:], "--out", tmp_path / "r.csv"]
    code, stdout, err = cli(argv, capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert "--p0-kpa=1e+200 is not allowed; a stress must be at most 1e+06 kPa" in err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    ("toml", "fragment"),
    [
        # a traceback (OverflowError), and np.isfinite's message in place of the rule
        ("sigma0_kpa = 1" + "0" * 400, "sigma0_kpa=1" + "0" * 400 + " is not allowed; it must be"),
        ("sigma0_kpa = 100\n[[segments]]\nsteps = " + "9" * 20, "segment 1 of 1: steps=99999"),
        # said without the file, by simulate()
        (
            "sigma0_kpa = 100\n" + "[[segments]]\nsteps = 600000\neps_11_pct = 1\n" * 2,
            "the segments' steps add up to 1200000; at most 1000000",
        ),
    ],
    ids=["huge-sigma0", "huge-steps", "too-many-steps"],
)
def test_bad_numbers_in_path_file_name_the_file(toml, fragment, tmp_path, capsys):
    path = tmp_path / "path.toml"
    path.write_text(toml if "segments" in toml else toml + "\n[[segments]]\neps_11_pct = 1\n")
    args = ["simulate", "--scene", "mixed", "--path", path, "--e0", "0.57"]
    code, stdout, err = cli([*args, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert err.startswith(f"micromech: error: --path {str(path)!r}: ") and fragment in err, err
    assert os.listdir(tmp_path) == ["path.toml"]


@pytest.mark.parametrize(
    ("scene", "flag"), [("drained-triaxial", "--steps"), ("cyclic-triaxial", "--cycles")]
)
def test_huge_counts_are_refused_by_their_flag(scene, flag, tmp_path, capsys):
    """A count too large for a float (10**23 steps or cycles) was a traceback
    (np.isfinite's TypeError)."""
    argv = ["simulate", "--scene", scene, "--e0", "0.57", flag, "9" * 23]
    code, stdout, err = cli([*argv, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert f"micromech: error: {flag}={'9' * 23} is not allowed; it must be a whole" in err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("scene", ["mixed", "drained-triaxial"])
def test_a_bad_steps_is_reported_before_a_bad_rule(tmp_path, capsys, scene):
    """--help lists --steps before --rule; with --path, the rule was checked first."""
    path = tmp_path / "path.toml"
    path.write_text(
        "sigma0_kpa = 100\n[[segments]]\nsteps = 10\neps_11_pct = 0.5\n"
        "[[segments]]\nsteps = 10\nsigma_11_kpa = 100.0\n"
    )
    where = ["--path", path] if scene == "mixed" else []
    args = ["simulate", "--scene", scene, *where, "--e0", "0.57", "--out", tmp_path / "r.csv"]
    steps = "1" if scene == "mixed" else "2000000"
    code, stdout, err = cli([*args, "--steps", steps, "--rule", "bogus"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert f"micromech: error: --steps={steps} is" in err, err
    code, _, err = cli([*args, "--rule", "bogus"], capsys)
    assert code == 2 and "unknown orientation rule 'bogus'" in err, err
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("e0", [["--e0", "0.6"], ["--density-index", "0.9"]], ids=["e0", "I_D"])
@pytest.mark.parametrize(
    ("sigma0", "grout", "fragment"),
    [
        ("[-100, 100, 100, 0, 0, 0]", "clean", "sigma0_kpa's normal stress -100 is not allowed"),
        (
            "[-100, 100, 100, 0, 0, 0]",
            "intra-j-0.175",
            "sigma0_kpa's normal stress -100 is not allowed: the initial normal stresses "
            "must be >= 0",
        ),
        ("[100, 100, 100, 0, 0, 500]", "clean", "sigma0_kpa=(100, 100, 100, 0, 0, 500) kPa is"),
        ("[600, 50, 50, 0, 0, 0]", "clean", "sigma0_kpa=(600, 50, 50, 0, 0, 0) kPa is not"),
    ],
    ids=["tension-clean", "tension-grouted", "tension-principal", "past-strength"],
)
def test_bad_start_in_path_file_names_the_file(tmp_path, capsys, sigma0, grout, fragment, e0):
    """A sign error in sigma0_kpa was reported without the file ('micromech: error:
    sigma0_kpa's normal stress -100 ...'), where the file's other errors name it."""
    path = tmp_path / "path.toml"
    path.write_text(f"sigma0_kpa = {sigma0}\n[[segments]]\nsteps = 5\neps_11_pct = 1.0\n")
    args = ["simulate", "--scene", "mixed", "--path", path, "--grout", grout, *e0]
    code, stdout, err = cli([*args, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert f"micromech: error: --path {str(path)!r}: {fragment}" in err
    assert not (tmp_path / "r.csv").exists()


def test_unwritable_output_checked_before_running(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out in [tmp_path / "missing" / "r.csv", a_file / "r.csv", tmp_path]:
        code, stdout, err = cli([*EXAMPLE, "--out", out, *STEPS], capsys)
        assert code == 2 and "--out" in err and stdout == ""
    assert sorted(os.listdir(tmp_path)) == ["a_file"]


def test_output_is_written_through_links_with_the_umask_mode_and_never_over_a_device(
    tmp_path, capsys
):
    """The file written replaces its target (micromech._atomic): a symbolic link is kept
    and its target written; the new file has the mode open() gives under the umask (not
    the temporary file's 0600) or the mode of the file it replaces; a pipe (as a device,
    /dev/full, would be) and an empty name are refused before the run."""
    (tmp_path / "tgt").mkdir()
    link = tmp_path / "link.csv"
    link.symlink_to(tmp_path / "tgt" / "real.csv")
    old = os.umask(0o027)
    try:
        code, _, _ = cli([*EXAMPLE, "--out", link, *STEPS], capsys)
        assert code == 0 and link.is_symlink()
        assert (tmp_path / "tgt" / "real.csv").stat().st_mode & 0o777 == 0o640
        (tmp_path / "tgt" / "real.csv").chmod(0o604)
        assert cli([*EXAMPLE, "--out", link, *STEPS], capsys)[0] == 0
        assert (tmp_path / "tgt" / "real.csv").stat().st_mode & 0o777 == 0o604
    finally:
        os.umask(old)
    assert len(read(link)["q_kPa"]) > 1
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for out, word in ((fifo, "not a regular file"), ("", "empty")):
        code, stdout, err = cli([*EXAMPLE, "--out", out, *STEPS], capsys)
        assert code == 2 and "--out" in err and word in err and stdout == ""
    assert fifo.is_fifo()
    assert sorted(os.listdir(tmp_path)) == ["link.csv", "pipe", "tgt"]


def test_the_umask_read_by_two_threads_at_once_is_left_as_it_was():
    """The mode of a new file comes from the umask (micromech._atomic._umask): reading
    it by setting it to 0 and back, two threads at once (the calibration's discretisation
    thread keeping its compiled program while the main thread writes) left it at 0, so
    every later file was writable by all."""
    import threading

    from micromech import _atomic

    old, interval = os.umask(0o027), sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        seen, start = [], threading.Barrier(2)

        def read():
            start.wait()
            seen.extend(_atomic._umask() for _ in range(20000))

        threads = [threading.Thread(target=read) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert os.umask(0o027) == 0o027 and set(seen) == {0o027}
    finally:
        sys.setswitchinterval(interval)
        os.umask(old)


@pytest.mark.parametrize(
    ("case", "fragment"),
    [
        ("dir", "ends with a separator"),
        ("long", "no file of this name can be written"),
        ("loop", "is a symbolic link that leads back to itself"),
        ("params", "is the --params file; it must name another file"),
        ("params-link", "is the --params file; it must name another file"),
        ("path", "is the --path file; it must name another file"),
    ],
)
def test_outputs_that_are_not_the_file_meant_are_refused_before_running(
    case, fragment, tmp_path, capsys
):
    """'dir/' was written as the file 'dir'; a name too long for the temporary file
    beside it, and a link that leads back to itself, failed after the run without the
    flag ('micromech: error: File name too long ...'); --out naming the --params or
    --path file (or a link to it) replaced the input with the CSV."""
    params = tmp_path / "fitted.json"
    params.write_text('{"params": {"k_p0": 5000}}')
    path = tmp_path / "path.toml"
    path.write_text("sigma0_kpa = 100\n[[segments]]\nsteps = 5\neps_11_pct = 1\n")
    (tmp_path / "link.csv").symlink_to(params)
    (tmp_path / "loop.csv").symlink_to(tmp_path / "loop.csv")
    mixed = ["simulate", "--scene", "mixed", "--path", path, "--e0", "0.57"]
    argv = {
        "dir": [*EXAMPLE, *STEPS, "--out", f"{tmp_path / 'new'}{os.sep}"],
        "long": [*EXAMPLE, *STEPS, "--out", tmp_path / ("x" * 250)],
        "loop": [*EXAMPLE, *STEPS, "--out", tmp_path / "loop.csv"],
        "params": [*EXAMPLE, *STEPS, "--params", params, "--out", params],
        "params-link": [*EXAMPLE, *STEPS, "--params", params, "--out", tmp_path / "link.csv"],
        "path": [*mixed, "--out", path],
    }[case]
    code, stdout, err = cli(argv, capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert err.startswith("micromech: error: --out ") and fragment in err, err
    assert sorted(os.listdir(tmp_path)) == ["fitted.json", "link.csv", "loop.csv", "path.toml"]
    assert params.read_text() == '{"params": {"k_p0": 5000}}'
    assert path.read_text().startswith("sigma0_kpa = 100")


@pytest.mark.parametrize(
    ("out", "fragment"),
    [("", "--out is empty; it must name a directory"), ("x" * 300, "cannot create the directory")],
    ids=["empty", "too-long"],
)
def test_reproduce_paper_refuses_a_directory_it_cannot_make(
    out, fragment, tmp_path, capsys, monkeypatch
):
    """Were 'micromech: error: No such file or directory' and '... File name too long',
    without the flag."""
    calls = []
    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = lambda out_dir, quick=False, progress=print: calls.append(out_dir)
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    monkeypatch.chdir(tmp_path)
    code, stdout, err = cli(["reproduce-paper", "--out", out], capsys)
    assert code == 2 and stdout == "" and calls == [] and "Traceback" not in err
    assert err.startswith("micromech: error: --out") and fragment in err, err
    assert os.listdir(tmp_path) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes to read-only directories")
def test_read_only_directory(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = cli([*EXAMPLE, "--out", ro / "r.csv", *STEPS], capsys)
        assert code == 2 and "not writable" in err
        assert os.listdir(ro) == []
    finally:
        ro.chmod(0o700)


SIM = ["simulate", "--scene", "drained-triaxial", "--p0-kpa", "100"]
BAD_SUBPROCESS = [  # (arguments, output file, a word the message must hold)
    ([*SIM, "--e0", "-0.3"], "r.csv", "e0"),
    ([*SIM, "--e0", "0.57", "--set", "k_p0"], "r.csv", "--set"),
    ([*SIM, "--e0", "0.57"], "missing/r.csv", "--out"),
    ([*SIM, "--e0", "0.57", "--params", "nope.json"], "r.csv", "nope.json"),
]


@pytest.mark.parametrize("argv,out,field", BAD_SUBPROCESS)
def test_bad_input_subprocess_no_traceback(argv, out, field, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "micromech", *argv, "--out", out],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert proc.returncode == 2
    assert field in proc.stderr and "error" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------ hooks


def test_reproduce_paper_hook(tmp_path, capsys, monkeypatch):
    calls = []
    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = lambda out_dir, quick=False, progress=print: (
        calls.append((out_dir, quick)) or {}
    )
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    target = tmp_path / "out" / "paper"
    code, out, _ = cli(["reproduce-paper", "--out", target, "--quick"], capsys)
    assert code == 0 and calls == [(str(target), True)] and target.is_dir()
    # its simulations keep their programs where the cache is (micromech.program_cache)
    fake.reproduce_paper = lambda out_dir, quick=False, progress=print: calls.append(
        program_cache.directory()
    )
    monkeypatch.setattr(program_cache, "_directory", None)
    argv = ["reproduce-paper", "--out", target, "--compile-cache", tmp_path / "c"]
    assert cli(argv, capsys)[0] == 0 and calls[-1] == tmp_path / "c" / "programs"
    assert cli([*argv, "--no-compile-cache"], capsys)[0] == 0 and calls[-1] is None
    (tmp_path / "f").write_text("")
    code, _, err = cli([*argv[:3], "--compile-cache", tmp_path / "f"], capsys)
    assert code == 2 and "--compile-cache" in err and len(calls) == 3


@pytest.mark.parametrize(
    ("blocked", "what"),
    [
        ("fig_envelopes.png", "exists and is not a regular file"),
        ("summary.json", "exists and is not a regular file"),
        ("tests/clean-p100.csv", "exists and is not a regular file"),
        ("tests", "exists and is not a directory"),
    ],
    ids=["figure", "summary", "csv", "tests-a-file"],
)
def test_reproduce_paper_refuses_a_blocked_file_before_the_run(
    blocked, what, tmp_path, capsys, monkeypatch
):
    # a directory where a figure goes was found when the files were published: the whole
    # run, then exit 2 with the earlier summary.json deleted and some files replaced; a
    # file 'tests' gave "File exists '.../tests'", without the flag
    from micromech import paper

    ran = []
    monkeypatch.setattr(paper, "_reproduce", lambda *a: ran.append(a) or {})
    target = tmp_path / "paper"
    (target / "tests").mkdir(parents=True)
    if blocked == "tests":
        (target / "tests").rmdir()
        (target / "tests").write_text("a file\n")
    else:
        (target / blocked).mkdir()
    if blocked != "summary.json":
        (target / "summary.json").write_text("{}")
    before = sorted(str(p.relative_to(target)) for p in target.rglob("*"))
    code, stdout, err = cli(["reproduce-paper", "--out", target, "--quick"], capsys)
    assert code == 2 and stdout == "" and ran == [] and "Traceback" not in err
    path = os.path.join(target, blocked)
    assert err.startswith(f"micromech: error: --out {str(target)!r}: {path!r} {what}"), err
    assert sorted(str(p.relative_to(target)) for p in target.rglob("*")) == before
    if blocked != "summary.json":
        assert (target / "summary.json").read_text() == "{}"
    with pytest.raises(FileExistsError, match=what):  # (the library refuses it too)
        paper.reproduce_paper(target, quick=True, progress=None)
    assert ran == []


def test_reproduce_paper_help_says_what_it_does_and_the_steps(capsys):
    # it had no description, and --quick said only "fewer steps, for a smoke run"
    from micromech import paper

    code, out, _ = cli(["reproduce-paper", "--help"], capsys)
    text = " ".join(out.split())
    assert code == 0 and "Run the paper's programme (docs/paper.md)" in text
    assert f"--quick {paper.QUICK_STEPS} load steps a test instead of {paper.STEPS}" in text


def test_missing_hook_module_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "micromech.paper", None)
    code, _, err = cli(["reproduce-paper", "--out", tmp_path / "p"], capsys)
    assert code == 2 and "micromech.paper" in err and "Traceback" not in err


def test_calibrate_hook(tmp_path, capsys, monkeypatch):
    calls = []
    fake = types.ModuleType("calibrate.cli")

    def run(cfg, out, plots, max_iter, progress=print, resume=False, warn=None):
        calls.append((cfg.path, out, plots, max_iter, progress is print, resume))
        workers.append(cfg.options["workers"])
        if max_iter == 1:
            Path(out).write_text("{}")  # a checkpoint, then Ctrl-C
            raise KeyboardInterrupt
        if max_iter == 2:
            raise KeyboardInterrupt  # Ctrl-C during the compile: nothing written
        return {}

    caches, workers = [], []
    fake.run_config = run
    # (the command line's cache: micromech.program_cache, shared with simulate)
    monkeypatch.setattr(program_cache, "enable_compile_cache", lambda d=None: caches.append(d))
    monkeypatch.setitem(sys.modules, "calibrate.cli", fake)
    config = TWIN  # (a valid configuration: the command reads it before the run)
    result = tmp_path / "result.json"
    argv = ["calibrate", config, "--out", result, "--max-iter", "7", "--quiet"]
    code, _, err = cli(argv, capsys)
    assert code == 0, err
    assert calls == [(config, str(result), None, 7, False, False)]  # (read once, here)
    assert caches == [None]  # the cache is on by default, in its default place
    assert workers == [None]  # (the configuration's: the cores, up to 4)
    code, _, err = cli([*argv, "--workers", "3"], capsys)
    assert code == 0 and workers[-1] == 3  # over the configuration's
    code, _, err = cli([*argv, "--workers", "0"], capsys)
    assert code == 2 and "--workers" in err and len(workers) == 2
    del calls[1:], caches[1:]
    code, _, err = cli(["calibrate", config, "--out", tmp_path / "no" / "r.json"], capsys)
    assert code == 2 and "--out" in err and len(calls) == 1
    # Ctrl-C: exit 130, no traceback, the message says where the best result is
    argv = ["calibrate", config, "--out", result, "--max-iter", "1", "--no-compile-cache"]
    code, _, err = cli([*argv, "--resume"], capsys)
    assert code == 130 and "--resume" in err and str(result) in err and "Traceback" not in err
    assert calls[-1][-1] is True and caches == [None]  # resumed; no cache asked for
    # Ctrl-C before the first checkpoint: the message does not point at a result
    fresh = tmp_path / "fresh.json"
    argv = ["calibrate", config, "--out", fresh, "--max-iter", "2", "--no-compile-cache"]
    code, _, err = cli(argv, capsys)
    assert code == 130 and "nothing was written" in err and "--resume" not in err
    assert not fresh.exists() and "Traceback" not in err
    code, _, err = cli(argv[:3] + [result] + argv[4:], capsys)  # an earlier result is kept
    assert code == 130 and "earlier one, unchanged" in err and result.read_text() == "{}"
    # Ctrl-C after the finished fit's result was written (in the model-error check or
    # the plots): it is at an optimum, and the message said its standard errors were not
    done = tmp_path / "done.json"

    def finished(cfg, out, plots, max_iter, progress=print, resume=False, warn=None):
        Path(out).write_text('{"converged": true, "at_optimum": true}')
        raise KeyboardInterrupt

    fake.run_config = finished
    code, _, err = cli(["calibrate", config, "--out", done, "--no-compile-cache"], capsys)
    assert code == 130 and "Traceback" not in err
    assert err.strip() == (
        f"micromech calibrate: interrupted after the fit; its result is in {done} (at an "
        "optimum; the model-error check or the plots after it did not finish)"
    )


def test_an_interrupted_calibration_ends_the_process_once_it_has_reported(
    tmp_path, capsys, monkeypatch
):
    # Without argv (the micromech script, python -m micromech) main owns the process:
    # after the message, and with the result on disk, it leaves by os._exit(130) (a
    # Ctrl-C in XLA's compile could crash the interpreter's shutdown: exit 139). With
    # argv (from Python) it returns 130 as before.
    from micromech import cli as cli_module

    fake = types.ModuleType("calibrate.cli")

    def run(cfg, out, plots, max_iter, progress=print, resume=False, warn=None):
        Path(out).write_text("{}")  # the best result so far, then Ctrl-C
        raise KeyboardInterrupt

    fake.run_config = run
    monkeypatch.setattr(program_cache, "enable_compile_cache", lambda d=None: None)
    monkeypatch.setitem(sys.modules, "calibrate.cli", fake)

    class Left(Exception):
        pass

    def leave(code):
        left.append((code, capsys.readouterr().err, Path(out).read_text()))
        raise Left

    left = []
    monkeypatch.setattr(cli_module.os, "_exit", leave)
    config, out = TWIN, tmp_path / "result.json"
    argv = ["calibrate", str(config), "--out", str(out), "--no-compile-cache"]
    monkeypatch.setattr(sys, "argv", ["micromech", *argv])
    with pytest.raises(Left):
        main()
    ((code, err, on_disk),) = left
    assert code == 130 and on_disk == "{}"
    assert "interrupted; the best result so far is in" in err and "Traceback" not in err
    assert main(argv) == 130 and len(left) == 1  # from Python: returned, not left


def test_calibrate_progress_lines_are_flushed(tmp_path, monkeypatch):
    # stdout to a pipe or a log file is block-buffered: unflushed, a long calibration's
    # progress lines all arrived when it ended
    class Stream(io.StringIO):
        flushes = 0

        def flush(self):
            Stream.flushes += 1

    seen = []
    fake = types.ModuleType("calibrate.cli")

    def run(cfg, out, plots, max_iter, progress=print, resume=False, warn=None):
        progress("lm start 0 iter   1")
        seen.append((sys.stdout.getvalue(), Stream.flushes))
        return {}

    fake.run_config = run
    monkeypatch.setattr(program_cache, "enable_compile_cache", lambda d=None: None)
    monkeypatch.setitem(sys.modules, "calibrate.cli", fake)
    monkeypatch.setattr(sys, "stdout", Stream())
    config = TWIN  # (a valid configuration: the command reads it before the run)
    assert main(["calibrate", str(config), "--out", str(tmp_path / "r.json")]) == 0
    assert seen == [("lm start 0 iter   1\n", 1)]


def test_a_refused_calibration_config_leaves_no_plots_directory(tmp_path, capsys):
    config = tmp_path / "fit.toml"
    config.write_text('fit = ["fad0"]\n[[tests]]\nscene = "drained-triaxial"\n')
    plots = tmp_path / "plots"
    argv = ["calibrate", config, "--out", tmp_path / "r.json", "--plots", plots]
    code, _, err = cli([*argv, "--no-compile-cache"], capsys)
    assert code == 2 and "key 'fit'" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.toml"]
    # nor a compilation cache: the configuration is read before the cache is set up
    # (which would also set JAX's global cache directory in this process)
    cache = tmp_path / "cache"
    code, out, err = cli([*argv, "--compile-cache", cache], capsys)
    assert code == 2 and "key 'fit'" in err
    assert not cache.exists() and "compilation cache" not in out


def one_triaxial_config(folder, toml: str, strain_pct_per_pct: float = 1.0):
    """``folder/fit.toml`` with text ``toml`` over ``folder/tx.csv``: a drained triaxial's
    q = 250 eps / (1 + eps) kPa to eps = 20 % (p0 100 kPa), its strains in the percent
    column times ``strain_pct_per_pct`` (0.01: given as fractions)."""
    from calibrate.data import LabTest, write_csv

    strain = np.linspace(0.05, 20.0, 40)
    cols = {"eps_axial_pct": strain * strain_pct_per_pct, "q_kPa": 250.0 * strain / (1.0 + strain)}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    config = folder / "fit.toml"
    config.write_text(toml)
    return config


def test_calibrate_refuses_a_rule_too_coarse_with_exit_2(tmp_path, capsys):
    # options.rule = "gauss-2x4" (or gauss-2, the same rule) ran the fit before: it misses
    # the degree-4 moments of the normal that the elastic compliance is built from
    config = one_triaxial_config(tmp_path, FIT_KP0 + '[options]\nrule = "gauss-2"\n')
    argv = ["calibrate", config, "--out", tmp_path / "r.json", "--no-compile-cache"]
    code, out, err = cli(argv, capsys)
    assert code == 2 and out == "" and "Traceback" not in err, err
    assert "key 'options.rule': orientation rule 'gauss-2' is too coarse (N = 2, M = 4)" in err
    assert "allowed: gauss-NxM with N >= 2 and M >= 5" in err and "axisym-N with N >= 2" in err
    assert not (tmp_path / "r.json").exists()


def test_a_p0_in_mpa_is_refused_with_exit_2(tmp_path, capsys):
    # a sand without grout whose q (kPa) is 2381 x p0_kpa = 0.1: p0 given in MPa
    config = one_triaxial_config(
        tmp_path,
        'fit = ["k_p0"]\n[[tests]]\nscene = "drained-triaxial"\ndata = "tx.csv"\n'
        'columns = ["q_kPa"]\np0_kpa = 0.1\n',
    )
    argv = ["calibrate", config, "--out", tmp_path / "r.json", "--no-compile-cache"]
    code, out, err = cli(argv, capsys)
    assert code == 2 and out == "" and "Traceback" not in err, err
    assert "key 'tests[1].p0_kpa'" in err and "2.38e+03 x p0_kpa = 0.1 kPa" in err, err
    assert "expected at most 100 x p0_kpa" in err and "give both in kPa" in err, err
    assert not (tmp_path / "r.json").exists()


def test_a_compile_cache_that_is_a_file_is_refused_before_the_run(tmp_path, capsys):
    a_file = tmp_path / "afile"
    a_file.write_text("")
    argv = ["calibrate", TWIN, "--out", tmp_path / "r.json", "--compile-cache", a_file]
    code, stdout, err = cli(argv, capsys)
    assert code == 2 and "--compile-cache" in err and "not a directory" in err
    assert stdout == "" and not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("command", ["simulate", "reproduce-paper", "calibrate"])
def test_an_empty_compile_cache_is_refused(tmp_path, capsys, monkeypatch, command):
    # an empty --compile-cache skipped the check (its text is false) and was the working
    # directory: the programs went to ./programs
    import calibrate.cli as cal_cli

    ran = []
    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = lambda *a, **k: ran.append(a) or {}
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    monkeypatch.setattr(cal_cli, "run_config", lambda *a, **k: ran.append(a))
    monkeypatch.setattr(program_cache, "_directory", None)
    monkeypatch.chdir(tmp_path)
    argv = {
        "simulate": ["simulate", "--scene", "drained-triaxial", "--p0-kpa", "100", "--e0"]
        + ["0.6", "--axial-strain-pct", "2", "--steps", "8", "--out", "r.csv"],
        "reproduce-paper": ["reproduce-paper", "--out", "paper", "--quick"],
        "calibrate": ["calibrate", TWIN, "--out", "r.json"],
    }[command]
    code, _, err = cli([*argv, "--compile-cache", ""], capsys)
    assert code == 2 and "--compile-cache is empty; it must name a directory" in err, err
    assert ran == [] and list(tmp_path.iterdir()) == [] and program_cache.directory() is None


def test_calibrate_compile_cache_directory_choice(tmp_path):
    from calibrate.cli import compile_cache_dir

    assert compile_cache_dir(str(tmp_path / "c"), {}) == tmp_path / "c"
    env = {"MICROMECH_COMPILE_CACHE": str(tmp_path / "env"), "XDG_CACHE_HOME": "/x"}
    assert compile_cache_dir(None, env) == tmp_path / "env"
    for off in ("0", "off", "", "no"):
        assert compile_cache_dir(None, {"MICROMECH_COMPILE_CACHE": off}) is None
    assert compile_cache_dir(None, {"XDG_CACHE_HOME": "/x"}) == Path("/x/micromech/jax")


def test_simple_shear_summary_reads_its_own_quantities(tmp_path, capsys):
    """Simple shear holds its axial strain at zero: the summary gives the shear stress,
    the normal stress on the shear plane and gamma = 2 eps_12 at the peak of tau."""
    out = tmp_path / "shear.csv"
    argv = ["simulate", "--scene", "simple-shear", "--e0", "0.547", "--rule", "gauss-6x12"]
    code, stdout, err = cli([*argv, "--steps", "40", "--out", out], capsys)
    assert code == 0, err
    cols = read(out)
    i = int(np.argmax(np.abs(cols["sigma_12_kPa"])))
    line = stdout.strip().splitlines()[0]
    assert f"peak tau {cols['sigma_12_kPa'][i]:.4g} kPa" in line
    assert f"at gamma {2 * cols['eps_12_pct'][i]:.4g} %" in line
    assert f"(sigma_22 {cols['sigma_22_kPa'][i]:.4g} kPa)" in line
    assert "eps_axial" not in line


def test_steps_fewer_than_a_long_programmes_default_are_accepted(tmp_path, capsys):
    """700 cycles at the default 400 steps a quarter would be 1.12 million steps, over
    the limit of 10^6; with --steps the programme is built with those instead (it was
    refused, naming a count the user never gave)."""
    out = tmp_path / "r.csv"
    argv = ["simulate", "--scene", "cyclic-triaxial", "--cycles", "700", "--e0", "0.57"]
    code, _, err = cli([*argv, "--steps", "56020", "--out", out], capsys)  # 20 a quarter
    assert code == 0, err
    rows = [ln for ln in out.read_text().splitlines() if ln and not ln.startswith("#")]
    assert len(rows) == 1 + 56020 + 1  # the header, the start and one row a step
    assert "fewer than 1/4 of this scene's default 1120400" in err  # (it said inf)
    code, _, err = cli([*argv, "--out", tmp_path / "s.csv"], capsys)
    assert code == 2 and "default steps for this programme, 1120400, are more than 1000000" in err
    assert "give fewer with --steps" in err


def test_stress_cycles_from_the_command_line(tmp_path, capsys):
    """--q-amplitude-kpa runs cyclic-triaxial under stress control: q meets +- the
    amplitude at every reversal below the strength, and beyond the extension strength
    the run stops there (exit 3, the rows so far written); with --amplitude-pct too it
    is refused."""
    base = ["simulate", "--scene", "cyclic-triaxial", "--e0", "0.547", "--cycles", "2"]
    out = tmp_path / "s.csv"
    code, _, err = cli([*base, "--q-amplitude-kpa", "50", "--steps", "400", "--out", out], capsys)
    assert code == 0, err
    text = out.read_text()
    assert "q to 5 %" not in text and "q to -50 kPa" in text  # the programme in the header
    q = read(out)["q_kPa"]
    assert q.max() == pytest.approx(50.0, rel=1e-3) and q.min() == pytest.approx(-50.0, rel=1e-3)
    code, _, err = cli([*base, "--q-amplitude-kpa", "90", "--steps", "400", "--out", out], capsys)
    assert code == 3 and "no finite response" in err  # extension strength -77.7 kPa
    both = ["--q-amplitude-kpa", "50", "--amplitude-pct", "0.5"]
    code, _, err = cli([*base, *both, "--out", out], capsys)
    assert code == 2 and "not both" in err


def test_data_warnings_reach_stderr_even_with_quiet(tmp_path, capsys, monkeypatch):
    # strains given as fractions in a percent column: a warning about the data, which
    # --quiet (no progress lines) must not hide; said before the run starts
    import calibrate.cli

    config = one_triaxial_config(  # (0.2 for 20 %)
        tmp_path,
        'material = "fontainebleau"\nfit = ["fad0_n", "xi"]\n[grout]\npreset = "intra-j-0.175"\n'
        '[[tests]]\nscene = "drained-triaxial"\ndata = "tx.csv"\ncolumns = ["q_kPa"]\n'
        "axial_strain_pct = 20.0\n",
        strain_pct_per_pct=0.01,
    )

    def stop(*args, **kwargs):
        raise KeyboardInterrupt  # the run stops at its first step, before any compile

    monkeypatch.setattr(calibrate.cli, "build_problem", stop)
    argv = ["calibrate", config, "--out", tmp_path / "r.json", "--no-compile-cache"]
    for quiet in ([], ["--quiet"]):
        code, out, err = cli([*argv, *quiet], capsys)
        assert code == 130, err
        lines = [ln for ln in err.splitlines() if ln.startswith("micromech calibrate: warning")]
        assert len(lines) == 1, err
        (line,) = lines
        assert line.startswith("micromech calibrate: warning: ") and "fractions" in line, err
        assert "warning:" not in out  # on stderr only, once


def test_simulate_runs_the_looped_step_and_writes_what_the_library_computes(
    tmp_path, capsys, monkeypatch
):
    # one run per process: the command takes the step's looped program (it compiles in
    # about two thirds of the time); its rows are the library's default run to round-off
    simulate_module = sys.modules["micromech.simulate"]  # (the module; mm.simulate is its function)

    seen, library = [], simulate_module.simulate

    def spy(*args, **kwargs):
        seen.append(kwargs.get("unroll", True))
        return library(*args, **kwargs)

    monkeypatch.setattr(simulate_module, "simulate", spy)  # (the command imports it late)
    out = tmp_path / "r.csv"
    flags = ["--scene", "drained-triaxial", "--grout", "intra-j-0.175", "--e0", "0.55"]
    flags += ["--p0-kpa", "100", "--axial-strain-pct", "5", "--steps", "40", "--rule", "axisym-32"]
    code, _, err = cli(["simulate", *flags, "--out", out], capsys)
    assert code == 0, err
    assert seen == [False]
    rows = read(out)
    scene = mm.scenes.drained_triaxial(100.0, 5.0, steps=40)
    ref = library(scene, mm.material("fontainebleau", "intra-j-0.175"), 0.55, rule="axisym-32")
    for col in ("q_kPa", "eps_vol_pct", "G_MPa"):
        np.testing.assert_allclose(rows[col], ref[col], rtol=1e-9, atol=1e-9 * np.ptp(ref[col]))


@pytest.mark.parametrize("earlier", [False, True], ids=["no-file", "earlier-file"])
def test_ctrl_c_in_simulate_says_so_without_a_traceback(tmp_path, capsys, monkeypatch, earlier):
    # a Ctrl-C (during the compile, say) ends the command with 130 and one line, as an
    # interrupted calibration does; no CSV is written, and an earlier one is kept
    simulate_module = sys.modules["micromech.simulate"]

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate_module, "simulate", interrupted)
    out = tmp_path / "r.csv"
    if earlier:
        out.write_text("an earlier run\n")
    argv = ["simulate", "--scene", "drained-triaxial", "--e0", "0.57", "--out", out]
    code, stdout, err = cli(argv, capsys)
    assert code == 130 and "Traceback" not in err and stdout == ""
    kept = " (the file there is an earlier one, unchanged)" if earlier else ""
    assert err.strip() == f"micromech simulate: interrupted; nothing was written to {out}{kept}"
    if earlier:
        assert out.read_text() == "an earlier run\n"
    else:
        assert not out.exists()


def test_ctrl_c_after_the_csv_was_written_says_it_was(tmp_path, capsys, monkeypatch):
    # a Ctrl-C while the summary is printed, after the CSV's write: the message says the
    # file was written (it is there, whole), not that nothing was
    import micromech.cli as cli_module

    def interrupted(res):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli_module, "_peak_text", interrupted)
    out = tmp_path / "r.csv"
    code, stdout, err = cli([*TRIAX, "--e0", "0.57", *STEPS, "--out", out], capsys)
    assert code == 130 and "Traceback" not in err and stdout == ""
    assert (
        err.strip()
        == f"micromech simulate: interrupted after the run; its CSV was written to {out}"
    )
    assert len(read(out)["q_kPa"]) == 61


@pytest.mark.parametrize(
    ("written", "said"),
    [
        ((), "interrupted; no file was written to {out}"),
        (
            ("tests/a.csv", "fig1.png"),
            "interrupted; 2 of its files were written to {out}, not summary.json "
            "(the run did not finish)",
        ),
        (
            ("fig1.png",),
            "interrupted; 1 of its files was written to {out}, not summary.json "
            "(the run did not finish)",
        ),
        (
            ("tests/a.csv", "summary.json"),
            "interrupted after the results were written; they are in {out}",
        ),
    ],
    ids=["none", "some", "one", "all"],
)
def test_ctrl_c_in_reproduce_paper_says_what_was_written(
    tmp_path, capsys, monkeypatch, written, said
):
    # its files are written one by one: the message says whether some, all or none were
    # (an earlier run's file there, unchanged, is not counted)
    target = tmp_path / "paper"
    (target / "tests").mkdir(parents=True)
    (target / "tests" / "old.csv").write_text("an earlier run\n")

    def reproduce_paper(out_dir, quick=False, progress=print):
        for name in written:
            (target / name).write_text("x")
        raise KeyboardInterrupt

    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = reproduce_paper
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    code, _, err = cli(["reproduce-paper", "--out", target], capsys)
    assert code == 130 and "Traceback" not in err
    assert err.strip() == f"micromech reproduce-paper: {said.format(out=target)}"
    if "summary.json" in written:
        return
    # the same with an earlier run's summary.json there: not taken for this run's
    (target / "summary.json").write_text("{}")
    for name in written:
        (target / name).unlink()
    code, _, err = cli(["reproduce-paper", "--out", target], capsys)
    assert code == 130
    stale = " (the summary.json there is an earlier run's)"
    assert err.strip() == f"micromech reproduce-paper: {said.format(out=target)}{stale}"


def test_ctrl_c_in_reproduce_paper_after_it_removed_the_earlier_summary(
    tmp_path, capsys, monkeypatch
):
    # reproduce_paper removes an earlier summary.json before it writes its files: one cut
    # short there was reported as "the summary.json there is an earlier run's", not there
    target = tmp_path / "paper"
    (target / "tests").mkdir(parents=True)
    (target / "summary.json").write_text("{}")

    def reproduce_paper(out_dir, quick=False, progress=print):
        (target / "summary.json").unlink()
        (target / "tests" / "a.csv").write_text("x")
        raise KeyboardInterrupt

    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = reproduce_paper
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    code, _, err = cli(["reproduce-paper", "--out", target], capsys)
    assert code == 130
    assert err.strip() == (
        f"micromech reproduce-paper: interrupted; 1 of its files was written to {target}, "
        "not summary.json (the run did not finish)"
    )


def lost_interrupt():
    """A SIGINT whose KeyboardInterrupt is lost, as one raised in JAX's gc callback is
    (Python prints it as 'Exception ignored in: ...' and goes on)."""
    import signal

    try:
        signal.raise_signal(signal.SIGINT)
        sum(range(100))  # (the handler runs at the latest here)
    except KeyboardInterrupt as exc:
        # (Python reports it so: 'Exception ignored in: ...' and a traceback)
        sys.unraisablehook(
            types.SimpleNamespace(
                exc_type=type(exc),
                exc_value=exc,
                exc_traceback=exc.__traceback__,
                err_msg=None,
                object=lost_interrupt,
            )
        )


def test_a_lost_ctrl_c_still_ends_the_command_as_interrupted(tmp_path, capsys, monkeypatch):
    # a Ctrl-C raised in JAX's gc callback was lost: the run went on, exit 0
    import signal

    from micromech import _interrupts

    target = tmp_path / "paper"
    fake = types.ModuleType("micromech.paper")
    fake.reproduce_paper = lambda out_dir, quick=False, progress=print: lost_interrupt() or {}
    monkeypatch.setitem(sys.modules, "micromech.paper", fake)
    handler, unraisable = signal.getsignal(signal.SIGINT), sys.unraisablehook
    code, stdout, err = cli(["reproduce-paper", "--out", target], capsys)
    assert code == 130 and "Traceback" not in err and "results in" not in stdout
    assert err.strip() == f"micromech reproduce-paper: interrupted; no file was written to {target}"
    # the handlers and the library's safe point are as they were
    assert signal.getsignal(signal.SIGINT) is handler and sys.unraisablehook is unraisable
    assert _interrupts.checkpoint is _interrupts._nothing

    # simulate: the CSV was written, and the message says so
    monkeypatch.setattr(sys.modules["micromech.cli"], "_peak_text", lambda r: lost_interrupt())
    out = tmp_path / "r.csv"
    code, stdout, err = cli([*TRIAX, "--e0", "0.57", *STEPS, "--out", out], capsys)
    assert code == 130 and stdout == ""
    assert (
        err.strip()
        == f"micromech simulate: interrupted after the run; its CSV was written to {out}"
    )

    # calibrate: its own message, once
    fake_cal = types.ModuleType("calibrate.cli")

    def run(cfg, out, plots, max_iter, progress=print, resume=False, warn=None):
        Path(out).write_text(json.dumps({"at_optimum": True}))
        lost_interrupt()

    fake_cal.run_config = run
    monkeypatch.setitem(sys.modules, "calibrate.cli", fake_cal)
    monkeypatch.setattr(program_cache, "enable_compile_cache", lambda d=None: None)
    done = tmp_path / "r.json"
    code, _, err = cli(["calibrate", TWIN, "--out", done, "--quiet"], capsys)
    assert code == 130 and err.count("interrupted") == 1, err
    assert err.startswith(
        f"micromech calibrate: interrupted after the fit; its result is in {done}"
    )


def test_a_lost_ctrl_c_in_reproduce_paper_publishes_nothing(tmp_path, capsys, monkeypatch):
    # the run stops at the next test (micromech._interrupts.checkpoint), before anything
    # of it is published: the earlier files are as they were
    from micromech import paper

    target = tmp_path / "paper"
    (target / "tests").mkdir(parents=True)
    (target / "summary.json").write_text("{}")
    calls = []
    run_one = paper._run

    def run(test, steps):
        calls.append(test["name"])
        if len(calls) == 2:
            lost_interrupt()
        return run_one(test, steps)

    monkeypatch.setattr(paper, "_run", run)
    monkeypatch.setattr(program_cache, "enable_compile_cache", lambda d=None: None)
    code, _, err = cli(["reproduce-paper", "--out", target, "--quick"], capsys)
    assert code == 130 and len(calls) == 2 and "Traceback" not in err
    assert err.strip() == (
        f"micromech reproduce-paper: interrupted; no file was written to {target} "
        "(the summary.json there is an earlier run's)"
    )
    assert sorted(os.listdir(target)) == ["summary.json", "tests"]
    assert os.listdir(target / "tests") == []


def test_sigterm_ends_the_command_as_an_interrupt(tmp_path):
    # SIGTERM killed the process at once (a reproduce-paper left its hidden folder); it
    # is now handled as Ctrl-C, with 128 + 15
    code = (
        "import os, signal, sys, types\n"
        "fake = types.ModuleType('micromech.paper')\n"
        "fake.reproduce_paper = lambda *a, **k: os.kill(os.getpid(), signal.SIGTERM)\n"
        "sys.modules['micromech.paper'] = fake\n"
        "from micromech.cli import main\n"
        "sys.exit(main(['reproduce-paper', '--out', 'paper']))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert proc.returncode == 143, proc.stderr
    assert (
        proc.stderr.strip()
        == "micromech reproduce-paper: interrupted; no file was written to paper"
    )


@pytest.mark.parametrize(
    ("scene", "rule", "fragment"),
    [
        ("drained-triaxial", "foo", "unknown orientation rule 'foo'; allowed: 'bazant-oh-74'"),
        ("simple-shear", "foo", "unknown orientation rule 'foo'; allowed: 'bazant-oh-74'"),
        ("simple-shear", "gauss-0x4", "orientation rule 'gauss-0x4' is too coarse (N = 0, M"),
        (
            "drained-triaxial",
            "axisym-0",
            "orientation rule 'axisym-0' is too coarse (N = 0): it does not integrate exactly "
            "the moments of the contact normal",
        ),
        # (before: peak q 13,750 kPa at p0 = 100 kPa, exit 0)
        ("drained-triaxial", "gauss-1x1", "orientation rule 'gauss-1x1' is too coarse (N = 1, M"),
        ("drained-triaxial", "axisym-1", "orientation rule 'axisym-1' is too coarse (N = 1): "),
        ("simple-shear", "axisym-32", "rule 'axisym-32' is axisymmetric but scene 'simple-shear'"),
        ("mixed", "axisym-32", "rule 'axisym-32' is axisymmetric but scene 'mixed'"),
        ("mixed", "foo", "unknown orientation rule 'foo'; allowed: 'bazant-oh-74'"),
    ],
)
def test_a_bad_rule_names_the_flag(tmp_path, capsys, scene, rule, fragment):
    path = tmp_path / "path.toml"
    path.write_text("sigma0_kpa = 100\n[[segments]]\nsteps = 10\neps_11_pct = 0.5\n")
    where = ["--path", path] if scene == "mixed" else []
    argv = ["simulate", "--scene", scene, *where, "--e0", "0.6", "--rule", rule]
    code, stdout, err = cli([*argv, "--out", tmp_path / "r.csv"], capsys)
    assert code == 2 and stdout == "" and "Traceback" not in err
    assert err.strip().startswith(f"micromech: error: --rule: {fragment}"), err
    if "too coarse" in fragment:  # the least sizes are said
        assert "allowed: gauss-NxM with N >= 2 and M >= 5" in err and "axisym-N with N >= 2" in err
    assert not (tmp_path / "r.csv").exists()


FIT_KP0 = (
    'fit = ["k_p0"]\n[[tests]]\nscene = "drained-triaxial"\ndata = "tx.csv"\ncolumns = ["q_kPa"]\n'
)


@pytest.mark.parametrize("target", ["fit.toml", "tx.csv", "link.json"])
def test_calibrate_refuses_an_out_that_is_its_own_input(tmp_path, capsys, target):
    # the checkpoints written to --out would replace the configuration or the data
    config = one_triaxial_config(tmp_path, FIT_KP0)
    (tmp_path / "link.json").symlink_to(tmp_path / "tx.csv")
    before = {p.name: p.read_bytes() for p in (config, tmp_path / "tx.csv")}
    cache = tmp_path / "cache"
    argv = ["calibrate", config, "--out", tmp_path / target, "--quiet", "--compile-cache", cache]
    code, out, err = cli(argv, capsys)
    assert code == 2 and "Traceback" not in err, err
    what = "the configuration" if target == "fit.toml" else "the data of tests[1]"
    assert f"--out '{tmp_path / target}' is {what}" in err and "would replace it" in err, err
    assert {p.name: p.read_bytes() for p in (config, tmp_path / "tx.csv")} == before
    assert not cache.exists()  # refused before the cache is set up, as a bad configuration


@pytest.mark.parametrize(
    "params,fragment",
    [
        ('{"k_p0": -5.0}', "starting value k_p0=-5 is not allowed"),
        # no JSON: Python's json read NaN as a float, and Infinity as a loss quoted as the
        # earlier run's ("resuming from r.json: loss inf")
        ('{"k_p0": NaN}', "params.k_p0 = NaN is not allowed: JSON numbers are finite"),
        ('{"k_p0": 500.0}, "loss": Infinity', "loss = Infinity is not allowed: JSON numbers"),
        ('{"k_p0": 5e6}', "strictly inside (10, 100000)"),  # outside the [bounds]
        ('{"k_p0": true}', "params.k_p0 = True is not a number"),
        ('{"k_p0": "5e3"}', "params.k_p0 = '5e3' is not a number"),  # (was read as 5000)
    ],
)
def test_resume_from_parameters_the_fit_cannot_start_from_names_the_file(
    tmp_path, capsys, params, fragment
):
    config = one_triaxial_config(tmp_path, FIT_KP0 + "\n[bounds]\nk_p0 = [10.0, 1e5]\n")
    result = tmp_path / "r.json"
    result.write_text(f'{{"fitted": ["k_p0"], "params": {params}}}')
    before = result.read_bytes()
    argv = ["calibrate", config, "--out", result, "--resume", "--quiet", "--no-compile-cache"]
    code, out, err = cli(argv, capsys)
    assert code == 2 and "Traceback" not in err, err
    assert f"--resume: {result}" in err and fragment in err, err
    assert result.read_bytes() == before  # (left as it was)


@pytest.mark.parametrize("fitted", ['"k_p0"', "null", "[1]"])
def test_resume_from_a_file_whose_fitted_is_not_a_list_of_names_is_refused(
    tmp_path, capsys, fitted
):
    # was read as a result of other parameters: a fresh start, written over the file
    config = one_triaxial_config(tmp_path, FIT_KP0)
    result = tmp_path / "r.json"
    result.write_text(f'{{"fitted": {fitted}, "params": {{"k_p0": 500.0}}}}')
    before = result.read_bytes()
    argv = ["calibrate", config, "--out", result, "--resume", "--quiet", "--no-compile-cache"]
    code, out, err = cli(argv, capsys)
    assert code == 2 and "Traceback" not in err, err
    assert f"--resume: {result} is not a calibration result (TypeError: fitted = " in err, err
    assert "is not a list of parameter names" in err, err
    assert result.read_bytes() == before


def test_bounds_that_are_not_a_table_exit_2_without_a_traceback(tmp_path, capsys):
    config = one_triaxial_config(tmp_path, "bounds = [1.0, 2.0]\n" + FIT_KP0)
    argv = ["calibrate", config, "--out", tmp_path / "r.json", "--no-compile-cache"]
    code, out, err = cli(argv, capsys)
    assert code == 2 and "key 'bounds'" in err and "give a table" in err, err
    assert not (tmp_path / "r.json").exists()


def test_a_ctrl_c_during_a_compile_is_held_until_it_returns(capsys):
    """micromech.cli.ctrl_c_after_compiles: within the command, a SIGINT during
    compile_lowered is held (said on stderr) and raised as KeyboardInterrupt once the
    compile has returned; a second one is raised at once; outside, compiles and SIGINT
    are as before (jaxlib's interrupted compile crashed the process: test_calibrate_run's
    test_ctrl_c_during_the_compile_exits_130_without_a_shutdown)."""
    import signal
    import threading
    import time

    import jax
    import jax.numpy as jnp

    from micromech import _compile
    from micromech.cli import HELD_CTRL_C, ctrl_c_after_compiles

    lowered = jax.jit(lambda x: jnp.sin(x) * 2.0).lower(jnp.ones(3))
    done = []

    class Compiled:  # the compile, with two Ctrl-C's in it
        def __init__(self, n):
            self.n = n

        def compile(self, compiler_options=None):
            for _ in range(self.n):
                signal.pthread_kill(threading.get_ident(), signal.SIGINT)
                time.sleep(0.05)  # (the handler runs in this frame's next bytecodes)
            done.append(lowered.compile(compiler_options=compiler_options))
            return done[-1]

    # (Python's own handler, as in a user's process: an xdist worker starts with SIGINT
    # ignored, and the last case below then failed in the workers where no earlier test
    # (nbclient's, in test_notebooks) had put Python's handler back; session 27)
    ambient = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        handler = signal.getsignal(signal.SIGINT)
        with ctrl_c_after_compiles():
            with pytest.raises(KeyboardInterrupt):
                _compile.compile_lowered(Compiled(1))
            assert len(done) == 1  # the compile returned before the interrupt
            assert HELD_CTRL_C in capsys.readouterr().err
            with pytest.raises(KeyboardInterrupt):  # twice: at once
                _compile.compile_lowered(Compiled(2))
            assert len(done) == 1 and capsys.readouterr().err.count(HELD_CTRL_C) == 1
            assert _compile.compile_lowered(lowered)(jnp.ones(3)).shape == (3,)  # no Ctrl-C
        assert signal.getsignal(signal.SIGINT) is handler
        assert _compile.compile_guard is not None and _compile.compile_guard() is not None
        with pytest.raises(KeyboardInterrupt):  # outside the command: as ever
            _compile.compile_lowered(Compiled(1))
        assert len(done) == 1 and HELD_CTRL_C not in capsys.readouterr().err
        # a process that ignores SIGINT (a background job of a script) goes on ignoring
        # it within the command: it was held, and raised as KeyboardInterrupt
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            with ctrl_c_after_compiles():
                _compile.compile_lowered(Compiled(1))
        except KeyboardInterrupt:
            pytest.fail("a SIGINT that the process ignores was held and raised")
        assert len(done) == 2 and HELD_CTRL_C not in capsys.readouterr().err
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, ambient)


# --------------------------------------------------------------------------- --plot

PNG = b"\x89PNG\r\n\x1a\n"


def saved_figures(monkeypatch) -> list:
    """The figures the command saves, in order (each still written)."""
    from micromech import plotting

    figures, save = [], plotting.save_figure

    def keep(fig, path):
        figures.append(fig)
        return save(fig, path)

    monkeypatch.setattr(plotting, "save_figure", keep)  # (the command imports it late)
    return figures


def test_plot_draws_the_rows_written_to_the_csv(tmp_path, capsys, monkeypatch):
    """--plot writes one figure of the test beside the CSV: its lines are the CSV's
    columns, its title the scene, the material and the start, and the summary names
    both files."""
    figures = saved_figures(monkeypatch)
    out, plot = tmp_path / "r.csv", tmp_path / "r.png"
    code, stdout, err = cli([*EXAMPLE, *STEPS, "--out", out, "--plot", plot], capsys)
    assert code == 0, err
    assert plot.read_bytes()[:8] == PNG and stdout.rstrip().endswith(f"wrote {out} and {plot}")
    cols = read(out)
    (fig,) = figures
    ax_q, ax_v, ax_path, ax_g = fig.axes  # clean sand: no bond ratio
    for ax, x, y in (
        (ax_q, "eps_axial_pct", "q_kPa"),
        (ax_v, "eps_axial_pct", "eps_vol_pct"),
        (ax_path, "p_kPa", "q_kPa"),
    ):
        (line,) = ax.lines
        np.testing.assert_allclose(line.get_xdata(), cols[x], rtol=1e-9)
        np.testing.assert_allclose(line.get_ydata(), cols[y], rtol=1e-9)
    (line,) = ax_g.lines
    np.testing.assert_allclose(line.get_ydata(), cols["G_MPa"][1:], rtol=1e-9)
    assert ax_g.get_xscale() == "log" and "(MPa" in ax_g.get_ylabel()
    assert fig.get_suptitle() == (
        "drained-triaxial: fontainebleau sand, clean; e0 = 0.57, p0' = 100 kPa"
    )
    # an isotropic test, grouted, as a PDF: three panels, the grout in the title
    pdf = tmp_path / "iso.pdf"
    argv = [*ISO, "--grout", "intra-j-0.175", "--out", tmp_path / "iso.csv", "--plot", pdf]
    assert cli(argv, capsys)[0] == 0 and pdf.read_bytes()[:4] == b"%PDF"
    assert len(figures[1].axes) == 3 and "intra-j-0.175" in figures[1].get_suptitle()
    # bonds set by a flag over the clean preset: the title names the bond, not "clean"
    argv = [*ISO, "--grout", "clean", "--fad0-n", "0.01", "--out", tmp_path / "f.csv"]
    assert cli([*argv, "--plot", tmp_path / "f.png"], capsys)[0] == 0
    assert "grout fad0_n = 0.01 N, with --fad0-n" in figures[2].get_suptitle()
    assert "clean" not in figures[2].get_suptitle()


@pytest.mark.parametrize(
    ("plot", "fragment"),
    [
        ("missing/r.png", "the directory"),
        ("r.jpg", "ends in '.jpg'; the name must end in .png, .pdf or .svg"),
        ("r", "has no ending; the name must end in .png, .pdf or .svg"),
        ("r.PNG/", "ends with a separator"),
        ("", "--plot is empty"),
        # (through a link: an --out ending in .png is refused itself, below)
        ("link.png", "is the --out file; it must name another file"),
        ("./link.png", "is the --out file; it must name another file"),
        ("fitted.svg", "is the --params file; it must name another file"),
    ],
)
def test_a_plot_that_cannot_be_written_is_refused_before_the_run(
    plot, fragment, tmp_path, capsys, monkeypatch
):
    def never(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr(sys.modules["micromech.simulate"], "simulate", never)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "fitted.svg").write_text('{"params": {"k_p0": 5000}}')
    (tmp_path / "link.png").symlink_to(tmp_path / "out.csv")
    before = sorted(os.listdir(tmp_path))
    argv = [*EXAMPLE, *STEPS, "--params", "fitted.svg", "--out", "out.csv", "--plot", plot]
    code, stdout, err = cli(argv, capsys)
    assert code == 2 and stdout == "" and err.count("\n") == 1, err
    assert err.startswith("micromech: error: --plot") and fragment in err, err
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    ("out", "fragment"),
    [
        ("res.png", "ends in '.png', a figure's; --out is the CSV of the run (e.g. run.csv); "
         "draw the figure with --plot res.png"),
        ("res.SVG", "ends in '.svg', a figure's"),
        ("fig.pdf", "draw the figure with --plot fig.pdf"),
        ("res.json", "ends in '.json'; --out is the CSV of the run"),
    ],
)  # fmt: skip
def test_an_out_named_as_another_kind_of_file_is_refused(
    out, fragment, tmp_path, capsys, monkeypatch
):
    """A first-use audit: --out res.png wrote the run's CSV under the name res.png, exit 0,
    and no figure."""

    def never(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr(sys.modules["micromech.simulate"], "simulate", never)
    monkeypatch.chdir(tmp_path)
    code, stdout, err = cli([*EXAMPLE, *STEPS, "--out", out], capsys)
    assert code == 2 and stdout == "" and err.count("\n") == 1, err
    assert err.startswith(f"micromech: error: --out {out!r}") and fragment in err, err
    assert os.listdir(tmp_path) == []


def test_an_angle_that_reads_as_radians_is_warned_about(tmp_path, capsys):
    """--set phi_mu_deg=0.6 (radians meant) ran a sand of 0.6 degrees' friction, exit 0,
    without a word (a first-use audit): it runs, and says so on stderr."""
    out = tmp_path / "r.csv"
    code, _, err = cli([*EXAMPLE, *STEPS, "--set", "phi_mu_deg=0.6", "--out", out], capsys)
    assert code == 0 and out.exists()
    (line,) = [ln for ln in err.splitlines() if "warning" in ln]
    assert line.startswith("micromech simulate: warning: phi_mu_deg = 0.6 is in degrees")
    assert "reads as radians (34.4 degrees): give phi_mu_deg = 34.38 if that was meant" in line
    code, _, err = cli([*EXAMPLE, *STEPS, "--set", "phi_mu_deg=30", "--out", out], capsys)
    assert code == 0 and "warning" not in err


def test_a_stopped_run_draws_the_rows_computed(tmp_path, capsys, monkeypatch):
    """Exit 3 (grouted extension goes into tension): the figure is written with the rows
    of the CSV, its title says it stopped, and the message says both hold the rows."""
    figures = saved_figures(monkeypatch)
    out, plot = tmp_path / "stopped.csv", tmp_path / "stopped.svg"
    argv = ["simulate", "--scene", "drained-triaxial", "--grout", "intra-j-0.175"]
    argv += ["--e0", "0.5285", "--axial-strain-pct", "-5", *STEPS, "--out", out, "--plot", plot]
    code, _, err = cli(argv, capsys)
    assert code == 3 and "the CSV and the figure hold the rows computed" in err
    assert plot.read_bytes().startswith(b"<?xml")
    cols = read(out)
    rows = len(cols["q_kPa"])
    assert 1 <= rows < 61
    (fig,) = figures
    (line,) = fig.axes[0].lines
    np.testing.assert_allclose(line.get_xdata(), cols["eps_axial_pct"], rtol=1e-9)
    np.testing.assert_allclose(line.get_ydata(), cols["q_kPa"], rtol=1e-9)
    # (the step refused started from a state with a contact in tension, not written)
    assert fig.get_suptitle().endswith(
        f"stopped at step {int(cols['step'][-1]) + 2}: the {rows} rows computed"
    )


def test_ctrl_c_before_the_run_names_the_plot_too(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sys.modules["micromech.simulate"], "simulate", interrupted)
    out, plot = tmp_path / "r.csv", tmp_path / "r.png"
    argv = ["simulate", "--scene", "drained-triaxial", "--e0", "0.57"]
    code, _, err = cli([*argv, "--out", out, "--plot", plot], capsys)
    assert code == 130
    assert err.strip() == f"micromech simulate: interrupted; nothing was written to {out} or {plot}"
    assert os.listdir(tmp_path) == []


def test_help_documents_plot(capsys):
    code, stdout, _ = cli(["simulate", "--help"], capsys)
    assert code == 0 and "--plot FILE.png" in stdout
    assert ".png, .pdf or .svg" in " ".join(stdout.split())
