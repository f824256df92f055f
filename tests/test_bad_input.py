"""Bad input is refused with a message naming the field, the value and what is allowed.

Four boundaries: the library (parameters, scenes, initial states, numerical settings),
the laboratory-data readers (calibrate.data: DataError), the command line (`micromech
simulate`: exit 2 and 'error: ...', nothing written) and the output files (written whole
or not at all). Each table row is (field, value, expected message fragment); none of
these cases compiles a simulation, so the file runs in seconds.
"""

import json
import math
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import micromech as mm
from calibrate import data as data_mod
from calibrate.data import DataError, LabTest, read_csv, write_csv
from micromech import _atomic, batch, fuzzing, observables
from micromech import scenes as S
from micromech.observables import Result

NAN, INF = float("nan"), float("inf")
SCENE_20 = S.drained_triaxial(100.0, 5.0, steps=20)
CFG_20 = mm.config_for(SCENE_20, mm.material())

# ------------------------------------------------------------------ parameters
# (field, value, expected message fragment)
PARAMETER_CASES = [
    ("k_n0", -1.0, "k_n0=-1 is outside its allowed range (0, inf)"),
    ("k_n0", 0.0, "k_n0=0 is outside its allowed range (0, inf)"),
    ("k_n0", NAN, "k_n0=nan is outside its allowed range"),
    ("k_t0", INF, "k_t0=inf is outside its allowed range"),
    ("k_p0", "abc", "k_p0='abc' is not a number"),
    ("k_p0", None, "k_p0=None is not a number"),
    ("n_exp", 1.0, "n_exp=1 is outside its allowed range [0, 1)"),
    ("n_exp", -0.1, "n_exp=-0.1 is outside its allowed range [0, 1)"),
    ("d50_mm", 0.0, "d50_mm=0 is outside its allowed range (0, 10]"),
    ("d50_mm", 11.0, "d50_mm=11 is outside its allowed range (0, 10]"),
    ("g_grain_mpa", -5.0, "g_grain_mpa=-5 is outside its allowed range (0, inf)"),
    ("e_ref", 2.0, "e_ref=2 is outside its allowed range (0, 1.6]"),
    ("p_ref_kpa", 0.0, "p_ref_kpa=0 is outside its allowed range (0, inf)"),
    ("lambda_csl", 0.6, "lambda_csl=0.6 is outside its allowed range [0, 0.5]"),
    ("phi_mu_deg", 90.0, "phi_mu_deg=90 is outside its allowed range (0, 90)"),
    ("phi_mu_deg", 0.0, "phi_mu_deg=0 is outside its allowed range (0, 90)"),
    ("phi_0_deg", 90.0, "phi_0_deg=90 is outside its allowed range (0, 89.9]"),
    ("m", 6.0, "m=6 is outside its allowed range [0, 5]"),
    ("fad0_n", -0.01, "fad0_n=-0.01 is outside its allowed range [0, inf)"),
    ("xi", -1.0, "xi=-1 is outside its allowed range [0, inf)"),
    ("eta_b_mm", 0.0, "eta_b_mm=0 is outside its allowed range (0, inf)"),
    ("delta_b_mm", -1e-4, "delta_b_mm=-0.0001 is outside its allowed range [0, inf)"),
    ("beta", -1.0, "beta=-1 is outside its allowed range [0, inf)"),
    ("k_n", 1.0, "unknown parameter 'k_n'; allowed: d50_mm, k_n0"),
    # a bool was read as 1.0 (k_p0=True ran); an int too large for a float was an
    # OverflowError (a traceback from --params with a 400-digit number)
    ("k_p0", True, "k_p0=True is not a number"),
    ("k_p0", 10**400, "k_p0=inf is outside its allowed range (0, inf)"),
    # 89.95 is below 90: the bound that refuses it is 89.9, now said
    ("phi_0_deg", 89.95, "phi_0_deg=89.95 is outside its allowed range (0, 89.9]"),
]


@pytest.mark.parametrize(("field", "value", "fragment"), PARAMETER_CASES)
def test_parameter_out_of_range(field, value, fragment):
    with pytest.raises(ValueError) as info:
        mm.material("fontainebleau", "intra-j-0.175", **{field: value})
    assert fragment in str(info.value)
    with pytest.raises(ValueError) as info:
        mm.from_public({field: value})
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("sand", "granite", "unknown material preset 'granite'; allowed: fontainebleau"),
        ("grout", "epoxy", "unknown grout preset 'epoxy'; allowed: clean, intra-j-0.175"),
    ],
)
def test_unknown_preset(field, value, fragment):
    with pytest.raises(ValueError, match="allowed") as info:
        mm.material(**{field: value})
    assert fragment in str(info.value)


def test_validate_catches_a_material_built_around_the_checks():
    """A Material edited field by field (bypassing from_public) is still refused by
    simulate, naming the public field."""
    scene = S.drained_triaxial(100.0, 5.0, steps=20)
    clean = mm.material()
    for field, value, fragment in [("k_n0", -1.0, "k_n0=-1"), ("phi_mu", NAN, "phi_mu_deg=nan")]:
        bad = clean._replace(sand=clean.sand._replace(**{field: value}))
        with pytest.raises(ValueError) as info:
            mm.simulate(scene, bad, 0.6)
        assert fragment in str(info.value) and "allowed range" in str(info.value)


@pytest.mark.parametrize("dtype", [np.float64, "float64", jnp.complex128])
def test_a_64_bit_dtype_is_refused_while_jax_has_them_off(dtype):
    """dtype=float64 with JAX's 64-bit types off computed in float32 without a word
    (make_simulator; simulate_batch with JAX's warnings), where the caller asked for
    float64. (mm.simulate computes within jax.enable_x64(True) since session 23: it
    takes float64 whatever the configuration, below.)"""
    scene_ok = mm.make_simulator(SCENE_20, CFG_20, dtype=dtype)  # (64-bit types on here)
    assert callable(scene_ok)
    with jax.enable_x64(False):
        calls = [lambda: mm.make_simulator(SCENE_20, CFG_20, dtype=dtype)]
        if dtype != jnp.complex128:  # (complex types: make_simulator's only)
            calls.append(
                lambda: batch.simulate_batch(SCENE_20, mm.material(), 0.6, CFG_20, dtype=dtype)
            )
        for call in calls:
            with pytest.raises(ValueError) as info:
                call()
            name = np.dtype(dtype).name
            narrow = {"float64": "float32", "complex128": "complex64"}[name]
            assert str(info.value).startswith(
                f"dtype={name} is not allowed while JAX's 64-bit types are off: it would "
                f"compute in {narrow}"
            )
        mm.make_simulator(SCENE_20, CFG_20, dtype=np.float32)  # (float32 is taken)


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (
            lambda k: mm.simulate(SCENE_20, mm.with_public(mm.material(), {"k_p0": k}), 0.6),
            "micromech.simulate takes concrete values, and material's k_p0 is traced",
        ),
        (
            lambda e: mm.simulate(SCENE_20, mm.material(), e),
            "micromech.simulate takes concrete values, and e0 is traced",
        ),
        (
            lambda k: batch.simulate_batch(
                SCENE_20, mm.with_public(mm.material(), {"k_p0": k}), 0.6, CFG_20
            ),
            "simulate_batch takes concrete values, and materials_stacked's k_p0 is traced",
        ),
        (
            lambda e: batch.simulate_batch(SCENE_20, mm.material(), e, CFG_20),
            "simulate_batch takes concrete values, and e0s is traced",
        ),
        (
            lambda f: mm.config_for(SCENE_20, mm.with_public(mm.material(), {"fad0_n": f})),
            "config_for cannot tell whether the material is bonded: its fad0_n is traced",
        ),
        (
            lambda k: mm.from_public({"k_p0": k}),
            "parameter k_p0 is traced (inside jax.grad, jit or vmap), where its range cannot",
        ),
        (
            lambda k: mm.to_public(mm.with_public(mm.material(), {"k_p0": k})),
            "to_public gives plain floats, and the material's k_p0 is traced",
        ),
    ],
    ids=[
        "simulate",
        "simulate-e0",
        "simulate_batch",
        "simulate_batch-e0s",
        "config_for",
        "from",
        "to",
    ],
)
def test_a_traced_value_given_to_a_checking_function_is_named(call, fragment):
    """jax.grad through mm.simulate, simulate_batch or config_for (without bonded) died in
    NumPy with JAX's TracerArrayConversionError, or said "e0=GradTracer(...) is not
    allowed: the void ratio must be one number" (from_public: "is not a number"); each
    now says that the value is traced and where the differentiable path is."""
    with pytest.raises((TypeError, ValueError)) as info:
        jax.grad(lambda x: call(x) and 0.0)(0.6)
    assert fragment in str(info.value)
    assert "Tracer" not in type(info.value).__name__


