"""Scenes: loading programmes of element tests (MODEL.md section 6).

A scene is a list of segments; each segment has k control rows and a number of steps.
Axisymmetric scenes (triaxial, oedometer, isotropic, ...) are written with two rows, an
"axial" and a "radial" one, and run on the reduced axisymmetric kinematics when the rule
allows it (the cheapest rule the symmetry allows); on a 3D rule they are translated to
the six Voigt rows. General scenes (simple shear, mixed paths) are written in Voigt rows.

Row names (stress in MPa, strain as a fraction, compression positive):
  axisymmetric: 'eps_a', 'sig_a', 'eps_r', 'sig_r', 'vol' (eps_a + 2 eps_r),
                'mean' (p'), 'q' (sig_a - sig_r)
  general:      'sig_11' ... 'sig_12', 'eps_11' ... 'eps_12', 'vol', 'mean'
A row either holds its increment at ``value`` per step (``absolute=False``, usually 0:
"keep constant") or drives the quantity to the absolute ``value`` by the segment's end.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from dataclasses import dataclass, field

import numpy as np

from ._checks import is_number, whole
from .homogenisation import VOIGT, Kinematics
from .symmetry import programme_maps

VOIGT_INDEX = {"11": 0, "22": 1, "33": 2, "23": 3, "13": 4, "12": 5}


@dataclass(frozen=True)
class Row:
    name: str
    value: float = 0.0  # MPa or strain
    absolute: bool = False


@dataclass(frozen=True)
class Segment:
    rows: tuple[Row, ...]
    steps: int
    # step j ends at (j / steps) ** grading of the segment (small steps first); a
    # grading g <= -1 mirrors it, 1 - (1 - j / steps) ** |g| (small steps last)
    grading: float = 1.0


@dataclass(frozen=True)
class Scene:
    """A loading programme on one sample.

    ``sigma0`` is the initial effective stress, (axial, radial) for axisymmetric scenes
    or Voigt for general ones (MPa). ``drained`` False adds the pore pressure output
    u = sigma_total - sigma' with the total radial stress held at its initial value.
    """

    name: str
    axisymmetric: bool
    sigma0: tuple[float, ...]
    segments: tuple[Segment, ...]
    drained: bool = True
    needs_bonds: bool = False  # e.g. unconfined compression: meaningless without grout
    info: dict = field(default_factory=dict, compare=False, hash=False)
    # built with the default number of steps (the driver may refine it for a material
    # that needs it: BONDED_STEP_FACTOR in micromech.simulate)
    default_steps: bool = field(default=False, compare=False)
    cavitation: float | None = None

    @property
    def steps(self) -> int:
        return sum(s.steps for s in self.segments)

    def describe(self) -> str:
        """The loading programme in one line, for a result's record: each segment's steps
        and what its rows do, stresses in kPa and strains in %, e.g. ``50 steps: eps_a
        to 20 %, sig_r held``."""

        def row(r: Row) -> str:
            stress = _is_stress_row(r, self.axisymmetric)
            value = f"{r.value * (1000.0 if stress else 100.0):.6g} {'kPa' if stress else '%'}"
            if r.absolute:
                return f"{r.name} to {value}"
            return f"{r.name} held" if r.value == 0 else f"{r.name} by {value}"

        text = "; ".join(
            f"{seg.steps} steps: " + ", ".join(row(r) for r in seg.rows) for seg in self.segments
        )
        if self.cavitation is not None:
            text += f"; the pore water cavitates at u = -{self.cavitation * 1000.0:.6g} kPa"
        return text

    @property
    def reverses(self) -> bool:
        """Whether a quantity the programme drives (an absolute row) changes direction
        from one segment to a later one: unloading, reloading, cycles. The simulator
        then integrates with ``Config(reloading=True)`` (micromech.integrator).

        A component driven first by its stress and later by its strain (``sig_11`` to
        300 kPa, then ``eps_11`` to -0.5 %), or the reverse, counts as reversing too: the
        other quantity has moved on with the first segment (a component's stress and
        strain move together), to a value the programme does not know, so the second
        target may lie behind it. Counted either way: where it does not, the reloading
        step changes a monotonic path by about 2e-4 of its range, within its step error
        (a drained triaxial of 50 steps)."""
        row_of = _axisym_row if self.axisymmetric else _voigt_row
        sigma0 = np.asarray(self.sigma0, float)
        last: dict[str, tuple[float, float]] = {}  # row -> (value, direction)
        driven: dict[str, str] = {}  # component -> the row that last moved it
        for seg in self.segments:
            for row in seg.rows:
                if not row.absolute:
                    continue
                # a row starts at its stress part of sigma0 (strains start at zero)
                start = float(row_of(row)[0] @ sigma0)
                value, direction = last.get(row.name, (start, 0.0))
                step = float(np.sign(row.value - value))
                if step != 0 and direction != 0 and step != direction:
                    return True
                comp = _component(row.name)
                if driven.get(comp, row.name) != row.name:
                    return True
                last[row.name] = (row.value, step if step != 0 else direction)
                if step != 0 or direction != 0:
                    driven[comp] = row.name
        return False

    @property
    def stress_controlled(self) -> bool:
        """Whether a step of the programme can be stress-driven, every row that moves in
        it a stress row (``integrator._stress_driven``): some segment has a stress row
        that moves (an absolute one, or a relative one with an increment). Only such
        programmes carry the checks that refuse a stress-controlled step past the
        strength (``Config(stress_control=True)``, D12 of docs/stability.md) and a
        step past a loss of control (D13)."""
        return any(
            _is_stress_row(row, self.axisymmetric) and (row.absolute or row.value != 0)
            for seg in self.segments
            for row in seg.rows
        )

    @property
    def symmetries(self) -> tuple[str, ...]:
        """The maps of the axes (``micromech.symmetry.AXIS_MAPS``: the reflection
        x3 -> -x3, swaps of two axes) under which the programme, in Voigt components, is
        unchanged: its start and, segment by segment, its set of control rows. Simple
        shear in 1-2 from an isotropic start at constant volume: mirror-3 and swap-12;
        an axisymmetric scene (axis 1): mirror-3 and swap-23."""
        # (the steps and grading do not enter, and repeated segments count once)
        distinct = tuple(dict.fromkeys(seg.rows for seg in self.segments))
        return _symmetries(self.axisymmetric, tuple(self.sigma0), distinct)

    @property
    def mirror_symmetric(self) -> bool:
        """Whether the programme is unchanged by the reflection x3 -> -x3 (no shear in
        13 or 23 at the start, every row on those components holds them at zero;
        axisymmetric scenes always are). On a 3D rule the simulator then integrates one
        orientation of each mirror pair (``Config(mirror=True)``)."""
        return "mirror-3" in self.symmetries

    def with_steps(self, steps: int) -> Scene:
        """Same programme with ``steps`` steps in total, shared in proportion."""
        steps = _count("steps", steps, MAX_STEPS)
        if steps < len(self.segments):
            raise ValueError(
                f"steps={steps} is too few for {len(self.segments)} segments (at least one each)"
            )
        total = self.steps
        new = [max(1, round(s.steps * steps / total)) for s in self.segments]
        new[-1] = steps - sum(new[:-1])
        while new[-1] < 1:  # the others, rounded up, took more than all: give some back
            i = new.index(max(new[:-1]))
            new[i] -= 1
            new[-1] += 1
        segs = tuple(Segment(s.rows, n, s.grading) for s, n in zip(self.segments, new, strict=True))
        return dataclasses.replace(self, segments=segs, default_steps=False)


@functools.lru_cache(maxsize=256)
def _symmetries(axisymmetric: bool, sigma0: tuple, row_sets: tuple) -> tuple[str, ...]:
    probe = Scene("symmetries", axisymmetric, sigma0, tuple(Segment(r, 1) for r in row_sets))
    rows = [segment_rows(probe, seg, VOIGT) for seg in probe.segments]
    return programme_maps(sigma0_reduced(probe, VOIGT), rows)


def _component(name: str) -> str:
    """The component a row drives, stress or strain alike: 'a' of eps_a and sig_a, 'r'
    of eps_r and sig_r, '12' of eps_12 and sig_12; a combination (q, mean, vol) is its
    own."""
    kind, _, comp = name.partition("_")
    return comp if kind in ("eps", "sig") and comp else name


def _is_stress_row(row: Row, axisymmetric: bool) -> bool:
    """Whether a control row holds a stress (no strain in it), from its matrices."""
    return not np.any((_axisym_row if axisymmetric else _voigt_row)(row)[1])


def _axisym_row(row: Row):
    """(A_sigma, A_eps) of an axisymmetric row in reduced coordinates (axial, radial)."""
    z = np.zeros(2)
    table = {
        "eps_a": (z, np.array([1.0, 0])),
        "eps_r": (z, np.array([0, 1.0])),
        "sig_a": (np.array([1.0, 0]), z),
        "sig_r": (np.array([0, 1.0]), z),
        "vol": (z, np.array([1.0, 2.0])),
        "mean": (np.array([1.0, 2.0]) / 3, z),
        "q": (np.array([1.0, -1.0]), z),
    }
    if row.name not in table:
        raise ValueError(f"unknown axisymmetric control {row.name!r}; allowed: {', '.join(table)}")
    return table[row.name]


def _voigt_vec(which: str):
    v = np.zeros(6)
    if which == "vol" or which == "mean":
        v[:3] = 1.0 if which == "vol" else 1.0 / 3.0
        return v
    v[VOIGT_INDEX[which]] = 1.0
    return v


def _voigt_row(row: Row):
    z = np.zeros(6)
    if row.name == "vol":
        return z, _voigt_vec("vol")
    if row.name == "mean":
        return _voigt_vec("mean"), z
    kind, _, comp = row.name.partition("_")
    if kind not in ("sig", "eps") or comp not in VOIGT_INDEX:
        raise ValueError(
            f"unknown control {row.name!r}; allowed: sig_IJ or eps_IJ with IJ in "
            f"{', '.join(VOIGT_INDEX)}, 'vol', 'mean'"
        )
    v = _voigt_vec(comp)
    return (v, z) if kind == "sig" else (z, v)


def _axisym_to_voigt(axial: Row, radial: Row) -> list[tuple]:
    """Six Voigt rows equivalent to an axisymmetric pair (axis 1, radial 2 and 3)."""
    out = []
    ax_map = {"eps_a": "eps_11", "sig_a": "sig_11"}
    for row in (axial, radial):
        if row.name in ax_map:
            out.append((*_voigt_row(Row(ax_map[row.name])), row.value, row.absolute))
        elif row.name in ("eps_r", "sig_r"):
            kind = row.name[:3]
            for comp in ("22", "33"):
                out.append((*_voigt_row(Row(f"{kind}_{comp}")), row.value, row.absolute))
        elif row.name in ("vol", "mean"):
            out.append((*_voigt_row(row), row.value, row.absolute))
        elif row.name == "q":
            a = np.zeros(6)
            a[0], a[1], a[2] = 1.0, -0.5, -0.5
            out.append((a, np.zeros(6), row.value, row.absolute))
        else:
            _axisym_row(row)  # raises the error that lists the allowed rows
    if len(out) == 2:  # radial symmetry not yet imposed: sigma_22 - sigma_33 held
        a = np.zeros(6)
        a[1], a[2] = 1.0, -1.0
        out.append((a, np.zeros(6), 0.0, False))
    for comp in ("23", "13", "12"):
        out.append((*_voigt_row(Row(f"sig_{comp}")), 0.0, False))
    if len(out) != 6:
        raise ValueError(f"controls {axial.name!r}, {radial.name!r} do not define a test")
    return out


def sigma0_reduced(scene: Scene, kin: Kinematics) -> np.ndarray:
    s = np.asarray(scene.sigma0, float)
    if kin.name == "axisym":
        if not scene.axisymmetric:
            raise ValueError(f"scene {scene.name!r} is not axisymmetric; use a 3D rule")
        return s
    if scene.axisymmetric:
        return np.array([s[0], s[1], s[1], 0.0, 0.0, 0.0])
    return s


def segment_rows(scene: Scene, seg: Segment, kin: Kinematics) -> list[tuple]:
    """The control rows of one segment in ``kin``'s coordinates: (A_sigma, A_eps,
    value, absolute) each."""
    if scene.axisymmetric and kin.name == "axisym":
        if len(seg.rows) != 2:
            raise ValueError("an axisymmetric segment needs exactly 2 control rows")
        return [(*_axisym_row(r), r.value, r.absolute) for r in seg.rows]
    if scene.axisymmetric:
        return _axisym_to_voigt(*seg.rows)
    if len(seg.rows) != 6:
        raise ValueError("a general segment needs exactly 6 control rows")
    return [(*_voigt_row(r), r.value, r.absolute) for r in seg.rows]


def build_controls(scene: Scene, kin: Kinematics):
    """Per-step control arrays (numpy) for the integrator: A_sigma, A_eps, target,
    absolute, share, fraction (see integrator.Controls)."""
    A_s, A_e, tgt, ab, share, frac = [], [], [], [], [], []
    total = sum(seg.steps for seg in scene.segments)
    if total > MAX_STEPS:
        raise ValueError(
            f"scene {scene.name!r} has {total} steps; at most {MAX_STEPS} are allowed in a run"
        )
    for seg in scene.segments:
        if seg.steps < 1:
            raise ValueError(f"a segment of scene {scene.name!r} has steps={seg.steps}; need >= 1")
        rows = segment_rows(scene, seg, kin)
        a_s = np.stack([r[0] for r in rows])
        a_e = np.stack([r[1] for r in rows])
        if (
            abs(
                np.linalg.det(
                    np.concatenate([a_s, a_e], axis=1) @ np.concatenate([a_s, a_e], axis=1).T
                )
            )
            < 1e-12
        ):
            raise ValueError(f"the control rows of scene {scene.name!r} are not independent")
        t = np.array([r[2] for r in rows], float)
        a = np.array([r[3] for r in rows], bool)
        if not (seg.grading >= 1.0 or seg.grading <= -1.0):
            raise ValueError(
                f"grading={seg.grading!r} is not allowed: >= 1 (small steps first) or "
                "<= -1 (small steps last)"
            )
        x = np.arange(1, seg.steps + 1) / seg.steps
        ends = x**seg.grading if seg.grading > 0 else 1.0 - (1.0 - x) ** (-seg.grading)
        ends[-1] = 1.0
        h = np.diff(np.concatenate([[0.0], ends]))
        left = np.cumsum(h[::-1])[::-1]
        for j in range(seg.steps):
            A_s.append(a_s)
            A_e.append(a_e)
            tgt.append(t)
            ab.append(a)
            share.append(h[j])
            frac.append(h[j] / left[j])
    return (
        np.stack(A_s),
        np.stack(A_e),
        np.stack(tgt),
        np.stack(ab),
        np.array(share),
        np.array(frac),
    )


# --------------------------------------------------------------------------- builders
# Stresses in kPa and strains in percent at this boundary, as users give them.

#: The most steps one run takes (a run of this many takes some minutes; beyond, a
#: mistyped count would fill the memory before it started) and the most cycles.
MAX_STEPS = 1_000_000
MAX_CYCLES = 10_000
MAX_AXIAL_STRAIN_PCT = 100.0  # the largest |axial strain| of a monotonic scene (exclusive)
# the largest |stress| a scene takes (kPa; 1 GPa). Sand's grains crush at some tens of MPa,
# which the model does not represent; far above it, at 1e200 kPa, a strain increment's
# stress change was lost to round-off and a drained triaxial "completed" with q = 0.
MAX_STRESS_KPA = 1e6

# Chosen at the knee of run time against error (docs/performance.md): with Heun and the
# default rule, 50 graded steps keep the clean drained triaxial below 0.5 % (0.22 % dense
# at 100 kPa; at 30 steps it is 1.7 %), the undrained and constant-p' paths need 100
# (at 50: 0.69 % undrained loose, 2.3 % constant-p' dense).
DEFAULT_STEPS = {
    "drained-triaxial": 50,
    "undrained-triaxial": 100,
    "isotropic": 60,
    "oedometer": 120,
    "constant-p": 100,
    "unconfined": 200,
    "cyclic-triaxial": 5200,  # for 3 cycles: CYCLIC_STEPS_PER_QUARTER per quarter cycle
    "simple-shear": 200,
    "mixed": 200,
}


# Cyclic triaxial: 400 steps per quarter cycle (a strain of 0.5 % at the default
# amplitude) keep it below 0.5 %: each reloading after a reversal, where many contacts
# reach their yield surfaces within a few steps, converges at first order in q (clean
# dense sand, against axisym-512 extrapolated in the steps: 6.1 / 2.6 / 1.3 / 0.37 % at
# 33 / 66 / 132 / 400 per quarter; eps_v 0.57 % already at 33, the rule's 0.2 % beyond;
# benchmarks/scene_defaults.py, docs/numerics.md 2.3, docs/performance-history.md session 7)
CYCLIC_STEPS_PER_QUARTER = DEFAULT_STEPS["cyclic-triaxial"] // 13

# Monotonic shearing from an isotropic state: stress rises fastest at the start, so steps
# are graded, step j ending at (j / N) ** MONOTONIC_GRADING of the strain.
MONOTONIC_GRADING = 2.0


def _float(name, value) -> float:
    """``float(value)``, an integer too large for a float as an infinity of its sign (a
    bound checked next refuses it by its value, where ``float`` raised OverflowError);
    what is no number (None, a list, 'abc', and a number's text '5' or a bool, which
    ``float`` would read as one) refused by ``name``."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a number")
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a number") from None


