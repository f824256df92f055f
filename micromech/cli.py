"""The ``micromech`` command line: simulate element tests, list what exists, and hand
over to the paper reproduction and the calibration.

Units at this boundary are the user's: stresses in kPa, strains in percent, compression
positive; every parameter carries its unit in its name (``micromech info`` lists them).

Exit codes: 0 success; 2 bad input (a message ``micromech: error: ...`` names the flag,
or the file and its field, and what is allowed, no traceback); 3 the simulation stopped
early (the rows computed so far are written, the reason is printed); 130 a command
interrupted by Ctrl-C (a calibration's best result so far is on disk; ``--resume``
continues from it), 143 by SIGTERM, handled as Ctrl-C (main's :func:`_taking_interrupts`).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import inspect
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time

import jax
import numpy as np

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_STOPPED = 3
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), after the best result so far was written

# Grout flags: public name -> CLI flag. Without a grout preset, fad0_n is required and the
# others default to the values of the preset below.
GROUT_FLAGS = {
    "fad0_n": "--fad0-n",
    "xi": "--xi",
    "eta_b_mm": "--eta-b-mm",
    "delta_b_mm": "--delta-b-mm",
    "beta": "--beta",
}
GROUT_FLAG_DEFAULTS = "intra-j-0.175"

# Scene flags: builder keyword -> CLI flag. A flag is accepted for a scene whose builder
# in micromech.scenes takes the keyword, and the builder's messages are reported with the
# flag in place of the keyword (naming_flags).
SCENE_FLAGS = {
    "p0_kpa": "--p0-kpa",
    "axial_strain_pct": "--axial-strain-pct",
    "stress_end_kpa": "--stress-end-kpa",
    "unload_to_kpa": "--unload-to-kpa",
    "shear_strain_pct": "--shear-strain-pct",
    "cycles": "--cycles",
    "amplitude_pct": "--amplitude-pct",
    "q_amplitude_kpa": "--q-amplitude-kpa",
    "cavitation_kpa": "--cavitation-kpa",
    "k0": "--k0",
}

# Public parameter -> (unit, meaning), for `micromech info`.
PARAM_INFO = {
    "d50_mm": ("mm", "mean grain size, the branch length l (eq. 3)"),
    "k_n0": ("N/mm", "normal contact stiffness constant (eq. 3)"),
    "k_t0": ("N/mm", "tangential contact stiffness constant (eq. 3)"),
    "k_p0": ("N/mm", "plastic sliding stiffness constant, k_p = k_p0 (f_n*/(G_g l^2))^n (eq. 7)"),
    "n_exp": ("-", "stiffness exponent n (eq. 3)"),
    "g_grain_mpa": ("MPa", "grain modulus normalising the contact force (eq. 3)"),
    "e_ref": ("-", "critical void ratio at p_ref (eq. 8)"),
    "p_ref_kpa": ("kPa", "reference mean stress of the critical state line (eq. 8)"),
    "lambda_csl": ("-", "slope of the critical state line in e - ln p' (eq. 8)"),
    "phi_mu_deg": ("deg", "inter-particle friction angle (eq. 9)"),
    "phi_0_deg": ("deg", "dilatancy angle (eq. 4)"),
    "m": ("-", "interlocking exponent (eq. 9)"),
    "fad0_n": ("N", "initial adhesive force of a grout bond (eq. 16); 0 is clean sand"),
    "xi": ("-", "weight of the adhesion in the stiffness force (eq. 15)"),
    "eta_b_mm": ("mm", "bond damage decay length (eq. 16)"),
    "delta_b_mm": ("mm", "bond damage onset displacement (eq. 16)"),
    "beta": ("-", "weight of contact opening in the damage measure (eq. 17)"),
}

MIXED = "mixed"


class UsageError(ValueError):
    """Bad command-line input; main() prints it without a traceback."""


class DefaultStepsOverLimit(UsageError):
    """A scene whose default steps (``steps``) are more than the limit of steps."""

    def __init__(self, scene: str, steps: int):
        from .scenes import MAX_STEPS

        self.steps = steps
        super().__init__(
            f"{scene}'s default steps for this programme, {steps}, are more than "
            f"{MAX_STEPS}; give fewer with --steps"
        )


@contextlib.contextmanager
def naming_flags(flags: dict[str, str]):
    """Report a ValueError of the library raised inside as a UsageError that names the
    flags the user typed where the library's message names its keywords (``flags``:
    keyword -> flag): ``amplitude_pct=0.0 is not allowed; ...`` becomes
    ``--amplitude-pct=0.0 is not allowed; ...``. The library's own messages name the
    keywords, as its Python callers write them."""
    try:
        yield
    except ValueError as exc:
        keyword = re.compile(r"\b(" + "|".join(map(re.escape, flags)) + r")=")
        raise UsageError(keyword.sub(lambda m: f"{flags[m[1]]}=", str(exc))) from None


@contextlib.contextmanager
def of_flag(flag: str):
    """Report a ValueError raised inside as an error of ``flag``, named first as the grout
    flags' are: ``--rule: unknown orientation rule 'foo'; allowed: ...``."""
    try:
        yield
    except ValueError as exc:
        raise UsageError(f"{flag}: {exc}") from None


def in_path_file(path: str | None):
    """Report a ValueError raised inside about a mixed path's start (its ``sigma0_kpa``)
    as an error of the ``--path`` file, as :func:`read_path_file` reports the file's
    other errors: ``--path 'path.toml': sigma0_kpa's normal stress -100 ...``. Without
    a path file (``path`` None) the message is the library's."""
    return contextlib.nullcontext() if path is None else of_flag(f"--path {path!r}")


# --------------------------------------------------------------------------- parsing


