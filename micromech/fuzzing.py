"""Fuzzing: random materials, initial states and loading programmes, run with gradients.

Every case is one scene on one sample: a material drawn from the *documented sampling
ranges* below (inside the hard bounds of :data:`micromech.params.RANGES`), an initial
void ratio and confining stress, a scene with random loading parameters, a step count
and a floating-point precision. A case is run through the differentiable path
(:func:`micromech.with_public` and the simulator of :func:`micromech.make_simulator`)
and ``jax.grad`` of a scalar summary of *all* observables is taken with respect to every
public parameter and e0. Its outcome is one of

``ok``
    status 0, every output finite at every step and every gradient finite;
``refused``
    the run stopped with a documented status (``integrator.STATUS_TEXT``: no finite
    response to a stress-controlled path beyond the peak, a contact in tension beyond
    its adhesion, the void ratio out of the packing range) and its outputs up to the
    failing step are finite;
``invalid``
    the library's input checks refused the case with a ``ValueError`` (never expected
    inside the sampling ranges; counted so that it would show);
``nan_output``, ``nan_gradient``, ``nan_before_refusal``
    defects: a non-finite value where the model promised a finite one.

Each finished or refused run also records two physical checks that do not change its
outcome: ``dissipation_ok`` (the plastic work never decreases by more than round-off)
and ``max_strain_pct`` (the largest axial, volumetric or, in 3D, any component's strain:
a run that reaches 100 % strain has run away). The scalar
summary is the sum over :data:`SUMMARY_KEYS` of each observable's mean over the steps.

Batching: the scene's control arrays are *arguments* of the compiled function (the
body of ``make_simulator``: ``simulate._run`` then ``observables.derive``), so one
compile serves every scene of a configuration (:attr:`Case.key`: kinematics, steps,
dtype, bonded, and the reloading step and the checks of stress control, which
``config_for`` gives the scenes that need them, :func:`case_config`); cases are run
``batch`` at a time with ``vmap`` (the last batch padded by repetition).
float32 cases run inside ``jax.enable_x64(False)``, as a float32 user runs them;
float64 cases inside ``jax.enable_x64(True)``. Global JAX configuration is not touched.

The long study (resumable: finished cases are kept in the output file, which is
rewritten atomically after every chunk; a file made with other model code, see
:func:`source_digest`, is refused)::

    python -m micromech.fuzzing --cases 2000 --out out/fuzz.json

One case at several multiples of its steps (does its outcome converge?)::

    python -m micromech.fuzzing --seed 0 --study 60 --multiples 1,4,16

The tests call :func:`run_cases` on a small sample (:func:`sample_cases`).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from . import integrator as itg
from . import scenes as sc
from ._atomic import atomic_write
from ._compile import jit
from .observables import derive
from .params import (
    GROUT_NAMES,
    PARAM_NAMES,
    SAND_NAMES,
    Material,
    from_public,
    material,
    to_public,
    with_public,
)
from .simulate import _arrays, _run, check_state, config_for, default_rule

# ------------------------------------------------------------------ sampling ranges
# Documented sampling range of every public parameter: (low, high, scale). "log" draws
# log-uniformly, "lin" uniformly. All lie inside params.RANGES. k_t0 is drawn as the
# ratio k_t0 / k_n0 in K_T_RATIO. Grout parameters are drawn for bonded cases only;
# clean cases keep fad0_n = 0 (the clean preset).
SAMPLING = {
    "d50_mm": (0.1, 2.0, "log"),
    "k_n0": (1e3, 1e6, "log"),  # N/mm
    "k_p0": (1e3, 1e6, "log"),  # N/mm (k_p = k_p0 (f*/(G_g l^2))^n: about 1-1000 N/mm)
    "n_exp": (0.3, 0.7, "lin"),
    "g_grain_mpa": (5e3, 1e5, "log"),
    "e_ref": (0.7, 1.2, "lin"),
    "p_ref_kpa": (1.0, 100.0, "log"),
    "lambda_csl": (0.005, 0.1, "lin"),
    "phi_mu_deg": (20.0, 45.0, "lin"),
    "phi_0_deg": (15.0, 40.0, "lin"),
    "m": (0.1, 1.0, "lin"),
    "fad0_n": (1e-4, 0.05, "log"),  # N
    "xi": (0.0, 50.0, "lin"),
    "eta_b_mm": (3e-4, 3e-2, "log"),
    "delta_b_mm": (0.0, 1e-3, "lin"),
    "beta": (0.0, 100.0, "lin"),
}
K_T_RATIO = (0.2, 1.0)  # k_t0 = ratio * k_n0
E0_RANGE = (0.5, 0.95)  # initial void ratio, loose to dense
P0_KPA_RANGE = (10.0, 2000.0)  # initial isotropic effective stress (log-uniform), kPa
# Step counts: each distinct count is one compile per configuration (Case.key), so the
# levels are few; the 3D scenes (simple shear, mixed; 72 orientations) get three.
STEP_LEVELS = {"axisym": (10, 40, 200, 800), "general": (10, 100, 800)}
DTYPES = ("float64", "float32")
AXISYM_SCENES = (
    "drained-triaxial",
    "undrained-triaxial",
    "constant-p",
    "isotropic",
    "oedometer",
    "unconfined",
    "cyclic-triaxial",
)
GENERAL_SCENES = ("simple-shear", "mixed")
ALL_SCENES = AXISYM_SCENES + GENERAL_SCENES
BONDED_ONLY = ("unconfined",)

OK_OUTCOMES = ("ok", "refused", "invalid")
BAD_OUTCOMES = ("nan_output", "nan_gradient", "nan_before_refusal")


@dataclass(frozen=True)
class Case:
    """One fuzz case. ``params`` are public parameters (overrides of the base preset),
    ``scene_args`` the builder's keyword arguments in user units (kPa, %)."""

    index: int
    scene: str
    scene_args: dict
    steps: int
    dtype: str
    bonded: bool
    e0: float
    params: dict = field(default_factory=dict)

    @property
    def axisymmetric(self) -> bool:
        return self.scene in AXISYM_SCENES

    @property
    def key(self) -> tuple:
        """Configuration sharing one compile: (axisymmetric, steps, dtype, bonded,
        reloading, stress_control), the last two :func:`case_config`'s (False for a case
        whose scene cannot be built: it is invalid, and runs nothing)."""
        try:
            cfg = case_config(self)
        except ValueError:
            flags = (False, False)
        else:
            flags = (cfg.reloading, cfg.stress_control)
        return (self.axisymmetric, self.steps, self.dtype, self.bonded, *flags)


