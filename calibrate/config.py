"""Calibration configuration files (TOML): parsing and validation.

Layout (every key is checked; an error names the file and the key)::

    material = "fontainebleau"        # a preset, or a [material] table (preset = ..., values)
    fit = ["fad0_n", "xi", "eta_b_mm", "delta_b_mm", "beta"]

    [grout]                           # starting values; leave out for clean sand
    fad0_n = 0.005                    # (all five, or preset = "intra-j-0.175" plus some)
    ...

    [[tests]]
    scene = "drained-triaxial"
    p0_kpa = 100.0                    # default: the data's meta p0_kpa (unconfined: 0)
    e0 = 0.548                        # default: the data's meta e0
    data = "tx100.csv"                # relative to this file; .dat = KFSDB drained test
    columns = ["q_kPa", "eps_vol_pct", "G_MPa"]
    weight = 1.0                      # optional
    noise = {q_kPa = 5.0}             # optional, per column, in the column's unit
    steps = 200                       # optional; default: options.steps, else the larger
                                      # of 200 and the scene's default steps
    axial_strain_pct = 10.0           # optional, default: 1.03 x the data's largest strain
                                      # (oedometer, isotropic: stress_end_kpa, default
                                      # 1.03 x the data's largest stress)
    strain_range_pct = [0.0, 15.0]    # optional: use only the data in this strain range

    [options]                         # all optional
    optimiser = "lm"                  # lm, adam, lbfgs
    max_iter = 50
    multistart = "auto"               # or a number of starts; "auto": one, and 4 if its
                                      # residuals end above the noise level
    robust = "none"                   # none, huber, soft_l1, cauchy
    rule = "axisym-64"                # default: the scene's cheapest (axisym-32)

    [bounds]                          # optional, narrower than the admissible ranges
    beta = [1.0, 200.0]               # (of fitted parameters only)

    [ties]                            # optional: unfitted target keeps its starting
    k_t0 = "k_n0"                     # ratio to a fitted parameter (here k_n0 in fit)

Option ``balance = "points"`` scales each series' weight by (mean points per series) /
(its points), so that every test and quantity counts alike whatever its sampling.

Data whose units look wrong (stresses in MPa or Pa under a kPa header, p0_kpa in MPa,
strains as fractions in a percent column) are refused where they cannot be physical and
otherwise listed in ``CalibrationConfig.warnings`` (docs/calibration.md, "Units that look
wrong").
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from micromech import params as P
from micromech._atomic import input_named_by
from micromech.packing import check_void_ratio
from micromech.scenes import DEFAULT_STEPS as SCENE_STEPS
from micromech.scenes import SCENES

from .data import DataError, LabTest, read_csv, read_kfsdb_drained, read_kfsdb_oedometer
from .objective import QUANTITIES, ROBUST
from .optimise import METHODS

__all__ = ["CalibrationConfig", "ConfigError", "TestConfig", "load_config", "refuse_input_as_out"]

SCHEMES = ("heun", "euler")
DEFAULT_STEPS = 200  # the least a test gets by default (micromech's, if finer)
STRAIN_MARGIN = 0.03  # default simulated strain = 1.03 x the largest data strain
# Units that look wrong (docs/calibration.md, "Units that look wrong"): a stress column
# whose peak is below STRESS_SHARE of the test's stress (MPa under a kPa header: 1000
# times too small) ...
STRESS_SHARE = 0.05
STRESS_STRAIN_PCT = 0.5  # ... q judged only where the data reach this axial strain
# ... and axial strains in FRACTION_BAND reaching at most STRAIN_SHARE of a given
# axial_strain_pct (fractions: 0.2 for 20 %; below 0.1 %: small-strain data, not judged)
STRAIN_SHARE = 0.05
FRACTION_BAND = (0.1, 1.0)
# ... a stress column whose peak is above STRESS_EXCESS times the test's stress (Pa under
# a kPa header, or p0_kpa / stress_end_kpa in MPa: 1000 times too large), or above
# STRESS_EXCESS_GROUTED times where the material has grout (bonds carry q far above p0
# at low confinement); refused only in a drained test of a material without grout
STRESS_EXCESS = 100.0
STRESS_EXCESS_GROUTED = 1000.0
# ... and, in an undrained test, above the larger of that and UNDRAINED_STRESS_KPA: a dense
# sand dilating against a back pressure of up to 2 MPa (raised to keep the pore water from
# cavitating) gains up to about 2.1 MPa of mean effective stress, so q reaches about
# M / (1 - M/3) x 2.1 = 7.6 MPa and the axial stress 10 MPa (M = 1.64, 40 deg) whatever
# p0: 760 x p0 at 10 kPa. Dense data at low p0 reach well beyond 100 x p0
UNDRAINED_STRESS_KPA = 1e4
# ... and a confining p0_kpa below P0_LOW (MPa: 0.1 for 100 kPa) in a shearing scene
# (isotropic and oedometer tests start from a seating stress, often below 1 kPa)
P0_LOW = 1.0
# ... and, in a drained shear test reaching FRACTION_BAND's lower end, a volumetric strain
# whose largest magnitude is below VOLUME_SHARE of the axial strain's (fractions in the
# percent column: the shipped data read 0.046-2.6 x, as fractions 0.00046-0.026 x) ...
VOLUME_SHARE = 0.01
# ... or, in a drained compression, a volumetric strain that falls from the start: the
# slope of eps_vol on eps_axial (least squares through the origin) over the readings up to
# EARLY_STRAIN_PCT (or a quarter of the data's reach) below 0 by more than EARLY_T of its
# standard errors (a sand contracts first in compression, compression positive: the
# shipped data's slopes are +0.31 to +0.74 at 14-106 standard errors, the noisy grouted
# twin's -0.74 to +0.29 within 1.9 of them; dilation-positive data read the other way)
EARLY_STRAIN_PCT = 0.5
EARLY_T = 3.0
_P0_CONFINING = (
    "drained-triaxial",
    "undrained-triaxial",
    "constant-p",
    "cyclic-triaxial",
)
# the test's stress for the stress check, and whether falling short of it is an error
# (drained: the radial stress is held at p0, q of a sheared sand at least about half of
# it) or a warning (undrained: liquefaction can take the effective stresses near zero;
# isotropic and oedometer: the data may stop short of the simulated stress_end)
_STRESS_SCALE = {
    "drained-triaxial": ("p0_kpa", True),
    "constant-p": ("p0_kpa", True),
    "cyclic-triaxial": ("p0_kpa", True),
    "undrained-triaxial": ("p0_kpa", False),
    "isotropic": ("stress_end_kpa", False),
    "oedometer": ("stress_end_kpa", False),
}
_STRESS_COLUMNS = ("q_kPa", "p_kPa", "sigma_axial_kPa", "sigma_radial_kPa")
# the columns of the stress a stress-controlled scene loads to its stress_end_kpa (the
# oedometer's axial stress; the isotropic test's, all three alike): the data's largest
# reading in them is where the test went, the default stress_end_kpa (1 + STRAIN_MARGIN
# times it, as axial_strain_pct) and the least one given
_STRESS_END_COLUMNS = {
    "oedometer": ("sigma_axial_kPa",),
    "isotropic": ("p_kPa", "sigma_axial_kPa", "sigma_radial_kPa"),
}
# a cyclic test's data must be its first loading (_first_loading): none of its strains
# behind the start, nor of q of the sign opposite to the loading, by more than this share
# of the largest: ten times the default noise (1 % of the largest magnitude), so that a
# first loading's readings near 0 are far within it, and a reloading's from the last
# reversal (q there near its largest, of the other sign) far beyond
FIRST_LOADING_SHARE = 0.1
_FIRST_QUARTER = (
    "the model of a cyclic test is compared with the data along its first loading only "
    "(the first quarter cycle, from the start to the first reversal)"
)
_MONOTONIC_SHEAR = ("drained-triaxial", "undrained-triaxial", "constant-p")
_DRAINED_SHEAR = ("drained-triaxial", "constant-p", "cyclic-triaxial")  # (eps_vol moves)
# scenes the objective cannot compare with data, and why (the loaded test ran, and failed
# in its first evaluation with "the simulation stops at 2.4e-15 %; raise
# axial_strain_pct", a key simple shear does not take)
_NOT_CALIBRATED = {
    "simple-shear": "the data are compared with the model at their axial strain "
    "(eps_axial_pct), which simple shear holds at 0 (its shear strain is eps_12); "
    "calibrate on triaxial, oedometer or isotropic tests, and run simple shear with the "
    "fitted parameters (micromech simulate --scene simple-shear --params RESULT.json)",
    "mixed": "a mixed path is a table of segments (micromech simulate --scene mixed --path "
    "PATH.toml), which a [[tests]] entry does not take; calibrate on triaxial, oedometer or "
    "isotropic tests, and run the path with the fitted parameters (micromech simulate "
    "--scene mixed --path PATH.toml --params RESULT.json)",
}
_TOP_KEYS = (
    "material",
    "grout",
    "fit",
    "tests",
    "options",
    "bounds",
    "ties",
    "name",
    "description",
)
_TEST_KEYS = (
    "scene",
    "data",
    "columns",
    "weight",
    "noise",
    "steps",
    "name",
    "e0",
    "strain_range_pct",
)
_OPTIONS = {
    # key: (kind, default, extra)
    "optimiser": ("choice", "lm", METHODS),
    "max_iter": ("int", 50, 1),
    # "auto": one start, four if the first ends above the noise level (optimise)
    "multistart": ("starts", "auto", 1),
    "robust": ("choice", "none", ROBUST),
    "robust_scale": ("pos", 1.0, None),
    "rule": ("str", None, None),
    "scheme": ("choice", "heun", SCHEMES),
    "steps": ("int", None, 4),
    "seed": ("int", 0, 0),
    "spread": ("pos", 0.5, None),
    "learning_rate": ("pos", 0.05, None),
    "ftol": ("nonneg", 1e-6, None),
    "xtol": ("nonneg", 1e-10, None),
    "gtol": ("nonneg", 1e-10, None),
    "stol": ("nonneg", 5e-3, None),
    "max_step": ("pos", 2.0, None),
    "fast_compile": ("bool", False, None),
    "balance": ("choice", "none", ("none", "points")),
    "profile": ("bool", True, None),
    "discretisation_check": ("bool", True, None),
    "profile_steps": ("int", 5, 1),
    "profile_step": ("pos", 1.0, None),
    # refits of a profile, starts of a multistart, run at once (threads; None: the
    # machine's cores, up to 4)
    "workers": ("int", None, 1),
    "weak_std": ("pos", 0.1, None),
    "unidentifiable_std": ("pos", 1.0, None),
}


class ConfigError(ValueError):
    """Invalid calibration configuration; the message names the file and the key."""


@dataclass
class TestConfig:
    """One ``[[tests]]`` table, resolved (data read, defaults filled in)."""

    __test__ = False  # not a pytest test class

    name: str
    scene: str
    scene_args: dict  # keyword arguments of the scene builder (kPa, %)
    data: LabTest
    data_path: Path
    columns: list[str]
    weight: float
    noise: dict[str, float]
    steps: int
    e0: float
    strain_range_pct: tuple[float, float] | None

    def build_scene(self):
        """The micromech Scene of this test."""
        return SCENES[self.scene](**self.scene_args, steps=self.steps)


@dataclass
class CalibrationConfig:
    """A validated calibration configuration."""

    path: Path
    material_preset: str
    material_values: dict[str, float]  # the [material] values, laid over material_preset
    grout_preset: str | None  # None: the [grout] table names none and gives all five values
    grout_values: dict[str, float]  # the [grout] values, laid over grout_preset
    fit: list[str]
    tests: list[TestConfig]
    options: dict
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    ties: dict[str, str] = field(default_factory=dict)
    name: str = ""
    #: suspicious data (units that look wrong), one line each; ``run`` says them
    warnings: list[str] = field(default_factory=list)

    def material(self) -> P.Material:
        """The starting material (presets with the given values), validated."""
        mat = P.material(self.material_preset, self.grout_preset or "clean")
        return P.from_public({**self.material_values, **self.grout_values}, mat)


# ---------------------------------------------------------------------------- helpers
class _Ctx:
    def __init__(self, path: Path):
        self.path = path
        self.warnings: list[str] = []

    def fail(self, key: str, text: str):
        raise ConfigError(f"{self.path}: key {key!r}: {text}")

    def warn(self, key: str, text: str):
        self.warnings.append(f"{self.path}: key {key!r}: {text}")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(ctx, key, v, *, kind="any"):
    if not _is_number(v) or not math.isfinite(float(v)):
        ctx.fail(key, f"value {v!r} is not allowed; it must be a finite number")
    v = float(v)
    if kind == "pos" and not v > 0:
        ctx.fail(key, f"value {v:g} is not allowed; it must be > 0")
    if kind == "nonneg" and v < 0:
        ctx.fail(key, f"value {v:g} is not allowed; it must be >= 0")
    return v


def _meta_number(ctx, key, data: LabTest, data_path: Path, name: str, kind: str) -> float:
    """The data's meta ``name`` (p0_kpa, e0) standing in for a key not given."""
    v, src = data.meta[name], f"{data_path.name}'s meta {name}"
    if not _is_number(v) or not math.isfinite(float(v)):
        ctx.fail(key, f"missing, and {src} = {v!r} is not a finite number; give {name} here")
    if (kind == "pos" and not v > 0) or (kind == "nonneg" and v < 0):
        rule = "> 0" if kind == "pos" else ">= 0"
        ctx.fail(key, f"missing, and {src} = {v:g} is not allowed; it must be {rule}")
    return float(v)


