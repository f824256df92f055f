"""Twin experiment: synthetic grouted-sand data from known parameters, and its config.

Three drained triaxial compressions (100, 300, 800 kPa) of sand grouted with Intra-J
C/W 0.175 (:data:`micromech.params.INTRA_J`), dense (I_D 0.95, e0 0.5285), to 10 %
axial strain. The readings are q, eps_v and the bender-element G at ``points`` strains
evenly spaced from 0.1 % to 10 % (a usual laboratory record), each with Gaussian noise of
standard deviation ``noise`` times the series' largest magnitude (1 % by default, which
is also the default noise level of the objective). The data are simulated with the
settings of the fit (``steps``, Heun, the calibration's default rule axisym-32), so the
experiment tests the estimator and its uncertainty, not the time discretisation.

``write_twin(directory)`` writes ``tx100.csv``, ``tx300.csv``, ``tx800.csv`` and
``calibrate.toml`` (start 40 % off the truth, alternately above and below).
"""

from __future__ import annotations

import errno
import math
import os
from pathlib import Path

import jax
import numpy as np

from micromech import scenes
from micromech._atomic import atomic_write
from micromech.params import GROUT_NAMES, INTRA_J, PARAM_NAMES, check_value, material, to_public

from . import _checks
from .config import STRAIN_MARGIN
from .data import LabTest, write_csv
from .model import BatchedModel, TestSpec
from .objective import QUANTITIES

__all__ = ["E0", "P0_KPA", "TRUTH", "design_study", "twin_start", "twin_tests", "write_twin"]

P0_KPA = (100.0, 300.0, 800.0)
E0 = 0.5285  # I_D 0.95 on NE34 (e_min 0.51, e_max 0.88)
AXIAL_STRAIN_PCT = 10.0
COLUMNS = ("q_kPa", "eps_vol_pct", "G_MPa")
TRUTH = {n: to_public(material("fontainebleau", "intra-j-0.175"))[n] for n in GROUT_NAMES}
assert INTRA_J["intra-j-0.175"].fad0 == TRUTH["fad0_n"]


def twin_start(truth: dict | None = None, off: float = 0.4) -> dict[str, float]:
    """Starting values ``off`` away from the truth, alternately above and below.

    ``truth`` maps public names to values in their ranges (default :data:`TRUTH`);
    ``off`` is a fraction from 0 to below 1 (at 1 the values below would be 0)."""
    truth = TRUTH if truth is None else truth
    if not isinstance(truth, dict):
        raise TypeError(
            f"truth must be a dict of public name -> value, got a {type(truth).__name__}"
        )
    try:
        truth = {n: check_value(n, v) for n, v in truth.items()}
    except ValueError as exc:
        raise ValueError(f"truth: {exc}") from None
    if not (_checks.is_number(off) and 0.0 <= off < 1.0):
        raise ValueError(f"off={off!r} is not allowed; it must be a number from 0 to below 1")
    return {
        n: v * (1.0 + off if i % 2 == 0 else 1.0 - off) for i, (n, v) in enumerate(truth.items())
    }


def twin_tests(
    *,
    steps: int = 400,
    points: int = 100,
    noise: float = 0.01,
    seed: int = 0,
    p0_kpa=P0_KPA,
    strains_pct=None,
    scheme: str = "heun",
) -> list[LabTest]:
    """Noisy synthetic tests (see the module docstring); float64 inside.

    ``points`` (1 to :data:`micromech.scenes.MAX_STEPS`) readings from 0.1 % to 10 %, or
    the strains ``strains_pct`` (within 0 to 10 %, the simulated compression); ``noise``
    (>= 0) a fraction of each series' largest magnitude; ``seed`` a whole number >= 0;
    ``p0_kpa`` one or more confining stresses, one test each (named ``tx<p0>``)."""
    points = _checks.whole("points", points, 1, scenes.MAX_STEPS)
    if not (_checks.is_number(noise) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise={noise!r} is not allowed; it must be a finite number >= 0")
    seed = _checks.whole("seed", seed, 0)
    shape_ok = not isinstance(p0_kpa, (str, bytes)) and np.ndim(p0_kpa) == 1
    if not shape_ok or len(p0_kpa) == 0 or not all(_checks.is_number(p) for p in p0_kpa):
        raise ValueError(
            f"p0_kpa={p0_kpa!r} is not allowed; it must be a sequence of one or more "
            "confining stresses (kPa), e.g. (100.0, 300.0)"
        )
    names = [f"tx{p:g}" for p in p0_kpa]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ValueError(
                f"p0_kpa={list(p0_kpa)!r} is not allowed: two tests would be named {n}"
            )
    mat = material("fontainebleau", "intra-j-0.175")
    if strains_pct is None:
        strains = np.linspace(0.1, AXIAL_STRAIN_PCT, points)
    else:
        strains = _strains(strains_pct)
    rng = np.random.default_rng(seed)
    sim_strain = AXIAL_STRAIN_PCT * (1.0 + STRAIN_MARGIN)  # as the config's default
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, sim_strain, steps=steps), E0)
        for p in p0_kpa
    ]
    with jax.enable_x64(True):
        model = BatchedModel(specs, mat, (), scheme=scheme)
        obs = model.observe(np.zeros(0))
    tests = []
    for spec, p0, o in zip(specs, p0_kpa, obs, strict=True):
        if int(o["status"][-1]) != 0:
            raise RuntimeError(f"twin simulation {spec.name} failed (status {o['status'][-1]})")
        x = 100.0 * np.asarray(o["eps_axial"])
        cols = {"eps_axial_pct": strains}
        for c in COLUMNS:
            key, factor = QUANTITIES[c]
            y = np.interp(strains, x, factor * np.asarray(o[key]))
            cols[c] = y + noise * np.max(np.abs(y)) * rng.standard_normal(y.shape)
        meta = {
            "p0_kpa": float(p0),
            "e0": E0,
            "source": "micromech twin experiment",
            "truth": " ".join(f"{k}={v:g}" for k, v in TRUTH.items()),
            "noise_fraction": noise,
            "seed": seed,
            "steps": steps,
        }
        tests.append(LabTest(spec.name, cols, meta))
    return tests


