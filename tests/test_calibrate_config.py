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