def test_to_public_of_a_stacked_batch_names_the_parameter_and_its_shape():
    """It said NumPy's "only 0-dimensional arrays can be converted to Python scalars"."""
    stacked = batch.stack([mm.material(), mm.material(k_p0=5000.0)])
    with pytest.raises(ValueError) as info:
        mm.to_public(stacked)
    assert "to_public takes one parameter set; the material's d50_mm has the shape (2,)" in str(
        info.value
    )
    one = jax.tree_util.tree_map(lambda x: x[1], stacked)
    assert mm.to_public(one)["k_p0"] == pytest.approx(5000.0)


def _with_field(**values):
    m = mm.material()
    return m._replace(sand=m.sand._replace(**values))


@pytest.mark.parametrize(
    ("call", "error", "fragment"),
    [
        (lambda: mm.make_simulator("drained-triaxial", CFG_20), TypeError, "scene must be a"),
        (lambda: mm.make_simulator(SCENE_20, None), TypeError, "cfg must be a micromech.integ"),
        (lambda: mm.make_simulator(SCENE_20, "axisym-32"), TypeError, "got a str; make one"),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20, dtype=np.int32),
            ValueError,
            "dtype=<class 'numpy.int32'> is not allowed; it must be a floating type",
        ),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20)(mm.material(), True),
            ValueError,
            "e0=True is not allowed: the simulator takes one void ratio, a number",
        ),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20)(mm.material(), np.array([0.6, 0.7])),
            ValueError,
            "e0=array([0.6, 0.7]) is not allowed: the simulator takes one void ratio",
        ),
        (  # (jnp.result_type read the text as a type's name: "data type '.6' not understood")
            lambda: mm.make_simulator(SCENE_20, CFG_20)(mm.material(), "0.6"),
            ValueError,
            "e0='0.6' is not allowed: the simulator takes one void ratio, a number",
        ),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20)(mm.material(), None),
            ValueError,
            "e0=None is not allowed: the simulator takes one void ratio, a number",
        ),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20)(batch.stack([mm.material()] * 2), 0.6),
            ValueError,
            "material: parameter d50_mm has the shape (2,); it must be one number",
        ),
        (
            lambda: mm.make_simulator(SCENE_20, CFG_20)(_with_field(k_p0="5"), 0.6),
            ValueError,
            "material: parameter k_p0='5' is not allowed",
        ),
    ],
    ids=[
        "scene",
        "cfg-None",
        "cfg-str",
        "dtype",
        "e0-bool",
        "e0-array",
        "e0-text",
        "e0-None",
        "stacked",
        "str",
    ],
)
def test_make_simulator_refuses_bad_input(call, error, fragment):
    """make_simulator took a scene's name or a cfg of None and died with AttributeError,
    an int dtype in the scan; its function ran e0=True as 1, and several e0 or a stacked
    material died in a broadcast deep in the step ("mul got incompatible shapes")."""
    with pytest.raises(error) as info:
        call()
    assert fragment in str(info.value)


@pytest.mark.parametrize("name", ["kp0", "k_p0_kpa", "fad0"])
def test_with_public_refuses_an_unknown_name(name):
    """with_public(mat, {"kp0": ...}) raised a bare KeyError: 'kp0' (internal names such
    as fad0 are not public ones either), where from_public names what is allowed."""
    for call in (mm.with_public, lambda m, v: mm.from_public(v, m)):
        with pytest.raises(ValueError) as info:
            call(mm.material(), {name: 1.0})
        assert str(info.value).startswith(f"unknown parameter {name!r}; allowed: d50_mm, k_n0")


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("5e3", "k_p0='5e3' is not a number"),  # (passed validate, then failed inside JAX)
        (True, "k_p0=True is not a number"),  # (ran as k_p0 = 1)
        (None, "k_p0=None is not a number"),
        (np.array([1e4, 2e4]), "k_p0 has the shape (2,); it must be one number"),
    ],
    ids=["str", "bool", "None", "array"],
)
def test_validate_refuses_a_field_that_is_not_one_number(value, fragment):
    clean = mm.material()
    bad = clean._replace(sand=clean.sand._replace(k_p0=value))
    with pytest.raises(ValueError) as info:
        mm.simulate(SCENE_20, bad, 0.6)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("given", "what"),
    [
        ("drained-triaxial", "a str 'drained-triaxial'"),
        (S.drained_triaxial, "the builder drained_triaxial"),
        (None, "a NoneType"),
    ],
    ids=["name", "builder", "None"],
)
def test_simulate_refuses_what_is_not_a_scene(given, what):
    """mm.simulate('drained-triaxial', ...) died with AttributeError: 'str' object has
    no attribute 'sigma0'."""
    with pytest.raises(TypeError) as info:
        mm.simulate(given, mm.material(), 0.6)
    msg = str(info.value)
    assert msg.startswith(f"scene must be a Scene, got {what}; build one with")
    assert "scenes.drained_triaxial(" in msg


def _batched_model(mat):
    from calibrate.model import BatchedModel, TestSpec

    return BatchedModel([TestSpec("t", S.drained_triaxial(100.0, 5.0, steps=20), 0.6)], mat, ["xi"])


# (entry point, the argument's name in the message); none of them compiles
NOT_A_MATERIAL_CASES = [
    (lambda m: mm.simulate(S.drained_triaxial(100.0, 5.0, steps=20), m, e0=0.547), "material"),
    (lambda m: mm.config_for(S.drained_triaxial(100.0, 5.0, steps=20), m), "material"),
    (
        lambda m: mm.make_simulator(SCENE_20, mm.config_for(SCENE_20, mm.material()))(m, 0.6),
        "material",
    ),
    (lambda m: batch.simulate_batch(SCENE_20, m, [0.6]), "materials_stacked"),
    (lambda m: batch.stack([mm.material(), m]), "materials[1]"),
    (_batched_model, "material"),
    (mm.to_public, "material"),
    (lambda m: mm.with_public(m, {"k_p0": 1.0}), "material"),
    (lambda m: mm.from_public({}, base=m), "base"),
]


@pytest.mark.parametrize(
    ("call", "name"),
    NOT_A_MATERIAL_CASES,
    ids=[
        "simulate",
        "config_for",
        "make_simulator",
        "simulate_batch",
        "stack",
        "BatchedModel",
        "to_public",
        "with_public",
        "from_public",
    ],
)
@pytest.mark.parametrize(
    ("given", "what"),
    [
        (mm.FONTAINEBLEAU, "a SandParams (the sand alone"),
        (mm.CLEAN, "a GroutParams (the grout alone"),
        ({"k_p0": 1.0}, "a dict"),
        # died with AttributeError: 'tuple' object has no attribute 'd50' (check_concrete)
        (mm.Material(tuple(mm.FONTAINEBLEAU), mm.CLEAN), "a Material whose sand is a tuple"),
        (mm.Material(mm.FONTAINEBLEAU, "clean"), "a Material whose grout is a str 'clean'"),
        (mm.Material(None, None), "a Material whose sand is a NoneType"),
    ],
    ids=["sand", "grout", "dict", "Material-tuple", "Material-str", "Material-None"],
)
def test_entry_points_refuse_what_is_not_a_material(call, name, given, what):
    """mm.simulate(scene, mm.FONTAINEBLEAU, e0) died with AttributeError: 'SandParams'
    object has no attribute 'sand', deep in params.to_public."""
    with pytest.raises(TypeError) as info:
        call(given)
    msg = str(info.value)
    assert msg.startswith(f"{name} must be a Material (sand and grout), got {what}")
    assert "micromech.material('fontainebleau')" in msg and "Material(sand=" in msg


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"sand": mm.material()}, "sand must be a preset name (allowed: fontainebleau) or a "),
        ({"grout": mm.FONTAINEBLEAU}, "grout must be a preset name (allowed: clean, intra-j"),
    ],
)
def test_material_refuses_the_wrong_parts(kwargs, fragment):
    with pytest.raises(TypeError) as info:
        mm.material(**kwargs)
    assert fragment in str(info.value)


def test_density_index_out_of_range():
    with pytest.raises(ValueError, match=r"density index I_D=1.5 is outside \[0, 1\]"):
        mm.void_ratio_from_density_index(1.5)


