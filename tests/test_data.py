"""Tests of calibrate.data: validation, CSV round trip, bundled KFSDB data."""

import ast
import hashlib
from pathlib import Path

import numpy as np
import pytest

from calibrate import data as data_mod
from calibrate.data import (
    COLUMNS,
    DataError,
    LabTest,
    kfsdb_dir,
    load_kfsdb_drained,
    read_csv,
    read_kfsdb_drained,
    read_kfsdb_oedometer,
    read_kfsdb_programme,
    write_csv,
)

REPO = Path(__file__).resolve().parents[1]
LOOSE = ["TMD1", "TMD2", "TMD4", "TMD5"]
DENSE = ["TMD21", "TMD22", "TMD24", "TMD25"]

# sha256 of the bundled data files: they are copies of the originals, never edited.
KFSDB_SHA256 = {
    "test_programme.csv": "a41b4335353e35cf13ce463e88ca61064e2e8fb9410b01d73c40b524be543917",
    "drained/TMD1.dat": "8482a78d39453de3ba49e6a403fa4d35a53b2ba1c9cd3438fc6b25d94a6ca8a6",
    "drained/TMD2.dat": "075e85649117a1961972fc67f8cff08b66298e04022d4bac30b6e25ca234cc77",
    "drained/TMD21.dat": "665ae5b52996067ee7ba639b723eaafc053879fb72c87ba3fc225d04f980a46d",
    "drained/TMD22.dat": "b125876095588b5d07deeede0082cac4abafb864d615dc83b76704be4b6c1b21",
    "drained/TMD24.dat": "ca31d4413323c0fab3cb43ae8e4fe255faaab048ccebe40e519e0a825a0000a8",
    "drained/TMD25.dat": "5685e7fa5b323238e2d9a56678e9e14d59eb178ef2ce964d92128b6050a0d0e2",
    "drained/TMD4.dat": "35f1cc6a6fd0df0a5c9bfe09541462775d3594d291884aa42a106c4f9ecac219",
    "drained/TMD5.dat": "0c4d5fa5005a344dcd437f713f4ad2e3c4cef374ee6424635b6c55f04fd5de82",
    "oedometer/OE1.dat": "7e95472f9d4bcfc659d78e7e1441566f10ff7a667e630e41a56ff5d7195d0f66",
    "oedometer/OE2.dat": "3c7860e12983e8d242fbf0adb48a31d218c50a8e7af94d7ebd069b28bcc94959",
    "oedometer/OE3.dat": "c357131e3f292d5083921c7734b39dd5a89f76b580586e77b856324aa661de2f",
    "oedometer/OE4.dat": "d603a6df188a0b554df7dc2ae2d51c4647777741b7302884bd9c5545da4212e9",
    "oedometer/OE5.dat": "993c7b5332bcebfc2863f09c874b6e4f6c5aeb80c9fd97821167a3854f378974",
    "oedometer/OE6.dat": "42f2150343143e919399e15fd3b75cde2aaa40e35680162f93b614492c2197d8",
    "oedometer/OE7.dat": "ea94602969648031eeeca471ebe5f8bc431d4ecb9db7b4ebb582f6df855e7859",
    "oedometer/OE8.dat": "b15311c0152b2f29f598255cafcbe7c1b8b9f4d00399beb4244ee7b5b5de1167",
    "oedometer/OE9.dat": "b47ee91f81310180c01e1256ad1cbb857d21c9267f6a607f8052d3de632b41f0",
    "oedometer/OE10.dat": "8e1b10f9a9e0412e988b73314914eac27a14feaa89a202180de9e7caa0257312",
    "oedometer/OE11.dat": "c4d0703dcfbfd67d157b82016a09f8726edb08ef133a56a898b2bfa729bc81c2",
    "oedometer/OE12.dat": "5c704e5c1f5c60ec264ac0013308513484bf35606cae58d94c087760e63083f2",
}


