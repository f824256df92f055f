"""Fingerprints of the results of common scenes, to tell whether a change of the
integrator or the model moves them (compare the output of two checkouts).

    python benchmarks/fingerprints.py [--coarse] [--reversal]

Prints one line per scene: its status, the first 12 hex digits of the SHA-1 of its q,
eps_v and G columns (float64, bit for bit) and its last q. ``--coarse`` adds the
drained and undrained triaxials of clean and grouted sand at 10, 20, 25 and 50 steps
(the benchmarks' coarse settings) and the grout twin's three tests
(calibrate.twin: 100, 300 and 800 kPa to 10.3 %, at its truth) at 100, 200 and 400
steps, on axisym-32 (a scene given its steps runs the cheapest rule here). ``--reversal``
also prints D14's table (docs/stability.md): a dense clean sand compressed to 5 %, then
driven back 2 % in n steps, and q at the end of the reversal for each n.

To compare with an earlier commit: ``git worktree add /tmp/old <rev>``, then run this
file with ``PYTHONPATH=/tmp/old`` from a directory outside the checkout (``python -m``
and a script run from the checkout's root import the working tree first).
"""

from __future__ import annotations

import argparse
import hashlib

import jax
import numpy as np

import micromech as mm
from micromech import scenes as S
from micromech.simulate import DEFAULT_AXISYM_RULE


def scenes(coarse: bool = False):
    clean = mm.material()
    grout = mm.material("fontainebleau", "intra-j-0.175")
    dense, grouted = 0.547, 0.5285
    stress = S.cyclic_triaxial(100.0, control="stress", q_amplitude_kpa=50.0, cycles=3, steps=400)
    runs = {
        "drained clean": (S.drained_triaxial(100.0, 20.0), clean, dense),
        "drained grouted": (S.drained_triaxial(100.0, 20.0), grout, grouted),
        "undrained clean": (S.undrained_triaxial(100.0, 20.0), clean, dense),
        "undrained grouted": (S.undrained_triaxial(100.0, 20.0), grout, grouted),
        "grouted strain cycles 3 x 120": (
            S.cyclic_triaxial(100.0, 0.5, cycles=3, steps=120),
            grout,
            grouted,
        ),
        "stress cycles 3 x 400": (stress, clean, dense),
    }
    for steps in (200, 400, 410):
        scene = S.cyclic_triaxial(100.0, 0.5, cycles=10, steps=steps)
        runs[f"strain cycles 10 x {steps}"] = (scene, clean, dense)
    if coarse:
        from calibrate import twin

        for steps in (10, 20, 25, 50):
            for kind, build in (
                ("drained", S.drained_triaxial),
                ("undrained", S.undrained_triaxial),
            ):
                scene = build(100.0, 20.0, steps=steps)
                runs[f"{kind} clean {steps} steps"] = (scene, clean, dense)
                runs[f"{kind} grouted {steps} steps"] = (scene, grout, grouted)
        truth = mm.with_public(grout, dict(twin.TRUTH))
        for steps in (100, 200, 400):
            for p0 in twin.P0_KPA:
                scene = S.drained_triaxial(p0, 10.3, steps=steps)
                runs[f"twin {p0:g} kPa {steps} steps"] = (scene, truth, twin.E0)
    return runs


def fingerprint(res) -> str:
    cols = np.concatenate([np.asarray(res[c], float) for c in ("q_kPa", "eps_vol_pct", "G_MPa")])
    return hashlib.sha1(cols.tobytes()).hexdigest()[:12]


def reversal(steps: int):
    """q at the end of D14's reversal of ``steps`` steps (status 0 expected)."""
    scene = S.mixed_path(
        100.0, [{"steps": 200, "eps_11_pct": 5.0}, {"steps": steps, "eps_11_pct": 3.0}]
    )
    res = mm.simulate(scene, mm.material(), 0.547, refine=0)
    return res.status, float(res["q_kPa"][-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coarse", action="store_true", help="also coarse triaxials and the twin")
    ap.add_argument("--reversal", action="store_true", help="also print D14's reversal table")
    args = ap.parse_args(argv)
    with jax.enable_x64(True):
        print(mm.__file__)
        for name, (scene, mat, e0) in scenes(args.coarse).items():
            # a scene given its steps on the cheapest rule (the grout twin's, as
            # calibrate runs it; simulate's default for grouted sand is finer)
            cheap = scene.axisymmetric and not scene.default_steps
            res = mm.simulate(scene, mat, e0, rule=DEFAULT_AXISYM_RULE if cheap else None, refine=0)
            q_end = float(res["q_kPa"][-1])
            print(
                f"{name:32s} status {res.status} sha1 {fingerprint(res)} q_end {q_end:.6f}",
                flush=True,
            )
        if args.reversal:
            for n in (5, 10, 20, 40, 100, 400, 2000):
                status, q = reversal(n)
                print(
                    f"reversal of 2 % in {n:5d} steps: status {status}, q at its end {q:.1f} kPa",
                    flush=True,
                )


if __name__ == "__main__":
    main()
