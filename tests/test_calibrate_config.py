"""Calibration configs: valid files parse with their defaults, bad ones name the key."""

import re
import shutil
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
    assert cfg.options["multistart"] == "auto"  # (more starts above the noise level)
    mat = cfg.material()
    assert float(mat.grout.fad0) == 0.012 and float(mat.grout.xi) == 20.0  # preset kept
    scene = t.build_scene()
    assert scene.steps == 200


def test_an_unconfined_test_needs_no_p0(folder):
    # an unconfined compression test (UCS) has no confinement: its data need no meta
    # p0_kpa, where a triaxial's must give one (or the configuration)
    strain = np.linspace(0.01, 1.5, 30)
    cols = {"eps_axial_pct": strain, "q_kPa": 900.0 * strain / (0.3 + strain)}
    write_csv(folder / "ucs.csv", LabTest("ucs", cols, {"e0": 0.55}))
    text = BASE.replace("drained-triaxial", "unconfined").replace("tx.csv", "ucs.csv")
    cfg = load_config(write(folder, text.replace('["q_kPa", "G_MPa"]', '["q_kPa"]')))
    (t,) = cfg.tests
    assert t.scene_args["p0_kpa"] == 0.0 and cfg.warnings == []
    assert t.build_scene().sigma0 == (0.0, 0.0)
    triaxial = text.replace("unconfined", "drained-triaxial")
    with pytest.raises(ConfigError, match=r"tests\[1\]\.p0_kpa'.*missing, and the data do not"):
        load_config(write(folder, triaxial.replace('["q_kPa", "G_MPa"]', '["q_kPa"]')))


def test_the_shipped_configs_parse():
    cfg = load_config(ROOT / "data" / "kfsdb" / "calibrate.toml")
    assert len(cfg.tests) == 8
    assert {t.data_path.suffix for t in cfg.tests} == {".dat"}
    assert float(cfg.material().sand.d50) == 0.14
    twin = ROOT / "data" / "twin" / "calibrate.toml"
    if twin.exists():
        assert len(load_config(twin).tests) == 3


def test_the_example_of_the_docs_loads_as_written(tmp_path):
    # docs/calibration.md section 1 shows every key in one file; copied with the twin's
    # tx100.csv beside it, it must load (its [ties] tied an unfitted k_t0 to k_n0, which
    # it does not fit, so it was refused) and mean what its comments say
    text = (ROOT / "docs" / "calibration.md").read_text()
    (example,) = re.findall(r"## 1\. Using it.*?```toml\n(.*?)```", text, re.S)
    shutil.copy(ROOT / "data" / "twin" / "tx100.csv", tmp_path / "tx100.csv")
    cfg = load_config(write(tmp_path, example))
    (t,) = cfg.tests
    assert cfg.fit == ["fad0_n", "xi", "eta_b_mm", "delta_b_mm", "beta"]
    assert cfg.bounds == {"beta": (1.0, 200.0)} and cfg.ties == {}
    assert cfg.options["rule"] == "axisym-64" and cfg.options["stol"] == 5e-3
    assert (t.name, t.steps, t.e0, t.noise) == ("tx100", 200, 0.5285, {"q_kPa": 5.0})
    assert t.scene_args == {"p0_kpa": 100.0, "axial_strain_pct": 10.3}
    assert t.strain_range_pct == (0.0, 15.0) and cfg.warnings == []
    # a test's steps default to the larger of 200 and its scene's (as the comment says)
    for scene, steps in (("drained-triaxial", 200), ("cyclic-triaxial", 5200)):
        edited = example.replace("steps = 200  ", "# steps = 200").replace(
            'scene = "drained-triaxial"', f'scene = "{scene}"'
        )
        if scene == "cyclic-triaxial":  # (of its data, the first quarter cycle)
            edited = edited.replace("axial_strain_pct = 10.3", "amplitude_pct = 0.5")
            edited = edited.replace("[0.0, 15.0]", "[0.0, 0.5]")
            edited = edited.replace('"eps_vol_pct", "G_MPa"', '"eps_vol_pct"')
        assert load_config(write(tmp_path, edited)).tests[0].steps == steps


def test_the_shipped_configs_raise_no_unit_warning():
    paths = sorted((ROOT / "data").glob("**/calibrate*.toml"))
    assert len(paths) >= 2
    ratios = []
    for path in paths:
        cfg = load_config(path)
        assert cfg.warnings == [], path
        for t in cfg.tests:  # docs/calibration.md, "Units that look wrong": the margins
            p0 = t.scene_args["p0_kpa"]
            cols = [c for c in ("q_kPa", "p_kPa") if c in t.data.columns]
            ratios += [float(np.max(np.abs(t.data.columns[c]))) / p0 for c in cols]
    # q and p peak at 1.8-14.5 x p0 (clean KFSDB 1.8-4.3, the grouted twin to 14.5): far
    # inside 100 x p0 (refused without grout) and 1000 x (said with grout); in Pa (or p0
    # in MPa) they would read 1800-14500 x p0
    assert 1.79 < min(ratios) and max(ratios) < 14.6, (min(ratios), max(ratios))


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


CLEAN = BASE.replace('fit = ["fad0_n", "xi"]', 'fit = ["k_p0"]').replace(
    '[grout]\npreset = "intra-j-0.175"\nfad0_n = 0.012\n', ""
)


def one_test(folder, cols, p0_kpa=100.0, *, text=BASE, extra=""):
    """A config of one test of `cols` (meta p0 `p0_kpa`), comparing q."""
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": p0_kpa, "e0": 0.55}))
    return load_config(write(folder, text.replace('["q_kPa", "G_MPa"]', '["q_kPa"]') + extra))


