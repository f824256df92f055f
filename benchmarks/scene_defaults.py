"""Error of every scene at its default settings, clean and grouted (issue 5, item 3).

    python benchmarks/scene_defaults.py            # every scene, both materials (minutes)
    python benchmarks/scene_defaults.py --scenes oedometer,isotropic --materials clean
    python benchmarks/scene_defaults.py --scenes cyclic-triaxial --materials clean \
        --rules axisym-32,axisym-128 --multiples 1,2,4 --factor 8   # which error it is
    python benchmarks/scene_defaults.py --scenes cyclic-triaxial --materials clean \
        --steps 429 --multiples 1,2,4,8,16 --factor 16   # from 429 steps, not the default
    python benchmarks/scene_defaults.py --scenes mixed --warm \
        --rules gauss-6x12,gauss-16x128,bazant-oh-74   # the mixed paths, on these rules

Each scene of ``micromech.scenes.SCENES`` is built with its default arguments and run
with ``mm.simulate`` at its default settings (rule and steps as a user gets them, the
bonded refinement included), on clean dense Fontainebleau sand (I_D 0.9) and on sand
grouted with Intra-J C/W 0.175 (I_D 0.95); the unconfined test only grouted. A mixed
path (``scenes.mixed_path``, ``--scene mixed``) has no default programme: the paths of
:data:`MIXED_PATHS` stand for it (``--scenes mixed`` runs them all), each built from a
table as a user writes it (README "A mixed path"), with its own steps. The
reference is a fine rule (axisym-N with N at least 512 and 4 times the default's points,
or twice a 3D rule's points in each direction; ``--reference``: another, and for the
mixed paths :data:`MIXED_REFERENCE`, finer than every rule compared) extrapolated in the
steps, ``2 P(2S) - P(S)`` with S = ``--factor`` times the default's steps (the
Richardson step of the first-order convergence of grouted paths, docs/numerics.md
section 2.2). Frame j of the default run is the state at the end of the same part of
the same segment as frame ``factor * j`` of the reference (``Scene.with_steps`` scales
every segment's steps), so the paths are compared point by point, no interpolation.

The error of a column is the RMS of (run - reference) over the path relative to the
column's range in the reference; columns whose range is below 1e-6 of their largest
magnitude or below an absolute floor (:data:`FLOORS`: held or zero columns, p' in a
constant-p' test, u in a drained one, eps_v in an undrained one) are skipped. The
peak of q counts too (relative to the largest |q|), where q varies. ``error`` is the
largest of these, in %; docs/performance.md has the table of a run. ``point_error_pct``
is the largest difference at a single point of a column, relative to its range: not the
measure the defaults are chosen by, but what a user reading one row may meet.
``--warm``: also time a second call of each run (``warm_s``, its program compiled), for
comparing the cost of rules; a shared machine gives ratios, not absolute times.
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import numpy as np  # noqa: E402

import micromech as mm  # noqa: E402
from micromech import scenes  # noqa: E402

COLUMNS = (
    "q_kPa",
    "p_kPa",
    "u_kPa",
    "sigma_axial_kPa",
    "sigma_radial_kPa",
    "eps_axial_pct",
    "eps_radial_pct",
    "eps_vol_pct",
    # 3D runs: every stress and strain component (simple shear's are sigma_12 and
    # sigma_22; a mixed path's radial strains eps_22 and eps_33)
    *(f"sigma_{c}_kPa" for c in ("11", "22", "33", "23", "13", "12")),
    *(f"eps_{c}_pct" for c in ("11", "22", "33", "23", "13", "12")),
)
MATERIALS = {
    "clean": (("fontainebleau", "clean"), 0.9),
    "grouted": (("fontainebleau", "intra-j-0.175"), 0.95),
}
BONDED_ONLY = ("unconfined",)
# Mixed paths as a user builds them (scenes.mixed_path(sigma0_kpa, segments), the TOML
# table of README "A mixed path"), each with the steps a user gets: the README's own
# example gives 50 a segment, the others leave them to the default (200 a segment).
MIXED_PATHS = {
    # the README's example: axial strain to 0.5 % with the other stresses held, then
    # the axial stress back to 100 kPa (axisymmetric about x1 in its loading)
    "mixed-readme": (
        100.0,
        [{"steps": 50, "eps_11_pct": 0.5}, {"steps": 50, "sigma_11_kpa": 100.0}],
    ),
    # true triaxial: sigma_22 to 200 kPa, then axial strain to 2 % with sigma_22 = 200 and
    # sigma_33 = 100 kPa held (b from 1 at the start of the shear to about 0.3)
    "mixed-true-triaxial": (100.0, [{"sigma_22_kpa": 200.0}, {"eps_11_pct": 2.0}]),
    # shear after an anisotropic consolidation: sigma_11 to 200 kPa, then eps_12 to 1 %
    # with every stress but sigma_12 held
    "mixed-shear": (100.0, [{"sigma_11_kpa": 200.0}, {"eps_12_pct": 1.0}]),
    # unload-reload: axial strain to 1 %, the axial stress back to 150 kPa, strain to 2 %
    "mixed-unload-reload": (
        100.0,
        [{"eps_11_pct": 1.0}, {"sigma_11_kpa": 150.0}, {"eps_11_pct": 2.0}],
    ),
    # rotation of the principal axes by 45 degrees at constant principal stresses
    # (200, 100, 100 kPa): sigma_11 to 200 kPa, then sigma_11 and sigma_22 to 150 kPa
    # with sigma_12 to 50 kPa
    "mixed-rotation": (
        100.0,
        [
            {"sigma_11_kpa": 200.0},
            {"sigma_11_kpa": 150.0, "sigma_22_kpa": 150.0, "sigma_12_kpa": 50.0},
        ],
    ),
}
# twice the points of the finest 3D rule compared (gauss-16x128) in each direction
MIXED_REFERENCE = "gauss-32x256"
# a column that varies by less than this over the path is held (u of a drained test,
# eps_v of an undrained one: round-off), not compared: kPa, % strain
FLOORS = {"kPa": 1e-3, "pct": 1e-6}


def column_errors(run: dict, ref: dict, *, pointwise: bool = False) -> dict:
    """Relative RMS error of each varying column, and of the peak q, in %
    (``pointwise``: the largest difference at a point instead of the RMS)."""
    out = {}
    for c in COLUMNS:
        if c not in run or c not in ref:
            continue
        r, x = np.asarray(ref[c], float), np.asarray(run[c], float)
        scale = float(np.max(np.abs(r))) if r.size else 0.0
        span = float(np.max(r) - np.min(r)) if r.size else 0.0
        if span <= 1e-6 * scale or span <= FLOORS[c.rsplit("_", 1)[1]]:
            continue
        diff = np.max(np.abs(x - r)) if pointwise else np.sqrt(np.mean((x - r) ** 2))
        out[c] = 100.0 * float(diff) / span
        if c == "q_kPa":
            out["peak_q"] = 100.0 * abs(float(np.max(x)) - float(np.max(r))) / scale
    return out


#: scenes of ``scenes.SCENES`` with options beside their defaults (not in the default
#: list): (builder's name, its keyword arguments)
VARIANTS = {
    "drained-triaxial-k0": ("drained-triaxial", {"k0": 0.5}),
    "undrained-triaxial-k0": ("undrained-triaxial", {"k0": 0.5}),
    "undrained-triaxial-cavitation": ("undrained-triaxial", {"cavitation_kpa": 300.0}),
}


def build(name: str):
    """The scene ``name``: one of ``scenes.SCENES`` with its default arguments, a path
    of :data:`MIXED_PATHS` or a variant of :data:`VARIANTS`."""
    if name in MIXED_PATHS:
        return scenes.mixed_path(*MIXED_PATHS[name])
    if name in VARIANTS:
        scene, kwargs = VARIANTS[name]
        return scenes.SCENES[scene](**kwargs)
    return scenes.SCENES[name]()


def run(scene, material, e0, *, rule=None, steps=None, warm=False) -> tuple[dict, dict, float]:
    t0 = time.perf_counter()
    res = mm.simulate(scene, material, e0, rule=rule, steps=steps, refine=0 if steps else 2)
    cols = {c: np.asarray(res[c], float) for c in res.columns}
    settings = {**res.settings, "status": res.status}
    wall = time.perf_counter() - t0
    if warm:  # the same call again, its program compiled
        t0 = time.perf_counter()
        mm.simulate(scene, material, e0, rule=rule, steps=steps, refine=0 if steps else 2)
        settings["warm_s"] = time.perf_counter() - t0
    return cols, settings, wall


def study(
    name: str,
    mat_key: str,
    factor: int,
    rules=(),
    multiples=(1,),
    extrapolate=True,
    reference=None,
    warm=False,
    steps=None,
) -> list[dict]:
    """Records of the default run of scene ``name`` (and, with ``rules`` or
    ``multiples``, of runs with other rules or ``m`` times the default steps) against
    the reference (``reference``: its rule, in place of the default's refined; ``steps``:
    the default run's steps, in place of the scene's default, not refined)."""
    (sand, grout), i_d = MATERIALS[mat_key]
    material = mm.material(sand, grout)
    e0 = mm.void_ratio_from_density_index(i_d)
    scene = build(name)
    default, settings, wall = run(scene, material, e0, steps=steps, warm=warm)
    n = settings["steps"]
    if reference is not None or name in MIXED_PATHS:
        ref_rule = reference or MIXED_REFERENCE
    elif scene.axisymmetric:  # at least 4 times the default's points (axisym-512 -> 2048)
        n_default = int(settings["rule"].split("-")[1])
        ref_rule = f"axisym-{max(512, 4 * n_default)}"
    else:  # twice the points in each direction (gauss-16x128 -> gauss-32x256)
        nt, nphi = (int(x) for x in settings["rule"].split("-")[1].split("x"))
        ref_rule = f"gauss-{2 * nt}x{2 * nphi}"
    coarse, s1, _ = run(scene, material, e0, rule=ref_rule, steps=factor * n)
    fine, s2, _ = run(scene, material, e0, rule=ref_rule, steps=2 * factor * n)
    ref_status = max(s1["status"], s2["status"])
    # (a failed run stops where it fails: no reference path to extrapolate)
    ref = None
    if ref_status == 0:
        ref = {c: (2.0 * fine[c][::2] - coarse[c]) if extrapolate else fine[c][::2] for c in coarse}
    ref_name = f"2 P({2 * factor * n}) - P({factor * n})" if extrapolate else f"P({2 * factor * n})"
    out = []
    for rule in rules or (settings["rule"],):
        for m in multiples:
            if factor % m:
                raise ValueError(f"--multiples: {m} does not divide --factor {factor}")
            if rule == settings["rule"] and m == 1:
                path, st, t = default, settings, wall
            else:
                path, st, t = run(scene, material, e0, rule=rule, steps=m * n, warm=warm)
            rec = {
                "scene": name,
                "material": mat_key,
                "rule": rule,
                "steps": m * n,
                "default": rule == settings["rule"] and m == 1,
                "status": st["status"],
                "reference": f"{ref_rule}, {ref_name}",
                "reference_status": ref_status,
                "first_call_s": round(t, 2),
            }
            if "warm_s" in st:
                rec["warm_s"] = round(st["warm_s"], 4)
            if "refined_from" in st:
                rec["refined_from"] = st["refined_from"]
            if st["status"] == 0 and ref_status == 0:
                at_run = {c: v[:: factor // m] for c, v in ref.items()}  # (the run's frames)
                errs = column_errors(path, at_run)
                # the reference's own error, roughly: its coarse run against its limit
                rec["reference_check"] = round(max(column_errors(coarse, ref).values()), 4)
                worst = max(errs, key=errs.get)
                rec.update(error_pct=round(errs[worst], 4), worst=worst)
                rec["columns"] = {k: round(v, 4) for k, v in errs.items()}
                # (not the measure of the 0.5 % default: where a single point is off most)
                points = column_errors(path, at_run, pointwise=True)
                at = max(points, key=points.get)
                rec.update(point_error_pct=round(points[at], 4), point_worst=at)
            out.append(rec)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--scenes",
        default=",".join([*scenes.SCENES, "mixed"]),
        help="scenes.SCENES names, MIXED_PATHS names and VARIANTS names (k0 and cavitation "
        "starts of the triaxials); 'mixed': every mixed path",
    )
    ap.add_argument("--materials", default="clean,grouted")
    ap.add_argument("--factor", type=int, default=4, help="reference steps / default steps")
    ap.add_argument("--rules", default="", help="other rules to run (default: the scene's)")
    ap.add_argument("--multiples", default="1", help="runs at these multiples of the default steps")
    ap.add_argument(
        "--no-extrapolate",
        action="store_true",
        help="reference: the finer run alone (paths whose steps do not converge at first "
        "order, simple shear on fine rules)",
    )
    ap.add_argument("--reference", default=None, help="the reference's rule (default: see above)")
    ap.add_argument("--warm", action="store_true", help="time a second call of each run too")
    ap.add_argument(
        "--steps",
        type=int,
        default=None,
        help="the default run's steps, in place of the scene's default (its rule kept)",
    )
    args = ap.parse_args(argv)
    names = []
    for name in args.scenes.split(","):
        names.extend(MIXED_PATHS if name == "mixed" else [name])
    for name in names:
        if name not in scenes.SCENES and name not in MIXED_PATHS and name not in VARIANTS:
            ap.error(
                f"--scenes: unknown scene {name!r}; allowed: "
                f"{', '.join([*scenes.SCENES, 'mixed', *MIXED_PATHS, *VARIANTS])}"
            )
    rules = tuple(r for r in args.rules.split(",") if r)
    multiples = tuple(int(m) for m in args.multiples.split(","))
    rows = []
    for name in names:
        for mat_key in args.materials.split(","):
            if mat_key == "clean" and name in BONDED_ONLY:
                continue
            recs = study(
                name,
                mat_key,
                args.factor,
                rules,
                multiples,
                not args.no_extrapolate,
                args.reference,
                args.warm,
                args.steps,
            )
            for rec in recs:
                rows.append(rec)
                print(json.dumps(rec), flush=True)
    print(
        "\n| scene | material | rule | steps | error % | largest in | reference | check % "
        "| largest at a point % | in |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        err = r.get("error_pct", f"status {r['status']} / ref {r['reference_status']}")
        print(
            f"| {r['scene']} | {r['material']} | {r['rule']} | {r['steps']} | {err} | "
            f"{r.get('worst', '-')} | {r['reference']} | {r.get('reference_check', '-')} | "
            f"{r.get('point_error_pct', '-')} | {r.get('point_worst', '-')} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
