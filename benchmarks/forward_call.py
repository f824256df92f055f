"""One warm call of the simulator's function, as the suite's ``forward-drained-default``
makes it (``make_simulator`` of the default drained triaxial, clean Fontainebleau, e0
0.6, float64, called directly: its host-side checks included). One JSON line, the best
and the median of ``--repeat`` rounds of ``--number`` calls (ms per call). For an A/B of
two checkouts, alternate fresh processes with ``PYTHONPATH`` and one thread:

    for i in 1 2 3; do PJRT_NPROC=1 PYTHONPATH=/old python benchmarks/forward_call.py;
    PJRT_NPROC=1 PYTHONPATH=. python benchmarks/forward_call.py; done
"""

from __future__ import annotations

import argparse
import json
import timeit

import jax


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--number", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    with jax.enable_x64(True):
        import micromech as mm
        from micromech import scenes

        scene = scenes.drained_triaxial()
        mat = mm.material()
        sim = mm.make_simulator(scene, mm.config_for(scene, mat))
        jax.block_until_ready(sim(mat, 0.6))
        rounds = timeit.repeat(
            lambda: jax.block_until_ready(sim(mat, 0.6)), number=args.number, repeat=args.repeat
        )
    per = sorted(r / args.number * 1e3 for r in rounds)
    print(json.dumps({"ms": per[0], "median_ms": per[len(per) // 2], "calls": args.number}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