def write(tmp_path: Path, text: str, name: str = "t.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def make_test(**meta) -> LabTest:
    eps = np.linspace(0.0, 5.0, 11)
    cols = {
        "eps_axial_pct": eps,
        "q_kPa": 100.0 * np.tanh(eps) + 1.0 / 3.0,
        "eps_vol_pct": 0.1 * eps - 0.01 * eps**2,
        "void_ratio": 0.8 - 0.001 * eps,
    }
    return LabTest("synthetic", cols, meta)


# ---------------------------------------------------------------- LabTest


def test_labtest_properties_and_subset():
    t = make_test(e0=0.8)
    assert len(t) == 11
    assert t.strain is t.columns["eps_axial_pct"]
    assert t.quantities == ("q_kPa", "eps_vol_pct", "void_ratio")
    assert t.abscissa == "eps_axial_pct"
    s = t.subset(["q_kPa"])
    assert list(s.columns) == ["eps_axial_pct", "q_kPa"]
    assert s.meta == {"e0": 0.8} and s.meta is not t.meta
    with pytest.raises(DataError, match="no column 'p_kPa'"):
        t.subset(["p_kPa"])


def test_labtest_arrays_are_float64_copies_and_read_only():
    eps = [0, 1, 2]
    t = LabTest("x", {"eps_axial_pct": eps, "q_kPa": np.array([1, 2, 3])})
    assert all(v.dtype == np.float64 and v.ndim == 1 for v in t.columns.values())
    with pytest.raises(ValueError):
        t.columns["q_kPa"][0] = 5.0


@pytest.mark.parametrize(
    ("cols", "meta", "match"),
    [
        ({"q_kPa": [1.0]}, {}, "missing column 'eps_axial_pct'"),
        ({"eps_axial_pct": [0.0, 1.0], "q_kPa": [1.0]}, {}, "column 'q_kPa' has shape"),
        ({"eps_axial_pct": [0.0, 1.0], "q": [1.0, 2.0]}, {}, "missing unit: use 'q_kPa'"),
        ({"eps_axial_pct": [0.0, 0.0]}, {}, "row index 1.*strictly increasing"),
        ({"eps_axial_pct": [0.0, 1.0], "p_kPa": [1.0, np.inf]}, {}, "row index 1.*'p_kPa'"),
        ({"eps_axial_pct": []}, {}, "no rows"),
        ({"eps_axial_pct": [0.0]}, {"abscissa": "p_kPa"}, "'abscissa' = 'p_kPa' is not a"),
    ],
)
def test_labtest_validation(cols, meta, match):
    with pytest.raises(DataError, match=match):
        LabTest("bad", cols, meta)


def test_labtest_abscissa_may_decrease_but_strain_may_not():
    cols = {"eps_axial_pct": [3.0, 2.9, 2.5], "sigma_axial_kPa": [400.0, 200.0, 0.0]}
    t = LabTest("unload", cols, {"abscissa": "sigma_axial_kPa"})
    assert t.abscissa == "sigma_axial_kPa"
    with pytest.raises(DataError, match="strictly increasing"):
        LabTest("unload", cols)
    cols["sigma_axial_kPa"] = [400.0, 200.0, 200.0]
    with pytest.raises(DataError, match="row index 2.*strictly decreasing"):
        LabTest("unload", cols, {"abscissa": "sigma_axial_kPa"})


# ---------------------------------------------------------------- read_csv

GOOD = "# e0 = 0.8\n# source = lab X\neps_axial_pct,q_kPa\n0,1\n0.5,20\n1.0,30\n"


def test_read_csv_good_with_meta(tmp_path):
    t = read_csv(write(tmp_path, GOOD))
    assert t.name == "t"
    assert t.meta == {"e0": 0.8, "source": "lab X"}
    np.testing.assert_array_equal(t.columns["q_kPa"], [1.0, 20.0, 30.0])
    assert read_csv(write(tmp_path, GOOD), name="other").name == "other"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty file"),
        ("# only a comment\n\n", "empty file"),
        ("eps_axial_pct,q_kPa\n", "no data rows"),
        ("eps_axial_pct,tau_kPa\n0,1\n", "unknown column 'tau_kPa'.*allowed columns: eps_axial"),
        ("eps_axial_pct,q\n0,1\n", "column 'q' \\(missing unit: use 'q_kPa', unit kPa\\)"),
        ("eps_axial_pct,q_kpa\n0,1\n", "'q_kpa' \\(wrong case: use 'q_kPa'\\)"),
        ("eps_axial_pct,q_MPa\n0,1\n", "'q_MPa' \\(wrong unit: use 'q_kPa'"),
        ("eps_axial,q_kPa\n0,1\n", "'eps_axial' \\(missing unit: use 'eps_axial_pct'"),
        ("eps_axial_pct,q_kPa,q_kPa\n0,1,1\n", "line 1: duplicated column 'q_kPa'"),
        ("q_kPa,p_kPa\n1,2\n", "line 1: missing column 'eps_axial_pct'"),
        ("eps_axial_pct,q_kPa\n0,1\n0.1,abc\n", "line 3, column 'q_kPa': 'abc' is not a number"),
        ("eps_axial_pct,q_kPa\n,1\n", "line 2, column 'eps_axial_pct': an empty field.*every row"),
        (
            "eps_axial_pct,q_kPa\n0,1\nnan,3\n",
            "line 3 \\(data row 2\\), column 'eps_axial_pct'.*nan",
        ),
        ("eps_axial_pct,q_kPa\n0,1\n0.1,abc\n0.2,\n", "line 3, column 'q_kPa': 'abc' is not"),
        (
            "# abscissa = q_kPa\neps_axial_pct,q_kPa\n0,1\n0.1,\n",
            "line 4, column 'q_kPa': an empty field.*the abscissa",
        ),
        ("eps_axial_pct,q_kPa\n0,1\n0.1,-inf\n", "line 3 \\(data row 2\\), column 'q_kPa'.*inf"),
        ("eps_axial_pct,q_kPa\n0,1\n0.2,2\n0.1,3\n", "line 4 \\(data row 3\\).*0.1 follows 0.2"),
        ("eps_axial_pct,q_kPa\n0,1\n0.2,2\n0.2,3\n", "line 4 .*strictly increasing"),
        ("eps_axial_pct,q_kPa\n0,1\n0.2,2,5\n", "line 3: ragged row with 3 values"),
        ("eps_axial_pct,q_kPa\n0,1\n0.2\n", "line 3: ragged row with 1 value; the header"),
        ("eps_axial_pct\n0\n0.2,1\n", "2 values; the header has 1 column \\(eps_axial_pct\\)"),
        ("# a = 1\n# a = 2\neps_axial_pct\n0\n", "line 2: meta key 'a' already given on line 1"),
    ],
)
def test_read_csv_validation(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(DataError, match=match) as info:
        read_csv(path)
    assert str(path) in str(info.value)


def test_a_reading_not_taken_is_an_empty_field(tmp_path):
    """Bender G read at a few strains of a stress-strain curve: an empty field was
    refused ("not a number"); it is now a reading not taken, NaN in the column, and
    readings() gives the rows that have one. write_csv writes it back as an empty field,
    so the file round-trips."""
    path = tmp_path / "tx.csv"
    path.write_text(
        "eps_axial_pct,q_kPa,G_MPa\n0.1,50,900\n0.2,80,\n0.3,95,nan\n0.4,100,700\n0.5,,\n"
    )
    t = read_csv(path)
    assert np.isnan(t.columns["G_MPa"][[1, 2, 4]]).all() and np.isnan(t.columns["q_kPa"][4])
    strain, g = t.readings("G_MPa")
    np.testing.assert_array_equal(strain, [0.1, 0.4])
    np.testing.assert_array_equal(g, [900.0, 700.0])
    np.testing.assert_array_equal(t.readings("q_kPa")[1], [50.0, 80.0, 95.0, 100.0])
    np.testing.assert_array_equal(t.readings("eps_axial_pct")[0], t.strain)
    with pytest.raises(DataError, match="no column 'u_kPa'"):
        t.readings("u_kPa")
    write_csv(tmp_path / "back.csv", t)
    assert (tmp_path / "back.csv").read_text().splitlines()[3] == "0.3,95.0,"
    back = read_csv(tmp_path / "back.csv")
    for name in t.columns:
        np.testing.assert_array_equal(back.columns[name], t.columns[name])
    # (in a LabTest too: NaN but in the strain and the abscissa, never inf)
    LabTest("gaps", {"eps_axial_pct": [0.0, 1.0], "p_kPa": [np.nan, 2.0]})
    with pytest.raises(DataError, match="row index 1, column 'eps_axial_pct'.*no NaN"):
        LabTest("gaps", {"eps_axial_pct": [0.0, np.nan]})
    with pytest.raises(DataError, match="row index 0, column 'p_kPa'.*NaN .* where no reading"):
        LabTest("gaps", {"eps_axial_pct": [0.0, 1.0], "p_kPa": [np.inf, 2.0]})


def test_read_csv_missing_and_unreadable(tmp_path):
    with pytest.raises(DataError, match="nope.csv: file not found"):
        read_csv(tmp_path / "nope.csv")
    with pytest.raises(DataError, match="cannot read file"):
        read_csv(tmp_path)  # a directory
    bad = tmp_path / "latin1.csv"
    bad.write_bytes(b"eps_axial_pct,q_kPa\n0,\xff\n")
    with pytest.raises(DataError, match="cannot read file"):
        read_csv(bad)


def test_read_csv_tolerates_crlf_bom_blank_lines_and_plain_comments(tmp_path):
    path = tmp_path / "w.csv"
    path.write_bytes(b"\xef\xbb\xbf# a note\r\neps_axial_pct , q_kPa\r\n\r\n0,1\r\n1,2\r\n")
    t = read_csv(path)
    assert t.meta == {}
    np.testing.assert_array_equal(t.strain, [0.0, 1.0])


# ---------------------------------------------------------------- write_csv


def test_write_read_round_trip_exact(tmp_path):
    t = make_test(e0=0.8123456789012345, source="synthetic, unit test", n=3)
    path = tmp_path / "rt.csv"
    write_csv(path, t)
    back = read_csv(path)
    assert back.name == "rt"
    assert list(back.columns) == list(t.columns)
    for k, v in t.columns.items():
        np.testing.assert_array_equal(back.columns[k], v)  # exact, not approximate
    assert back.meta == {"e0": 0.8123456789012345, "source": "synthetic, unit test", "n": 3.0}
    assert [p.name for p in tmp_path.iterdir()] == ["rt.csv"]


def test_round_trip_decreasing_abscissa(tmp_path):
    cols = {"sigma_axial_kPa": [400.0, 100.0, 0.0], "eps_axial_pct": [3.0, 2.8, 2.5]}
    t = LabTest("u", cols, {"abscissa": "sigma_axial_kPa", "branch": "unloading"})
    write_csv(tmp_path / "u.csv", t)
    back = read_csv(tmp_path / "u.csv")
    assert back.abscissa == "sigma_axial_kPa"
    np.testing.assert_array_equal(back.columns["sigma_axial_kPa"], cols["sigma_axial_kPa"])


def test_write_csv_missing_directory_creates_nothing(tmp_path):
    target = tmp_path / "missing" / "out.csv"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_csv(target, make_test())
    assert list(tmp_path.iterdir()) == []


def test_write_csv_failure_leaves_old_file_and_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "out.csv"
    target.write_text("old content\n")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(data_mod.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_csv(target, make_test())
    assert target.read_text() == "old content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_write_csv_failure_creates_no_file(tmp_path, monkeypatch):
    def broken_fsync(fd):
        raise OSError("io")

    monkeypatch.setattr(data_mod.os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="io"):
        write_csv(tmp_path / "new.csv", make_test())
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("meta", "match"),
    [({"note": "two\nlines"}, "without line breaks"), ({"bad key": 1}, "meta key 'bad key'")],
)
def test_write_csv_rejects_unwritable_meta(tmp_path, meta, match):
    with pytest.raises(DataError, match=match):
        write_csv(tmp_path / "m.csv", make_test(**meta))
    assert list(tmp_path.iterdir()) == []


def test_read_csv_reads_what_micromech_simulate_writes(tmp_path):
    # every column of an axisymmetric scene's CSV (observables.CSV_COLUMNS, then step),
    # with the comment lines simulate writes: a simulated test is usable as data
    from micromech.observables import CSV_COLUMNS, Result

    names = [name for name, _ in CSV_COLUMNS.values()]
    cols = {name: np.array([0.0, 0.25, 0.5, 1.0]) for name in names}
    cols["step"] = np.arange(4.0)
    meta = {"e0": 0.57, "steps": 3, "sigma0_kpa": "200, 200"}
    path = tmp_path / "sim.csv"
    Result("drained-triaxial", cols, 0, "completed", None, {"k_n0": 2.7e4}, meta).to_csv(path)
    back = read_csv(path)
    assert list(back.columns) == [*names, "step"]
    assert back.meta["e0"] == 0.57
    np.testing.assert_array_equal(back.columns["phi_mob_deg"], cols["phi_mob_deg"])


# ---------------------------------------------------------------- bundled KFSDB


def test_columns_registry():
    assert list(COLUMNS)[:8] == [
        "eps_axial_pct",
        "eps_vol_pct",
        "q_kPa",
        "p_kPa",
        "u_kPa",
        "void_ratio",
        "G_MPa",
        "bond_ratio",
    ]
    assert {k for k, u in COLUMNS.items() if u == "-"} == {
        "void_ratio",
        "bond_ratio",
        "stress_ratio",
        "step",
    }


def test_bundled_data_in_repo_and_unchanged():
    root = kfsdb_dir()
    assert root == REPO / "data" / "kfsdb"
    files = {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        # the lab records; README.md and the project's calibrate.toml live beside them
        if p.is_file() and p.suffix in (".dat", ".csv")
    }
    assert files == set(KFSDB_SHA256)
    for rel, digest in KFSDB_SHA256.items():
        assert hashlib.sha256((root / rel).read_bytes()).hexdigest() == digest, rel
    readme = (root / "README.md").read_text()
    assert "Wichtmann, T. & Triantafyllidis, T. (2016)" in readme
    assert "## Use in micromech" in readme


def test_module_is_pure_numpy():
    tree = ast.parse(Path(data_mod.__file__).read_text())
    imported = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    imported |= {
        n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
    }
    assert "numpy" in imported and "jax" not in imported
    assert "/work/shared" not in Path(data_mod.__file__).read_text()


def test_programme():
    prog = read_kfsdb_programme()
    assert [e["test_id"] for e in prog] == LOOSE + DENSE
    tmd21 = prog[4]
    assert tmd21 == {
        "test_id": "TMD21",
        "sigma_r0_kPa": 48.9,
        "sigma_v0_kPa": 50.6,
        "e_0": 0.7328,
        "Dr_0_pct": 85.2,
    }


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("test_id,sigma_r0_kPa\nA,1\n", "missing field\\(s\\) sigma_v0_kPa, e_0, Dr_0_pct"),
        ("test_id,sigma_r0_kPa,sigma_v0_kPa,e_0,Dr_0_pct\nA,1,2,x,4\n", "line 2, column 'e_0'"),
        ("test_id,sigma_r0_kPa,sigma_v0_kPa,e_0,Dr_0_pct\nA,1,2,3,4\nA,1,2,3,4\n", "repeats"),
        ("# nothing\n", "no programme rows"),
        (
            "test_id,sigma_r0_kPa,sigma_v0_kPa,e_0,Dr_0_pct\nA\n",
            "line 2: ragged row with 1 value; the header has 5 fields",
        ),
    ],
)
def test_programme_validation(tmp_path, text, match):
    with pytest.raises(DataError, match=match):
        read_kfsdb_programme(write(tmp_path, text, "prog.csv"))