class _StoreOnce(argparse._StoreAction):
    """argparse's ``store``, refusing an option given twice: argparse kept the last, so
    ``--steps 100 --steps 200`` ran 200 steps without a word (an option meant to repeat,
    ``--set``, appends)."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_given_once", {})
        if self.dest in given:
            flag = "/".join(self.option_strings) or self.metavar or self.dest
            parser.error(f"{flag} given twice: {given[self.dest]!r} and {values!r}; give it once")
        given[self.dest] = values
        super().__call__(parser, namespace, values, option_string)


class _Parser(argparse.ArgumentParser):
    """The command line's parser and its subcommands' (``add_subparsers`` makes them of
    this class): a usage error is one line ``micromech: error: ...``, exit 2, as the
    commands' own errors are (argparse printed its usage and ``micromech simulate:
    error: ...``); and an option given twice is refused (:class:`_StoreOnce`)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.register("action", None, _StoreOnce)
        self.register("action", "store", _StoreOnce)

    def parse_known_args(self, args=None, namespace=None):
        parsed, extras = super().parse_known_args(args, namespace)
        parsed.__dict__.pop("_given_once", None)
        return parsed, extras

    def parse_args(self, args=None, namespace=None):
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:  # (named with the subcommand's help, where argparse named the top's)
            command = getattr(parsed, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self._refuse(f"unrecognized arguments: {' '.join(extras)}", prog)
        return parsed

    def error(self, message):
        self._refuse(message, self.prog)

    @staticmethod
    def _refuse(message: str, prog: str):
        print(f"micromech: error: {message} ('{prog} --help' lists the options)", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _finite_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; it must be finite")
    return v


def _int_at_least(lo: int):
    """argparse type: an integer >= ``lo``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{v} is not allowed; it must be >= {lo}")
        return v

    return parse


_positive_int = _int_at_least(1)
_nonneg_int = _int_at_least(0)


def _scene_names() -> list[str]:
    from .scenes import SCENES

    return [*SCENES, MIXED]


def _add_simulate(sub) -> None:
    from .params import GROUT_PRESETS, SAND_PRESETS

    p = sub.add_parser(
        "simulate",
        help="run one element test and write its CSV",
        description="Run one element test (stresses kPa, strains %, compression positive) "
        "and write one CSV row per output step. Material parameters are layered: the "
        "--material and --grout presets, then --params FILE, then the individual grout "
        "flags, then --set.",
    )
    p.add_argument(
        "--scene",
        required=True,
        choices=_scene_names(),
        help="the loading programme ('micromech info' lists them; simple-shear is at "
        "constant volume: eps_11, eps_22 and eps_33 held, so the normal stresses move)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE.csv",
        help="output CSV (its directory must exist and be writable; a name ending in "
        ".png, .pdf, .svg or .json is refused: the figure is --plot's)",
    )
    p.add_argument(
        "--plot",
        metavar="FILE.png",
        help="also draw the test in one figure, written beside the CSV: .png, .pdf or "
        ".svg, by the name's ending (its directory must exist; not the --out file). "
        "Shearing tests: q (tau for simple shear) against strain, volumetric strain "
        "(drained) or excess pore pressure (undrained), the stress path q-p', G against "
        "log strain and, grouted, the bond ratio; isotropic and oedometer: void ratio "
        "against log stress and axial strain against stress. A run stopped early "
        "(exit code 3) is drawn to where it stopped",
    )
    p.add_argument(
        "--path",
        metavar="PATH.toml",
        help="--scene mixed only: TOML file with sigma0_kpa (one number or 6 "
        "Voigt components 11,22,33,23,13,12) and [[segments]] tables with steps "
        "and sigma_IJ_kpa or eps_IJ_pct targets",
    )
    state = p.add_mutually_exclusive_group(required=True)
    state.add_argument(
        "--e0", type=_finite_float, help="initial void ratio (-), within [0.16, 1.66)"
    )
    state.add_argument(
        "--density-index",
        type=_finite_float,
        metavar="ID",
        help="initial density index I_D in [0, 1], converted with the NE34 "
        "index void ratios e_min 0.51, e_max 0.88",
    )
    p.add_argument(
        "--material",
        metavar="NAME",
        help=f"sand preset: {', '.join(SAND_PRESETS)} (default fontainebleau)",
    )
    p.add_argument(
        "--grout", metavar="NAME", help=f"grout preset: {', '.join(GROUT_PRESETS)} (default clean)"
    )
    g = p.add_argument_group(
        "grout parameters",
        "override the --grout preset (or the --params file). Without either, --fad0-n is "
        f"required and the others default to the {GROUT_FLAG_DEFAULTS} values.",
    )
    for name, flag in GROUT_FLAGS.items():
        unit = PARAM_INFO[name][0]
        g.add_argument(
            flag,
            dest=f"g_{name}",
            type=_finite_float,
            metavar=name.upper(),
            help=f"{PARAM_INFO[name][1]} ({unit})",
        )
    p.add_argument(
        "--params",
        metavar="FILE.json",
        help='calibration result JSON: every key of its "params" object '
        "(public names) replaces the preset value",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override one public parameter, repeatable ('micromech info')",
    )
    s = p.add_argument_group(
        "loading",
        "each flag applies to the scenes that take it; without it a scene takes its own "
        "default (micromech info lists them: drained-triaxial 100 kPa to 20 %, ...)",
    )
    s.add_argument(
        "--p0-kpa",
        type=_finite_float,
        help="initial isotropic stress p0' (kPa); with --k0, the axial stress (simple "
        "shear: the normal one)",
    )
    s.add_argument(
        "--k0",
        type=_finite_float,
        help="drained-triaxial, undrained-triaxial: start from sigma'_a = p0, sigma'_r = "
        "k0 p0 (anisotropic consolidation; default 1, isotropic); simple-shear: sigma_11 "
        "= sigma_33 = k0 p0",
    )
    s.add_argument(
        "--axial-strain-pct",
        type=_finite_float,
        help="final axial strain (%%); negative for extension",
    )
    s.add_argument(
        "--stress-end-kpa",
        type=_finite_float,
        help="end of loading, above --p0-kpa: mean stress (isotropic) or axial stress "
        "(oedometer) (kPa)",
    )
    s.add_argument(
        "--unload-to-kpa",
        type=_finite_float,
        help="unload to this stress after --stress-end-kpa (kPa)",
    )
    s.add_argument(
        "--shear-strain-pct",
        type=_finite_float,
        help="simple shear (constant volume: every normal strain held): final engineering "
        "shear strain (%%)",
    )
    s.add_argument("--cycles", type=_positive_int, help="cyclic-triaxial: number of cycles")
    s.add_argument(
        "--amplitude-pct", type=_finite_float, help="cyclic-triaxial: axial strain amplitude (%%)"
    )
    s.add_argument(
        "--q-amplitude-kpa",
        type=_finite_float,
        help="cyclic-triaxial under stress control: deviator amplitude, q between +- it "
        "(kPa); beyond the strength in compression or extension the run stops there "
        "(exit code 3)",
    )
    s.add_argument(
        "--cavitation-kpa",
        type=_finite_float,
        metavar="U",
        help="undrained-triaxial: the pore water cavitates where u falls to -U (kPa; about "
        "the test's back pressure + 100 kPa), and the sample then drains at that u while "
        "it dilates (default: no limit on u, and a dense sand's suction grows without "
        "bound)",
    )
    n = p.add_argument_group("numerics")
    n.add_argument(
        "--steps",
        type=_positive_int,
        help="total number of steps (default: the scene's, see 'micromech info')",
    )
    n.add_argument(
        "--refine",
        type=_nonneg_int,
        default=2,
        metavar="N",
        help="a run stopped by a contact in tension or by a stress-driven step past a "
        "limit point is run again with twice the steps, up to N times, while the finer run "
        "gets further (the overshoot of a coarse step); 0: report every stop as it is "
        "(default 2)",
    )
    n.add_argument(
        "--rule",
        metavar="NAME",
        help="orientation rule: axisym-N (N >= 2), bazant-oh-74 (or paper-74, 74), "
        "gauss-NxM (N >= 2, M >= 5; gauss-N is gauss-Nx2N) (default: the scene's, "
        "chosen for 0.5 %% accuracy and listed by 'micromech info': axisym-32 for most "
        "axisymmetric scenes, finer for some grouted ones whatever --steps, gauss-6x12 or "
        "finer otherwise; the summary line says which ran)",
    )
    n.add_argument(
        "--scheme",
        choices=("heun", "euler"),
        default="heun",
        help="time integration scheme (default heun)",
    )
    _add_cache_flags(n, one=True)
    p.set_defaults(handler=_cmd_simulate)


def _add_cache_flags(p, one: bool = False) -> None:
    what = "program is" if one else "programs are"
    them = "it" if one else "them"
    p.add_argument(
        "--compile-cache",
        metavar="DIR",
        help=f"where the compiled {what} kept (default: $MICROMECH_COMPILE_CACHE, else "
        f"~/.cache/micromech/jax); a second run of the same shapes loads {them} instead of "
        "tracing and compiling",
    )
    p.add_argument("--no-compile-cache", action="store_true", help="do not use a compilation cache")


def _check_compile_cache(args) -> None:
    """Refuse a --compile-cache that cannot be a directory, before the command runs (as
    it is used: with a leading ~ expanded, program_cache.compile_cache_dir)."""
    if args.compile_cache is not None and not args.no_compile_cache:
        path = os.path.expanduser(args.compile_cache) if args.compile_cache else ""
        check_output_dir(path, "--compile-cache")


def _use_compile_cache(args):
    """Set where the command's compiled programs are kept (micromech.program_cache), and
    return that directory or None. The command owns the process, so it may
    (--no-compile-cache: nowhere, also where an earlier command in the process had set it)."""
    from . import program_cache

    if args.no_compile_cache:
        program_cache.set_directory(None)
        return None
    return program_cache.enable_compile_cache(args.compile_cache)


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = _Parser(
        prog="micromech",
        description="Chang-Hicher microstructural model of sand and cement-grouted sand.",
    )
    parser.add_argument("--version", action="version", version=f"micromech {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_simulate(sub)

    p = sub.add_parser("info", help="list presets, scenes, rules and parameters")
    p.set_defaults(handler=_cmd_info)

    from ._paper_steps import QUICK_STEPS, STEPS

    p = sub.add_parser(
        "reproduce-paper",
        help="rerun the paper's figures and tables on the bundled data",
        description="Run the paper's programme (docs/paper.md): drained and undrained "
        "triaxial tests of clean and grouted Fontainebleau sand (Figs. 1-3 and 5, the "
        "stiffness decay, the peak envelopes, loose sand), and write summary.json, one CSV "
        "per test in tests/ and the PNG figures to --out once the run is done (they are "
        "made in a hidden folder there until then). Every file it will write is checked "
        "first: a directory, a device or a pipe where one goes is refused before the run. "
        f"Each test takes {STEPS} load steps ({QUICK_STEPS} with --quick).",
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", help="output directory (created if missing)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_STEPS} load steps a test instead of {STEPS}, for a smoke run",
    )
    _add_cache_flags(p)
    p.set_defaults(handler=_cmd_reproduce_paper)

    p = sub.add_parser("calibrate", help="fit parameters to laboratory tests")
    p.add_argument("config", metavar="CONFIG.toml", help="calibration configuration")
    p.add_argument("--out", required=True, metavar="FILE.json", help="result JSON")
    p.add_argument("--plots", metavar="DIR", help="write fit plots here (created if missing)")
    p.add_argument("--max-iter", type=_positive_int, help="iteration limit")
    p.add_argument(
        "--workers",
        type=_positive_int,
        metavar="N",
        help="refits of a profile and starts of a multistart run at once, in threads "
        "(overrides [options] workers; default: the cores this process may use, within "
        "a container's CPU limit, up to 4; the result is the same whatever N)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument(
        "--resume",
        action="store_true",
        help="start from the parameters in --out (the best point of an interrupted or "
        "finished run) if that file exists and fits the same parameters",
    )
    _add_cache_flags(p)
    p.set_defaults(handler=_cmd_calibrate)
    return parser


# --------------------------------------------------------------------------- checks


def check_output_file(path: str, flag: str = "--out") -> None:
    """Refuse an output file whose directory is missing or not writable (tried by
    creating and removing a temporary file there), before any work is done. A symbolic
    link is written through, to its target; a device or a pipe is refused, since the
    file written replaces what is there (micromech._atomic)."""
    from ._atomic import temporary_beside, write_target

    if not path:
        raise UsageError(f"{flag} is empty; it must name a file")
    if os.path.isdir(path):
        raise UsageError(f"{flag} {path!r} is a directory; it must name a file")
    if path.endswith(os.sep) or (os.altsep and path.endswith(os.altsep)):
        # (written as the file 'dir', without the separator)
        raise UsageError(f"{flag} {path!r} ends with a separator; it must name a file")
    try:
        final = write_target(path)
    except FileExistsError:
        raise UsageError(
            f"{flag} {path!r} exists and is not a regular file (a device or a pipe); "
            "it must name a file, which is written whole when the run ends"
        ) from None
    except OSError as exc:  # (a link that loops)
        raise UsageError(f"{flag} {path!r} {exc.strerror}; it must name a file") from None
    directory = os.path.dirname(final)
    _check_writable_dir(directory, f"{flag} {path!r}: the directory {directory!r}")
    try:  # the temporary file the write starts with, whose name is longer than the file's
        fd, probe = temporary_beside(final)
    except OSError as exc:
        raise UsageError(
            f"{flag} {path!r}: no file of this name can be written ({exc.strerror})"
        ) from None
    os.close(fd)
    os.unlink(probe)


def check_not_an_input(out: str, inputs: dict[str, str | None], flag: str = "--out") -> None:
    """Refuse an output file that is one of the command's input files (``inputs``: flag
    -> path, None where not given), by name or through a link: the output would replace
    it."""
    from ._atomic import input_named_by

    given = input_named_by(out, inputs)  # (an input that is not there is refused later)
    if given is not None:
        raise UsageError(
            f"{flag} {out!r} is the {given} file; it must name another file (the "
            f"output would replace the input)"
        )


def check_output_dir(path: str, flag: str = "--out") -> None:
    """Refuse an output directory that cannot be created or written; the nearest
    existing ancestor must be a writable directory. Nothing is created here."""
    if not path:
        raise UsageError(f"{flag} is empty; it must name a directory")
    here = os.path.abspath(path)
    if os.path.exists(here) and not os.path.isdir(here):
        raise UsageError(f"{flag} {path!r} exists and is not a directory")
    while not os.path.exists(here):
        parent = os.path.dirname(here)
        if parent == here:
            break
        here = parent
    _check_writable_dir(here, f"{flag} {path!r}: {here!r}")


def _check_writable_dir(directory: str, what: str) -> None:
    if not os.path.isdir(directory):
        raise UsageError(f"{what} does not exist or is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".micromech-probe-", dir=directory)
    except OSError as exc:
        raise UsageError(f"{what} is not writable ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def parse_set(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings to {public name: float}; names and values are checked."""
    from .params import PARAM_NAMES, check_value

    out, given = {}, {}
    for item in items:
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise UsageError(
                f"--set {item!r} is malformed; expected NAME=VALUE with NAME one of "
                f"{', '.join(PARAM_NAMES)}"
            )
        if name in out:  # (the last one was kept without a word, as argparse kept a flag's)
            raise UsageError(
                f"--set {name} given twice: {given[name]!r} and {item!r}; give each name once"
            )
        out[name] = check_value(name, value)
        given[name] = item
    return out


def read_params_file(path: str) -> dict[str, float]:
    """The ``"params"`` object of a calibration result JSON, checked by name and range."""
    from ._checks import NotFiniteJSON, loads_finite
    from .params import check_value

    def unique(pairs):  # (a key given twice was silently the last one's value)
        keys = [k for k, _ in pairs]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise UsageError(
                f"--params {path!r}: {', '.join(map(repr, twice))} given more than once in "
                "one object; give each once"
            )
        return dict(pairs)

    try:
        # utf-8-sig: a BOM, as some Windows editors write, is no JSON but no error either
        with open(path, encoding="utf-8-sig") as fh:
            doc = loads_finite(fh.read(), object_pairs_hook=unique)
    except UsageError:
        raise
    except NotFiniteJSON as exc:  # (read as a float, and k_p0 = NaN "outside its range")
        raise UsageError(f"--params {path!r}: {exc}") from None
    except OSError as exc:
        raise UsageError(f"--params {path!r}: cannot read the file ({exc.strerror})") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"--params {path!r}: not valid JSON ({exc})") from None
    except RecursionError:
        raise UsageError(f"--params {path!r}: not valid JSON (nested too deeply)") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("params"), dict):
        raise UsageError(
            f'--params {path!r}: expected a JSON object with a "params" object '
            "{public_name: value}"
        )
    for name, v in doc["params"].items():
        if isinstance(v, str):  # (a number's text, "5e3": a hand edit, not a JSON number)
            raise UsageError(
                f"--params {path!r}: parameter {name}={v!r} is a text; give it as a JSON number"
            )
    try:
        return {name: check_value(name, v) for name, v in doc["params"].items()}
    except ValueError as exc:
        raise UsageError(f"--params {path!r}: {exc}") from None


