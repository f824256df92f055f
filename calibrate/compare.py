"""Measure the optimisers against each other on one calibration problem.

``python -m calibrate.compare CONFIG.toml`` compiles the problem once and runs
Levenberg-Marquardt, L-BFGS and Adam from the configuration's start, each with its own
iteration budget, and prints a table: iterations, model evaluations, wall time (compile
excluded, it is shared), final loss, and the time at which each first came within 1 % of
the best loss any of them reached. This is the measurement behind the default optimiser
(docs/calibration.md).
"""

from __future__ import annotations

import argparse
import time

import jax

from . import _checks
from .cli import build_problem
from .config import load_config
from .objective import _COMPILED
from .optimise import OptimiseOptions, optimise

__all__ = ["BUDGET", "compare", "compile_cost"]

BUDGET = {"lm": 25, "lbfgs": 80, "adam": 300}


def compare(config_path, budget: dict | None = None, *, learning_rate: float = 0.05) -> dict:
    """Run each optimiser on the configuration; return the compile time and one row each.

    ``budget`` maps optimisers (lm, lbfgs, adam) to iteration counts (>= 1), replacing
    those of :data:`BUDGET`; checked, with ``learning_rate``, before the compile."""
    if budget is not None and not isinstance(budget, dict):
        raise TypeError(
            f"budget must be a dict optimiser -> iterations, got a {type(budget).__name__}"
        )
    budget = {**BUDGET, **(budget or {})}
    for method, iters in budget.items():
        try:
            OptimiseOptions(method, iters, learning_rate=learning_rate)
        except ValueError as exc:
            raise ValueError(f"budget {method!r}: {exc}") from None
    cfg = load_config(config_path)
    with jax.enable_x64(True):
        problem = build_problem(cfg)
        obj = problem.objective
        compile_s = obj.compile(problem.z0)
        rows = []
        for method, iters in budget.items():
            before = obj.evaluations
            t0 = time.perf_counter()
            c0 = time.process_time()
            res = optimise(
                obj,
                problem.z0,
                OptimiseOptions(method, iters, learning_rate=learning_rate),
                progress=None,
            )
            rows.append(
                {
                    "method": method,
                    "max_iter": iters,
                    "iterations": res.iterations,
                    "evaluations": obj.evaluations - before,
                    "wall_s": time.perf_counter() - t0,
                    "cpu_s": time.process_time() - c0,
                    "loss": res.loss,
                    "converged": res.converged,
                    "message": res.message,
                    "history": res.history,
                    "values": dict(
                        zip(
                            cfg.fit,
                            [float(v) for v in problem.transform.to_theta(res.best.z)],
                            strict=True,
                        )
                    ),
                }
            )
    best = min(r["loss"] for r in rows)
    for r in rows:
        hit = [h["time_s"] for h in r["history"] if h["loss"] <= 1.01 * best]
        r["time_to_1pct_s"] = hit[0] if hit else None
    return {"compile_s": compile_s, "rows": rows, "best_loss": best}


def compile_cost(config_path, repeats: int = 3) -> list[dict]:
    """Compile time (wall, CPU) and time per evaluation, fast_compile on and off.

    ``repeats``: evaluations timed (>= 1)."""
    repeats = _checks.whole("repeats", repeats, 1)
    rows = []
    for fast in (True, False):
        cfg = load_config(config_path)
        cfg.options["fast_compile"] = fast
        with jax.enable_x64(True):
            problem = build_problem(cfg)
            obj = problem.objective
            _COMPILED.pop(obj.static_key(), None)  # measure a real compile
            obj.compile(problem.z0)
            obj.evaluate(problem.z0)
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(repeats):
                obj.evaluate(problem.z0, rerun=True)
            rows.append(
                {
                    "fast_compile": fast,
                    "compile_s": obj.compile_s,
                    "compile_cpu_s": obj.compile_cpu_s,
                    "evaluation_s": (time.perf_counter() - t0) / repeats,
                    "evaluation_cpu_s": (time.process_time() - c0) / repeats,
                }
            )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m calibrate.compare", description=__doc__)
    parser.add_argument("config", help="calibration TOML")
    for m in BUDGET:
        parser.add_argument(f"--{m}-iter", type=int, default=BUDGET[m])
    parser.add_argument(
        "--compile",
        action="store_true",
        help="measure the compile cost with fast_compile on and off instead",
    )
    args = parser.parse_args(argv)
    if args.compile:
        try:
            rows = compile_cost(args.config)
        except ValueError as exc:  # (a bad configuration: no traceback)
            parser.error(str(exc))
        print(
            "| fast_compile | compile wall (s) | compile CPU (s) | evaluation wall (s) | "
            "evaluation CPU (s) |"
        )
        print("|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['fast_compile']} | {r['compile_s']:.1f} | {r['compile_cpu_s']:.1f} | "
                f"{r['evaluation_s']:.3f} | {r['evaluation_cpu_s']:.3f} |"
            )
        return 0
    budget = {m: getattr(args, f"{m}_iter") for m in BUDGET}
    try:
        out = compare(args.config, budget)
    except ValueError as exc:  # (a bad --lm-iter or configuration: no traceback)
        parser.error(str(exc))
    print(f"compile {out['compile_s']:.1f} s (shared); best loss {out['best_loss']:.6g}")
    print(
        "| optimiser | iterations | evaluations | wall (s) | CPU (s) | final loss | "
        "within 1 % of best after (s) | message |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in out["rows"]:
        t = r["time_to_1pct_s"]
        print(
            f"| {r['method']} | {r['iterations']} | {r['evaluations']} | {r['wall_s']:.1f} | "
            f"{r['cpu_s']:.1f} | {r['loss']:.6g} | {'never' if t is None else f'{t:.1f}'} | "
            f"{r['message']} |"
        )
    for r in out["rows"]:
        print(r["method"], {k: f"{v:.4g}" for k, v in r["values"].items()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