def _against_meta(ctx, key, given: float, data: LabTest, data_path: Path, name: str) -> None:
    """Warn where the configuration gives ``name`` (p0_kpa, e0) and the data's meta another
    value: the configuration's is used, and the data's said nowhere else."""
    v = data.meta.get(name)
    if not _is_number(v) or not math.isfinite(float(v)):
        return
    if not math.isclose(given, float(v), rel_tol=1e-6, abs_tol=1e-12):
        ctx.warn(
            key,
            f"value {given:g} is used, but {data_path.name}'s meta {name} = {float(v):g}; the "
            "configuration's value wins. A [[tests]] table copied from another test and "
            f"given other data reads like this: if the data's is right, leave {name} out here",
        )


def _integer(ctx, key, v, minimum):
    if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
        ctx.fail(key, f"value {v!r} is not allowed; it must be an integer >= {minimum}")
    return int(v)


def _string(ctx, key, v, choices=None):
    if not isinstance(v, str):
        ctx.fail(key, f"value {v!r} is not allowed; it must be a string")
    if choices is not None and v not in choices:
        ctx.fail(key, f"value {v!r} is not allowed; allowed: {', '.join(choices)}")
    return v


def _unknown(ctx, where, table, allowed):
    for k in table:
        if k not in allowed:
            ctx.fail(f"{where}{k}", f"unknown key; allowed here: {', '.join(allowed)}")


