"""Figures in one style: compression positive, strains in %, stresses in kPa.

Only matplotlib. Figures are built as :class:`matplotlib.figure.Figure` objects, not
through ``pyplot``, so this module needs no display, never changes the global backend
and never calls ``plt.show``: save them with :func:`save_figure` (atomic PNG) or let a
notebook display them. Every function returns the figure.

A *curve* is a dict with ``label`` and the columns it needs, in user units
(``eps_axial_pct``, ``q_kPa``, ``eps_vol_pct``, ``G_MPa``, ``bond_ratio``, ``p_kPa``,
``void_ratio``) and optional ``color``, ``linestyle``; :func:`curve` makes one from a
:class:`~micromech.observables.Result`.
"""

from __future__ import annotations

import functools
import math
import os

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from ._atomic import atomic_write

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
    if float(p_kpa) in PRESSURE_COLOURS:
        return PRESSURE_COLOURS[float(p_kpa)]
    cycle = ["#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22"]
    return cycle[int(p_kpa) % len(cycle)]


def sequential_colours(n: int, cmap: str = "viridis"):
    """n colours from a sequential colour map (dark to light stops short of yellow)."""
    cm = matplotlib.colormaps[cmap]
    return [cm(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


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


def curve(result, label: str, **style) -> dict:
    """A curve dict from a :class:`Result` (its columns) with a label and line style."""
    out = {k: np.asarray(v) for k, v in result.columns.items()}
    out["label"] = label
    out.update(style)
    return out


def _line(c):
    return {k: c[k] for k in ("color", "linestyle", "linewidth", "alpha", "marker") if k in c}


def save_figure(fig: Figure, path) -> str:
    """Write ``fig`` as PNG at ``path``, whole or not at all (temp file + rename)."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    def write(fh):
        with matplotlib.rc_context(STYLE):
            fig.savefig(fh, format="png")

    atomic_write(path, write, binary=True)
    return path


# --------------------------------------------------------------------------- triaxial


@_styled
def triaxial_figure(
    curves,
    title: str | None = None,
    legend_title: str | None = None,
    max_strain_pct: float | None = None,
) -> Figure:
    """Drained triaxial curves: q against eps_a (left) and eps_v against eps_a (right)."""
    fig, axes = _figure(2, size=(10.5, 4.8))
    ax_q, ax_v = axes[0]
    for c in curves:
        ax_q.plot(c["eps_axial_pct"], c["q_kPa"], label=c["label"], **_line(c))
        ax_v.plot(c["eps_axial_pct"], c["eps_vol_pct"], **_line(c))
    ax_q.set(xlabel=EPS_A, ylabel=Q_KPA)
    ax_v.set(xlabel=EPS_A, ylabel=EPS_V)
    ax_v.axhline(0.0, color="k", linewidth=0.6)
    for ax in (ax_q, ax_v):
        ax.set_xlim(0, max_strain_pct or max(float(np.max(c["eps_axial_pct"])) for c in curves))
    ax_q.set_ylim(bottom=0)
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
    fig, axes = _figure(1, size=(7.0, 5.0))
    ax = axes[0, 0]
    s_max = max(float(np.max(m["s_kPa"])) for m in materials) * 1.08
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

    A curve may carry ``onset_pct`` (strain where G starts to fall), marked with a dot.
    """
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
    if any(np.isfinite(c.get("bond_onset_pct", np.nan)) for c in curves):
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
    fig, axes = _figure(2, size=(10.5, 4.8))
    z = np.asarray(zeta, float)
    zz = np.linspace(0.0, z.max() * 1.08, 20)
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
        ax.set_ylim(bottom=0)
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------- other views


@_styled
def critical_state_figure(
    curves, e_ref: float, p_ref_kpa: float, lambda_csl: float, title: str | None = None
) -> Figure:
    """Void ratio against p' (log) for each curve, with the critical state line
    e_c = e_ref - lambda ln(p' / p_ref) (eq. 8). Start points are squares, ends dots."""
    fig, axes = _figure(1, size=(10.0, 5.0))
    ax = axes[0, 0]
    p_all = np.concatenate([np.asarray(c["p_kPa"], float) for c in curves])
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
    q_kPa and G_MPa.
    """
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
        ax_q.set_xlim(0, max_strain_pct or float(np.max(eps)))
        ax_q.set_ylim(bottom=0)
        ax_g.set(ylabel=r"$G / G_0$", ylim=(0, top))
        ax_q.legend(title=name, loc="lower right", ncols=2)
        if i == n - 1:
            ax_q.set_xlabel(EPS_A)
            ax_g.set_xlabel(EPS_A + " (log scale)")
    if title:
        fig.suptitle(title)
    return fig