@pytest.mark.parametrize("how", ["config", "meta"])
def test_p0_in_mpa_is_refused_without_grout(folder, how):
    cols = {"eps_axial_pct": STRAIN, "q_kPa": Q}  # q in kPa, p0 = 0.1 for 100 kPa
    extra, meta = ("p0_kpa = 0.1\n", 100.0) if how == "config" else ("", 0.1)
    assert "[grout]" not in CLEAN
    with pytest.raises(ConfigError) as err:
        one_test(folder, cols, meta, text=CLEAN, extra=extra)
    text = str(err.value)
    source = "" if how == "config" else " (from tx.csv's meta p0_kpa)"
    assert "key 'tests[1].p0_kpa': tx.csv, column 'q_kPa'" in text, text
    assert f"the largest value is 238.1 kPa, 2.38e+03 x p0_kpa = 0.1 kPa{source};" in text
    assert "expected at most 100 x p0_kpa for scene 'drained-triaxial'" in text, text
    assert "a material without grout, fad0_n = 0" in text, text
    assert "A p0_kpa in MPa reads like this (p0_kpa = 0.1 for 100 kPa)" in text, text
    assert text.endswith("; give both in kPa"), text
    # the same test in kPa: nothing to say
    assert one_test(folder, cols, text=CLEAN).warnings == []


def test_p0_in_mpa_is_a_warning_with_grout(folder):
    # bonds can lift q far above p0 at low confinement: only said, above 1000 x p0
    cols = {"eps_axial_pct": STRAIN, "q_kPa": 6.0 * Q}  # a grouted peak, 14.3 x p0
    assert one_test(folder, cols).warnings == []
    (line,) = one_test(folder, cols, 0.1).warnings  # the p0 warning is not said as well
    assert "key 'tests[1].p0_kpa': tx.csv, column 'q_kPa'" in line, line
    assert "1.43e+04 x p0_kpa = 0.1 kPa (from tx.csv's meta p0_kpa)" in line, line
    assert "expected at most 1000 x p0_kpa" in line and "bond strength" in line, line
    assert "A p0_kpa in MPa reads like this (p0_kpa = 0.1 for 100 kPa)" in line, line
    # 999 x p0: a strong grout at low confinement, not said
    cols["q_kPa"] = Q * 999 / Q.max()
    assert one_test(folder, cols, 1.0).warnings == []


@pytest.mark.parametrize("column", ["q_kPa", "p_kPa", "sigma_axial_kPa", "sigma_radial_kPa"])
def test_stresses_in_pa_under_a_kpa_header_are_refused_without_grout(folder, column):
    cols = {
        "eps_axial_pct": STRAIN,
        "q_kPa": Q,
        "p_kPa": 100.0 + Q / 3,
        "sigma_axial_kPa": 100.0 + Q,
        "sigma_radial_kPa": np.full(40, 100.0),
    }
    assert one_test(folder, dict(cols), text=CLEAN).warnings == []
    cols[column] = cols[column] * 1000  # Pa
    with pytest.raises(ConfigError) as err:
        one_test(folder, cols, text=CLEAN)
    text = str(err.value)
    peak = float(np.max(cols[column]))
    assert f"key 'tests[1].data': tx.csv, column {column!r}" in text, text
    assert f"the largest value is {peak:.4g} kPa, {peak / 100:.3g} x p0_kpa = 100 kPa" in text
    assert "expected at most 100 x p0_kpa" in text, text
    assert "A column in Pa under a kPa header reads like this (in kPa its largest value " in text
    assert f"would be {peak / 1000:.4g} kPa)" in text and text.endswith("give both in kPa")


def test_stresses_in_pa_are_a_warning_with_grout_undrained_or_oedometer(folder):
    cols = {"eps_axial_pct": STRAIN, "q_kPa": 1000 * Q}  # 2381 x p0
    (line,) = one_test(folder, cols).warnings  # grouted, drained
    assert "key 'tests[1].data'" in line and "2.38e+03 x p0_kpa = 100 kPa" in line, line
    assert "expected at most 1000 x p0_kpa for scene 'drained-triaxial'" in line, line
    undrained = CLEAN.replace("drained-triaxial", "undrained-triaxial")
    (line,) = one_test(folder, cols, text=undrained).warnings  # no grout, undrained
    assert "expected at most 100 x p0_kpa for scene 'undrained-triaxial'" in line, line
    assert "back pressure" in line and "in kPa its largest value would be 238.1 kPa" in line
    cols["q_kPa"] = 99 * Q / Q.max()  # dilation under a back pressure: not said
    assert one_test(folder, cols, text=undrained).warnings == []
    # an oedometer against its stress_end_kpa, loading to 407 kPa as the shipped OE*.dat
    # (given 410 kPa: a stress_end_kpa below the data's 407 is refused, as is not a unit
    # mistake, test_a_stress_end_below_the_data_is_refused_and_left_out_is_the_data_s)
    strain = np.linspace(0.0, 1.0, 20)
    oed = BASE.replace('["q_kPa", "G_MPa"]', '["sigma_axial_kPa"]').replace(
        "drained-triaxial", "oedometer"
    )
    sigma = 0.111 + 407.0 * strain**2
    for end, factor, said in ((410.0, 1.0, None), (400.0, 1000.0, "Pa"), (0.4, 1.0, "MPa")):
        cols = {"eps_axial_pct": strain, "sigma_axial_kPa": factor * sigma}
        write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 0.111, "e0": 0.55}))
        lines = load_config(write(folder, oed + f"stress_end_kpa = {end!r}\n")).warnings
        if said is None:  # a seating p0 of 0.111 kPa is not judged in an oedometer
            assert lines == []
            continue
        (line,) = lines
        assert "key 'tests[1].data': tx.csv, column 'sigma_axial_kPa'" in line, line
        assert "1.02e+03 x stress_end_kpa" in line, line
        assert "expected at most 100 x stress_end_kpa for scene 'oedometer'" in line, line
        assert "and so does a stress_end_kpa in MPa (stress_end_kpa = " in line, line
    # Pa data against the scene's default stress_end_kpa: no stress_end_kpa to blame
    cols = {"eps_axial_pct": strain, "sigma_axial_kPa": 1000.0 * sigma}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 0.111, "e0": 0.55}))
    (line,) = load_config(write(folder, oed)).warnings
    assert "1.02e+03 x stress_end_kpa = 400 kPa" in line, line
    assert line.endswith("(in kPa its largest value would be 407.1 kPa)"), line