# ------------------------------------------------------------------ scenes
# (builder, keyword arguments, field, expected message fragment)
SCENE_CASES = [
    (
        S.constant_p,
        {"axial_strain_pct": NAN},
        "axial_strain_pct",
        "axial_strain_pct=nan must be finite and nonzero",
    ),
    (S.constant_p, {"axial_strain_pct": 0.0}, "axial_strain_pct", "must be finite and nonzero"),
    (
        S.drained_triaxial,
        {"p0_kpa": -1.0},
        "p0_kpa",
        "p0_kpa=-1.0 is not allowed; it must be finite and > 0",
    ),
    (S.drained_triaxial, {"p0_kpa": 0.0}, "p0_kpa", "must be finite and > 0"),
    (S.drained_triaxial, {"p0_kpa": NAN}, "p0_kpa", "p0_kpa=nan is not allowed"),
    (
        S.drained_triaxial,
        {"axial_strain_pct": 0.0},
        "axial_strain_pct",
        "must be finite and nonzero",
    ),
    (
        S.drained_triaxial,
        {"axial_strain_pct": INF},
        "axial_strain_pct",
        "must be finite and nonzero",
    ),
    # 150 % ran with status 0 to a sample of negative height (session 16)
    (
        S.drained_triaxial,
        {"axial_strain_pct": 150.0},
        "axial_strain_pct",
        "axial_strain_pct=150.0 is not allowed; it must be within (-100, 100) %",
    ),
    (S.constant_p, {"axial_strain_pct": -100.0}, "axial_strain_pct", "within (-100, 100) %"),
    (S.unconfined, {"axial_strain_pct": 100.0}, "axial_strain_pct", "within (-100, 100) %"),
    (S.drained_triaxial, {"steps": 0}, "steps", "steps=0 is not allowed; it must be a whole"),
    (S.drained_triaxial, {"steps": 2.5}, "steps", "steps=2.5 is not allowed; it must be a whole"),
    (S.undrained_triaxial, {"axial_strain_pct": 0.0}, "axial_strain_pct", "nonzero"),
    (S.constant_p, {"p0_kpa": -5.0}, "p0_kpa", "p0_kpa=-5.0 is not allowed"),
    (S.isotropic, {"stress_end_kpa": -5.0}, "stress_end_kpa", "stress_end_kpa=-5.0 is not allowed"),
    (S.isotropic, {"unload_to_kpa": 0.0}, "unload_to_kpa", "unload_to_kpa=0.0 is not allowed"),
    (S.oedometer, {"stress_end_kpa": 0.0}, "stress_end_kpa", "must be finite and > 0"),
    # an end stress not above the start ran an unloading (peak q -23 kPa), unsaid
    (
        S.oedometer,
        {"p0_kpa": 100.0, "stress_end_kpa": 50.0},
        "stress_end_kpa",
        "stress_end_kpa=50.0 is not allowed; the loading must end above p0_kpa=100.0",
    ),
    (S.isotropic, {"p0_kpa": 100.0, "stress_end_kpa": 100.0}, "stress_end_kpa", "unload_to_kpa="),
    (
        S.unconfined,
        {"axial_strain_pct": -1.0},
        "axial_strain_pct",
        "axial_strain_pct=-1.0 is not allowed",
    ),
    (S.unconfined, {"p0_kpa": -1.0}, "p0_kpa", "it must be finite and >= 0"),
    (
        S.cyclic_triaxial,
        {"cycles": 0},
        "cycles",
        "cycles=0 is not allowed; it must be a whole number from 1 to 10000",
    ),
    (S.cyclic_triaxial, {"control": "mixed"}, "control", "allowed: 'strain', 'stress'"),
    (
        S.cyclic_triaxial,
        {"control": "stress"},
        "q_amplitude_kpa",
        "control='stress' needs q_amplitude_kpa",
    ),
    (
        S.cyclic_triaxial,
        {"amplitude_pct": 0.0},
        "amplitude_pct",
        "amplitude_pct=0.0 is not allowed",
    ),
    (
        S.cyclic_triaxial,
        {"control": "stress", "q_amplitude_kpa": -1.0},
        "q_amplitude_kpa",
        "q_amplitude_kpa=-1.0 is not allowed",
    ),
    (S.simple_shear, {"k0": 0.0}, "k0", "k0=0.0 is not allowed"),
    (
        S.simple_shear,
        {"shear_strain_pct": 0.0},
        "shear_strain_pct",
        "shear_strain_pct=0.0 is not allowed",
    ),
    (
        S.mixed_path,
        {"sigma0_kpa": [1, 2, 3], "segments": [{"steps": 10, "eps_11_pct": 1}]},
        "sigma0_kpa",
        "must have 1 or 6 components, got 3",
    ),
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 10, "eps_11": 1}]},
        "segments",
        "unknown keys ['eps_11']; allowed: steps, sigma_IJ_kpa, eps_IJ_pct",
    ),
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 10, "eps_11_pct": 1, "sigma_11_kpa": 5}]},
        "segments",
        "give sigma_11_kpa or eps_11_pct, not both",
    ),
    (S.mixed_path, {"sigma0_kpa": 100, "segments": []}, "segments", "needs at least one segment"),
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 0, "eps_11_pct": 1}]},
        "segments",
        "segment 1 of 1: steps=0 is not allowed",
    ),
    # counts and values too large for a float: were a TypeError of np.isfinite and an
    # OverflowError
    (S.drained_triaxial, {"steps": 10**30}, "steps", f"steps={10**30} is not allowed; it"),
    (S.cyclic_triaxial, {"cycles": 10**30}, "cycles", f"cycles={10**30} is not allowed; it"),
    (S.drained_triaxial, {"p0_kpa": 10**400}, "p0_kpa", "it must be finite and > 0"),
    (S.drained_triaxial, {"axial_strain_pct": -(10**400)}, "axial_strain_pct", "must be finite"),
    (
        S.mixed_path,
        {"sigma0_kpa": 10**400, "segments": [{"steps": 10, "eps_11_pct": 1}]},
        "sigma0_kpa",
        "it must be a finite number",
    ),
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 10, "eps_11_pct": 10**400}]},
        "eps_11_pct",
        "it must be a finite number",
    ),
    # what is no number: was float()'s TypeError, without the field
    (S.drained_triaxial, {"p0_kpa": None}, "p0_kpa", "p0_kpa=None is not allowed; it must be a"),
    # a number's text or a bool: float() read them as numbers, and the scene ran
    (S.drained_triaxial, {"axial_strain_pct": "5"}, "axial_strain_pct", "='5' is not allowed"),
    (S.drained_triaxial, {"p0_kpa": "100"}, "p0_kpa", "p0_kpa='100' is not allowed; it must"),
    (S.drained_triaxial, {"p0_kpa": True}, "p0_kpa", "p0_kpa=True is not allowed; it must be"),
    (S.oedometer, {"p0_kpa": "10"}, "p0_kpa", "p0_kpa='10' is not allowed; it must be a number"),
    (S.isotropic, {"stress_end_kpa": [1, 2]}, "stress_end_kpa", "=[1, 2] is not allowed; it must"),
    # segments not a list of tables: was dict()'s TypeError or ValueError
    (S.mixed_path, {"sigma0_kpa": 100, "segments": None}, "segments", "segments=None is not"),
    (S.mixed_path, {"sigma0_kpa": 100, "segments": [5]}, "segments", "it must be a list of dicts"),
    # too many steps in all: said by simulate(), where the command line could not name
    # the path file
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 600_000, "eps_11_pct": 1}] * 2},
        "segments",
        "the segments' steps add up to 1200000; at most 1000000 are allowed in a run",
    ),
]


@pytest.mark.parametrize(
    ("builder", "kwargs", "field", "fragment"),
    SCENE_CASES,
    ids=[f"{c[0].__name__}-{c[2]}-{i}" for i, c in enumerate(SCENE_CASES)],
)
def test_scene_builder_refuses(builder, kwargs, field, fragment):
    with pytest.raises(ValueError) as info:
        builder(**kwargs)
    assert fragment in str(info.value)
    assert field in str(info.value) or field == "segments"


# Builders that accept a non-finite loading today; each would run a NaN or
# empty programme. Reported; the marker goes when the builder checks its input.
UNCHECKED_SCENE_CASES = [
    (S.cyclic_triaxial, {"mean_pct": NAN}, "mean_pct"),
    (
        S.mixed_path,
        {"sigma0_kpa": 100, "segments": [{"steps": 5, "eps_11_pct": NAN}]},
        "eps_11_pct",
    ),
    (S.mixed_path, {"sigma0_kpa": NAN, "segments": [{"steps": 5, "eps_11_pct": 1}]}, "sigma0_kpa"),
]


@pytest.mark.parametrize(("builder", "kwargs", "field"), UNCHECKED_SCENE_CASES)
def test_scene_builder_refuses_non_finite_loading(builder, kwargs, field):
    with pytest.raises(ValueError, match=field):
        builder(**kwargs)


# ------------------------------------------------------------------ initial state, settings
SCENE = S.drained_triaxial(100.0, 5.0, steps=20)

