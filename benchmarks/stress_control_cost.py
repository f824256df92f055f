"""What the checks of stress-controlled programmes cost (D9, D12, D13 of
docs/stability.md): first call and warm call of three programmes that carry them.

    python benchmarks/stress_control_cost.py [--repeats 15]

Prints one JSON line per programme: ``first_s`` (the first call, compile included),
``warm_ms`` (median of the warm calls) and ``status`` (the run's last status):

- ``mixed3d-24x96``: seed 29's fuzz case 145 with sigma_33 raised to 500 kPa instead
  of 620 (a grouted 3D mixed path that holds a shear stress; it completes), on
  simulate's rule;
- ``stress-cycles-axisym``: stress cycles of q = +-60 kPa, dense clean sand, axisym-32;
- ``oedometer``: the default oedometer to 800 kPa.

A check's cost is the difference between two checkouts (run this at each, one after
the other, more than once: the numbers are one process's). float64.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

import micromech as mm
from micromech import fuzzing
from micromech import scenes as S


def programmes():
    grout = fuzzing.build_material(fuzzing.sample_cases(146, 29)[145])  # (seed 29's case 145)
    mixed = S.mixed_path(
        366.1651,
        [
            {"steps": 80, "eps_11_pct": 0.728914, "eps_12_pct": 1.029474},
            {"steps": 80, "eps_11_pct": -0.144186, "sigma_33_kpa": 500.0},
        ],
    )
    cycles = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=60.0, cycles=2, steps=400)
    return {
        "mixed3d-24x96": (mixed, grout, 0.713434),
        "stress-cycles-axisym": (cycles, mm.material(), 0.547),
        "oedometer": (S.oedometer(100.0, 800.0), mm.material(), 0.547),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args(argv)
    with jax.enable_x64(True):
        for name, (scene, mat, e0) in programmes().items():
            t = time.perf_counter()
            f = mm.make_simulator(scene, mm.config_for(scene, mat))
            out = jax.block_until_ready(f(mat, e0))
            first = time.perf_counter() - t
            warm = []
            for _ in range(args.repeats):
                t = time.perf_counter()
                jax.block_until_ready(f(mat, e0))
                warm.append(time.perf_counter() - t)
            line = {
                "name": name,
                "first_s": round(first, 3),
                "warm_ms": round(1e3 * float(np.median(warm)), 3),
                "status": int(np.asarray(out["status"])[-1]),
            }
            print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
