"""Calibration configs: valid files parse with their defaults, bad ones name the key."""

from pathlib import Path

import numpy as np
import pytest

from calibrate.config import STRAIN_MARGIN, ConfigError, load_config
from calibrate.data import LabTest, write_csv

ROOT = Path(__file__).resolve().parents[1]

BASE = """
material = "fontainebleau"
fit = ["fad0_n", "xi"]

[grout]
preset = "intra-j-0.175"
fad0_n = 0.012

[[tests]]
scene = "drained-triaxial"
data = "tx.csv"
columns = ["q_kPa", "G_MPa"]
"""


@pytest.fixture
def folder(tmp_path):
    strain = np.linspace(0.1, 8.0, 20)
    cols = {
        "eps_axial_pct": strain,
        "q_kPa": 100 * np.sqrt(strain),
        "G_MPa": 900 - strain,
        "eps_vol_pct": 0.1 * strain,
    }
    write_csv(tmp_path / "tx.csv", LabTest("tx", cols, {"p0_kpa": 300.0, "e0": 0.55}))
    return tmp_path


def write(folder, text):
    path = folder / "cal.toml"
    path.write_text(text)
    return path


def test_a_minimal_config_takes_its_defaults_from_the_data(folder):
    cfg = load_config(write(folder, BASE))
    (t,) = cfg.tests
    assert t.scene_args["p0_kpa"] == 300.0 and t.e0 == 0.55
    assert t.scene_args["axial_strain_pct"] == pytest.approx(8.0 * (1 + STRAIN_MARGIN))
    assert t.steps == 200 and t.weight == 1.0 and t.noise == {}  # micromech's default
    assert cfg.options["optimiser"] == "lm" and cfg.options["robust"] == "none"
    mat = cfg.material()
    assert float(mat.grout.fad0) == 0.012 and float(mat.grout.xi) == 20.0  # preset kept
    scene = t.build_scene()
    assert scene.steps == 200


def test_the_shipped_configs_parse():
    cfg = load_config(ROOT / "data" / "kfsdb" / "calibrate.toml")
    assert len(cfg.tests) == 8
    assert {t.data_path.suffix for t in cfg.tests} == {".dat"}
    assert float(cfg.material().sand.d50) == 0.14
    twin = ROOT / "data" / "twin" / "calibrate.toml"
    if twin.exists():
        assert len(load_config(twin).tests) == 3


def test_the_shipped_configs_raise_no_unit_warning():
    paths = sorted((ROOT / "data").glob("**/calibrate*.toml"))
    assert len(paths) >= 2
    for path in paths:
        assert load_config(path).warnings == [], path


def triaxial(folder, strain, q, extra="", **more):
    """A config of one test of `strain`, `q` (and more columns), p0 100 kPa."""
    cols = {"eps_axial_pct": strain, "q_kPa": q, **more}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    return load_config(write(folder, BASE.replace('["q_kPa", "G_MPa"]', '["q_kPa"]') + extra))


STRAIN = np.linspace(0.05, 20.0, 40)
Q = 250.0 * STRAIN / (1.0 + STRAIN)  # peak q / sigma_3 = 2.4, as a loose sand


@pytest.mark.parametrize("column", ["q_kPa", "p_kPa", "sigma_radial_kPa"])
def test_stresses_in_mpa_under_a_kpa_header_are_refused(folder, column):
    cols = {"q_kPa": Q, "p_kPa": 100.0 + Q / 3, "sigma_radial_kPa": np.full(40, 100.0)}
    cols[column] = cols[column] / 1000  # MPa
    q = cols.pop("q_kPa")
    with pytest.raises(ConfigError) as err:
        triaxial(folder, STRAIN, q, **cols)
    text = str(err.value)
    assert "key 'tests[1].data'" in text and f"tx.csv, column {column!r}" in text, text
    peak = float(np.max(cols.get(column, q)))
    assert f"the largest value is {peak:.4g} kPa" in text, text
    assert "expected at least 0.05 x p0_kpa" in text and "MPa under a kPa header" in text
    assert triaxial(folder, STRAIN, Q).warnings == []  # the same test in kPa


def test_undrained_stresses_near_zero_are_a_warning_not_an_error(folder):
    cols = {"eps_axial_pct": STRAIN, "q_kPa": Q / 1000}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    text = BASE.replace('["q_kPa", "G_MPa"]', '["q_kPa"]').replace(
        "drained-triaxial", "undrained-triaxial"
    )
    (line,) = load_config(write(folder, text)).warnings
    assert "key 'tests[1].data'" in line, line
    assert "tx.csv, column 'q_kPa': the largest value is 0.2381 kPa" in line, line
    assert "for scene 'undrained-triaxial'" in line and "liquefaction" in line, line