def _pos(name, value, *, allow_zero=False):
    v = _float(name, value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        allowed = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}={value!r} is not allowed; it must be finite and {allowed}")
    return v


def _stress(name, value, *, allow_zero=False):
    """A stress in kPa: finite, > 0 (>= 0 with ``allow_zero``) and at most
    :data:`MAX_STRESS_KPA`."""
    v = _pos(name, value, allow_zero=allow_zero)
    _at_most_max_stress(name, value, v)
    return v


def _at_most_max_stress(name, value, v):
    if abs(v) > MAX_STRESS_KPA:
        raise ValueError(
            f"{name}={value!r} is not allowed; a stress must be at most {MAX_STRESS_KPA:g} kPa "
            "in magnitude (1 GPa: sand's grains crush at some tens of MPa, which the model "
            "does not represent)"
        )


def _finite(name, value):
    v = _float(name, value)
    if not np.isfinite(v):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a finite number")
    return v


def _below(name, value, v, other, other_value, w):
    if not v < w:
        raise ValueError(
            f"{name}={value!r} is not allowed; an unloading must end below {other}={other_value!r}"
        )


def _above_start(stress_end_kpa, s1, p0_kpa, p0):
    """Refuse a loading that does not load: ``stress_end_kpa`` not above ``p0_kpa`` (it ran
    an unloading, unsaid, where the scene's unloading is ``unload_to_kpa``)."""
    if not s1 > p0:
        raise ValueError(
            f"stress_end_kpa={stress_end_kpa!r} is not allowed; the loading must end above "
            f"p0_kpa={p0_kpa!r}, where it starts (to unload, load above it first and then "
            "give unload_to_kpa=STRESS, below the end of the loading)"
        )


