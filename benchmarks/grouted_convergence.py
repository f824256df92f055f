"""Convergence of a grouted triaxial with the orientation rule and the number of steps.

    python benchmarks/grouted_convergence.py                  # drained, about 2 min
    python benchmarks/grouted_convergence.py --scene undrained-grouted
    python benchmarks/grouted_convergence.py --variant no-correction

Runs the scene of ``benchmarks/run.py`` (triaxial compression to 20 % at 100 kPa of sand
grouted with Intra-J C/W 0.175) with each rule of ``--rules`` and each number of Heun
steps of ``--steps``, and reports the error measure of the suite (the largest of the RMS
errors of q and of eps_v or u over the path, relative to the peak q or to the range, and
of the peak q) against a reference extrapolated in the steps: ``2 P(2S) - P(S)`` with the
finest rule and the two largest step counts S, 2S (Richardson for a first-order error,
which is what the table shows). Also reported, per rule:

- ``time``: the error of each step count against that rule's own extrapolated limit
  (the time discretisation alone);
- ``rule``: the error of each rule's extrapolated limit against the finest rule's (the
  orientation rule alone);
- ``extrap``: the error of ``2 P(2n) - P(n)`` (a run of n and one of 2n steps combined)
  against the reference.

``--variant`` changes one numerical treatment of the integrator for a study (module
constants read at trace time; never the library's defaults): ``no-correction`` (no
end-of-step consistency correction), ``no-cap`` (the correction uncapped), ``taper-1pc``
(the bonded saturation fade over 1 % instead of 20 %). docs/numerics.md section 2.2 has
the numbers and what they say.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import run as suite  # noqa: E402

import micromech as mm  # noqa: E402
from micromech import integrator  # noqa: E402
from micromech.simulate import resolve_steps  # noqa: E402

VARIANTS = ("none", "no-correction", "no-cap", "taper-1pc")


def simulate(case, rule: str, steps: int, variant: str) -> tuple[dict, float]:
    """(path, warm ms of one call) of ``case`` with ``rule`` and ``steps`` Heun steps."""
    scene = case.scene(suite.Settings(mode="full"), steps)
    mat = case.material()
    cfg = mm.config_for(scene, mat, rule=rule, scheme="heun")
    if variant == "no-correction":
        cfg = dataclasses.replace(cfg, correct=False)
    scene = resolve_steps(scene, cfg)
    sim = mm.make_simulator(scene, cfg)
    jax.block_until_ready(sim(mat, case.e0))
    t0 = time.perf_counter()
    out = jax.block_until_ready(sim(mat, case.e0))
    return suite.path_of(out, case.drained), 1e3 * (time.perf_counter() - t0)


def pct(path: dict, ref: dict):
    e = suite.path_error(path, ref)["error"]
    return None if e is None else round(100.0 * e, 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="drained-grouted", choices=sorted(suite.CASES))
    ap.add_argument("--rules", default="axisym-32,axisym-64,axisym-128,axisym-256")
    ap.add_argument("--steps", default="100,200,400,800,1600,3200,6400")
    ap.add_argument("--p0", type=float, default=None, help="confining pressure (kPa)")
    ap.add_argument("--variant", default="none", choices=VARIANTS)
    args = ap.parse_args(argv)
    if args.variant == "no-cap":
        integrator.CORRECTION_CAP = 1e6
    elif args.variant == "taper-1pc":
        integrator.SATURATION_TAPER_BONDED = 0.01
    case = suite.CASES[args.scene]
    if args.p0 is not None:
        case = dataclasses.replace(case, p0_kpa=args.p0)
    rules = args.rules.split(",")
    steps = sorted(int(n) for n in args.steps.split(","))
    paths, ms = {}, {}
    for r in rules:
        for n in steps:
            paths[r, n], ms[r, n] = simulate(case, r, n, args.variant)
    limit = {r: suite.extrapolate(paths[r, steps[-2]], paths[r, steps[-1]]) for r in rules}
    ref = limit[rules[-1]]
    rows = []
    for r in rules:
        row = {
            "rule": r,
            "rule_error_pct": pct(limit[r], ref) if r != rules[-1] else 0.0,
            "steps": {},
        }
        for i, n in enumerate(steps):
            cell = {
                "ms": round(ms[r, n], 2),
                "status": paths[r, n]["status"],
                "error_pct": pct(paths[r, n], ref),
                "time_error_pct": pct(paths[r, n], limit[r]),
                "peak_q_kpa": round(1e3 * float(np.max(paths[r, n]["q"])), 2),
            }
            if i + 1 < len(steps) and steps[i + 1] == 2 * n:
                cell["extrap_error_pct"] = pct(suite.extrapolate(paths[r, n], paths[r, 2 * n]), ref)
            row["steps"][n] = cell
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(
        f"\n{args.scene} at {case.p0_kpa:g} kPa, variant {args.variant}; error % against "
        f"2 P({steps[-1]}) - P({steps[-2]}) of {rules[-1]}"
    )
    print("| rule | rule error % | " + " | ".join(f"{n}" for n in steps) + " |")
    print("|---|---|" + "---|" * len(steps))
    for row in rows:
        cells = []
        for n in steps:
            c = row["steps"][n]
            x = f" / {c['extrap_error_pct']}" if "extrap_error_pct" in c else ""
            cells.append(f"{c['error_pct']}{x} ({c['time_error_pct']})")
        print(f"| {row['rule']} | {row['rule_error_pct']} | " + " | ".join(cells) + " |")
    print("cells: error of n steps / error of 2 P(2n) - P(n) (time error alone)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