def test_a_dense_undrained_test_at_a_low_p0_reaching_100_x_p0_is_not_a_unit_warning(folder):
    """Dense sand dilating against a back pressure (raised to keep its pore water from
    cavitating) reaches q of several MPa whatever p0: 114 x p0 at 20 kPa drew the 'Pa
    or MPa' warning of 100 x p0. Undrained stresses are now judged against the larger of
    100 x p0 and 10 MPa; q in Pa is still said, and so are stresses above 10 MPa."""
    undrained = CLEAN.replace("drained-triaxial", "undrained-triaxial")
    dense = 2280.0 * STRAIN / (0.5 + STRAIN) / (20.0 / 20.5)  # to 2280 kPa, 114 x p0
    assert float(dense.max()) == pytest.approx(2280.0)
    cols = {"eps_axial_pct": STRAIN, "q_kPa": dense}
    assert one_test(folder, cols, 20.0, text=undrained).warnings == []
    for factor, p0 in ((1000.0, 20.0), (5.0, 20.0), (1.0, 10.0)):  # Pa; 11.4 MPa; 228 x 10 kPa
        cols = {"eps_axial_pct": STRAIN, "q_kPa": factor * dense}
        lines = one_test(folder, cols, p0, text=undrained).warnings
        if factor == 1.0:
            assert lines == []
            continue
        (line,) = lines
        assert "expected at most 10000 kPa (more than 100 x p0_kpa)" in line, line
        assert "for scene 'undrained-triaxial'" in line and "cavitate" in line, line
    # at 100 kPa and above the limit is 100 x p0, as before
    (line,) = one_test(
        folder, {"eps_axial_pct": STRAIN, "q_kPa": 110.0 * dense / 22.8}, 100.0, text=undrained
    ).warnings
    assert "1.1e+04 kPa" in line or "1.1e+02 x p0_kpa" in line, line
    assert "expected at most 100 x p0_kpa for scene 'undrained-triaxial'" in line, line


def test_an_undrained_pore_pressure_that_levels_off_suggests_cavitation_kpa(folder):
    """A dense undrained test whose u levels off at a suction, as its pore water
    cavitated (docs/numerics.md section 2.4): without cavitation_kpa the model's u falls
    on without bound, and the configuration is told so; with it, or where u keeps
    falling, nothing is said."""
    undrained = CLEAN.replace("drained-triaxial", "undrained-triaxial")
    q = 1500.0 * STRAIN / (0.5 + STRAIN)
    cavitated = np.maximum(-400.0 * STRAIN / 1.5, -400.0) + 0.5 * np.sin(STRAIN)
    falling = -400.0 * STRAIN / 1.5
    cols = {"eps_axial_pct": STRAIN, "q_kPa": q, "u_kPa": cavitated}
    (line,) = one_test(folder, cols, 100.0, text=undrained).warnings
    assert "key 'tests[1].data': tx.csv, column 'u_kPa'" in line, line
    assert "levels off at -400.5 kPa over the last 92 % of the readings' axial strain" in line
    assert line.endswith("give cavitation_kpa = 400.5 (about the back pressure + 100 kPa)")
    given = one_test(folder, cols, 100.0, text=undrained, extra="cavitation_kpa = 400.0\n")
    assert given.warnings == [] and given.tests[0].build_scene().cavitation == 0.4
    cols["u_kPa"] = falling
    assert one_test(folder, cols, 100.0, text=undrained).warnings == []


def test_a_p0_below_1_kpa_is_a_warning(folder):
    # no stress far above it (q at small strains only): p0 alone is judged; sand is
    # sheared below 1 kPa only in rare low-pressure or microgravity tests
    strain = np.linspace(0.001, 0.05, 20)
    cols = {"eps_axial_pct": strain, "q_kPa": 0.1 * strain / 0.05}  # q of p0 0.1 MPa, in MPa
    (line,) = one_test(folder, cols, 0.1, text=CLEAN).warnings
    assert "key 'tests[1].p0_kpa': value 0.1 kPa (from tx.csv's meta p0_kpa) is below 1 kPa" in line
    assert "expected a confining pressure of at least 1 kPa for scene 'drained-triaxial'" in line
    assert "if so, give p0_kpa = 100" in line, line
    other, line = one_test(folder, cols, 100.0, text=CLEAN, extra="p0_kpa = 0.5\n").warnings
    assert line.split(": ", 1)[1].startswith("key 'tests[1].p0_kpa': value 0.5 kPa is below")
    assert "value 0.5 is used, but tx.csv's meta p0_kpa = 100" in other, other
    assert one_test(folder, cols, 1.0, text=CLEAN).warnings == []  # 1 kPa: not said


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


