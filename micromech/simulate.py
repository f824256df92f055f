"""The simulation driver: one jitted entry point per configuration.

``simulate`` is the convenient front (checks, defaults, user units); ``make_simulator``
returns the pure, differentiable function ``(material, e0) -> observables`` behind it,
for calibration, sensitivity studies and ``vmap`` over parameter sets.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from . import integrator as itg
from . import symmetry
from ._compile import jit
from .observables import Result, derive, user_columns
from .orientations import get_rule, mirror_half
from .packing import check_void_ratio
from .params import (
    Material,
    check_fields,
    check_material,
    dtype_of,
    to_public,
    traced_field,
    validate,
)
from .scenes import MAX_STEPS, Scene, build_cavitation, build_controls, sigma0_reduced

DEFAULT_AXISYM_RULE = "axisym-32"
DEFAULT_GENERAL_RULE = "gauss-6x12"
# Simple shear needs a fine 3D rule, in azimuth above all: constant-volume shear of dense
# sand multiplies p' by 94 over 10 % of shear strain, and the growth amplifies the rule's
# error. Peak q of clean dense sand at 100 steps against gauss-48x512 (2216 kPa):
# gauss-6x12 -10 %, 12x24 +6 %, 16x64 +1.0 %, 12x128 -0.55 %, 16x128 -0.36 %, 16x256
# -0.18 %; the azimuths converge only from about 128 (12x96 -1.3 %, 12x64 +0.8 %). At
# the default 200 steps gauss-16x128 is 0.41 % from gauss-32x256 with 1600, partly by a
# cancellation: on fine rules the steps matter, not monotonically (docs/performance-history.md,
# session 7). Grouted, every rule from 12x128 on stops at 0.8 % shear strain with a
# contact in tension (p' < 0), as the finest do; gauss-6x12 misses it and runs on to
# 21 MPa (reproduce:
# benchmarks/scene_defaults.py --scenes simple-shear --rules gauss-6x12,gauss-16x128)
# A mixed path (scenes.mixed_path) loads whatever axes its table names, and the product
# rules' poles are on x3: a table that loads x1 (the README's example) puts its axis on
# their equator, where coarse rules part the radial strains (gauss-6x12: eps_22 -0.163
# and eps_33 -0.276 % at 0.5 % axial strain, -0.222 % both on the fine rules). Rule error
# of the mixed paths of benchmarks/scene_defaults.py (MIXED_PATHS, clean dense sand,
# each rule at 4 times the path's steps against gauss-32x256 extrapolated in the steps):
# README example 20.8 % on gauss-6x12, 0.04 on 12x48, 0.01 on 24x96; true triaxial to
# 2 % (sigma_22 200, sigma_33 100 kPa) 2.7 on 6x12, 1.2 on 16x64 and 16x128, 0.32 on
# 24x96; unload-reload, rotation of the principal axes: at most 0.45 and 0.02 % on
# 24x96; the paper's bazant-oh-74 2.5-10.6 %. gauss-24x96 is the cheapest measured
# below 0.5 % on each clean path and the grouted README example (0.34 %), and 0.53 % on
# the grouted unload-reload, 0.36 % of it the reference's own step error; but the normal
# strains of the shear after consolidation converge on no rule up to gauss-32x256 (4-114
# %, not monotonic; its sigma_12 0.08 %), and the grouted true triaxial's reference is
# 3.2 % from its own limit in the steps: neither says which rule. A path's steps are its
# table's (no refinement for bonded sand here): reversals and bond damage take more
# than 200 a segment (docs/performance.md, "Every scene at its default settings"; reproduce:
# benchmarks/scene_defaults.py --scenes mixed --multiples 4 --rules gauss-6x12,gauss-24x96)
SCENE_DEFAULT_RULES = {"simple-shear": "gauss-16x128", "mixed": "gauss-24x96"}


# Bond damage enters each step explicitly, so grouted paths converge more slowly with
# the step size than clean ones (docs/numerics.md section 2): a scene built with its
# default number of steps runs with BONDED_STEP_FACTOR times more when the material is
# bonded, and at least BONDED_DEFAULT_STEPS[scene].
# The grouted drained triaxial converges slowly both in the steps (first order) and in
# the orientation rule (docs/numerics.md section 2.2, benchmarks/grouted_convergence.py);
# its default settings, a rule and a number of steps chosen together, are the cheapest
# measured to keep the error below 0.5 %: 0.40 % at 100 kPa against axisym-2048
# extrapolated in the steps (axisym-256 with 1600 steps: 0.68 %; axisym-32 with 200, the
# old default, 2.46 %), 0.33 and 0.27 % at 300 and 800 kPa, where the steps dominate.
# The rule applies whenever the rule is left to its default, whatever the steps: a
# caller who gives the default steps explicitly runs what the default runs (the rule
# once followed only the default steps, so --steps 1600 ran axisym-32, 2.5 % off). A
# caller who wants the cheap rule names it: calibration (default_rule(cheap=True) or
# its options.rule), the paper's figures (paper.RULE), analysis.grout_properties,
# presets_check, the fuzz study and its hard-paths report, benchmarks/fingerprints.py.
BONDED_STEP_FACTOR = 2
# The unconfined compression (bonded only) is the rule's too: axisym-32 is 1.1-1.2 % off
# at 800-3200 steps, axisym-128 with 800 steps 0.32 % (benchmarks/scene_defaults.py).
BONDED_DEFAULT_STEPS = {"drained-triaxial": 1600, "unconfined": 800}
# The cyclic triaxial's default steps (400 per quarter cycle, set by its reloadings)
# hold the grouted test below 0.5 % as they are: 0.53 / 0.25 % at 286 / 572 per quarter
# against axisym-512 extrapolated, 0.29 % at the default 400 (benchmarks/scene_defaults.py);
# no factor on top.
BONDED_STEP_FACTORS = {"cyclic-triaxial": 1}
BONDED_DEFAULT_RULES = {"drained-triaxial": "axisym-512", "unconfined": "axisym-128"}
# From an anisotropic start (k0 != 1) the grouted drained triaxial converges more slowly
# in the rule: at its 1600 steps axisym-512 is 1.07 % off (eps_vol) and axisym-1024
# 0.38 % (peak q), against axisym-2048 extrapolated in the steps, at k0 0.5
# (benchmarks/scene_defaults.py --scenes drained-triaxial-k0 --materials grouted
# --rules axisym-1024); the undrained one stays within 0.2 % on its default rule.
BONDED_ANISOTROPIC_RULES = {"drained-triaxial": "axisym-1024"}
# A grouted undrained triaxial whose pore water cavitates converges slowly in the steps
# past the switch (the peak of q near it, and bond damage): against 12800 steps on
# axisym-512, 1.44 % at its 200 steps, 0.83 % at 400, 0.42 % at 1600
# (benchmarks/scene_defaults.py --scenes undrained-triaxial-cavitation --materials
# grouted --no-extrapolate --factor 32 --multiples 1,2,8); clean, 0.24 % at 100
CAVITATION_BONDED_STEPS = 1600


def bonded_default_steps(scene: Scene) -> int:
    """The steps a scene built with its default steps runs with for a bonded material."""
    factor = BONDED_STEP_FACTORS.get(scene.name, BONDED_STEP_FACTOR)
    least = BONDED_DEFAULT_STEPS.get(scene.name, 0)
    if scene.cavitation is not None:
        least = max(least, CAVITATION_BONDED_STEPS)
    return max(factor * scene.steps, least)


def resolve_steps(scene: Scene, cfg: itg.Config) -> Scene:
    """The scene as it will run: default step counts refined for bonded materials."""
    if scene.default_steps and cfg.bonded:
        return scene.with_steps(bonded_default_steps(scene))
    return scene


def default_rule(scene: Scene, bonded: bool = False, *, cheap: bool = False) -> str:
    """The rule a scene runs with when none is given: the cheapest its symmetry allows,
    or the one of :data:`SCENE_DEFAULT_RULES` (simple shear, mixed paths), or, for a bonded
    material, the one of :data:`BONDED_DEFAULT_RULES` (:data:`BONDED_ANISOTROPIC_RULES`
    from an anisotropic start; measured with the scene's bonded default steps, see
    above), whatever steps the scene was built with. ``cheap``: the
    cheapest, whatever the scene (calibration's choice: docs/calibration.md)."""
    if cheap:
        return DEFAULT_AXISYM_RULE if scene.axisymmetric else DEFAULT_GENERAL_RULE
    if not scene.axisymmetric:
        return SCENE_DEFAULT_RULES.get(scene.name, DEFAULT_GENERAL_RULE)
    if bonded:
        if scene.sigma0[0] != scene.sigma0[1] and scene.name in BONDED_ANISOTROPIC_RULES:
            return BONDED_ANISOTROPIC_RULES[scene.name]
        return BONDED_DEFAULT_RULES.get(scene.name, DEFAULT_AXISYM_RULE)
    return DEFAULT_AXISYM_RULE


def config_for(
    scene: Scene,
    material: Material | None = None,
    *,
    rule=None,
    scheme="heun",
    bonded=None,
    history=False,
    bender=True,
) -> itg.Config:
    """The :class:`~micromech.integrator.Config` that :func:`simulate` runs ``scene`` with,
    for :func:`make_simulator` and :func:`micromech.batch.simulate_batch`.

    ``material`` (checked; None: clean sand) decides ``bonded`` when that is None: bond
    arithmetic for a concrete f_ad0 > 0; give ``bonded=True`` where the grout parameters
    are traced (a traced f_ad0 cannot be told, and is refused by name). ``rule``: the
    orientation rule's name (default :func:`default_rule`'s for the scene and
    ``bonded``; an axisymmetric rule on a 3D scene is refused); ``scheme``: ``"heun"``
    or ``"euler"``; ``history``: also return the per-orientation states of every step;
    ``bender``: compute the bender-element G at every step (False leaves ``G`` out of the
    observables). The rest follows from the scene: the reloading step where it reverses, and
    the mirror half and the symmetry average where the scene and the rule allow them
    (docs/numerics.md section 4).
    """
    if material is not None:
        check_material(material)
    if bonded is None:
        if material is not None and isinstance(material.grout.fad0, jax.core.Tracer):
            # (np.asarray raised JAX's TracerArrayConversionError)
            raise ValueError(
                "config_for cannot tell whether the material is bonded: its fad0_n is "
                "traced (inside jax.grad, jit or vmap); give bonded=True where the grout "
                "parameters are traced (or make the configuration outside the transformation)"
            )
        bonded = material is not None and float(np.asarray(material.grout.fad0)) > 0
    # by its full name ('gauss-6' is gauss-6x12, '74' bazant-oh-74), as results record it
    rule = get_rule(default_rule(scene, bool(bonded)) if rule is None else rule).name
    if get_rule(rule).axisymmetric and not scene.axisymmetric:
        raise ValueError(
            f"rule {rule!r} is axisymmetric but scene {scene.name!r} is not; "
            "use 'bazant-oh-74' or 'gauss-NxM'"
        )
    mirror = scene.mirror_symmetric and not history and mirror_half(rule) is not None
    symmetric = tuple(
        n
        for n in (scene.symmetries if not get_rule(rule).axisymmetric else ())
        if symmetry.rule_closed(rule, n) and not (mirror and n == "mirror-3")
    )
    return itg.Config(
        rule=rule,
        scheme=scheme,
        bonded=bool(bonded),
        bender=bender,
        history=history,
        reloading=scene.reverses,
        # (per-orientation histories keep every orientation of the rule)
        mirror=mirror,
        symmetric=symmetric,
        # (and, without histories, one orientation of each orbit of those maps)
        reduce=bool(symmetric) and not history,
        stress_control=scene.stress_controlled,
    )


def cast_material(material: Material, dtype) -> Material:
    """Every parameter as an array of ``dtype`` (float32 runs must not promote)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), material)


@jit(static_argnames=("cfg",))
def _run(sigma0, controls, e0, material, cfg):
    material = cast_material(material, sigma0.dtype)
    y0 = itg.initial_state(sigma0, e0, material, cfg, dtype=sigma0.dtype)
    _, frames = itg.integrate(y0, itg.controls_of(controls), e0, material, cfg)
    return frames


def _observe_impl(sigma0, controls, e0, material, drained, cfg):
    material = cast_material(material, sigma0.dtype)
    y0 = itg.initial_state(sigma0, e0, material, cfg, dtype=sigma0.dtype)
    _, frames = itg.integrate(y0, itg.controls_of(controls), e0, material, cfg)
    obs = derive(frames, cfg.kinematics, sigma0, drained)
    obs["status"] = frames.status
    return obs, (frames if cfg.history else None)


_observe = jit(_observe_impl, static_argnames=("cfg",), keep=True)
_observe.__doc__ = """Integrate and derive the observables in one compiled program (one
dispatch per run: deriving them outside the jit costs more than the integration itself).
``drained`` is traced, so drained and undrained scenes of the same shape share it.
Returns (observables with ``status``, the frames if ``cfg.history`` else None)."""


@jit(static_argnames=("cfg", "treedef"), keep=True)
def _observe_packed(sigma0, controls, packed, drained, cfg, treedef):
    """:func:`_observe` with the material's scalars and e0 in one array ``packed``."""
    n = packed.shape[0] - 1
    material = jax.tree_util.tree_unflatten(treedef, [packed[i] for i in range(n)])
    return _observe_impl(sigma0, controls, packed[n], material, drained, cfg)


def _host_scalar(x) -> bool:
    return isinstance(x, (int, float, np.number)) or (isinstance(x, np.ndarray) and x.ndim == 0)


def observe(sigma0, controls, e0, material, drained, cfg):
    """:func:`_observe`, with one transfer for a material of plain numbers.

    A material of Python floats (what ``mm.material`` returns) would be sent to the device
    one parameter at a time, some 0.15-0.3 ms of a 2 ms call; its scalars and e0 are packed
    into one array instead (the same values; the results agree to rounding, as two compiled
    programs XLA may fuse differently). Traced or array-valued materials (``jax.grad``,
    ``vmap``, batches) take the plain path."""
    leaves, treedef = jax.tree_util.tree_flatten(material)
    if _host_scalar(e0) and all(_host_scalar(x) for x in leaves):
        packed = np.asarray([*leaves, e0], dtype=np.dtype(sigma0.dtype))
        return _observe_packed(sigma0, controls, packed, drained, cfg=cfg, treedef=treedef)
    return _observe(sigma0, controls, jnp.asarray(e0, sigma0.dtype), material, drained, cfg=cfg)


def check_symmetries(scene: Scene, cfg: itg.Config) -> None:
    """Refuse a configuration that reduces or averages by a symmetry the scene lacks
    (a configuration built by ``config_for`` for another scene): its path would be the
    symmetric part of the scene's, silently."""
    missing = sorted(set(cfg.averaged_over) - set(scene.symmetries))
    if missing:
        raise ValueError(
            f"cfg averages over {', '.join(missing)} (mirror={cfg.mirror}, "
            f"symmetric={cfg.symmetric!r}), which scene {scene.name!r} is not unchanged "
            "by; allowed: config_for(scene, ...), or mirror=False, symmetric=() for a "
            "configuration shared by several scenes"
        )


def _arrays(scene: Scene, cfg: itg.Config, dtype):
    check_symmetries(scene, cfg)
    kin = cfg.kinematics
    ctrl = build_controls(scene, kin)
    cav = build_cavitation(scene, kin)
    ctrl = ctrl if cav is None else (*ctrl, *cav)
    # host arrays of the right type, then one transfer each: jnp.asarray(x, dtype) would
    # compile a small conversion program per shape and type on first use (some 60 ms of
    # a first call)
    dt = np.dtype(dtype)
    controls = jax.device_put(tuple(np.asarray(c, dt if c.dtype != bool else bool) for c in ctrl))
    sigma0 = jax.device_put(np.asarray(sigma0_reduced(scene, kin), dt))
    return sigma0, controls


def check_bonds(fad0, cfg: itg.Config, name: str = "material") -> None:
    """Refuse a grouted material (f_ad0 > 0, where its value is known: not traced) on a
    configuration without bond arithmetic (``cfg.bonded`` False), which leaves the bonds
    out: it ran as the clean sand, silently (a batch of a clean and a grouted member
    without ``cfg`` took the first member's configuration)."""
    if cfg.bonded or isinstance(fad0, jax.core.Tracer) or (type(fad0) is float and fad0 <= 0):
        return  # (a clean preset's 0.0 at once: the simulator's function checks every call)
    values = np.atleast_1d(np.real(np.asarray(fad0)))
    hits = np.flatnonzero(values > 0)
    if hits.size:
        at = f"{name}[{int(hits[0])}]" if np.ndim(fad0) else name
        raise ValueError(
            f"{at} is grouted (fad0_n={values[hits[0]]:g}) but cfg.bonded is False, which "
            "leaves its bonds out (it would run as clean sand); make cfg with "
            "micromech.config_for(scene, material, bonded=True)"
        )


def make_simulator(scene: Scene, cfg: itg.Config, dtype=None):
    """Pure function ``(material, e0) -> dict of observables`` (model units) for a fixed
    scene and configuration. Differentiable; ``vmap`` it over materials or e0.
    ``dtype``: the floating (or complex, for :mod:`micromech.complex_step`) type it
    computes in; None: JAX's default, float64 only where the 64-bit types are on.

    A grouted material needs a configuration with bond arithmetic (``cfg.bonded``, as
    ``config_for`` gives it for that material, or ``bonded=True``): with a concrete
    f_ad0 > 0 on one without, the function refuses it (a traced f_ad0 cannot be told)."""
    # (a scene's name, a cfg that is none or a dtype that is no float died with an
    # AttributeError or in the scan)
    check_scene(scene)
    check_config(cfg)
    check_dtype(dtype, complex_ok=True)
    dtype = dtype or jnp.result_type(float)
    scene = resolve_steps(scene, cfg)
    sigma0, controls = _arrays(scene, cfg, dtype)
    drained = jax.device_put(np.asarray(scene.drained))

    def simulator(material: Material, e0):
        check_material(material)  # (a traced or vmapped Material is still one)
        # one parameter set and one e0 (a stacked material or several e0 died in a
        # broadcast deep in the step; e0=True ran as 1)
        check_fields(material, "material", one=True, kinds="iufc")
        if type(e0) is not float and not _one_number(e0):
            raise ValueError(
                f"e0={e0!r} is not allowed: the simulator takes one void ratio, a number "
                "(jax.vmap it over several, or use micromech.batch.simulate_batch)"
            )
        check_bonds(material.grout.fad0, cfg)
        return observe(sigma0, controls, e0, material, drained, cfg)[0]

    return simulator


def _one_number(x) -> bool:
    """Whether ``x`` is one number, traced or not: no bool, text or None, no array of
    several (judged by its dtype, as :func:`micromech.params.check_fields` judges a
    field: ``jnp.result_type`` read a text e0 as the name of a type, '0.6' dying as
    "data type '.6' not understood")."""
    return not isinstance(x, (bool, np.bool_)) and dtype_of(x).kind in "iufc" and not np.ndim(x)


def check_config(cfg) -> itg.Config:
    """Return ``cfg`` if it is a :class:`~micromech.integrator.Config`; else raise a
    TypeError saying how to make one."""
    if not isinstance(cfg, itg.Config):
        raise TypeError(
            f"cfg must be a micromech.integrator.Config, got a {type(cfg).__name__}; make "
            "one with micromech.config_for(scene, material)"
        )
    return cfg


def check_concrete(caller: str, material: Material, name: str, e0, e0_name: str) -> None:
    """Refuse traced values (inside ``jax.grad``, ``jit`` or ``vmap``) given to a function
    that checks them and returns plain numbers (it died in NumPy with JAX's
    TracerArrayConversionError, or said that a traced e0 was no number), pointing to the
    differentiable path."""
    field = traced_field(material)
    what = f"{name}'s {field}" if field else (e0_name if _traced(e0) else None)
    if what is not None:
        raise TypeError(
            f"{caller} takes concrete values, and {what} is traced (inside jax.grad, jit or "
            "vmap); for derivatives or a traced batch use the pure function of "
            "micromech.make_simulator(scene, cfg) with micromech.with_public "
            "(docs/numerics.md section 3)"
        )


def _traced(x) -> bool:
    return any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(x))


