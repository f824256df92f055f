"""Figures in one style: compression positive, strains in %, stresses in kPa.

Only matplotlib. Figures are built as :class:`matplotlib.figure.Figure` objects, not
through ``pyplot``, so this module needs no display, never changes the global backend
and never calls ``plt.show``: save them with :func:`save_figure` (atomic PNG, PDF or SVG) or let a
notebook display them. Every function returns the figure.

A *curve* is a dict with ``label`` and the columns it needs, in user units
(``eps_axial_pct``, ``q_kPa``, ``eps_vol_pct``, ``G_MPa``, ``bond_ratio``, ``p_kPa``,
``void_ratio``) and optional ``color``, ``linestyle``; :func:`curve` makes one from a
:class:`~micromech.observables.Result`.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from ._atomic import atomic_write
from .analysis import Envelope, InjectionProfile, LinearFit, _number, _numbers
from .observables import Result

STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 8.5,
    "legend.framealpha": 0.9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "savefig.dpi": 130,
}

# One colour per confining stress, one per material, used by every figure.
PRESSURE_COLOURS = {100.0: "#1f77b4", 300.0: "#ff7f0e", 800.0: "#2ca02c"}
MATERIAL_COLOURS = {"clean": "#4d4d4d", "intra-j-0.175": "#1f77b4", "intra-j-0.23": "#d62728"}
MATERIAL_LABELS = {
    "clean": "clean sand",
    "intra-j-0.175": "Intra-J C/W 0.175",
    "intra-j-0.23": "Intra-J C/W 0.23",
}

EPS_A = r"axial strain $\varepsilon_a$ (%)"
EPS_V = r"volumetric strain $\varepsilon_v$ (%)  (+ compression)"
Q_KPA = r"deviator $q = \sigma_1' - \sigma_3'$ (kPa)"


def pressure_colour(p_kpa: float) -> str:
    """Colour of a confining stress (kPa); others from a fixed cycle."""
    if not math.isfinite(_number("p_kpa", p_kpa)):
        raise ValueError(f"p_kpa={p_kpa!r} is not allowed; it must be a finite number")
    if float(p_kpa) in PRESSURE_COLOURS:
        return PRESSURE_COLOURS[float(p_kpa)]
    cycle = ["#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
    return cycle[int(p_kpa) % len(cycle)]


def sequential_colours(n: int, cmap: str = "viridis"):
    """n colours from a sequential colour map (dark to light stops short of yellow)."""
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n={n!r} is not allowed; it must be a whole number >= 0")
    if cmap not in matplotlib.colormaps:
        raise ValueError(f"cmap={cmap!r} is not a matplotlib colour map (e.g. 'viridis')")
    cm = matplotlib.colormaps[cmap]
    return [cm(x) for x in np.linspace(0.0, 0.85, n)]


def _styled(func):
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(STYLE):
            return func(*args, **kwargs)

    return wrapper


def _figure(ncols=1, nrows=1, size=(6.0, 4.5), **kw):
    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _column(where: str, values) -> np.ndarray:
    """A curve's column: a one-dimensional array of numbers with a finite value."""
    a = np.atleast_1d(_numbers(where, values))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"{where} has shape {a.shape}; it must be one-dimensional, not empty")
    if not np.any(np.isfinite(a)):
        raise ValueError(f"{where} has no finite value: nothing to draw")
    return a


def _items(name: str, items, what: str) -> list:
    """``items`` (a list or tuple, not one dict or a Result) as a non-empty list."""
    if isinstance(items, (dict, str, Result)) or not isinstance(items, (list, tuple)):
        raise TypeError(f"{name} must be a list of {what}, got a {type(items).__name__}")
    if not items:
        raise ValueError(f"{name} is empty; it must be a non-empty list of {what}")
    return list(items)


