"""Twin experiment: synthetic grouted-sand data from known parameters, and its config.

Three drained triaxial compressions (100, 300, 800 kPa) of sand grouted with Intra-J
C/W 0.175 (:data:`micromech.params.INTRA_J`), dense (I_D 0.95, e0 0.5285), to 10 %
axial strain. The readings are q, eps_v and the bender-element G at ``points`` strains
evenly spaced from 0.1 % to 10 % (a usual laboratory record), each with Gaussian noise of
standard deviation ``noise`` times the series' largest magnitude (1 % by default, which
is also the default noise level of the objective). The data are simulated with the
settings of the fit (``steps``, Heun, axisym-12), so the experiment tests the estimator
and its uncertainty, not the time discretisation.

``write_twin(directory)`` writes ``tx100.csv``, ``tx300.csv``, ``tx800.csv`` and
``calibrate.toml`` (start 40 % off the truth, alternately above and below).
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np

from micromech import scenes
from micromech.params import GROUT_NAMES, INTRA_J, material, to_public

from .config import STRAIN_MARGIN
from .data import LabTest, write_csv
from .model import BatchedModel, TestSpec
from .objective import QUANTITIES

__all__ = ["P0_KPA", "TRUTH", "twin_start", "twin_tests", "write_twin"]

P0_KPA = (100.0, 300.0, 800.0)
E0 = 0.5285  # I_D 0.95 on NE34 (e_min 0.51, e_max 0.88)
AXIAL_STRAIN_PCT = 10.0
COLUMNS = ("q_kPa", "eps_vol_pct", "G_MPa")
TRUTH = {n: to_public(material("fontainebleau", "intra-j-0.175"))[n] for n in GROUT_NAMES}
assert INTRA_J["intra-j-0.175"].fad0 == TRUTH["fad0_n"]


def twin_start(truth: dict | None = None, off: float = 0.4) -> dict[str, float]:
    """Starting values ``off`` away from the truth, alternately above and below."""
    truth = truth or TRUTH
    return {
        n: v * (1.0 + off if i % 2 == 0 else 1.0 - off) for i, (n, v) in enumerate(truth.items())
    }


def twin_tests(
    *,
    steps: int = 200,
    points: int = 100,
    noise: float = 0.01,
    seed: int = 0,
    p0_kpa=P0_KPA,
    strains_pct=None,
    scheme: str = "heun",
) -> list[LabTest]:
    """Noisy synthetic tests (see the module docstring); float64 inside."""
    mat = material("fontainebleau", "intra-j-0.175")
    strains = (
        np.linspace(0.1, AXIAL_STRAIN_PCT, points)
        if strains_pct is None
        else np.asarray(strains_pct, float)
    )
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


def write_twin(
    directory: str | os.PathLike,
    *,
    steps: int = 200,
    points: int = 100,
    noise: float = 0.01,
    seed: int = 0,
    max_iter: int = 30,
    fit=GROUT_NAMES,
    scheme: str = "heun",
) -> Path:
    """Write the twin data and ``calibrate.toml`` into ``directory``; return the TOML path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tests = twin_tests(steps=steps, points=points, noise=noise, seed=seed, scheme=scheme)
    start = twin_start()
    lines = [
        "# Twin experiment: data simulated from Intra-J C/W 0.175 (truth in the CSV headers)",
        "# with 1 % noise; the start is 40 % off the truth. Run:",
        "#   micromech calibrate calibrate.toml --out result.json --plots plots",
        'material = "fontainebleau"',
        f"fit = [{', '.join(repr(n).replace(chr(39), chr(34)) for n in fit)}]",
        "",
        "[grout]",
        *[f"{n} = {v!r}" for n, v in start.items()],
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
            f"p0_kpa = {t.meta['p0_kpa']!r}",
            f"e0 = {t.meta['e0']!r}",
            f'data = "{t.name}.csv"',
            f"columns = {list(COLUMNS)!r}".replace("'", '"'),
            f"steps = {steps}",
        ]
    path = directory / "calibrate.toml"
    tmp = path.with_suffix(".toml.tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path
