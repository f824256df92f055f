"""``micromech simulate`` with the step's looped or unrolled program, fresh processes.

    python benchmarks/cli_program.py [--rounds 2]

The command runs one simulation per process, so its time is the compile plus one run.
The step has two programs of the same computation (``integrator.step``): the unrolled one
runs 20-27 % faster warm (``unroll_ab.py``), the looped one compiles faster.
``micromech simulate`` takes the looped one (``micromech.cli.UNROLL``). This A/B runs
the README's commands in fresh processes, alternating the two programs (by setting
``micromech.cli.UNROLL`` before ``main``), and prints one JSON line per process: the
whole process's wall time (``s``, interpreter start and imports included) and the
command's own ``wall`` for the simulation.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = {
    "drained-clean": "--scene drained-triaxial --e0 0.57 --p0-kpa 100 --axial-strain-pct 20",
    "drained-grouted": (
        "--scene drained-triaxial --grout intra-j-0.175 --e0 0.57 --p0-kpa 100 "
        "--axial-strain-pct 20"
    ),
    "cyclic": "--scene cyclic-triaxial --e0 0.547 --p0-kpa 100 --q-amplitude-kpa 50 --cycles 3",
    "oedometer": "--scene oedometer --e0 0.6 --p0-kpa 10 --stress-end-kpa 400 --unload-to-kpa 50",
}

PROGRAM = (
    "import sys; import micromech.cli as c; c.UNROLL = sys.argv[1] == '1'; "
    "raise SystemExit(c.main(sys.argv[2:]))"
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        for name, flags in CASES.items():
            for _ in range(args.rounds):
                for unroll in ("1", "0"):
                    cmd = [sys.executable, "-c", PROGRAM, unroll, "simulate", *flags.split()]
                    cmd += ["--out", str(Path(tmp) / "r.csv")]
                    t0 = time.perf_counter()
                    done = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
                    s = time.perf_counter() - t0
                    wall = re.search(r"wall ([\d.]+) s", done.stdout)
                    line = {
                        "case": name,
                        "program": "unrolled" if unroll == "1" else "looped",
                        "s": round(s, 2),
                        "wall_s": float(wall.group(1)) if wall else None,
                        "rc": done.returncode,
                    }
                    print(json.dumps(line), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