def _check_curves(name: str, curves, needed: tuple) -> list:
    """Refuse what is not a list of curve dicts with a label and the columns ``needed``,
    all of one length (a Result, a missing column and an empty one named)."""
    curves = _items(name, curves, "curve dicts (plotting.curve(result, label))")
    for i, c in enumerate(curves):
        if isinstance(c, Result):
            raise TypeError(f"{name}[{i}] is a Result; give plotting.curve(result, label)")
        if not isinstance(c, dict):
            raise TypeError(f"{name}[{i}] must be a curve dict, got a {type(c).__name__}")
        missing = [k for k in ("label", *needed) if k not in c]
        if missing:
            raise ValueError(
                f"{name}[{i}] has no {', '.join(missing)}; this figure needs "
                f"{', '.join(('label', *needed))}"
            )
        sizes = {k: _column(f"{name}[{i}][{k!r}]", c[k]).size for k in needed}
        if len(set(sizes.values())) > 1:
            raise ValueError(
                f"{name}[{i}] ({c['label']!r}) has columns of different lengths: "
                + ", ".join(f"{k} {n}" for k, n in sizes.items())
            )
    return curves


def _optional_positive(name: str, value):
    """None, or a finite number > 0."""
    if value is not None and not 0 < _number(name, value) < math.inf:
        raise ValueError(f"{name}={value!r} is not allowed; it must be None or finite and > 0")
    return value


def _span(curves, key: str) -> tuple[float, float]:
    """The finite range of a column over all curves, with 0 in it."""
    values = np.concatenate([np.asarray(c[key], float).ravel() for c in curves])
    values = values[np.isfinite(values)]
    return min(0.0, float(values.min())), max(0.0, float(values.max()))


def curve(result, label: str, **style) -> dict:
    """A curve dict from a :class:`Result` (its columns) with a label and line style."""
    if not isinstance(result, Result):
        raise TypeError(
            f"result must be a micromech Result (what simulate returns), got a "
            f"{type(result).__name__}"
        )
    out = {k: np.asarray(v) for k, v in result.columns.items()}
    out["label"] = label
    out.update(style)
    return out


def _line(c):
    return {k: c[k] for k in ("color", "linestyle", "linewidth", "alpha", "marker") if k in c}


#: the formats :func:`save_figure` writes, by the path's suffix
FIGURE_FORMATS = ("png", "pdf", "svg")


def save_figure(fig: Figure, path) -> str:
    """Write ``fig`` at ``path`` in the format its suffix names (:data:`FIGURE_FORMATS`:
    .png, .pdf or .svg), whole or not at all (temp file + rename). Missing folders on
    the way are made, and removed again if the write fails."""
    if not isinstance(fig, Figure):
        raise TypeError(f"fig must be a matplotlib Figure, got a {type(fig).__name__}")
    path = os.fspath(path)
    fmt = os.path.splitext(path)[1].lower().lstrip(".")
    if fmt not in FIGURE_FORMATS:
        raise ValueError(
            f"path={path!r} is not allowed; the name must end in "
            f"{', '.join('.' + f for f in FIGURE_FORMATS)} (the format written)"
        )
    folder = os.path.dirname(os.path.abspath(path))
    made = []  # the folders this call makes, removed again if the write fails
    while not os.path.exists(folder):
        made.append(folder)
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        raise NotADirectoryError(
            errno.ENOTDIR, f"is not a folder, so {path!r} cannot be written", folder
        )

    def write(fh):
        with matplotlib.rc_context(STYLE):
            fig.savefig(fh, format=fmt)

    try:
        for d in reversed(made):
            os.mkdir(d)
        atomic_write(path, write, binary=True)
    except BaseException:
        for d in made:
            with contextlib.suppress(OSError):
                os.rmdir(d)
        raise
    return path


# --------------------------------------------------------------------------- triaxial