def _k0(k0, p0_kpa, p0) -> float:
    """The ratio k0 of the initial radial (or in-plane) to the axial (or normal) effective
    stress: > 0, finite, and k0 * p0 at most :data:`MAX_STRESS_KPA`."""
    k0_in, k0 = k0, _pos("k0", k0)
    if k0 * p0 * 1000 > MAX_STRESS_KPA:
        raise ValueError(
            f"k0={k0_in!r} with p0_kpa={p0_kpa!r} is not allowed; k0 * p0_kpa, the initial "
            f"radial stress (simple shear: sigma_11 and sigma_33), must be at most "
            f"{MAX_STRESS_KPA:g} kPa"
        )
    return k0


def _nonzero_strain(axial_strain_pct):
    ea = _float("axial_strain_pct", axial_strain_pct) / 100
    if ea == 0 or not np.isfinite(ea):
        raise ValueError(f"axial_strain_pct={axial_strain_pct!r} must be finite and nonzero")
    return _axial_strain(axial_strain_pct, ea)


def _axial_strain(axial_strain_pct, ea):
    """``ea`` (a fraction), refused from 100 % on: a sample of no height (or twice its
    own in extension), far outside what the small-strain kinematics describe."""
    if not abs(ea) < MAX_AXIAL_STRAIN_PCT / 100:
        raise ValueError(
            f"axial_strain_pct={axial_strain_pct!r} is not allowed; it must be within "
            f"(-{MAX_AXIAL_STRAIN_PCT:g}, {MAX_AXIAL_STRAIN_PCT:g}) % (a triaxial test ends "
            "at 20-30 %)"
        )
    return ea


