"""The paper's qualitative results (MODEL.md section 9) on the quick programme.

One quick run of ``reproduce_paper`` (module fixture) feeds every test; each test reads
the numbers it judges from the returned summary or from the CSV files the run wrote.
"""

import json
import os

import numpy as np
import pytest

import micromech as mm
from micromech import paper, scenes

P = paper.PRESSURES_KPA


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    lines = []
    summary = paper.reproduce_paper(str(out), quick=True, progress=lines.append)
    return out, summary, lines


def load_csv(out, name):
    with open(os.path.join(out, "tests", f"{name}.csv")) as fh:
        rows = [ln for ln in fh.read().splitlines() if not ln.startswith("#")]
    names = rows[0].split(",")
    data = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    return {k: data[:, i] for i, k in enumerate(names)}


def peak_q(summary, group, p):
    return summary["tests"][f"{group}-p{p:.0f}"]["peak"]["q_kPa"]


def test_outputs_written(run):
    out, summary, lines = run
    tests = paper.programme()
    assert len([ln for ln in lines if ln.startswith("[")]) == len(tests)
    with open(os.path.join(out, "summary.json")) as fh:
        on_disk = json.load(fh)
    for m, env in summary["envelopes"].items():
        assert on_disk["envelopes"][m]["c_kPa"] == pytest.approx(env["c_kPa"], rel=1e-12)
    for name in summary["figures"]:
        with open(os.path.join(out, name), "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert {t["name"] for t in tests} == set(summary["tests"])
    assert all(t["status"] == 0 for t in summary["tests"].values())
    # the parameters as given, not their round trip through radians (29.000000000000004)
    sand = on_disk["settings"]["sand"]
    assert sand["phi_0_deg"] == 29.0 and sand["phi_mu_deg"] == 33.0
    for params in [sand, *on_disk["settings"]["grouts"].values()]:
        assert all(v == float(f"{v:.12g}") for v in params.values())
    assert sand == pytest.approx(mm.to_public(mm.material()), rel=1e-12)
    # the names checked before a run (paper.check_targets) are those it writes
    assert summary["figures"] == list(paper.FIGURES)
    written = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert written == sorted(paper.output_names())


def strict_loads(text):
    """json.loads that refuses NaN and Infinity, as a strict parser (jq, JavaScript) does."""

    def refuse(name):
        raise ValueError(f"{name} is no JSON")

    return json.loads(text, parse_constant=refuse)


def test_the_summary_is_strict_json_with_the_reason_beside_a_null(run, tmp_path):
    # a damage onset never reached is NaN in the summary (analysis.damage_onset); the file
    # wrote NaN, no JSON: a strict reader refused the whole file
    _, summary, _ = run
    assert strict_loads((run[0] / "summary.json").read_text())  # (this run has no NaN)
    nan = json.loads(json.dumps(summary))  # a deep copy
    nan["tests"]["intra-j-0.175-p100"]["G_onset_pct"] = float("nan")
    nan["damage_onset"]["intra-j-0.175-p100"]["G_onset_pct"] = float("nan")
    nan["cement_content"]["envelope_r2"][2] = float("nan")
    nan["envelopes"]["clean"]["r2"] = float("inf")
    paper._write_json(tmp_path / "summary.json", nan)
    doc = strict_loads((tmp_path / "summary.json").read_text())
    t = doc["tests"]["intra-j-0.175-p100"]
    assert t["G_onset_pct"] is None
    assert "G did not fall below" in t["G_onset_pct_reason"]
    assert doc["damage_onset"]["intra-j-0.175-p100"]["G_onset_pct"] is None
    assert doc["cement_content"]["envelope_r2"][2] is None
    assert doc["cement_content"]["envelope_r2"][1] == nan["cement_content"]["envelope_r2"][1]
    assert "undefined" in doc["cement_content"]["envelope_r2_reason"]
    assert doc["envelopes"]["clean"]["r2"] is None
    assert doc["envelopes"]["clean"]["c_kPa"] == summary["envelopes"]["clean"]["c_kPa"]

    def keys(x, at=""):  # every key path of a document
        if isinstance(x, dict):
            return {p for k, v in x.items() for p in {f"{at}/{k}"} | keys(v, f"{at}/{k}")}
        if isinstance(x, list):
            return {p for i, v in enumerate(x) for p in keys(v, f"{at}/{i}")}
        return set()

    added = keys(doc) - keys(nan)  # every key kept, and only the reasons added
    assert keys(nan) <= keys(doc) and all(p.endswith("_reason") for p in added)
    assert len(added) == 4


def test_a_run_that_fails_leaves_the_earlier_results_as_they_were(run, tmp_path, monkeypatch):
    # the files were written one by one into --out: a run that failed at a figure (or was
    # interrupted) left this run's CSVs beside the earlier run's figures and summary.json,
    # which then described other results than the CSVs beside it
    out = tmp_path / "paper"
    names = sorted(str(p.relative_to(run[0])) for p in run[0].rglob("*") if p.is_file())
    assert len(names) == len(paper.programme()) + 9 + 1
    for name in names:  # an earlier run's files, each telling which it is
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(f"earlier {name}")

    def left():
        assert sorted(os.listdir(out)) == sorted(os.listdir(run[0]))  # (no folder left)
        return {n: (out / n).read_bytes() for n in names}

    earlier = left()
    figures = []

    def third_figure_fails(fig, path):
        figures.append(path)
        if len(figures) == 3:
            raise OSError(28, "No space left on device", path)
        return saved(fig, path)

    saved = paper.pl.save_figure
    monkeypatch.setattr(paper.pl, "save_figure", third_figure_fails)
    with pytest.raises(OSError, match="No space left"):
        paper.reproduce_paper(str(out), quick=True, progress=None)
    assert left() == earlier
    monkeypatch.setattr(paper.pl, "save_figure", saved)

    calls = []
    run_one = paper._run

    def interrupted(test, steps):  # Ctrl-C in the fifth simulation
        calls.append(test["name"])
        if len(calls) == 5:
            raise KeyboardInterrupt
        return run_one(test, steps)

    monkeypatch.setattr(paper, "_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        paper.reproduce_paper(str(out), quick=True, progress=None)
    assert left() == earlier and len(calls) == 5
    monkeypatch.setattr(paper, "_run", run_one)

    # the copies stopped half way (a full disk): no summary.json is left to describe them
    copies = []

    def third_copy_fails(path, write, **kwargs):
        copies.append(path)
        if len(copies) == 3:
            raise OSError(28, "No space left on device", path)
        return atomic_write(path, write, **kwargs)

    atomic_write = paper.atomic_write
    monkeypatch.setattr(paper, "atomic_write", third_copy_fails)
    with pytest.raises(OSError, match="No space left"):
        paper.reproduce_paper(str(out), quick=True, progress=None)
    monkeypatch.setattr(paper, "atomic_write", atomic_write)
    assert not (out / "summary.json").exists()
    now = {n: (out / n).read_bytes() for n in names if n != "summary.json"}
    new = [n for n, text in now.items() if text != earlier[n]]
    assert new == sorted(os.path.relpath(p, out) for p in copies[:2])

    summary = paper.reproduce_paper(str(out), quick=True, progress=None)  # then a whole one
    written = left()
    for name in names:
        if name.endswith(".csv"):  # (the same run: the same CSVs)
            assert written[name] == (run[0] / name).read_bytes()
        elif name.endswith(".png"):
            assert written[name].startswith(b"\x89PNG\r\n\x1a\n")
    assert json.loads((out / "summary.json").read_text())["tests"] == json.loads(
        json.dumps(summary["tests"])
    )


def test_a_later_run_removes_the_hidden_folders_of_killed_runs(tmp_path, monkeypatch):
    # a run killed by SIGKILL left its hidden folder in --out, which no later run removed
    import socket
    import subprocess
    import sys

    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = int(gone.stdout)
    host = paper._host()
    names = {
        "old": ".reproduce-paper-k3j_x9ab",  # (made before the owner was in the name)
        "dead": f".reproduce-paper-{host}-{dead}-a1b2c3d4",
        "running": f".reproduce-paper-{host}-{os.getpid()}-a1b2c3d4",
        "other-host": f".reproduce-paper-not{socket.gethostname()}x-{dead}-a1b2c3d4",
    }
    for name in names.values():
        (tmp_path / name / "tests").mkdir(parents=True)
        (tmp_path / name / "tests" / "a.csv").write_text("x")
    stages = []
    monkeypatch.setattr(paper, "_reproduce", lambda out, stage, quick, say: stages.append(stage))
    paper.reproduce_paper(tmp_path, quick=True, progress=None)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["tests", names["running"], names["other-host"]])
    # this run's folder names its owner, and is removed when it ends
    assert os.path.basename(stages[0]).startswith(f".reproduce-paper-{host}-{os.getpid()}-")
    assert not os.path.exists(stages[0])


# ---------------------------------------------------------------- section 9, point 1


@pytest.mark.parametrize("p", P)
def test_1_grout_and_more_cement_raise_strength(run, p):
    s = run[1]
    clean, weak, strong = (peak_q(s, g, p) for g in ("clean", "intra-j-0.175", "intra-j-0.23"))
    assert weak > 1.01 * clean
    assert strong > 1.01 * weak


def test_1_fig5_strength_grows_with_cement_content(run):
    q = run[1]["cement_content"]["peak_q_kPa"]  # zeta from 0.22 down to 0.075
    assert all(a > b for a, b in zip(q, q[1:], strict=False))
    assert q[-1] > peak_q(run[1], "clean", paper.ZETA_PRESSURE_KPA)


# ---------------------------------------------------------------- point 2


def test_2_cohesion_about_zero_for_clean_sand_and_grows_with_cw(run):
    c = {m: e["c_kPa"] for m, e in run[1]["envelopes"].items()}
    assert 0 < c["intra-j-0.175"] < c["intra-j-0.23"]
    assert abs(c["clean"]) < 0.1 * c["intra-j-0.175"]
    for env in run[1]["envelopes"].values():
        assert env["r2"] > 0.99  # straight envelopes over 0.1-0.8 MPa


def test_2_friction_angles_of_sensible_size(run):
    phi = {m: e["phi_deg"] for m, e in run[1]["envelopes"].items()}
    assert 35.0 < phi["clean"] < 40.0
    assert all(25.0 < v < 40.0 for v in phi.values())


def test_2_envelopes_nearly_parallel(run):
    # holds since k_p scales with the contact force (docs/parameters.md); with a constant
    # k_p0 the grouted friction angles were 31 and 28 deg against 37 deg for clean sand
    phi = [e["phi_deg"] for e in run[1]["envelopes"].values()]
    assert max(phi) - min(phi) <= 3.0
    assert run[1]["section9"]["2_parallel_envelopes"]["holds"]


# ---------------------------------------------------------------- point 3


@pytest.mark.parametrize("group", ["intra-j-0.175", "intra-j-0.23"])
@pytest.mark.parametrize("p", P)
def test_3_G_constant_until_bonds_break_then_decreasing(run, group, p):
    out, s, _ = run
    name = f"{group}-p{p:.0f}"
    d = s["tests"][name]
    cols = load_csv(out, name)
    eps, G, br = cols["eps_axial_pct"], cols["G_MPa"], cols["bond_ratio"]
    ratio = G / G[0]
    onset = d["bond_onset_pct"]
    assert 0.0 < onset < 0.5
    intact = eps < onset
    assert intact.sum() >= 5
    assert np.all(br[intact] == pytest.approx(1.0, abs=1e-12))
    # constant while the bonds are intact, up to the Hertz-like stiffening of eq. 14 as the
    # axial contacts take load (measured: at most +1.2 % quick, +1.4 % in the full run,
    # C/W 0.175, before the first bond passes delta_b at 0.06 % strain)
    assert np.all(np.abs(ratio[intact] - 1.0) < 0.02)
    assert d["G_onset_pct"] >= onset
    # then continuously decreasing while the bonds break (up to 1 % strain) ...
    window = (eps > d["G_onset_pct"]) & (eps < 1.0)
    assert np.all(np.diff(G[window]) <= 1e-3 * G[0])
    # ... to well below G0
    assert ratio[-1] < 0.75
    assert br[-1] < 0.7


def test_3_bond_ratio_never_recovers(run):
    out, s, _ = run
    for name, d in s["tests"].items():
        if "bond_onset_pct" in d:
            br = load_csv(out, name)["bond_ratio"]
            assert np.all(np.diff(br) <= 1e-12), name  # damage is irreversible


# ---------------------------------------------------------------- point 4


def test_4_cohesion_about_linear_in_cement_content(run):
    cc = run[1]["cement_content"]
    assert cc["fit_c"]["r2"] > 0.9
    assert cc["fit_c"]["slope"] > 0
    c = cc["c_kPa"]  # zeta from 0.22 down to 0.075
    assert all(a > b for a, b in zip(c, c[1:], strict=False))
    assert cc["fad0_N"] == pytest.approx([0.15 * z for z in cc["zeta"]])


# ---------------------------------------------------------------- point 5


def test_5_dense_sand_peaks_softens_and_dilates_toward_e_c(run):
    for p in P:
        d = run[1]["tests"][f"clean-p{p:.0f}"]
        assert d["end"]["q_kPa"] < 0.95 * d["peak"]["q_kPa"]  # softening after the peak
        assert d["end"]["eps_vol_pct"] < -2.0  # net dilation
        gap_start = d["e_c_start"] - d["e0"]
        gap_end = d["end"]["e_c"] - d["end"]["void_ratio"]
        assert 0 < gap_end < gap_start - 0.05  # moving toward e_c, not yet there


def test_5_loose_sand_contracts_and_loses_p_undrained(run):
    t = run[1]["tests"]
    loose = t["loose-drained-p800"]
    assert loose["e0"] > loose["e_c_start"]  # looser than critical
    assert loose["max_eps_vol_pct"] > 0.3  # contracts
    und = t["loose-undrained-p800"]
    assert und["min_p_kPa"] < 0.8 * und["p0_kPa"]  # undrained: p' falls


@pytest.mark.xfail(
    strict=True,
    reason=(
        "known difference (docs/paper.md, point 5): with phi_0 = 29 < phi_mu = 33 deg "
        "(Table 1) the model's stationary void ratio is about e_c (tan phi_mu / tan phi_0)^(1/m)"
        " = 1.37 e_c, so a sample looser than e_c but denser than that still dilates"
    ),
)
def test_5_loose_sand_at_100_kpa_contracts(run):
    e0 = 0.95  # e_c(100 kPa) = 0.881
    scene = scenes.drained_triaxial(100.0, paper.AXIAL_STRAIN_PCT, steps=paper.QUICK_STEPS)
    res = mm.simulate(scene, mm.material(), e0, rule=paper.RULE)
    assert res["eps_vol_pct"][-1] > 0
