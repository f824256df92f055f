"""The shipped Karlsruhe calibration, in a tiny version: two tests, few steps, 6 iterations."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from calibrate.cli import run_config
from calibrate.config import load_config
from calibrate.result import read_json

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "data" / "kfsdb" / "calibrate.toml"


def test_a_tiny_karlsruhe_calibration_runs_and_reports(tmp_path):
    cfg = load_config(CONFIG)
    assert [t.name for t in cfg.tests] == [
        "TMD1",
        "TMD2",
        "TMD4",
        "TMD5",
        "TMD21",
        "TMD22",
        "TMD24",
        "TMD25",
    ]
    dense = [t for t in cfg.tests if t.e0 < 0.8]
    assert len(dense) == 4 and all(t.data.strain.max() <= 15.0 for t in dense)
    cfg.tests = [t for t in cfg.tests if t.name in ("TMD2", "TMD22")]
    for t in cfg.tests:
        t.steps = 40
    cfg.options["profile"] = False
    lines = []
    doc = run_config(cfg, str(tmp_path / "kfsdb.json"), max_iter=6, progress=lines.append)
    assert read_json(tmp_path / "kfsdb.json") == doc
    assert doc["params"]["d50_mm"] == 0.14
    # the elastic stiffnesses stay at the preset (not identifiable from these tests)
    assert "k_n0" not in doc["fitted"]
    assert doc["params"]["k_t0"] / doc["params"]["k_n0"] == np.float64(0.5)
    # residuals far above the noise level (the model's error): multistart "auto" ran the
    # other three starts of a multistart of 4, each to max_iter, and says so
    assert len(doc["starts"]) == 4 and sum("3 more starts" in line for line in lines) == 1
    assert math.isfinite(doc["loss"]) and doc["iterations"] == 4 * 6
    assert doc["residual_check"]["level"] == "above"
    check, losses = doc["residual_check"], [s["loss"] for s in doc["starts"]]
    spread = 2.0 * (max(losses) - min(losses)) / doc["residual_variance"]
    assert check["starts"] == 4 and check["starts_chi2_spread"] == pytest.approx(spread)
    said = (
        "not a far local minimum as far as 4 starts tell"
        if spread <= 1
        else "4 starts ended no lower"
    )
    assert said in check["summary"], (spread, check["summary"])
    assert doc["loss"] < doc["start_loss"], lines
    assert set(doc["tests"][0]["rms"]) == {"q_kPa", "eps_vol_pct"}
    assert set(doc["status"]) == set(cfg.fit)
    assert doc["identifiability"]["summary"]
    # the misfit is the model's, smooth along each series: the errors that allow for it
    # are several times the Gauss-Newton ones, and the result says so
    serial = doc["serial_correlation"]
    rows = serial["series"]
    assert [(s["test"], s["quantity"]) for s in rows] == [
        (t, q) for t in ("TMD2", "TMD22") for q in ("q_kPa", "eps_vol_pct")
    ]
    assert [s["readings"] for s in rows] == [
        doc["tests"][i // 2]["points"][s["quantity"]] for i, s in enumerate(rows)
    ]
    assert serial["lag1"] > 0.9 and all(s["lag1"] > 0.9 for s in rows)
    assert all(1.0 <= s["bandwidth"] <= s["readings"] / 2 for s in rows)
    for n in cfg.fit:
        if doc["std"][n] is None:  # (two tests at 40 steps leave some unidentifiable)
            assert doc["std_serial"][n] is None and serial["inflation"][n] is None
            continue
        assert doc["std_serial"][n] == pytest.approx(serial["inflation"][n] * doc["std"][n])
        assert doc["std_serial"][n] == pytest.approx(
            serial["std_z"][n] * doc["std"][n] / doc["std_z"][n]
        )
    assert any(v is not None for v in serial["inflation"].values())
    assert serial["material"] and serial["largest_inflation"] > 3.0
    assert serial["largest_inflation"] == max(v for v in serial["inflation"].values() if v)
    assert "serially correlated along the series" in doc["identifiability"]["summary"]
    assert "std_serial" in check["summary"] and "right for both" not in check["summary"]
    assert f"identifiability: {doc['identifiability']['summary']}" in lines
    # and the printed table gives those errors beside the Gauss-Newton ones
    (head,) = [i for i, ln in enumerate(lines) if ln.startswith("fitted parameters")]
    assert "serial correlation" in lines[head]
    for n, row in zip(doc["fitted"], lines[head + 1 :], strict=False):
        assert row.split()[0] == n
        if doc["std_serial"][n] is not None:
            at = row.split().index("serial")
            assert row.split()[at + 1] == "+-"
            assert float(row.split()[at + 2]) == pytest.approx(doc["std_serial"][n], rel=0.05)
    # every field of the result is documented (docs/calibration.md, "The result")
    text = (ROOT / "docs" / "calibration.md").read_text()
    start = text.index("**The result**")
    documented = set(re.findall(r"`([a-z_0-9]+)`", text[start : text.index("\n\n", start)]))
    keys = {*doc, *doc["tests"][0], *doc["identifiability"], *doc["starts"][0]}
    assert keys <= documented, sorted(keys - documented)