def _marks_default_steps(builder):
    """Record on the scene whether ``steps`` was left to its default."""
    sig = inspect.signature(builder)

    @functools.wraps(builder)
    def wrapper(*args, **kwargs):
        scene = builder(*args, **kwargs)
        if sig.bind(*args, **kwargs).arguments.get("steps") is None:
            scene = dataclasses.replace(scene, default_steps=True)
        return scene

    return wrapper


def _count(name, value, most):
    """A whole number from 1 to ``most`` (an integral float too; not a bool or a string)."""
    return whole(name, value, 1, most)


def _steps(name, steps):
    return DEFAULT_STEPS[name] if steps is None else _count("steps", steps, MAX_STEPS)


def _number(name, value):
    """A finite number, given as one (a TOML string or bool is refused, not converted)."""
    if not is_number(value):
        raise ValueError(f"{name}={value!r} is not allowed; it must be a number")
    return _finite(name, value)


@_marks_default_steps
def drained_triaxial(p0_kpa=100.0, axial_strain_pct=20.0, steps=None, k0=1.0) -> Scene:
    """Drained triaxial compression (axial strain > 0) or extension (< 0), radial stress
    held, from an isotropic state p0 (``k0`` = 1) or from sigma'_a = p0, sigma'_r = k0 p0
    (an anisotropically consolidated sample: every contact placed on its yield surface
    at that stress, as :func:`micromech.integrator.initial_state` does)."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    k0 = _k0(k0, p0_kpa, p0)
    ea = _nonzero_strain(axial_strain_pct)
    n = _steps("drained-triaxial", steps)
    seg = Segment((Row("eps_a", ea, True), Row("sig_r", 0.0)), n, MONOTONIC_GRADING)
    return Scene("drained-triaxial", True, (p0, k0 * p0), (seg,))


@_marks_default_steps
def undrained_triaxial(
    p0_kpa=100.0, axial_strain_pct=20.0, steps=None, cavitation_kpa=None, k0=1.0
) -> Scene:
    """Undrained (constant volume) triaxial compression or extension; total radial
    stress constant, so u = k0 p0 - sigma'_r. It starts from p0 (``k0`` = 1) or from
    sigma'_a = p0, sigma'_r = k0 p0, as :func:`drained_triaxial` does.

    ``cavitation_kpa`` U: the pore water cavitates where u falls to -U (kPa, > 0; for a
    test under a back pressure BP, about BP + 100 kPa: water cavitates near zero
    absolute pressure). From there the sample takes in the volume its dilatancy asks
    for at that u, sigma'_r held at k0 p0 + U, as a drained test does, until it has
    contracted back to its volume (:func:`build_cavitation`). None: no limit on u, a
    dense sand's suction grows without bound (MODEL.md section 6: saturated,
    incompressible grains and water)."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    k0 = _k0(k0, p0_kpa, p0)
    ea = _nonzero_strain(axial_strain_pct)
    n = _steps("undrained-triaxial", steps)
    cav = None if cavitation_kpa is None else _stress("cavitation_kpa", cavitation_kpa) / 1000
    seg = Segment((Row("eps_a", ea, True), Row("vol", 0.0)), n, MONOTONIC_GRADING)
    return Scene("undrained-triaxial", True, (p0, k0 * p0), (seg,), drained=False, cavitation=cav)


