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

    python benchmarks/cli_program.py --cache [--rounds 2]

``--cache``: the command as it runs by default (the looped program, its compiled program
kept in a cache directory, ``micromech.program_cache``): each case twice in a fresh
cache, the first process compiling and keeping it (``cold``), the second loading it
(``kept``). Without ``--cache`` the A/B runs with ``--no-compile-cache``.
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
    ap.add_argument("--cache", action="store_true", help="cold and kept program (see above)")
    args = ap.parse_args(argv)
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        out = ["--out", str(Path(tmp) / "r.csv")]
        for name, flags in CASES.items():
            for r in range(args.rounds):
                if args.cache:
                    cache = ["--compile-cache", str(Path(tmp) / f"cache-{name}-{r}")]
                    for what in ("cold", "kept"):
                        line = _run(root, "0", [*flags.split(), *out, *cache])
                        print(json.dumps({"case": name, "program": what, **line}), flush=True)
                    continue
                for unroll in ("1", "0"):
                    line = _run(root, unroll, [*flags.split(), *out, "--no-compile-cache"])
                    program = "unrolled" if unroll == "1" else "looped"
                    print(json.dumps({"case": name, "program": program, **line}), flush=True)
    return 0


def _run(root: Path, unroll: str, flags: list[str]) -> dict:
    cmd = [sys.executable, "-c", PROGRAM, unroll, "simulate", *flags]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    s = time.perf_counter() - t0
    wall = re.search(r"wall ([\d.]+) s", done.stdout)
    return {
        "s": round(s, 2),
        "wall_s": float(wall.group(1)) if wall else None,
        "rc": done.returncode,
    }


if __name__ == "__main__":
    raise SystemExit(main())
