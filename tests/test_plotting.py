"""micromech.plotting and calibrate.plots: what each figure draws, bad input refused by
name, and PNG files written whole or not at all.

The figures are matplotlib Figure objects (no pyplot, so no global backend): drawing and
saving them goes through Agg. Every curve is built by hand, so no test compiles a
simulation.
"""

import re

import numpy as np
import pytest
from matplotlib.figure import Figure

import micromech as mm
from calibrate import plots
from micromech import analysis as an
from micromech import plotting as pl

NAN = float("nan")


def result(eps, q, *, p0=100.0, G=None):
    """A triaxial Result by hand: radial stress p0, axial p0 + q."""
    eps, q = np.asarray(eps, float), np.asarray(q, float)
    n = eps.size
    cols = {
        "eps_axial_pct": eps,
        "q_kPa": q,
        "eps_vol_pct": -0.2 * eps,
        "p_kPa": p0 + q / 3.0,
        "void_ratio": np.linspace(0.6, 0.62, n),
        "G_MPa": np.linspace(120.0, 80.0, n) if G is None else np.asarray(G, float),
        "bond_ratio": np.linspace(1.0, 0.5, n),
        "sigma_axial_kPa": p0 + q,
        "sigma_radial_kPa": np.full(n, p0),
        "step": np.arange(n, dtype=float),
    }
    return mm.Result("drained-triaxial", cols, 0, "completed", None)


COMPRESSION = result([0.0, 1.0, 2.0, 4.0], [0.0, 200.0, 300.0, 280.0])
EXTENSION = result([0.0, -0.5, -1.0, -2.0], [0.0, -40.0, -70.0, -65.0])


def drawn(ax):
    """The (x, y) arrays of an axes' lines, in order."""
    return [
        (np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)) for ln in ax.lines
    ]


def test_triaxial_figure_draws_the_columns_and_shows_an_extension():
    fig = pl.triaxial_figure([pl.curve(COMPRESSION, "c"), pl.curve(EXTENSION, "e")])
    ax_q, ax_v = fig.axes[:2]
    (x0, y0), (x1, y1) = drawn(ax_q)
    assert x0.tolist() == [0.0, 1.0, 2.0, 4.0] and y0.tolist() == [0.0, 200.0, 300.0, 280.0]
    assert y1.tolist() == [0.0, -40.0, -70.0, -65.0]
    # the extension curve was drawn outside the axes (x from 0, q from 0): now in view
    assert ax_q.get_xlim() == (-2.0, 4.0) and ax_v.get_xlim() == (-2.0, 4.0)
    assert ax_q.get_ylim()[0] == -70.0
    # compression only: the axes start at 0 as before
    fig = pl.triaxial_figure([pl.curve(COMPRESSION, "c")], max_strain_pct=3.0)
    assert fig.axes[0].get_xlim() == (0.0, 3.0) and fig.axes[0].get_ylim()[0] == 0.0


def test_sweep_figure_strain_axis_reaches_every_curve():
    # the axis ended at the last curve's strain, cutting off a longer one before it
    long, short = result([0.0, 2.0, 8.0], [0.0, 100.0, 90.0]), result([0.0, 1.0], [0.0, 50.0])
    fig = pl.sweep_figure([("xi", [pl.curve(long, "8 %"), pl.curve(short, "1 %")])])
    assert fig.axes[0].get_xlim() == (0.0, 8.0)


def test_stiffness_decay_figure_draws_G_over_G0_on_positive_strains():
    res = result([0.0, 0.1, 1.0], [0.0, 50.0, 90.0], G=[200.0, 150.0, 50.0])
    fig = pl.stiffness_decay_figure([pl.curve(res, "g", onset_pct=0.05)])
    (x, y), (ox, oy) = drawn(fig.axes[0])
    assert x.tolist() == [0.1, 1.0] and y.tolist() == [0.75, 0.25]
    assert ox.tolist() == [0.05] and oy[0] == pytest.approx(1.0 - 0.25 * 0.5)