def build_cavitation(scene: Scene, kin: Kinematics):
    """The arrays of ``integrator.Cavitation`` for a scene with ``cavitation`` (None for
    one without): (A_sigma, A_eps, held, level, radial).

    While the pore water has cavitated, each step runs the drained rows: the 'vol' row
    of the undrained segments replaced by sig_r held at ``level`` = sigma'_r0 + U, where
    u = sigma'_r0 - sigma'_r = -U (sigma'_r0 the initial radial stress; ``held`` marks
    the rows that hold it: sig_r on the axisymmetric kinematics, sig_22 and sig_33 on a
    3D rule); the other rows are the segment's own, and ``radial`` . sigma is sigma'_r."""
    if scene.cavitation is None:
        return None
    if scene.drained or not scene.axisymmetric:
        raise ValueError(
            f"cavitation is not allowed for scene {scene.name!r}: it needs an undrained "
            "axisymmetric programme (a pore pressure u = sigma'_r0 - sigma'_r)"
        )
    first = scene.segments[0].rows
    if any(s.rows[0].name != first[0].name or s.rows[1] != Row("vol") for s in scene.segments):
        raise ValueError(
            "cavitation needs segments of one axial row each with the volume held ('vol')"
        )
    level = scene.sigma0[1] + scene.cavitation
    base = segment_rows(scene, scene.segments[0], kin)
    alt = segment_rows(scene, Segment((first[0], Row("sig_r", level, True)), 1), kin)
    A_s = np.stack([r[0] for r in alt])
    A_e = np.stack([r[1] for r in alt])
    same = [
        np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        for a, b in zip(alt, base, strict=True)
    ]
    held = ~np.array(same)
    radial = np.array([0.0, 1.0]) if kin.name == "axisym" else np.array([0, 0.5, 0.5, 0, 0, 0])
    return A_s, A_e, held, np.asarray(level, float), radial


