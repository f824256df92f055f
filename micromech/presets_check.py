"""How the Fontainebleau constants that the paper does not give were chosen.

``python -m micromech.presets_check`` prints, for the preset sand (micromech/params.py):

* dense (I_D 0.9) and loose (I_D 0.1) clean sand in drained triaxial compression at
  p' = 100 kPa: bender-element G0, secant E50, peak friction angle and the axial strain at
  the peak, and the final volumetric strain;
* the paper's grouted tests (Intra-J C/W 0.175 and 0.23, I_D 0.95) against clean sand at
  0.1, 0.3 and 0.8 MPa: peak q, strain at peak, and the fitted envelopes (c, phi).

``--k-p0 6750,13500,27000`` repeats the table for other values of k_p0 (the constant of
the plastic sliding stiffness k_p = k_p0 (f_n*/(G_g l^2))^n of eq. 7, which decides
whether the bonds still stand at the peak);
docs/parameters.md shows and discusses the output.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from . import analysis as an
from . import scenes
from .params import SAND_PRESETS, material, void_ratio_from_density_index
from .simulate import DEFAULT_AXISYM_RULE, simulate

STEPS = 200
# the cheapest rule, grouted sand too (simulate's default for a grouted drained triaxial
# is finer, simulate.BONDED_DEFAULT_RULES): the tables the presets were chosen by
RULE = DEFAULT_AXISYM_RULE
AXIAL_STRAIN_PCT = 15.0
PRESSURES_KPA = (100.0, 300.0, 800.0)


def clean_row(sand, i_d: float, p_kpa: float = 100.0) -> dict:
    """Dense or loose clean sand in a drained triaxial: G0 (MPa), E50 (MPa), peak phi
    (deg), peak strain (%), final eps_v (%)."""
    mat = material(sand)
    res = simulate(
        scenes.drained_triaxial(p_kpa, AXIAL_STRAIN_PCT, steps=STEPS),
        mat,
        void_ratio_from_density_index(i_d),
        rule=RULE,
    )
    q, ea = res["q_kPa"], res["eps_axial_pct"]
    pk = an.peak_state(res)
    half = int(np.argmax(q >= 0.5 * pk["q_kPa"]))
    e50 = q[half] / ea[half] / 10.0  # kPa / % -> MPa
    return {
        "I_D": i_d,
        "e0": void_ratio_from_density_index(i_d),
        "G0_MPa": res["G_MPa"][0],
        "E50_MPa": e50,
        "phi_peak_deg": pk["phi_mob_deg"],
        "peak_strain_pct": pk["eps_axial_pct"],
        "eps_v_end_pct": res["eps_vol_pct"][-1],
    }


def grouted_table(sand) -> dict:
    """Peak q (kPa) and strain (%) of clean and grouted sand at 0.1-0.8 MPa, envelopes."""
    out = {}
    for name, i_d in (("clean", 0.9), ("intra-j-0.175", 0.95), ("intra-j-0.23", 0.95)):
        mat = material(sand, name)
        peaks = []
        for p in PRESSURES_KPA:
            res = simulate(
                scenes.drained_triaxial(p, AXIAL_STRAIN_PCT, steps=STEPS),
                mat,
                void_ratio_from_density_index(i_d),
                rule=RULE,
            )
            peaks.append(an.peak_state(res))
        out[name] = {"peaks": peaks, "envelope": an.envelope_of(peaks)}
    return out


def report(sand) -> str:
    lines = [
        f"sand: d50 {sand.d50} mm, k_n0 {sand.k_n0:g}, k_t0 {sand.k_t0:g}, "
        f"k_p0 {sand.k_p0:g} N/mm, n {sand.n_exp}, G_g {sand.g_grain:g} MPa; "
        f"{STEPS} steps to {AXIAL_STRAIN_PCT:g} % axial strain"
    ]
    lines.append("clean sand, drained triaxial at 100 kPa:")
    for i_d in (0.9, 0.1):
        r = clean_row(sand, i_d)
        lines.append(
            f"  I_D {r['I_D']:.1f} (e0 {r['e0']:.3f}): G0 {r['G0_MPa']:.0f} MPa, E50 "
            f"{r['E50_MPa']:.0f} MPa, peak phi {r['phi_peak_deg']:.1f} deg at "
            f"{r['peak_strain_pct']:.2f} %, eps_v at end {r['eps_v_end_pct']:+.2f} %"
        )
    lines.append(
        "peak q (kPa) at strain (%), sigma3' = "
        + ", ".join(f"{p:.0f}" for p in PRESSURES_KPA)
        + " kPa; envelope:"
    )
    table = grouted_table(sand)
    for name, row in table.items():
        cells = "  ".join(f"{pk['q_kPa']:6.0f} @{pk['eps_axial_pct']:5.2f}" for pk in row["peaks"])
        env = row["envelope"]
        lines.append(f"  {name:14s} {cells}   c {env.c_kpa:5.0f} kPa, phi {env.phi_deg:4.1f} deg")
    q = {n: [pk["q_kPa"] for pk in r["peaks"]] for n, r in table.items()}
    gain = ", ".join(
        f"{100 * (q['intra-j-0.23'][j] / q['intra-j-0.175'][j] - 1):+.1f}/"
        f"{100 * (q['intra-j-0.175'][j] / q['clean'][j] - 1):+.1f} %"
        for j in range(len(PRESSURES_KPA))
    )
    phis = [r["envelope"].phi_deg for r in table.values()]
    lines.append(
        f"  gain 0.23 over 0.175 / 0.175 over clean: {gain}; "
        f"phi spread {max(phis) - min(phis):.1f} deg"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m micromech.presets_check", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument(
        "--k-p0",
        default=None,
        help="comma-separated k_p0 values (N/mm) to compare; default: the preset",
    )
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)  # a command, like the CLI: float64 numbers
    base = SAND_PRESETS["fontainebleau"]
    values = [base.k_p0] if args.k_p0 is None else [float(v) for v in args.k_p0.split(",")]
    for v in values:
        if not (math.isfinite(v) and v > 0):
            raise SystemExit(f"--k-p0 value {v!r} is not allowed: it must be > 0")
        print(report(base._replace(k_p0=v)))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