def _param_table(ctx, where, table, names, presets, kind):
    """(preset, values) of a [material] or [grout] table."""
    if isinstance(table, str):
        return _string(ctx, where, table, tuple(presets)), {}
    if not isinstance(table, dict):
        ctx.fail(where, f"value {table!r} is not allowed; give a preset name or a table")
    allowed = ("preset", *names)
    for k in table:
        if k not in allowed:
            hint = ""
            if k in P.PARAM_NAMES:
                other = "[grout]" if kind == "material" else "[material]"
                hint = f" ({k} belongs in {other})"
            ctx.fail(f"{where}.{k}", f"unknown key{hint}; allowed here: {', '.join(allowed)}")
    preset = table.get("preset")
    if preset is not None:
        preset = _string(ctx, f"{where}.preset", preset, tuple(presets))
    values = {}
    for k, v in table.items():
        if k == "preset":
            continue
        v = _number(ctx, f"{where}.{k}", v)
        try:
            values[k] = P.check_value(k, v)
        except ValueError as exc:
            ctx.fail(f"{where}.{k}", str(exc))
        said = P.radian_like(k, values[k])
        if said:
            ctx.warn(f"{where}.{k}", said)
    return preset, values


def _read_data(ctx, key, path: Path) -> LabTest:
    try:
        if path.suffix.lower() == ".dat":
            return read_kfsdb_drained(path)
        return read_csv(path)
    except DataError as exc:
        ctx.fail(key, f"cannot use the data: {exc}{_oedometer_hint(path)}")


def _oedometer_hint(path: Path) -> str:
    """What to do with a KFSDB oedometer file (``OE*.dat``) given as a test's data, which
    a configuration reads as a drained triaxial test ("" for any other file)."""
    if path.suffix.lower() != ".dat":
        return ""
    try:
        read_kfsdb_oedometer(path)
    except (DataError, OSError):
        return ""
    return (
        "; the file is a KFSDB oedometer test: write its loading branch as a CSV first "
        "(loading, _ = calibrate.data.read_kfsdb_oedometer(path); "
        "calibrate.data.write_csv('oe.csv', loading)) and give that with scene = 'oedometer'"
    )


def _scene_defaults(scene: str) -> dict:
    """The keyword defaults of a scene's builder (what a test takes where its table and
    data give nothing)."""
    return {k: p.default for k, p in inspect.signature(SCENES[scene]).parameters.items()}


def _largest(data: LabTest, col: str) -> float | None:
    """The largest magnitude of a column's readings; None where it has none (not a
    column, or every reading missing)."""
    if col not in data.columns:
        return None
    taken = data.readings(col)[1]
    return float(np.max(np.abs(taken))) if taken.size else None