def test_drained_tests_load():
    tests = load_kfsdb_drained()
    assert list(tests) == LOOSE + DENSE
    expected = [
        "eps_axial_pct",
        "eps_vol_pct",
        "eps_radial_pct",
        "eps_q_pct",
        "void_ratio",
        "q_kPa",
        "p_kPa",
        "stress_ratio",
    ]
    for tid, t in tests.items():
        assert t.name == tid and list(t.columns) == expected
        assert len(t) > 390
        assert np.all(np.diff(t.strain) > 0)
        assert t.strain[0] == 0.0
        assert t.meta["source"].startswith("Wichtmann")
        # e0 of the programme is the first void ratio of the record
        assert abs(t.meta["e0"] - t.columns["void_ratio"][0]) < 1e-3, tid
        # p0 is the confining stress; the first recorded p is within 2 % of it
        assert t.columns["p_kPa"][0] == pytest.approx(t.meta["p0_kpa"], rel=0.02), tid
        assert t.meta["sigma_v0_kpa"] == pytest.approx(t.meta["p0_kpa"], rel=0.05)
        # internal consistency of the record: e = e0 - (1 + e0) eps_v, eta = q/p
        e0 = t.columns["void_ratio"][0]
        e = e0 - (1.0 + e0) * t.columns["eps_vol_pct"] / 100.0
        np.testing.assert_allclose(t.columns["void_ratio"], e, atol=1e-8)
        np.testing.assert_allclose(
            t.columns["eps_vol_pct"], t.strain + 2.0 * t.columns["eps_radial_pct"], atol=1e-7
        )
        eta = t.columns["q_kPa"] / t.columns["p_kPa"]
        np.testing.assert_allclose(t.columns["stress_ratio"], eta, atol=6e-3)