def check_scene(value) -> Scene:
    """Return ``value`` if it is a :class:`Scene`; else raise a TypeError naming what was
    given and how to build one (a scene's name or its builder used to die with an
    AttributeError)."""
    if isinstance(value, Scene):
        return value
    if callable(value):
        got = f"the builder {getattr(value, '__name__', repr(value))}"
    else:
        got = f"a {type(value).__name__}" + (f" {value!r}" if isinstance(value, str) else "")
    raise TypeError(
        f"scene must be a Scene, got {got}; "
        "build one with a function of micromech.scenes, e.g. "
        "scenes.drained_triaxial(p0_kpa=100.0, axial_strain_pct=20.0) (scenes.SCENES "
        "lists them by name), or scenes.mixed_path(...)"
    )


def check_state(scene: Scene, material: Material, e0) -> None:
    """Refuse initial states the model cannot take, naming the field: the void ratio
    (:func:`micromech.packing.check_void_ratio`), then the initial stress
    (:func:`check_initial_stress`)."""
    check_void_ratio(e0)
    check_initial_stress(scene, material)


def check_initial_stress(scene: Scene, material: Material) -> None:
    """Refuse an initial stress the model cannot take (no confinement for clean sand,
    tension), naming it: a mixed path's ``sigma0_kpa``, the other scenes' ``p0_kpa``."""
    bonded = float(material.grout.fad0) > 0
    s0 = np.asarray(scene.sigma0, float)
    if scene.needs_bonds and not bonded:
        raise ValueError(
            f"scene {scene.name!r} needs adhesion (fad0_n > 0): clean sand has no "
            "strength without confinement"
        )
    normal = s0[:2] if scene.axisymmetric else s0[:3]
    # (a mixed path's start is its sigma0_kpa, the other scenes' their p0_kpa)
    low = 1000 * float(np.min(normal))
    mixed = scene.name == "mixed"
    value = f"sigma0_kpa's normal stress {low:g}" if mixed else f"p0_kpa={low:g}"
    if not bonded and low <= 0:
        raise ValueError(
            f"{value} is not allowed for clean sand: the confining stress must be > 0 "
            "(contacts without force have no stiffness)"
        )
    if low < 0:
        raise ValueError(
            f"{value} is not allowed: the initial normal stresses must be >= 0 "
            "(compression positive)"
        )