def _strains(strains_pct) -> np.ndarray:
    """Reading strains within the simulated compression (interpolation there clamped
    past its end: readings at 20 % repeated the q of 10.3 %)."""
    try:
        strains = np.asarray(strains_pct, float)
    except (TypeError, ValueError):
        raise ValueError(f"strains_pct={strains_pct!r} must be numbers (axial strain, %)") from None
    if strains.ndim != 1 or strains.size == 0:
        raise ValueError(
            f"strains_pct has the shape {strains.shape}; it must be a 1-d sequence of one or "
            "more axial strains (%)"
        )
    bad = np.flatnonzero(~((strains >= 0.0) & (strains <= AXIAL_STRAIN_PCT)))
    if bad.size:
        raise ValueError(
            f"strains_pct[{bad[0]}]={strains[bad[0]]:g} is not allowed; the readings must lie "
            f"within [0, {AXIAL_STRAIN_PCT:g}] % (the twin's compression)"
        )
    return strains


def _toml_float(x: float) -> str:
    """``x`` for the TOML file, at 12 significant digits: the start 1.4 x 0.01 is written
    0.014, not 0.013999999999999999 (the float's repr); 12 digits keep it within 1e-12."""
    return repr(float(f"{float(x):.12g}"))


def write_twin(
    directory: str | os.PathLike,
    *,
    steps: int = 400,
    points: int = 100,
    noise: float = 0.01,
    seed: int = 0,
    max_iter: int = 30,
    fit=GROUT_NAMES,
    scheme: str = "heun",
) -> Path:
    """Write the twin data and ``calibrate.toml`` into ``directory`` (made if missing);
    return the TOML path. ``fit``: distinct public names; ``max_iter`` >= 1."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise NotADirectoryError(
            errno.ENOTDIR,
            "is not a directory: write_twin writes the twin's CSV files and calibrate.toml "
            "into a directory (made if missing)",
            str(directory),
        )
    fit = _checks.names("fit", fit, PARAM_NAMES)
    max_iter = _checks.whole("max_iter", max_iter, 1)
    tests = twin_tests(steps=steps, points=points, noise=noise, seed=seed, scheme=scheme)
    directory.mkdir(parents=True, exist_ok=True)
    start = twin_start()
    lines = [
        "# Twin experiment: data simulated from Intra-J C/W 0.175 (truth in the CSV headers)",
        "# with 1 % noise; the start is 40 % off the truth. Run:",
        "#   micromech calibrate calibrate.toml --out result.json --plots plots",
        'material = "fontainebleau"',
        f"fit = [{', '.join(repr(n).replace(chr(39), chr(34)) for n in fit)}]",
        "",
        "[grout]",
        *[f"{n} = {_toml_float(v)}" for n, v in start.items()],
        "",
        "[options]",
        'optimiser = "lm"',
        f"max_iter = {max_iter}",
        f"scheme = {scheme!r}".replace("'", '"'),
        "profile_steps = 3",
    ]
    for t in tests:
        write_csv(directory / f"{t.name}.csv", t)
        lines += [
            "",
            "[[tests]]",
            'scene = "drained-triaxial"',
            f"p0_kpa = {_toml_float(t.meta['p0_kpa'])}",
            f"e0 = {_toml_float(t.meta['e0'])}",
            f'data = "{t.name}.csv"',
            f"columns = {list(COLUMNS)!r}".replace("'", '"'),
            f"steps = {steps}",
        ]
    path = directory / "calibrate.toml"
    atomic_write(path, lambda fh: fh.write("\n".join(lines) + "\n"))
    return path


DESIGNS = {
    "base": ("base",),
    "+ dense small-strain G": ("base", "dense small-strain G"),
    "+ extension": ("base", "extension"),
    "+ unconfined": ("base", "unconfined"),
    "all": ("base", "dense small-strain G", "extension", "unconfined"),
}


def design_study(*, steps: int = 400, scheme: str = "heun", noise: float = 0.01) -> dict:
    """Standard deviations of log(parameter) at the truth for several test programmes.

    The Fisher information ``J^T J`` of each programme, with residuals normalised by
    ``noise`` times each series' largest value, is inverted (pseudo-inverse): the result is
    what a calibration on noise-only data would report. One compiled program evaluates
    the superset of readings; each design is a subset of its rows:

    * ``base``: q, eps_v, G at 100 strains from 0.1 % to 10 %, 100/300/800 kPa (the twin);
    * ``dense small-strain G``: bender G at 30 strains from 0.001 % to 0.1 % in each test;
    * ``extension``: drained extension at 300 kPa, q, eps_v, G at 40 strains to -0.04 %
      (the model stops at about -0.05 % since e2cbe7d, when a contact goes into tension);
    * ``unconfined``: unconfined compression, q and G at 50 strains to 1 %.

    Returns
    -------
    dict
        ``names``, ``std_log`` {design: (P,) array}, ``singular_values`` {design: (P,)},
        ``status`` (final status of each simulated test).
    """
    from .objective import Objective, Series
    from .transforms import Transform

    names = list(TRUTH)
    mat = material("fontainebleau", "intra-j-0.175")
    sim = AXIAL_STRAIN_PCT * (1.0 + STRAIN_MARGIN)
    specs = [TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, sim, steps=steps), E0) for p in P0_KPA]
    # Drained extension of the grouted sand stops at about -0.05 % (a contact goes into
    # tension beyond its adhesion; the static hypothesis cannot carry it): read to -0.04 %.
    specs += [
        TestSpec("ext300", scenes.drained_triaxial(300.0, -0.045, steps=steps), E0),
        TestSpec("ucs", scenes.unconfined(1.0 * 1.03, steps=steps), E0),
    ]
    groups: dict[str, list[int]] = {g: [] for g in DESIGNS["all"]}
    series: list[Series] = []

    def add(group, test, quantity, strains):
        groups[group].append(len(series))
        series.append(Series(test, quantity, strains, np.ones(len(strains)), sigma=1.0))

    for t in range(len(P0_KPA)):
        for q in COLUMNS:
            add("base", t, q, np.linspace(0.1, AXIAL_STRAIN_PCT, 100))
        add("dense small-strain G", t, "G_MPa", np.geomspace(0.001, 0.1, 30))
    for q in COLUMNS:
        add("extension", 3, q, -np.linspace(0.002, 0.04, 40))
    for q in ("q_kPa", "G_MPa"):
        add("unconfined", 4, q, np.linspace(0.01, 1.0, 50))
    with jax.enable_x64(True):
        model = BatchedModel(specs, mat, names, scheme=scheme)
        obj = Objective(model, series, Transform.for_names(names))
        ev = obj.evaluate(obj.transform.to_z([TRUTH[n] for n in names]))
    if not ev.finite:
        raise RuntimeError(f"design study: {obj.failure(ev)}")
    rows = []
    for s, part in zip(
        series, np.split(ev.J, np.cumsum([len(x) for x in series])[:-1]), strict=True
    ):
        path = ev.paths[s.test]
        y = np.interp(s.sign * s.strain_pct, s.sign * path["eps_axial_pct"], path[s.quantity])
        rows.append(part / (noise * np.max(np.abs(y))))
    std, sv = {}, {}
    for label, parts in DESIGNS.items():
        J = np.concatenate([rows[i] for g in parts for i in groups[g]])
        sv[label] = np.linalg.svd(J, compute_uv=False)
        std[label] = np.sqrt(np.maximum(np.diag(np.linalg.pinv(J.T @ J, rcond=1e-15)), 0.0))
    return {
        "names": names,
        "std_log": std,
        "singular_values": sv,
        "status": {s.name: int(c) for s, c in zip(specs, ev.status, strict=True)},
    }


def main(argv=None) -> int:
    """``python -m calibrate.twin [--write DIR] [--design] [--steps N]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m calibrate.twin", description=__doc__)
    parser.add_argument("--write", metavar="DIR", help="write the twin data and config")
    parser.add_argument("--design", action="store_true", help="print the design study")
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args(argv)
    try:
        if args.write:
            print(f"wrote {write_twin(args.write, steps=args.steps)}")
        out = design_study(steps=args.steps) if args.design else None
    except (ValueError, OSError) as exc:  # (no traceback for a bad --steps or --write)
        parser.error(str(exc))
    if out is not None:
        print("std of log(parameter) at the truth, 1 % noise; status", out["status"])
        print("| design | " + " | ".join(out["names"]) + " |")
        print("|---" * (len(out["names"]) + 1) + "|")
        for label, std in out["std_log"].items():
            print(f"| {label} | " + " | ".join(f"{v:.3g}" for v in std) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
