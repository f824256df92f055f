"""Undrained triaxials whose pore water cavitates (``cavitation_kpa``): the error of the
default steps against 1600, and the end state against the drained test at
sigma'_r = p0 + U (docs/numerics.md section 2.4).

    python benchmarks/cavitation.py            # clean Fontainebleau, p0 100 kPa
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import micromech as mm
from micromech import scenes


def _on_grid(res, col, grid):
    return np.interp(grid, res["eps_axial_pct"], res[col])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--p0-kpa", type=float, default=100.0)
    ap.add_argument("--e0", type=float, nargs="+", default=[0.6, 0.8])
    ap.add_argument("--cavitation-kpa", type=float, nargs="+", default=[300.0, 1000.0])
    ap.add_argument("--reference-steps", type=int, default=1600)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    sand = mm.material()
    grid = np.linspace(0.0, 20.0, 401)
    print(
        "e0    U kPa  free u_min kPa  u_min kPa  cavitates at %  q_end kPa  drained q_end  "
        "e_end   drained e_end  err q (default steps)  err eps_v"
    )
    for e0 in args.e0:
        free = mm.simulate(scenes.undrained_triaxial(args.p0_kpa), sand, e0)
        for cav in args.cavitation_kpa:
            run = mm.simulate(scenes.undrained_triaxial(args.p0_kpa, cavitation_kpa=cav), sand, e0)
            ref = mm.simulate(
                scenes.undrained_triaxial(
                    args.p0_kpa, steps=args.reference_steps, cavitation_kpa=cav
                ),
                sand,
                e0,
            )
            drained = mm.simulate(scenes.drained_triaxial(args.p0_kpa + cav), sand, e0)
            q, q_ref = (_on_grid(r, "q_kPa", grid) for r in (run, ref))
            ev, ev_ref = (_on_grid(r, "eps_vol_pct", grid) for r in (run, ref))
            err_q = np.sqrt(np.mean((q - q_ref) ** 2)) / np.max(np.abs(q_ref))
            # (eps_v in % of strain, as the suite's error measure takes it)
            err_v = np.sqrt(np.mean((ev - ev_ref) ** 2)) / np.max(np.abs(ev_ref))
            at = np.flatnonzero(run["u_kPa"] <= -cav * (1 - 1e-6))
            where = f"{run['eps_axial_pct'][at[0]]:.3g}" if at.size else "-"
            print(
                f"{e0:<5} {cav:<6g} {free['u_kPa'].min():<15.6g} {run['u_kPa'].min():<10.6g} "
                f"{where:<15} {run['q_kPa'][-1]:<10.5g} {drained['q_kPa'][-1]:<14.5g} "
                f"{run['void_ratio'][-1]:<7.4f} {drained['void_ratio'][-1]:<15.4f} "
                f"{f'{100 * err_q:.3f} %':<22} {100 * err_v:.3f} %"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