def check_start(scene: Scene, material: Material, e0, cfg: itg.Config) -> None:
    """Refuse an anisotropic initial stress (a mixed path's ``sigma0_kpa``) that some
    contact plane cannot carry: a plane in tension beyond its adhesion, or one whose
    shear force reaches its friction f^_n tan(phi_p) (the start would be past the
    strength, where no slip is consistent: it used to run, with q held at its start)."""
    if isotropic_start(scene):
        return  # no plane carries a shear force
    low, worst, tan_p = (float(x) for x in start_margins(scene, cfg)(material, e0))
    s0 = np.asarray(scene.sigma0, float)
    given = "sigma0_kpa" if scene.name == "mixed" else "the initial stress"
    kpa = "(" + ", ".join(f"{1000 * x:g}" for x in s0) + ") kPa"
    if low <= 0:
        raise ValueError(
            f"{given}={kpa} is not allowed: it puts contact planes in tension beyond their "
            "adhesion (a principal stress below zero for clean sand); the static hypothesis "
            "cannot carry it"
        )
    if worst >= START_LIMIT:
        ratio = s0[1] / s0[0] if scene.axisymmetric and s0[0] > 0 else None
        closer = (
            f"; k0 = {ratio:.4g} (sigma'_r / sigma'_a) is too far from 1 for it: give one "
            "closer to 1, or start isotropic and load to it"
            if ratio is not None and scene.name != "mixed"
            else "; start from a smaller deviator and load to it"
        )
        raise ValueError(
            f"{given}={kpa} is not allowed: it is past the strength of this sample at "
            f"e0={float(e0):g} (the shear force on the most loaded contact plane is "
            f"{worst:.3g} times its friction, tan(phi_p) = {tan_p:.4g}){closer}"
        )