# (field, value, expected message fragment)
STATE_CASES = [
    ("e0", 0.0, "e0=0 is not allowed: the void ratio must be > 0"),
    ("e0", -0.1, "e0=-0.1 is not allowed"),
    ("e0", NAN, "e0=nan is not allowed"),
    ("e0", INF, "e0=inf is not allowed"),
    ("e0", 1.7, "needs e < 1.660"),
    # n_c = 13.28 - 8 e > 12 contacts per grain: was accepted (e0 = 0.01 ran)
    (
        "e0",
        0.1,
        "e0=0.1 is not allowed: the packing relation n_c = 13.28 - 8 e gives 12.5 contacts "
        "per grain, more than the 12 a sphere can have with spheres of its size (the model's "
        "grains, of diameter d50); the void ratio must be within [0.16, 1.660)",
    ),
    ("e0", 0.159, "e0=0.159 is not allowed"),
    ("rule", "lebedev-74", "unknown orientation rule 'lebedev-74'; allowed:"),
    ("rule", "gauss-0x3", "orientation rule 'gauss-0x3' is too coarse (N = 0, M = 3)"),
    ("rule", "gauss-1x1", "allowed: gauss-NxM with N >= 2 and M >= 5"),
    ("rule", "", "unknown orientation rule ''"),  # (was the scene's default, unsaid)
    # a huge rule: was a numpy MemoryError (a traceback from the command line)
    ("rule", "axisym-100000000", "'axisym-100000000' is too large; allowed: N <= 4096"),
    ("rule", "gauss-8x100000", "'gauss-8x100000' is too large; allowed: N <= 4096, M <="),
    ("rule", "gauss-4096x65536", "and N M <= 1048576"),
    ("scheme", "rk4", "unknown scheme 'rk4'; allowed: 'euler', 'heun'"),
    ("steps", 0, "steps=0 is not allowed; it must be a whole number"),
    ("steps", -3, "steps=-3 is not allowed; it must be a whole number"),
    ("refine", -1, "refine=-1 is not allowed; it must be an integer >= 0"),
    ("unroll", "no", "unroll='no' is not allowed; it must be True or False"),
    # not one number: were float()'s TypeError or ValueError, without the field, or ran
    # (e0=True as 1.0)
    ("e0", None, "e0=None is not allowed: the void ratio must be one number > 0"),
    ("e0", True, "e0=True is not allowed: the void ratio must be one number > 0"),
    ("e0", "abc", "e0='abc' is not allowed: the void ratio must be one number > 0"),
    ("e0", [0.6, 0.7], "e0=[0.6, 0.7] is not allowed: the void ratio must be one number"),
    # ran as 0.6 (float() reads a text), and as its real part
    ("e0", "0.6", "e0='0.6' is not allowed: the void ratio must be one number > 0"),
    ("e0", b"0.6", "e0=b'0.6' is not allowed: the void ratio must be one number > 0"),
    ("e0", np.str_("0.6"), "is not allowed: the void ratio must be one number > 0"),
    ("e0", np.complex128(0.6), "is not allowed: the void ratio must be one number > 0"),
    # was an AttributeError of str.startswith
    ("rule", 32, "orientation rule 32 is not allowed; it must be a name such as"),
    ("steps", 10**30, f"steps={10**30} is not allowed; it must be a whole number"),
    # was a TypeError from inside JAX's scan
    ("dtype", np.int32, "is not allowed; it must be a floating type (jnp.float32 or"),
    ("dtype", "bogus", "dtype='bogus' is not allowed; it must be a floating type"),
]


@pytest.mark.parametrize(("field", "value", "fragment"), STATE_CASES)
def test_simulate_refuses(field, value, fragment):
    kwargs = {"e0": 0.6, field: value}
    with pytest.raises(ValueError) as info:
        mm.simulate(SCENE, mm.material(), **kwargs)
    assert fragment in str(info.value)


def test_a_numpy_integer_refine_is_an_integer():
    """refine=np.int64(1) was refused as 'not an integer'; it is checked, and the next
    argument's error comes."""
    with pytest.raises(ValueError, match="unknown scheme 'rk4'"):
        mm.simulate(SCENE, mm.material(), 0.6, refine=np.int64(1), scheme="rk4")


def test_unusual_void_ratios_pass_impossible_ones_do_not():
    """Below Fontainebleau's e_min (0.51, the index of a standard procedure, which dense
    samples pass; a Material carries none) is unusual, not impossible: it passes. Below
    0.16 the packing relation gives more than 12 contacts per grain: refused, also by
    the batch."""
    from micromech.simulate import check_state

    for e0 in (0.16, 0.3, 0.5, 1.65):
        check_state(SCENE, mm.material(), e0)
    with pytest.raises(ValueError, match=r"e0s=.* is not allowed: every void ratio must be"):
        batch.simulate_batch(SCENE_20, batch.stack([mm.material()] * 2), [0.6, 0.1])
    with pytest.raises(ValueError, match=r"within \[0.16, 1.660\)"):
        batch.simulate_batch(SCENE_20, batch.stack([mm.material()] * 2), [0.6, 1.7])


@pytest.mark.parametrize(
    ("scene", "grout", "fragment"),
    [
        (S.unconfined(2.0), "clean", "scene 'unconfined' needs adhesion (fad0_n > 0)"),
        (
            S.simple_shear(100.0, 5.0),
            "clean",
            "rule 'axisym-12' is axisymmetric but scene 'simple-shear'",
        ),
        (
            S.mixed_path([-100, 100, 100, 0, 0, 0], [{"steps": 5, "eps_11_pct": 1}]),
            "clean",
            "sigma0_kpa's normal stress -100 is not allowed for clean sand",
        ),
        (
            S.mixed_path([-100, 100, 100, 0, 0, 0], [{"steps": 5, "eps_11_pct": 1}]),
            "intra-j-0.175",
            "the initial normal stresses must be >= 0",
        ),
        # a start past the strength (q/p' 2.36) used to run, q held at 550 kPa (session 16)
        (
            S.mixed_path([600, 50, 50, 0, 0, 0], [{"steps": 5, "eps_11_pct": 1}]),
            "clean",
            "is past the strength of this sample at e0=0.6 (the shear force on the most "
            "loaded contact plane is 2",
        ),
        # principal stresses 600, -400 and 100 kPa: refused as CONTACT_LOST at step 1
        (
            S.mixed_path([100, 100, 100, 0, 0, 500], [{"steps": 5, "eps_11_pct": 1}]),
            "clean",
            "puts contact planes in tension beyond their adhesion",
        ),
        (
            S.Scene(
                "x", True, (0.1, 0.1), (S.Segment((S.Row("eps_a", 0.01, True), S.Row("sig_r")), 0),)
            ),
            "clean",
            "has steps=0; need >= 1",
        ),
        (
            S.Scene(
                "x",
                True,
                (0.1, 0.1),
                (S.Segment((S.Row("eps_a", 0.01, True), S.Row("sig_r")), 5, 0.5),),
            ),
            "clean",
            "grading=0.5 is not allowed: >= 1 (small steps first) or <= -1",
        ),
        (
            S.Scene(
                "x", True, (0.1, 0.1), (S.Segment((S.Row("eps_a", 0.01, True), S.Row("eps_a")), 5),)
            ),
            "clean",
            "the control rows of scene 'x' are not independent",
        ),
        (
            S.Scene(
                "x", True, (0.1, 0.1), (S.Segment((S.Row("eps_z", 0.01, True), S.Row("sig_r")), 5),)
            ),
            "clean",
            "unknown axisymmetric control 'eps_z'; allowed: eps_a",
        ),
    ],
    ids=[
        "unconfined-clean",
        "axisym-rule-3d",
        "tension-clean",
        "tension-grout",
        "start-past-strength",
        "start-in-tension",
        "zero-steps",
        "grading",
        "dependent-rows",
        "unknown-row",
    ],
)
def test_simulate_refuses_scene(scene, grout, fragment):
    rule = "axisym-12" if scene.name == "simple-shear" else None
    with pytest.raises(ValueError) as info:
        mm.simulate(scene, mm.material("fontainebleau", grout), 0.6, rule=rule)
    assert fragment in str(info.value)


def test_too_few_steps_for_the_segments():
    with pytest.raises(ValueError, match="steps=5 is too few for 7 segments"):
        S.cyclic_triaxial(100.0, 0.5, cycles=3).with_steps(5)


# ------------------------------------------------------------------ data readers
HEADER = "eps_axial_pct,q_kPa,eps_vol_pct\n"