def test_injection_figure_leaves_room_above_the_largest_value():
    # phi from 40 to 41 deg on an axis from 0: autoscaling's 5 % of the data's range put
    # the top point on the frame, its marker cut in half
    n = 4
    props = an.GroutProperties(
        zeta=np.linspace(0.2, 0.1, n),
        fad0_n=np.linspace(0.02, 0.01, n),
        pressures_kpa=np.array([100.0, 300.0]),
        peak_q_kpa=np.ones((n, 2)),
        sigma1_kpa=np.ones((n, 2)),
        peak_strain_pct=np.ones((n, 2)),
        G0_mpa=np.array([[900.0, 1200.0]] * n),
        c_kpa=np.linspace(300.0, 100.0, n),
        phi_deg=np.linspace(40.0, 41.0, n),
        r2=np.ones(n),
        status=np.zeros((n, 2), int),
    )
    fig = pl.injection_figure(an.InjectionProfile(np.linspace(0.0, 1.5, n), props))
    for ax in fig.axes:
        top = max(np.max(ln.get_ydata()) for ln in ax.lines)
        bottom, upper = ax.get_ylim()
        assert bottom == 0 and upper >= 1.05 * top, (ax.get_ylabel(), upper, top)


def test_figures_are_written_whole_by_save_figure(tmp_path):
    path = tmp_path / "a" / "b" / "fig.png"
    assert pl.save_figure(pl.triaxial_figure([pl.curve(COMPRESSION, "c")]), path) == str(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in path.parent.iterdir()) == ["fig.png"]
    # the format the suffix names (a .pdf held PNG bytes before session 21)
    for name, magic in (("fig.pdf", b"%PDF"), ("FIG.SVG", b"<?xml")):
        pl.save_figure(pl.triaxial_figure([pl.curve(COMPRESSION, "c")]), path.parent / name)
        assert (path.parent / name).read_bytes()[:5].startswith(magic)


@pytest.mark.parametrize(
    "name, error, fragment",
    [
        ("fig.jpeg", ValueError, "the name must end in .png, .pdf, .svg (the format written)"),
        ("fig", ValueError, "the name must end in .png"),
        ("", ValueError, "path='' is not allowed"),
        ("a_file/fig.png", NotADirectoryError, "is not a folder"),
        ("a_folder.png", FileExistsError, "exists and is not a regular file"),
    ],
)
def test_save_figure_refuses_paths_it_cannot_write(tmp_path, monkeypatch, name, error, fragment):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_folder.png").mkdir()
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(error, match=re.escape(fragment)):
        pl.save_figure(pl.triaxial_figure([pl.curve(COMPRESSION, "c")]), name)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_save_figure_failing_leaves_no_file_and_no_new_folder(tmp_path, monkeypatch):
    def disk_full(self, target, **kwargs):  # part of the image written, then ENOSPC
        target.write(b"\x89PNG partial")
        raise OSError(28, "No space left on device")

    fig = pl.triaxial_figure([pl.curve(COMPRESSION, "c")])
    monkeypatch.setattr(Figure, "savefig", disk_full)
    with pytest.raises(OSError, match="No space left"):
        pl.save_figure(fig, tmp_path / "new" / "deeper" / "fig.png")
    with pytest.raises(TypeError, match="fig must be a matplotlib Figure, got a NoneType"):
        pl.save_figure(None, tmp_path / "other" / "fig.png")
    assert list(tmp_path.iterdir()) == []  # the folders it made are gone again


CURVE = pl.curve(COMPRESSION, "c")
ENV = an.fit_envelope([400.0, 1200.0, 3000.0], [100.0, 300.0, 800.0])
FIT = an.linear_fit([0.1, 0.2, 0.3], [10.0, 20.0, 31.0])
MATERIAL = {"label": "m", "s_kPa": [250.0, 750.0], "t_kPa": [150.0, 450.0], "envelope": ENV}