@_styled
def triaxial_figure(
    curves,
    title: str | None = None,
    legend_title: str | None = None,
    max_strain_pct: float | None = None,
) -> Figure:
    """Drained triaxial curves: q against eps_a (left) and eps_v against eps_a (right).

    The axes start at 0 and reach the curves' largest values (their smallest too where
    negative: extension), the strain axis to ``max_strain_pct`` if given."""
    curves = _check_curves("curves", curves, ("eps_axial_pct", "q_kPa", "eps_vol_pct"))
    _optional_positive("max_strain_pct", max_strain_pct)
    fig, axes = _figure(2, size=(10.5, 4.8))
    ax_q, ax_v = axes[0]
    for c in curves:
        ax_q.plot(c["eps_axial_pct"], c["q_kPa"], label=c["label"], **_line(c))
        ax_v.plot(c["eps_axial_pct"], c["eps_vol_pct"], **_line(c))
    ax_q.set(xlabel=EPS_A, ylabel=Q_KPA)
    ax_v.set(xlabel=EPS_A, ylabel=EPS_V)
    ax_v.axhline(0.0, color="k", linewidth=0.6)
    lo, hi = _span(curves, "eps_axial_pct")
    if max_strain_pct is not None:
        lo, hi = 0.0, float(max_strain_pct)
    for ax in (ax_q, ax_v):
        if hi > lo:
            ax.set_xlim(lo, hi)
    ax_q.set_ylim(bottom=_span(curves, "q_kPa")[0])
    # below the panels: inside, it would sit on some curve of a dense family
    ncol = min(len(curves), 3)
    fig.legend(title=legend_title, loc="outside lower center", ncol=ncol)
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- envelopes


@_styled
def envelope_figure(materials, title: str | None = None) -> Figure:
    """Peak states and fitted Mohr-Coulomb envelopes in the s-t plane.

    ``materials``: dicts with ``label``, ``s_kPa``, ``t_kPa`` (peak states), ``envelope``
    (:class:`~micromech.analysis.Envelope`) and optional ``color``. The fitted c and phi
    of each material are printed in the legend.
    """
    materials = _items("materials", materials, "material dicts")
    for i, m in enumerate(materials):
        if not isinstance(m, dict):
            raise TypeError(f"materials[{i}] must be a dict, got a {type(m).__name__}")
        missing = [k for k in ("label", "s_kPa", "t_kPa", "envelope") if k not in m]
        if missing:
            raise ValueError(
                f"materials[{i}] has no {', '.join(missing)}; each needs label, s_kPa, "
                "t_kPa and envelope"
            )
        if not isinstance(m["envelope"], Envelope):
            raise TypeError(
                f"materials[{i}]['envelope'] must be an analysis.Envelope (fit_envelope's), "
                f"got a {type(m['envelope']).__name__}"
            )
        s, t = _column(f"materials[{i}]['s_kPa']", m["s_kPa"]), m["t_kPa"]
        if _column(f"materials[{i}]['t_kPa']", t).size != s.size:
            raise ValueError(f"materials[{i}] has {s.size} s_kPa values but {np.size(t)} t_kPa")
    fig, axes = _figure(1, size=(7.0, 5.0))
    ax = axes[0, 0]
    s_max = max(float(np.nanmax(m["s_kPa"])) for m in materials) * 1.08
    if not s_max > 0:
        raise ValueError("the peak states' s_kPa are all <= 0: nothing to draw on s >= 0")
    s_line = np.linspace(0.0, s_max, 50)
    for m in materials:
        env = m["envelope"]
        lab = f"{m['label']}: c = {env.c_kpa:.0f} kPa, " + r"$\varphi$" + f" = {env.phi_deg:.1f}°"
        colour = m.get("color")
        ax.plot(
            s_line,
            env.a_kpa + s_line * math.tan(math.radians(env.alpha_deg)),
            color=colour,
            linestyle=m.get("linestyle", "-"),
            label=lab,
        )
        ax.plot(m["s_kPa"], m["t_kPa"], "o", color=colour, markersize=6)
    ax.set(
        xlabel=r"$s = (\sigma_1' + \sigma_3')/2$ (kPa)",
        ylabel=r"$t = (\sigma_1' - \sigma_3')/2$ (kPa)",
        xlim=(0, s_max),
    )
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper left", title=r"peak envelopes $t = c\,\cos\varphi + s\,\sin\varphi$")
    if title:
        ax.set_title(title)
    return fig


# --------------------------------------------------------------------------- stiffness


