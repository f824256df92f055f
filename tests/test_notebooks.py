"""Execute every notebook in notebooks/ top to bottom, on quick settings.

Each notebook reads ``MICROMECH_QUICK=1`` to choose small settings and writes any files
under ``MICROMECH_OUT`` (a temporary folder here). Notebooks are stored with their
outputs cleared; this runner is what executes them.

After the last cell, the claims the notebook's text makes about what its cells computed
are checked in the same kernel (``CLAIMS``): a notebook whose text no longer matches its
numbers fails here, not only one whose cells raise.
"""

import pathlib

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
CELL_TIMEOUT_S = 600

# Code run in the notebook's kernel after its last cell; each assert is a sentence of the
# notebook's markdown (or of the quantities it prints), at the quick settings.
CLAIMS = {
    "01_paper.ipynb": """
sw = {}
for (title, curves), (name, values) in zip(rows, sweeps.items(), strict=True):
    sw[name] = (
        np.array([c["q_kPa"].max() for c in curves]),
        np.array([c["G_MPa"][0] for c in curves]),
        curves,
    )
# f_ad0 raises the peak and G0
pk, g0, _ = sw["fad0_n"]
assert np.all(np.diff(pk) > 0) and np.all(np.diff(g0) > 0), (pk, g0)
# xi raises G0 by about 5 from 0 to 20 and the peak by about a third
pk, g0, cv = sw["xi"]
assert np.all(np.diff(g0) > 0) and 4.0 < g0[2] / g0[0] < 7.0, g0
assert np.all(np.diff(pk) > 0) and 1.2 < pk[2] / pk[0] < 1.5, pk
# with xi = 0, G rises with the deviator
assert cv[0]["G_MPa"].max() > 1.2 * cv[0]["G_MPa"][0]
# a longer eta_b raises the peak; delta_b = 0.001 mm raises it by about 15 %
assert np.all(np.diff(sw["eta_b_mm"][0]) > 0), sw["eta_b_mm"][0]
assert 1.08 < sw["delta_b_mm"][0][2] / sw["delta_b_mm"][0][1] < 1.25, sw["delta_b_mm"][0]
# beta: peaks within about 5 %, G falls faster for larger beta
pk, _, cv = sw["beta"]
assert pk.max() / pk.min() < 1.06, pk
g_end = [c["G_MPa"][-1] / c["G_MPa"][0] for c in cv]
assert np.all(np.diff(g_end) < 0), g_end
# eta_b, delta_b and beta leave G0 unchanged
for name in ("eta_b_mm", "delta_b_mm", "beta"):
    assert np.ptp(sw[name][1]) < 1e-6 * sw[name][1][0], (name, sw[name][1])
# section 3: every point holds; a factor 4-6 at 0.1 MPa; angles within about 2 deg
assert all(v["holds"] for v in s9.values()), {k: v["holds"] for k, v in s9.items()}
r100 = p1["peaks_kPa"][0]
assert 4.0 < r100["intra-j-0.175"] / r100["clean"] < r100["intra-j-0.23"] / r100["clean"] < 6.5
assert p2["phi_spread_deg"] < 2.5
# section 4: more cement near the injection point, stronger and stiffer ground
assert np.all(np.diff(props.c_kpa) < 0) and np.all(np.diff(props.G0_mpa[:, 0]) < 0)
""",
    "02_grout_twin.ipynb": """
# the three drained compressions leave delta_b weak or unidentifiable, the others identified
assert doc["status"]["delta_b_mm"] != "identified", doc["status"]
for n in ("fad0_n", "xi", "eta_b_mm", "beta"):
    assert doc["status"][n] == "identified", doc["status"]
    assert abs(doc["values"][n] - TRUTH[n]) < 3.0 * doc["std"][n], (n, doc["values"][n])
    # the profile's widening never narrows an error
    assert doc["std"][n] >= doc["std_conditional"][n] * (1 - 1e-9), n
assert abs(doc["residual_variance"] - 1.0) < 0.2, doc["residual_variance"]
# the discretisation line: at simulate's defaults a fit would move some parameters by
# several standard errors (the twin's data share the calibration's settings)
shift = [abs(v) for v in doc["discretisation"]["shift_std"].values() if v is not None]
assert doc["discretisation"]["limits_fit"] and max(shift) > 2.0, doc["discretisation"]
# design study: every test ran; more data never widen a standard deviation
assert all(s == 0 for s in study["status"].values()), study["status"]
for label, std in table.items():
    assert np.all(std <= table["base"] * (1 + 1e-6)), label
    assert np.all(table["all"] <= std * (1 + 1e-6)), label
assert single[best_label] < 0.75 * base_db
# the table's interval column: the identified parameters' intervals are one sigma wide
for n in ("fad0_n", "xi", "eta_b_mm", "beta"):
    assert doc["interval_kind"][n].startswith("one-sigma"), doc["interval_kind"]
""",
    "03_kfsdb_calibration.ipynb": """
assert doc["loss"] < 0.1 * doc["start_loss"], (doc["loss"], doc["start_loss"])
for t in doc["tests"]:
    for q in ("q_kPa", "eps_vol_pct"):
        assert 0.0 < t["rms_pct_of_max"][q] < 30.0, (t["name"], q, t["rms_pct_of_max"])
# the residuals line: a variance far above 1, every test missed by several % of its maximum
assert doc["residual_variance"] > 10.0, doc["residual_variance"]
assert "exceed the noise level" in doc["residual_check"]["summary"], doc["residual_check"]
assert all(min(t["rms_pct_of_max"].values()) > 2.0 for t in doc["tests"]), doc["tests"]
# which error to use: the residuals are serially correlated, std_serial several times std
assert doc["serial_correlation"]["material"], doc["serial_correlation"]
serial_x = [doc["std_serial"][n] / doc["std"][n] for n in doc["fitted"] if doc["std"][n]]
assert serial_x and min(serial_x) > 3.0, (doc["std"], doc["std_serial"])
""",
    "04_sensitivity.ipynb": """
m = smap["map"]  # tests x (fad0_n, xi, eta_b_mm, delta_b_mm, beta)
assert smap["status"].tolist() == [0] * 5 and smap_sand["status"].tolist() == [0] * 4
assert int(np.sum(band["status"] == 0)) == SETS
for row in m[:3]:  # compression: delta_b > 10 times weaker than f_ad0 and xi
    assert row[3] < 0.1 * min(row[0], row[1]), row
    assert row[4] < 0.15 * row[0] and row[4] < 0.25 * row[1], row  # beta
# unconfined sees f_ad0, eta_b, delta_b most; extension sees xi and beta most
for j in (0, 2, 3):
    assert int(np.argmax(m[:, j])) == 4, (names[j], m[:, j])
for j in (1, 4):
    assert int(np.argmax(m[:, j])) == 3, (names[j], m[:, j])
# clean sand: k_n0 the weakest in every test; phi_mu, phi_0, e_ref the strongest three
ms = smap_sand["map"]
assert np.all(np.argmin(ms, axis=1) == sand_names.index("k_n0")), ms
strong = {sand_names.index(n) for n in ("phi_mu_deg", "phi_0_deg", "e_ref")}
assert all(set(np.argsort(row)[-3:]) == strong for row in ms), ms
""",
}


def _claims_cell(name):
    return nbformat.v4.new_code_cell(CLAIMS[name])


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MICROMECH_QUICK", "1")
    monkeypatch.setenv("MICROMECH_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(path, as_version=4)
    assert path.name in CLAIMS, f"{path.name}: no claims to check in tests/test_notebooks.py"
    nb.cells.append(_claims_cell(path.name))  # run after the notebook, in its kernel
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()  # raises CellExecutionError naming the failing cell (or claim)
    errors = [
        o
        for c in nb.cells
        if c.cell_type == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]
    assert not errors


def test_notebooks_are_stored_without_outputs():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, path.name
