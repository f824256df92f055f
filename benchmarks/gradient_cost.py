"""What the gradient benchmark's programs cost: arithmetic and time, for A/B runs of two
versions of the code in alternating fresh processes.

    python benchmarks/gradient_cost.py [--pairs 40] [--rounds 1] [--by function|line --top 20]
    python benchmarks/gradient_cost.py --adjoint reverse --residuals  # the reverse sweep
    PYTHONPATH=/path/to/other/checkout python /path/to/other/checkout/benchmarks/gradient_cost.py
    python benchmarks/gradient_cost.py --xla xla_backend_optimization_level=3   # other options

The misfit is the suite's (``benchmarks/run.py``, ``bench_gradients``: three drained
grouted triaxials, 100 Heun steps, five grout parameters). Prints one JSON line:

- ``arith_forward``, ``arith_value_and_grad``: element operations of the arithmetic
  primitives of ``jax.make_jaxpr`` of the misfit and of its ``jax.value_and_grad``
  (the sizes of their outputs, of the inputs of reductions; loops counted by their
  trips). Deterministic, unlike times, and blind to what XLA fuses or recomputes;
- ``forward_ms``, ``grad_ms`` (median and fastest of ``--pairs`` pairs of calls, the two
  programs called in turn) and ``ratio_paired``, the median of the per-pair ratios;
- the compile seconds of both, the misfit and its gradient (to compare the results);
- with ``--residuals``: ``vjp_ms`` (the forward run and the residuals it stores for the
  pullback, one program), ``pullback_ms`` and the residuals' ``residual_arrays`` and
  ``residual_bytes``.

``--by``: also list the largest shares of the value_and_grad's arithmetic by micromech
function or source line.

For an A/B of two versions on a machine of two cores, give both one thread
(``PJRT_NPROC=1 python benchmarks/gradient_cost.py``, or ``taskset -c 0``). With
XLA:CPU's default pool the derivative program's time is bimodal between processes
(docs/performance.md, "One process is one draw"): 22-23 ms in some and 34-36 ms in
others for the same code, where one thread gave 25.5-28.5 ms in every process (session 19,
before the contact law's materialisation; 22.3-22.9 ms after it).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import kernel_profile  # noqa: E402

import micromech as mm  # noqa: E402
from micromech import _compile  # noqa: E402

MOVES = {
    "broadcast_in_dim", "reshape", "transpose", "squeeze", "convert_element_type", "slice",
    "dynamic_slice", "concatenate", "copy", "iota", "select_n", "gather",
    "dynamic_update_slice", "expand_dims", "pad",
}  # fmt: skip


def _size(v) -> int:
    shape = getattr(v.aval, "shape", ())
    return int(np.prod(shape)) if shape else 1


def _where(eqn, by: str) -> str:
    tb = eqn.source_info.traceback
    for fr in tb.frames if tb is not None else ():
        name = fr.file_name
        if "micromech/" in name and "_linalg" not in name and "_safe" not in name:
            tail = name.split("micromech/")[-1]
            return f"{tail}:{fr.function_name if by == 'function' else fr.line_num}"
    return "other"


def arithmetic(fun, *args, by: str = "function") -> collections.Counter:
    """Element operations of ``fun``'s arithmetic primitives, by ``by``."""
    cost = collections.Counter()

    def walk(jaxpr, times):
        for eqn in jaxpr.eqns:
            p, params = eqn.primitive.name, eqn.params
            if p == "scan":
                walk(params["jaxpr"].jaxpr, times * params["length"])
                continue
            if p == "while":
                raise ValueError("a while loop of unknown trips in the program")
            if p == "cond":
                for b in params["branches"]:
                    walk(b.jaxpr, times)
                continue
            sub = params.get("jaxpr") or params.get("call_jaxpr") or params.get("fun_jaxpr")
            if sub is not None:
                walk(getattr(sub, "jaxpr", sub), times)
                continue
            if p in MOVES:
                continue
            if p.startswith("reduce"):
                n = sum(_size(v) for v in eqn.invars)
            else:
                n = sum(_size(v) for v in eqn.outvars)
            cost[_where(eqn, by)] += n * times

    walk(jax.make_jaxpr(fun)(*args).jaxpr, 1)
    return cost