def test_dense_dilate_loose_contract():
    tests = load_kfsdb_drained()
    for tid in DENSE:
        t = tests[tid]
        assert t.meta["e0"] < 0.75
        assert t.columns["eps_vol_pct"][-1] < -8.0, tid  # strong dilation
        assert t.columns["void_ratio"][-1] > t.meta["e0"], tid
    for tid in LOOSE:
        t = tests[tid]
        assert t.meta["e0"] > 0.95
        epsv = t.columns["eps_vol_pct"]
        assert epsv[-1] > 0.0, tid  # net contraction at the end
        assert epsv.min() >= 0.0, tid  # never dilates past the start
        assert t.columns["void_ratio"][-1] < t.meta["e0"], tid


def test_drained_peak_stress_grows_with_confinement():
    tests = load_kfsdb_drained()
    for group in (LOOSE, DENSE):
        q_max = [tests[tid].columns["q_kPa"].max() for tid in group]
        assert q_max == sorted(q_max)
    # the dense sample is stronger at the same confinement
    for loose, dense in zip(LOOSE, DENSE, strict=True):
        assert tests[dense].columns["q_kPa"].max() > tests[loose].columns["q_kPa"].max()


def test_drained_cleaning_of_tmd1():
    path = kfsdb_dir() / "drained" / "TMD1.dat"
    clean = read_kfsdb_drained(path)
    assert clean.meta["rows_dropped"] == 1
    assert len(clean) == 420  # 421 rows in the file
    with pytest.raises(DataError, match="TMD1.dat: line 31 \\(data row 28\\), column 'eps1'"):
        read_kfsdb_drained(path, clean=False)
    others = load_kfsdb_drained(["TMD2", "TMD21"], clean=False)
    assert all(t.meta["rows_dropped"] == 0 for t in others.values())