@_marks_default_steps
def constant_p(p0_kpa=100.0, axial_strain_pct=20.0, steps=None) -> Scene:
    """Drained shear at constant mean effective stress p'."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    ea = _nonzero_strain(axial_strain_pct)
    n = _steps("constant-p", steps)
    seg = Segment((Row("eps_a", ea, True), Row("mean", 0.0)), n, MONOTONIC_GRADING)
    return Scene("constant-p", True, (p0, p0), (seg,))


@_marks_default_steps
def isotropic(p0_kpa=10.0, stress_end_kpa=1000.0, unload_to_kpa=None, steps=None) -> Scene:
    """Isotropic compression from p0 to stress_end, above it (and unloading to unload_to,
    below stress_end)."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    p1 = _stress("stress_end_kpa", stress_end_kpa) / 1000
    _above_start(stress_end_kpa, p1, p0_kpa, p0)
    n = _steps("isotropic", steps)

    # graded as monotonic shearing is, with the small steps where p' is low (first when
    # loading, last when unloading): from a low p0 a uniform first step would multiply
    # p' several times where the packing is softest. At the default 60 steps the error
    # is 0.034 % graded against 0.56 % uniform (dense clean sand, 10 -> 1000 kPa,
    # benchmarks/scene_defaults.py; docs/performance.md)
    def graded(a, b):
        return MONOTONIC_GRADING if b > a else -MONOTONIC_GRADING

    segs = [Segment((Row("sig_a", p1, True), Row("sig_r", p1, True)), n, graded(p0, p1))]
    if unload_to_kpa is not None:
        p2 = _stress("unload_to_kpa", unload_to_kpa) / 1000
        _below("unload_to_kpa", unload_to_kpa, p2, "stress_end_kpa", stress_end_kpa, p1)
        segs.append(Segment((Row("sig_a", p2, True), Row("sig_r", p2, True)), n, graded(p1, p2)))
    return Scene("isotropic", True, (p0, p0), tuple(segs))


