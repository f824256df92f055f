"""Material parameters: the sand skeleton and the grout bonds, as JAX pytrees.

Inside the model every quantity is in N, mm, MPa and radians (MODEL.md section 1). The
user-facing names (CLI, calibration configs, result files) carry their unit in the name
(``p_ref_kpa``, ``phi_mu_deg``); :func:`to_public` and :func:`from_public` convert at the
boundary and nowhere else.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np


class SandParams(NamedTuple):
    """Contact-level constants of the clean granular skeleton (Chang & Hicher 2005)."""

    d50: float  # branch length l = d50 (mm)
    k_n0: float  # normal stiffness constant, eq. 3 (N/mm)
    k_t0: float  # tangential stiffness constant, eq. 3 (N/mm)
    k_p0: float  # plastic sliding stiffness constant, k_p = k_p0 (f_n*/(G_g l^2))^n, eq. 7 (N/mm)
    n_exp: float  # stiffness exponent n, eq. 3 (-)
    g_grain: float  # grain modulus G_g normalising the force, eq. 3 (MPa)
    e_ref: float  # critical void ratio at p_ref, eq. 8 (-)
    p_ref: float  # reference mean stress, eq. 8 (MPa)
    lambda_csl: float  # slope of the critical state line in e - ln p', eq. 8 (-)
    phi_mu: float  # inter-particle friction angle, eq. 9 (rad)
    phi_0: float  # dilatancy angle of eq. 4 (rad)
    m: float  # interlocking exponent, eq. 9 (-)


class GroutParams(NamedTuple):
    """Adhesive bond constants (paper eqs. 14-17); f_ad0 = 0 is clean sand."""

    fad0: float  # initial adhesive force f_ad^0 (N)
    xi: float  # weight of f_ad in the stiffness force f_n* = f_n + xi f_ad, eq. 15 (-)
    eta_b: float  # damage decay length, eq. 16 read as exp(-(rho - delta_b)/eta_b) (mm)
    delta_b: float  # damage onset displacement, eq. 16 (mm)
    beta: float  # weight of contact opening in rho, eq. 17 (-)


class Material(NamedTuple):
    sand: SandParams
    grout: GroutParams


CLEAN = GroutParams(fad0=0.0, xi=0.0, eta_b=1.0, delta_b=0.0, beta=0.0)

# Fontainebleau NE34. Table 1 of the paper fixes e_ref, p_ref, lambda, phi_mu, phi_0, m.
# d50 is NE34's; n = 0.5 is the Hertz-like exponent. k_n0, k_t0, k_p0 and G_g are not in
# the paper: they were chosen with `python -m micromech.presets_check` (docs/parameters.md)
# so that dense sand (I_D 0.9, e0 0.547) at p' = 100 kPa has a bender-element G0 near
# 100 MPa, a secant E50 of the order of 100 MPa and a peak friction angle near 40 degrees.
# k_p0 is the constant of k_p = k_p0 (f_n*/(G_g l^2))^n, the sliding stiffness of eq. 7
# scaled like k_n and k_t (a decision, docs/parameters.md). k_p0 = k_t0 starts every
# contact's hardening curve with its elastic shear stiffness; it keeps the grouted
# envelopes nearly parallel to the clean one (MODEL.md section 9 point 2).
FONTAINEBLEAU = SandParams(
    d50=0.21,
    k_n0=2.7e4,
    k_t0=1.35e4,
    k_p0=1.35e4,
    n_exp=0.5,
    g_grain=3.0e4,
    e_ref=0.95,
    p_ref=0.010,
    lambda_csl=0.03,
    phi_mu=math.radians(33.0),
    phi_0=math.radians(29.0),
    m=0.5,
)

# NE34 index void ratios (MODEL.md section 8), for density index <-> void ratio.
FONTAINEBLEAU_E_MIN = 0.51
FONTAINEBLEAU_E_MAX = 0.88

# Intra-J micro-cement grout, paper Tables 2-3 (eta_b read as a decay length in mm).
INTRA_J = {
    "intra-j-0.175": GroutParams(fad0=0.01, xi=20.0, eta_b=0.003, delta_b=0.0001, beta=40.0),
    "intra-j-0.23": GroutParams(fad0=0.015, xi=25.0, eta_b=0.003, delta_b=0.0001, beta=40.0),
}

SAND_PRESETS = {"fontainebleau": FONTAINEBLEAU}
GROUT_PRESETS = {"clean": CLEAN, **INTRA_J}

# public name -> (group, field, factor public->internal)
_PUBLIC = {
    "d50_mm": ("sand", "d50", 1.0),
    "k_n0": ("sand", "k_n0", 1.0),
    "k_t0": ("sand", "k_t0", 1.0),
    "k_p0": ("sand", "k_p0", 1.0),
    "n_exp": ("sand", "n_exp", 1.0),
    "g_grain_mpa": ("sand", "g_grain", 1.0),
    "e_ref": ("sand", "e_ref", 1.0),
    "p_ref_kpa": ("sand", "p_ref", 1e-3),
    "lambda_csl": ("sand", "lambda_csl", 1.0),
    "phi_mu_deg": ("sand", "phi_mu", math.pi / 180.0),
    "phi_0_deg": ("sand", "phi_0", math.pi / 180.0),
    "m": ("sand", "m", 1.0),
    "fad0_n": ("grout", "fad0", 1.0),
    "xi": ("grout", "xi", 1.0),
    "eta_b_mm": ("grout", "eta_b", 1.0),
    "delta_b_mm": ("grout", "delta_b", 1.0),
    "beta": ("grout", "beta", 1.0),
}
SAND_NAMES = tuple(k for k, v in _PUBLIC.items() if v[0] == "sand")
GROUT_NAMES = tuple(k for k, v in _PUBLIC.items() if v[0] == "grout")
PARAM_NAMES = SAND_NAMES + GROUT_NAMES

# Admissible ranges (public units), used by validate() and by the fuzzing study.
# (low, high, low_open, high_open)
#: The largest dilatancy angle (RANGES)
PHI_0_MAX_DEG = 89.9
RANGES = {
    "d50_mm": (0.0, 10.0, True, False),
    "k_n0": (0.0, math.inf, True, True),
    "k_t0": (0.0, math.inf, True, True),
    "k_p0": (0.0, math.inf, True, True),
    "n_exp": (0.0, 1.0, False, True),
    "g_grain_mpa": (0.0, math.inf, True, True),
    "e_ref": (0.0, 1.6, True, False),
    "p_ref_kpa": (0.0, math.inf, True, True),
    "lambda_csl": (0.0, 0.5, False, False),
    "phi_mu_deg": (0.0, 90.0, True, True),
    # (eq. 4's tan(phi_0) grows without bound towards 90 degrees)
    "phi_0_deg": (0.0, PHI_0_MAX_DEG, True, False),
    "m": (0.0, 5.0, False, False),
    "fad0_n": (0.0, math.inf, False, True),
    "xi": (0.0, math.inf, False, True),
    "eta_b_mm": (0.0, math.inf, True, True),
    "delta_b_mm": (0.0, math.inf, False, True),
    "beta": (0.0, math.inf, False, True),
}


#: the angles of the public parameters (degrees), and the value at or below which one
#: reads as given in radians (pi/2: no sand's friction or dilatancy angle is under 1.6
#: degrees, and every angle of radians is)
ANGLE_NAMES = ("phi_mu_deg", "phi_0_deg")
RADIAN_LIKE_DEG = math.pi / 2


def radian_like(name: str, value: float) -> str | None:
    """A warning where the angle ``name`` = ``value`` (degrees) reads as given in
    radians, else None: it is allowed (above 0) and used in degrees, silently, though
    ``phi_mu_deg = 0.6`` is a sand without friction (a first-use audit)."""
    if name not in ANGLE_NAMES or not 0.0 < value <= RADIAN_LIKE_DEG:
        return None
    return (
        f"{name} = {value:g} is in degrees, and used as {value:g} degrees; it reads as "
        f"radians ({math.degrees(value):.1f} degrees): give {name} = {math.degrees(value):.4g} "
        "if that was meant"
    )


def range_text(name: str) -> str:
    """The admissible range of a public parameter as an interval, e.g. ``(0, 89.9]``."""
    lo, hi, lo_open, hi_open = RANGES[name]
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{lo:g}, {hi:g}{right}"


def check_value(name: str, value) -> float:
    """Check one public parameter against its admissible range; return it as float."""
    if name not in RANGES:
        raise ValueError(f"unknown parameter {name!r}; allowed: {', '.join(PARAM_NAMES)}")
    if isinstance(value, (bool, np.bool_)):  # (float(True) is 1.0: a slip, not a value)
        raise ValueError(f"parameter {name}={value!r} is not a number")
    from jax.core import Tracer

    if isinstance(value, Tracer):  # (said "k_p0=GradTracer(...) is not a number")
        raise ValueError(
            f"parameter {name} is traced (inside jax.grad, jit or vmap), where its range "
            "cannot be checked; set traced values with micromech.with_public"
        )
    try:
        v = float(value)
    except OverflowError:  # an int too large for a float: outside every range below
        v = math.inf if value > 0 else -math.inf
    except (TypeError, ValueError):
        raise ValueError(f"parameter {name}={value!r} is not a number") from None
    if not in_range(name, v):
        raise ValueError(f"parameter {name}={v:g} is outside its allowed range {range_text(name)}")
    return v


def in_range(name: str, values):
    """Whether public ``values`` (a number or an array) of parameter ``name`` lie in its
    admissible range, elementwise (finite, inside :data:`RANGES` with its open ends)."""
    lo, hi, lo_open, hi_open = RANGES[name]
    v = np.asarray(values, float)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(v) & (v >= lo) & (v <= hi)
    if lo_open:
        ok &= v != lo
    if hi_open:
        ok &= v != hi
    return ok


def first_invalid(stacked: Material) -> int | None:
    """The index of the first member of a stacked material (every field an array with
    the batch as its leading axis, or a number for all) with a value of a field that is
    not a number or out of its range, or None: one check per field, not per member."""
    bad = []
    for name, (group, field, factor) in _PUBLIC.items():
        raw = np.asarray(getattr(getattr(stacked, group), field))
        if raw.dtype.kind not in "iuf":  # (bools, strings, objects: refused by validate)
            return 0
        bad.append(~np.atleast_1d(in_range(name, raw.astype(float) / factor)))
    hits = np.flatnonzero(np.logical_or.reduce(np.broadcast_arrays(*bad)))
    return int(hits[0]) if hits.size else None


def dtype_of(value) -> np.dtype:
    """The dtype a value is judged by: its own (arrays, traced ones too), else NumPy's
    reading of it (object for None, a str type for a text)."""
    dtype = getattr(value, "dtype", None)
    return np.dtype(dtype) if dtype is not None else np.asarray(value).dtype


def check_fields(
    material: Material, name: str = "material", *, one: bool = False, kinds: str = "iuf"
) -> None:
    """Refuse a field of ``material`` that holds no number (None, a string, a bool, or an
    array of such: :func:`micromech.batch.simulate_batch` cast a bool array to 1.0 and 0.0
    and ran it), naming ``name`` and the parameter; arrays, traced ones too, are judged by
    their dtype (``kinds``: NumPy's dtype kinds allowed; "iufc" with complex numbers).
    With ``one``, also a field that is not a single number."""
    for field, (group, attr, _) in _PUBLIC.items():
        value = getattr(getattr(material, group), attr)
        if type(value) is float:  # (the common case, at a microsecond: make_simulator's
            continue  # function checks every call, and a forward run takes about 1 ms)
        dtype = dtype_of(value)
        if isinstance(value, (bool, np.bool_)) or dtype.kind not in kinds:
            real = "" if "c" in kinds else "real "
            raise ValueError(
                f"{name}: parameter {field}={value!r} is not allowed ({dtype}); every "
                f"parameter must be a {real}number (an array of numbers for a batch)"
            )
        if one and getattr(value, "ndim", None) != 0 and np.ndim(value):
            raise ValueError(
                f"{name}: parameter {field} has the shape {np.shape(value)}; it must be one "
                "number (one parameter set)"
            )


def traced_field(material: Material) -> str | None:
    """The public name of the first field of ``material`` that is traced (a value inside
    ``jax.grad``, ``jit`` or ``vmap``), or None."""
    from jax.core import Tracer

    for name, (group, field, _) in _PUBLIC.items():
        if isinstance(getattr(getattr(material, group), field), Tracer):
            return name
    return None


def check_material(value, name: str = "material") -> Material:
    """Return ``value`` if it is a :class:`Material`; else raise a TypeError naming the
    argument ``name``, what was given and how to make one (a SandParams alone, say, used
    to die with an AttributeError deep in :func:`to_public`). Every public entry point
    that takes a material calls it. A Material whose sand is no SandParams or whose grout
    is no GroutParams (a tuple, None, a preset's name) is refused too: it died with an
    AttributeError (``'tuple' object has no attribute 'd50'``) in the first check that
    read a field."""
    if isinstance(value, Material):
        if isinstance(value.sand, SandParams) and isinstance(value.grout, GroutParams):
            return value
        part = "sand" if not isinstance(value.sand, SandParams) else "grout"
        v = getattr(value, part)
        got = f"a Material whose {part} is a {type(v).__name__}" + (
            f" {v!r}" if isinstance(v, str) else ""
        )
    elif isinstance(value, SandParams):
        got = "a SandParams (the sand alone, without its grout)"
    elif isinstance(value, GroutParams):
        got = "a GroutParams (the grout alone, without its sand)"
    else:
        got = f"a {type(value).__name__}"
    raise TypeError(
        f"{name} must be a Material (sand and grout), got {got}; make one with "
        "micromech.material('fontainebleau') (presets by name, optionally a grout preset "
        "such as 'intra-j-0.175'; or material(sand_params, grout_params)) or "
        "micromech.Material(sand=..., grout=micromech.CLEAN)"
    )


def to_public(material: Material) -> dict[str, float]:
    """Every parameter under its public name and unit, as plain floats (of one parameter
    set with concrete values: a stacked or a traced material is refused by name)."""
    check_material(material)
    traced = traced_field(material)
    if traced is not None:  # (JAX's TracerArrayConversionError said nothing of which)
        raise TypeError(
            f"to_public gives plain floats, and the material's {traced} is traced (inside "
            "jax.grad, jit or vmap); read public values from a concrete material, and set "
            "traced ones with micromech.with_public"
        )
    out = {}
    for name, (group, field, factor) in _PUBLIC.items():
        value = np.asarray(getattr(getattr(material, group), field))
        if value.ndim:  # (NumPy's "only 0-dimensional arrays can be converted")
            raise ValueError(
                f"to_public takes one parameter set; the material's {name} has the shape "
                f"{value.shape} (a stacked batch: take its members one by one, e.g. with "
                "jax.tree_util.tree_map(lambda x: x[i], stacked))"
            )
        out[name] = float(value) / factor
    return out


def from_public(values: dict, base: Material | None = None, *, check: bool = True) -> Material:
    """Build a :class:`Material` from public names, starting from ``base`` (default clean
    Fontainebleau). Unknown names and out-of-range values raise ``ValueError``."""
    base = check_material(base, "base") if base is not None else Material(FONTAINEBLEAU, CLEAN)
    sand = base.sand._asdict()
    grout = base.grout._asdict()
    for name, value in values.items():
        if name not in _PUBLIC:
            raise ValueError(f"unknown parameter {name!r}; allowed: {', '.join(PARAM_NAMES)}")
        v = check_value(name, value) if check else value
        group, field, factor = _PUBLIC[name]
        (sand if group == "sand" else grout)[field] = v * factor
    mat = Material(SandParams(**sand), GroutParams(**grout))
    if check:
        validate(mat)
    return mat


def public_to_internal(name: str, value):
    """Convert one public value to internal units (differentiable, for calibration)."""
    return value * _PUBLIC[name][2]


def with_public(material: Material, values: dict) -> Material:
    """Replace fields given by public name with (possibly traced) values; no checks.
    This is the differentiable path used by calibration and sensitivity studies. An
    unknown name raises ``ValueError``, as in :func:`from_public` (it was a KeyError)."""
    check_material(material)
    sand = material.sand._asdict()
    grout = material.grout._asdict()
    for name, value in values.items():
        if name not in _PUBLIC:
            raise ValueError(f"unknown parameter {name!r}; allowed: {', '.join(PARAM_NAMES)}")
        group, field, factor = _PUBLIC[name]
        (sand if group == "sand" else grout)[field] = value * factor
    return Material(SandParams(**sand), GroutParams(**grout))


def validate(material: Material) -> None:
    """Check every field of a concrete material; raise ValueError naming the field."""
    for name, (group, field, _) in _PUBLIC.items():
        value = getattr(getattr(material, group), field)
        # (to_public would read a string as its number and a bool as 0 or 1, and the
        # compiled model then fail on the string or run on the bool)
        if value is None or isinstance(value, (str, bytes, bool, np.bool_)):
            raise ValueError(f"parameter {name}={value!r} is not a number")
        if np.ndim(value):
            raise ValueError(
                f"parameter {name} has the shape {np.shape(value)}; it must be one number "
                "(one sample: micromech.batch.simulate_batch runs several)"
            )
    for name, value in to_public(material).items():
        check_value(name, value)


def material(
    sand: str | SandParams = "fontainebleau", grout: str | GroutParams = "clean", **overrides
) -> Material:
    """A preset material by name, with optional overrides by public name.

    Examples
    --------
    >>> mat = material("fontainebleau", "intra-j-0.175", k_p0=2.0e4)
    """
    if isinstance(sand, str):
        if sand not in SAND_PRESETS:
            raise ValueError(
                f"unknown material preset {sand!r}; allowed: {', '.join(SAND_PRESETS)}"
            )
        sand = SAND_PRESETS[sand]
    if isinstance(grout, str):
        if grout not in GROUT_PRESETS:
            raise ValueError(f"unknown grout preset {grout!r}; allowed: {', '.join(GROUT_PRESETS)}")
        grout = GROUT_PRESETS[grout]
    for name, value, kind, presets in (
        ("sand", sand, SandParams, SAND_PRESETS),
        ("grout", grout, GroutParams, GROUT_PRESETS),
    ):
        if not isinstance(value, kind):
            raise TypeError(
                f"{name} must be a preset name (allowed: {', '.join(presets)}) or a "
                f"{kind.__name__}, got a {type(value).__name__}"
            )
    return from_public(overrides, Material(sand, grout))


def fad0_from_cement_content(zeta):
    """Paper eq. 18: initial adhesive force f_ad0 = 0.15 zeta (N), zeta = e0 - e_f."""
    return 0.15 * jnp.asarray(zeta)


def void_ratio_from_density_index(
    i_d: float, e_min: float = FONTAINEBLEAU_E_MIN, e_max: float = FONTAINEBLEAU_E_MAX
) -> float:
    """e = e_max - I_D (e_max - e_min)."""
    if not 0.0 <= i_d <= 1.0:
        raise ValueError(f"density index I_D={i_d:g} is outside [0, 1]")
    return e_max - i_d * (e_max - e_min)