@pytest.mark.parametrize("scene", ["oedometer", "isotropic"])
def test_a_stress_end_below_the_data_is_refused_and_left_out_is_the_data_s(folder, scene):
    """Data loading to 800 kPa were simulated to the scene's default stress_end_kpa (400
    kPa oedometer, 1000 isotropic) or to one given below them, and their readings beyond
    it compared with the path's last state, silently or with a message that blamed the
    start values. Left out, stress_end_kpa is now 1.03 x the data's largest stress (an
    oedometer's axial stress, an isotropic test's p or its axial or radial stress, within
    strain_range_pct); given below it, it is refused at load, naming the key and both
    values. Data far above the scene's default (Pa under a kPa header) keep the default
    and the unit warning."""
    column = "sigma_axial_kPa" if scene == "oedometer" else "p_kPa"
    text = BASE.replace('["q_kPa", "G_MPa"]', '["eps_vol_pct"]')
    text = text.replace("drained-triaxial", scene)
    strain = np.linspace(0.0, 0.4, 20)
    stress = 10.0 + 790.0 * (strain / 0.4) ** 2  # to 800 kPa

    def load(extra="", factor=1.0, col=column):
        cols = {"eps_axial_pct": strain, "eps_vol_pct": strain, col: factor * stress}
        write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 10.0, "e0": 0.55}))
        return load_config(write(folder, text + extra))

    cfg = load()
    assert cfg.tests[0].scene_args["stress_end_kpa"] == pytest.approx(800.0 * (1 + STRAIN_MARGIN))
    assert cfg.warnings == [] and cfg.tests[0].build_scene().segments[0].rows[0].value == (
        pytest.approx(0.824)
    )
    if scene == "isotropic":  # (any of its stresses: the three are alike)
        assert load(col="sigma_radial_kPa").tests[0].scene_args["stress_end_kpa"] == (
            pytest.approx(824.0)
        )
    cfg = load("strain_range_pct = [0.0, 0.2]\n")  # (the readings compared: to 187 kPa)
    top = float(stress[strain <= 0.2].max())
    assert 180.0 < top < 190.0 and cfg.tests[0].scene_args["stress_end_kpa"] == top * 1.03
    for end in (200.0, 799.0):
        with pytest.raises(ConfigError) as err:
            load(f"stress_end_kpa = {end}\n")
        msg = str(err.value)
        assert f"key 'tests[1].stress_end_kpa': value {end:g} is not allowed: the data " in msg
        assert f"(tx.csv, column {column!r}) reach 800 kPa, beyond the simulated loading to" in msg
        assert "Give a stress_end_kpa of at least 800 kPa, leave it out (default 1.03 x" in msg
    for end in (800.0, 1000.0):  # at or beyond the data: as given
        assert load(f"stress_end_kpa = {end}\n").tests[0].scene_args["stress_end_kpa"] == end
    # no stress column: the scene's default, nothing to take it from
    cols = {"eps_axial_pct": strain, "eps_vol_pct": strain}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 10.0, "e0": 0.55}))
    assert "stress_end_kpa" not in load_config(write(folder, text)).tests[0].scene_args
    # in Pa: the unit check judges them against the scene's default, which is kept
    cfg = load(factor=1000.0)
    default = 400.0 if scene == "oedometer" else 1000.0
    assert "stress_end_kpa" not in cfg.tests[0].scene_args
    (line,) = cfg.warnings
    assert f"x stress_end_kpa = {default:g} kPa; expected at most 100 x stress_end_kpa" in line
    # in MPa, left out: said against the scene's default, which is simulated (the data's
    # 0.824 kPa lies below p0_kpa = 10, where the loading starts: it ran an unloading
    # before session 32, and is refused as an end since)
    cfg = load(factor=1e-3)
    assert "stress_end_kpa" not in cfg.tests[0].scene_args
    (line,) = cfg.warnings
    assert f"the largest value is 0.8 kPa, {0.8 / default:.2g} x stress_end_kpa" in line, line
    assert "(the scene's default stress_end_kpa, about where such a test loads to; left " in line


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


VSTRAIN = np.concatenate([np.linspace(0.02, 0.5, 10), np.linspace(0.6, 20.0, 40)])


def volume_test(folder, eps_vol, strain=VSTRAIN, scene="drained-triaxial"):
    """A config comparing q and eps_vol_pct of one drained test of ``strain``."""
    q = 250.0 * strain / (1.0 + strain)
    cols = {"eps_axial_pct": strain, "q_kPa": q, "eps_vol_pct": eps_vol}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    text = BASE.replace('["q_kPa", "G_MPa"]', '["q_kPa", "eps_vol_pct"]')
    return load_config(write(folder, text.replace('"drained-triaxial"', f'"{scene}"')))


# a dense sand: contraction to about 0.4 % by 1 %, then dilation to about -6 % at 20 %
DENSE_EV = 0.8 * VSTRAIN * np.exp(-VSTRAIN) - 0.3 * VSTRAIN * (1.0 - np.exp(-VSTRAIN / 2.0))
LOOSE_EV = 2.0 * VSTRAIN / (1.0 + VSTRAIN)  # contraction to about 1.9 %


@pytest.mark.parametrize("ev", [DENSE_EV, LOOSE_EV], ids=["dense", "loose"])
def test_volumetric_strains_given_as_fractions_are_warned_about(folder, ev):
    assert volume_test(folder, ev).warnings == []
    (line,) = volume_test(folder, ev / 100).warnings
    assert "key 'tests[1].data'" in line and "tx.csv, column 'eps_vol_pct'" in line, line
    top = float(np.max(np.abs(ev))) / 100
    assert f"the largest volumetric strain is {top:.3g} %, {top / 20:.2g} x the largest " in line
    assert "multiply the column by 100" in line
    assert volume_test(folder, ev / 100, scene="constant-p").warnings == [line]


@pytest.mark.parametrize("ev", [DENSE_EV, LOOSE_EV], ids=["dense", "loose"])
def test_volumetric_strains_with_dilation_positive_are_warned_about(folder, ev):
    (line,) = volume_test(folder, -ev).warnings
    assert "tx.csv, column 'eps_vol_pct': the volumetric strain falls from the start" in line
    assert "compression positive (contraction > 0, dilation < 0)" in line
    assert "change the column's sign" in line
    # noise of 1 % of the largest magnitude, as the twin's: the contraction still shows
    noisy = ev + 0.01 * np.max(np.abs(ev)) * np.random.default_rng(0).standard_normal(ev.size)
    assert volume_test(folder, noisy).warnings == []
    # an extension dilates first (its mean stress falls): not judged
    assert volume_test(folder, -ev, strain=-VSTRAIN).warnings == []


