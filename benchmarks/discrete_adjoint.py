"""A discrete adjoint of the scan, measured against the forward-mode gradient (A/B of a
design that was tried and not kept; docs/performance-history.md, session 12).

    python benchmarks/discrete_adjoint.py [--through looped|unrolled] [--pairs 30] [--kernels]

The adjoint is a ``jax.custom_vjp`` of ``integrator.integrate``: the forward pass stores
the state at the start of every step; the backward pass is one reverse ``lax.scan`` of
per-step ``jax.vjp`` calls, each recomputing its step from the stored state (one
cotangent through the step instead of forward mode's five tangents). ``--through``: the
step's program the vjp differentiates (the looped one of the derivatives, or the
unrolled one of the value). The misfit is the gradient benchmark's (``benchmarks/run.py``,
``bench_gradients``: three drained grouted triaxials, 100 Heun steps, five grout
parameters). Prints one JSON line: the paired ratios of both gradients to the forward
run, their agreement, compile times and, with ``--kernels``, the kernel events per call
of the three programs (``jax.profiler``) and their thunks per loop body (static, from
the compiled HLO: ``benchmarks/kernel_profile.py``).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_profile  # noqa: E402
import run as suite  # noqa: E402

import micromech as mm  # noqa: E402
from calibrate.model import BatchedModel  # noqa: E402
from micromech import integrator as itg  # noqa: E402

_INTEGRATE = itg.integrate


def _floating(x) -> bool:
    return bool(jnp.issubdtype(jnp.result_type(x), jnp.inexact))


def _float0(x):
    return np.zeros(np.shape(x), jax.dtypes.float0)


def adjoint_integrate(unrolled: bool):
    """``integrate`` with a discrete adjoint (see the module docstring)."""

    def one(y, row, is_last, e0, mat, geo, cfg, vjp_program=False):
        if vjp_program:
            new, frame = itg._step(y, row, e0, mat, geo, cfg, loops=not unrolled)
        else:
            new, frame = itg.step(y, row, e0, mat, geo, cfg)
        return new, frame._replace(status=jnp.where(is_last, new.status, frame.status))

    @functools.partial(jax.custom_vjp, nondiff_argnums=(4,))
    def integrate(y0, controls, e0, mat, cfg):
        return _INTEGRATE(y0, controls, e0, mat, cfg)

    def fwd(y0, controls, e0, mat, cfg):
        geo = itg.geometry(cfg.orientations, cfg.kinematics, y0.sigma.dtype)
        rows, last = itg.scan_rows(controls)

        def body(y, xs):
            new, frame = one(y, xs[:-1], xs[-1], e0, mat, geo, cfg)
            return new, (frame, y)

        y_end, (frames, ys) = jax.lax.scan(body, y0, (*rows, last))
        return (y_end, frames), (ys, controls, e0, mat, y0)

    def bwd(cfg, res, ct):
        ys, controls, e0, mat, y0 = res
        ct_end, ct_frames = ct
        geo = itg.geometry(cfg.orientations, cfg.kinematics, y0.sigma.dtype)
        rows, last = itg.scan_rows(controls)
        # integer leaves (status) travel as float32 zeros in the scan, float0 outside it
        carried = lambda c, x: c if _floating(x) else jnp.zeros(np.shape(x), jnp.float32)  # noqa: E731
        zero0 = lambda c, x: c if _floating(x) else _float0(x)  # noqa: E731
        ct_frames = jax.tree_util.tree_map(
            lambda c: jnp.zeros(c.shape, jnp.float32) if c.dtype == jax.dtypes.float0 else c,
            ct_frames,
        )

        def body(carry, xs):
            y_bar, m_bar, e_bar = carry
            y, row, is_last, f_bar = xs[0], xs[1:-2], xs[-2], xs[-1]
            (new, frame), vjp = jax.vjp(
                lambda y, m, e: one(y, row, is_last, e, m, geo, cfg, vjp_program=True), y, mat, e0
            )
            cts = (
                jax.tree_util.tree_map(zero0, y_bar, new),
                jax.tree_util.tree_map(zero0, f_bar, frame),
            )
            dy, dm, de = vjp(cts)
            dy = jax.tree_util.tree_map(carried, dy, y)
            return (dy, jax.tree_util.tree_map(jnp.add, m_bar, dm), e_bar + de), None

        start = (
            jax.tree_util.tree_map(carried, ct_end, y0),
            jax.tree_util.tree_map(jnp.zeros_like, mat),
            jnp.zeros_like(e0),
        )
        (y_bar, m_bar, e_bar), _ = jax.lax.scan(
            body, start, (ys, *rows, last, ct_frames), reverse=True
        )
        y_bar = jax.tree_util.tree_map(zero0, y_bar, y0)
        c_bar = jax.tree_util.tree_map(
            lambda x: jnp.zeros_like(x) if _floating(x) else _float0(x), controls
        )
        return y_bar, c_bar, e_bar, m_bar

    integrate.defvjp(fwd, bwd)
    return integrate


def kernels(fun, z0, calls: int = 5) -> dict:
    """Kernel events per call (the profiler's) and thunks per loop body (static)."""
    compiled, events = kernel_profile.kernel_events(fun, z0, calls=calls)
    static = kernel_profile.loop_thunks(compiled.as_text())
    return {"events_per_call": len(events) / calls, "loop_thunks": [[d, n] for d, _, n in static]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--through", choices=("looped", "unrolled"), default="unrolled")
    ap.add_argument("--pairs", type=int, default=30)
    ap.add_argument("--kernels", action="store_true")
    args = ap.parse_args(argv)
    specs, material = kernel_profile.gradient_specs()
    # the adjoint is reverse mode: the model's own reverse rules (adjoint='reverse'),
    # which meet the custom_vjp of integrate
    use = {"adjoint": False}
    adjoint = adjoint_integrate(args.through == "unrolled")
    itg.integrate = lambda *a: (adjoint if use["adjoint"] else _INTEGRATE)(*a)
    rev = BatchedModel(specs, material, suite.GRAD_NAMES, scheme="heun", adjoint="reverse")
    fwd_mode = BatchedModel(specs, material, suite.GRAD_NAMES, scheme="heun")
    arrays = jax.tree_util.tree_map(jnp.asarray, fwd_mode.arrays())
    misfit_adj, z0 = suite.gradient_misfit(rev, arrays)
    misfit, _ = suite.gradient_misfit(fwd_mode, arrays)
    programs = {
        "forward": (False, misfit),
        "adjoint": (True, jax.value_and_grad(misfit_adj)),
        "forward_mode": (False, jax.value_and_grad(misfit)),
    }
    compiled, out, compile_s = {}, {}, {}
    for name, (on, fun) in programs.items():
        use["adjoint"] = on  # (read while tracing)
        t0 = time.perf_counter()
        compiled[name] = mm.jit(fun)
        out[name] = jax.block_until_ready(compiled[name](z0))
        compile_s[name] = time.perf_counter() - t0
    times = {name: [] for name in programs}
    for _ in range(args.pairs):
        for name in programs:
            t0 = time.perf_counter()
            jax.block_until_ready(compiled[name](z0))
            times[name].append(time.perf_counter() - t0)
    t = {k: 1e3 * np.array(v) for k, v in times.items()}
    g_adj, g_fm = np.asarray(out["adjoint"][1]), np.asarray(out["forward_mode"][1])
    result = {
        "through": args.through,
        "forward_ms": float(np.median(t["forward"])),
        "forward_ms_min": float(t["forward"].min()),
        "adjoint_ms": float(np.median(t["adjoint"])),
        "adjoint_ms_min": float(t["adjoint"].min()),
        "forward_mode_ms": float(np.median(t["forward_mode"])),
        "forward_mode_ms_min": float(t["forward_mode"].min()),
        "ratio_adjoint": float(np.median(t["adjoint"] / t["forward"])),
        "ratio_forward_mode": float(np.median(t["forward_mode"] / t["forward"])),
        "gradient_difference": float(np.max(np.abs(g_adj - g_fm)) / np.max(np.abs(g_fm))),
        "compile_s": compile_s,
    }
    if args.kernels:
        result["kernels"] = {}
        for name, (on, fun) in programs.items():
            use["adjoint"] = on
            result["kernels"][name] = kernels(fun, z0)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