def _check_units(
    ctx, where, scene, args, raw: LabTest, data_path: Path, target, grouted: bool, p0_given: bool
) -> None:
    """Refuse (ctx.fail) or warn about (ctx.warn) data whose units look wrong.

    ``raw`` is the data as read (before strain_range_pct), ``target`` the
    axial_strain_pct the configuration gives (None when defaulted from the data),
    ``grouted`` whether the material has grout (fad0_n > 0), ``p0_given`` whether
    p0_kpa is the configuration's (else the data's meta p0_kpa).
    docs/calibration.md, "Units that look wrong": what is judged and why.
    """
    key, name = f"{where}data", data_path.name
    strain = raw.strain
    reach = float(np.max(np.abs(strain)))
    above_p0 = False  # a stress column far above p0_kpa was said
    p0_source = "" if p0_given else f" (from {name}'s meta p0_kpa)"
    if scene == "cyclic-triaxial" and args.get("control") == "stress" and "q_kPa" in raw.columns:
        # q is held within +- q_amplitude_kpa: against it, not p0, a small amplitude's q in
        # Pa shows (at 5 kPa and p0 100 kPa, 50 x p0 only)
        amp = float(args["q_amplitude_kpa"])
        peak = _largest(raw, "q_kPa")
        text = (
            f"{name}, column 'q_kPa': the largest value is {peak:.4g} kPa, {peak / amp:.3g} x "
            f"q_amplitude_kpa = {amp:g} kPa; a stress-controlled cyclic test holds q within "
            "+- q_amplitude_kpa and reaches it in the first quarter cycle, so expected at "
        )
        if peak is not None and peak > STRESS_EXCESS * amp:
            ctx.fail(
                key,
                f"{text}most {STRESS_EXCESS:g} x it. A column in Pa under a kPa header reads "
                f"like this (in kPa its largest value would be {peak / 1000:.4g} kPa), and so "
                f"does a q_amplitude_kpa in MPa ({amp:g} for {amp * 1000:g} kPa); give both in kPa",
            )
        if peak is not None and peak < STRESS_SHARE * amp:
            ctx.warn(
                key,
                f"{text}least {STRESS_SHARE:g} x it. A column in MPa under a kPa header reads "
                f"1000 times too small (in kPa its largest value would be {peak * 1000:.4g} "
                "kPa), and so does a q_amplitude_kpa in Pa",
            )
    if scene in _STRESS_SCALE:
        ref_key, drained = _STRESS_SCALE[scene]
        ref = float(args.get(ref_key, _scene_defaults(scene)[ref_key]))
        if scene in ("isotropic", "oedometer") and ref_key not in args:
            why = (
                f"the scene's default {ref_key}, about where such a test loads to; "
                f"left out, {ref_key} is taken from the data"
            )
        elif scene in ("isotropic", "oedometer"):
            why = f"the test is simulated to {ref_key}, and data below that leave most of it unread"
        elif drained:
            why = "the radial stress is held at p0_kpa, p and the axial stress start there"
            if scene in _MONOTONIC_SHEAR:
                why += (
                    f", and q of a sand reaches about half of it or more beyond "
                    f"{STRESS_STRAIN_PCT:g} % axial strain"
                )
        else:
            why = "the effective stresses start at p0_kpa; only liquefaction takes them near zero"
        limit = STRESS_EXCESS_GROUTED if grouted and ref_key == "p0_kpa" else STRESS_EXCESS
        if ref_key != "p0_kpa":
            above = f"the test is simulated to {ref_key}, readings far above it off its path"
        elif grouted:
            above = (
                "the grout's bonds can carry q far above p0_kpa at low confinement, but "
                f"{limit:g} x p0_kpa takes a bond strength of as much"
            )
        elif drained:
            above = (
                "a material without grout, fad0_n = 0: the drained stresses of a sand without "
                "bonds stay within about 15 x p0_kpa, q / sigma_3 = 2 sin(phi) / (1 - sin(phi)) "
                "being 13 at a friction angle of 60 deg"
            )
        else:
            above = (
                "a material without grout, fad0_n = 0: dilation against a back pressure can "
                "raise the effective stresses of a sand to many times p0_kpa, but a dense sand "
                "whose pore water does not cavitate under a back pressure of up to 2 MPa "
                "reaches about 8 MPa in q and 10 MPa in the axial stress"
            )
        ceiling = limit * ref
        at_most = f"{limit:g} x {ref_key}"
        if scene == "undrained-triaxial" and ceiling < UNDRAINED_STRESS_KPA:
            ceiling = UNDRAINED_STRESS_KPA
            at_most = f"{ceiling:g} kPa (more than {limit:g} x {ref_key})"
        for col in _STRESS_COLUMNS:
            peak = _largest(raw, col)
            if peak is None:
                continue
            if peak > ceiling:
                mpa = ref_key == "p0_kpa" and ref < P0_LOW
                text = (
                    f"{name}, column {col!r}: the largest value is {peak:.4g} kPa, "
                    f"{peak / ref:.3g} x {ref_key} = {ref:g} kPa"
                    f"{p0_source if ref_key == 'p0_kpa' else ''}; expected at most {at_most} "
                    f"for scene {scene!r} ({above}). "
                )
                inpa = f"in kPa its largest value would be {peak / 1000:.4g} kPa"
                inmpa = f"{ref_key} = {ref:g} for {ref * 1000:g} kPa"
                if mpa:  # the likelier first
                    text += (
                        f"A {ref_key} in MPa reads like this ({inmpa}), and so does a column "
                        f"in Pa under a kPa header ({inpa})"
                    )
                elif ref_key in args:
                    text += (
                        f"A column in Pa under a kPa header reads like this ({inpa}), and so "
                        f"does a {ref_key} in MPa ({inmpa})"
                    )
                else:  # (the scene's default: not the user's to have given in MPa)
                    text += f"A column in Pa under a kPa header reads like this ({inpa})"
                if drained and not grouted:
                    ctx.fail(f"{where}p0_kpa" if mpa else key, text + "; give both in kPa")
                ctx.warn(f"{where}p0_kpa" if mpa else key, text)
                above_p0 = ref_key == "p0_kpa"
                continue
            if col == "q_kPa" and not (
                scene == "oedometer" or (scene in _MONOTONIC_SHEAR and reach >= STRESS_STRAIN_PCT)
            ):
                continue  # q ~ 0 (isotropic), small at small strains or amplitudes
            if peak >= STRESS_SHARE * ref:
                continue
            text = (
                f"{name}, column {col!r}: the largest value is {peak:.4g} kPa, {peak / ref:.2g} "
                f"x {ref_key} = {ref:g} kPa; expected at least {STRESS_SHARE:g} x {ref_key} for "
                f"scene {scene!r} ({why}). A column in MPa under a kPa header reads 1000 times "
                f"too small: in kPa its largest value would be {peak * 1000:.4g} kPa"
            )
            if drained:
                ctx.fail(key, text + "; give it in kPa")
            ctx.warn(key, text)
    p0 = args.get("p0_kpa")
    if scene in _P0_CONFINING and p0 is not None and p0 < P0_LOW and not above_p0:
        ctx.warn(
            f"{where}p0_kpa",
            f"value {p0:g} kPa{p0_source} is below {P0_LOW:g} kPa; expected a confining "
            f"pressure of at least {P0_LOW:g} kPa for scene {scene!r}: sand is sheared "
            "below it only in rare low-pressure or microgravity tests. A p0_kpa in MPa "
            f"reads like this (0.1 for 100 kPa): if so, give p0_kpa = {p0 * 1000:g}",
        )
    lo, hi = FRACTION_BAND
    if target is not None and lo <= reach < hi and reach <= STRAIN_SHARE * abs(target):
        ctx.warn(
            key,
            f"{name}, column 'eps_axial_pct': the largest axial strain is {reach:.3g} %, "
            f"{100 * reach / abs(target):.2g} % of the simulated path to axial_strain_pct = "
            f"{target:g} %; expected data over most of it. Strains given as fractions (0.2 "
            "for 20 %) in this percent column read like this: if so, multiply the column by "
            "100; if the test stopped there, a smaller axial_strain_pct saves the rest",
        )
    _check_volume(ctx, key, name, scene, raw, reach)
    if scene in _MONOTONIC_SHEAR and _largest(raw, "q_kPa") and _largest(raw, "G_MPa"):
        q_strain, q = raw.readings("q_kPa")
        g_max = float(np.max(raw.readings("G_MPa")[1]))
        j = int(np.argmax(np.abs(q - q[0])))
        dq, de = abs(float(q[j] - q[0])), abs(float(q_strain[j] - q_strain[0]))
        secant = dq / (10.0 * de) if de > 0 else 0.0  # MPa (kPa per %)
        if g_max > 0 and secant > 3.0 * g_max:
            ctx.warn(
                key,
                f"{name}, columns 'q_kPa', 'eps_axial_pct' and 'G_MPa': q rises by {dq:.4g} "
                f"kPa from {float(q_strain[0]):.3g} to {float(q_strain[j]):.3g} % axial strain, a "
                f"secant stiffness of {secant:.4g} MPa; expected at most 3 x the largest G_MPa "
                f"= {3.0 * g_max:.4g} MPa (the small-strain Young's modulus of an isotropic "
                "sample, and a secant to the peak is far below it). Strains given as fractions "
                "(0.2 for 20 %) in the percent column, or G_MPa in GPa, read like this",
            )


