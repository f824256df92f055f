"""micromech.plotting.result_figure: one simulated test drawn in the panels its scene
calls for, each line the result's columns, every axis labelled with its unit.

Every Result is built by hand (no simulation compiles here)."""

import numpy as np
import pytest
from matplotlib.ticker import NullFormatter

import micromech as mm
from micromech import plotting as pl

UNIT = ("(%", "(kPa", "(MPa", "(-)")


def shearing(scene="drained-triaxial", *, drained=True, fad0=0.01, n=6, eps=None, G=True):
    """A triaxial-type Result: axial strain 0 .. 5 %, q rising (falling in extension)."""
    eps = np.linspace(0.0, 5.0, n) if eps is None else np.asarray(eps, float)
    n = eps.size
    q = 300.0 * np.tanh(eps)
    cols = {
        "eps_axial_pct": eps,
        "eps_vol_pct": 0.3 * eps - 0.1 * eps**2,
        "q_kPa": q,
        "p_kPa": 100.0 + q / 3.0,
        "u_kPa": np.zeros(n) if drained else 20.0 * eps,
        "void_ratio": np.linspace(0.6, 0.62, n),
        "G_MPa": np.linspace(120.0, 40.0, n) if G else np.full(n, np.nan),
        "bond_ratio": np.linspace(1.0, 0.4, n) if fad0 > 0 else np.zeros(n),
        "sigma_axial_kPa": 100.0 + q,
        "step": np.arange(n, dtype=float),
    }
    settings = {"scene": scene, "e0": 0.57, "sigma0_kpa": "100, 100", "drained": drained}
    return mm.Result(scene, cols, 0, "completed", None, {"fad0_n": fad0}, settings)


def compression(scene, fad0=0.0):
    s = np.array([10.0, 50.0, 200.0, 400.0, 100.0])
    cols = {
        "eps_axial_pct": np.array([0.0, 0.05, 0.15, 0.25, 0.2]),
        "eps_vol_pct": np.array([0.0, 0.1, 0.3, 0.5, 0.45]),
        "q_kPa": s * 0.5 if scene == "oedometer" else np.zeros(5),
        "p_kPa": s * (2.0 / 3.0 if scene == "oedometer" else 1.0),
        "u_kPa": np.zeros(5),
        "void_ratio": np.array([0.6, 0.599, 0.597, 0.595, 0.5955]),
        "G_MPa": np.linspace(30.0, 90.0, 5),
        "bond_ratio": np.linspace(1.0, 0.8, 5) if fad0 else np.zeros(5),
        "sigma_axial_kPa": s,
        "step": np.arange(5.0),
    }
    settings = {"e0": 0.6, "sigma0_kpa": "10, 10", "drained": True}
    return mm.Result(scene, cols, 0, "completed", None, {"fad0_n": fad0}, settings)


def lines(ax):
    (line,) = ax.lines
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def labels(fig):
    return [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes]


def assert_units(fig):
    for x, y in labels(fig):
        assert any(u in x for u in UNIT) and any(u in y for u in UNIT), (x, y)


def test_a_drained_grouted_triaxial_draws_five_panels_of_its_columns():
    res = shearing()
    fig = pl.result_figure(res)
    assert len(fig.axes) == 5
    assert_units(fig)
    (x, q), (x2, ev), (p, q2), (xg, g), (xb, b) = (lines(ax) for ax in fig.axes)
    eps = res["eps_axial_pct"]
    assert np.array_equal(x, eps) and np.array_equal(q, res["q_kPa"])
    assert np.array_equal(x2, eps) and np.array_equal(ev, res["eps_vol_pct"])
    assert np.array_equal(p, res["p_kPa"]) and np.array_equal(q2, res["q_kPa"])
    # the log strain axis holds the rows with strain > 0: all but the first
    assert np.array_equal(xg, eps[1:]) and np.array_equal(g, res["G_MPa"][1:])
    assert np.array_equal(b, res["bond_ratio"][1:])
    assert [ax.get_xscale() for ax in fig.axes] == ["linear"] * 3 + ["log"] * 2
    # no minor tick labels on the log axes (under a decade they were drawn over each other)
    assert all(isinstance(ax.xaxis.get_minor_formatter(), NullFormatter) for ax in fig.axes[3:])
    assert "volumetric" in fig.axes[1].get_ylabel() and "p'" in fig.axes[2].get_xlabel()
    assert "G" in fig.axes[3].get_ylabel() and "bond ratio" in fig.axes[4].get_ylabel()
    assert fig.get_suptitle() == "drained-triaxial; e0 = 0.57, p0' = 100 kPa"


def test_an_undrained_clean_test_shows_the_pore_pressure_and_no_bond_ratio():
    res = shearing("undrained-triaxial", drained=False, fad0=0.0)
    fig = pl.result_figure(res)
    assert len(fig.axes) == 4
    assert "pore pressure" in fig.axes[1].get_ylabel() and "(kPa)" in fig.axes[1].get_ylabel()
    assert np.array_equal(lines(fig.axes[1])[1], res["u_kPa"])
    assert not any("bond" in y for _, y in labels(fig))