def read_path_file(path: str):
    """A mixed loading path from TOML: ``sigma0_kpa`` and ``[[segments]]``."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on Python 3.10 only
        import tomli as tomllib
    from .scenes import mixed_path

    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        # (a BOM, as some Windows editors write, is no TOML: read past it, as calibrate does)
        doc = tomllib.loads(raw.decode("utf-8-sig"))
    except OSError as exc:
        raise UsageError(f"--path {path!r}: cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise UsageError(
            f"--path {path!r}: not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--path {path!r}: not valid TOML ({exc})") from None
    unknown = sorted(set(doc) - {"sigma0_kpa", "segments", "description"})
    if unknown:
        raise UsageError(
            f"--path {path!r}: unknown keys {unknown}; allowed: sigma0_kpa, segments, description"
        )
    if "sigma0_kpa" not in doc:
        raise UsageError(f"--path {path!r}: sigma0_kpa is required (kPa)")
    segments = doc.get("segments")
    if not isinstance(segments, list) or not all(isinstance(s, dict) for s in segments):
        raise UsageError(f"--path {path!r}: needs [[segments]] tables")
    try:
        return mixed_path(doc["sigma0_kpa"], segments)
    except (ValueError, TypeError) as exc:
        raise UsageError(f"--path {path!r}: {exc}") from None


def build_material(args):
    """Presets, then --params, then grout flags, then --set (later layers win)."""
    from .params import check_value, from_public, material, radian_like, to_public

    # (an empty --material, --grout or --params, from an unset variable, is refused by
    # its name, not read as the default)
    base = material(
        "fontainebleau" if args.material is None else args.material,
        "clean" if args.grout is None else args.grout,
    )
    values = {}
    if args.params is not None:
        values.update(read_params_file(args.params))
    flags = {n: getattr(args, f"g_{n}") for n in GROUT_FLAGS}
    flags = {n: v for n, v in flags.items() if v is not None}
    if flags and not args.grout and not args.params:
        if "fad0_n" not in flags:
            raise UsageError(
                f"{', '.join(GROUT_FLAGS[n] for n in flags)} without --grout or --params "
                "needs --fad0-n (initial adhesive force, N, >= 0)"
            )
        defaults = to_public(material("fontainebleau", GROUT_FLAG_DEFAULTS))
        values.update({n: defaults[n] for n in GROUT_FLAGS})
    for name, v in flags.items():
        try:
            values[name] = check_value(name, v)
        except ValueError as exc:
            raise UsageError(f"{GROUT_FLAGS[name]}: {exc}") from None
    sets = parse_set(args.set)
    others = [n for n in GROUT_FLAGS if n != "fad0_n"]
    if sets.get("fad0_n", 0) > 0 and not (args.grout or args.params or flags):
        missing = [n for n in others if n not in sets]
        if missing:
            # clean sand's grout constants are placeholders (xi 0, eta_b 1 mm, beta 0):
            # a bond on them is no grout anyone meant
            raise UsageError(
                f"--set fad0_n={sets['fad0_n']:g} on clean sand leaves {', '.join(missing)} "
                "at the clean preset's placeholders; use --fad0-n (the others then default "
                f"to the {GROUT_FLAG_DEFAULTS} values), a --grout preset, or --set them all"
            )
    values.update(sets)
    for name, v in values.items():  # (the presets' angles are in degrees)
        said = radian_like(name, v)
        if said:
            print(f"micromech simulate: warning: {said}", file=sys.stderr, flush=True)
    return from_public(values, base)


def build_scene(args, steps: bool = True):
    """The scene of the flags; ``steps``: built with --steps where given (otherwise
    with the scene's defaults)."""
    from .scenes import SCENES

    given = {k: getattr(args, k) for k in SCENE_FLAGS if getattr(args, k) is not None}
    if args.scene == MIXED:
        if args.path is None:
            raise UsageError("--scene mixed needs --path PATH.toml")
        if given:
            flags = ", ".join(SCENE_FLAGS[k] for k in given)
            raise UsageError(
                f"{flags}: not allowed with --scene mixed (the path file sets the loading)"
            )
        return read_path_file(args.path)
    if args.path is not None:
        raise UsageError(f"--path applies to --scene mixed only, not {args.scene}")
    builder = SCENES[args.scene]
    takes = set(inspect.signature(builder).parameters)
    wrong = [k for k in given if k not in takes]
    if wrong:
        allowed = ", ".join(f for k, f in SCENE_FLAGS.items() if k in takes)
        raise UsageError(
            f"{', '.join(SCENE_FLAGS[k] for k in wrong)} does not apply to scene "
            f"{args.scene}; it takes {allowed}"
        )
    if "q_amplitude_kpa" in given:  # stress cycles
        if "amplitude_pct" in given:
            raise UsageError(
                "give --amplitude-pct (strain cycles) or --q-amplitude-kpa (stress cycles), "
                "not both"
            )
        given["control"] = "stress"
    if steps and args.steps is not None and "steps" in takes:
        # built with them, so that a programme whose default steps would exceed the limit
        # (cyclic-triaxial --cycles 1000) can run with fewer (simulate() applies them again)
        given["steps"] = args.steps
    try:
        with naming_flags({**SCENE_FLAGS, "steps": "--steps"}):
            return builder(**given)
    except UsageError as exc:
        default = re.match(r"--steps=(\d+) ", str(exc))
        if "steps" in given or not default:
            raise
        raise DefaultStepsOverLimit(args.scene, int(default[1])) from None


# --------------------------------------------------------------------------- commands


def _peak_text(res) -> str:
    """The summary's quantities, those of the scene: for simple shear the shear stress,
    the normal stress on the shear plane and the shear strain gamma = 2 eps_12 (its axial
    strain is held at zero); for an undrained test the peak of q and the final p' and
    excess pore pressure (its eps_vol is 0); for the stress-controlled compressions
    (isotropic, oedometer: q is 0 or follows from K0) the final stress, strain and void
    ratio; otherwise the peak of q with its axial strain, and the final eps_vol."""
    if res.scene == "isotropic":
        return (
            f"final p' {res['p_kPa'][-1]:.4g} kPa, eps_vol {res['eps_vol_pct'][-1]:.4g} %, "
            f"void ratio {res['void_ratio'][-1]:.4g}"
        )
    if res.scene == "oedometer":
        sa, sr = res["sigma_axial_kPa"][-1], res["sigma_radial_kPa"][-1]
        k0 = f"{sr / sa:.3g}" if sa != 0 else "-"
        return (
            f"final sigma_axial {sa:.4g} kPa at eps_axial {res['eps_axial_pct'][-1]:.4g} % "
            f"(K0 = sigma_radial / sigma_axial {k0}), void ratio {res['void_ratio'][-1]:.4g}"
        )
    if res.scene == "undrained-triaxial":
        pk = res.peak()
        return (
            f"peak q {pk['q_kPa']:.4g} kPa at eps_axial {pk['eps_axial_pct']:.4g} %; "
            f"final p' {res['p_kPa'][-1]:.4g} kPa, u {res['u_kPa'][-1]:.4g} kPa"
            + _cavitation_text(res)
        )
    if res.scene == "simple-shear":
        tau, gamma = res["sigma_12_kPa"], 2.0 * res["eps_12_pct"]
        i = int(np.nanargmax(np.abs(tau)))
        return (
            f"peak tau {tau[i]:.4g} kPa at gamma {gamma[i]:.4g} % "
            f"(sigma_22 {res['sigma_22_kPa'][i]:.4g} kPa); final p' {res['p_kPa'][-1]:.4g} kPa"
        )
    pk = res.peak()
    return (
        f"peak q {pk['q_kPa']:.4g} kPa at eps_axial {pk['eps_axial_pct']:.4g} %; "
        f"final eps_vol {res['eps_vol_pct'][-1]:.4g} %"
    )


#: an undrained run without a cavitation limit whose u falls below this (kPa) is told
#: that its pore water would have cavitated under a back pressure of less
SUCTION_NOTE_KPA = -1000.0


def _cavitation_text(res) -> str:
    """For an undrained test: where its pore water cavitated (``--cavitation-kpa``), or,
    without a limit, a note where its suction went past what a laboratory's back
    pressure holds."""
    u = res["u_kPa"]
    if not len(u):
        return ""
    limit = res.settings.get("cavitation_kpa")
    if limit is None:
        if np.nanmin(u) >= SUCTION_NOTE_KPA:
            return ""
        return (
            f" (u reached {np.nanmin(u):.4g} kPa: the pore water of a test under a back "
            f"pressure below about {-np.nanmin(u) - 100.0:.4g} kPa would have cavitated "
            "first; --cavitation-kpa U bounds u at -U)"
        )
    at = np.flatnonzero(u <= -limit * (1.0 - 1e-6))
    if not at.size:
        return f"; u stayed above the cavitation limit -{limit:.4g} kPa"
    i = int(at[0])
    return (
        f"; the pore water cavitated at eps_axial {res['eps_axial_pct'][i]:.4g} % "
        f"(u = -{limit:.4g} kPa), then drained: final eps_vol {res['eps_vol_pct'][-1]:.4g} %"
    )


#: ``micromech simulate``'s choice of the step's program (``simulate(unroll=...)``): one
#: run per process, so the looped program, which compiles faster (docs/performance.md,
#: "One run per process")
UNROLL = False


def _cmd_simulate(args) -> int:
    from .integrator import STATUS_NAME
    from .params import void_ratio_from_density_index
    from .simulate import (
        check_initial_stress,
        check_start,
        check_void_ratio,
        config_for,
        simulate,
    )

    check_output_file(args.out)
    check_not_an_input(args.out, {"--params": args.params, "--path": args.path})
    check_csv_name(args.out)
    if args.plot is not None:
        check_plot_file(args.plot, args.out)
        check_not_an_input(args.plot, {"--params": args.params, "--path": args.path}, "--plot")
    _check_compile_cache(args)
    mat = build_material(args)
    scene = build_scene(args)
    if args.e0 is None and not 0 <= args.density_index <= 1:
        raise UsageError(
            f"--density-index={args.density_index:g} is not allowed; it must be within [0, 1]"
        )
    e0 = args.e0 if args.e0 is not None else void_ratio_from_density_index(args.density_index)
    # simulate() checks these again; here its messages name the flags, and a mixed
    # path's start (sigma0_kpa) the --path file, as the file's other errors do
    if args.e0 is not None:
        with naming_flags({"e0": "--e0"}):
            check_void_ratio(e0)
    with in_path_file(args.path):
        check_initial_stress(scene, mat)
    # --steps before --rule, as --help lists them (and as the other scenes, built with
    # --steps, report them); the path's start check needs the rule, so it comes after both
    if args.steps is not None:
        with naming_flags({"steps": "--steps"}):
            scene.with_steps(args.steps)  # a count out of range or too few for the segments
    if args.rule is not None:  # a name unknown, or an axisymmetric rule for a 3D scene
        with of_flag("--rule"):
            config_for(scene, rule=args.rule)
    if args.path is not None:  # (the other scenes start isotropic or at k0 > 0)
        cfg = config_for(scene, mat, rule=args.rule, scheme=args.scheme)
        with in_path_file(args.path):
            check_start(scene, mat, e0, cfg)
    _use_compile_cache(args)  # (after the checks: a refused input leaves no directory)
    t0 = time.perf_counter()
    res = simulate(
        scene,
        mat,
        e0,
        rule=args.rule,
        scheme=args.scheme,
        steps=args.steps,
        refine=args.refine,
        unroll=UNROLL,
    )
    wall = time.perf_counter() - t0
    _raise_if_interrupted()  # (an interrupt whose KeyboardInterrupt was lost: no CSV)
    res.to_csv(args.out)
    wrote = args.out
    if args.plot is not None:
        from .plotting import result_figure, result_title, save_figure

        title = result_title(res, _material_text(args, res))
        save_figure(result_figure(res, title=title), args.plot)
        wrote = f"{args.out} and {args.plot}"
    ran = res.settings
    line = (
        f"{res.scene}, {ran['steps']} steps on {ran['rule']} ({ran['scheme']}): "
        f"status {res.status} ({STATUS_NAME.get(res.status, '?')}), "
        f"{res.message}; {len(res['q_kPa'])} rows, to step {int(res['step'][-1])}; "
        f"{_peak_text(res)}; wall {wall:.1f} s; wrote {wrote}"
    )
    _raise_if_interrupted()
    print(line)
    default = _default_steps(args, mat) if args.steps is not None else None
    if default is not None and args.steps < default / COARSE_FRACTION:
        print(
            f"micromech: note: --steps {args.steps} is fewer than 1/{COARSE_FRACTION} of this "
            f"scene's default {default}, which keeps the path within 0.5 % of the converged "
            "one (docs/performance.md); expect a larger error",
            file=sys.stderr,
        )
    if res.status != 0:
        held = "the CSV and the figure hold" if args.plot is not None else "the CSV holds"
        print(f"micromech: simulation {res.message}; {held} the rows computed", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


#: endings of files --out of simulate is not (the CSV written there would carry them)
NOT_CSV_ENDINGS = ("json", "toml")


def check_csv_name(path: str) -> None:
    """Refuse a simulate --out whose name ends in a figure's format or another file
    type the command reads or writes: the CSV was written under that name (a first-use
    audit: ``--out res.png`` gave a CSV called res.png, and no figure)."""
    from .plotting import FIGURE_FORMATS

    ending = os.path.splitext(path)[1].lower().lstrip(".")
    if ending in FIGURE_FORMATS:
        raise UsageError(
            f"--out {path!r} ends in '.{ending}', a figure's; --out is the CSV of the run "
            f"(e.g. run.csv); draw the figure with --plot {path}"
        )
    if ending in NOT_CSV_ENDINGS:
        raise UsageError(
            f"--out {path!r} ends in '.{ending}'; --out is the CSV of the run (e.g. "
            "run.csv: one row per output step)"
        )


def check_plot_file(path: str, out: str) -> None:
    """Refuse a --plot file that cannot be written (as --out, :func:`check_output_file`),
    whose name does not end in a format the figure is written in, or that is the --out
    file (by name or through a link), before the run."""
    from ._atomic import write_target
    from .plotting import FIGURE_FORMATS

    endings = ["." + f for f in FIGURE_FORMATS]
    allowed = f"{', '.join(endings[:-1])} or {endings[-1]}"
    check_output_file(path, "--plot")
    ending = os.path.splitext(path)[1]
    if ending.lower().lstrip(".") not in FIGURE_FORMATS:
        got = f"ends in {ending!r}" if ending else "has no ending"
        raise UsageError(
            f"--plot {path!r} {got}; the name must end in {allowed} (the format written)"
        )
    same = write_target(path) == write_target(out)
    if same or (os.path.exists(path) and os.path.exists(out) and os.path.samefile(path, out)):
        raise UsageError(
            f"--plot {path!r} is the --out file; it must name another file (the figure "
            "would replace the CSV)"
        )


def _material_text(args, res) -> str:
    """The material of a run for its figure's title: the sand preset and the grout (its
    preset, or its fad0_n), with the flags that changed them."""
    sand = "fontainebleau" if args.material is None else args.material
    fad0 = float(res.params.get("fad0_n", 0.0))
    if fad0 <= 0:
        grout = "clean"
    elif args.grout in (None, "clean"):  # (bonds from the flags or a params file)
        grout = f"grout fad0_n = {fad0:.4g} N"
    else:
        grout = args.grout
    changed = [f for f, v in (("--params", args.params), ("--set", args.set)) if v]
    changed += [f for n, f in GROUT_FLAGS.items() if getattr(args, f"g_{n}") is not None]
    return f"{sand} sand, {grout}" + (f", with {', '.join(changed)}" if changed else "")


#: ``--steps`` under the scene's default divided by this gets a note (not an error)
COARSE_FRACTION = 4


def _default_steps(args, mat) -> int:
    """The steps the flags' scene would run with by default (finer for bonded
    materials), also where that default is over the limit of steps."""
    from .simulate import config_for, resolve_steps

    try:
        scene = build_scene(args, steps=False)
    except DefaultStepsOverLimit as exc:  # (cyclic-triaxial --cycles 1000)
        return exc.steps
    return resolve_steps(scene, config_for(scene, mat)).steps


def _default_text(value) -> str:
    """A loading flag's default as ``micromech info`` shows it: 100, 0.5, or (none) for
    a segment the scene leaves out unless the flag is given (--unload-to-kpa)."""
    return "(none)" if value is None else f"{value:g}"


def _cmd_info(args) -> int:
    from . import __version__
    from .orientations import RULE_NAMES_HELP
    from .params import (
        GROUT_NAMES,
        GROUT_PRESETS,
        PARAM_NAMES,
        SAND_NAMES,
        SAND_PRESETS,
        Material,
        material,
        range_text,
        to_public,
    )
    from .scenes import CYCLIC_STEPS_PER_QUARTER, DEFAULT_STEPS, SCENES
    from .simulate import (
        BONDED_ANISOTROPIC_RULES,
        BONDED_DEFAULT_RULES,
        BONDED_DEFAULT_STEPS,
        BONDED_STEP_FACTOR,
        BONDED_STEP_FACTORS,
        CAVITATION_BONDED_STEPS,
        DEFAULT_AXISYM_RULE,
        DEFAULT_GENERAL_RULE,
        SCENE_DEFAULT_RULES,
    )

    print(f"micromech {__version__}: stresses kPa, strains %, compression positive\n")
    print("Sand presets (--material):")
    for name, sand in SAND_PRESETS.items():
        pub = to_public(Material(sand, GROUT_PRESETS["clean"]))
        print(f"  {name}: " + ", ".join(f"{k}={pub[k]:g}" for k in SAND_NAMES))
    print("Grout presets (--grout):")
    for name in GROUT_PRESETS:
        pub = to_public(material("fontainebleau", name))
        print(f"  {name}: " + ", ".join(f"{k}={pub[k]:g}" for k in GROUT_NAMES))
    print("\nScenes (--scene): default steps; loading flags, each with its value if not given")
    for name, builder in SCENES.items():
        takes = inspect.signature(builder).parameters
        flags = [
            f"{f} {_default_text(takes[k].default)}" for k, f in SCENE_FLAGS.items() if k in takes
        ]
        print(f"  {name:<19} {DEFAULT_STEPS[name]:>4}  {' '.join(flags)}")
    print(f"  {MIXED:<19} {DEFAULT_STEPS[MIXED]:>4}  --path PATH.toml")
    print(
        f"  cyclic-triaxial: {CYCLIC_STEPS_PER_QUARTER} steps per quarter cycle "
        f"({DEFAULT_STEPS['cyclic-triaxial']} for the default 3 cycles)"
    )
    print(
        "  simple-shear: at constant volume (eps_11, eps_22 and eps_33 held, sigma_23 and "
        "sigma_13 zero), so the normal stresses move: dense sand that would dilate is "
        "pressed harder (e0 0.57: p' from 100 to 2523 kPa at 5 % shear strain)"
    )
    print(
        "  isotropic, oedometer: the steps are per segment, so with --unload-to-kpa the "
        "run takes twice them (and --steps N gives N in all)"
    )
    bonded = ", ".join(
        f"{name} {BONDED_DEFAULT_STEPS[name]} with {rule}"
        + (
            f" ({BONDED_ANISOTROPIC_RULES[name]} with --k0 other than 1)"
            if name in BONDED_ANISOTROPIC_RULES
            else ""
        )
        for name, rule in BONDED_DEFAULT_RULES.items()
    )
    bonded += f", undrained-triaxial with --cavitation-kpa {CAVITATION_BONDED_STEPS}"
    print(
        f"  grouted (f_ad0 > 0) with the default steps: {BONDED_STEP_FACTOR}x the steps"
        + "".join(f" ({n} {k}x)" for n, k in BONDED_STEP_FACTORS.items())
        + "; "
        f"{bonded} (measured below 0.5 % error, docs/numerics.md); the rule also "
        "with --steps, unless --rule is given"
    )
    print(
        f"\nOrientation rules (--rule): {RULE_NAMES_HELP}; default {DEFAULT_AXISYM_RULE} "
        f"(axisymmetric scenes), {DEFAULT_GENERAL_RULE} (others"
        + "".join(f"; {n} {r}" for n, r in SCENE_DEFAULT_RULES.items())
        + ")"
    )
    print("Schemes (--scheme): heun (default), euler")
    print("\nParameters (--set NAME=VALUE, --params FILE): unit, allowed range, meaning")
    for name in PARAM_NAMES:
        unit, meaning = PARAM_INFO[name]
        print(f"  {name:<12} {unit:<5} {range_text(name):<14} {meaning}")
    return EXIT_OK


def _missing_module(exc: ModuleNotFoundError, modules: tuple[str, ...], command: str) -> None:
    if exc.name not in modules:
        raise exc
    raise UsageError(
        f"{command} is not available: the module {exc.name} is missing from this installation"
    ) from None


def _cmd_reproduce_paper(args) -> int:
    check_output_dir(args.out)
    _check_compile_cache(args)
    try:
        from .paper import reproduce_paper
    except ModuleNotFoundError as exc:
        _missing_module(exc, ("micromech.paper",), "reproduce-paper")
    _check_paper_targets(args.out)
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as exc:  # (a name too long, say: the checks above create nothing)
        raise UsageError(
            f"--out {args.out!r}: cannot create the directory ({exc.strerror})"
        ) from None
    _use_compile_cache(args)
    reproduce_paper(args.out, quick=args.quick, progress=_say)
    _raise_if_interrupted()  # (an interrupt whose KeyboardInterrupt was lost)
    print(f"micromech reproduce-paper: results in {args.out}")
    return EXIT_OK


def _check_paper_targets(out: str) -> None:
    """Refuse an --out where a file of the run cannot be written (micromech.paper's
    ``check_targets``: ``tests`` not a directory, a file name held by a directory, a
    device or a pipe), before the run: found when its files were published, such a
    conflict cost the whole run and the earlier summary.json."""
    try:
        from .paper import check_targets
    except ImportError:  # (a stand-in module without it: nothing to check)
        return
    try:
        check_targets(out)
    except OSError as exc:
        folder = exc.errno == errno.EEXIST and exc.filename == os.path.join(out, "tests")
        writes = "its CSVs in that folder" if folder else "a file of that name there"
        raise UsageError(
            f"--out {out!r}: {exc.filename!r} {exc.strerror}; reproduce-paper writes "
            f"{writes} (nothing was written; move it away or choose another --out)"
        ) from None
    tests = os.path.join(out, "tests")
    if os.path.isdir(tests):
        _check_writable_dir(tests, f"--out {out!r}: {tests!r}")


def _say(*args, **kwargs) -> None:
    """A progress line, flushed: a long run's lines reach a pipe or log as they come
    (a redirected stdout is block-buffered, and they all arrived at the end)."""
    print(*args, **kwargs, flush=True)


def _file_stamp(path: str):
    """(inode, size, mtime) of ``path``, None if absent: atomic writes replace the inode."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def _output_stamps(args) -> dict:
    """The stamps (:func:`_file_stamp`) of the files a command writes, taken before it
    runs: simulate's --out; reproduce-paper's files in its --out directory and the
    ``tests`` folder there (micromech.paper writes nowhere else, but for the hidden
    folder it makes its files in, removed when it ends)."""
    if args.command == "simulate":
        files = [args.out] + ([args.plot] if args.plot is not None else [])
        return {f: _file_stamp(f) for f in files}
    stamps = {}
    if args.command == "reproduce-paper":
        for folder in (args.out, os.path.join(args.out, "tests")):
            with contextlib.suppress(OSError):  # (not there yet)
                for name in os.listdir(folder):
                    path = os.path.join(folder, name)
                    if os.path.isfile(path):
                        stamps[path] = _file_stamp(path)
    return stamps


def _interrupted_text(args, before: dict) -> str:
    """What an interrupted command left, from the stamps ``before`` it ran: its files
    are written atomically, so each is the new one (written) or the earlier one."""
    if args.command == "simulate":
        plot = args.plot
        if _file_stamp(args.out) != before[args.out]:  # (a Ctrl-C after the CSV's write)
            text = f" after the run; its CSV was written to {args.out}"
            if plot is not None and _file_stamp(plot) != before[plot]:
                return f"{text}, its figure to {plot}"
            if plot is not None:
                kept = " (the file there is an earlier one, unchanged)" if before[plot] else ""
                return f"{text}, its figure not to {plot}{kept}"
            return text
        if plot is not None:
            kept = " (the files there are earlier ones, unchanged)"
            kept = kept if before[args.out] or before[plot] else ""
            return f"; nothing was written to {args.out} or {plot}{kept}"
        kept = " (the file there is an earlier one, unchanged)" if before[args.out] else ""
        return f"; nothing was written to {args.out}{kept}"
    if args.command == "reproduce-paper":
        written = [p for p, st in _output_stamps(args).items() if before.get(p) != st]
        summary = os.path.join(args.out, "summary.json")
        if summary in written:  # (written last: a Ctrl-C in the lines after it)
            return f" after the results were written; they are in {args.out}"
        # (an earlier run's summary.json, removed before this run's files are published)
        kept = before.get(summary) is not None and _file_stamp(summary) == before[summary]
        stale = " (the summary.json there is an earlier run's)" if kept else ""
        if written:
            n = len(written)
            files = "1 of its files was" if n == 1 else f"{n} of its files were"
            return (
                f"; {files} written to {args.out}, not summary.json (the run did not finish){stale}"
            )
        return f"; no file was written to {args.out}{stale}"
    return ""


def _warn(line: str) -> None:
    """A warning of ``micromech calibrate`` about its data, on stderr."""
    print(f"micromech calibrate: warning: {line}", file=sys.stderr, flush=True)


def _at_optimum(path: str) -> bool:
    """Whether the calibration result at ``path`` says ``at_optimum`` (false where it
    cannot be read)."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f).get("at_optimum") is True
    except (OSError, ValueError, AttributeError):
        return False


def _cmd_calibrate(args) -> int:
    if not os.path.isfile(args.config):
        raise UsageError(f"CONFIG {args.config!r} does not exist or is not a file")
    check_output_file(args.out)
    if args.plots:
        check_output_dir(args.plots, "--plots")
    _check_compile_cache(args)
    try:
        from calibrate.cli import run_config
        from calibrate.config import load_config, refuse_input_as_out
    except ModuleNotFoundError as exc:
        _missing_module(exc, ("calibrate", "calibrate.cli"), "calibrate")
    # read once: a refused configuration exits here, before the cache is set up (no
    # directory made, no cache line)
    cfg = load_config(args.config)
    refuse_input_as_out(cfg, args.out)  # (before the cache is set up, as above)
    if args.workers is not None:
        cfg.options["workers"] = args.workers
    # (--plots is created when the figures are written: a refused configuration leaves
    # nothing behind)
    progress = (lambda *a, **k: None) if args.quiet else _say
    cache = _use_compile_cache(args)
    if cache and not args.quiet:
        print(f"compilation cache: {cache} (--no-compile-cache to skip)")
    before = _file_stamp(args.out)
    try:
        run_config(
            cfg,
            args.out,
            args.plots,
            args.max_iter,
            progress=progress,
            resume=args.resume,
            warn=_warn,  # (data that look wrong: on stderr, --quiet or not)
        )
        _raise_if_interrupted()  # (an interrupt whose KeyboardInterrupt was lost)
    except KeyboardInterrupt:
        if _file_stamp(args.out) == before:  # stopped before the first result was written
            kept = " (the file there is an earlier one, unchanged)" if before else ""
            print(
                "micromech calibrate: interrupted before the first evaluation; nothing was "
                f"written to {args.out}{kept}",
                file=sys.stderr,
            )
        elif _at_optimum(args.out):  # the finished fit's result: Ctrl-C in what follows it
            print(
                f"micromech calibrate: interrupted after the fit; its result is in {args.out} "
                "(at an optimum; the model-error check or the plots after it did not finish)",
                file=sys.stderr,
            )
        else:
            print(
                f"micromech calibrate: interrupted; the best result so far is in {args.out} "
                "(continue with --resume; its standard errors are those of that point, not of "
                "an optimum)",
                file=sys.stderr,
            )
        return EXIT_INTERRUPTED
    print(f"micromech calibrate: wrote {args.out}")
    return EXIT_OK


# --------------------------------------------------------------------------- entry


def _message(exc: BaseException) -> str:
    if isinstance(exc, KeyError) and exc.args:
        return f"unknown name {exc.args[0]!r}"
    if isinstance(exc, OSError) and exc.strerror:
        where = f" {exc.filename!r}" if exc.filename else ""
        return f"{exc.strerror}{where}"
    return str(exc)


def leave_interrupted(code: int = EXIT_INTERRUPTED) -> None:
    """End the process at once with ``code``, after flushing stdout and stderr.

    For an interrupted calibration, once the interrupt has been reported and the best
    result so far written (atomically, before this): a Ctrl-C during XLA's compile leaves
    it in a state in which the interpreter's shutdown could crash (exit 139, a segfault,
    after the right message). ``os._exit`` skips that shutdown, and nothing needed runs
    there: the exit handlers registered are JAX's (wait for effect tokens, clear the
    backends and caches), logging's (flush; micromech configures no handler) and
    weakref finalizers; the persistent compilation cache is written right after each
    compile, never at exit (an entry cut short by a Ctrl-C during that write is read by
    a later run with a warning, and the program compiled again)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


#: the signals the command line takes as an interrupt: SIGINT (Ctrl-C) and SIGTERM (as
#: Ctrl-C, so that a run stopped by ``kill`` or a job scheduler removes its hidden folder
#: and leaves its outputs as documented); an interrupted command exits 128 + the signal
INTERRUPT_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: the interrupts received during the command run by main, in order
_received: list[int] = []


def _interrupt(signum, frame):
    """The command line's handler of :data:`INTERRUPT_SIGNALS`: Python's own for SIGINT
    (raise KeyboardInterrupt), and the signal recorded, since a KeyboardInterrupt raised
    where Python ignores exceptions (JAX's gc callback) is lost: the run went on to the
    end and exited 0, after ``Exception ignored in: <function _xla_gc_callback ...>``."""
    _received.append(signum)
    raise KeyboardInterrupt


def _raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt where an interrupt was received (its own may have been
    lost); the safe points of the library (micromech._interrupts) call it."""
    if _received:
        raise KeyboardInterrupt


def _interrupted_code() -> int:
    """The exit code of an interrupted command: 128 + the first signal received (130,
    also for a KeyboardInterrupt raised otherwise)."""
    return 128 + int(_received[0]) if _received else EXIT_INTERRUPTED


@contextlib.contextmanager
def _taking_interrupts():
    """Within it, :data:`INTERRUPT_SIGNALS` are handled by :func:`_interrupt` (those the
    process does not ignore), the library's safe points raise a recorded one, and
    Python's report of a KeyboardInterrupt it dropped (``Exception ignored in: ...``, a
    traceback) is not printed; all are put back as they were after it. Only in the
    main thread, where Python runs its signal handlers (elsewhere the block runs as it
    is)."""
    _received.clear()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    from . import _interrupts

    previous = {}
    checkpoint = _interrupts.checkpoint
    unraisable = sys.unraisablehook

    def quiet(info):  # (a lost KeyboardInterrupt of ours: recorded, so not printed)
        if not (_received and isinstance(info.exc_value, KeyboardInterrupt)):
            unraisable(info)

    try:
        for signum in INTERRUPT_SIGNALS:
            if signal.getsignal(signum) is not signal.SIG_IGN:
                previous[signum] = signal.signal(signum, _interrupt)
        _interrupts.checkpoint = _raise_if_interrupted
        sys.unraisablehook = quiet
        yield
    finally:
        sys.unraisablehook = unraisable
        _interrupts.checkpoint = checkpoint
        for signum, handler in previous.items():
            # (None: a handler not installed from Python, which cannot be put back)
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


#: what the command line says when it holds a Ctrl-C until a compile returns
HELD_CTRL_C = (
    "micromech: Ctrl-C: stopping when XLA's compile returns, in a few seconds (a compile "
    "stopped part-way can crash the process); Ctrl-C again to stop now"
)


@contextlib.contextmanager
def _held_ctrl_c():
    """A Ctrl-C (SIGINT) during the block is held until the block ends, and raised then
    as KeyboardInterrupt; a second one is raised at once. Only in the main thread, where
    Python runs its signal handlers, and where SIGINT is not ignored (elsewhere the block
    runs as it is)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # (the process ignores it: a
        yield  # background job of a shell script, nohup'd with `trap '' INT`; so do we)
        return
    held = []

    def hold(signum, frame):
        _received.append(signum)  # (for main, as :func:`_interrupt` records it)
        if held:  # (asked twice: the user's choice)
            raise KeyboardInterrupt
        held.append(signum)
        if signum == signal.SIGINT:
            print(HELD_CTRL_C, file=sys.stderr, flush=True)

    # (SIGTERM too where the command line takes it as an interrupt, main's _interrupt)
    signums = [signal.SIGINT]
    if signal.getsignal(signal.SIGTERM) is _interrupt:
        signums.append(signal.SIGTERM)
    previous = {signum: signal.signal(signum, hold) for signum in signums}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            # (None: a handler not installed from Python, which cannot be put back)
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
    if held:
        raise KeyboardInterrupt


@contextlib.contextmanager
def ctrl_c_after_compiles():
    """Within it, every compile of micromech's programs (``micromech._compile``'s
    ``compile_guard``) holds a Ctrl-C until it returns. jaxlib lets a SIGINT interrupt the
    wait for XLA's compile, which goes on in XLA's threads; the process then crashed
    (SIGSEGV in libjax_common.so or an LLVM worker thread) within a fraction of a second,
    before the command's exit in 3 of 18 tries on a loaded machine, or at a normal exit.
    The command line owns its process, so it may hold the signal; the library does not."""
    from . import _compile

    before = _compile.compile_guard
    _compile.compile_guard = _held_ctrl_c
    try:
        yield
    finally:
        _compile.compile_guard = before


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (argparse exits 2 on usage errors).

    Without ``argv`` (the ``micromech`` script, ``python -m micromech``) it owns the
    process: an interrupted command (Ctrl-C) then ends it with :func:`leave_interrupted`
    (exit 130) instead of returning. With ``argv`` (from Python, the tests) it returns.
    """
    with _taking_interrupts():
        try:
            # The CLI owns the process, so it may choose float64; the library never does.
            jax.config.update("jax_enable_x64", True)
            parser = _parser()
            args = parser.parse_args(argv)
            if getattr(args, "handler", None) is None:
                parser.print_help(sys.stderr)
                return EXIT_BAD_INPUT
            before = _output_stamps(args)
        except KeyboardInterrupt:
            print(
                "micromech: interrupted before the command began; nothing was written",
                file=sys.stderr,
            )
            return _end_interrupted(argv)
        try:
            with ctrl_c_after_compiles():
                code = args.handler(args)
                if code != EXIT_INTERRUPTED:  # (calibrate reports its own)
                    _raise_if_interrupted()  # (its KeyboardInterrupt was lost)
        except (ValueError, OSError, KeyError) as exc:  # DataError is a ValueError
            print(f"micromech: error: {_message(exc)}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except KeyboardInterrupt:  # (calibrate reports its own)
            print(
                f"micromech {args.command}: interrupted{_interrupted_text(args, before)}",
                file=sys.stderr,
            )
            code = EXIT_INTERRUPTED
        if code == EXIT_INTERRUPTED:
            return _end_interrupted(argv)
        return code


def _end_interrupted(argv) -> int:
    """The exit code of an interrupted command (:func:`_interrupted_code`); without
    ``argv`` (main owns the process) the process ends here (:func:`leave_interrupted`)."""
    code = _interrupted_code()
    if argv is None:
        leave_interrupted(code)
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