#: a start whose most loaded contact plane has this share of its friction is refused
START_LIMIT = 1.0 - 1e-9


def isotropic_start(scene: Scene) -> bool:
    """Whether the scene starts from an isotropic stress (no plane carries a shear force)."""
    s0 = np.asarray(scene.sigma0, float)
    normal = s0[:2] if scene.axisymmetric else s0[:3]
    return np.ptp(normal) == 0 and not np.any(s0[len(normal) :])


def start_margins(scene: Scene, cfg: itg.Config):
    """The function ``(material, e0) -> (the smallest f^_n of a contact plane, the
    largest shear force over f^_n tan(phi_p), tan(phi_p))`` at the scene's initial stress
    (:func:`check_start`'s measures; ``vmap`` it over a batch's members), in float64
    where JAX's 64-bit types are on."""
    dtype = jnp.result_type(float)
    kin = cfg.kinematics
    sigma0 = jnp.asarray(sigma0_reduced(scene, kin), dtype)
    geo = itg.geometry(cfg.orientations, kin, dtype)

    def margins(material, e0):
        mat = cast_material(material, dtype)
        e0 = jnp.asarray(e0, dtype)
        pk = itg.packing_state(sigma0, jnp.zeros(kin.k, dtype), e0, mat, cfg)
        forces = itg.normal_and_shear(itg.contact_forces(sigma0, pk, geo), geo.normals)
        f_n, shear = forces[:2]
        f_hat = f_n + (mat.grout.fad0 if cfg.bonded else 0.0)
        return jnp.min(f_hat), jnp.max(shear / f_hat) / pk.tau, pk.tau

    return margins


