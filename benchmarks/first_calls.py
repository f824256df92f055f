"""The first call of every scene, compile included, each in a fresh process (issue 5).

    python benchmarks/first_calls.py                    # every scene, default rules
    python benchmarks/first_calls.py --scenes isotropic --rules bazant-oh-74,gauss-6x12

``run.py``'s ``first-call`` benchmark times the default drained triaxial only. The
compile depends on the scene through its configuration: a 3D rule, the symmetries a
programme has (``Config.symmetric``: the homogenised sums are averaged over their group,
48 maps for an isotropic start on bazant-oh-74) and the orientations they leave. Each
line is one fresh process: ``mm.simulate`` of the scene built with its defaults, clean
dense sand (I_D 0.9; the unconfined test grouted), float64, ``rule`` as given or the
scene's default. Prints one JSON line per case: the wall time of the call (``ms``, the
process start and imports not included), the rule, the maps averaged over and the
integrated orientations.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CASE = r"""
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import micromech as mm
from micromech import scenes as S
name, rule = sys.argv[1], (sys.argv[2] or None)
mat = mm.material("fontainebleau", "intra-j-0.175") if name == "unconfined" else mm.material()
e0 = mm.void_ratio_from_density_index(0.95 if name == "unconfined" else 0.9)
scene = S.SCENES[name]()
cfg = mm.config_for(scene, mat, rule=rule)
t = time.perf_counter()
res = mm.simulate(scene, mat, e0, rule=rule)
ms = 1e3 * (time.perf_counter() - t)
print(json.dumps({"name": f"first-call-{name}", "rule": res.settings["rule"], "ms": round(ms, 1),
                  "averaged_over": list(cfg.averaged_over),
                  "orientations": int(len(cfg.orientations.weights)), "status": res.status}))
"""


def main(argv=None) -> int:
    from micromech import scenes

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default=",".join(scenes.SCENES), help="comma-separated")
    ap.add_argument(
        "--rules", default="", help="comma-separated rules for every scene (default: its own)"
    )
    args = ap.parse_args(argv)
    rules = [r for r in args.rules.split(",") if r] or [""]
    for name in (s for s in args.scenes.split(",") if s):
        for rule in rules:
            proc = subprocess.run(
                [sys.executable, "-c", CASE, name, rule], capture_output=True, text=True
            )
            if proc.returncode:
                err = proc.stderr.strip().splitlines()[-1:] or ["failed"]
                print(json.dumps({"name": f"first-call-{name}", "rule": rule, "error": err[0]}))
            else:
                print(proc.stdout.strip().splitlines()[-1], flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