def _draw(rng, lo, hi, scale):
    if scale == "log":
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def sample_material(rng, bonded: bool) -> dict:
    """Public parameters drawn from :data:`SAMPLING` (all sand names; grout if bonded)."""
    out = {}
    for name in SAND_NAMES:
        if name == "k_t0":
            continue
        out[name] = _draw(rng, *SAMPLING[name])
    out["k_t0"] = out["k_n0"] * _draw(rng, *K_T_RATIO, "lin")
    if bonded:
        for name in GROUT_NAMES:
            out[name] = _draw(rng, *SAMPLING[name])
    return {k: out[k] for k in PARAM_NAMES if k in out}


def sample_scene_args(rng, scene: str, steps: int) -> dict:
    """Loading parameters of ``scene`` in user units (kPa, %)."""
    p0 = _draw(rng, *P0_KPA_RANGE, "log")
    compression = rng.uniform() < 0.75
    if scene in ("drained-triaxial", "undrained-triaxial", "constant-p"):
        top = 25.0 if scene == "drained-triaxial" else 20.0
        strain = _draw(rng, 1.0, top, "lin") if compression else -_draw(rng, 1.0, 10.0, "lin")
        return {"p0_kpa": p0, "axial_strain_pct": strain}
    if scene in ("isotropic", "oedometer"):
        p0 = _draw(rng, 10.0, 500.0, "log")
        args = {"p0_kpa": p0, "stress_end_kpa": p0 * _draw(rng, 2.0, 20.0, "log")}
        if rng.uniform() < 0.5:
            args["unload_to_kpa"] = p0 * _draw(rng, 0.2, 1.0, "lin")
        return args
    if scene == "unconfined":
        return {"axial_strain_pct": _draw(rng, 0.5, 5.0, "lin")}
    if scene == "cyclic-triaxial":
        cycles = int(rng.integers(1, max(1, min(5, (steps - 1) // 4)) + 1))
        if rng.uniform() < 0.7:
            return {
                "p0_kpa": p0,
                "control": "strain",
                "cycles": cycles,
                "amplitude_pct": _draw(rng, 0.01, 1.0, "log"),
            }
        return {
            "p0_kpa": p0,
            "control": "stress",
            "cycles": cycles,
            "q_amplitude_kpa": p0 * _draw(rng, 0.1, 1.5, "lin"),
        }
    if scene == "simple-shear":
        return {
            "p0_kpa": p0,
            "shear_strain_pct": _draw(rng, 1.0, 20.0, "lin"),
            "constant_volume": bool(rng.uniform() < 0.5),
            "k0": _draw(rng, 0.5, 1.0, "lin"),
        }
    if scene == "mixed":
        e11 = _draw(rng, 0.5, 5.0, "lin")
        first = {"steps": steps // 2, "eps_11_pct": e11, "eps_12_pct": _draw(rng, 0.0, 2.0, "lin")}
        second = {
            "steps": steps - steps // 2,
            "eps_11_pct": e11 * _draw(rng, -0.2, 0.8, "lin"),
            "sigma_33_kpa": p0 * _draw(rng, 0.5, 2.0, "lin"),
        }
        return {"sigma0_kpa": p0, "segments": [first, second]}
    raise ValueError(f"unknown scene {scene!r}; allowed: {', '.join(ALL_SCENES)}")


def sample_case(
    seed: int, index: int, *, scenes=ALL_SCENES, steps=None, dtypes=DTYPES, bonded=(False, True)
) -> Case:
    """Case ``index`` of the study with ``seed``: deterministic, independent of the
    other cases (so a study can be resumed or extended)."""
    rng = np.random.default_rng([seed, index])
    b = bool(bonded[int(rng.integers(len(bonded)))])
    allowed = [s for s in scenes if b or s not in BONDED_ONLY]
    scene = allowed[int(rng.integers(len(allowed)))]
    levels = steps or STEP_LEVELS["axisym" if scene in AXISYM_SCENES else "general"]
    n = int(levels[int(rng.integers(len(levels)))])
    dtype = dtypes[int(rng.integers(len(dtypes)))]
    e0 = _draw(rng, *E0_RANGE, "lin")
    params = sample_material(rng, b)
    args = sample_scene_args(rng, scene, n)
    return Case(index, scene, args, n, dtype, b, e0, params)


def sample_cases(n: int, seed: int = 0, **kwargs) -> list[Case]:
    """Cases 0 .. n-1 of the study with ``seed`` (see :func:`sample_case`)."""
    return [sample_case(seed, i, **kwargs) for i in range(n)]


def build_scene(case: Case) -> sc.Scene:
    """The case's scene with exactly ``case.steps`` steps."""
    if case.scene == "mixed":
        scene = sc.mixed_path(**case.scene_args)
    else:
        scene = sc.SCENES[case.scene](**case.scene_args)
    return scene.with_steps(case.steps)


def base_material(bonded: bool) -> Material:
    """The preset a case's parameters override: Fontainebleau sand, grouted or clean."""
    return material("fontainebleau", "intra-j-0.175" if bonded else "clean")


def build_material(case: Case) -> Material:
    """The case's material, checked (ValueError outside params.RANGES)."""
    return from_public(case.params, base_material(case.bonded))


def case_config(case: Case, scene: sc.Scene | None = None) -> itg.Config:
    """The configuration the case runs with: ``config_for``'s for its scene (``scene``,
    or :func:`build_scene`'s) and a material of its kind, as ``mm.simulate`` makes it
    (the reloading step for a programme with reversals, ``Scene.reverses``; the checks
    of a stress-controlled step past the strength for one with stress-driven steps,
    ``Scene.stress_controlled``; bond arithmetic for a bonded case), with two choices of
    the study that make one program serve many scenes: the cheapest rule of the
    kinematics (axisym-32, where simulate runs a bonded drained triaxial on axisym-512
    and a bonded unconfined test on axisym-128, and gauss-6x12 for every 3D scene,
    where simulate runs simple shear on gauss-16x128), and no reduction by the scene's
    symmetries."""
    scene = build_scene(case) if scene is None else scene
    rule = default_rule(scene, case.bonded, cheap=True)
    cfg = config_for(scene, base_material(case.bonded), bonded=case.bonded, rule=rule)
    return dataclasses.replace(cfg, mirror=False, symmetric=(), reduce=False)


# ------------------------------------------------------------------ running
SUMMARY_KEYS = (
    "eps_axial",
    "eps_radial",
    "eps_vol",
    "eps_q",
    "sigma_axial",
    "sigma_radial",
    "q",
    "p",
    "u",
    "stress_ratio",
    "phi_mob",
    "void_ratio",
    "w_plastic",
    "G",
    "bond_ratio",
)


def _names(bonded: bool) -> tuple[str, ...]:
    return PARAM_NAMES if bonded else SAND_NAMES


_COMPILED: dict = {}


def _batched(cfg: itg.Config, steps: int, dtype: str):
    """Jitted ``(V, E0, sigma0, controls, undrained) -> (summary, obs, (dS/dV, dS/de0))``
    over a batch, for configuration ``cfg`` (:func:`case_config`); one compile per
    configuration (cached)."""
    key = (cfg, steps, dtype)
    if key in _COMPILED:
        return _COMPILED[key]
    base = base_material(cfg.bonded)
    kin = cfg.kinematics
    names = _names(cfg.bonded)

    def summary(v, e0, sigma0, controls, undrained):
        mat = with_public(base, dict(zip(names, v, strict=True)))
        frames = _run(sigma0, controls, e0, mat, cfg)  # the body of make_simulator
        obs = derive(frames, kin, sigma0, drained=False)
        obs["u"] = undrained * obs["u"]
        obs["status"] = frames.status
        s = sum(jnp.mean(obs[k]) for k in SUMMARY_KEYS if k in obs)
        return s, obs

    grad = jax.value_and_grad(summary, argnums=(0, 1), has_aux=True)
    fn = jit(jax.vmap(grad, in_axes=(0, 0, 0, 0, 0)))
    _COMPILED[key] = (fn, cfg)
    return fn, cfg


def _finite_rows(obs: dict, i: int, upto: int) -> bool:
    return all(
        np.all(np.isfinite(np.asarray(v[i])[: upto + 1])) for k, v in obs.items() if k != "status"
    )


def _run_group(cases: list[Case], batch: int) -> list[dict]:
    """Run cases of one configuration key in batches; returns outcome records."""
    _, steps, dtype, bonded, *_ = cases[0].key
    out = []
    ready = []
    configs = set()
    for case in cases:
        try:
            mat = build_material(case)
            scene = build_scene(case)
            check_state(scene, mat, case.e0)
        except ValueError as exc:
            out.append(_record(case, "invalid", None, str(exc), None))
            continue
        ready.append((case, scene))
        configs.add(case_config(case, scene))
    if not ready:
        return out
    if len(configs) != 1:  # (Case.key has every field of case_config that varies)
        raise AssertionError(f"one group, {len(configs)} configurations: {configs}")
    jdt = jnp.float32 if dtype == "float32" else jnp.float64
    with jax.enable_x64(dtype == "float64"):
        fn, cfg = _batched(configs.pop(), steps, dtype)
        names = _names(bonded)
        for start in range(0, len(ready), batch):
            chunk = ready[start : start + batch]
            padded = chunk + [chunk[0]] * (batch - len(chunk))
            arrays = [_arrays(scene, cfg, jdt) for _, scene in padded]
            sigma0 = jnp.stack([a[0] for a in arrays])
            controls = tuple(jnp.stack([a[1][j] for a in arrays]) for j in range(6))
            base = base_material(bonded)
            V = jnp.asarray(
                [[{**to_public(base), **c.params}[n] for n in names] for c, _ in padded], jdt
            )
            E0 = jnp.asarray([c.e0 for c, _ in padded], jdt)
            und = jnp.asarray([0.0 if s.drained else 1.0 for _, s in padded], jdt)
            (_, obs), (gv, ge) = fn(V, E0, sigma0, controls, und)
            obs = {k: np.asarray(v) for k, v in obs.items()}
            gv, ge = np.asarray(gv), np.asarray(ge)
            for i, (case, _) in enumerate(chunk):
                out.append(_classify(case, obs, gv[i], ge[i], i))
    return out


def _physics(case: Case, obs: dict, i: int, upto: int) -> dict:
    """Checks beyond finiteness, recorded but not part of the outcome: the plastic work
    must not decrease (dissipation >= 0) and the strains should stay below 100 %."""
    wp = np.asarray(obs["w_plastic"][i][: upto + 1], float)
    scale = max(float(np.max(np.abs(wp))), 1e-12)
    tol = 1e-6 if case.dtype == "float64" else 1e-3
    dwp_min = float(np.min(np.diff(wp))) / scale if wp.size > 1 else 0.0
    # (a 3D scene's every component, its shear strains too: session 29's case 145 of
    # seed 29 ran away in eps_12 to -81 % with its axial strain below 1 %)
    keys = ("eps_axial", "eps_vol") + (("eps",) if "eps" in obs else ())
    strain = max(float(np.max(np.abs(np.asarray(obs[k][i][: upto + 1], float)))) for k in keys)
    return {
        "dissipation_ok": bool(dwp_min >= -tol),
        "dwp_min_rel": dwp_min,
        "max_strain_pct": 100.0 * strain,
    }


def _classify(case: Case, obs: dict, gv, ge, i: int) -> dict:
    status = obs["status"][i]
    final = int(status[-1])
    grad_ok = bool(np.all(np.isfinite(gv)) and np.isfinite(ge))
    if final == itg.OK:
        text = itg.STATUS_TEXT[final]
        if not _finite_rows(obs, i, len(status)):
            return _record(case, "nan_output", final, text, None, grad_ok)
        phys = _physics(case, obs, i, len(status))
        if not grad_ok:
            return _record(case, "nan_gradient", final, text, None, grad_ok, phys)
        return _record(case, "ok", final, text, None, grad_ok, phys)
    failed = int(np.argmax(status != itg.OK))
    text = f"stopped at step {failed}: {itg.STATUS_TEXT[final]}"
    if not _finite_rows(obs, i, failed):
        return _record(case, "nan_before_refusal", final, text, failed, grad_ok)
    return _record(case, "refused", final, text, failed, grad_ok, _physics(case, obs, i, failed))


def _record(case, outcome, status, message, failed, grad_ok=None, physics=None) -> dict:
    rec = asdict(case)
    rec.update(
        outcome=outcome, status=status, message=message, failed_step=failed, grad_finite=grad_ok
    )
    rec.update(physics or {})
    return rec


def run_cases(cases: list[Case], *, batch: int = 8, progress=None) -> list[dict]:
    """Run ``cases`` grouped by configuration (one compile each); returns one record
    per case (the case's fields plus ``outcome``, ``status``, ``message``,
    ``failed_step``, ``grad_finite``), in the order of ``cases``.

    ``progress``, if given, is called with the records of each finished group."""
    groups = defaultdict(list)
    for case in cases:
        groups[case.key].append(case)
    records = {}
    for key in sorted(groups, key=lambda k: (k[1], not k[0], *k[2:])):
        recs = _run_group(groups[key], batch)
        for r in recs:
            records[r["index"]] = r
        if progress is not None:
            progress(key, recs)
    return [records[c.index] for c in cases]


def summarise(records: list[dict]) -> dict:
    """Counts of outcomes, of refusal messages and of outcomes per scene and dtype."""
    outcomes = Counter(r["outcome"] for r in records)
    messages = Counter(
        r["message"].split(": ", 1)[-1] for r in records if r["outcome"] in ("refused", "invalid")
    )
    per_scene = defaultdict(Counter)
    per_dtype = defaultdict(Counter)
    per_steps = defaultdict(Counter)
    for r in records:
        per_scene[r["scene"]][r["outcome"]] += 1
        per_dtype[r["dtype"]][r["outcome"]] += 1
        per_steps[str(r["steps"])][r["outcome"]] += 1
    checked = [r for r in records if "dissipation_ok" in r]
    return {
        "cases": len(records),
        "outcomes": dict(outcomes),
        "defects": sum(outcomes[k] for k in BAD_OUTCOMES),
        "negative_dissipation": sum(not r["dissipation_ok"] for r in checked),
        "strain_over_100_pct": sum(r["max_strain_pct"] > 100.0 for r in checked),
        "refusal_messages": dict(messages),
        "per_scene": {k: dict(v) for k, v in sorted(per_scene.items())},
        "per_dtype": {k: dict(v) for k, v in sorted(per_dtype.items())},
        "per_steps": {k: dict(v) for k, v in sorted(per_steps.items(), key=lambda x: int(x[0]))},
    }


# ------------------------------------------------------------------ precision
PRECISION_COLUMNS = (
    "q_kPa",
    "p_kPa",
    "eps_vol_pct",
    "eps_axial_pct",
    "G_MPa",
    "void_ratio",
    "bond_ratio",
    "w_plastic_kPa",
)


def precision_cases():
    """Key scenes for the float32 / float64 comparison: (label, scene, material, e0)."""
    clean = material()
    grout = material("fontainebleau", "intra-j-0.175")
    return [
        ("dense drained triaxial, 100 kPa, 20 %", sc.drained_triaxial(100.0, 20.0), clean, 0.547),
        (
            "grouted drained triaxial, 100 kPa, 20 %",
            sc.drained_triaxial(100.0, 20.0),
            grout,
            0.5285,
        ),
        (
            "loose undrained triaxial, 100 kPa, 20 %",
            sc.undrained_triaxial(100.0, 20.0),
            clean,
            0.85,
        ),
        ("oedometer 10 -> 400 -> 50 kPa", sc.oedometer(10.0, 400.0, 50.0, steps=100), clean, 0.7),
        ("isotropic 10 -> 1000 -> 10 kPa", sc.isotropic(10.0, 1000.0, 10.0, steps=100), clean, 0.6),
        ("unconfined grouted, 30 %", sc.unconfined(30.0), grout, 0.5285),
    ]


def precision_table() -> list[dict]:
    """Each key scene in float64 and float32: the largest |x32 - x64| over the run divided
    by the largest |x64| (or the largest |x32| where x64 is 0), per column."""
    from .simulate import simulate

    rows = []
    with jax.enable_x64(True):
        for label, scene, mat, e0 in precision_cases():
            a = simulate(scene, mat, e0, dtype=jnp.float64)
            b = simulate(scene, mat, e0, dtype=jnp.float32)
            n = min(len(a["q_kPa"]), len(b["q_kPa"]))
            row = {"scene": label, "status": (a.status, b.status)}
            for col in PRECISION_COLUMNS:
                x, y = a[col][:n], b[col][:n]
                scale = float(np.max(np.abs(x)))
                err = float(np.max(np.abs(x - y)))
                row[col] = err / scale if scale > 1e-12 else ("abs", err)
            rows.append(row)
    return rows


# ------------------------------------------------------------------ one case in the steps
def step_study(case: Case, multiples=(1, 4, 16), rule: str | None = None) -> list[str]:
    """One fuzz case run at ``multiples`` of its steps (float64, ``refine=0``, on
    ``rule`` or simulate's default rule for the scene), one line each: the status, the
    row it ends at and the strains there. The spot checks of docs/stability.md
    section 1 (does a refusal, or a result, converge in the steps?)."""
    from .simulate import simulate

    scene, mat = build_scene(case), build_material(case)
    comps = ("11", "22", "33", "23", "13", "12")
    out = []
    with jax.enable_x64(True):
        for k in multiples:
            steps = case.steps * int(k)
            res = simulate(scene.with_steps(steps), mat, case.e0, rule=rule, refine=0)
            cols = [f"eps_{c}_pct" for c in comps if f"eps_{c}_pct" in res.columns]
            cols = cols or ["eps_axial_pct", "eps_vol_pct", "q_kPa"]
            last = {c: float(res[c][-1]) for c in cols}
            where = "end" if res.status == itg.OK else f"stopped at step {res.failed_step}"
            out.append(
                f"case {case.index} x{k} ({steps} steps): {itg.STATUS_NAME[res.status]}, "
                f"{where}: " + ", ".join(f"{c} {v:.4g}" for c, v in last.items())
            )
    return out


# ------------------------------------------------------------------ hard paths
def hard_path_report() -> list[str]:
    """The numbers quoted for the hard paths in docs/stability.md (the same calls as
    tests/test_hard_paths.py, float64, default rule and scheme; the grouted triaxials
    at 200 and 410 steps on axisym-32, where the default is finer), one line per path."""
    from .simulate import DEFAULT_AXISYM_RULE, simulate

    clean, grout = material(), material("fontainebleau", "intra-j-0.175")
    dense, grouted = 0.547, 0.5285
    out = []

    def jump(x, scale):
        return float(np.max(np.abs(np.diff(x))) / scale)

    def gjump(res):
        return float(np.max(np.abs(np.diff(res["G_MPa"])) / res["G_MPa"][:-1]))

    with jax.enable_x64(True):
        # 200 and 410 steps, as tests/test_hard_paths.py (N, N2)
        r = simulate(sc.drained_triaxial(100.0, 20.0, steps=200), clean, dense)
        q, i = r["q_kPa"], int(np.argmax(r["q_kPa"]))
        out.append(
            f"peak: q {q[i]:.1f} kPa at {r['eps_axial_pct'][i]:.2f} %, q/p' "
            f"{r['stress_ratio'][i]:.3f} ({r['phi_mob_deg'][i]:.1f} deg); end "
            f"{q[-1]:.1f} kPa ({q[-1] / q[i]:.2f} of peak) at "
            f"{r['eps_axial_pct'][-1]:.3f} %; largest step {jump(q, q[i]):.4f} of peak"
        )
        for name, mat, e0, coarse in (
            ("clean", clean, dense, r),
            ("grouted", grout, grouted, None),
        ):
            # (axisym-32: the rule these steps were chosen with, BONDED_DEFAULT_RULES finer)
            cheap = DEFAULT_AXISYM_RULE
            coarse = coarse or simulate(
                sc.drained_triaxial(100.0, 20.0, steps=200), mat, e0, rule=cheap
            )
            fine = simulate(sc.drained_triaxial(100.0, 20.0, steps=410), mat, e0, rule=cheap)
            out.append(
                f"continuity {name} 200 -> 410 steps: q "
                f"{jump(coarse['q_kPa'], coarse['q_kPa'].max()):.4f} -> "
                f"{jump(fine['q_kPa'], fine['q_kPa'].max()):.4f}, G "
                f"{gjump(coarse):.4f} -> {gjump(fine):.4f}"
            )
        pub = to_public(clean)
        e_c = pub["e_ref"] - pub["lambda_csl"] * math.log(100.0 / pub["p_ref_kpa"])
        for e0 in (dense, 0.75):
            c = simulate(sc.constant_p(100.0, 60.0, steps=410), clean, e0)
            ea, ev = c["eps_axial_pct"], c["eps_vol_pct"]
            i20 = int(np.searchsorted(ea, 20.0))
            rate = [(ev[k] - ev[k - 10]) / (ea[k] - ea[k - 10]) for k in (i20, len(ea) - 1)]
            out.append(
                f"constant p' e0 {e0}: q/p' {c['stress_ratio'][i20]:.3f} at 20 % -> "
                f"{c['stress_ratio'][-1]:.3f} at 60 %; e {c['void_ratio'][-1]:.3f} "
                f"(e_c {e_c:.3f}); d eps_v/d eps_a {rate[0]:.2f} -> {rate[1]:.2f}"
            )
        for steps in (820, 410):
            c = simulate(sc.cyclic_triaxial(100.0, 0.5, cycles=10, steps=steps), clean, dense)
            out.append(
                f"10 strain cycles, {c.settings['steps']} steps: {c.message}; q "
                f"{c['q_kPa'].min():.1f} .. {c['q_kPa'].max():.1f} kPa; eps_v end "
                f"{c['eps_vol_pct'][-1]:.2f} %; w_plastic {c['w_plastic_kPa'][-1]:.1f} "
                f"kPa, smallest step change {np.min(np.diff(c['w_plastic_kPa'])):.3g}"
            )
        for qa, steps in ((50.0, 400), (75.0, 1600), (80.0, 1600)):
            scene = sc.cyclic_triaxial(
                100.0, control="stress", q_amplitude_kpa=qa, cycles=3, steps=steps
            )
            c = simulate(scene, clean, dense, history=True)
            ends = np.cumsum([s.steps for s in scene.segments])
            slip = np.asarray(c.frames.contacts.slip)
            starts = np.concatenate([[0], ends[:-1]])
            sliding = [
                int(((slip[b] - slip[a]) > 1e-9 * slip.max()).sum())
                for a, b in zip(starts, ends, strict=True)
            ]
            out.append(
                f"stress cycles +-{qa:g} kPa: {c.message}; q at reversals "
                f"{np.round(c['q_kPa'][ends[ends < len(c['q_kPa'])]], 3).tolist()}; "
                f"q {c['q_kPa'].min():.2f} .. {c['q_kPa'].max():.2f} kPa; "
                f"eps_a {c['eps_axial_pct'].min():.3f} .. {c['eps_axial_pct'].max():.3f} %;"
                f" sliding orientations per half-cycle {sliding}; smallest w_plastic "
                f"step {np.min(np.diff(c['w_plastic_kPa'])):.3g} kPa"
            )
        # D12: stress control past the strength stops at the last state below it
        peak = simulate(sc.drained_triaxial(100.0, 5.0, steps=200), clean, 0.57, rule="gauss-6x12")
        stops = []
        for steps in (200, 100, 50, 25):
            path = sc.mixed_path(100.0, [{"steps": steps, "sigma_11_kpa": 800.0}])
            c = simulate(path, clean, 0.57, refine=0)
            stops.append(f"{c['q_kPa'].max():.1f} ({steps}: step {c.failed_step})")
        out.append(
            f"stress-controlled compression 100 -> 800 kPa, gauss-6x12, e0 0.57: "
            f"strain-controlled peak {peak['q_kPa'].max():.1f} kPa; stops at q " + ", ".join(stops)
        )
        low = simulate(sc.drained_triaxial(1.0, 20.0, steps=400), clean, dense)  # the test's
        out.append(
            f"p0 1 kPa: {low.message}; peak q/p' {low['stress_ratio'].max():.3f} "
            f"(100 kPa: {r['stress_ratio'].max():.3f}); G0 {low['G_MPa'][0]:.3f} / "
            f"{r['G_MPa'][0]:.3f} MPa"
        )
        u = simulate(sc.unconfined(30.0), grout, grouted)
        q, i = u["q_kPa"], int(np.argmax(u["q_kPa"]))
        out.append(
            f"unconfined 30 %: G0 {u['G_MPa'][0]:.1f} MPa; peak {q[i]:.1f} kPa at "
            f"{u['eps_axial_pct'][i]:.2f} %; end {q[-1]:.1f} kPa ({q[-1] / q[i]:.2f}); "
            f"bond ratio {u['bond_ratio'][-1]:.3f}"
        )
        x = simulate(sc.drained_triaxial(100.0, -5.0), grout, grouted)
        x0 = simulate(
            sc.drained_triaxial(100.0, -5.0),
            material("fontainebleau", "intra-j-0.175", beta=0.0),
            grouted,
        )
        k = len(x["q_kPa"]) - 1
        out.append(
            f"grouted extension: {x.message}; sigma_a {x['sigma_axial_kPa'][-1]:.1f} "
            f"kPa, q min {x['q_kPa'].min():.1f} kPa; bond ratio at step {k}: "
            f"{x['bond_ratio'][k]:.4f} (beta 40), {x0['bond_ratio'][k]:.4f} (beta 0, "
            f"{x0.message})"
        )
        xc = simulate(sc.drained_triaxial(100.0, -5.0), clean, dense)
        out.append(
            f"clean extension: {xc.message}; largest phi_mob "
            f"{xc['phi_mob_deg'].max():.2f} deg (compression "
            f"{r['phi_mob_deg'].max():.2f}); q/p' end {xc['stress_ratio'][-1]:.3f}"
        )
        unload = sc.Segment((sc.Row("sig_a", 0.05, True), sc.Row("sig_r", 0.05, True)), 60)
        shear = sc.Segment((sc.Row("eps_a", 0.10, True), sc.Row("sig_r", 0.0)), 140, 2.0)
        scene = sc.Scene("unload-shear", True, (0.8, 0.8), (unload, shear))
        ref = simulate(scene, clean, grouted)
        for beta in (100.0, 300.0):
            b = simulate(scene, material("fontainebleau", "intra-j-0.175", beta=beta), grouted)
            out.append(
                f"broken bonds, beta {beta:g}: bond ratio {b['bond_ratio'][-1]:.2e}; "
                + "; ".join(
                    f"{k} {b[k][-1]:.3f} vs clean {ref[k][-1]:.3f}"
                    for k in ("q_kPa", "eps_vol_pct", "G_MPa")
                )
            )
    return out


# ------------------------------------------------------------------ the long job
def _write_json_atomic(path: str, payload: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    atomic_write(path, lambda fh: json.dump(payload, fh, indent=1))


# The modules whose code decides a case's outcome (the model and this study).
MODEL_FILES = (
    "_safe.py",
    "contact.py",
    "fuzzing.py",
    "homogenisation.py",
    "integrator.py",
    "observables.py",
    "orientations.py",
    "packing.py",
    "params.py",
    "scenes.py",
    "simulate.py",
)


def source_digest() -> str:
    """sha256 (16 hex digits) of the model's source files: the code a study ran."""
    here = os.path.dirname(os.path.abspath(__file__))
    h = hashlib.sha256()
    for name in MODEL_FILES:
        with open(os.path.join(here, name), "rb") as fh:
            h.update(name.encode() + b"\0" + fh.read())
    return h.hexdigest()[:16]


def _load_done(path: str, seed: int, digest: str) -> dict[int, dict]:
    """Records of a previous run of the same study on the same code, by index."""
    if not os.path.exists(path):
        return {}
    with open(path) as fh:
        old = json.load(fh)
    settings = old.get("settings", {})
    if settings.get("seed") != seed:
        raise SystemExit(f"{path} holds a study with another seed; use another --out")
    if settings.get("source", digest) != digest:
        raise SystemExit(
            f"{path} was made with other model code (source {settings['source']}, now "
            f"{digest}); use another --out or remove it"
        )
    return {int(r["index"]): r for r in old.get("records", [])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m micromech.fuzzing", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--cases", type=int, default=2000, help="number of cases (default 2000)")
    ap.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    ap.add_argument("--out", default="out/fuzz.json", help="output JSON (resumed if present)")
    ap.add_argument("--batch", type=int, default=8, help="cases per vmapped batch")
    ap.add_argument(
        "--precision",
        action="store_true",
        help="print the float32 / float64 comparison of the key scenes and exit",
    )
    ap.add_argument(
        "--hard-paths",
        action="store_true",
        help="print the numbers of the hard loading paths (docs/stability.md) and exit",
    )
    ap.add_argument(
        "--chunk", type=int, default=64, help="cases per saved chunk within a configuration"
    )
    ap.add_argument(
        "--study",
        type=int,
        metavar="INDEX",
        help="run case INDEX of --seed's sample at --multiples of its steps (float64, "
        "refine=0) and print how it ends at each; then exit",
    )
    ap.add_argument(
        "--multiples",
        default="1,4,16",
        help="with --study: comma-separated multiples of the case's steps (default 1,4,16)",
    )
    ap.add_argument("--rule", help="with --study: the orientation rule (default: simulate's)")
    args = ap.parse_args(argv)
    if args.cases < 1 or args.batch < 1 or args.chunk < 1:
        ap.error("--cases, --batch and --chunk must be >= 1")
    if args.study is not None:
        try:
            multiples = [int(m) for m in args.multiples.split(",")]
        except ValueError:
            ap.error(f"--multiples={args.multiples!r}: give integers >= 1, e.g. 1,4,16")
        if args.study < 0 or not multiples or min(multiples) < 1:
            ap.error("--study needs a case index >= 0 and --multiples integers >= 1")
        case = sample_cases(args.study + 1, args.seed)[args.study]
        print(case, flush=True)
        for line in step_study(case, multiples, args.rule):
            print(line, flush=True)
        return 0
    if args.hard_paths:
        for line in hard_path_report():
            print(line, flush=True)
        return 0
    if args.precision:
        cols = PRECISION_COLUMNS
        print("| scene | status 64/32 | " + " | ".join(cols) + " |")
        print("| --- " * (len(cols) + 2) + "|")
        for row in precision_table():
            cells = [
                f"{row[c]:.1e}" if isinstance(row[c], float) else f"0 / {row[c][1]:.1e}"
                for c in cols
            ]
            print(
                f"| {row['scene']} | {row['status'][0]}/{row['status'][1]} | "
                + " | ".join(cells)
                + " |"
            )
        return 0
    digest = source_digest()
    done = _load_done(args.out, args.seed, digest)
    todo = [c for c in sample_cases(args.cases, args.seed) if c.index not in done]
    settings = {
        "seed": args.seed,
        "source": digest,
        "cases": args.cases,
        "batch": args.batch,
        "command": "python -m micromech.fuzzing "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "sampling": {k: list(v) for k, v in SAMPLING.items()},
        "k_t_ratio": list(K_T_RATIO),
        "e0": list(E0_RANGE),
        "p0_kpa": list(P0_KPA_RANGE),
        "steps": STEP_LEVELS,
        "dtypes": list(DTYPES),
        "scenes": list(ALL_SCENES),
    }
    print(f"fuzz: {len(done)} cases done, {len(todo)} to run", flush=True)
    t0 = time.time()
    groups = defaultdict(list)
    for case in todo:
        groups[case.key].append(case)
    order = sorted(groups, key=lambda k: (k[1], not k[0], *k[2:]))
    for g, key in enumerate(order):
        cases = groups[key]
        for start in range(0, len(cases), args.chunk):
            recs = run_cases(cases[start : start + args.chunk], batch=args.batch)
            for r in recs:
                done[r["index"]] = r
            records = [done[i] for i in sorted(done) if i < args.cases]
            _write_json_atomic(
                args.out, {"settings": settings, "summary": summarise(records), "records": records}
            )
            counts = Counter(r["outcome"] for r in records)
            kin = "axisym" if key[0] else "3D"
            print(
                f"[{g + 1}/{len(order)} {kin} steps={key[1]} {key[2]} "
                f"{'bonded' if key[3] else 'clean'}{' reloading' if key[4] else ''}"
                f"{' stress-control' if key[5] else ''}] {len(records)}/{args.cases} done "
                f"{dict(counts)} {time.time() - t0:.0f} s",
                flush=True,
            )
    records = [done[i] for i in sorted(done) if i < args.cases]
    summary = summarise(records)
    print(json.dumps(summary, indent=1))
    return 1 if summary["defects"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