# (what is wrong, file content, expected message fragment)
READER_CASES = [
    (
        "wrong case",
        "eps_axial_pct,q_kpa\n0,1\n",
        "unknown column 'q_kpa' (wrong case: use 'q_kPa')",
    ),
    ("missing unit", "eps_axial_pct,q\n0,1\n", "unknown column 'q' (missing unit: use 'q_kPa'"),
    ("unknown column", "eps_axial_pct,strength\n0,1\n", "unknown column 'strength'"),
    ("no strain", "q_kPa,eps_vol_pct\n1,2\n", "missing column 'eps_axial_pct'"),
    ("duplicated", "eps_axial_pct,q_kPa,q_kPa\n0,1,2\n", "duplicated column 'q_kPa'"),
    (  # a spreadsheet's trailing empty columns (was: "unknown column ''", or duplicated '')
        "trailing empty columns",
        "eps_axial_pct,q_kPa,,\n0,1,,\n",
        "line 1: column 3 of the header has no name (header: 'eps_axial_pct,q_kPa,,'; a "
        "trailing comma",
    ),
    (  # pandas' to_csv without index=False (the hint was a trailing comma, a spreadsheet)
        "pandas index",
        ",eps_axial_pct,q_kPa\n0,0.1,1\n1,0.2,\n",
        "column 1 of the header has no name (header: ',eps_axial_pct,q_kPa'; the index "
        "column that pandas' DataFrame.to_csv writes unless given index=False: write the "
        "file with index=False, or delete that column); every column needs a name",
    ),
    # (a NaN or empty field elsewhere is a reading not taken: test_data.py)
    (
        "nan strain",
        HEADER + "0,1,0\nnan,2,0.1\n",
        "value nan is not allowed; values must be finite",
    ),
    ("inf", HEADER + "0,1,0\n1,2,inf\n", "value inf is not allowed"),
    ("text", HEADER + "0,1,0\n1,abc,0.1\n", "'abc' is not a number"),
    (
        "empty strain",
        HEADER + ",1,0\n",
        "an empty field is not a number; the axial strain is needed in every row",
    ),
    ("ragged", HEADER + "0,1\n", "ragged row with 2 values"),
    ("not increasing", HEADER + "0,1,0\n1,2,0\n1,3,0\n", "must be strictly increasing"),
    ("reversal", HEADER + "0,1,0\n2,2,0\n1,3,0\n", "must be strictly increasing"),
    ("empty file", "", "empty file (no header line)"),
    ("header only", HEADER, "no data rows after the header"),
    ("meta twice", "# e0 = 0.6\n# e0 = 0.7\n" + HEADER + "0,1,0\n", "meta key 'e0' already given"),
    (  # as spreadsheets set to a decimal comma export CSV (was: a hint about units)
        "semicolons",
        "eps_axial_pct;q_kPa;eps_vol_pct\n0;1;0\n1;2;0.1\n",
        "line 1: the header 'eps_axial_pct;q_kPa;eps_vol_pct' holds ';'; the file looks "
        "semicolon-delimited",
    ),
    (
        "semicolons, decimal commas",
        "# e0 = 0.6\nq_kPa;eps_axial_pct\n1,5;0\n",
        "line 2: the header 'q_kPa;eps_axial_pct' holds ';'",
    ),
    (
        "semicolon in one name",
        "eps_axial_pct,q_kPa;eps_vol_pct\n0,1\n",
        "columns must be separated by commas",
    ),
    # a comma-separated header over rows with semicolons: was "ragged row with 2 values"
    # or "'1;2' is not a number"
    (
        "semicolons in a row",
        HEADER + "0,1,0\n1.0;2.0,0.1\n",
        "line 3: the row '1.0;2.0,0.1' holds ';' (the header, line 1, is comma-separated); "
        "the row looks semicolon-delimited",
    ),
    (
        "semicolon-delimited rows",
        "# e0 = 0.6\neps_axial_pct,q_kPa\n0;1\n1;2\n",
        "line 3: the row '0;1' holds ';' (the header, line 2, is comma-separated)",
    ),
    (
        "semicolon in a row, as many fields",
        HEADER + "0,1,0\n1;5,2,0.1\n",
        "line 3: the row '1;5,2,0.1' holds ';'",
    ),
    (
        "tab-delimited rows",
        HEADER + "0\t1\t0\n",
        "line 2: the row '0\\t1\\t0' holds tabs and no comma (the header, line 1, is "
        "comma-separated); the row looks tab-delimited",
    ),
    (  # (was: a hint about units, as for semicolons)
        "tabs",
        "eps_axial_pct\tq_kPa\teps_vol_pct\n0\t1\t0\n1\t2\t0.1\n",
        "holds tabs and no comma; the file looks tab-delimited",
    ),
]


@pytest.mark.parametrize(
    ("what", "content", "fragment"), READER_CASES, ids=[c[0] for c in READER_CASES]
)
def test_read_csv_refuses(tmp_path, what, content, fragment):
    path = tmp_path / "test.csv"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(DataError) as info:
        read_csv(path)
    assert fragment in str(info.value)
    assert str(path) in str(info.value)  # the message names the file


