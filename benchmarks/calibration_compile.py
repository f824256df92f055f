"""The calibration program's compile, split: trace, lowering and XLA compile of
``jax.jit(jax.jacfwd(residuals))`` of the grout twin (``benchmarks/peers.py``,
``TwinProblem``: 3 tests, 5 parameters), as ``calibrate.objective.Objective.compile``
does it, with the size of the compiled HLO. One JSON line (``compile_cpu_s``: the
compile's CPU time, all threads, steadier than its wall time on a busy machine); run it
in fresh processes (alternating two checkouts with ``PYTHONPATH`` for an A/B).

    python benchmarks/calibration_compile.py [--steps 200] [--scheme heun|euler]
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402

from calibrate import objective  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--scheme", default="heun", choices=("heun", "euler"))
    args = ap.parse_args(argv)
    twin = peers.TwinProblem(steps=args.steps, points=100, scheme=args.scheme)
    with jax.enable_x64(True):
        problem = twin.problem()
        obj = problem.objective
        z0 = jnp.asarray(problem.z0, obj.model.dtype)
        # (the program Objective.compile compiles: its series padded)
        fn = jax.jit(
            jax.jacfwd(functools.partial(obj._residuals_padded, unroll=False), has_aux=True)
        )
        t0 = time.perf_counter()
        traced = fn.trace(z0, obj.arrays())
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        c2 = time.process_time()
        compiled = objective._compile(lowered, False)
        t3 = time.perf_counter()
        c3 = time.process_time()
    text = compiled.as_text()
    print(
        json.dumps(
            {
                "trace_s": t1 - t0,
                "lower_s": t2 - t1,
                "compile_s": t3 - t2,
                "compile_cpu_s": c3 - c2,
                "hlo_lines": text.count("\n"),
                "fusions": text.count(" fusion("),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