@pytest.mark.parametrize(("name", "value"), [("phi_mu_deg", 0.6), ("phi_0_deg", 1.5)])
def test_an_angle_that_reads_as_radians_is_warned_about(folder, name, value):
    """Angles are in degrees; phi_mu_deg = 0.6 is allowed (above 0) and was used as a sand
    of 0.6 degrees' friction without a word (a first-use audit)."""
    table = f'material = {{ preset = "fontainebleau", {name} = {value} }}'
    cfg = load_config(write(folder, BASE.replace('material = "fontainebleau"', table)))
    (line,) = cfg.warnings
    assert f"key 'material.{name}': {name} = {value:g} is in degrees" in line, line
    assert f"give {name} = {np.degrees(value):.4g} if that was meant" in line
    assert cfg.material_values[name] == value  # (used as given)
    table = f'material = {{ preset = "fontainebleau", {name} = 31.0 }}'
    cfg = load_config(write(folder, BASE.replace('material = "fontainebleau"', table)))
    assert cfg.warnings == []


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
        (lambda s: s + "\n[options]\nworkers = 0\n", "options.workers", ">= 1"),
        (
            lambda s: s + "\n[options]\nmultistart = 'many'\n",
            "options.multistart",
            "value 'many' is not allowed; it must be an integer >= 1 or \"auto\"",
        ),
        (lambda s: s + "\n[options]\nmultistart = 0\n", "options.multistart", '>= 1 or "auto"'),
        (lambda s: s + "\n[options]\nworkers = 1.5\n", "options.workers", "integer"),
        (lambda s: s + "\n[options]\nmaxiter = 5\n", "options.maxiter", "unknown key"),
        (  # (accepted, then refused by uncertainty.analyse at the end of the fit)
            lambda s: s + "\n[options]\nweak_std = 2.0\n",
            "options.weak_std",
            "value 2 is not allowed; it must be <= options.unidentifiable_std (1)",
        ),
        (lambda s: s + "\n[options]\nrobust = 'l1'\n", "options.robust", "huber"),
        (lambda s: s + "\n[options]\nrule = 'gauss-0'\n", "options.rule", "rule"),
        (  # too coarse for the degree-4 moments of the normal (accepted, and run, before)
            lambda s: s + "\n[options]\nrule = 'gauss-2x4'\n",
            "options.rule",
            "orientation rule 'gauss-2x4' is too coarse (N = 2, M = 4): it does not integrate "
            "exactly the moments of the contact normal",
        ),
        (
            lambda s: s + "\n[options]\nrule = 'axisym-1'\n",
            "options.rule",
            "allowed: gauss-NxM with N >= 2 and M >= 5 (gauss-N is gauss-Nx2N, so N >= 3), "
            "axisym-N with N >= 2, or bazant-oh-74",
        ),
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
        (  # a misspelt target: said as such, with the names a target may have
            lambda s: s + "\n[ties]\nk_t00 = 'xi'\n",
            "ties.k_t00",
            "unknown parameter; the target must be a parameter that is not fitted: d50_mm,",
        ),
        (
            lambda s: s + "\n[ties]\nxi = 'fad0_n'\n",
            "ties.xi",
            "a fitted parameter; the target must be a parameter that is not fitted: d50_mm,",
        ),
        (lambda s: "bounds = [0.5, 2.0]\n" + s, "bounds", "give a table name = [low, high]"),
        (lambda s: "name = 5\n" + s, "name", "value 5 is not allowed; it must be a string"),
        (lambda s: "description = [1]\n" + s, "description", "it must be a string"),
        (  # a test's name names its plot, fit_<name>.png, in the --plots directory
            lambda s: s + 'name = "../tx"\n',
            "tests[1].name",
            "value '../tx' is not allowed",
        ),
        (lambda s: s + 'name = ""\n', "tests[1].name", "give a name that is not empty"),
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
    # grouted data (143 x p0, in kPa) fitted without a [grout] table: what is missing is
    # said, not that the units look wrong for a material without grout
    cols = {"eps_axial_pct": STRAIN, "q_kPa": 6.0 * Q}
    with pytest.raises(ConfigError) as err:
        one_test(folder, cols, 10.0, text=text)
    assert "key 'fit'" in str(err.value) and "add a [grout] table" in str(err.value)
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


@pytest.mark.parametrize(
    "meta,key,words",
    [
        ({"p0_kpa": "high", "e0": 0.55}, "p0_kpa", "tx.csv's meta p0_kpa = 'high' is not a finite"),
        ({"p0_kpa": float("nan"), "e0": 0.55}, "p0_kpa", "meta p0_kpa = nan is not a finite"),
        ({"p0_kpa": -100.0, "e0": 0.55}, "p0_kpa", "p0_kpa = -100 is not allowed; it must be > 0"),
        ({"p0_kpa": 300.0, "e0": "loose"}, "e0", "tx.csv's meta e0 = 'loose' is not a finite"),
        ({"p0_kpa": 300.0, "e0": 2.5}, "e0", "e < 1.660 (from tx.csv's meta e0)"),
    ],
)
def test_p0_and_e0_from_the_data_name_the_data(folder, meta, key, words):
    # a p0_kpa or e0 left to the data's meta: a bad one is said as the data's, under the
    # test's key, not as a bare ValueError of float() or as if the configuration gave it
    cols = {"eps_axial_pct": STRAIN, "q_kPa": Q, "G_MPa": 900 - STRAIN}
    write_csv(folder / "tx.csv", LabTest("tx", cols, meta))
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE))
    assert f"key 'tests[1].{key}'" in str(err.value) and words in str(err.value), err.value


def refusal(folder, cols, meta, text=BASE) -> str:
    """The ConfigError's message for a config `text` of one test of `cols` and `meta`."""
    write_csv(folder / "tx.csv", LabTest("tx", cols, meta))
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, text))
    return str(err.value)


def test_series_the_objective_cannot_read_are_refused_naming_file_and_key(folder):
    # refused only when the run built its series, as "series tx/G_MPa: ..." (no file,
    # no key, no reading): a column 0 throughout (its default noise 0) ...
    cols = {"eps_axial_pct": STRAIN, "q_kPa": Q, "G_MPa": np.zeros(40)}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE))
    assert "key 'tests[1].columns': column 'G_MPa' of tx.csv is 0 at every reading" in str(
        err.value
    ), err.value
    cfg = load_config(write(folder, BASE + "noise = {G_MPa = 5.0}\n"))  # (its noise given)
    assert cfg.tests[0].noise == {"G_MPa": 5.0}
    # ... and an axial strain that is not strictly monotone (a file indexed by another
    # column: the model is read at the data's strains)
    strain = STRAIN.copy()
    strain[5] = strain[4]
    cols = {"eps_axial_pct": strain, "q_kPa": Q, "G_MPa": 900 - strain, "p_kPa": 100 + Q / 3}
    text = refusal(folder, cols, {"p0_kpa": 100.0, "e0": 0.55, "abscissa": "p_kPa"})
    assert "key 'tests[1].data': tx.csv: the axial strain (eps_axial_pct) goes from" in text
    assert f"from {strain[4]:g} to {strain[5]:g} % at reading 6 of the file; it must" in text
    with pytest.raises(ConfigError, match="at reading 6 of the file within strain_range_pct"):
        load_config(write(folder, BASE + "strain_range_pct = [1.0, 20.0]\n"))
    cfg = load_config(write(folder, BASE + "strain_range_pct = [3.0, 20.0]\n"))  # (cut out)
    assert len(cfg.tests[0].data) == 34