def _check_volume(ctx, key, name, scene, raw: LabTest, reach: float) -> None:
    """Warn about a drained test's eps_vol_pct that reads as a fraction, or with dilation
    positive (:data:`VOLUME_SHARE`, :data:`EARLY_T`; docs/calibration.md, "Units that look
    wrong")."""
    if scene not in _DRAINED_SHEAR or "eps_vol_pct" not in raw.columns:
        return
    s, v = raw.readings("eps_vol_pct")
    if s.size == 0:
        return
    top = float(np.max(np.abs(v)))
    if reach >= FRACTION_BAND[0] and top < VOLUME_SHARE * reach:
        ctx.warn(
            key,
            f"{name}, column 'eps_vol_pct': the largest volumetric strain is {top:.3g} %, "
            f"{top / reach:.2g} x the largest axial strain ({reach:.3g} %); expected at "
            f"least {VOLUME_SHARE:g} x it in a drained test (a sand contracts or dilates by "
            "a good part of its axial strain). Volumetric strains given as fractions (0.01 "
            "for 1 %) in this percent column read like this: if so, multiply the column by 100",
        )
        return
    if scene != "drained-triaxial" or float(np.max(raw.strain)) <= 0.0:
        return  # (an extension dilates first: its mean stress falls)
    early = (s > 0) & (s <= min(EARLY_STRAIN_PCT, 0.25 * reach))
    if early.sum() < 3:
        return
    x, y = s[early], v[early]
    slope = float(np.sum(x * y) / np.sum(x * x))
    sd = float(np.sqrt(np.sum((y - slope * x) ** 2) / (x.size - 1)))
    if slope < 0 and (sd == 0 or slope * np.sqrt(np.sum(x * x)) / sd < -EARLY_T):
        ctx.warn(
            key,
            f"{name}, column 'eps_vol_pct': the volumetric strain falls from the start of "
            f"the compression, by {-slope:.2g} x the axial strain over its first "
            f"{float(np.max(x)):.3g} % ({int(early.sum())} readings); a sand contracts "
            "first in compression, and micromech's strains are compression positive "
            "(contraction > 0, dilation < 0). Data with dilation positive read like this: "
            "if so, change the column's sign",
        )


def _first_loading(ctx, where, args, data: LabTest, data_path: Path) -> None:
    """Refuse a cyclic test's data that are not its first loading (docs/calibration.md,
    "Data files"): the objective reads the model along its first loading (the running
    maximum of its axial strain), so a later branch (a reloading) would be compared with
    the first quarter cycle."""
    d = {**_scene_defaults("cyclic-triaxial"), **args}
    end = None  # the first reversal's strain (strain control)
    if d["control"] == "strain":
        end = float(d["mean_pct"]) + float(d["amplitude_pct"])
        quarter = f"from 0 to mean_pct + amplitude_pct = {end:g} %"
    else:
        quarter = f"from q = 0 to q_amplitude_kpa = {float(d['q_amplitude_kpa']):g} kPa"
    sign = -1.0 if end is not None and end < 0 else 1.0
    way = "in extension" if sign < 0 else "in compression"
    strain = data.strain
    far, back = float(np.max(sign * strain)), float(np.min(sign * strain))
    text, like = None, "A later branch of the cycles (a reloading) reads like this"
    how = "an edited file"
    if strain.size > 1 and (strain[-1] - strain[0]) * sign < 0:
        like = "A later branch of the cycles (an unloading) reads like this"
        rises = "falls" if sign > 0 else "rises"
        text = (
            f"the axial strain {rises}, from {strain[0] + 0.0:g} to {strain[-1]:g} %, but the "
            f"first quarter cycle loads {way} ({quarter})"
        )
    elif end is not None and far > abs(end) * (1 + 1e-9) + 1e-12:
        like = "The path turns back there and reaches no further"
        span = f"[0, {end:g}]" if end > 0 else f"[{end:g}, 0]"
        how = f"strain_range_pct = {span}, or an edited file"
        text = f"the axial strain reaches {sign * far:g} %, beyond the first reversal ({quarter})"
    elif back < -FIRST_LOADING_SHARE * far:
        text = (
            f"the axial strain starts at {sign * back:g} %, behind the test's start at 0 "
            f"by more than {FIRST_LOADING_SHARE:g} x the largest strain ({sign * far:g} %), "
            f"while the first quarter cycle loads {way} ({quarter})"
        )
    elif (q := data.readings("q_kPa")[1] if "q_kPa" in data.columns else np.array([])).size:
        worst = float(np.min(sign * q))
        if worst < -FIRST_LOADING_SHARE * float(np.max(np.abs(q))):
            text = (
                f"q reads {sign * worst:.4g} kPa, of the sign opposite to the first quarter "
                f"cycle's loading {way} ({quarter}) by more than {FIRST_LOADING_SHARE:g} x "
                f"its largest magnitude ({float(np.max(np.abs(q))):.4g} kPa)"
            )
    if text is not None:
        ctx.fail(
            f"{where}data",
            f"{data_path.name}: not the first loading of the cyclic test: {text}. {like}, "
            f"and {_FIRST_QUARTER}: give its readings ({how})",
        )


def _stress_end(ctx, where, scene, args, data: LabTest, data_path: Path) -> None:
    """Default a stress-controlled scene's stress_end_kpa from the data, or refuse one
    given below them: the model is read at the data's axial strains along its loading,
    and a reading beyond its end was compared with the path's last state, silently."""
    found = [(v, c) for c in _STRESS_END_COLUMNS[scene] if (v := _largest(data, c)) is not None]
    if not found:  # (no stress read: the scene's default, nothing to judge it by)
        return
    top, col = max(found)
    scene_end = float(_scene_defaults(scene)["stress_end_kpa"])
    given = args.get("stress_end_kpa")
    # far above (STRESS_EXCESS times): the units look wrong, which _check_units says; the
    # scene's default (or the value given) is kept then, not a stress of tens of MPa. Not
    # above the start either (MPa under a kPa header): the loading must end above p0_kpa
    # (micromech.scenes refuses it since session 32), so the default is kept and the
    # units are said as well
    p0 = float(args.get("p0_kpa", _scene_defaults(scene)["p0_kpa"]))
    derived = top * (1.0 + STRAIN_MARGIN)
    if given is None and top <= STRESS_EXCESS * scene_end and derived > p0:
        args["stress_end_kpa"] = derived
    elif given is not None and given * (1 + 1e-9) < top <= STRESS_EXCESS * given:
        ctx.fail(
            f"{where}stress_end_kpa",
            f"value {given:g} is not allowed: the data ({data_path.name}, column {col!r}) "
            f"reach {top:.6g} kPa, beyond the simulated loading to {given:g} kPa; "
            "the model is read at the data's axial strains along its loading, and a "
            "reading beyond its end would be compared with the path's last state. Give a "
            f"stress_end_kpa of at least {top:.6g} kPa, leave it out (default "
            f"{1.0 + STRAIN_MARGIN:g} x the data's largest stress) or crop the data with "
            "strain_range_pct",
        )


