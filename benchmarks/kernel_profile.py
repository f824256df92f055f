"""Where a compiled program's time goes, kernel by kernel (XLA:CPU).

    python benchmarks/kernel_profile.py             # value_and_grad of the gradient misfit
    python benchmarks/kernel_profile.py --program forward --top 15
    python benchmarks/kernel_profile.py --static    # counts of both programs, no profile

Compiles the suite's 3-test gradient misfit (``benchmarks/run.py``, ``bench_gradients``:
drained grouted triaxials at 100, 300 and 800 kPa, 10 %, 100 Heun steps, five grout
parameters) as ``forward`` or as ``value_and_grad`` (BatchedModel's default adjoint)
with micromech's compile options plus ``xla_cpu_enable_xprof_traceme``, runs it under
``jax.profiler.trace`` and reads the trace back with ``jax.profiler.ProfileData``: every
kernel XLA:CPU executes is an event on its ``tf_XLAEigen`` threads. Prints the kernel
events per call, the thunks of each loop body of the optimised HLO (static), and the
kernels with the largest time beyond the per-kernel overhead (the 5th percentile of the
kernels' fastest executions), with their output shapes. The instrumentation costs about
a microsecond a kernel, so read the times as shares, not as the program's time. The
event count of the forward program is not reproducible (9 300 to 46 500 per call in
runs of the same program, session 12; some kernels appear fewer times than the loop
runs them, others as separate "end:" events); the static count is.
"""

from __future__ import annotations

import argparse
import collections
import glob
import re
import sys
import tempfile
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # a command: float64, as the suite

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import run as suite  # noqa: E402

from calibrate.model import BatchedModel, TestSpec  # noqa: E402
from micromech import _compile, scenes  # noqa: E402


def gradient_specs():
    """The gradient benchmark's tests (its full settings) and their material."""
    case = suite.CASES["drained-grouted"]
    specs = [
        TestSpec(f"tx{p:g}", scenes.drained_triaxial(p, 10.0, steps=100), case.e0)
        for p in suite.GRAD_P0
    ]
    return specs, case.material()


def misfit_and_start(adjoint: str = "forward"):
    specs, material = gradient_specs()
    model = BatchedModel(specs, material, suite.GRAD_NAMES, scheme="heun", adjoint=adjoint)
    return suite.gradient_misfit(model, jax.tree_util.tree_map(jnp.asarray, model.arrays()))


def kernel_events(fun, *args, calls: int = 10):
    """(compiled program, [(kernel name, ns)] of ``calls`` calls of ``fun(*args)``)."""
    options = {**_compile.CPU_OPTIONS, "xla_cpu_enable_xprof_traceme": True}
    compiled = _compile.compile_lowered(jax.jit(fun).lower(*args), options)
    for _ in range(5):
        jax.block_until_ready(compiled(*args))
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp):
            for _ in range(calls):
                jax.block_until_ready(compiled(*args))
        data = jax.profiler.ProfileData.from_file(
            glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True)[0]
        )
    events = [
        (ev.name, ev.duration_ns)
        for plane in data.planes
        for line in plane.lines
        if line.name.startswith("tf_XLAEigen")
        for ev in line.events
        if not ev.name.startswith(("ThunkExecutor", "while"))
    ]
    return compiled, events


_NOT_THUNKS = ("parameter(", "get-tuple-element(", "tuple(", "constant(", "bitcast(")


def loop_thunks(hlo: str) -> list[tuple[int, str, int]]:
    """The thunks of a compiled program by loop body, statically: ``(depth, computation,
    instructions)`` for the entry computation and every while body under it, counting
    the instructions that run as kernels or calls (not parameters, tuples, constants or
    bitcasts). Unlike the profiler's event counts, which vary between runs of the same
    program, it is the same in every run."""
    comps = {}
    for block in re.split(r"\n\n", hlo):
        lines = block.strip().split("\n")
        m = re.match(r"(ENTRY )?%?([\w.\-]+) ", lines[0])
        if m:
            comps[m.group(2)] = (bool(m.group(1)), lines[1:])
    bodies = {
        name: re.findall(r" while\(.*body=%?([\w.\-]+)", "\n".join(lines))
        for name, (_, lines) in comps.items()
    }
    out = []

    def walk(name, depth):
        lines = comps[name][1]
        n = sum(" = " in ln and not any(x in ln for x in _NOT_THUNKS) for ln in lines)
        out.append((depth, name, n))
        for body in bodies.get(name, []):
            walk(body, depth + 1)

    walk(next(name for name, (entry, _) in comps.items() if entry), 0)
    return out


#: HLO instructions that move or name data rather than compute (not counted as arithmetic)
_MOVES = {
    "parameter", "constant", "bitcast", "broadcast", "reshape", "slice", "get-tuple-element",
    "tuple", "transpose", "copy", "iota", "concatenate", "dynamic-slice",
    "dynamic-update-slice", "pad", "convert", "reduce",
}  # fmt: skip