def simulate(
    scene: Scene,
    material: Material,
    e0,
    *,
    rule=None,
    scheme="heun",
    steps=None,
    history=False,
    dtype=None,
    refine=2,
    unroll=True,
) -> Result:
    """Run one scene on one sample and return a :class:`Result` in user units.

    ``rule``, ``scheme``, ``history``: as :func:`config_for` takes them (``history``:
    ``Result.frames`` holds the raw frames of every step, with the per-orientation
    contact states, in model units; without it ``frames`` is None). ``steps``: the
    number of steps, in place of the scene's (None: the scene's own, which a bonded
    material refines where the scene was built with its default steps,
    :func:`bonded_default_steps`). A bonded material runs the rule of
    :data:`BONDED_DEFAULT_RULES` where ``rule`` is None, whatever the steps.

    ``refine``: a run that stops with a contact in tension (``CONTACT_LOST``) or with no
    stable response to a stress-driven step (``SINGULAR``) is run again with twice the
    steps, up to ``refine`` times, for as long as the finer run gets further through the
    programme: that failure was the overshoot of an explicit step too coarse for the
    path (a strain reversal with a few steps per cycle, say) or for a stress path close
    to the strength (stress cycles near it, defect D9 of docs/stability.md), not a property
    of the material, and the result says so (``settings['refined_from']``, the
    message). A failure that the finer run meets at the same point (real tension:
    extension, unconfined loading of bonds; a stress beyond the strength) is returned as
    the first run found it, at the cost of one more run. ``refine=0`` returns every
    failure as it is.

    ``dtype``: the type the run computes in. By default float64, inside
    ``jax.enable_x64(True)``, which changes nothing outside the call (JAX's own default,
    float32 where the 64-bit types are off, is not reliable for grouted sand past its
    peak: an unconfined grouted test to 30 % ended at q = 62 MPa in float32, 146 kPa in
    float64, with status 0; docs/stability.md section 3). ``jnp.float32`` on request,
    with a warning where the sample is grouted.

    ``unroll``: the step's value from its unrolled program (:attr:`Config.unroll`, the
    default), or with ``False`` from its looped one, the same to round-off. The looped
    program compiles faster and runs slower (the unrolled one is 20-27 % faster warm): the better
    choice for a configuration called once or a few times (``micromech simulate`` uses
    it; docs/performance.md, "One run per process").

    Examples
    --------
    >>> from micromech import material, simulate, scenes
    >>> res = simulate(scenes.drained_triaxial(100.0, 20.0), material(), e0=0.57)
    >>> res["q_kPa"].max()  # doctest: +SKIP
    """
    check_scene(scene)
    check_concrete("micromech.simulate", check_material(material), "material", e0, "e0")
    check_dtype(dtype, narrowing_ok=True)  # (float64 computes within enable_x64, below)
    with jax.enable_x64(True):
        return _simulate_x64(
            scene,
            material,
            e0,
            rule,
            scheme,
            steps,
            history,
            np.dtype(dtype or np.float64),
            refine,
            unroll,
        )