@_styled
def stiffness_decay_figure(curves, title: str | None = None) -> Figure:
    """Bender-element G / G0 (left) and bond ratio (right) against axial strain (log).

    A curve may carry ``onset_pct`` (strain where G starts to fall), marked with a dot,
    and ``bond_onset_pct`` (strain where the first bond breaks), a triangle. Only rows
    with eps_a > 0 appear on the log axis.
    """
    curves = _check_curves("curves", curves, ("eps_axial_pct", "G_MPa", "bond_ratio"))
    for i, c in enumerate(curves):
        g0 = float(np.asarray(c["G_MPa"], float).ravel()[0])
        if not 0 < g0 < math.inf:
            raise ValueError(
                f"curves[{i}] ({c['label']!r}) has G_MPa[0]={g0:g}; G / G0 needs a finite "
                "G0 > 0 (a result without G?)"
            )
        if not np.any(np.asarray(c["eps_axial_pct"], float) > 0):
            raise ValueError(
                f"curves[{i}] ({c['label']!r}) has no eps_axial_pct > 0 to draw on the log "
                "axis (an extension test?)"
            )
        for key in ("onset_pct", "bond_onset_pct"):
            if c.get(key) is not None:
                _number(f"curves[{i}][{key!r}]", c[key])
    fig, axes = _figure(2, size=(10.5, 4.8))
    ax_g, ax_b = axes[0]
    for c in curves:
        eps = np.asarray(c["eps_axial_pct"], float)
        keep = eps > 0
        g = np.asarray(c["G_MPa"], float)
        ratio = g / g[0]
        ax_g.semilogx(eps[keep], ratio[keep], label=c["label"], **_line(c))
        ax_b.semilogx(eps[keep], np.asarray(c["bond_ratio"])[keep], **_line(c))
        onset = c.get("onset_pct")
        if onset is not None and np.isfinite(onset):
            ax_g.plot(
                [onset], [np.interp(onset, eps, ratio)], "o", color=c.get("color"), markersize=5
            )
        onset = c.get("bond_onset_pct")
        if onset is not None and np.isfinite(onset):
            ax_b.plot([onset], [1.0], "v", color=c.get("color"), markersize=6)
    ax_g.set(xlabel=EPS_A + " (log scale)", ylabel=r"$G / G_0$ (bender element)")
    ax_b.set(xlabel=EPS_A + " (log scale)", ylabel=r"bond ratio mean($f_{ad}$) / $f_{ad}^0$")
    bond = [c.get("bond_onset_pct") for c in curves]
    if any(b is not None and np.isfinite(b) for b in bond):
        ax_b.text(
            0.03,
            0.04,
            r"triangles: first contact reaches $\rho_{max} = \delta_b$",
            transform=ax_b.transAxes,
            fontsize=8.5,
        )
    for ax in (ax_g, ax_b):
        ax.set_ylim(0, 1.08)
    ax_g.legend(loc="lower left", title="dots: G falls 1 % below G0")
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- cement content


@_styled
def cement_content_figure(
    zeta, c_kpa, c_fit, q_peak_kpa, q_fit, p_kpa: float, title: str | None = None
) -> Figure:
    """Cohesion (left) and peak deviator at ``p_kpa`` (right) against cement content,
    each with its straight-line fit (``LinearFit``) and r^2 in the legend."""
    z = _column("zeta", zeta)
    for name, y in (("c_kpa", c_kpa), ("q_peak_kpa", q_peak_kpa)):
        if _column(name, y).size != z.size:
            raise ValueError(f"zeta has {z.size} values but {name} has {np.size(y)}")
    for name, fit in (("c_fit", c_fit), ("q_fit", q_fit)):
        if not isinstance(fit, LinearFit):
            raise TypeError(
                f"{name} must be an analysis.LinearFit (linear_fit's), got a {type(fit).__name__}"
            )
    if not math.isfinite(_number("p_kpa", p_kpa)):
        raise ValueError(f"p_kpa={p_kpa!r} is not allowed; it must be a finite number")
    if not np.nanmax(z) > 0:
        raise ValueError("zeta has no value > 0: nothing to draw on zeta >= 0")
    fig, axes = _figure(2, size=(10.5, 4.8))
    zz = np.linspace(0.0, np.nanmax(z) * 1.08, 20)
    for ax, y, fit, ylab in (
        (axes[0, 0], c_kpa, c_fit, "cohesion c (kPa)"),
        (axes[0, 1], q_peak_kpa, q_fit, f"peak deviator q at σ3' = {p_kpa:.0f} kPa (kPa)"),
    ):
        ax.plot(z, y, "o", color="#1f77b4", label="simulations")
        ax.plot(
            zz,
            fit.slope * zz + fit.intercept,
            "-",
            color="#4d4d4d",
            label=f"fit: {fit.slope:.4g} ζ + {fit.intercept:.4g}, $r^2$ = {fit.r2:.3f}",
        )
        ax.set(xlabel=r"cement content $\zeta = e_0 - e_f$ (-)", ylabel=ylab, xlim=(0, zz[-1]))
        ax.legend(loc="upper left")
    if title:
        fig.suptitle(title)
    return fig