@_marks_default_steps
def oedometer(p0_kpa=10.0, stress_end_kpa=400.0, unload_to_kpa=None, steps=None) -> Scene:
    """Oedometric (K0) loading in axial stress from p0 to stress_end, above it, at zero
    radial strain, and optional unloading to unload_to, below stress_end."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    s1 = _stress("stress_end_kpa", stress_end_kpa) / 1000
    _above_start(stress_end_kpa, s1, p0_kpa, p0)
    n = _steps("oedometer", steps)
    segs = [Segment((Row("sig_a", s1, True), Row("eps_r", 0.0)), n)]
    if unload_to_kpa is not None:
        s2 = _stress("unload_to_kpa", unload_to_kpa) / 1000
        _below("unload_to_kpa", unload_to_kpa, s2, "stress_end_kpa", stress_end_kpa, s1)
        segs.append(Segment((Row("sig_a", s2, True), Row("eps_r", 0.0)), n))
    return Scene("oedometer", True, (p0, p0), tuple(segs))


@_marks_default_steps
def unconfined(axial_strain_pct=2.0, steps=None, p0_kpa=0.0) -> Scene:
    """Unconfined compression (sigma_3 = 0); meaningful only with adhesion."""
    p0 = _stress("p0_kpa", p0_kpa, allow_zero=True) / 1000
    ea = _axial_strain(axial_strain_pct, _pos("axial_strain_pct", axial_strain_pct) / 100)
    n = _steps("unconfined", steps)
    seg = Segment((Row("eps_a", ea, True), Row("sig_r", 0.0)), n, MONOTONIC_GRADING)
    return Scene("unconfined", True, (p0, p0), (seg,), needs_bonds=True)


@_marks_default_steps
def cyclic_triaxial(
    p0_kpa=100.0,
    amplitude_pct=0.5,
    cycles=3,
    mean_pct=0.0,
    control="strain",
    q_amplitude_kpa=None,
    steps=None,
) -> Scene:
    """Drained cyclic triaxial loading with reversals: axial strain between
    mean +- amplitude (control='strain'), or deviator q between +- q_amplitude
    (control='stress'), starting from the isotropic state. A q_amplitude_kpa under
    strain control, or a mean_pct other than 0 under stress control, is refused (the
    programme would not use it)."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    if control == "strain" and q_amplitude_kpa is not None:
        raise ValueError(
            f"q_amplitude_kpa={q_amplitude_kpa!r} is not allowed with control='strain' (strain "
            "cycles of amplitude_pct); cycles of q need control='stress'"
        )
    if control == "stress" and not (is_number(mean_pct) and mean_pct == 0):
        raise ValueError(
            f"mean_pct={mean_pct!r} is not allowed with control='stress' (cycles of q "
            "between +- q_amplitude_kpa); a mean strain needs control='strain'"
        )
    cycles = _count("cycles", cycles, MAX_CYCLES)
    quarters = 4 * cycles + 1  # a quarter cycle first, then half cycles
    # the default is DEFAULT_STEPS' for the default three cycles, the same per cycle
    n = _steps(
        "cyclic-triaxial", steps if steps is not None else CYCLIC_STEPS_PER_QUARTER * quarters
    )
    per = max(1, n // quarters)
    segs = []
    if control == "strain":
        a = _pos("amplitude_pct", amplitude_pct) / 100
        m = _finite("mean_pct", mean_pct) / 100
        if not abs(m) + a < MAX_AXIAL_STRAIN_PCT / 100:
            raise ValueError(
                f"amplitude_pct={amplitude_pct!r} with mean_pct={mean_pct!r} is not allowed; "
                f"|mean_pct| + amplitude_pct must be below {MAX_AXIAL_STRAIN_PCT:g} % (a "
                "cyclic test reaches a few %)"
            )
        targets = [m + a] + [m - a, m + a] * cycles
        first = Segment((Row("eps_a", targets[0], True), Row("sig_r", 0.0)), per)
        segs.append(first)
        for t in targets[1:]:
            segs.append(Segment((Row("eps_a", t, True), Row("sig_r", 0.0)), 2 * per))
    elif control == "stress":
        if q_amplitude_kpa is None:
            raise ValueError("control='stress' needs q_amplitude_kpa")
        qa = _stress("q_amplitude_kpa", q_amplitude_kpa) / 1000
        targets = [qa] + [-qa, qa] * cycles
        segs.append(Segment((Row("q", targets[0], True), Row("sig_r", 0.0)), per))
        for t in targets[1:]:
            segs.append(Segment((Row("q", t, True), Row("sig_r", 0.0)), 2 * per))
    else:
        raise ValueError(f"control={control!r}; allowed: 'strain', 'stress'")
    return Scene("cyclic-triaxial", True, (p0, p0), tuple(segs))


@_marks_default_steps
def simple_shear(
    p0_kpa=100.0, shear_strain_pct=10.0, constant_volume=True, k0=1.0, steps=None
) -> Scene:
    """Simple shear in the 1-2 plane (shear strain gamma = 2 eps_12), normal direction 2.

    constant_volume: all normal strains held (undrained-like, the normal stress varies);
    otherwise the normal stress sigma_22 is held and eps_11 = eps_33 = 0. Starts from
    sigma_22 = p0 and sigma_11 = sigma_33 = k0 p0 (k0 = 1: isotropic)."""
    p0 = _stress("p0_kpa", p0_kpa) / 1000
    g = _pos("shear_strain_pct", shear_strain_pct) / 100
    if not g < MAX_AXIAL_STRAIN_PCT / 100:
        raise ValueError(
            f"shear_strain_pct={shear_strain_pct!r} is not allowed; it must be below "
            f"{MAX_AXIAL_STRAIN_PCT:g} % (a simple shear test ends at 10-30 %)"
        )
    k0 = _k0(k0, p0_kpa, p0)
    n = _steps("simple-shear", steps)
    normal = Row("eps_22", 0.0) if constant_volume else Row("sig_22", 0.0)
    rows = (
        Row("eps_11", 0.0),
        normal,
        Row("eps_33", 0.0),
        Row("sig_23", 0.0),
        Row("sig_13", 0.0),
        Row("eps_12", g / 2, True),
    )
    sigma0 = (k0 * p0, p0, k0 * p0, 0.0, 0.0, 0.0)
    name = "simple-shear"
    return Scene(
        name,
        False,
        sigma0,
        (Segment(rows, n, MONOTONIC_GRADING),),
        info={"constant_volume": constant_volume},
    )


def mixed_path(sigma0_kpa, segments) -> Scene:
    """A general mixed path from a table.

    ``sigma0_kpa``: initial stress, 6 Voigt components (11, 22, 33, 23, 13, 12) in kPa,
    or one number for an isotropic start. ``segments``: a list of dicts, each with
    ``steps`` and, for any of the six components, either ``sigma_IJ_kpa`` (absolute
    target) or ``eps_IJ_pct`` (absolute target); components not named keep their stress.
    """
    given = list(sigma0_kpa) if isinstance(sigma0_kpa, (list, tuple, np.ndarray)) else [sigma0_kpa]
    s0 = np.array([_number("sigma0_kpa", x) for x in given])
    for x in s0:
        _at_most_max_stress("sigma0_kpa", sigma0_kpa, x)
    s0 = s0 / 1000
    if s0.size == 1:
        if not s0[0] > 0:
            raise ValueError(
                f"sigma0_kpa={sigma0_kpa!r} is not allowed; an isotropic start needs a "
                "compressive stress > 0"
            )
        s0 = np.array([s0[0]] * 3 + [0.0] * 3)
    if s0.size != 6:
        raise ValueError(f"sigma0_kpa must have 1 or 6 components, got {s0.size}")
    if not isinstance(segments, (list, tuple)) or not all(isinstance(s, dict) for s in segments):
        raise ValueError(
            f"segments={segments!r} is not allowed; it must be a list of dicts, each with "
            "steps and sigma_IJ_kpa or eps_IJ_pct targets"
        )
    segs = []
    for i, seg in enumerate(segments):
        seg = dict(seg)
        # (counted from 1, as [[segments]] tables are read, and as calibrate's tests[N])
        at = f"segment {i + 1} of {len(segments)}"
        steps = seg.pop("steps", DEFAULT_STEPS["mixed"])
        try:
            steps = _count("steps", steps, MAX_STEPS)
        except ValueError as exc:
            raise ValueError(f"{at}: {exc}") from None
        rows = []
        for comp in ("11", "22", "33", "23", "13", "12"):
            s_key, e_key = f"sigma_{comp}_kpa", f"eps_{comp}_pct"
            if s_key in seg and e_key in seg:
                raise ValueError(f"{at}: give {s_key} or {e_key}, not both")
            if e_key in seg:
                name, value = f"{at}: {e_key}", seg.pop(e_key)
                eps = _number(name, value)
                if not abs(eps) < MAX_AXIAL_STRAIN_PCT:
                    raise ValueError(
                        f"{name}={value!r} is not allowed; a strain target must be within "
                        f"(-{MAX_AXIAL_STRAIN_PCT:g}, {MAX_AXIAL_STRAIN_PCT:g}) %"
                    )
                rows.append(Row(f"eps_{comp}", eps / 100, True))
            elif s_key in seg:
                name, value = f"{at}: {s_key}", seg.pop(s_key)
                sig = _number(name, value)
                _at_most_max_stress(name, value, sig)
                rows.append(Row(f"sig_{comp}", sig / 1000, True))
            else:
                rows.append(Row(f"sig_{comp}", 0.0))
        if seg:
            raise ValueError(
                f"{at}: unknown keys {sorted(seg)}; allowed: steps, sigma_IJ_kpa, "
                "eps_IJ_pct with IJ in 11, 22, 33, 23, 13, 12"
            )
        segs.append(Segment(tuple(rows), steps))
    if not segs:
        raise ValueError("a mixed path needs at least one segment")
    total = sum(seg.steps for seg in segs)
    if total > MAX_STEPS:  # (here, where a path file's reader names the file)
        raise ValueError(
            f"the segments' steps add up to {total}; at most {MAX_STEPS} are allowed in a run"
        )
    return Scene("mixed", False, tuple(s0), tuple(segs))


SCENES = {
    "drained-triaxial": drained_triaxial,
    "undrained-triaxial": undrained_triaxial,
    "isotropic": isotropic,
    "oedometer": oedometer,
    "constant-p": constant_p,
    "unconfined": unconfined,
    "cyclic-triaxial": cyclic_triaxial,
    "simple-shear": simple_shear,
}