def test_read_csv_unreadable(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        read_csv(tmp_path / "missing.csv")
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(DataError, match="cannot read file"):
        read_csv(path)


def test_labtest_refuses_non_numeric_column():
    with pytest.raises(DataError, match="column 'q_kPa' is not numeric"):
        LabTest("t", {"eps_axial_pct": [0.0, 1.0], "q_kPa": ["a", "b"]})


# ------------------------------------------------------------------ command line
# (flags, expected message fragment); every case fails before any simulation runs.
CLI_USAGE_CASES = [  # argparse: exits 2 with "micromech: error: ...", one line
    (["--e0", "abc"], "argument --e0: 'abc' is not a number"),
    (["--e0", "nan"], "'nan' is not allowed; it must be finite"),
    (["--steps", "0"], "argument --steps: 0 is not allowed; it must be >= 1"),
    (["--steps", "2.5"], "'2.5' is not an integer"),
    (["--scene", "nope"], "argument --scene: invalid choice: 'nope'"),
    (["--scheme", "rk4"], "argument --scheme: invalid choice: 'rk4'"),
    # argparse kept the last of an option given twice (ran 200 steps, wrote b.csv)
    (["--steps", "100", "--steps", "200"], "--steps given twice: 100 and 200; give it once"),
    (["--steps", "100", "--step", "200"], "--steps given twice: 100 and 200"),  # (abbreviated)
    (["--e0", "0.6", "--e0", "0.7"], "--e0 given twice: 0.6 and 0.7; give it once"),
    (["--scheme", "heun", "--scheme", "euler"], "--scheme given twice: 'heun' and 'euler'"),
]
CLI_CHECK_CASES = [  # the command's checks: exit 2 with "micromech: error: ..."
    (["--set", "k_n0=-1"], "parameter k_n0=-1 is outside its allowed range (0, inf)"),
    (["--set", "foo=1"], "unknown parameter 'foo'"),
    (["--set", "k_n0"], "--set 'k_n0' is malformed; expected NAME=VALUE"),
    (["--set", "phi_mu_deg=abc"], "phi_mu_deg='abc' is not a number"),
    # ran with the last (k_p0 = 2), as argparse kept the last of a flag given twice
    (
        ["--set", "k_p0=1", "--set", "m=0.5", "--set", "k_p0=2"],
        "--set k_p0 given twice: 'k_p0=1' and 'k_p0=2'; give each name once",
    ),
    # the library's messages name its keywords (amplitude_pct=...), the CLI's the flags
    (["--p0-kpa", "-5"], "error: --p0-kpa=-5.0 is not allowed; it must be finite and > 0"),
    (["--axial-strain-pct", "0"], "error: --axial-strain-pct=0.0 must be finite and nonzero"),
    (
        ["--scene", "cyclic-triaxial", "--amplitude-pct", "0"],
        "error: --amplitude-pct=0.0 is not allowed; it must be finite and > 0",
    ),
    (
        ["--scene", "cyclic-triaxial", "--cycles", "20000"],
        "error: --cycles=20000 is not allowed; it must be a whole number from 1 to 10000",
    ),
    (
        ["--scene", "simple-shear", "--shear-strain-pct", "0"],
        "error: --shear-strain-pct=0.0 is not allowed",
    ),
    (["--scene", "isotropic", "--stress-end-kpa", "0"], "error: --stress-end-kpa=0.0 is not"),
    (
        ["--scene", "isotropic", "--p0-kpa", "100", "--stress-end-kpa", "50"],
        "error: --stress-end-kpa=50.0 is not allowed; the loading must end above "
        "--p0-kpa=100.0, where it starts (to unload, load above it first and then give "
        "--unload-to-kpa=STRESS",
    ),
    (
        ["--scene", "oedometer", "--p0-kpa", "400", "--stress-end-kpa", "400"],
        "error: --stress-end-kpa=400.0 is not allowed; the loading must end above",
    ),
    (
        ["--scene", "oedometer", "--stress-end-kpa", "100", "--unload-to-kpa", "200"],
        "error: --unload-to-kpa=200.0 is not allowed; an unloading must end below "
        "--stress-end-kpa=100.0",
    ),
    (
        ["--scene", "unconfined", "--grout", "intra-j-0.175", "--p0-kpa", "-1"],
        "error: --p0-kpa=-1.0 is not allowed; it must be finite and >= 0",
    ),
    (["--steps", "2000000"], "error: --steps=2000000 is not allowed; it must be a whole number"),
    (
        ["--scene", "cyclic-triaxial", "--steps", "5"],
        "error: --steps=5 is too few for 7 segments",
    ),
    (["--e0", "0"], "error: --e0=0 is not allowed: the void ratio must be > 0"),
    (["--e0", "1.7"], "needs e < 1.660"),
    (["--e0", "0.1"], "error: --e0=0.1 is not allowed: the packing relation n_c = 13.28"),
    (["--material", "granite"], "unknown material preset 'granite'"),
    (["--grout", "epoxy"], "unknown grout preset 'epoxy'"),
    (["--xi", "5"], "--xi without --grout or --params needs --fad0-n"),
    (["--grout", "intra-j-0.175", "--eta-b-mm", "0"], "eta_b_mm=0 is outside its allowed range"),
    (["--stress-end-kpa", "100"], "--stress-end-kpa does not apply to scene drained-triaxial"),
    (["--rule", "lebedev-74"], "unknown orientation rule 'lebedev-74'"),
    (["--rule", "axisym-100000000"], "--rule: orientation rule 'axisym-100000000' is too large"),
    (["--rule", ""], "--rule: unknown orientation rule ''; allowed:"),
    (["--scene", "unconfined"], "needs adhesion (fad0_n > 0)"),
    (["--scene", "mixed"], "--scene mixed needs --path PATH.toml"),
    (["--params", "{missing}"], "cannot read the file"),
    (["--params", "{bad_json}"], "not valid JSON"),
    (["--params", "{bad_value}"], "k_p0=-3 is outside its allowed range"),
    (["--out", "{no_dir}"], "does not exist or is not a directory"),
]


def _cli_args(tmp_path, flags):
    (tmp_path / "bad.json").write_text("{not json", encoding="utf-8")
    (tmp_path / "bad_value.json").write_text(json.dumps({"params": {"k_p0": -3}}))
    subs = {
        "{missing}": str(tmp_path / "missing.json"),
        "{bad_json}": str(tmp_path / "bad.json"),
        "{bad_value}": str(tmp_path / "bad_value.json"),
        "{no_dir}": str(tmp_path / "no" / "such" / "dir" / "out.csv"),
    }
    flags = [subs.get(f, f) for f in flags]
    base = {"--scene": "drained-triaxial", "--out": str(tmp_path / "out.csv"), "--e0": "0.6"}
    for i in range(0, len(flags) - 1):
        if flags[i] in base:
            base.pop(flags[i])
    argv = ["simulate"]
    for k, v in base.items():
        argv += [k, v]
    return argv + flags


@pytest.mark.parametrize(
    ("flags", "fragment"),
    CLI_USAGE_CASES + CLI_CHECK_CASES,
    ids=[" ".join(c[0]) for c in CLI_USAGE_CASES + CLI_CHECK_CASES],
)
def test_cli_simulate_bad_input(tmp_path, capsys, flags, fragment):
    cli = pytest.importorskip("micromech.cli", reason="the command line is not written yet")
    argv = _cli_args(tmp_path, flags)
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert fragment in err
    assert "Traceback" not in err
    # one line, as every error of the command line (argparse printed its usage before
    # "micromech simulate: error: ...")
    assert err.startswith("micromech: error:") and err.count("\n") == 1, err
    assert not (tmp_path / "out.csv").exists()


# ------------------------------------------------------------------ nothing lost
def _result(n=5):
    cols = {name: np.linspace(0.0, 1.0, n) for name in observables.REQUIRED_CSV}
    cols["step"] = np.arange(n, dtype=float)
    return Result("drained-triaxial", cols, 0, "completed", None, {"k_n0": 2.7e4}, {"steps": n - 1})


def _partial_savetxt(fh, data, **kwargs):
    fh.write("0.1,0.2\n")  # part of the rows reached the file, then the disk filled up
    raise OSError(28, "No space left on device")


def _failing_replace(src, dst):
    raise OSError(13, "Permission denied")


def _leftovers(directory, keep):
    return sorted(p.name for p in directory.iterdir() if p.name not in keep)


@pytest.mark.parametrize("failure", ["write", "replace"])
def test_result_to_csv_is_atomic(tmp_path, monkeypatch, failure):
    path = tmp_path / "res.csv"
    _result().to_csv(path)
    old = path.read_bytes()
    assert old.count(b"\n") == 5 + 1 + 4  # rows, header, comments (message, status, steps, k_n0)
    if failure == "write":
        monkeypatch.setattr(observables.np, "savetxt", _partial_savetxt)
    else:
        monkeypatch.setattr(_atomic.os, "replace", _failing_replace)
    with pytest.raises(OSError):
        _result(9).to_csv(path)
    with pytest.raises(OSError):
        _result(9).to_csv(tmp_path / "new.csv")
    monkeypatch.undo()
    assert path.read_bytes() == old  # the old file is intact
    assert _leftovers(tmp_path, {"res.csv"}) == []  # no partial new file, no temp file


@pytest.mark.parametrize(
    "columns, fragment",
    [
        # NumPy's own "All-NaN slice encountered" and "argmax of an empty sequence"
        ({"q_kPa": np.full(3, NAN)}, "q_kPa is not finite at any of its 3 rows (completed)"),
        ({"q_kPa": np.zeros(0)}, "this 'drained-triaxial' result has no rows (completed)"),
        ({"p_kPa": np.ones(3)}, "has no 'q_kPa' column, so no peak; its columns: p_kPa"),
    ],
)
def test_result_peak_of_no_rows_says_so(columns, fragment):
    res = Result("drained-triaxial", columns, 0, "completed", None)
    with pytest.raises(ValueError, match=re.escape(fragment)):
        res.peak()


def test_result_peak_skips_rows_without_a_finite_q():
    res = _result()
    res.columns["q_kPa"] = np.array([0.0, 2.0, NAN, INF, 1.0])
    assert res.peak()["q_kPa"] == 2.0
    assert res.peak()["step"] == 1.0


def test_result_to_csv_missing_directory(tmp_path):
    with pytest.raises(OSError):
        _result().to_csv(tmp_path / "absent" / "res.csv")
    assert list(tmp_path.iterdir()) == []


def test_result_to_csv_unwritable_value_leaves_old_file(tmp_path):
    path = tmp_path / "res.csv"
    _result().to_csv(path)
    old = path.read_bytes()
    bad = _result()
    bad.columns["q_kPa"] = np.array(["x"] * 5, dtype=object)
    with pytest.raises((ValueError, TypeError)):
        bad.to_csv(path)
    assert path.read_bytes() == old
    assert _leftovers(tmp_path, {"res.csv"}) == []


def test_calibration_plots_are_written_whole_or_not_at_all(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from matplotlib.figure import Figure

    from calibrate import plots

    strain = np.array([0.0, 1.0, 2.0])
    data = SimpleNamespace(strain=strain, columns={"q_kPa": np.array([0.0, 50.0, 60.0])})
    problem = SimpleNamespace(
        config=SimpleNamespace(tests=[SimpleNamespace(name="tx", columns=["q_kPa"], data=data)])
    )
    ev = SimpleNamespace(paths=[{"eps_axial_pct": strain, "q_kPa": np.array([0.0, 48.0, 61.0])}])
    doc = {
        "loss": 1.0,
        "correlation": {"names": ["xi"], "matrix": [[1.0]]},
        "identifiability": {"directions": [{"std": 0.01}], "thresholds": {"weak": 0.1}},
    }
    files = plots.save_calibration_plots(problem, ev, doc, tmp_path)
    old = {f.name: f.read_bytes() for f in files}
    assert sorted(old) == ["correlation.png", "fit.png", "fit_tx.png", "singular_values.png"]

    def disk_full(self, target, **kwargs):  # part of the image written, then ENOSPC
        if hasattr(target, "write"):
            target.write(b"\x89PNG partial")
        else:
            with open(target, "wb") as fh:
                fh.write(b"\x89PNG partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", disk_full)
    with pytest.raises(OSError):
        plots.save_calibration_plots(problem, ev, doc, tmp_path)
    monkeypatch.undo()
    assert {f.name: f.read_bytes() for f in files} == old  # the earlier figures intact
    assert _leftovers(tmp_path, set(old)) == []  # no partial file, no temp file

    # a later figure that cannot be drawn: the figures before it were written already, a
    # set half of this result's and half of the earlier one's
    old = {f.name: f.read_bytes() for f in files}
    monkeypatch.setattr(plots.Figure, "savefig", _savefig_fails_on_the_third())
    with pytest.raises(OSError):
        plots.save_calibration_plots(problem, ev, doc | {"loss": 2.0}, tmp_path)
    monkeypatch.undo()
    assert {f.name: f.read_bytes() for f in files} == old
    assert _leftovers(tmp_path, set(old)) == []
    new = plots.save_calibration_plots(problem, ev, doc | {"loss": 2.0}, tmp_path)
    assert new == files and (tmp_path / "fit.png").read_bytes() != old["fit.png"]


def _savefig_fails_on_the_third():
    from matplotlib.figure import Figure

    savefig, calls = Figure.savefig, []

    def fails(self, *args, **kwargs):
        calls.append(self)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return savefig(self, *args, **kwargs)

    return fails


def test_labtest_write_csv_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "lab.csv"
    test = LabTest("t", {"eps_axial_pct": [0.0, 1.0, 2.0], "q_kPa": [0.0, 5.0, 7.0]}, {"e0": 0.6})
    write_csv(path, test)
    old = path.read_bytes()
    monkeypatch.setattr(data_mod.os, "replace", _failing_replace)
    with pytest.raises(OSError):
        write_csv(path, LabTest("t", {"eps_axial_pct": [0.0, 3.0], "q_kPa": [0.0, 1.0]}))
    monkeypatch.undo()
    assert path.read_bytes() == old
    assert _leftovers(tmp_path, {"lab.csv"}) == []
    assert read_csv(path).columns["q_kPa"].tolist() == [0.0, 5.0, 7.0]


def test_fuzz_report_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "fuzz.json"
    fuzzing._write_json_atomic(str(path), {"records": [1, 2]})
    old = path.read_bytes()
    monkeypatch.setattr(fuzzing.os, "replace", _failing_replace)
    with pytest.raises(OSError):
        fuzzing._write_json_atomic(str(path), {"records": [math.pi] * 100})
    monkeypatch.undo()
    assert path.read_bytes() == old
    assert _leftovers(tmp_path, {"fuzz.json"}) == []
    assert os.path.getsize(path) == len(old)


# ------------------------------------------------------------------ the Python APIs
# (what notebook users call besides mm.simulate; none of these compiles a simulation)
def _spec():
    from calibrate.model import TestSpec

    return TestSpec("t", SCENE_20, 0.6)


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        (dict(materials_stacked=mm.material(), e0s=[]), ValueError, "the batch is empty"),
        (dict(e0s=True), ValueError, "e0s=True is not allowed: the void ratios must be numbers"),
        (dict(e0s=["a", "b"]), ValueError, "e0s=['a', 'b'] is not allowed"),
        (dict(e0s="0.6"), ValueError, "e0s='0.6' is not allowed: the void ratios must be"),
        (dict(e0s=["0.6", "0.7"]), ValueError, "e0s=['0.6', '0.7'] is not allowed"),
        (dict(scene="drained-triaxial"), TypeError, "scene must be a Scene, got a str"),
        (dict(cfg="axisym-32"), TypeError, "cfg must be a micromech.integrator.Config"),
        (dict(dtype=np.int32), ValueError, "it must be a floating type"),
        (dict(shard="no"), ValueError, "shard='no' is not allowed; it must be True or False"),
        (
            dict(materials_stacked="negative"),
            ValueError,
            "materials_stacked[0]: parameter k_p0=-5 is outside its allowed range (0, inf)",
        ),
        (
            dict(materials_stacked="bools"),
            ValueError,
            "materials_stacked: parameter fad0_n=array([ True, False]) is not allowed (bool)",
        ),
    ],
    ids=[
        "empty",
        "bool-e0s",
        "str-e0s",
        "number-text-e0s",
        "number-texts-e0s",
        "scene",
        "cfg",
        "dtype",
        "shard",
        "out-of-range",
        "bool-field",
    ],
)
def test_simulate_batch_refuses_bad_input(kwargs, error, fragment):
    """An empty batch died with an IndexError, a bool e0s ran as e0 = 1, a text e0s
    ("0.6") ran as its number, a string scene or cfg died with AttributeError, an int
    dtype in JAX's scan, shard='no' sharded, a member with k_p0 < 0 ran (q of GPa), and a
    bool array of f_ad0 ran as 1 N and 0 N (cast to float before the members' check)."""
    m = mm.material()
    args = dict(scene=SCENE_20, materials_stacked=batch.stack([m, m]), e0s=0.6)
    if kwargs.get("materials_stacked") == "negative":
        kwargs = dict(
            materials_stacked=mm.Material(m.sand._replace(k_p0=np.array([-5.0, 1.0])), m.grout)
        )
    if kwargs.get("materials_stacked") == "bools":
        grout = m.grout._replace(fad0=np.array([True, False]))
        kwargs = dict(materials_stacked=mm.Material(m.sand, grout))
    args.update(kwargs)
    with pytest.raises(error) as info:
        batch.simulate_batch(**args)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("k_p0", np.ones(2), "materials[1]: parameter k_p0 has the shape (2,); it must be one"),
        ("k_p0", "5", "materials[1]: parameter k_p0='5' is not allowed (<U1); every parameter"),
        ("m", True, "materials[1]: parameter m=True is not allowed (bool)"),
    ],
    ids=["array", "str", "bool"],
)
def test_stack_names_the_member_and_the_field(field, value, fragment):
    """A member with an array, a string or a bool field died in jnp.stack ("Cannot
    stack arrays with different numbers of dimensions", "Value '5' with dtype <U1 is not a
    valid JAX array type") or was stacked as a number, naming neither."""
    m = mm.material()
    with pytest.raises(ValueError) as info:
        batch.stack([m, m._replace(sand=m.sand._replace(**{field: value}))])
    assert fragment in str(info.value)