def _elements(shape: str) -> int:
    total = 0
    for m in re.finditer(r"\w+\[([\d,]*)\]", shape):
        total += int(np.prod([int(x) for x in m.group(1).split(",") if x]))
    return max(total, 1)


def compiled_arithmetic(hlo: str) -> list[tuple[int, str, int, int]]:
    """The arithmetic of a compiled program by loop body, statically: ``(depth,
    computation, own, per_output)`` for the entry computation and every while body under
    it, summed over the instructions inside its fusions (reductions and data movement
    not counted):

    - ``own``: each instruction once per element of its own shape. Against the count of
      the jaxpr (benchmarks/gradient_cost.py) it shows what XLA recomputes in several
      fusions;
    - ``per_output``: each instruction once per element of its fusion's output, as the
      fusion's loop evaluates it, but with no hoisting of the loop-invariant ones
      (LLVM hoists a per-test scalar out of the inner loops), so an upper bound.
    """
    comps = {}
    for block in re.split(r"\n\n", hlo):
        lines = block.strip().split("\n")
        m = re.match(r"(ENTRY )?%?([\w.\-]+) ", lines[0])
        if m:
            comps[m.group(2)] = lines[1:]
    order = [(d, name) for d, name, _ in loop_thunks(hlo)]
    out = []
    for depth, name in order:
        own = per_output = 0
        for ln in comps[name]:
            m = re.search(r"%[\w.\-]+ = (\S+) fusion\(.*calls=%?([\w.\-]+)", ln)
            if not m:
                continue
            n_out = _elements(m.group(1))
            for fl in comps.get(m.group(2), []):
                op = re.search(r"= (\S+) ([\w\-]+)\(", fl)
                if op and op.group(2) not in _MOVES:
                    own += _elements(op.group(1))
                    per_output += n_out
        out.append((depth, name, own, per_output))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--program", choices=("value_and_grad", "forward"), default="value_and_grad")
    ap.add_argument("--calls", type=int, default=10, help="profiled calls")
    ap.add_argument("--top", type=int, default=25, help="kernels to list")
    ap.add_argument(
        "--static",
        action="store_true",
        help="only the static counts (thunks and arithmetic by loop body) of both programs, "
        "without running them",
    )
    args = ap.parse_args(argv)
    misfit, z0 = misfit_and_start()
    if args.static:
        for name, fun in (("forward", misfit), ("value_and_grad", jax.value_and_grad(misfit))):
            hlo = _compile.compile_lowered(jax.jit(fun).lower(z0)).as_text()
            print(
                f"{name}: thunks by loop body (depth: instructions) "
                + ", ".join(f"{d}: {n}" for d, _, n in loop_thunks(hlo))
                + "; element operations (depth: own shape / per output element) "
                + ", ".join(f"{d}: {o} / {p}" for d, _, o, p in compiled_arithmetic(hlo))
            )
        return 0
    fun = jax.value_and_grad(misfit) if args.program == "value_and_grad" else misfit
    compiled, events = kernel_events(fun, z0, calls=args.calls)
    total, count, fastest = collections.Counter(), collections.Counter(), {}
    for name, ns in events:
        total[name] += ns
        count[name] += 1
        fastest[name] = min(fastest.get(name, np.inf), ns)
    if not total:
        print("no kernel events in the trace (another XLA:CPU?)")
        return 1
    overhead = sorted(fastest.values())[len(fastest) // 20]
    hlo = compiled.as_text()

    def shape(name):
        m = re.search(r"\n\s*(?:ROOT )?%" + re.escape(name) + r" = (\S+)", hlo)
        return m.group(1) if m else "?"

    n = args.calls
    excess = {k: total[k] - count[k] * overhead for k in total}
    print(
        f"{args.program}: {sum(count.values()) / n:.0f} kernel events per call, "
        f"{hlo.count(' fusion(')} fusions; overhead {overhead:.0f} ns a kernel; "
        f"{sum(max(v, 0) for v in excess.values()) / 1e6 / n:.1f} ms beyond it per call"
    )
    print(
        "thunks by loop body (static; depth: instructions): "
        + ", ".join(f"{d}: {n}" for d, _, n in loop_thunks(hlo))
    )
    print(
        "element operations by loop body (static; depth: own shape / per output element): "
        + ", ".join(f"{d}: {o} / {p}" for d, _, o, p in compiled_arithmetic(hlo))
    )
    print("ms/call  runs/call  mean ns  kernel  shape")
    for k, v in sorted(excess.items(), key=lambda kv: -kv[1])[: args.top]:
        print(
            f"{v / 1e6 / n:7.3f}  {count[k] / n:9.1f}  {total[k] / count[k]:7.0f}  {k}  {shape(k)}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