def _simulate_x64(scene, material, e0, rule, scheme, steps, history, dtype, refine, unroll):
    """:func:`simulate` inside ``jax.enable_x64(True)``; ``dtype`` a NumPy dtype."""
    validate(material)
    check_state(scene, material, e0)
    if not isinstance(refine, (int, np.integer)) or isinstance(refine, bool) or refine < 0:
        raise ValueError(f"refine={refine!r} is not allowed; it must be an integer >= 0")
    if not isinstance(unroll, bool):
        raise ValueError(f"unroll={unroll!r} is not allowed; it must be True or False")
    if steps is not None:
        scene = scene.with_steps(steps)
    cfg = config_for(scene, material, rule=rule, scheme=scheme, history=history)
    if not unroll:
        cfg = dataclasses.replace(cfg, unroll=False)
    check_start(scene, material, e0, cfg)
    scene = resolve_steps(scene, cfg)
    if cfg.bonded and dtype == np.float32:
        warn_float32_bonds("micromech.simulate", stacklevel=3)  # (the user's line)
    res = _simulate(scene, material, e0, cfg, scheme, history, dtype)
    tried = [(scene.steps, res.failed_step)]
    while (
        refine > 0
        and res.status in (itg.CONTACT_LOST, itg.SINGULAR)
        and res.failed_step
        and 2 * scene.steps <= MAX_STEPS
    ):
        refine -= 1
        finer = scene.with_steps(2 * scene.steps)
        again = _simulate(finer, material, e0, cfg, scheme, history, dtype)
        if not _further(again, res):
            break  # the same failure at the same point of the programme: a real one
        scene, res = finer, again
        tried.append((scene.steps, res.failed_step))
    if len(tried) > 1:
        before = "; ".join(f"{n} stopped at step {k}" for n, k in tried[:-1])
        res.message = (
            f"{res.message} with {scene.steps} steps ({before}: the overshoot of an "
            "explicit step too coarse for the path, so the steps were doubled)"
        )
        res.settings["refined_from"] = tried[0][0]
    return res