def test_a_strain_range_that_keeps_too_few_rows_says_where_the_data_lie(folder):
    """'keeps 0 data rows; at least 2 are needed' (and '1 data rows') said neither the
    range nor where the data's strains lie; the message now gives both, the row kept and
    what is allowed."""
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE + "strain_range_pct = [10.0, 20.0]\n"))
    assert str(err.value).endswith(
        "key 'tests[1].strain_range_pct': value [10, 20] % keeps no data row of tx.csv, "
        "whose 20 axial strains lie at 0.1 to 8 %; at least 2 rows are needed: give a range "
        "[low, high] in % that holds 2 or more of the data's strains, or leave it out"
    ), err.value
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE + "strain_range_pct = [0.0, 0.3]\n"))
    assert "value [0, 0.3] % keeps 1 data row (at 0.1 %) of tx.csv, whose 20 axial" in str(
        err.value
    ), err.value
    assert (
        len(load_config(write(folder, BASE + "strain_range_pct = [0.0, 0.6]\n")).tests[0].data) == 2
    )


def test_a_column_with_readings_at_some_strains_is_judged_by_those(folder):
    """Readings not taken (NaN, empty fields) are left out of every check (with them the
    largest stress would be NaN, and a comparison with NaN false: a column in MPa would
    pass the unit check unseen); a compared column with no reading at all is refused,
    and the readings counted against the fitted parameters are those taken."""
    g = np.full(40, np.nan)
    g[::10] = 900.0 - STRAIN[::10]  # bender G at 4 strains
    q = Q.copy()
    q[1::2] = np.nan
    cfg = triaxial(folder, STRAIN, q, G_MPa=g)
    assert cfg.warnings == [] and np.isnan(cfg.tests[0].data.columns["G_MPa"]).sum() == 36
    with pytest.raises(ConfigError, match="tx.csv, column 'q_kPa'.*in kPa its largest value"):
        triaxial(folder, STRAIN, q / 1000)  # (q in MPa, with gaps)
    write_csv(
        folder / "tx.csv",
        LabTest(
            "tx", {"eps_axial_pct": STRAIN, "q_kPa": Q, "G_MPa": g}, {"p0_kpa": 100.0, "e0": 0.55}
        ),
    )
    load_config(write(folder, BASE))  # (G compared at its 4 readings)
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE + "strain_range_pct = [0.1, 5.0]\n"))
    # (the file has readings, outside the range: it said "every field is empty or NaN")
    text = str(err.value)
    where = f"its 4 readings lie at {STRAIN[0]:g} to {STRAIN[30]:g} % axial strain"
    assert "column 'G_MPa' of tx.csv has no reading within strain_range_pct = [0.1, 5] %: " in text
    assert where + "; widen strain_range_pct to take them" in text, text
    assert "empty or NaN" not in text, text
    g1 = np.where(STRAIN == STRAIN[30], g, np.nan)
    triaxial(folder, STRAIN, Q, G_MPa=g1)  # (one reading, outside [0.1, 5])
    with pytest.raises(ConfigError, match=rf"its one reading lies at {STRAIN[30]:g} % axial"):
        load_config(write(folder, BASE + "strain_range_pct = [0.1, 5.0]\n"))
    g[::10] = 0.0
    write_csv(
        folder / "tx.csv",
        LabTest(
            "tx", {"eps_axial_pct": STRAIN, "q_kPa": Q, "G_MPa": g}, {"p0_kpa": 100.0, "e0": 0.55}
        ),
    )
    with pytest.raises(ConfigError, match="column 'G_MPa' of tx.csv is 0 at every reading"):
        load_config(write(folder, BASE))
    # 3 fitted parameters need more than 3 readings: 4 of G alone, not 40
    text = BASE.replace('fit = ["fad0_n", "xi"]', 'fit = ["fad0_n", "xi", "beta"]')
    g[::10] = 900.0 - STRAIN[::10]
    g[10:] = np.nan  # (one G reading left)
    cols = {"eps_axial_pct": STRAIN[:3], "q_kPa": [np.nan, 10.0, np.nan], "G_MPa": g[:3]}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))
    with pytest.raises(ConfigError, match="3 fitted parameters but the tests give 2 reading"):
        load_config(write(folder, text))


CYCLIC = (
    'fit = ["k_p0"]\n[[tests]]\nscene = "cyclic-triaxial"\ndata = "tx.csv"\n'
    'columns = ["q_kPa", "eps_vol_pct"]\namplitude_pct = 0.04\ncycles = 1\n'
)


def put(folder, strain, q):
    """tx.csv of these readings (and eps_vol), p0 100 kPa."""
    cols = {"eps_axial_pct": strain, "q_kPa": q, "eps_vol_pct": 0.3 * np.asarray(strain)}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {"p0_kpa": 100.0, "e0": 0.55}))


def cyclic(folder, strain, q, extra=""):
    """A config of one strain-controlled cyclic test (amplitude 0.04 %) of these data."""
    put(folder, strain, q)
    return load_config(write(folder, CYCLIC + extra))