@pytest.mark.parametrize(
    "call, error, fragment",
    [
        (lambda: pl.curve({"q_kPa": [1.0]}, "x"), TypeError, "result must be a micromech Result"),
        (lambda: pl.triaxial_figure([]), ValueError, "curves is empty"),
        (lambda: pl.triaxial_figure(CURVE), TypeError, "curves must be a list of curve dicts"),
        (lambda: pl.triaxial_figure([COMPRESSION]), TypeError, "curves[0] is a Result; give"),
        (
            lambda: pl.triaxial_figure([{"label": "x", "q_kPa": [1.0]}]),
            ValueError,
            "curves[0] has no eps_axial_pct, eps_vol_pct; this figure needs label",
        ),
        (
            lambda: pl.triaxial_figure([dict(CURVE, q_kPa=[1.0, 2.0])]),
            ValueError,
            "curves[0] ('c') has columns of different lengths: eps_axial_pct 4, q_kPa 2",
        ),
        (
            lambda: pl.triaxial_figure([dict(CURVE, eps_axial_pct=np.full(4, NAN))]),
            ValueError,
            "curves[0]['eps_axial_pct'] has no finite value",
        ),
        # 0 was taken as 'not given', a negative one turned the axis round
        (lambda: pl.triaxial_figure([CURVE], max_strain_pct=0), ValueError, "max_strain_pct=0"),
        (lambda: pl.triaxial_figure([CURVE], max_strain_pct="5"), ValueError, "'5' is not"),
        (lambda: pl.envelope_figure([]), ValueError, "materials is empty"),
        (
            lambda: pl.envelope_figure([dict(MATERIAL, envelope=(1.0, 30.0))]),
            TypeError,
            "materials[0]['envelope'] must be an analysis.Envelope",
        ),
        (
            lambda: pl.envelope_figure([dict(MATERIAL, t_kPa=[1.0])]),
            ValueError,
            "materials[0] has 2 s_kPa values but 1 t_kPa",
        ),
        # G0 = 0 drew infinite ratios, an extension or a result without G an empty panel
        (
            lambda: pl.stiffness_decay_figure([dict(CURVE, G_MPa=np.zeros(4))]),
            ValueError,
            "curves[0] ('c') has G_MPa[0]=0; G / G0 needs a finite G0 > 0",
        ),
        (
            lambda: pl.stiffness_decay_figure([pl.curve(EXTENSION, "e")]),
            ValueError,
            "curves[0] ('e') has no eps_axial_pct > 0 to draw on the log axis",
        ),
        (
            lambda: pl.stiffness_decay_figure([dict(CURVE, onset_pct="0.1")]),
            ValueError,
            "curves[0]['onset_pct']='0.1' is not allowed",
        ),
        (
            lambda: pl.cement_content_figure([0.1, 0.2], [1.0, 2.0, 3.0], FIT, [1, 2], FIT, 100),
            ValueError,
            "zeta has 2 values but c_kpa has 3",
        ),
        (
            lambda: pl.cement_content_figure([0.1, 0.2], [1, 2], (1.0, 0.0), [1, 2], FIT, 100),
            TypeError,
            "c_fit must be an analysis.LinearFit",
        ),
        (
            lambda: pl.cement_content_figure([0.1, 0.2], [1, 2], FIT, [1, 2], FIT, "100"),
            ValueError,
            "p_kpa='100' is not allowed",
        ),
        (lambda: pl.injection_figure(None), TypeError, "profile must be an analysis.Injection"),
        (lambda: pl.critical_state_figure([], 0.9, 100.0, 0.1), ValueError, "curves is empty"),
        (
            lambda: pl.critical_state_figure([CURVE], 0.9, 0.0, 0.1),
            ValueError,
            "p_ref_kpa=0.0 is not allowed; it must be finite and > 0",
        ),
        (
            lambda: pl.critical_state_figure([dict(CURVE, p_kPa=-np.ones(4))], 0.9, 100.0, 0.1),
            ValueError,
            "no curve has a p_kPa > 0 to draw on the log axis",
        ),
        (lambda: pl.sweep_figure([]), ValueError, "rows is empty"),
        (lambda: pl.sweep_figure(("xi", [CURVE])), TypeError, "rows[0] must be a (parameter"),
        (lambda: pl.sweep_figure([("xi", [])]), ValueError, "rows[0] curves is empty"),
        (lambda: pl.pressure_colour(NAN), ValueError, "p_kpa=nan is not allowed"),
        # n <= 0 gave one colour
        (lambda: pl.sequential_colours(-1), ValueError, "n=-1 is not allowed"),
        (lambda: pl.sequential_colours(3, "nope"), ValueError, "cmap='nope' is not a matplotlib"),
    ],
)
def test_figures_refuse_bad_input_by_name(call, error, fragment):
    with pytest.raises(error, match=re.escape(fragment)):
        call()