def test_drained_cleaning_drops_reversals(tmp_path):
    src = (kfsdb_dir() / "drained" / "TMD2.dat").read_text().splitlines()
    rows = src[3:8]
    # strain 0, .0079, .0608, .1042, .1518 -> insert a reversal and a repeat
    lines = src[:3] + rows[:3] + [rows[1], rows[2]] + rows[3:]
    (tmp_path / "drained").mkdir()
    path = tmp_path / "drained" / "TMD2.dat"
    path.write_text("\n".join(lines) + "\n")
    prog = kfsdb_dir() / "test_programme.csv"
    t = read_kfsdb_drained(path, programme=prog)
    assert t.meta["rows_dropped"] == 2 and len(t) == 5
    with pytest.raises(DataError, match="line 7 \\(data row 4\\), column 'eps1'"):
        read_kfsdb_drained(path, programme=prog, clean=False)
    with pytest.raises(DataError, match="test_programme.csv: file not found"):
        read_kfsdb_drained(path)  # no programme next to the copy


def test_drained_malformed(tmp_path):
    src = (kfsdb_dir() / "drained" / "TMD1.dat").read_text().splitlines()
    (tmp_path / "drained").mkdir()
    prog = kfsdb_dir() / "test_programme.csv"
    path = tmp_path / "drained" / "TMD1.dat"
    path.write_text("\n".join(src[:5] + ["0.1 0.1 0.1 0.1 x 1 1 1"]))
    with pytest.raises(DataError, match="line 6, column 'Void ratio': 'x' is not a number"):
        read_kfsdb_drained(path, programme=prog)
    path.write_text("\n".join(src[:5] + ["0.1 0.1 0.1"]))
    with pytest.raises(DataError, match="line 6: ragged row with 3 values"):
        read_kfsdb_drained(path, programme=prog)
    path.write_text("\n".join(src[:5] + ["0.1"]))
    with pytest.raises(DataError, match="line 6: ragged row with 1 value; 8 are required"):
        read_kfsdb_drained(path, programme=prog)
    path.write_text("\n".join(src[:5] + ["0.1 0.1 0.1 0.1 0.9 nan 1 1"]))
    with pytest.raises(DataError, match="line 6 \\(data row 3\\), column 'q'"):
        read_kfsdb_drained(path, programme=prog)
    path.write_text("\n".join(["sigma1 eps1 e", "[kPa] [%] [-]"] + src[3:]))
    with pytest.raises(DataError, match="unexpected header"):
        read_kfsdb_drained(path, programme=prog)
    other = tmp_path / "drained" / "TMD3.dat"
    other.write_text("\n".join(src))
    with pytest.raises(DataError, match="no entry for test_id 'TMD3'"):
        read_kfsdb_drained(other, programme=prog)
    with pytest.raises(DataError, match="unknown test_id 'TMD3'"):
        load_kfsdb_drained(["TMD3"])


