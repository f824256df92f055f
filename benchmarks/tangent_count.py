"""What a tangent costs: the gradient benchmark's misfit (``run.py``, ``grad-reverse-3x5``:
three drained grouted triaxials, five grout parameters, 100 Heun steps) differentiated in
forward mode with 1, 2, 3 and 5 tangents, against its forward, in one process.

    python benchmarks/tangent_count.py [--repeats 30] [--devices 2]

The jvps use JAX's own rules (``BatchedModel(adjoint="reverse")``): the default
``'forward'`` adjoint computes all five tangents whatever the jvp asks for. Each
program is a jvp of the step's looped program (what derivatives take), vmapped over its
tangents. ``--devices N`` (N > 1) makes N CPU host devices and adds the five tangents
split across them (``shard_map``: each device computes the primal and its share).
Ratios are paired with the unrolled forward (the forward the suite times); the looped
forward is listed too. One JSON line per program.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--devices", type=int, default=1, help="CPU host devices (set at start-up)")
    args = ap.parse_args(argv)
    if args.devices > 1:
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "")
            + f" --xla_force_host_platform_device_count={args.devices}"
        )
    import jax

    jax.config.update("jax_enable_x64", True)  # a script, not the library
    import jax.numpy as jnp
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import run as suite

    from calibrate.model import BatchedModel, TestSpec
    from micromech import _compile, scenes

    case = suite.CASES["drained-grouted"]
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 10.0, steps=100), case.e0)
        for p in suite.GRAD_P0
    ]
    model = BatchedModel(specs, case.material(), suite.GRAD_NAMES, scheme="heun", adjoint="reverse")
    arrays = jax.tree_util.tree_map(jnp.asarray, model.arrays())
    misfit, z0 = suite.gradient_misfit(model, arrays)
    looped, _ = suite.gradient_misfit(model, arrays, unroll=False)
    P = z0.shape[0]

    def jvps(vs):
        def f(z):
            return jax.vmap(lambda v: jax.jvp(looped, (z,), (v,)), out_axes=(None, 0))(vs)

        return f

    funs = {"forward": misfit, "forward-looped": looped}
    funs.update({f"jvp-{k}": jvps(jnp.eye(k, P)) for k in (1, 2, 3, P)})
    n_dev = len(jax.devices())
    if n_dev > 1:
        from jax.sharding import Mesh
        from jax.sharding import PartitionSpec as Spec

        mesh = Mesh(np.array(jax.devices()), ("t",))
        padded = jnp.eye(-(-P // n_dev) * n_dev, P)  # zero tangents fill the last share

        def share(z, vs):
            value, dv = jvps(vs)(z)
            return value[None], dv

        sharded = jax.shard_map(
            share,
            mesh=mesh,
            in_specs=(Spec(), Spec("t")),
            out_specs=(Spec("t"), Spec("t")),
            check_vma=False,
        )
        funs[f"jvp-{P}-sharded-{n_dev}"] = lambda z: (lambda o: (o[0][0], o[1][:P]))(
            sharded(z, padded)
        )
    compiled = {}
    for k, f in funs.items():
        t0 = time.perf_counter()
        compiled[k] = _compile.compile_lowered(jax.jit(f).lower(z0), _compile.CPU_OPTIONS)
        compiled[k].compile_s = time.perf_counter() - t0
        for _ in range(3):
            jax.block_until_ready(compiled[k](z0))
    grad = np.asarray(compiled[f"jvp-{P}"](z0)[1])
    walls = {k: [] for k in compiled}
    ratios = {k: [] for k in compiled}
    for _ in range(args.repeats):
        for k, fn in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(z0))
            walls[k].append(time.perf_counter() - t0)
            ratios[k].append(walls[k][-1] / walls["forward"][-1])
    for k, fn in compiled.items():
        rec = {
            "name": f"tangents-{k}",
            "ms": 1e3 * statistics.median(walls[k]),
            "ms_min": 1e3 * min(walls[k]),
            "ratio_paired": statistics.median(ratios[k]),
            "compile_s": fn.compile_s,
        }
        if k.startswith(f"jvp-{P}-sharded"):
            g = np.asarray(fn(z0)[1])
            rec["gradient_difference"] = float(np.max(np.abs(g - grad)) / np.max(np.abs(grad)))
        print(json.dumps(rec), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
