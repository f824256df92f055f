"""Where BatchedModel's forward adjoint stops paying: value and gradient of a 3-test
misfit (drained grouted triaxials at 100, 300, 800 kPa, 10 % strain, 100 Heun steps)
with respect to the first P parameters of PARAMS, both adjoints, over the forward run.

    python benchmarks/adjoint_crossover.py 8

Prints the compile-and-first-call time of each program and the median ratios of 9
interleaved calls (one process). Sets ``calibrate.model.FORWARD_ADJOINT_MAX``
(docs/performance-history.md, session 5).
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import micromech as mm  # noqa: E402
from calibrate.model import BatchedModel, TestSpec  # noqa: E402
from micromech import scenes  # noqa: E402

PARAMS = ("fad0_n", "xi", "eta_b_mm", "delta_b_mm", "beta", "k_n0", "k_t0", "k_p0")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("P", type=int, choices=range(1, len(PARAMS) + 1), help="parameters")
    ap.add_argument("--calls", type=int, default=9, help="timed calls of each program")
    args = ap.parse_args(argv)
    base = mm.material("fontainebleau", "intra-j-0.175")
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 10.0, steps=100), 0.5285)
        for p in (100.0, 300.0, 800.0)
    ]
    names = PARAMS[: args.P]
    pub = mm.to_public(base)
    theta = jnp.asarray([pub[n] for n in names])
    progs = {}
    for adjoint in ("forward", "reverse"):
        model = BatchedModel(specs, base, names, adjoint=adjoint)
        arrays = jax.device_put(model.arrays())

        def misfit(t, model=model, arrays=arrays):
            obs = model.observe(t, arrays)
            return sum(jnp.mean(o["q"] ** 2) + jnp.mean(o["eps_vol"] ** 2) for o in obs)

        progs["run"] = mm.jit(misfit)
        progs[adjoint] = mm.jit(jax.value_and_grad(misfit))
    for name, prog in progs.items():
        t0 = time.perf_counter()
        jax.block_until_ready(prog(theta))
        print(f"{name}: compile and first call {time.perf_counter() - t0:.1f} s", flush=True)
    times = {name: [] for name in progs}
    for _ in range(args.calls):
        for name, prog in progs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(prog(theta))
            times[name].append(time.perf_counter() - t0)
    run = float(np.median(times["run"]))
    ratios = {n: round(float(np.median(times[n])) / run, 2) for n in ("forward", "reverse")}
    print(f"P = {args.P}: forward run {1e3 * run:.2f} ms; gradient over it: {ratios}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
