"""Derivatives that are not JAX's forward or reverse mode, measured against the default,
in one process (issue 5's gradient and calibration targets):

- the gradient benchmark's misfit (``run.py``, ``grad-reverse-3x5``: three drained
  grouted triaxials, five grout parameters, 100 Heun steps): the forward, the default
  ``jax.value_and_grad`` (forward mode with five tangents), the gradient by complex
  steps (``micromech.complex_step``: five complex evaluations in one vmap, exact), and
  the cost of a finite-difference gradient: one batch of 6 and one of 20 parameter sets
  (forward differences need 6; the two batch sizes split a call into its fixed cost and
  its cost per member). Ratios are paired: each round calls the forward, then each
  program once, and the median ratio is kept.
- the grout twin's calibration Jacobian (``peers.TwinProblem``, 200 steps): trace and
  compile, and the time of one evaluation, of ``jax.jacfwd`` of the residuals (what
  ``calibrate.objective.Objective.compile`` builds) and of complex steps.

    python benchmarks/derivative_alternatives.py [--repeats 15] [--no-calibration]

Prints one JSON line per measurement.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _first(fn, arg):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(arg))
    return out, 1e3 * (time.perf_counter() - t0)


def gradient_problem():
    """The gradient benchmark of ``run.py`` (``grad-reverse-3x5``): (misfit, the same with
    the step's looped program, the misfit of the model in complex arithmetic, the same
    looped, z0)."""
    from run import CASES, GRAD_NAMES, GRAD_P0, gradient_misfit

    from calibrate.model import BatchedModel, TestSpec
    from micromech import scenes

    case = CASES["drained-grouted"]
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 10.0, steps=100), case.e0) for p in GRAD_P0
    ]
    model = BatchedModel(specs, case.material(), GRAD_NAMES, scheme="heun")
    arrays = jax.tree_util.tree_map(jnp.asarray, model.arrays())
    misfit, z0 = gradient_misfit(model, arrays)
    looped, _ = gradient_misfit(model, arrays, unroll=False)
    cmodel = model.astype(jnp.complex128)
    carrays = jax.tree_util.tree_map(jnp.asarray, cmodel.arrays())
    cmisfit, _ = gradient_misfit(cmodel, carrays)
    cmisfit_looped, _ = gradient_misfit(cmodel, carrays, unroll=False)
    return misfit, looped, cmisfit, cmisfit_looped, z0


def compile_and_time(name: str, fn, z0, arrays, repeats: int = 5):
    """(record, first output) of a jitted ``fn(z0, arrays)``: trace and lowering, XLA
    compile with the calibration's options, median time of ``repeats`` calls, fusions."""
    from calibrate import objective

    t0 = time.perf_counter()
    lowered = fn.trace(z0, arrays).lower()
    t1 = time.perf_counter()
    compiled = objective._compile(lowered, False)
    t2 = time.perf_counter()
    out = jax.block_until_ready(compiled(z0, arrays))
    walls = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(compiled(z0, arrays))
        walls.append(1e3 * (time.perf_counter() - t))
    rec = {
        "name": name,
        "trace_lower_s": t1 - t0,
        "compile_s": t2 - t1,
        "ms": statistics.median(walls),
        "fusions": compiled.as_text().count(" fusion("),
    }
    return rec, out


def gradient_programs(repeats: int) -> list[dict]:
    import micromech as mm
    from micromech import complex_step

    misfit, _, cmisfit, _, z0 = gradient_problem()
    h = 1e-7

    def fd_gradient(z):  # forward differences from one batch of 1 + 5 sets
        zs = jnp.concatenate([z[None], z[None] + h * jnp.eye(z.shape[0])])
        values = jax.vmap(misfit)(zs)
        return values[0], (values[1:] - values[0]) / h

    programs = {
        "forward": mm.jit(misfit),
        "value-and-grad": mm.jit(jax.value_and_grad(misfit)),
        "complex-step": mm.jit(lambda z: complex_step.jacobian(cmisfit, z)),
        "fd-batch-6": mm.jit(fd_gradient),
        "batch-20": mm.jit(jax.vmap(misfit)),
    }
    args = {k: z0 for k in programs}
    args["batch-20"] = z0[None] + 1e-3 * jnp.arange(20.0)[:, None]
    outs, first = {}, {}
    for k, fn in programs.items():
        outs[k], first[k] = _first(fn, args[k])
    walls = {k: [] for k in programs}
    ratios = {k: [] for k in programs if k != "forward"}
    for _ in range(repeats):
        t_base = None
        for k, fn in programs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(args[k]))
            t = time.perf_counter() - t0
            walls[k].append(1e3 * t)
            if k == "forward":
                t_base = t
            else:
                ratios[k].append(t / t_base)
    g_ref = np.asarray(outs["value-and-grad"][1])
    grads = {
        "value-and-grad": g_ref,
        "complex-step": np.asarray(outs["complex-step"][1]),
        "fd-batch-6": np.asarray(outs["fd-batch-6"][1]),
    }
    recs = []
    for k in programs:
        ms = statistics.median(walls[k])
        rec = {
            "name": f"derivative-gradient-{k}",
            "ms": ms,
            "ms_min": min(walls[k]),
            "compile_ms": first[k] - ms,
            "ratio_paired": statistics.median(ratios[k]) if k in ratios else 1.0,
        }
        if k in grads:
            rec["gradient_error"] = float(np.max(np.abs(grads[k] - g_ref)) / np.max(np.abs(g_ref)))
        recs.append(rec)
    return recs


def calibration_programs() -> list[dict]:
    import peers

    from calibrate.objective import Objective
    from micromech import complex_step

    twin = peers.TwinProblem(steps=200, points=100, scheme="heun")
    recs = []
    with jax.enable_x64(True):
        problem = twin.problem()
        obj = problem.objective
        z0 = jnp.asarray(problem.z0, obj.model.dtype)
        cobj = Objective(obj.model.astype(jnp.complex128), obj.series, obj.transform)

        def cs(z, arrays):
            residuals = functools.partial(cobj.residuals, arrays=arrays, unroll=False)
            return complex_step.jacobian(lambda c: residuals(c)[0], z)

        builds = {
            "jacfwd": (
                jax.jit(jax.jacfwd(functools.partial(obj.residuals, unroll=False), has_aux=True)),
                obj.arrays(),
            ),
            "complex-step": (jax.jit(cs), cobj.arrays()),
        }
        jacobians = {}
        for k, (fn, arrays) in builds.items():
            rec, out = compile_and_time(f"derivative-calibration-{k}", fn, z0, arrays)
            jacobians[k] = np.asarray(out[0] if k == "jacfwd" else out[1])
            recs.append(rec)
        a, b = jacobians["jacfwd"], jacobians["complex-step"]
        recs[-1]["jacobian_difference"] = float(np.max(np.abs(a - b)) / np.max(np.abs(a)))
        # (relative to each column's largest entry: docs/numerics.md's measure)
        recs[-1]["jacobian_column_difference"] = float(
            np.max(np.max(np.abs(a - b), axis=0) / np.max(np.abs(a), axis=0))
        )
    return recs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-calibration", action="store_true")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # a script, not the library
    for rec in gradient_programs(args.repeats):
        print(json.dumps(rec), flush=True)
    if not args.no_calibration:
        for rec in calibration_programs():
            print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