def test_an_undrained_test_whose_water_cavitated_also_shows_its_volume():
    res = shearing("undrained-triaxial", drained=False, fad0=0.0)
    res.settings["cavitation_kpa"] = 300.0
    fig = pl.result_figure(res)
    assert len(fig.axes) == 5
    assert "pore pressure" in fig.axes[1].get_ylabel()
    assert "volumetric" in fig.axes[2].get_ylabel()
    assert np.array_equal(lines(fig.axes[2])[1], res["eps_vol_pct"])
    assert fig.get_suptitle().endswith("; water cavitates at u = -300 kPa")
    # a limit the test did not reach: its volume held, no panel of it
    res.columns["eps_vol_pct"] = np.zeros_like(res["eps_vol_pct"])
    assert len(pl.result_figure(res).axes) == 4


def test_no_G_no_stiffness_panel():
    fig = pl.result_figure(shearing(G=False, fad0=0.0))
    assert len(fig.axes) == 3 and not any("G" in y for _, y in labels(fig))


def test_a_cyclic_test_draws_G_for_its_first_loading_only():
    eps = [0.0, 0.2, 0.5, 0.1, -0.3, -0.5, 0.0, 0.5]
    res = shearing("cyclic-triaxial", eps=eps, fad0=0.0)
    fig = pl.result_figure(res)
    x, g = lines(fig.axes[3])
    assert x.tolist() == [0.2, 0.5] and np.array_equal(g, res["G_MPa"][1:3])
    assert "first loading" in fig.axes[3].get_xlabel()
    assert np.array_equal(lines(fig.axes[0])[0], res["eps_axial_pct"])  # every row


@pytest.mark.parametrize(
    ("scene", "stress", "what"),
    [("isotropic", "p_kPa", "mean"), ("oedometer", "sigma_axial_kPa", "axial")],
)
def test_compression_draws_void_ratio_on_log_stress_and_strain_against_stress(scene, stress, what):
    res = compression(scene)
    fig = pl.result_figure(res)
    assert len(fig.axes) == 2
    assert_units(fig)
    (s, e), (s2, ea) = (lines(ax) for ax in fig.axes)
    assert np.array_equal(s, res[stress]) and np.array_equal(e, res["void_ratio"])
    assert np.array_equal(s2, res[stress]) and np.array_equal(ea, res["eps_axial_pct"])
    assert fig.axes[0].get_xscale() == "log" and fig.axes[1].get_xscale() == "linear"
    assert what in fig.axes[0].get_xlabel() and "void ratio" in fig.axes[0].get_ylabel()
    lo, hi = fig.axes[1].get_ylim()
    assert lo > hi  # compression plotted downward
    # grouted: the bond ratio too, on the stress's log axis
    fig = pl.result_figure(compression(scene, fad0=0.02))
    assert len(fig.axes) == 3 and fig.axes[2].get_xscale() == "log"
    assert np.array_equal(lines(fig.axes[2])[1], np.linspace(1.0, 0.8, 5))


def test_simple_shear_draws_tau_against_gamma_and_the_normal_stress():
    res = shearing("simple-shear", fad0=0.0)
    gamma = np.linspace(0.0, 10.0, 6)
    res.columns.update(
        eps_12_pct=gamma / 2,
        sigma_12_kPa=40.0 * np.sqrt(gamma),
        sigma_22_kPa=100.0 - 3.0 * gamma,
        eps_vol_pct=np.zeros(6),  # constant volume
    )
    res.settings["sigma0_kpa"] = "100, 100, 100, 0, 0, 0"
    fig = pl.result_figure(res)
    assert len(fig.axes) == 4
    assert_units(fig)
    (x, tau), (x2, sn), (sn2, tau2), (xg, g) = (lines(ax) for ax in fig.axes)
    assert np.array_equal(x, gamma) and np.array_equal(tau, res["sigma_12_kPa"])
    assert np.array_equal(sn, res["sigma_22_kPa"]) and np.array_equal(sn2, res["sigma_22_kPa"])
    assert np.array_equal(xg, gamma[1:]) and "gamma" in fig.axes[3].get_xlabel()
    assert fig.axes[3].get_xlabel().endswith("(%, log scale)"), fig.axes[3].get_xlabel()
    assert "shear stress" in fig.axes[0].get_ylabel()
    assert fig.get_suptitle().endswith("p0' = 100 kPa")


def test_a_stopped_run_says_so_in_the_title_and_draws_its_rows():
    res = shearing(n=4)
    res.status, res.message = 2, "stopped at step 4: a contact went into tension"
    fig = pl.result_figure(res, title="my title")
    assert fig.get_suptitle() == "my title\nstopped at step 4: the 4 rows computed"
    assert lines(fig.axes[0])[0].size == 4


def test_result_title_names_the_material_and_an_anisotropic_start():
    res = shearing()
    res.settings["sigma0_kpa"] = "50, 100"
    assert (
        pl.result_title(res, "fontainebleau sand, clean")
        == "drained-triaxial: fontainebleau sand, clean; e0 = 0.57, σ0' = 50, 100 kPa"
    )


def test_what_is_not_a_result_or_lacks_a_column_is_refused():
    with pytest.raises(TypeError, match="must be a micromech Result"):
        pl.result_figure({"q_kPa": [1.0]})
    res = shearing()
    del res.columns["p_kPa"]
    with pytest.raises(ValueError, match="no 'p_kPa' column"):
        pl.result_figure(res)