def _test(ctx, i, table, options, grouted: bool) -> TestConfig:
    where = f"tests[{i}]."
    if not isinstance(table, dict):
        ctx.fail(f"tests[{i}]", "each [[tests]] entry must be a table")
    for req in ("scene", "data", "columns"):
        if req not in table:
            ctx.fail(f"{where}{req}", f"missing; every [[tests]] table needs {req}")
    scene = table["scene"]
    if isinstance(scene, str) and scene in _NOT_CALIBRATED:
        ctx.fail(f"{where}scene", f"value {scene!r} is not allowed; {_NOT_CALIBRATED[scene]}")
    # (the scenes a test may take: those refused above are not offered)
    scene = _string(
        ctx, f"{where}scene", scene, tuple(k for k in SCENES if k not in _NOT_CALIBRATED)
    )
    builder = SCENES[scene]
    builder_keys = [p for p in inspect.signature(builder).parameters if p != "steps"]
    _unknown(ctx, where, table, (*_TEST_KEYS, *builder_keys))
    data_path = (ctx.path.parent / _string(ctx, f"{where}data", table["data"])).resolve()
    data = _read_data(ctx, f"{where}data", data_path)
    raw = data
    cols = table["columns"]
    if not isinstance(cols, list) or not cols or not all(isinstance(c, str) for c in cols):
        ctx.fail(f"{where}columns", f"value {cols!r} is not allowed; give a list of column names")
    for c in cols:
        if c not in QUANTITIES:
            ctx.fail(
                f"{where}columns",
                f"column {c!r} cannot be compared; allowed: {', '.join(QUANTITIES)}",
            )
        if c not in data.columns:
            ctx.fail(
                f"{where}columns",
                f"column {c!r} is not in {data_path.name}; present: {', '.join(data.quantities)}",
            )
    if len(set(cols)) != len(cols):
        ctx.fail(f"{where}columns", "a column is listed twice")
    noise = table.get("noise", {})
    if not isinstance(noise, dict):
        ctx.fail(f"{where}noise", "must be a table of column = noise (column unit)")
    for c, v in noise.items():
        if c not in cols:
            ctx.fail(f"{where}noise.{c}", f"not a compared column; allowed: {', '.join(cols)}")
        noise[c] = _number(ctx, f"{where}noise.{c}", v, kind="pos")
    rng = table.get("strain_range_pct")
    if rng is not None:
        ok = isinstance(rng, list) and len(rng) == 2 and all(_is_number(x) for x in rng)
        if not ok or not float(rng[0]) < float(rng[1]):
            ctx.fail(
                f"{where}strain_range_pct",
                f"value {rng!r} is not allowed; give [low, high] in % with low < high",
            )
        rng = (float(rng[0]), float(rng[1]))
        keep = (data.strain >= rng[0]) & (data.strain <= rng[1])
        if keep.sum() < 2:
            kept = (
                "no data row"
                if not keep.any()
                else f"1 data row (at {float(data.strain[keep][0]):g} %)"
            )
            ctx.fail(
                f"{where}strain_range_pct",
                f"value [{rng[0]:g}, {rng[1]:g}] % keeps {kept} of {data_path.name}, whose "
                f"{data.strain.size} axial strains lie at {float(data.strain.min()):g} to "
                f"{float(data.strain.max()):g} %; at least 2 rows are needed: give a range "
                "[low, high] in % that holds 2 or more of the data's strains, or leave it out",
            )
        data = LabTest(data.name, {k: v[keep] for k, v in data.columns.items()}, data.meta)
    # (as the objective's series refuse them, but naming the file and the key, before any
    # compile)
    within = " within strain_range_pct" if rng is not None else ""
    step = np.diff(data.strain)
    if step.size and not (np.all(step > 0) or np.all(step < 0)):
        j = int(np.flatnonzero(step * np.sign(step[0]) <= 0)[0])  # (the first wrong step)
        reading = int(np.flatnonzero(keep)[j + 1]) + 1 if rng is not None else j + 2
        keep_what = "keep a branch of one direction (strain_range_pct, or an edited file)"
        if scene == "cyclic-triaxial":  # (its later branches read as its first: refused)
            keep_what = f"{_FIRST_QUARTER}; keep its readings (an edited file)"
        ctx.fail(
            f"{where}data",
            f"{data_path.name}: the axial strain (eps_axial_pct) goes from "
            f"{data.strain[j]:g} to {data.strain[j + 1]:g} % at reading {reading} of the file"
            f"{within}; it must be strictly monotone, since the model is read at the data's "
            f"axial strains (one value at each): {keep_what}",
        )
    for c in cols:
        taken = data.readings(c)[1]
        if not taken.size:
            at = raw.readings(c)[0]
            if at.size:  # (read outside the range: bender G before and after the shearing)
                ctx.fail(
                    f"{where}columns",
                    f"column {c!r} of {data_path.name} has no reading within "
                    f"strain_range_pct = [{rng[0]:g}, {rng[1]:g}] %: "
                    + (
                        f"its one reading lies at {float(at[0]):g} %"
                        if at.size == 1
                        else f"its {at.size} readings lie at {float(at.min()):g} to "
                        f"{float(at.max()):g} %"
                    )
                    + " axial strain; widen strain_range_pct to take them, or leave the "
                    "column out",
                )
            ctx.fail(
                f"{where}columns",
                f"column {c!r} of {data_path.name} has no reading (every field is "
                "empty or NaN); leave the column out or give its readings",
            )
        if c not in noise and not np.any(taken):
            ctx.fail(
                f"{where}columns",
                f"column {c!r} of {data_path.name} is 0 at every reading{within}, so its "
                "default noise (1 % of its largest magnitude) would be 0; give its noise in "
                f"its unit (noise = {{{c} = ...}}) or leave the column out",
            )
    args = {}
    defaults = inspect.signature(builder).parameters
    for k in builder_keys:
        if k in table:
            v, default = table[k], defaults[k].default
            if isinstance(default, int) and not isinstance(default, bool):
                args[k] = _integer(ctx, f"{where}{k}", v, 0)
            elif _is_number(default) or default is None or default is inspect.Parameter.empty:
                args[k] = _number(ctx, f"{where}{k}", v)
            elif isinstance(default, bool) and not isinstance(v, bool):
                ctx.fail(f"{where}{k}", f"value {v!r} is not allowed; it must be true or false")
            else:
                args[k] = v
    p0_given = "p0_kpa" in args
    if p0_given:
        _against_meta(ctx, f"{where}p0_kpa", args["p0_kpa"], data, data_path, "p0_kpa")
    if "p0_kpa" in builder_keys and "p0_kpa" not in args:
        if "p0_kpa" in data.meta:  # (the scenes' rule: unconfined >= 0, the others > 0)
            kind = "nonneg" if scene == "unconfined" else "pos"
            args["p0_kpa"] = _meta_number(ctx, f"{where}p0_kpa", data, data_path, "p0_kpa", kind)
        elif scene == "unconfined":  # no confinement: the scene's p0 of 0 by its nature
            args["p0_kpa"] = float(_scene_defaults(scene)["p0_kpa"])
        else:
            ctx.fail(f"{where}p0_kpa", "missing, and the data do not give it (meta p0_kpa)")
    strain = data.strain
    if strain.size > 1 and np.all(strain <= 0) and strain[-1] > strain[0]:
        # (read as compression, from 0 upwards, every reading would lie before the path)
        ctx.fail(
            f"{where}data",
            f"{data_path.name}: no axial strain is above 0 (an extension test) and they "
            f"rise, from {strain[0]:g} to {strain[-1]:g} %; the model is read along its path "
            "from 0, so an extension test's readings go from 0 downwards: reverse the rows",
        )
    extension = strain.size > 1 and strain[-1] < strain[0]
    if extension and strain[0] > 0:
        # (as the objective's check_coverage refuses it, but before any compile)
        ctx.fail(
            f"{where}data",
            f"{data_path.name}: the axial strain falls, from {strain[0]:g} to {strain[-1]:g} "
            "%, over strains above 0: an unloading branch (or a compression record written "
            "backwards), whose readings go back over strains the path reached before. The "
            "model is read at the data's axial strains along its path from 0: give the "
            "loading branch (strain_range_pct, or an edited file), or the rows in the order "
            "of the test",
        )
    if "axial_strain_pct" in builder_keys and "axial_strain_pct" not in args:
        # A little beyond the data: explicit steps under absolute strain targets can end a
        # fraction of the last step short of the target.
        far = float(np.min(strain) if extension else np.max(strain))
        if not (far < 0 if extension else far > 0):
            ctx.fail(
                f"{where}axial_strain_pct",
                "missing, and the data reach no axial strain away from 0 to default to",
            )
        args["axial_strain_pct"] = far * (1.0 + STRAIN_MARGIN)
    elif "axial_strain_pct" in args:
        # The model is read at the data's strains: a target short of them (or of the
        # other sign) leaves readings beyond the simulated path. Said here, before any
        # compile, rather than after the first evaluation.
        target = args["axial_strain_pct"]
        sign = -1.0 if extension else 1.0
        far = float(np.max(sign * strain))
        if far > sign * target * (1 + 1e-9) + 1e-12:
            ctx.fail(
                f"{where}axial_strain_pct",
                f"value {target:g} is not allowed: the data ({data_path.name}) reach axial "
                f"strain {sign * far:g} %, beyond the simulated path from 0 to {target:g} %; "
                "give a target at or beyond the data's last strain, leave it out (default "
                f"{1.0 + STRAIN_MARGIN:g} x the data's largest strain) or crop the data with "
                "strain_range_pct",
            )
    if scene in _STRESS_END_COLUMNS:
        _stress_end(ctx, where, scene, args, data, data_path)
    if "e0" in table:
        e0 = _number(ctx, f"{where}e0", table["e0"], kind="pos")
        _against_meta(ctx, f"{where}e0", e0, data, data_path, "e0")
    elif "e0" in data.meta:
        e0 = _meta_number(ctx, f"{where}e0", data, data_path, "e0", "pos")
    else:
        ctx.fail(f"{where}e0", "missing, and the data do not give it (meta e0)")
    try:  # (as mm.simulate refuses it, but before any compile)
        check_void_ratio(e0)
    except ValueError as exc:
        src = "" if "e0" in table else f" (from {data_path.name}'s meta e0)"
        ctx.fail(f"{where}e0", f"{exc}{src}")
    # At least DEFAULT_STEPS even where micromech's own default is coarser: a gradient fit
    # needs a response continuous in the parameters (docs/calibration.md, section 5)
    default_steps = options["steps"] or max(SCENE_STEPS.get(scene, DEFAULT_STEPS), DEFAULT_STEPS)
    steps = _integer(ctx, f"{where}steps", table.get("steps", default_steps), 4)
    name = _string(ctx, f"{where}name", table.get("name", data.name))
    if not name or "/" in name or "\\" in name or not name.isprintable():  # (fit_<name>.png)
        ctx.fail(
            f"{where}name",
            f"value {name!r} is not allowed (from its data file unless given); the test's "
            "plot is fit_<name>.png: give a name that is not empty, without '/', '\\' or "
            "control characters",
        )
    test = TestConfig(
        name,
        scene,
        args,
        data,
        data_path,
        list(cols),
        _number(ctx, f"{where}weight", table.get("weight", 1.0), kind="pos"),
        noise,
        steps,
        e0,
        rng,
    )
    try:
        test.build_scene()
    except (TypeError, ValueError) as exc:
        ctx.fail(f"tests[{i}]", f"the scene cannot be built: {exc}")
    if scene == "cyclic-triaxial":
        _first_loading(ctx, where, args, data, data_path)
    target = args["axial_strain_pct"] if "axial_strain_pct" in table else None
    # (a stress_end_kpa taken from the data is no measure of their units: they are judged
    # against the scene's default then, as before the default was the data's)
    given = {k: v for k, v in args.items() if k != "stress_end_kpa" or k in table}
    _check_units(ctx, where, scene, given, raw, data_path, target, grouted, p0_given)
    _check_cavitation(ctx, where, scene, args, raw, data_path)
    return test


