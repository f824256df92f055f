"""Complex steps against jax.jacfwd: the table of docs/numerics.md section 3.

    python benchmarks/complex_step_check.py [--no-calibration]   # a few minutes

Computes the Jacobians of ``tests/test_complex_step.py`` (the contact law at its three
points, the grouted triaxials and the 3D cyclic test, the oedometer and the unconfined
test through ``mm.make_simulator``) by the tests' own functions, and the grout twin's
calibration Jacobian of ``benchmarks/derivative_alternatives.py`` (200 steps), and prints
one JSON line per row of the table: the largest difference between the two, relative to
the largest entry of its column (one output path, or the residuals, against one input;
for the law, as its test holds it: one output against all eleven inputs, whose columns
can be round-off alone, e.g. in tan phi_p at no shear force). A column whose largest
sensitivity theta dy/dtheta is below 1e-9 of its path's size (a controlled or constant
path: round-off in both, which the tests hold to 1e-12 of the path's size instead) is
left out of the largest and counted in ``round_off_columns``.
The law has no sensitivity scale: its outputs left out are those that are 0 in forward
mode (``zero_columns``; the complex step's largest entry there is ``zero_columns_max``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the tests

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT.parent / "tests"))
import test_complex_step as tcs  # noqa: E402


def _largest(columns) -> dict:
    """The largest relative difference over (name, a, c, sensitivity, size) columns."""
    worst, where, skipped, zeros, zero_max = 0.0, None, 0, 0, 0.0
    for name, a, c, sens, size in columns:
        top = float(np.max(np.abs(a)))
        if top == 0.0:
            zeros += 1
            zero_max = max(zero_max, float(np.max(np.abs(c))))
            continue
        if sens is not None and sens * top <= 1e-9 * size:
            skipped += 1
            continue
        d = float(np.max(np.abs(c - a))) / top
        if d > worst:
            worst, where = d, name
    return {
        "largest_difference": float(f"{worst:.2g}"),
        "in": where,
        "round_off_columns": skipped,
        "zero_columns": zeros,
        "zero_columns_max": zero_max,
    }


LAW_POINTS = {  # the points of test_contact_law_derivatives_match_forward_mode
    "sliding, bonds intact": ((0.002, 0.012, 0.016), 1e-4, 0.0),
    "bonds decaying": ((0.004, 0.012, 0.016), 3e-4, 3.0 * tcs.GROUT.delta_b),
    "no shear force, no slip": ((0.0, 0.012, 0.016), 0.0, 0.0),
}


def law() -> list[dict]:
    rows = []
    for what, point in LAW_POINTS.items():
        x = tcs._law_point(*point)
        _, cs = tcs._LAW_CS(x)
        ad = tcs._LAW_AD(x)
        # (each output against all inputs, as the test holds it)
        cols = [(k, np.asarray(ad[k]), np.asarray(cs[k]), None, 0.0) for k in ad]
        rows.append({"row": f"contact law, {what}", **_largest(cols)})
    return rows


def _path_columns(tag, theta, names, ad, cs, plain):
    for k in plain:
        size = float(np.max(np.abs(np.asarray(plain["eps_axial" if "eps" in k else k]))))
        for j, name in enumerate(names):
            a, c = np.asarray(ad[k])[..., j], np.asarray(cs[k])[..., j]
            yield f"{tag}/{k}/{name}", a, c, float(theta[j]), size


def simulations() -> list[dict]:
    rows = []
    for case in tcs.CASES:
        theta, ad, cs, plain, _, status = tcs.simulation_jacobians(case)
        cols = []
        for i, spec in enumerate(tcs.CASES[case][0]):
            assert int(status[i]) == 0, (case, spec.name)
            cols += _path_columns(spec.name, theta, tcs.NAMES, ad[i], cs[i], plain[i])
        rows.append({"row": case, **_largest(cols)})
    for case in tcs.SCENE_CASES:
        theta, ad, cs, plain, _, status = tcs.scene_jacobians(case)
        assert int(status) == 0, case
        cols = list(_path_columns(case, theta, tcs.SCENE_NAMES, ad, cs, plain))
        rows.append({"row": case, **_largest(cols)})
    return rows


def calibration() -> dict:
    import derivative_alternatives as da

    recs = da.calibration_programs()
    return {
        "row": "grout twin calibration Jacobian",
        "jacobian_difference": recs[-1]["jacobian_difference"],
        "jacobian_column_difference": recs[-1]["jacobian_column_difference"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-calibration", action="store_true")
    args = ap.parse_args(argv)
    for row in [*law(), *simulations()]:
        print(json.dumps(row), flush=True)
    if not args.no_calibration:
        print(json.dumps(calibration()), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
