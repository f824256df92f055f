"""Figures of a calibration and of a sensitivity study (matplotlib, no pyplot state).

Every function takes plain arrays or result dicts and returns a
:class:`matplotlib.figure.Figure` (draw it in a notebook, or ``fig.savefig(path)``);
:func:`save_calibration_plots` writes the standard set for ``--plots DIR``.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from micromech._atomic import atomic_write

__all__ = [
    "fit_tests",
    "plot_correlation",
    "plot_fit",
    "plot_path_sensitivity",
    "plot_sensitivity_map",
    "plot_singular_values",
    "save_calibration_plots",
]

LABELS = {
    "q_kPa": "q (kPa)",
    "eps_vol_pct": "volumetric strain (%, contraction > 0)",
    "G_MPa": "bender G (MPa)",
    "p_kPa": "p' (kPa)",
    "u_kPa": "u (kPa)",
    "void_ratio": "void ratio e",
    "stress_ratio": "q / p'",
    "bond_ratio": "bond ratio",
}


#: a data series of at most this many readings is drawn as open circles over the model
#: line (dots, as for a dense record, hide under it)
SPARSE_READINGS = 20


def _label(q: str) -> str:
    return LABELS.get(q, q)


def _names(name: str, names) -> list[str]:
    """A non-empty list of strings (one string is refused: it is no list of names)."""
    if isinstance(names, str) or not isinstance(names, (list, tuple)):
        raise TypeError(f"{name}={names!r} is not allowed; it must be a list of names")
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{name}={names!r} is not allowed; it must be a non-empty list of names")
    return list(names)


def _array(name: str, values, shape: tuple) -> np.ndarray:
    """``values`` as a float array of ``shape`` (None: any length there)."""
    try:
        a = np.asarray(values, float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} is not allowed; it must be an array of numbers") from None
    if a.ndim != len(shape) or any(
        n is not None and k != n for k, n in zip(a.shape, shape, strict=True)
    ):
        want = " x ".join("n" if n is None else str(n) for n in shape)
        raise ValueError(f"{name} has shape {a.shape}; it must be {want}")
    return a


def plot_fit(tests: list[dict], quantities: list[str], *, title: str = "") -> Figure:
    """Data (points) and model (lines) of several tests, one panel per quantity.

    One colour per test; the legend (first panel) says which marks are data and which
    model, then names each test's colour.

    Parameters
    ----------
    tests : list of dict
        Each ``{"name": str, "data": {col: array, "eps_axial_pct": array},
        "model": {col: array, "eps_axial_pct": array}}``.
    quantities : list of str
        Columns to draw; each must be in some test's data or model.
    """
    quantities = _names("quantities", quantities)
    if not isinstance(tests, (list, tuple)) or not tests:
        raise ValueError(
            "tests must be a non-empty list of test dicts, got "
            + ("an empty one" if isinstance(tests, (list, tuple)) else f"a {type(tests).__name__}")
        )
    for i, t in enumerate(tests):
        if not isinstance(t, dict) or not isinstance(t.get("name"), str):
            raise ValueError(f"tests[{i}] must be a dict with a 'name' (a string)")
        for part in ("data", "model"):
            cols = t.get(part, {})
            if not isinstance(cols, dict):
                raise ValueError(f"tests[{i}]['{part}'] must be a dict of columns")
            drawn = [q for q in quantities if q in cols]
            if drawn and "eps_axial_pct" not in cols:
                raise ValueError(f"tests[{i}]['{part}'] has {drawn[0]} but no eps_axial_pct")
            if drawn:
                x = _array(f"tests[{i}]['{part}']['eps_axial_pct']", cols["eps_axial_pct"], (None,))
                for q in drawn:
                    _array(f"tests[{i}]['{part}'][{q!r}]", cols[q], x.shape)
    for q in quantities:
        if not any(q in t.get(part, {}) for t in tests for part in ("data", "model")):
            raise ValueError(f"quantity {q!r} is in no test's data or model: nothing to draw")
    n = len(quantities)
    fig = Figure(figsize=(4.2 * n, 3.4), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    colours = [f"C{i % 10}" for i in range(len(tests))]
    has_data = has_model = False
    for ax, q in zip(axes, quantities, strict=True):
        for t, c in zip(tests, colours, strict=True):
            d, m = t.get("data", {}), t.get("model", {})
            if q in d:
                # (a few readings, bender G at some strains, as open circles over the model
                # line: as the dots of a dense record they were hidden under it)
                if np.count_nonzero(np.isfinite(np.asarray(d[q], float))) <= SPARSE_READINGS:
                    style = {"marker": "o", "ms": 4.5, "mfc": "white", "mew": 1.2, "zorder": 3}
                else:
                    style = {"marker": ".", "ms": 2.5, "alpha": 0.6}
                ax.plot(d["eps_axial_pct"], d[q], ls="none", color=c, **style)
                has_data = True
            if q in m:
                ax.plot(m["eps_axial_pct"], m[q], "-", lw=1.4, color=c)
                has_model = True
        ax.set_xlabel("axial strain (%)")
        ax.set_ylabel(_label(q))
        ax.grid(alpha=0.3)
    # the legend: what is data (markers) and what model (lines), in grey, then the colour
    # of each test (a test's dots and line share it: one entry per test named neither)
    grey = "0.35"
    handles = []
    if has_data:
        handles.append(Line2D([], [], ls="none", marker="o", ms=4, color=grey, label="data"))
    if has_model:
        handles.append(Line2D([], [], ls="-", lw=1.4, color=grey, label="model"))
    handles += [Patch(color=c, label=t["name"]) for t, c in zip(tests, colours, strict=True)]
    axes[0].legend(handles=handles, fontsize=7, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_correlation(correlation: dict) -> Figure:
    """The correlation matrix of a result (``{"names": [...], "matrix": [[...]]}``)."""
    if not isinstance(correlation, dict) or not {"names", "matrix"} <= set(correlation):
        raise ValueError("correlation must be a dict with 'names' and 'matrix' (a result's)")
    names = _names("correlation['names']", correlation["names"])
    rows = correlation["matrix"]
    if not isinstance(rows, (list, tuple)) or not all(isinstance(r, (list, tuple)) for r in rows):
        raise ValueError("correlation['matrix'] must be a list of rows (lists of numbers)")
    m = _array(
        "correlation['matrix']",
        [[np.nan if v is None else v for v in row] for row in rows],
        (len(names), len(names)),
    )
    fig = Figure(figsize=(1.0 + 0.8 * len(names), 0.6 + 0.7 * len(names)), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(m, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
    ax.set_yticks(range(len(names)), names)
    for i in range(len(names)):
        for j in range(len(names)):
            text = "n/a" if not np.isfinite(m[i, j]) else f"{m[i, j]:.2f}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, shrink=0.8, label="correlation")
    return fig


def plot_singular_values(identifiability: dict, *, weak: float | None = None) -> Figure:
    """Standard deviation along each singular direction (log scale), weak ones marked.

    The dashed line is at ``weak`` if given, else at the result's own weak threshold."""
    dirs = identifiability.get("directions") if isinstance(identifiability, dict) else None
    if not isinstance(dirs, (list, tuple)) or not dirs:
        raise ValueError(
            "identifiability must be a dict with a non-empty 'directions' list (a result's)"
        )
    if weak is not None and not (
        isinstance(weak, (int, float)) and not isinstance(weak, bool) and 0 < weak < np.inf
    ):
        raise ValueError(f"weak={weak!r} is not allowed; it must be None or finite and > 0")
    std = np.array([np.inf if d["std"] is None else d["std"] for d in dirs], float)
    fig = Figure(figsize=(5.5, 3.2), layout="constrained")
    ax = fig.subplots()
    shown = np.where(np.isfinite(std), std, np.nanmax(np.where(np.isfinite(std), std, 1)) * 10)
    ax.bar(range(len(std)), shown, color=["C3" if "words" in d else "C0" for d in dirs])
    ax.set_yscale("log")
    ax.set_xticks(range(len(std)), [f"v{k + 1}" for k in range(len(std))])
    ax.set_ylabel("std along direction (z units)")
    thr = dict(identifiability.get("thresholds", {}))
    if weak is not None:
        thr["weak"] = weak
    for key, style in (("weak", "--"), ("unidentifiable", ":")):
        if key in thr:
            ax.axhline(thr[key], color="k", ls=style, lw=0.8, label=f"{key} ({thr[key]:g})")
    ax.legend(fontsize=7, frameon=False)
    ax.set_title("poorly constrained directions in red", fontsize=9)
    return fig