def test_a_cyclic_test_s_later_branch_is_refused_and_its_first_loading_loads(folder):
    """A cyclic test's reloading (cycle 1, its strain rising from -0.008 to 0.039 %) was
    loaded and compared with the model's first loading, which the objective reads (loss
    6.3e4 at the truth); a full record's message said 'keep a branch of one direction'.
    Data that are not the first loading are now refused at load: strains behind the
    start or q of the sign opposite to the loading, beyond 0.1 x the largest (10 x the
    default noise), an extension where the first quarter is a compression, strains
    beyond the first reversal. A first loading with noisy readings near 0 loads."""
    # the shape of mm.simulate's (fontainebleau, e0 0.6, 100 kPa, axisym-32): first
    # loading to 45.7 kPa at 0.04 %, unloading to -65.3 at -0.04 %, reloading to 101
    first = np.linspace(0.0, 0.04, 21)
    rng = np.random.default_rng(7)
    noisy_q = 45.7 * np.sqrt(first / 0.04) + rng.normal(0.0, 0.02 * 45.7, first.size)
    noisy_q[0] = -0.08 * 45.7  # (a load cell zeroed a little off, within 0.1 x)
    noisy = first + rng.normal(0.0, 0.02 * 0.04, first.size)
    noisy = np.sort(noisy) - 0.08 * 0.04 - noisy.min()  # (strictly rising, from -0.0032 %)
    assert np.all(np.diff(noisy) > 0) and noisy[0] == pytest.approx(-0.0032)
    assert cyclic(folder, noisy, noisy_q).tests[0].scene == "cyclic-triaxial"
    late = first[first >= 0.012]  # (a record begun late: not judged by its start)
    assert len(cyclic(folder, late, 45.7 * np.sqrt(late / 0.04)).tests[0].data) == 15
    reload = np.linspace(-0.04, 0.04, 41)
    q_re = -65.3 + (101.1 + 65.3) * ((reload + 0.04) / 0.08) ** 1.3
    audit = (reload >= -0.008) & (reload <= 0.039)
    for strain, q, said in (
        (reload, q_re, "the axial strain starts at -0.04 %, behind the test's start at 0"),
        (reload[audit], q_re[audit], "the axial strain starts at -0.008 %, behind the test"),
        (first, 45.7 * np.sqrt(first / 0.04) - 0.15 * 45.7, "q reads -6.855 kPa, of the"),
        (-first, -45.7 * np.sqrt(first / 0.04), "the axial strain falls, from 0 to -0.04 %, but"),
        (first * 1.5, 45.7 * np.sqrt(first / 0.04), "0.06 %, beyond the first reversal (from"),
    ):
        with pytest.raises(ConfigError) as err:
            cyclic(folder, strain, q)
        msg = str(err.value)
        assert "key 'tests[1].data': tx.csv: not the first loading of the cyclic test: " in msg
        assert said in msg, msg
        assert "(from 0 to mean_pct + amplitude_pct = 0.04 %)" in msg, msg
        assert "compared with the data along its first loading only (the first quarter" in msg
    with pytest.raises(ConfigError, match=r"no further, .*\(strain_range_pct = \[0, 0.04\], or"):
        cyclic(folder, first * 1.5, 45.7 * np.sqrt(first / 0.04))
    assert len(cyclic(folder, first * 1.5, first, "strain_range_pct = [0, 0.04]\n").tests[0].data)
    # the same first loading of a cyclic test starting in extension (mean -0.1 %)
    ext = cyclic(folder, -first * 1.5, -45.7 * np.sqrt(first / 0.04), "mean_pct = -0.1\n")
    assert ext.tests[0].scene_args["mean_pct"] == -0.1
    # under stress control the first quarter is a compression; a reloading is seen by q
    # (its strains, ratcheting, above 0)
    stress = 'control = "stress"\nq_amplitude_kpa = 40.0\n'
    text = CYCLIC.replace("amplitude_pct = 0.04\n", "")
    put(folder, first, 40.0 * np.sqrt(first / 0.04))
    assert load_config(write(folder, text + stress)).tests[0].scene_args["control"] == "stress"
    with pytest.raises(ConfigError, match="rises, from 0 to 0.04 %, but the first quarter cycle"):
        load_config(write(folder, CYCLIC + "mean_pct = -0.1\n"))  # (its first quarter: -0.06 %)
    put(folder, -first, -45.7 * np.sqrt(first / 0.04))
    with pytest.raises(ConfigError, match=r"falls, from 0 to -0.04 %, but .*\(from q = 0 to"):
        load_config(write(folder, text + stress))
    put(folder, 0.01 + first, np.linspace(-40.0, 40.0, 21))
    with pytest.raises(ConfigError, match=r"q reads -40 kPa.*\(from q = 0 to q_amplitude_kpa = 40"):
        load_config(write(folder, text + stress))
    # a full record: its message says what can be compared
    full = np.concatenate([first, 0.04 - first[1:] * 2, -0.04 + first[1:] * 2])
    meta = {"p0_kpa": 100.0, "e0": 0.55, "abscissa": "step"}
    cols = {"eps_axial_pct": full, "q_kPa": full * 1000, "step": np.arange(full.size)}
    write_csv(folder / "tx.csv", LabTest("tx", cols, meta))
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, CYCLIC.replace('"q_kPa", "eps_vol_pct"', '"q_kPa"')))
    msg = str(err.value)
    assert "goes from 0.04 to 0.036 % at reading 22 of the file; it must be strictly" in msg
    assert msg.endswith(
        "along its first loading only (the first quarter cycle, from the start to the "
        "first reversal); keep its readings (an edited file)"
    ), msg
    assert "keep a branch of one direction" not in msg


def test_p0_and_e0_given_against_other_values_in_the_data_are_said(folder):
    # tx.csv says p0 300 kPa and e0 0.55; a [[tests]] table copied from the 100 kPa test
    # ran at 100 kPa, the data's 300 said nowhere
    cfg = load_config(write(folder, BASE + "p0_kpa = 100.0\ne0 = 0.61\n"))
    assert cfg.tests[0].scene_args["p0_kpa"] == 100.0 and cfg.tests[0].e0 == 0.61
    p0, e0 = cfg.warnings
    assert "key 'tests[1].p0_kpa': value 100 is used, but tx.csv's meta p0_kpa = 300" in p0
    assert "key 'tests[1].e0': value 0.61 is used, but tx.csv's meta e0 = 0.55" in e0
    assert "leave e0 out here" in e0, e0
    # the data's own values, given again, or no meta to contradict: nothing said
    assert load_config(write(folder, BASE + "p0_kpa = 300.0\ne0 = 0.55\n")).warnings == []
    cols = {"eps_axial_pct": STRAIN, "q_kPa": 3 * Q, "G_MPa": 900 - STRAIN}
    write_csv(folder / "tx.csv", LabTest("tx", cols, {}))
    assert load_config(write(folder, BASE + "p0_kpa = 100.0\ne0 = 0.61\n")).warnings == []


def test_a_config_that_cannot_be_read_is_said_with_its_file(folder):
    path = folder / "cal.toml"
    path.write_bytes(b"\xff\xfe" + BASE.encode("utf-16-le"))  # (saved as UTF-16)
    with pytest.raises(ConfigError, match="cal.toml: not UTF-8 text"):
        load_config(path)
    with pytest.raises(ConfigError, match="cannot read the file"):
        load_config(folder)  # (a directory)
    path.write_bytes(b"\xef\xbb\xbf" + BASE.encode())  # UTF-8 with a BOM (Notepad's)
    assert load_config(path).fit == ["fad0_n", "xi"]