def test_sequential_colours_of_none_is_none():
    assert pl.sequential_colours(0) == []
    assert len(pl.sequential_colours(3)) == 3


# ------------------------------------------------------------------ calibrate.plots

STRAIN = np.linspace(0.0, 5.0, 6)
TEST = {
    "name": "tx",
    "data": {"eps_axial_pct": STRAIN, "q_kPa": 10.0 * STRAIN},
    "model": {"eps_axial_pct": STRAIN, "q_kPa": 9.0 * STRAIN},
}
CORR = {"names": ["a", "b"], "matrix": [[1.0, 0.5], [0.5, 1.0]]}


def test_plot_fit_draws_data_and_model():
    fig = plots.plot_fit([TEST], ["q_kPa"])
    (xd, yd), (xm, ym) = drawn(fig.axes[0])
    assert xd.tolist() == STRAIN.tolist() and yd.tolist() == (10.0 * STRAIN).tolist()
    assert ym.tolist() == (9.0 * STRAIN).tolist()


def test_plot_fit_legend_tells_data_from_model():
    # the legend listed one line per test, the model's: the data dots, in the same colour,
    # were not in it, so which marks were measured and which computed was left to guess
    other = dict(TEST, name="tx2")
    fig = plots.plot_fit([TEST, other], ["q_kPa"])
    legend = fig.axes[0].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["data", "model", "tx", "tx2"]
    data, model = legend.legend_handles[:2]
    assert data.get_linestyle() == "None" and data.get_marker() == "o"
    assert model.get_linestyle() == "-" and model.get_marker() in ("None", "", None)
    # the proxies are not drawn: the panel holds each test's data and model only
    assert len(fig.axes[0].lines) == 4


def test_plot_fit_draws_a_few_readings_over_the_model_line():
    # bender G read at 4 of 40 strains (NaN elsewhere) was drawn as the dots of a dense
    # record, 2.5 points wide under the model line: the plot hid the data
    strain = np.linspace(0.0, 6.0, 40)
    g = np.full(40, np.nan)
    g[[0, 9, 20, 39]] = 900.0 - 50.0 * strain[[0, 9, 20, 39]]
    test = {
        "name": "tx",
        "data": {"eps_axial_pct": strain, "q_kPa": 10.0 * strain, "G_MPa": g},
        "model": {"eps_axial_pct": strain, "q_kPa": 9.0 * strain, "G_MPa": 880.0 - 50 * strain},
    }
    fig = plots.plot_fit([test], ["q_kPa", "G_MPa"])
    (dense, dense_model), (sparse, model) = fig.axes[0].lines, fig.axes[1].lines
    assert np.count_nonzero(np.isfinite(sparse.get_ydata())) == 4
    assert sparse.get_markersize() >= 4.0 and sparse.get_zorder() > model.get_zorder()
    assert sparse.get_markerfacecolor() == "white"
    assert dense.get_markersize() == 2.5 and dense.get_zorder() <= dense_model.get_zorder()


def test_plot_singular_values_draws_weak_where_asked():
    # weak= was accepted and ignored
    ident = {"directions": [{"std": 0.01}, {"std": 2.0}], "thresholds": {"weak": 0.1}}
    (line,) = plots.plot_singular_values(ident, weak=0.5).axes[0].lines
    assert np.asarray(line.get_ydata()).tolist() == [0.5, 0.5]
    (line,) = plots.plot_singular_values(ident).axes[0].lines
    assert np.asarray(line.get_ydata()).tolist() == [0.1, 0.1]