def plot_sensitivity_map(
    matrix, tests: list[str], params: list[str], *, title: str = "normalised sensitivity"
) -> Figure:
    """Test x parameter map of sensitivities (see :func:`calibrate.sensitivity.sensitivity_map`)."""
    tests, params = _names("tests", tests), _names("params", params)
    m = _array("matrix", matrix, (len(tests), len(params)))
    fig = Figure(figsize=(1.5 + 0.9 * len(params), 0.8 + 0.45 * len(tests)), layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(np.log10(np.maximum(m, 1e-6)), cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(params)), params, rotation=45, ha="right")
    ax.set_yticks(range(len(tests)), tests)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            ax.text(j, i, f"{m[i, j]:.2g}", ha="center", va="center", fontsize=7, color="w")
    fig.colorbar(im, ax=ax, label="log10 sensitivity")
    ax.set_title(title, fontsize=9)
    return fig


def plot_path_sensitivity(strain_pct, sens: dict, params: list[str], *, title: str = "") -> Figure:
    """d(quantity)/d log(parameter) along the path, one panel per quantity."""
    params = _names("params", params)
    x = _array("strain_pct", strain_pct, (None,))
    if not isinstance(sens, dict) or not sens:
        raise ValueError("sens must be a non-empty dict: quantity -> (rows x params) array")
    for q, v in sens.items():
        _array(f"sens[{q!r}]", v, (x.size, len(params)))
    quantities = list(sens)
    fig = Figure(figsize=(4.2 * len(quantities), 3.3), layout="constrained")
    axes = fig.subplots(1, len(quantities), squeeze=False)[0]
    for ax, q in zip(axes, quantities, strict=True):
        s = np.asarray(sens[q])
        for j, p in enumerate(params):
            ax.plot(strain_pct, s[:, j], label=p)
        ax.set_xscale("symlog", linthresh=0.01)
        ax.set_xlabel("axial strain (%)")
        ax.set_ylabel(f"d {_label(q)} / d log(param)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def _png(fig: Figure, dpi: int) -> bytes:
    """``fig`` as PNG (written by :func:`save_calibration_plots`, whole or not at all)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def fit_tests(problem, ev) -> list[dict]:
    """The ``tests`` of :func:`plot_fit` for a calibration: each test of
    ``problem.config`` (:func:`calibrate.cli.build_problem`) with its data, the columns it
    compares, and the model's path at the evaluation ``ev`` (of ``problem.objective``,
    e.g. :func:`calibrate.cli.evaluate_result` of a result document)."""
    tests = []
    for i, t in enumerate(problem.config.tests):
        data = {"eps_axial_pct": t.data.strain, **{c: t.data.columns[c] for c in t.columns}}
        tests.append({"name": t.name, "data": data, "model": ev.paths[i]})
    return tests


def save_calibration_plots(problem, ev, doc: dict, directory: str | os.PathLike) -> list[Path]:
    """Write fit (all tests), correlation and singular-value figures to ``directory``;
    each file whole or not at all. Every figure is drawn before the first is written, so
    one that cannot be drawn leaves the earlier run's figures there as they were."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    cfg = problem.config
    tests = fit_tests(problem, ev)
    quantities: list[str] = []
    for t in cfg.tests:
        quantities += [c for c in t.columns if c not in quantities]
    figures = [("fit.png", plot_fit(tests, quantities, title=f"loss {doc['loss']:.4g}"), 120)]
    # (each test's figure its own columns: a test without one of the others' had no data
    # or model to draw)
    figures += [
        (f"fit_{test.name}.png", plot_fit([t], list(test.columns), title=test.name), 110)
        for test, t in zip(cfg.tests, tests, strict=True)
    ]
    figures.append(("correlation.png", plot_correlation(doc["correlation"]), 120))
    figures.append(("singular_values.png", plot_singular_values(doc["identifiability"]), 120))
    pngs = [(directory / name, _png(fig, dpi)) for name, fig, dpi in figures]
    for path, png in pngs:
        atomic_write(path, lambda fh, png=png: fh.write(png), binary=True)
    return [path for path, _ in pngs]