@pytest.mark.parametrize("scale", [1.0, 1000.0, 0.001])
def test_a_stress_controlled_cyclic_q_is_judged_against_its_amplitude(folder, scale):
    # q of a small amplitude (5 kPa at p0 = 100 kPa) in Pa reads 50 x p0 only, within the
    # p0 limits: against the amplitude the control holds it to, it reads 1000 x
    # (the first quarter cycle: later ones go back over its strains, at which the model
    # is read, and are refused)
    n = 41
    q = 5.0 * np.sin(np.linspace(0.0, 0.5 * np.pi, n)) * scale
    cols = {"eps_axial_pct": 0.01 * q / scale, "q_kPa": q, "step": np.arange(n, dtype=float)}
    meta = {"p0_kpa": 100.0, "e0": 0.55, "abscissa": "step"}
    write_csv(folder / "cyc.csv", LabTest("cyc", cols, meta))
    text = (
        'fit = ["phi_mu_deg"]\n[[tests]]\nscene = "cyclic-triaxial"\ndata = "cyc.csv"\n'
        'columns = ["q_kPa"]\ncontrol = "stress"\nq_amplitude_kpa = 5.0\n'
    )
    if scale > 1:
        with pytest.raises(ConfigError) as err:
            load_config(write(folder, text))
        msg = str(err.value)
        assert "key 'tests[1].data'" in msg and "cyc.csv, column 'q_kPa'" in msg, msg
        assert "1e+03 x q_amplitude_kpa = 5 kPa" in msg and "in Pa under a kPa" in msg, msg
        return
    cfg = load_config(write(folder, text))
    if scale == 1.0:
        assert cfg.warnings == []
    else:
        (line,) = cfg.warnings
        assert "0.001 x q_amplitude_kpa" in line and "in MPa under a kPa header" in line


def test_a_simple_shear_test_is_refused_at_load_naming_its_scene(folder):
    """Data are compared at their axial strain, which simple shear holds at 0: such a
    test loaded (with a 3D rule), compiled, and failed in its first evaluation saying
    "the simulation stops at 2.4e-15 %; raise axial_strain_pct", a key it does not take."""
    text = BASE.replace("drained-triaxial", "simple-shear") + '\n[options]\nrule = "gauss-8x16"\n'
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, text))
    msg = str(err.value)
    assert str(folder / "cal.toml") in msg and "key 'tests[1].scene'" in msg, msg
    assert "value 'simple-shear' is not allowed; the data are compared" in msg, msg
    assert "which simple shear holds at 0" in msg, msg
    assert load_config(write(folder, BASE + '\n[options]\nrule = "gauss-8x16"\n')).tests
    # a mixed path, and a misspelt scene: the list of scenes allowed offers neither simple
    # shear nor a mixed path, which are refused (session 27: it offered simple shear, and
    # 'mixed' was "not allowed" with simple shear among the allowed)
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE.replace("drained-triaxial", "mixed")))
    assert "value 'mixed' is not allowed; a mixed path is a table of segments" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE.replace("drained-triaxial", "triax")))
    msg = str(err.value)
    assert "value 'triax' is not allowed; allowed: drained-triaxial, undrained-triaxial" in msg
    assert "simple-shear" not in msg and "mixed" not in msg, msg


def test_an_unloading_branch_is_refused_before_any_compile(folder):
    """An oedometer's unloading branch (its axial strain falling over strains above 0,
    read with meta abscissa = sigma_axial_kPa) was taken by load_config and refused only
    by the first evaluation, after the compile ("a branch that goes back over strains
    reached before ... cannot be compared"); it is now refused at load, naming the file
    and the key. The loading branch of the same test loads."""
    strain = np.linspace(0.01, 1.0, 20)
    text = BASE.replace('["q_kPa", "G_MPa"]', '["sigma_axial_kPa"]').replace(
        "drained-triaxial", "oedometer"
    )
    text += "stress_end_kpa = 400.0\n"
    loading = {"eps_axial_pct": strain, "sigma_axial_kPa": 10.0 + 390.0 * strain}
    write_csv(folder / "tx.csv", LabTest("tx", loading, {"p0_kpa": 10.0, "e0": 0.55}))
    assert load_config(write(folder, text)).tests[0].scene == "oedometer"
    unloading = {"eps_axial_pct": 1.0 - 0.2 * strain, "sigma_axial_kPa": 400.0 - 390.0 * strain}
    meta = {"p0_kpa": 10.0, "e0": 0.55, "abscissa": "sigma_axial_kPa"}
    words = refusal(folder, unloading, meta, text)
    assert "key 'tests[1].data': tx.csv: the axial strain falls, from 0.998 to 0.8 %" in words
    assert "an unloading branch" in words and "give the loading branch" in words


def test_an_oedometer_dat_given_as_data_says_how_to_use_it(folder):
    """A .dat is read as a KFSDB drained test; a KFSDB oedometer file given there failed
    with 'unexpected header' alone. It now says how to use it (its loading branch as a
    CSV, scene oedometer); the round trip it names works. A .dat of another kind gets no
    such hint."""
    import shutil

    from calibrate.data import read_csv, read_kfsdb_oedometer

    oe = ROOT / "data" / "kfsdb" / "oedometer" / "OE3.dat"
    shutil.copy(oe, folder / "OE3.dat")
    text = BASE.replace('data = "tx.csv"', 'data = "OE3.dat"\np0_kpa = 10.0\ne0 = 0.8')
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, text))
    msg = str(err.value)
    assert "tests[1].data" in msg and "unexpected header" in msg
    assert "KFSDB oedometer test" in msg and "read_kfsdb_oedometer" in msg
    loading, _ = read_kfsdb_oedometer(folder / "OE3.dat")
    write_csv(folder / "oe.csv", loading)
    assert np.array_equal(read_csv(folder / "oe.csv").strain, loading.strain)
    (folder / "other.dat").write_text("a b\n[-] [-]\n1 2\n")
    with pytest.raises(ConfigError) as err:
        load_config(write(folder, BASE.replace('data = "tx.csv"', 'data = "other.dat"')))
    assert "unexpected header" in str(err.value) and "KFSDB oedometer" not in str(err.value)