def test_an_oedometer_stress_far_below_stress_end_is_a_warning(folder):
    strain = np.linspace(0.01, 1.0, 20)
    text = BASE.replace('["q_kPa", "G_MPa"]', '["sigma_axial_kPa"]').replace(
        "drained-triaxial", "oedometer"
    )
    text += "stress_end_kpa = 400.0\n"
    for factor, said in ((1.0, []), (1e-3, ["the largest value is 0.4 kPa, 0.001 x"])):
        cols = {"eps_axial_pct": strain, "sigma_axial_kPa": factor * (10.0 + 390.0 * strain)}
        write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 10.0, "e0": 0.55}))
        lines = load_config(write(folder, text)).warnings
        assert len(lines) == len(said), lines
        for line, words in zip(lines, said, strict=True):
            assert "tx.csv, column 'sigma_axial_kPa'" in line and words in line, line
            assert "stress_end_kpa = 400 kPa" in line, line


def test_q_at_small_strains_is_not_judged(folder):
    # bender-element and small-strain readings: q is a small share of sigma_3 there
    strain = np.linspace(0.001, 0.05, 20)
    cfg = triaxial(folder, strain, 150e3 * strain / 100, G_MPa=np.full(20, 80.0))
    assert cfg.warnings == []
    cfg = triaxial(folder, strain, 150e3 * strain / 100, "axial_strain_pct = 2.0\n")
    assert cfg.warnings == []


def test_strains_given_as_fractions_are_warned_about(folder):
    fraction = STRAIN / 100  # 0.2 for 20 %
    cfg = triaxial(folder, fraction, Q, "axial_strain_pct = 20.0\n")
    (line,) = cfg.warnings
    assert "key 'tests[1].data'" in line and "tx.csv, column 'eps_axial_pct'" in line, line
    assert "the largest axial strain is 0.2 %, 1 % of the simulated path to " in line
    assert "axial_strain_pct = 20 %" in line and "multiply the column by 100" in line
    # the same data in percent: no warning
    assert triaxial(folder, STRAIN, Q, "axial_strain_pct = 20.0\n").warnings == []
    # with a measured G, the secant to the peak of q tells, without axial_strain_pct
    # (where the peak comes early: a dense or grouted sand)
    q = 450.0 * STRAIN * np.exp(1.0 - STRAIN)  # peak 450 kPa at 1 % (449 at the reading 1.07 %)
    g = np.full(40, 100.0)
    assert triaxial(folder, STRAIN, q, G_MPa=g).warnings == []  # secant 38 MPa
    (line,) = triaxial(folder, STRAIN / 100, q, G_MPa=g).warnings
    assert "tx.csv, columns 'q_kPa', 'eps_axial_pct' and 'G_MPa'" in line, line
    assert "secant stiffness of 3819 MPa; expected at most 3 x the largest G_MPa = 300" in line
    (line,) = triaxial(folder, STRAIN, q, G_MPa=g / 1000).warnings  # G in GPa
    assert "secant stiffness of 38.19 MPa" in line and "or G_MPa in GPa" in line, line
    assert triaxial(folder, fraction, Q, G_MPa=g).warnings == []  # a loose sand: not seen


def test_the_warnings_are_said_before_the_run(folder):
    from calibrate.cli import run_config

    cfg = triaxial(folder, STRAIN / 100, Q, "axial_strain_pct = 20.0\n")
    said = []

    class Stop(Exception):
        pass

    def progress(line):
        said.append(line)
        raise Stop

    with pytest.raises(Stop):
        run_config(cfg, str(folder / "r.json"), progress=progress)
    assert said == [f"warning: {cfg.warnings[0]}"]
    assert not (folder / "r.json").exists()