@pytest.mark.parametrize(
    "call, fragment",
    [
        # a string was read as the list of its letters: one panel per character
        (lambda: plots.plot_fit([TEST], "q_kPa"), "quantities='q_kPa' is not allowed"),
        (lambda: plots.plot_fit([TEST], []), "quantities=[] is not allowed"),
        # a quantity no test has drew an empty panel
        (lambda: plots.plot_fit([TEST], ["G_MPa"]), "quantity 'G_MPa' is in no test's data"),
        (lambda: plots.plot_fit([], ["q_kPa"]), "tests must be a non-empty list of test dicts"),
        (lambda: plots.plot_fit(TEST, ["q_kPa"]), "got a dict"),
        (
            lambda: plots.plot_fit([dict(TEST, model={"q_kPa": STRAIN})], ["q_kPa"]),
            "tests[0]['model'] has q_kPa but no eps_axial_pct",
        ),
        (
            lambda: plots.plot_fit(
                [dict(TEST, model={"eps_axial_pct": STRAIN, "q_kPa": STRAIN[:3]})], ["q_kPa"]
            ),
            "tests[0]['model']['q_kPa'] has shape (3,); it must be 6",
        ),
        # a matrix of another size than the names was drawn mislabelled, or an IndexError
        (
            lambda: plots.plot_correlation(dict(CORR, names=["a"])),
            "correlation['matrix'] has shape (2, 2); it must be 1 x 1",
        ),
        (lambda: plots.plot_correlation({}), "correlation must be a dict with 'names'"),
        (lambda: plots.plot_singular_values({"directions": []}), "non-empty 'directions'"),
        (
            lambda: plots.plot_singular_values({"directions": [{"std": 1.0}]}, weak=-1.0),
            "weak=-1.0 is not allowed",
        ),
        (
            lambda: plots.plot_sensitivity_map(np.ones((2, 3)), ["t"], ["a", "b", "c"]),
            "matrix has shape (2, 3); it must be 1 x 3",
        ),
        (
            lambda: plots.plot_path_sensitivity(STRAIN, {"q_kPa": np.ones((6, 2))}, ["a"]),
            "sens['q_kPa'] has shape (6, 2); it must be 6 x 1",
        ),
        (lambda: plots.plot_path_sensitivity(STRAIN, {}, ["a"]), "sens must be a non-empty"),
    ],
)
def test_calibration_plots_refuse_bad_input_by_name(call, fragment):
    with pytest.raises((ValueError, TypeError), match=re.escape(fragment)):
        call()


def test_calibration_plots_of_tests_comparing_other_columns(tmp_path, monkeypatch):
    # A calibration whose tests compare different columns (q and e of one, eps_v of
    # another, as in a configuration on TMD2 and TMD22) wrote fit.png and then failed on
    # each test's own figure, drawn with every test's columns ("quantity 'eps_vol_pct' is
    # in no test's data or model"): micromech calibrate exited 2 without the rest
    from types import SimpleNamespace

    def lab(name, columns):
        data = SimpleNamespace(strain=STRAIN, columns={c: 2.0 * STRAIN for c in columns})
        return SimpleNamespace(name=name, columns=columns, data=data)

    cfg = SimpleNamespace(tests=[lab("a", ["q_kPa", "void_ratio"]), lab("b", ["eps_vol_pct"])])
    ev = SimpleNamespace(
        paths=[
            {"eps_axial_pct": STRAIN, "q_kPa": STRAIN, "void_ratio": STRAIN},
            {"eps_axial_pct": STRAIN, "eps_vol_pct": -STRAIN},
        ]
    )
    doc = {
        "loss": 1.0,
        "correlation": CORR,
        "identifiability": {"directions": [{"std": 0.01}], "thresholds": {"weak": 0.1}},
    }
    figures = {}
    real = plots.plot_fit

    def keep(tests, quantities, **kwargs):
        fig = real(tests, quantities, **kwargs)
        figures[kwargs.get("title")] = fig
        return fig

    monkeypatch.setattr(plots, "plot_fit", keep)
    files = plots.save_calibration_plots(SimpleNamespace(config=cfg), ev, doc, tmp_path)
    assert [f.name for f in files] == [
        "fit.png",
        "fit_a.png",
        "fit_b.png",
        "correlation.png",
        "singular_values.png",
    ]
    assert all(f.stat().st_size > 0 for f in files)
    labels = {k: [ax.get_ylabel() for ax in fig.axes] for k, fig in figures.items()}
    assert labels == {
        "loss 1": ["q (kPa)", "void ratio e", "volumetric strain (%, contraction > 0)"],
        "a": ["q (kPa)", "void ratio e"],
        "b": ["volumetric strain (%, contraction > 0)"],
    }
    (xd, yd), (xm, ym) = drawn(figures["b"].axes[0])  # its data, then its model
    assert yd.tolist() == (2.0 * STRAIN).tolist() and ym.tolist() == (-STRAIN).tolist()