def warn_float32_bonds(caller: str, stacklevel: int = 3) -> None:
    """Say that a grouted run in float32 may be wrong past its peak
    (docs/stability.md section 3); ``stacklevel`` as :func:`warnings.warn`'s, counted
    from the caller of this function."""
    import warnings

    warnings.warn(
        f"{caller}: float32 is not reliable for grouted sand past its peak (an unconfined "
        "grouted test to 30 % ended at q = 62 MPa in float32 against 146 kPa in float64, "
        "with status 0: docs/stability.md section 3); compute in float64",
        UserWarning,
        stacklevel=stacklevel + 1,
    )


def check_dtype(dtype, *, complex_ok: bool = False, narrowing_ok: bool = False) -> None:
    """Refuse a ``dtype`` (None: the default) that is not a floating type (an int32 run
    died in JAX's scan; 'bogus' is no type at all); ``complex_ok``: a complex type too
    (complex-step derivatives, :mod:`micromech.complex_step`); ``narrowing_ok``: a type
    that JAX's configuration would narrow too (a caller that computes within
    ``jax.enable_x64(True)``)."""
    kind = jnp.inexact if complex_ok else jnp.floating
    try:
        floating = dtype is None or bool(jnp.issubdtype(dtype, kind))
    except TypeError:
        floating = False
    if not floating:
        also = " or a complex type (jnp.complex128)" if complex_ok else ""
        raise ValueError(
            f"dtype={dtype!r} is not allowed; it must be a floating type (jnp.float32 or "
            f"jnp.float64){also}"
        )
    # (float64 with JAX's 64-bit types off ran in float32, without a word: a finite
    # difference "in float64" was one in float32)
    if (
        not narrowing_ok
        and dtype is not None
        and jax.dtypes.canonicalize_dtype(dtype) != np.dtype(dtype)
    ):
        raise ValueError(
            f"dtype={np.dtype(dtype).name} is not allowed while JAX's 64-bit types are off: "
            f"it would compute in {jax.dtypes.canonicalize_dtype(dtype).name}; switch them "
            "on with jax.config.update('jax_enable_x64', True) or within "
            "jax.enable_x64(True) (micromech leaves JAX's configuration as it is)"
        )