@_styled
def injection_figure(
    profile, distance_label: str = "distance from injection point (m)", title: str | None = None
) -> Figure:
    """Cement content, cohesion, friction angle and small-strain G against distance
    (an :class:`~micromech.analysis.InjectionProfile`)."""
    if not isinstance(profile, InjectionProfile):
        raise TypeError(
            "profile must be an analysis.InjectionProfile (injection_profile's), got a "
            f"{type(profile).__name__}"
        )
    props = profile.properties
    d = profile.distance
    fig, axes = _figure(2, 2, size=(10.0, 7.0), sharex=True)
    axes[0, 0].plot(d, props.zeta, "o-", color="#4d4d4d")
    axes[0, 0].set(ylabel=r"cement content $\zeta$ (-)")
    axes[0, 1].plot(d, props.c_kpa, "o-", color="#1f77b4")
    axes[0, 1].set(ylabel="cohesion c (kPa)")
    axes[1, 0].plot(d, props.phi_deg, "o-", color="#d62728")
    axes[1, 0].set(ylabel=r"friction angle $\varphi$ (°)", xlabel=distance_label)
    for j, p in enumerate(props.pressures_kpa):
        axes[1, 1].plot(
            d, props.G0_mpa[:, j], "o-", color=pressure_colour(p), label=f"σ3' = {p:.0f} kPa"
        )
    axes[1, 1].set(ylabel=r"small-strain $G_0$ (MPa)", xlabel=distance_label)
    axes[1, 1].legend(loc="best")
    for ax in axes.flat:
        # from 0, with room above the largest value: autoscaling's margin is 5 % of the
        # data's range, which on an axis from 0 is a sliver (phi from 40 to 41 deg put the
        # top point on the frame, its marker cut in half)
        ys = np.concatenate([np.asarray(line.get_ydata(), float) for line in ax.get_lines()])
        ys = ys[np.isfinite(ys)]
        top = float(ys.max()) if ys.size else 0.0
        ax.set_ylim(bottom=0, top=1.08 * top if top > 0 else None)
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- other views