# An undrained test's u_kPa that stays within CAVITATION_BAND of its minimum (below
# -CAVITATION_MIN_KPA) over at least CAVITATION_SHARE of the readings' axial strain, in
# CAVITATION_READINGS readings or more, is held as a cavitated test's is
CAVITATION_BAND = 0.02
CAVITATION_MIN_KPA = 20.0
CAVITATION_SHARE = 0.25
CAVITATION_READINGS = 5


def _check_cavitation(ctx, where, scene, args, raw: LabTest, data_path: Path) -> None:
    """Warn where an undrained test's pore pressure levels off at a suction, as a test
    whose pore water cavitated does, and the configuration gives no ``cavitation_kpa``:
    the model's u would fall on without bound (docs/numerics.md section 2.4)."""
    if scene != "undrained-triaxial" or "cavitation_kpa" in args or "u_kPa" not in raw.columns:
        return
    s, u = raw.readings("u_kPa")
    if s.size < CAVITATION_READINGS:
        return
    low = float(np.min(u))
    if not low < -CAVITATION_MIN_KPA:
        return
    flat = u <= low * (1.0 - CAVITATION_BAND)
    span = float(np.ptp(np.abs(s)))
    first = int(np.argmax(flat))
    share = float(np.max(np.abs(s[first:])) - abs(s[first])) / span if span > 0 else 0.0
    if flat[first:].all() and flat.sum() >= CAVITATION_READINGS and share >= CAVITATION_SHARE:
        ctx.warn(
            f"{where}data",
            f"{data_path.name}, column 'u_kPa': the pore pressure levels off at {low:.4g} kPa "
            f"over the last {100 * share:.2g} % of the readings' axial strain, as a test whose "
            "pore water cavitated does; without cavitation_kpa the model's u falls on without "
            f"bound. If it cavitated, give cavitation_kpa = {-low:.4g} (about the back "
            "pressure + 100 kPa)",
        )


def _options(ctx, table) -> dict:
    if not isinstance(table, dict):
        ctx.fail("options", "must be a table")
    _unknown(ctx, "options.", table, tuple(_OPTIONS))
    out = {}
    for key, (kind, default, extra) in _OPTIONS.items():
        if key not in table:
            out[key] = default
            continue
        v, k = table[key], f"options.{key}"
        if kind == "choice":
            out[key] = _string(ctx, k, v, extra)
        elif kind == "int":
            out[key] = _integer(ctx, k, v, extra)
        elif kind == "starts":
            if v != "auto" and (not isinstance(v, int) or isinstance(v, bool) or v < extra):
                ctx.fail(
                    k, f'value {v!r} is not allowed; it must be an integer >= {extra} or "auto"'
                )
            out[key] = v
        elif kind == "str":
            out[key] = _string(ctx, k, v)
        elif kind == "bool":
            if not isinstance(v, bool):
                ctx.fail(k, f"value {v!r} is not allowed; it must be true or false")
            out[key] = v
        else:
            out[key] = _number(ctx, k, v, kind=kind)
    if out["weak_std"] > out["unidentifiable_std"]:  # (refused by uncertainty.analyse)
        ctx.fail(
            "options.weak_std",
            f"value {out['weak_std']:g} is not allowed; it must be <= options."
            f"unidentifiable_std ({out['unidentifiable_std']:g})",
        )
    if out["rule"] is not None:
        from micromech.orientations import get_rule

        try:
            get_rule(out["rule"])
        except ValueError as exc:
            ctx.fail("options.rule", str(exc))
    return out


