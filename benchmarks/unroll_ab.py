"""The step's two programs side by side: ``Config.unroll`` True (the default: the value
from the unrolled step, its derivatives from the looped one) against False (the looped
step for both), in one process, calls interleaved.

    python benchmarks/unroll_ab.py [--rounds 60]

Prints, for each program and setting, the compile time (trace, lowering and XLA
compile, seconds of the first call), the median and fastest warm call (ms) and the
median of the per-round ratios unrolled / looped:

- ``forward-default``: ``make_simulator`` of the default drained triaxial (the suite's
  ``forward-drained-default``);
- ``forward-3x-grouted`` and ``value_and_grad-3x-grouted``: the gradient benchmark's
  misfit (three drained grouted triaxials, 100 Heun steps, five grout parameters,
  ``benchmarks/run.py``, ``bench_gradients``) and its ``jax.value_and_grad``;
- ``batch-1024``: the suite's batch (``run.batch_inputs``).

The largest difference of the results between the two settings is printed too (the
same computation: round-off only).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import run as suite  # noqa: E402

import micromech as mm  # noqa: E402
from calibrate.model import BatchedModel, TestSpec  # noqa: E402
from micromech import batch, scenes  # noqa: E402


def _programs(unroll: bool) -> dict:
    """name -> (call, result of the first call, its seconds)."""
    out = {}

    def first(name, fn):
        t0 = time.perf_counter()
        res = jax.block_until_ready(fn())
        out[name] = (fn, res, time.perf_counter() - t0)

    settings = suite.MODES["full"]
    case = suite.CASES["drained-clean"]
    scene = case.scene(settings)
    mat = case.material()
    cfg = dataclasses.replace(mm.config_for(scene, mat), unroll=unroll)
    sim = mm.make_simulator(scene, cfg)
    first("forward-default", lambda: sim(mat, case.e0)["q"])

    grouted = suite.CASES["drained-grouted"]
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 10.0, steps=100), grouted.e0)
        for p in suite.GRAD_P0
    ]
    model = BatchedModel(specs, grouted.material(), suite.GRAD_NAMES, scheme="heun")
    arrays = jax.tree_util.tree_map(jnp.asarray, model.arrays())
    misfit, z0 = suite.gradient_misfit(model, arrays, unroll=unroll)
    fwd, vg = mm.jit(misfit), mm.jit(jax.value_and_grad(misfit))
    first("forward-3x-grouted", lambda: fwd(z0))
    first("value_and_grad-3x-grouted", lambda: vg(z0))

    b_scene, mats, e0s, b_cfg = suite.batch_inputs(1024, settings)
    b_cfg = dataclasses.replace(b_cfg, unroll=unroll)
    first("batch-1024", lambda: batch.simulate_batch(b_scene, mats, e0s, b_cfg)["q"])
    return out


def _max_rel_diff(a, b) -> float:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    worst = 0.0
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x, float), np.asarray(y, float)
        scale = float(np.max(np.abs(y))) or 1.0
        worst = max(worst, float(np.max(np.abs(x - y))) / scale)
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=60, help="interleaved rounds per program")
    args = ap.parse_args(argv)
    progs = {u: _programs(u) for u in (True, False)}
    print(
        "program | compile s unrolled / looped | ms median unrolled / looped | ms min | "
        "paired ratio unrolled/looped | max rel. difference"
    )
    for name in progs[True]:
        calls = {u: progs[u][name][0] for u in (True, False)}
        rounds = args.rounds if not name.startswith("batch") else max(4, args.rounds // 10)
        times = {True: [], False: []}
        for _ in range(rounds):
            for u in (True, False):
                t0 = time.perf_counter()
                jax.block_until_ready(calls[u]())
                times[u].append(1e3 * (time.perf_counter() - t0))
        t, f = np.array(times[True]), np.array(times[False])
        diff = _max_rel_diff(progs[True][name][1], progs[False][name][1])
        print(
            f"{name} | {progs[True][name][2]:.2f} / {progs[False][name][2]:.2f} | "
            f"{np.median(t):.3g} / {np.median(f):.3g} | {t.min():.3g} / {f.min():.3g} | "
            f"{np.median(t / f):.3f} | {diff:.1e}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