@_styled
def critical_state_figure(
    curves, e_ref: float, p_ref_kpa: float, lambda_csl: float, title: str | None = None
) -> Figure:
    """Void ratio against p' (log) for each curve, with the critical state line
    e_c = e_ref - lambda ln(p' / p_ref) (eq. 8). Start points are squares, ends dots.
    Only rows with p' > 0 appear on the log axis."""
    curves = _check_curves("curves", curves, ("p_kPa", "void_ratio"))
    if not math.isfinite(_number("e_ref", e_ref)):
        raise ValueError(f"e_ref={e_ref!r} is not allowed; it must be a finite number")
    if not 0 < _number("p_ref_kpa", p_ref_kpa) < math.inf:
        raise ValueError(f"p_ref_kpa={p_ref_kpa!r} is not allowed; it must be finite and > 0")
    if not 0 <= _number("lambda_csl", lambda_csl) < math.inf:
        raise ValueError(f"lambda_csl={lambda_csl!r} is not allowed; it must be finite, >= 0")
    p_all = np.concatenate([np.asarray(c["p_kPa"], float).ravel() for c in curves])
    p_all = p_all[np.isfinite(p_all) & (p_all > 0)]
    if p_all.size == 0:
        raise ValueError("no curve has a p_kPa > 0 to draw on the log axis")
    fig, axes = _figure(1, size=(10.0, 5.0))
    ax = axes[0, 0]
    pp = np.geomspace(p_all.min() * 0.7, p_all.max() * 1.4, 50)
    ax.semilogx(
        pp,
        e_ref - lambda_csl * np.log(pp / p_ref_kpa),
        "k--",
        linewidth=1.2,
        label=r"critical state line $e_c(p')$, eq. 8",
    )
    for c in curves:
        p, e = np.asarray(c["p_kPa"]), np.asarray(c["void_ratio"])
        ax.semilogx(p, e, label=c["label"], **_line(c))
        ax.plot(p[:1], e[:1], "s", color=c.get("color"), markersize=5)
        ax.plot(p[-1:], e[-1:], "o", color=c.get("color"), markersize=5)
    ax.set(xlabel=r"mean effective stress $p'$ (kPa, log scale)", ylabel="void ratio e (-)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), title="squares: start, dots: end")
    if title:
        ax.set_title(title)
    return fig


@_styled
def sweep_figure(rows, title: str | None = None, max_strain_pct: float | None = None) -> Figure:
    """One row per swept parameter: q against eps_a (left) and G / G0 against eps_a (right).

    ``rows``: list of (parameter label, list of curves); each curve needs eps_axial_pct,
    q_kPa and G_MPa. Each row's strain axis reaches the largest strain of its curves
    (``max_strain_pct`` if given).
    """
    rows = _items("rows", rows, "(parameter label, curves) pairs")
    for i, row in enumerate(rows):
        if not isinstance(row, (list, tuple)) or len(row) != 2:
            raise TypeError(f"rows[{i}] must be a (parameter label, list of curves) pair")
        _check_curves(f"rows[{i}] curves", row[1], ("eps_axial_pct", "q_kPa", "G_MPa"))
    _optional_positive("max_strain_pct", max_strain_pct)
    n = len(rows)
    fig, axes = _figure(2, n, size=(10.0, 2.7 * n + 0.5))
    for i, (name, curves) in enumerate(rows):
        ax_q, ax_g = axes[i]
        colours = sequential_colours(len(curves))
        top = 1.08
        for c, col in zip(curves, colours, strict=True):
            eps = np.asarray(c["eps_axial_pct"], float)
            ax_q.plot(eps, c["q_kPa"], color=col, label=c["label"])
            g = np.asarray(c["G_MPa"], float)
            ratio = g / g[0]
            ax_g.semilogx(eps[eps > 0], ratio[eps > 0], color=col)
            top = max(top, 1.05 * float(np.nanmax(ratio)))
        ax_q.set(ylabel=Q_KPA)
        ax_q.set_xlim(0, max_strain_pct or _span(curves, "eps_axial_pct")[1] or None)
        ax_q.set_ylim(bottom=0)
        ax_g.set(ylabel=r"$G / G_0$", ylim=(0, top))
        ax_q.legend(title=name, loc="lower right", ncols=2)
        if i == n - 1:
            ax_q.set_xlabel(EPS_A)
            ax_g.set_xlabel(EPS_A + " (log scale)")
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- one result

P_KPA = r"mean effective stress $p'$ (kPa)"
SIGMA_A = r"axial effective stress $\sigma_a'$ (kPa)"
GAMMA = r"shear strain $\gamma = 2\,\varepsilon_{12}$ (%)"
TAU = r"shear stress $\tau = \sigma_{12}$ (kPa)"
SIGMA_N = r"normal effective stress $\sigma_{22}'$ (kPa)"
U_KPA = r"excess pore pressure $\Delta u$ (kPa)"
G_MPA = r"shear modulus $G$ (MPa, bender element)"
BOND = r"bond ratio mean($f_{ad}$) / $f_{ad}^0$ (-)"
VOID = "void ratio e (-)"


def _log(label: str) -> str:
    """An axis label for a log axis: ``... (kPa)`` -> ``... (kPa, log scale)``."""
    return label[:-1] + ", log scale)"


def _first_loading(x: np.ndarray) -> int:
    """The number of rows up to the first reversal of ``x`` (all where it never
    reverses): a stiffness decay is drawn for the first loading."""
    step = np.diff(x)
    scale = np.nanmax(np.abs(x), initial=0.0) * 1e-9
    moving = np.flatnonzero(np.abs(step) > scale)
    if moving.size == 0:
        return x.size
    back = np.flatnonzero(np.sign(step) * np.sign(step[moving[0]]) < 0)
    back = back[np.abs(step[back]) > scale]
    return x.size if back.size == 0 else int(back[0]) + 1


def _start_text(settings: dict) -> str:
    """e0 and the initial stress of a result's settings, as the summary gives them:
    ``e0 = 0.57, p0' = 100 kPa`` (an anisotropic start as its components)."""
    parts = []
    if isinstance(settings.get("e0"), (int, float)):
        parts.append(f"e0 = {settings['e0']:.4g}")
    try:
        s0 = [float(x) for x in str(settings["sigma0_kpa"]).split(",")]
    except (KeyError, ValueError):
        s0 = []
    if s0:
        normal, shear = s0[:3], s0[3:]
        if len(set(normal)) == 1 and not any(shear):
            parts.append(f"p0' = {normal[0]:.4g} kPa")
        else:
            parts.append(f"σ0' = {', '.join(f'{x:.4g}' for x in s0)} kPa")
    return ", ".join(parts)


def result_title(result, material: str | None = None) -> str:
    """A result's title: its scene, the ``material`` (a text, e.g. ``fontainebleau
    sand, clean``) if given, e0 and the initial stress (and the pore pressure where an
    undrained test's water cavitates, ``cavitation_kpa``)."""
    if not isinstance(result, Result):
        raise TypeError(f"result must be a micromech Result, got a {type(result).__name__}")
    start = _start_text(result.settings)
    head = f"{result.scene}: {material}" if material else result.scene
    text = f"{head}; {start}" if start else head
    cav = result.settings.get("cavitation_kpa")
    return text if cav is None else f"{text}; water cavitates at u = -{cav:g} kPa"


def _bonded(result) -> bool:
    """Grouted sand: fad0_n > 0 in the parameters (a hand-built result without them: a
    bond ratio other than 0, the clean-sand column)."""
    fad0 = result.params.get("fad0_n")
    if fad0 is not None:
        return float(fad0) > 0
    return bool(np.any(np.nan_to_num(np.asarray(result["bond_ratio"], float)) != 0))


def _result_panels(result) -> list[tuple]:
    """(x, y, x label, y label, log x, inverted y) of each panel of
    :func:`result_figure`, by the scene."""

    def col(name):
        if name not in result.columns:
            raise ValueError(
                f"this {result.scene!r} result has no {name!r} column, which its figure "
                f"needs; its columns: {', '.join(result.columns) or 'none'}"
            )
        return np.asarray(result.columns[name], float)

    bonded = _bonded(result)
    if result.scene in ("isotropic", "oedometer"):
        s, s_label = (
            (col("sigma_axial_kPa"), SIGMA_A)
            if result.scene == "oedometer"
            else (col("p_kPa"), P_KPA)
        )
        panels = [
            (s, col("void_ratio"), _log(s_label), VOID, True, False),
            (s, col("eps_axial_pct"), s_label, EPS_A + "  (+ compression, down)", False, True),
        ]
        if bonded:
            panels.append((s, col("bond_ratio"), _log(s_label), BOND, True, False))
        return panels
    if result.scene == "simple-shear":
        x, x_label, x_log = (
            2.0 * col("eps_12_pct"),
            GAMMA,
            r"shear strain $|\gamma|$ (%)",
        )
        tau, normal = col("sigma_12_kPa"), col("sigma_22_kPa")
        eps_v = col("eps_vol_pct")
        panels = [(x, tau, x_label, TAU, False, False)]
        if np.nanmax(np.abs(eps_v), initial=0.0) < 1e-9:  # constant volume: sigma_22 moves
            panels.append((x, normal, x_label, SIGMA_N, False, False))
        else:
            panels.append((x, eps_v, x_label, EPS_V, False, False))
        panels.append((normal, tau, SIGMA_N, TAU, False, False))
    else:
        x, x_label = col("eps_axial_pct"), EPS_A
        x_log = r"axial strain $|\varepsilon_a|$ (%)"
        q = col("q_kPa")
        panels = [(x, q, x_label, Q_KPA, False, False)]
        if result.settings.get("drained", True):
            panels.append((x, col("eps_vol_pct"), x_label, EPS_V, False, False))
        else:
            panels.append((x, col("u_kPa"), x_label, U_KPA, False, False))
            # its pore water cavitated (cavitation_kpa), and it drained from there
            ev = col("eps_vol_pct")
            if "cavitation_kpa" in result.settings and np.nanmax(np.abs(ev), initial=0) > 1e-9:
                panels.append((x, ev, x_label, EPS_V, False, False))
        panels.append((col("p_kPa"), q, P_KPA, Q_KPA, False, False))
    # on the log axis, the first loading (to the first reversal of the strain)
    n = _first_loading(x)
    x_log = _log(x_log if n == x.size else x_log[:-1] + ", first loading)")
    g = col("G_MPa")
    if np.any(np.isfinite(g[:n]) & (np.abs(x[:n]) > 0)):
        panels.append((np.abs(x[:n]), g[:n], x_log, G_MPA, True, False))
    if bonded:
        panels.append((np.abs(x[:n]), col("bond_ratio")[:n], x_log, BOND, True, False))
    return panels


@_styled
def result_figure(result, title: str | None = None) -> Figure:
    """One simulated test (a :class:`Result`) in the field's usual form, the panels by
    its scene:

    - isotropic, oedometer: void ratio against the (mean or axial) effective stress on a
      log axis, and axial strain against it (compression down);
    - simple shear: shear stress against shear strain gamma, the normal stress (constant
      volume) or volumetric strain against gamma, and the stress path tau against
      sigma_22';
    - every other scene (triaxial, constant p', unconfined, cyclic, mixed): q against
      axial strain, volumetric strain (drained) or excess pore pressure (undrained;
      and the volumetric strain where its pore water cavitated, ``cavitation_kpa``)
      against it, and the stress path q against p';

    then, but for isotropic and oedometer, the shear modulus G against |strain| (log
    axis, rows with strain != 0 up to the strain's first reversal: the first loading of
    a cyclic test) where G is in the result; and the bond ratio for grouted sand (on the
    same log axis, or the stress's). ``title`` (default :func:`result_title`) is the
    figure's; a run stopped early says so below it (its rows are those computed)."""
    if not isinstance(result, Result):
        raise TypeError(
            f"result must be a micromech Result (what simulate returns), got a "
            f"{type(result).__name__}"
        )
    panels = _result_panels(result)
    n = len(panels)
    ncols = 2 if n in (2, 4) else 3
    nrows = -(-n // ncols)
    fig, axes = _figure(ncols, nrows, size=(4.3 * ncols, 3.6 * nrows + 0.6))
    for ax in axes.flat[n:]:
        fig.delaxes(ax)
    colour = MATERIAL_COLOURS["intra-j-0.175" if _bonded(result) else "clean"]
    for ax, (x, y, x_label, y_label, log, down) in zip(axes.flat, panels, strict=False):
        keep = x > 0 if log else np.ones(x.shape, bool)
        few = {"marker": "o", "markersize": 4} if keep.sum() < 2 else {}
        ax.plot(x[keep], y[keep], color=colour, **few)
        if log:
            ax.set_xscale("log")
            # (under a decade, matplotlib labels the minor ticks too, over each other)
            ax.xaxis.set_minor_formatter(NullFormatter())
        if down:
            ax.invert_yaxis()
        ax.set(xlabel=x_label, ylabel=y_label)
    text = title if title is not None else result_title(result)
    if not result.ok:
        rows = len(next(iter(result.columns.values()), ()))
        text += f"\n{result.message.split(':')[0]}: the {rows} rows computed"
    fig.suptitle(text)
    return fig