def test_load_drained_refuses_a_string_and_repeats():
    # a string is iterable: "TMD1" was read as the ids 'T', 'M', 'D', '1' and refused
    # as "unknown test_id 'T'", naming neither the argument nor its value
    with pytest.raises(DataError, match=r"test_ids = 'TMD1' is not allowed; .*such as \['TMD1'\]"):
        load_kfsdb_drained("TMD1")
    with pytest.raises(DataError, match="test_ids = 5 is not allowed"):
        load_kfsdb_drained(5)  # (was a TypeError: 'int' object is not iterable)
    # a repeated id was loaded once, silently: the dict returned one test for two asked
    with pytest.raises(DataError, match="'TMD1' is requested twice \\(positions 1 and 3\\)"):
        load_kfsdb_drained(["TMD1", "TMD2", "TMD1"])
    assert list(load_kfsdb_drained(("TMD21", "TMD1"))) == ["TMD21", "TMD1"]


@pytest.mark.parametrize("n", range(1, 13))
def test_oedometer_branches(n):
    loading, unloading = read_kfsdb_oedometer(kfsdb_dir() / "oedometer" / f"OE{n}.dat")
    sig_l = loading.columns["sigma_axial_kPa"]
    assert loading.meta["branch"] == "loading" and loading.abscissa == "eps_axial_pct"
    assert sig_l.max() == pytest.approx(400.0, rel=0.05)  # 407.089 kPa
    assert sig_l[0] == 0.0 and np.all(np.diff(sig_l) > 0)
    assert np.all(np.diff(loading.strain) > 0)
    assert np.all(np.diff(loading.columns["void_ratio"]) < 0)
    assert 0.72 <= loading.meta["e0"] <= 1.04

    assert unloading is not None and unloading.meta["branch"] == "unloading"
    assert unloading.abscissa == "sigma_axial_kPa"
    sig_u = unloading.columns["sigma_axial_kPa"]
    assert sig_u[0] == sig_l[-1] and sig_u[-1] == 0.0 and np.all(np.diff(sig_u) < 0)
    assert len(loading) == len(unloading) == 28
    assert unloading.meta["rows_not_returned"] == 28  # reloading
    eps_u = unloading.strain
    assert eps_u[0] <= loading.strain[-1]
    assert np.all(np.diff(eps_u) <= 0)  # rebound on unloading
    if n == 4:  # known glitch in the last unloading row (line 59 of OE4.dat)
        assert eps_u[-1] == -2.052 and unloading.columns["void_ratio"][-1] > loading.meta["e0"]
        eps_u = eps_u[:-1]
    assert 0.0 < eps_u[-1] < loading.strain[-1]  # mostly plastic: strain remains
    assert eps_u[-1] > 0.5 * loading.strain[-1]