def _halves(misfit, z0, pairs: int) -> dict:
    """The gradient as its two halves: ``jax.vjp`` (the forward run with the residuals it
    keeps for the pullback) and the pullback alone, each one program, and the residuals'
    count and bytes (the pullback's leaves)."""
    with_residuals = mm.jit(lambda z: jax.vjp(misfit, z))
    _, pullback = with_residuals(z0)
    back = mm.jit(lambda pb: pb(jax.numpy.ones(())))
    jax.block_until_ready(back(pullback))

    def median_ms(f, *a):
        ts = []
        for _ in range(pairs):
            t0 = time.perf_counter()
            jax.block_until_ready(f(*a))
            ts.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(ts))

    leaves = jax.tree_util.tree_leaves(pullback)
    return {
        "vjp_ms": median_ms(with_residuals, z0),
        "pullback_ms": median_ms(back, pullback),
        "residual_arrays": len(leaves),
        "residual_bytes": int(sum(x.size * x.dtype.itemsize for x in leaves)),
    }


def _option(text: str):
    """``NAME=VALUE`` as a compile option: true/false, an integer, or the string."""
    name, _, value = text.partition("=")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    try:
        return name, int(value)
    except ValueError:
        return name, value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=40)
    ap.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="time the pairs this many times in the process and also print each round's "
        "paired ratio (ratio_paired_rounds): does a process keep its speed?",
    )
    ap.add_argument(
        "--adjoint",
        choices=("forward", "reverse"),
        default="forward",
        help="BatchedModel's adjoint: forward mode (the default) or JAX's reverse sweep "
        "through the scan",
    )
    ap.add_argument(
        "--residuals",
        action="store_true",
        help="also time the gradient's two halves, jax.vjp (the forward run and what it "
        "stores for the pullback) and the pullback, and count what is stored",
    )
    ap.add_argument("--by", choices=("function", "line"), default=None)
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument(
        "--xla",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="an XLA compile option beside micromech's (repeatable), e.g. "
        "xla_backend_optimization_level=3",
    )
    args = ap.parse_args(argv)
    extra = dict(_option(kv) for kv in args.xla)
    misfit, z0 = kernel_profile.misfit_and_start(args.adjoint)
    vg = jax.value_and_grad(misfit)
    a_fwd = arithmetic(misfit, z0)
    a_vg = arithmetic(vg, z0, by=args.by or "function")
    if extra:  # compiled at the first call, as mm.jit does, so that the times compare
        options = {**_compile.CPU_OPTIONS, **extra}

        def compiled_at_first_call(f):
            box = []

            def call(z):
                if not box:
                    box.append(_compile.compile_lowered(jax.jit(f).lower(z), options))
                return box[0](z)

            return call

        fwd, grad = compiled_at_first_call(misfit), compiled_at_first_call(vg)
    else:
        fwd, grad = mm.jit(misfit), mm.jit(vg)
    t0 = time.perf_counter()
    value = float(fwd(z0))
    t1 = time.perf_counter()
    g = jax.block_until_ready(grad(z0))[1]
    t2 = time.perf_counter()
    tf, tg, rounds = [], [], []
    for _ in range(max(args.rounds, 1)):
        for _ in range(args.pairs):
            a = time.perf_counter()
            jax.block_until_ready(fwd(z0))
            b = time.perf_counter()
            jax.block_until_ready(grad(z0))
            c = time.perf_counter()
            tf.append(b - a)
            tg.append(c - b)
        last = slice(len(tf) - args.pairs, None)
        rounds.append(float(np.median(np.array(tg[last]) / np.array(tf[last]))))
    tf, tg = 1e3 * np.array(tf), 1e3 * np.array(tg)
    out = {
        "micromech": str(Path(mm.__file__).resolve().parent),
        "arith_forward": sum(a_fwd.values()),
        "arith_value_and_grad": sum(a_vg.values()),
        "forward_ms": float(np.median(tf)),
        "forward_ms_min": float(tf.min()),
        "grad_ms": float(np.median(tg)),
        "grad_ms_min": float(tg.min()),
        "ratio_paired": float(np.median(tg / tf)),
        "ratio_paired_rounds": rounds,
        "compile_forward_s": t1 - t0,
        "compile_grad_s": t2 - t1,
        "xla_options": extra,
        "value": value,
        "gradient": np.asarray(g).tolist(),
    }
    if args.residuals:
        out.update(_halves(misfit, z0, args.pairs))
    print(json.dumps(out))
    if args.by:
        total = sum(a_vg.values())
        for k, v in a_vg.most_common(args.top):
            print(f"{100 * v / total:6.2f} %  {k}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