def test_stack_takes_the_complex_materials_of_complex_steps():
    """Since its field check (session 22) stack refused a complex material as "not
    allowed (complex128)", which make_simulator's complex-step function takes and vmaps
    over; stacked, the members run as each alone. simulate_batch, which computes in a
    real type, refuses one, saying that a real number is needed."""
    scene = S.drained_triaxial(100.0, 2.0, steps=6)
    cfg = mm.config_for(scene, mm.material())
    csim = mm.make_simulator(scene, cfg, dtype=jnp.complex128)
    members = [mm.material(k_p0=k) for k in (5000.0, 9000.0)]
    cmats = [jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.complex128), m) for m in members]
    stacked = batch.stack(cmats)
    assert stacked.sand.k_p0.dtype == jnp.complex128 and stacked.sand.k_p0.shape == (2,)
    q = mm.jit(jax.vmap(csim))(stacked, jnp.full(2, 0.6 + 0j))["q"]  # (one compile)
    for i, m in enumerate(members):
        one = mm.make_simulator(scene, cfg)(m, 0.6)["q"]
        np.testing.assert_allclose(np.real(q[i]), one, rtol=1e-12)
    assert abs(float(np.real(q[1, -1] - q[0, -1]))) > 1e-3  # (the members differ)
    with pytest.raises(ValueError) as info:
        batch.simulate_batch(scene, stacked, 0.6, cfg)
    assert "materials_stacked: parameter d50_mm=Array([0.21+0.j, 0.21+0.j]" in str(info.value)
    assert "is not allowed (complex128); every parameter must be a real number" in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        (dict(names="xi"), TypeError, "names='xi' must be a sequence of names"),
        (dict(names=["bogus"]), ValueError, "names: unknown parameter 'bogus'; allowed: d50_mm"),
        (dict(names=["xi", "xi"]), ValueError, "names=['xi', 'xi'] names a parameter twice"),
        (dict(specs=[SCENE_20]), TypeError, "specs[0] must be a TestSpec(name, scene, e0)"),
        (dict(ties={"bogus": "xi"}), ValueError, "unknown parameter 'bogus'"),
        (dict(dtype=np.int32), ValueError, "it must be a floating type (jnp.float32 or"),
        (
            dict(material="negative"),
            ValueError,
            "parameter k_p0=-1 is outside its allowed range (0, inf)",
        ),
    ],
    ids=["names-str", "names-unknown", "names-twice", "spec", "tie", "dtype", "material"],
)
def test_batched_model_refuses_bad_input(kwargs, error, fragment):
    """names='xi' was read as ('x', 'i'); unknown or repeated names, a tie's unknown
    target (KeyError), an integer dtype (which died in the scan, naming its carries) and
    a fixed value out of range passed the constructor."""
    from calibrate.model import BatchedModel

    m = mm.material("fontainebleau", "intra-j-0.175")
    if kwargs.get("material") == "negative":
        kwargs = dict(material=mm.Material(m.sand._replace(k_p0=-1.0), m.grout))
    args = dict(specs=[_spec()], material=m, names=["xi"])
    args.update(kwargs)
    with pytest.raises(error) as info:
        BatchedModel(**args)
    assert fragment in str(info.value)


@pytest.mark.parametrize("theta", [[20.0], [20.0, 13500.0, 1.0], 20.0, [[20.0, 13500.0]]])
def test_batched_model_refuses_theta_of_another_length(theta):
    """A short theta read its last value again for the missing parameters (JAX clamps an
    index), a long one had its extra values ignored: both returned a wrong result."""
    from calibrate.model import BatchedModel

    model = BatchedModel([_spec()], mm.material("fontainebleau", "intra-j-0.175"), ["xi", "k_p0"])
    with pytest.raises(ValueError, match=r"theta has the shape .*; it must be \(2,\), one value"):
        model.observe(theta)


def _objective(series=None):
    from calibrate.model import BatchedModel
    from calibrate.objective import Objective, Series
    from calibrate.transforms import Transform

    model = BatchedModel([_spec()], mm.material(), ["k_p0"])
    if series is None:
        series = [Series(0, "q_kPa", [1.0, 2.0], [100.0, 150.0])]
    return Objective(model, series, Transform.for_names(["k_p0"]))