def test_oedometer_creep_at_the_peak_stress_is_loading(tmp_path):
    # readings held at the largest load with the strain still growing (creep) were
    # neither loading nor unloading, and counted nowhere: the loading ended at the first
    # peak row (3.834 %), the unloading began at the last (3.880 %)
    src = (kfsdb_dir() / "oedometer" / "OE1.dat").read_text().splitlines()
    assert src[30].split() == src[31].split() == ["407.089", "3.834", "0.96041"]
    creep = ["407.089\t3.860\t0.95988", "407.089\t3.880\t0.95947"]
    lines = src[:31] + creep + ["407.089\t3.880\t0.95947"] + src[32:]
    loading, unloading = read_kfsdb_oedometer(write(tmp_path, "\n".join(lines), "OEc.dat"))
    assert len(loading) == 30 and list(loading.strain[-3:]) == [3.834, 3.86, 3.88]
    assert list(loading.columns["sigma_axial_kPa"][-3:]) == [407.089] * 3
    assert unloading.strain[0] == 3.88 and len(unloading) == 28
    assert unloading.meta["rows_not_returned"] == 28
    # the KFSDB files' repeat of the turning point (no strain growth) is unchanged
    loading, unloading = read_kfsdb_oedometer(kfsdb_dir() / "oedometer" / "OE1.dat")
    assert len(loading) == len(unloading) == 28 and loading.strain[-1] == 3.834


def test_oedometer_loading_only_and_bad_branch(tmp_path):
    src = (kfsdb_dir() / "oedometer" / "OE1.dat").read_text().splitlines()
    path = write(tmp_path, "\n".join(src[:31]), "OEx.dat")  # loading rows only
    loading, unloading = read_kfsdb_oedometer(path)
    assert unloading is None and len(loading) == 28
    bad = src[:6] + [src[5]] + src[6:31]  # repeated row in loading
    path = write(tmp_path, "\n".join(bad), "OEy.dat")
    with pytest.raises(DataError, match="loading branch\\): line 7 \\(data row 4\\)"):
        read_kfsdb_oedometer(path)