@pytest.mark.parametrize(
    "edit,key,words",
    [
        (
            lambda s: s.replace('fit = ["fad0_n", "xi"]', 'fit = ["fad0", "xi"]'),
            "fit",
            "unknown parameter 'fad0'",
        ),
        (lambda s: s.replace('fit = ["fad0_n", "xi"]', 'fit = "xi"'), "fit", "list"),
        (lambda s: s.replace('fit = ["fad0_n", "xi"]\n', ""), "fit", "missing"),
        (lambda s: s + "\n[options]\noptimiser = 'newton'\n", "options.optimiser", "lm, adam"),
        (lambda s: s + "\n[options]\nmax_iter = 0\n", "options.max_iter", ">= 1"),
        (lambda s: s + "\n[options]\nmaxiter = 5\n", "options.maxiter", "unknown key"),
        (lambda s: s + "\n[options]\nrobust = 'l1'\n", "options.robust", "huber"),
        (lambda s: s + "\n[options]\nrule = 'gauss-0'\n", "options.rule", "rule"),
        (
            lambda s: s.replace('data = "tx.csv"', 'data = "tx.csv"\ne0 = 2.5'),
            "tests[1].e0",
            "e < 1.660",
        ),
        (
            lambda s: s.replace('data = "tx.csv"', 'data = "tx.csv"\ne0 = 0.1'),
            "tests[1].e0",
            "within [0.16, 1.660)",
        ),
        (
            lambda s: s.replace('scene = "drained-triaxial"', 'scene = "triaxial"'),
            "tests[1].scene",
            "drained-triaxial",
        ),
        (
            lambda s: s.replace('data = "tx.csv"', 'data = "nope.csv"'),
            "tests[1].data",
            "file not found",
        ),
        (
            lambda s: s.replace('["q_kPa", "G_MPa"]', '["q_kpa"]'),
            "tests[1].columns",
            "cannot be compared",
        ),
        (
            lambda s: s.replace('["q_kPa", "G_MPa"]', '["u_kPa"]'),
            "tests[1].columns",
            "not in tx.csv",
        ),
        (lambda s: s + "weight = -1.0\n", "tests[1].weight", "> 0"),
        (
            lambda s: s + "noise = {eps_vol_pct = 0.1}\n",
            "tests[1].noise.eps_vol_pct",
            "not a compared column",
        ),
        (lambda s: s + "noise = {q_kPa = 0.0}\n", "tests[1].noise.q_kPa", "> 0"),
        (lambda s: s + 'p0_kpa = "high"\n', "tests[1].p0_kpa", "finite number"),
        (
            lambda s: s + "strain_range_pct = [5.0, 1.0]\n",
            "tests[1].strain_range_pct",
            "low < high",
        ),
        (lambda s: s + 'colour = "red"\n', "tests[1].colour", "unknown key"),
        (
            lambda s: s + "axial_strain_pct = 5.0\n",
            "tests[1].axial_strain_pct",
            "value 5 is not allowed: the data (tx.csv) reach axial strain 8 %",
        ),
        (
            lambda s: s + "axial_strain_pct = -8.0\n",
            "tests[1].axial_strain_pct",
            "beyond the simulated path from 0 to -8 %",
        ),
        (lambda s: s + "steps = 2\n", "tests[1].steps", ">= 4"),
        (
            lambda s: (
                s.replace('["q_kPa", "G_MPa"]', '["q_kPa"]') + "strain_range_pct = [0.0, 0.6]\n"
            ),
            "fit",
            "2 fitted parameters but the tests give 2 reading(s)",
        ),
        (
            lambda s: s.replace("fad0_n = 0.012", "fad0_n = -1.0"),
            "grout.fad0_n",
            "outside its allowed range",
        ),
        (lambda s: s.replace('preset = "intra-j-0.175"\n', ""), "grout.xi", "missing"),
        (
            lambda s: s.replace('preset = "intra-j-0.175"', 'preset = "intra-j"'),
            "grout.preset",
            "intra-j-0.175",
        ),
        (
            lambda s: s.replace('material = "fontainebleau"', 'material = "ottawa"'),
            "material",
            "fontainebleau",
        ),
        (
            lambda s: s.replace('material = "fontainebleau"', "") + "\n[material]\nxi = 2.0\n",
            "material.xi",
            "belongs in [grout]",
        ),
        (lambda s: s.replace("[grout]", "[grout_table]"), "grout_table", "unknown key"),
        (lambda s: s + "\n[bounds]\nxi = [1.0, 0.5]\n", "bounds", "xi"),
        (lambda s: s + "\n[bounds]\nbeta = [1.0, 5.0]\n", "bounds.beta", "not a fitted"),
        (lambda s: s + "\n[ties]\nk_t0 = 'k_n0'\n", "ties.k_t0", "fitted parameter"),
        (  # two tests of one name: the result's tests and plots are by name
            lambda s: s + s[s.index("[[tests]]") :],
            "tests[2].name",
            "'tx' is the name of tests[1] too",
        ),
    ],
)
def test_bad_input_names_the_key(folder, edit, key, words):
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, edit(BASE)))
    text = str(err.value)
    assert f"key {key!r}" in text or (key in ("bounds", "material") and key in text), text
    assert words in text, text
    assert str(folder / "cal.toml") in text


def test_grout_fit_without_grout_and_bad_toml_are_refused(folder):
    text = BASE.replace('[grout]\npreset = "intra-j-0.175"\nfad0_n = 0.012\n', "")
    with pytest.raises(ConfigError, match="no grout"):
        load_config(write(folder, text))
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(write(folder, "fit = [\n"))
    with pytest.raises(ConfigError, match="file not found"):
        load_config(folder / "missing.toml")


def test_strain_range_crops_the_data_and_the_simulated_strain(folder):
    cfg = load_config(write(folder, BASE + "strain_range_pct = [0.0, 4.0]\n"))
    (t,) = cfg.tests
    assert t.data.strain.max() <= 4.0 and len(t.data) < 20
    assert t.scene_args["axial_strain_pct"] == pytest.approx(t.data.strain.max() * 1.03)


def test_without_progress_the_warnings_are_python_warnings(folder, monkeypatch):
    # a library caller with progress=None and no warn still hears of them
    import calibrate.cli
    from calibrate.cli import run_config

    class Stop(Exception):
        pass

    def stop(*args, **kwargs):
        raise Stop

    monkeypatch.setattr(calibrate.cli, "build_problem", stop)
    cfg = triaxial(folder, STRAIN / 100, Q, "axial_strain_pct = 20.0\n")
    with pytest.warns(UserWarning, match="Strains given as fractions") as caught:
        with pytest.raises(Stop):
            run_config(cfg, str(folder / "r.json"), progress=None)
    assert [str(w.message) for w in caught] == cfg.warnings