def load_config(path: str | Path) -> CalibrationConfig:
    """Read and validate a calibration TOML file.

    Raises
    ------
    ConfigError
        On any problem; the message names the file and the key.
    """
    path = Path(path)
    ctx = _Ctx(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # (a BOM is no TOML)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except OSError as exc:  # (a directory, no permission)
        raise ConfigError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc}); a TOML file must be") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    _unknown(ctx, "", raw, _TOP_KEYS)
    if "description" in raw:
        _string(ctx, "description", raw["description"])
    for req in ("fit", "tests"):
        if req not in raw:
            ctx.fail(req, "missing; a calibration needs 'fit' and at least one [[tests]]")
    preset, values = _param_table(
        ctx,
        "material",
        raw.get("material", "fontainebleau"),
        P.SAND_NAMES,
        P.SAND_PRESETS,
        "material",
    )
    preset = preset or "fontainebleau"
    if "grout" in raw:
        g_preset, g_values = _param_table(
            ctx, "grout", raw["grout"], P.GROUT_NAMES, P.GROUT_PRESETS, "grout"
        )
        if g_preset is None:
            missing = [n for n in P.GROUT_NAMES if n not in g_values]
            if missing:
                ctx.fail(
                    f"grout.{missing[0]}",
                    "missing; a [grout] table without preset "
                    f"needs all of {', '.join(P.GROUT_NAMES)}",
                )
    else:
        g_preset, g_values = "clean", {}
    fit = raw["fit"]
    if not isinstance(fit, list) or not fit or not all(isinstance(n, str) for n in fit):
        ctx.fail("fit", f"value {fit!r} is not allowed; give a list of parameter names")
    for n in fit:
        if n not in P.PARAM_NAMES:
            ctx.fail("fit", f"unknown parameter {n!r}; allowed: {', '.join(P.PARAM_NAMES)}")
    if len(set(fit)) != len(fit):
        ctx.fail("fit", "a parameter is listed twice")
    options = _options(ctx, raw.get("options", {}))
    tests_raw = raw["tests"]
    if not isinstance(tests_raw, list) or not tests_raw:
        ctx.fail("tests", "give at least one [[tests]] table")
    # with grout (fad0_n > 0) the stresses may lie far above p0 (_check_units)
    fad0 = g_values.get("fad0_n", P.GROUT_PRESETS[g_preset].fad0 if g_preset else 0.0)
    grouted = float(fad0) > 0
    if any(n in P.GROUT_NAMES for n in fit) and not grouted:  # (before the data's units
        # are judged against a material without grout)
        ctx.fail(
            "fit",
            "fits grout parameters but the material has no grout (fad0_n = 0); "
            "add a [grout] table with starting values",
        )
    # (every scene a test may have is axisymmetric, so any rule serves them all)
    tests = [_test(ctx, i + 1, t, options, grouted) for i, t in enumerate(tests_raw)]
    seen: dict[str, int] = {}
    for i, t in enumerate(tests, start=1):
        if t.name in seen:  # (the result's tests and the fit_<name>.png plots are by name)
            ctx.fail(
                f"tests[{i}].name",
                f"{t.name!r} is the name of tests[{seen[t.name]}] too (from its data file "
                "unless given); give each test a name of its own, e.g. name = "
                f"'{t.name}-{i}'",
            )
        seen[t.name] = i
    readings = sum(t.data.readings(c)[1].size for t in tests for c in t.columns)
    if readings <= len(fit):
        ctx.fail(
            "fit",
            f"{len(fit)} fitted parameters but the tests give {readings} reading(s); a fit "
            "needs more readings than fitted parameters (for the noise estimate and the "
            "standard errors): fit fewer parameters or give more data",
        )
    bounds = {}
    bounds_raw = raw.get("bounds", {})
    if not isinstance(bounds_raw, dict):
        ctx.fail("bounds", f"value {bounds_raw!r} is not allowed; give a table name = [low, high]")
    for k, v in bounds_raw.items():
        if k not in fit:
            ctx.fail(f"bounds.{k}", f"not a fitted parameter; allowed: {', '.join(fit)}")
        if not (isinstance(v, list) and len(v) == 2 and all(_is_number(x) for x in v)):
            ctx.fail(f"bounds.{k}", f"value {v!r} is not allowed; give [low, high]")
        bounds[k] = (float(v[0]), float(v[1]))
    ties = raw.get("ties", {})
    if not isinstance(ties, dict):
        ctx.fail("ties", 'must be a table of target = "fitted source"')
    for target, source in ties.items():
        if target not in P.PARAM_NAMES or target in fit:
            what = "unknown parameter" if target not in P.PARAM_NAMES else "a fitted parameter"
            free = ", ".join(n for n in P.PARAM_NAMES if n not in fit)
            ctx.fail(
                f"ties.{target}",
                f"{what}; the target must be a parameter that is not fitted: {free}",
            )
        if source not in fit:
            ctx.fail(
                f"ties.{target}",
                f"value {source!r} is not allowed; it must be a fitted parameter: {', '.join(fit)}",
            )
    cfg = CalibrationConfig(
        path.resolve(),  # (the result names it relative to itself, wherever run from)
        preset,
        values,
        g_preset,
        g_values,
        list(fit),
        tests,
        options,
        bounds,
        dict(ties),
        _string(ctx, "name", raw.get("name", "")),
        ctx.warnings,
    )
    try:
        mat = cfg.material()
    except ValueError as exc:
        ctx.fail("material" if "grout" not in raw else "grout", str(exc))
    from .transforms import Transform

    try:
        tr = Transform.for_names(fit, bounds)
        tr.to_z([P.to_public(mat)[n] for n in fit])
    except ValueError as exc:
        ctx.fail("bounds" if bounds else "fit", str(exc))
    return cfg


def refuse_input_as_out(cfg: CalibrationConfig, out_path) -> None:
    """Refuse an ``out`` that is the configuration or a test's data file: the checkpoints
    written there would replace it."""
    inputs = {"the configuration": cfg.path}
    inputs.update({f"the data of tests[{i}]": t.data_path for i, t in enumerate(cfg.tests, 1)})
    what = input_named_by(out_path, inputs)
    if what is not None:
        raise ConfigError(
            f"--out {str(Path(out_path))!r} is {what} ({inputs[what]}); the result written "
            "there would replace it: write the result to a file of its own"
        )