def _further(fine: Result, coarse: Result) -> bool:
    """Whether the finer run got further through the programme than the coarse one
    (completed, or stopped more than one coarse step later)."""
    if fine.failed_step is None:
        return fine.status == itg.OK
    n_fine, n_coarse = fine.settings["steps"], coarse.settings["steps"]
    return fine.failed_step / n_fine > (coarse.failed_step + 1) / n_coarse


#: the stops whose checked state is itself one the model does not admit (a contact in
#: tension beyond its adhesion, a void ratio out of the packing relation's range); a
#: SINGULAR stop refuses a step from a state that passed the check
INADMISSIBLE = (itg.CONTACT_LOST, itg.VOID_RATIO)


def admitted_rows(cols: dict, failed: int, status: int) -> int:
    """How many rows of a stopped run to write (``failed``: the first frame with a
    nonzero status; ``status``: the run's): those up to the last state the model admits.

    A step whose start state fails its check leaves the state as it was, so frame
    ``failed`` is a copy of frame ``failed - 1``, the state checked, and is not written
    (the last frame may instead be a new state: the one the check after the last step
    was made on). The checked state is written where a step was refused from it
    (SINGULAR: no finite response there); where it is itself inadmissible
    (:data:`INADMISSIBLE`: a contact in tension, or the void ratio of -1 and q of 1e32
    kPa after a step that overshot) it is not, and the rows end with the state before
    it, the last one the check admitted. No row with a value that is not finite is
    written either (the check does not see NaN)."""
    values = [v for k, v in cols.items() if k != "step"]
    # (a copy is the same bit for bit, NaN included)
    same = failed > 0 and all(
        np.array_equal(v[failed], v[failed - 1], equal_nan=True) for v in values
    )
    checked = failed - 1 if same else failed
    rows = checked if status in INADMISSIBLE else checked + 1
    finite = np.all([np.isfinite(v[:rows]) for v in values], axis=0)
    return rows if finite.all() else int(np.argmin(finite))


def _simulate(scene, material, e0, cfg, scheme, history, dtype) -> Result:
    dtype = jnp.result_type(float) if dtype is None else dtype
    sigma0, controls = _arrays(scene, cfg, dtype)
    drained = jax.device_put(np.asarray(scene.drained))
    obs, frames = observe(sigma0, controls, e0, material, drained, cfg)
    cols = user_columns(obs, bonded=cfg.bonded)
    status = np.asarray(obs["status"])
    final = int(status[-1])
    failed = int(np.argmax(status != 0)) if final != 0 else None
    cols["step"] = np.arange(len(status), dtype=float)
    msg = itg.STATUS_TEXT[final]
    if failed is not None:
        msg = f"stopped at step {failed}: {msg}"
        rows = admitted_rows(cols, failed, final)
        for k in cols:
            cols[k] = cols[k][:rows]
    settings = {
        "scene": scene.name,
        "e0": float(e0),
        "rule": cfg.rule,
        "scheme": scheme,
        "steps": scene.steps,
        "sigma0_kpa": ", ".join(f"{1000.0 * x:.6g}" for x in scene.sigma0),
        "drained": scene.drained,
        "programme": scene.describe(),
    }
    if scene.cavitation is not None:
        settings["cavitation_kpa"] = 1000.0 * scene.cavitation
    names = cfg.averaged_over
    if names:  # the path kept symmetric under these maps, on this many orientations
        settings["symmetric"] = ", ".join(names)
        settings["orientations_integrated"] = itg.n_orientations(cfg)
    return Result(
        scene.name,
        cols,
        final,
        msg,
        failed,
        to_public(material),
        settings,
        frames if history else None,
    )