def test_objective_refuses_bad_series_and_z():
    """No series died in np.concatenate, a float or bool test index passed (True as test
    1), a bool weight counted as 1, and a z of another length died in the compiled
    program's argument check (and in optimise, likewise)."""
    from calibrate.objective import Series
    from calibrate.optimise import OptimiseOptions, optimise

    with pytest.raises(ValueError, match="series is empty"):
        _objective([])
    for test in (0.5, True):
        with pytest.raises(ValueError, match=rf"test={test!r} is not allowed; it must be the"):
            _objective([Series(test, "q_kPa", [1.0], [1.0])])
    for weight in (True, "2"):
        with pytest.raises(ValueError, match=rf"weight={weight!r} must be finite and > 0"):
            Series(0, "q_kPa", [1.0], [1.0], weight=weight)
    obj = _objective()
    for z in ([], [1.0, 2.0]):
        with pytest.raises(ValueError, match=r"z has the shape .*; it must be \(1,\)"):
            obj.evaluate(z)
    with pytest.raises(ValueError, match=r"z0 has the shape \(\); it must be 1-d"):
        optimise(obj, 1.0, progress=None)
    with pytest.raises(ValueError, match=r"frozen=\(3,\) is not allowed: z0 has 1 coordinates"):
        optimise(obj, [1.0], OptimiseOptions(frozen=(3,)), progress=None)
    with pytest.raises(TypeError, match="options must be an OptimiseOptions, got a dict"):
        optimise(obj, [1.0], {"max_iter": 2}, progress=None)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        (dict(frozen=(-1,)), "frozen=(-1,) is not allowed"),
        (dict(frozen="0"), "frozen='0' is not allowed"),
        (dict(ftol=True), "ftol=True is not allowed"),
    ],
    ids=["frozen-negative", "frozen-str", "ftol-bool"],
)
def test_optimise_options_refuse_bad_values(kwargs, fragment):
    """frozen=(-1,) froze the last coordinate, frozen='0' was read as the index 0 and
    ftol=True as 1."""
    from calibrate.optimise import OptimiseOptions

    with pytest.raises(ValueError) as info:
        OptimiseOptions(**kwargs)
    assert fragment in str(info.value)


def test_simulate_batch_names_the_first_bad_member_of_many():
    # (one check per field over the whole batch: a loop over 1024 members took 0.17 s,
    # about the batch's own run time)
    m = mm.material("fontainebleau", "intra-j-0.175")
    k_p0 = np.full(1024, m.sand.k_p0)
    k_p0[[700, 900]] = -5.0
    xi = np.full(1024, m.grout.xi)
    xi[800] = np.nan
    stacked = mm.Material(m.sand._replace(k_p0=k_p0), m.grout._replace(xi=xi))
    with pytest.raises(ValueError) as info:
        batch.simulate_batch(SCENE_20, stacked, 0.6)
    assert str(info.value).startswith("materials_stacked[700]: parameter k_p0=-5 is outside")
    stacked = mm.Material(m.sand._replace(k_p0=np.abs(k_p0)), m.grout._replace(xi=xi))
    with pytest.raises(ValueError, match=r"materials_stacked\[800\]: parameter xi=nan"):
        batch.simulate_batch(SCENE_20, stacked, 0.6)


# ------------------------------------------------------------------ calibrate.sensitivity
GROUT = mm.material("fontainebleau", "intra-j-0.175")
SENSITIVITY_CASES = [
    # (function, keyword arguments, error, expected message fragment)
    ("path", dict(names="xi"), TypeError, "names='xi' must be a sequence of names, e.g. ['xi']"),
    ("path", dict(names=[]), ValueError, "names is empty; give at least one parameter"),
    ("path", dict(quantities=["q"]), ValueError, "quantities: unknown quantity 'q'; allowed: "),
    ("path", dict(quantities="q_kPa"), TypeError, "quantities='q_kPa' must be a sequence"),
    ("path", dict(quantities=[]), ValueError, "quantities is empty; give at least one quantity"),
    (
        "path",
        dict(quantities=["q_kPa", "q_kPa"]),
        ValueError,
        "quantities=['q_kPa', 'q_kPa'] names a quantity twice",
    ),
    (
        "path",
        dict(material=mm.material("fontainebleau")),
        ValueError,
        "names: xi=0 in the material; a sensitivity to log(xi) needs xi > 0",
    ),
    ("map", dict(specs=[]), ValueError, "specs is empty; give at least one TestSpec"),
    ("map", dict(quantities=["G"]), ValueError, "quantities: unknown quantity 'G'"),
    (
        "batch",
        dict(values=[[NAN]]),
        ValueError,
        "values[0, 0]: parameter xi=nan is outside its allowed range [0, inf)",
    ),
    (
        "batch",
        dict(values=[[12.0], [-1.0]]),
        ValueError,
        "values[1, 0]: parameter xi=-1 is outside its allowed range [0, inf)",
    ),
    ("batch", dict(values=[[True]]), ValueError, "values of dtype bool are not allowed"),
    ("batch", dict(values=[["12"]]), ValueError, "values of dtype <U2 are not allowed"),
    ("batch", dict(values=np.zeros((0, 1))), ValueError, "values has no rows"),
    ("batch", dict(names="xi"), TypeError, "names='xi' must be a sequence of names"),
    ("batch", dict(quantities=["q"]), ValueError, "quantities: unknown quantity 'q'"),
    # a quantity the model does not report for the test (a clean sand's bond_ratio) died
    # with a KeyError 'bond_ratio'
    *(
        (
            function,
            dict(material=mm.material(), names=["k_p0"], quantities=["q_kPa", "bond_ratio"]),
            ValueError,
            f"quantities: the model does not report 'bond_ratio' for test {test!r} (bond_ratio "
            "needs a grouted material); reported: eps_vol_pct, q_kPa,",
        )
        for function, test in (("path", "test"), ("map", "t"), ("batch", "test"))
    ),
]


@pytest.mark.parametrize(("function", "kwargs", "error", "fragment"), SENSITIVITY_CASES)
def test_sensitivity_functions_refuse_bad_input(function, kwargs, error, fragment):
    """names='xi' was read as ['x', 'i'] ('unknown parameter 'x''), an unknown or string
    quantity died with KeyError 'q', no quantities gave a NaN map, a clean sand's xi = 0
    gave sensitivities of zero (log(0)), and evaluate_batch ran NaN, negative and True
    values (xi = NaN: q of 1.8 kPa with status 0)."""
    from calibrate.model import TestSpec
    from calibrate.sensitivity import evaluate_batch, path_sensitivity, sensitivity_map

    args = dict(material=GROUT, names=["xi"], quantities=["q_kPa"])
    if function == "path":
        call, args = path_sensitivity, dict(scene=SCENE_20, e0=0.6, **args)
    elif function == "map":
        call, args = sensitivity_map, dict(specs=[TestSpec("t", SCENE_20, 0.6)], **args)
    else:
        call, args = evaluate_batch, dict(scene=SCENE_20, e0=0.6, values=[[12.0]], **args)
    args.update(kwargs)
    with pytest.raises(error) as info:
        call(**args)
    assert fragment in str(info.value)


# ------------------------------------------------------------------ calibrate.compare
@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (dict(budget={"newton": 5}), "budget 'newton': optimiser='newton' is not allowed"),
        (dict(budget={"lm": 0}), "budget 'lm': max_iter=0 is not allowed"),
        (dict(budget={"adam": 2.5}), "budget 'adam': max_iter=2.5 is not allowed"),
        (dict(learning_rate=-1.0), "budget 'lm': learning_rate=-1.0 is not allowed"),
        (dict(repeats=0), "repeats=0 is not allowed; it must be a whole number >= 1"),
    ],
    ids=["method", "zero-iterations", "float-iterations", "learning-rate", "repeats"],
)
def test_compare_refuses_bad_settings_before_the_compile(tmp_path, call, fragment):
    """An unknown optimiser or 0 iterations was refused by optimise only after the
    problem had compiled (a minute for the twin), and compile_cost(repeats=0) divided
    by zero after two compiles: they are refused before the configuration is read."""
    from calibrate.compare import compare, compile_cost

    config = tmp_path / "absent.toml"  # (never read)
    with pytest.raises(ValueError) as info:
        if "repeats" in call:
            compile_cost(config, **call)
        else:
            compare(config, **call)
    assert fragment in str(info.value)


def test_python_m_calibrate_compare_reports_bad_input_without_a_traceback(tmp_path, capsys):
    from calibrate.compare import main

    with pytest.raises(SystemExit) as info:
        main([str(tmp_path / "absent.toml"), "--lm-iter", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "python -m calibrate.compare: error: budget 'lm': max_iter=0" in err, err
    with pytest.raises(SystemExit):
        main([str(tmp_path / "absent.toml")])
    assert "absent.toml" in capsys.readouterr().err
