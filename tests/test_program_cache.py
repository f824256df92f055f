"""The on-disk cache of compiled programs (``micromech.program_cache``, also
``calibrate.program_cache``): a later process loads the program an earlier one compiled
(a calibration's, a simulation's), without tracing it, and gets the same numbers; any
change of what the program is built from is another key; an entry that cannot be read
is compiled again; the cache stays bounded."""

from __future__ import annotations

import dataclasses
import functools
import os
import subprocess
import sys
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import calibrate.cli as cal_cli
import calibrate.objective as obj_mod
import micromech as mm
from calibrate.model import BatchedModel, TestSpec
from calibrate.transforms import Transform
from micromech import program_cache, scenes

GROUTED = mm.material("fontainebleau", "intra-j-0.175")
E0 = 0.57
Z = np.log([300.0, 2.0])


def _objective(steps: int = 5) -> obj_mod.Objective:
    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 2.0, steps=steps), E0)]
    model = BatchedModel(specs, GROUTED, ("fad0_n", "beta"), scheme="euler", bender=False)
    series = obj_mod.Series(0, "q_kPa", np.array([0.5, 1.0, 2.0]), np.array([50.0, 90, 120]))
    return obj_mod.Objective(model, [series], Transform.for_names(model.names))


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """The cache on, in a fresh directory, and the in-process programs forgotten (as
    in a fresh process)."""
    monkeypatch.setattr(program_cache, "_directory", None)
    monkeypatch.setattr(obj_mod, "_COMPILED", {})
    program_cache.set_directory(tmp_path / "programs")
    return tmp_path / "programs"


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """One objective compiled with the cache on: (its entry's name, the entry's bytes,
    its evaluation at Z), for the tests that load it (one compile for the module)."""
    where = tmp_path_factory.mktemp("stored")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(program_cache, "_directory", where)
        mp.setattr(obj_mod, "_COMPILED", {})
        first = _objective()
        ev = first.evaluate(Z)
    assert not first.program_loaded
    (entry,) = where.glob("*.program")
    return entry.name, entry.read_bytes(), ev


def _no_compile(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("compiled, where the program should have been loaded")

    monkeypatch.setattr(obj_mod, "_compile", refuse)


def test_a_later_process_loads_the_program_and_gets_the_same_numbers(
    cache_dir, stored, monkeypatch
):
    name, blob, ev1 = stored
    cache_dir.mkdir()
    (cache_dir / name).write_bytes(blob)  # kept by an earlier process
    _no_compile(monkeypatch)
    second = _objective()
    assert second.program_kept() and not _objective(steps=6).program_kept()
    ev2 = second.evaluate(Z)
    assert second.program_loaded
    np.testing.assert_array_equal(ev2.r, ev1.r)
    np.testing.assert_array_equal(ev2.J, ev1.J)
    assert np.all(np.isfinite(ev1.J)) and np.any(ev1.J != 0)
    # within the process the program is then shared as before, from memory
    third = _objective()
    third.evaluate(Z)
    assert not third.program_loaded and third._compiled is second._compiled


def test_another_shape_or_option_is_another_key(cache_dir):
    obj = _objective()
    opts = obj_mod.CPU_OPTIONS
    k = program_cache.key("p", obj.static_key(), opts)
    assert k == program_cache.key("p", _objective().static_key(), opts)  # stable text
    assert k != program_cache.key("p", _objective(steps=6).static_key(), opts)
    assert k != program_cache.key("p", obj.static_key(), obj_mod.CPU_FAST_OPTIONS)
    assert k != program_cache.key("q", obj.static_key(), opts)
    with jax.enable_x64(False):
        assert k != program_cache.key("p", obj.static_key(), opts)
    program_cache.set_directory(None)
    assert program_cache.key("p", obj.static_key(), opts) is None  # off


def test_a_change_of_the_source_is_another_key(cache_dir, monkeypatch):
    static = _objective().static_key()
    before = program_cache.key("p", static, {})
    sources = program_cache._package_sources()
    edited = [(n, d + b"\n# edited") if n == "micromech/contact.py" else (n, d) for n, d in sources]
    assert any(n == "micromech/contact.py" for n, _ in sources)
    monkeypatch.setattr(program_cache, "_package_sources", lambda: edited)
    program_cache._fingerprint.cache_clear()
    try:
        assert program_cache.key("p", static, {}) != before
    finally:
        program_cache._fingerprint.cache_clear()


def test_a_key_without_a_stable_text_is_not_cached(cache_dir):
    def local():
        pass

    class Opaque:
        pass

    for bad in (local, lambda: None, Opaque(), functools.partial(local)):
        assert program_cache.key("p", ("shapes", bad), {}) is None
    # module-level functions, dataclasses and named tuples have one
    assert program_cache.key("p", (np.dtype("float64"), mm.material(), print, jnp.sum), {})


def test_an_entry_that_cannot_be_read_is_compiled_again(cache_dir, stored):
    name, blob, good = stored
    cache_dir.mkdir()
    entry = cache_dir / name
    entry.write_bytes(blob[: len(blob) // 2])  # cut short
    assert program_cache.load(entry.stem) is None
    again = _objective()
    ev = again.evaluate(Z)
    assert not again.program_loaded
    np.testing.assert_array_equal(ev.r, good.r)
    assert program_cache.load(entry.stem) is not None  # written whole again


def test_a_directory_that_cannot_be_read_is_no_entry(cache_dir):
    # Path.is_file raises for all but 'no such file' (a directory without search
    # permission, a name too long): program_kept() raised, and the calibration stopped
    # on it, where load() finds nothing and the program is compiled
    cache_dir.mkdir()
    program_cache.set_directory(cache_dir / ("x" * 300))  # (ENAMETOOLONG, also as root)
    obj = _objective()
    k = program_cache.key("residuals-and-jacobian", obj.static_key(), obj_mod.CPU_OPTIONS)
    assert k is not None and program_cache.load(k) is None
    assert not program_cache.exists(k) and not obj.program_kept()


def test_the_cache_keeps_the_most_recent_entries(cache_dir, monkeypatch):
    monkeypatch.setattr(program_cache, "MAX_ENTRIES", 2)
    keys = []
    for i in range(3):
        compiled = jax.jit(lambda x, i=i: x + i).lower(jnp.zeros(3)).compile()
        keys.append(program_cache.key("toy", (i,), {}))
        assert program_cache.save(keys[-1], compiled)
    left = sorted(p.stem for p in cache_dir.glob("*.program"))
    assert left == sorted(keys[1:])  # the oldest removed
    # a temporary file a killed writer left is removed once it is old, not while young
    old_tmp, young_tmp = (cache_dir / f".{keys[0]}.program.{s}.tmp" for s in ("ab", "cd"))
    for tmp in (old_tmp, young_tmp):
        tmp.write_bytes(b"cut short")
    hour_ago = old_tmp.stat().st_mtime - 2 * program_cache.STALE_TMP_S
    os.utime(old_tmp, (hour_ago, hour_ago))
    program_cache.save(keys[2], compiled)
    assert not old_tmp.exists() and young_tmp.exists()
    loaded = program_cache.load(keys[2])
    np.testing.assert_array_equal(np.asarray(loaded(jnp.zeros(3))), [2.0, 2.0, 2.0])
    assert program_cache.load(keys[0]) is None


def test_the_command_line_keeps_its_programs_and_leaves_jax_cache_alone(tmp_path, monkeypatch):
    updates = []
    config = types.SimpleNamespace(
        jax_compilation_cache_dir=None, update=lambda k, v: updates.append((k, v))
    )
    monkeypatch.setattr(program_cache, "jax", types.SimpleNamespace(config=config))
    monkeypatch.setattr(program_cache, "_directory", None)
    assert cal_cli.enable_compile_cache(str(tmp_path / "c")) == tmp_path / "c"
    assert updates == []  # JAX's persistent cache not switched on: it would serve the
    assert program_cache.directory() == tmp_path / "c" / "programs"  # programs unkept
    # a directory JAX was given already is kept, and the programs go beside its entries
    config.jax_compilation_cache_dir = str(tmp_path / "j")
    monkeypatch.delenv(cal_cli.CACHE_ENV, raising=False)
    cal_cli.enable_compile_cache(None)
    assert program_cache.directory() == tmp_path / "j" / "programs"
    # ... unless --compile-cache or $MICROMECH_COMPILE_CACHE names one (the user's own
    # choice for micromech won silently by JAX's)
    assert cal_cli.enable_compile_cache(str(tmp_path / "c")) == tmp_path / "c"
    assert program_cache.directory() == tmp_path / "c" / "programs"
    monkeypatch.setenv(cal_cli.CACHE_ENV, str(tmp_path / "e"))
    assert cal_cli.enable_compile_cache(None) == tmp_path / "e"
    assert program_cache.directory() == tmp_path / "e" / "programs"
    # nowhere to keep it: off, also where an earlier call had set a directory
    config.jax_compilation_cache_dir = None
    monkeypatch.setenv(cal_cli.CACHE_ENV, "off")
    assert cal_cli.enable_compile_cache(None) is None and program_cache.directory() is None
    cal_cli.enable_compile_cache(str(tmp_path / "c"))
    (tmp_path / "file").write_text("")
    assert cal_cli.enable_compile_cache(str(tmp_path / "file" / "c")) is None
    assert program_cache.directory() is None


def test_no_compile_cache_is_no_cache_after_a_command_with_one(tmp_path, capsys, monkeypatch):
    from micromech.cli import main

    monkeypatch.setattr(program_cache, "_directory", None)
    seen = []

    def run(*args, **kwargs):
        seen.append(program_cache.directory())

    monkeypatch.setattr(cal_cli, "run_config", run)
    twin = os.path.join(os.path.dirname(__file__), "..", "data", "twin", "calibrate.toml")
    out = str(tmp_path / "r.json")
    assert main(["calibrate", twin, "--out", out, "--compile-cache", str(tmp_path / "c")]) == 0
    assert main(["calibrate", twin, "--out", out, "--no-compile-cache", "--quiet"]) == 0
    capsys.readouterr()
    assert seen == [tmp_path / "c" / "programs", None]


KEEP = r"""
import sys
import jax, jax.numpy as jnp
from micromech import program_cache
program_cache.set_directory(sys.argv[1])
k = program_cache.key("toy", ("toy",), {})
fn = jax.jit(lambda x: jnp.sin(x) * 2)
c = program_cache.compile_and_keep(k, lambda: fn.lower(jnp.ones(4)).compile())
print(float(c(jnp.ones(4)).sum()))
"""


def test_a_program_that_jax_cache_served_is_not_kept(tmp_path):
    # On XLA:CPU an executable read from JAX's persistent cache serialises without its
    # kernels: kept, it failed in the next process ("Function ... not found")
    env = {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax"),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
    }

    def run(programs):
        out = subprocess.run(
            [sys.executable, "-c", KEEP, str(programs)], env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, out.stderr
        return float(out.stdout)

    first = run(tmp_path / "p1")  # compiled by XLA (JAX's cache empty): kept
    assert len(list((tmp_path / "p1").glob("*.program"))) == 1
    assert any((tmp_path / "jax").iterdir())
    second = run(tmp_path / "p2")  # served by JAX's cache: not kept
    assert not (tmp_path / "p2").exists() or not any((tmp_path / "p2").iterdir())
    assert run(tmp_path / "p1") == first == second  # the kept one loads and runs


def test_an_entry_whose_bytes_changed_is_not_loaded(cache_dir):
    # One byte of an executable's code changed (a disk error, a copy cut and mended)
    # deserialised and ran: another number (13.2 for 15.4), or an abort in LLVM. Each
    # entry holds its key and a digest of its content, checked before it is loaded.
    fn = jax.jit(lambda x: jnp.sin(x) * 2 + jnp.cos(x).sum())
    k = program_cache.key("toy", ("bytes",), {})
    assert program_cache.save(k, fn.lower(jnp.ones(4)).compile())
    entry = cache_dir / f"{k}.program"
    good = entry.read_bytes()
    for at in (len(good) // 3, len(good) // 2, 2 * len(good) // 3):
        bad = bytearray(good)
        bad[at] ^= 0x01
        entry.write_bytes(bytes(bad))
        assert program_cache.load(k) is None
    # an entry under another key's name (renamed, copied) is not that key's program
    other = program_cache.key("toy", ("other",), {})
    (cache_dir / f"{other}.program").write_bytes(good)
    assert program_cache.load(other) is None
    entry.write_bytes(good)
    np.testing.assert_allclose(
        float(program_cache.load(k)(jnp.ones(4)).sum()), float(fn(jnp.ones(4)).sum())
    )


def test_the_text_of_a_key_tells_its_values_apart(cache_dir):
    text = program_cache._stable
    # arrays: their repr rounds to 8 digits and elides long ones
    assert text(np.array([0.123456789012])) != text(np.array([0.123456789013]))
    assert text(np.zeros(2000)) != text(np.concatenate([np.zeros(1000), [1.0], np.zeros(999)]))
    assert text([1, 2]) != text((1, 2)) and text(-0.0) != text(0.0) and text(True) != text(1)
    # a dict with keys of mixed types has a text (sorting its items raised a TypeError)
    assert program_cache.key("p", ({1: 2, "a": 3},), {})
    # a function of a script or of another package is known by its name only: no key
    script = types.FunctionType((lambda: 1.0).__code__, {}, "coordination")
    script.__qualname__, script.__module__ = "coordination", "__main__"
    assert program_cache.key("p", (script,), {}) is None
    assert program_cache.key("p", (mm.material, np.sin, jnp.sum), {})


SET_TEXT = r"""
from micromech import program_cache
print(program_cache._stable(frozenset({"alpha", "beta", "gamma", "delta", "epsilon"})))
"""


def test_the_text_of_a_set_is_that_of_every_process():
    def text(seed):
        env = {**os.environ, "PYTHONHASHSEED": str(seed)}
        out = subprocess.run([sys.executable, "-c", SET_TEXT], env=env, capture_output=True)
        assert out.returncode == 0, out.stderr
        return out.stdout

    assert text(1) == text(2) == text(3)


def test_a_change_of_jax_configuration_is_another_key(cache_dir):
    static = _objective().static_key()
    before = program_cache.key("p", static, {})
    with jax.default_matmul_precision("highest"):  # (after the first key of the process)
        assert program_cache.key("p", static, {}) != before
    assert program_cache.key("p", static, {}) == before


def test_a_kept_program_that_does_not_run_is_compiled_afresh(cache_dir, stored, monkeypatch):
    # (one that JAX's persistent cache had served fails so: "Function ... not found")
    name, blob, good = stored
    cache_dir.mkdir()
    entry = cache_dir / name
    entry.write_bytes(blob)

    def broken(*args):
        raise jax.errors.JaxRuntimeError("NOT_FOUND: Function broadcast_add_fusion not found")

    monkeypatch.setattr(
        program_cache, "load", lambda k: broken if k == entry.stem and entry.exists() else None
    )
    again = _objective()
    ev = again.evaluate(Z)
    assert not again.program_loaded  # compiled, and kept again
    np.testing.assert_array_equal(ev.r, good.r)
    np.testing.assert_array_equal(ev.J, good.J)
    assert again._compiled is not broken and obj_mod._COMPILED  # in memory too
    assert [p.name for p in cache_dir.glob("*.program")] == [entry.name]


# ---------------------------------------------------------------- a simulation's program
def test_calibrate_program_cache_is_the_same_module():
    import calibrate.program_cache as old_name

    assert old_name is program_cache  # (setting its directory sets the one in use)


def _sim_module():
    import importlib

    return importlib.import_module("micromech.simulate")


@pytest.fixture
def sim_cache(tmp_path, monkeypatch):
    """The cache on in a fresh directory, and the simulation's kept programs forgotten
    (as in a fresh process)."""
    sim = _sim_module()
    monkeypatch.setattr(program_cache, "_directory", None)
    monkeypatch.setattr(sim._observe_packed, "_programs", {})
    program_cache.set_directory(tmp_path / "programs")
    return tmp_path / "programs"


def _refuse_compile(monkeypatch):
    from micromech import _compile

    def refuse(*args, **kwargs):
        raise AssertionError("compiled, where the program should have been loaded")

    monkeypatch.setattr(_compile, "compile_lowered", refuse)


def test_a_simulation_loads_the_program_an_earlier_one_kept(sim_cache, monkeypatch):
    sim = _sim_module()
    scene = scenes.drained_triaxial(100.0, 5.0, steps=20)
    plain = mm.simulate(scenes.drained_triaxial(300.0, 5.0, steps=20), GROUTED, 0.6)
    first = mm.simulate(scene, GROUTED, E0)
    assert not sim._observe_packed.last_loaded
    (entry,) = sim_cache.glob("*.program")
    monkeypatch.setattr(sim._observe_packed, "_programs", {})  # (a fresh process)
    _refuse_compile(monkeypatch)
    again = mm.simulate(scene, GROUTED, E0)
    assert sim._observe_packed.last_loaded
    for k in first.columns:
        np.testing.assert_array_equal(again[k], first[k])
    # one program serves every value of the same shapes: another p0, e0 and material
    other = mm.simulate(scenes.drained_triaxial(300.0, 5.0, steps=20), GROUTED, 0.6)
    assert list(sim_cache.glob("*.program")) == [entry]
    np.testing.assert_allclose(other["q_kPa"], plain["q_kPa"], rtol=1e-12, atol=1e-9)
    assert abs(other["q_kPa"][-1] - first["q_kPa"][-1]) > 10.0  # (not the same path)


def test_another_shape_is_another_program_and_traced_calls_keep_nothing(sim_cache):
    mm.simulate(scenes.drained_triaxial(100.0, 5.0, steps=20), mm.material(), E0)
    mm.simulate(scenes.drained_triaxial(100.0, 5.0, steps=21), mm.material(), E0)
    assert len(list(sim_cache.glob("*.program"))) == 2
    # inside a transformation the simulation is inlined into the caller's program
    scene = scenes.drained_triaxial(100.0, 2.0, steps=8)
    sim = mm.make_simulator(scene, mm.config_for(scene))
    out = jax.eval_shape(jax.grad(lambda e0: sim(mm.material(), e0)["q"][-1]), E0)
    assert out.shape == ()
    assert len(list(sim_cache.glob("*.program"))) == 2


def test_the_simulate_command_keeps_its_program(tmp_path, capsys, monkeypatch):
    from micromech.cli import main

    sim = _sim_module()
    monkeypatch.setattr(program_cache, "_directory", None)
    monkeypatch.setattr(sim._observe_packed, "_programs", {})
    cache, out = tmp_path / "c", tmp_path / "r.csv"
    argv = ["simulate", "--scene", "drained-triaxial", "--p0-kpa", "100", "--e0", "0.6"]
    argv += ["--axial-strain-pct", "5", "--steps", "20", "--out", str(out)]
    assert main([*argv, "--compile-cache", str(cache)]) == 0
    first = out.read_bytes()
    assert len(list((cache / "programs").glob("*.program"))) == 1
    monkeypatch.setattr(sim._observe_packed, "_programs", {})
    _refuse_compile(monkeypatch)
    assert main([*argv, "--compile-cache", str(cache)]) == 0
    assert sim._observe_packed.last_loaded and out.read_bytes() == first
    # --no-compile-cache: none, also after a command that had set one
    monkeypatch.undo()
    monkeypatch.setattr(sim._observe_packed, "_programs", {})
    assert main([*argv, "--no-compile-cache"]) == 0
    assert program_cache.directory() is None and out.read_bytes() == first
    # a cache directory that cannot be one is refused before anything runs
    (tmp_path / "file").write_text("")
    code = main([*argv, "--compile-cache", str(tmp_path / "file")])
    err = capsys.readouterr().err
    assert code == 2 and "--compile-cache" in err and "not a directory" in err


def test_a_later_command_loads_a_program_that_calls_lapack(tmp_path):
    # a step on a 3D rule solves with jnp.linalg.solve, a LAPACK call whose function
    # jaxlib looks up when the program is lowered: the process that loaded the program
    # (lowering nothing) died of SIGSEGV, exit 139, on every run after the first
    argv = [sys.executable, "-m", "micromech", "simulate", "--scene", "drained-triaxial"]
    argv += ["--e0", "0.6", "--axial-strain-pct", "2", "--steps", "4", "--rule", "gauss-2x6"]
    argv += ["--compile-cache", str(tmp_path / "c")]
    rows = []
    for i in (1, 2):
        out = subprocess.run([*argv, "--out", str(tmp_path / f"r{i}.csv")], capture_output=True)
        assert out.returncode == 0, out.stderr.decode()
        rows.append((tmp_path / f"r{i}.csv").read_bytes())
    assert len(list((tmp_path / "c" / "programs").glob("*.program"))) == 1
    assert rows[1] == rows[0]


def test_a_function_its_name_does_not_describe_is_not_kept(sim_cache):
    scale = jnp.asarray(3.0)
    for fn in (lambda x: x * 2.0, lambda x: x * scale):  # (a lambda, a closure)
        kept = mm.jit(fn, keep=True)
        np.testing.assert_allclose(kept(jnp.ones(3)), fn(jnp.ones(3)))
    assert not sim_cache.exists()  # nothing kept, nothing made


def _scaled_coordination(s):
    from micromech.packing import coordination_number

    @functools.wraps(coordination_number)
    def scaled(e):
        return s * coordination_number(e)

    return scaled


def test_a_function_given_another_ones_name_is_not_that_function(sim_cache):
    # functools.wraps gives a closure the name and module of micromech's coordination
    # number: its text was that function's, and the default configuration after it was
    # served the scaled one's program (q 0.2946 for 0.3058)
    from micromech.packing import coordination_number

    assert program_cache.key("p", (coordination_number,), {})
    renamed = functools.wraps(coordination_number)(lambda e: 2.0 * coordination_number(e))
    for fn in (_scaled_coordination(1.5), renamed):
        assert program_cache.key("p", (fn,), {}) is None
    scene = scenes.drained_triaxial(100.0, 2.0, steps=8)
    cfg = mm.config_for(scene, mm.material())
    scaled = dataclasses.replace(cfg, coordination=_scaled_coordination(1.5))
    q_scaled = mm.make_simulator(scene, scaled)(mm.material(), 0.6)["q"][-1]
    q = mm.make_simulator(scene, cfg)(mm.material(), 0.6)["q"][-1]
    program_cache.set_directory(None)
    q_plain = mm.make_simulator(scene, cfg)(mm.material(), 0.6)["q"][-1]
    np.testing.assert_allclose(q, q_plain, rtol=1e-12)
    assert abs(q_scaled - q_plain) > 0.01 * abs(q_plain)  # (not the same program)


def test_a_static_argument_given_by_position_is_compiled_as_by_jit(sim_cache):
    # axis given by position was taken for an array argument of its shape: the kept
    # program (axis 0) was stored under a key without the axis, and refused the call
    # with a TypeError (its input pytree), where jax.jit sums along the axis asked for
    x = jnp.arange(6.0).reshape(2, 3)
    by_name = mm.jit(jnp.sum, static_argnames=("axis",), keep=True)
    by_number = mm.jit(jnp.sum, static_argnums=(1,), keep=True)
    for axis in (0, 1):
        want = np.asarray(x).sum(axis)
        np.testing.assert_array_equal(by_name(x, axis), want)
        np.testing.assert_array_equal(by_number(x, axis), want)
        np.testing.assert_array_equal(by_number(x, axis=axis), want)
    assert not sim_cache.exists()  # nothing kept under a key that misses the axis
    for axis in (0, 1):  # by name: kept, one program per axis
        np.testing.assert_array_equal(by_name(x, axis=axis), np.asarray(x).sum(axis))
    assert len(list(sim_cache.glob("*.program"))) == 2


def test_static_values_equal_across_types_are_other_programs(sim_cache):
    # 1 == 1.0: the in-process memo of keys served the integer program to fill_value=1.0
    full = mm.jit(jnp.full, static_argnames=("shape", "fill_value"), keep=True)
    plain = jax.jit(jnp.full, static_argnames=("shape", "fill_value"))
    for value, dtype in ((1, jnp.int64), (1.0, jnp.float64), (1, jnp.int64)):
        assert plain(shape=2, fill_value=value).dtype == dtype  # (jax.jit's two programs)
        assert full(shape=2, fill_value=value).dtype == dtype
    assert len(list(sim_cache.glob("*.program"))) == 2


ISOLATION = """
from micromech import program_cache


def test_keeps_programs():
    assert program_cache.enable_compile_cache() is None  # (the shell's directory: not here)
    program_cache.set_directory({where!r})


def test_after_it():
    assert program_cache.directory() is None
"""


def test_a_test_that_keeps_programs_keeps_them_for_itself(tmp_path):
    # the conftest left a $MICROMECH_COMPILE_CACHE of the shell in place (setdefault),
    # and a directory set by a test (an in-process command) stayed set for the later ones
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    (tmp_path / "conftest.py").write_text('pytest_plugins = ["tests.conftest"]\n')
    (tmp_path / "test_isolation.py").write_text(ISOLATION.format(where=str(tmp_path / "p")))
    env = {**os.environ, "MICROMECH_COMPILE_CACHE": str(tmp_path / "shell"), "PYTHONPATH": root}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)]
    out = subprocess.run(argv, env=env, cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0 and "2 passed" in out.stdout, out.stdout + out.stderr
    assert not (tmp_path / "shell").exists()


def test_jit_arguments_are_in_the_key(sim_cache):
    # the same function jitted without donate_argnums loaded the program of one jitted
    # with it, which deleted the caller's array ("Array has been deleted" at its next use)
    donating = mm.jit(jnp.roll, keep=True, donate_argnums=0)
    x = jnp.arange(4.0)
    np.testing.assert_array_equal(donating(x, 1), [3.0, 0.0, 1.0, 2.0])
    assert x.is_deleted()  # (donated, as with jax.jit)
    plain = mm.jit(jnp.roll, keep=True)
    y = jnp.arange(4.0)
    np.testing.assert_array_equal(plain(y, 1), [3.0, 0.0, 1.0, 2.0])
    assert not plain.last_loaded and not y.is_deleted()
    np.testing.assert_array_equal(y + 1.0, [1.0, 2.0, 3.0, 4.0])
    assert len(list(sim_cache.glob("*.program"))) == 2


def test_with_jit_disabled_a_kept_function_runs_op_by_op(sim_cache):
    # (JAX_DISABLE_JIT=1 micromech simulate: 'Disable jit is not supported in the AOT
    # path', exit 2, where the command without its cache ran)
    kept = mm.jit(jnp.roll, keep=True)
    with jax.disable_jit():
        np.testing.assert_array_equal(kept(jnp.arange(4.0), 1), [3.0, 0.0, 1.0, 2.0])
    assert not sim_cache.exists()
    np.testing.assert_array_equal(kept(jnp.arange(4.0), 1), [3.0, 0.0, 1.0, 2.0])
    assert len(list(sim_cache.glob("*.program"))) == 1  # (compiled and kept once jitted)


def test_an_argument_jit_refuses_gets_jit_error(sim_cache):
    # (the kept path raised its own TypeError, "unhashable type: 'numpy.ndarray'",
    # where jax.jit's ValueError names the static value)
    kept = mm.jit(jnp.sum, static_argnames=("axis",), keep=True)
    with pytest.raises(ValueError, match=r"Non-hashable static arguments.*numpy.ndarray"):
        kept(jnp.ones((2, 3)), axis=np.array([0]))
    with pytest.raises(TypeError, match="was passed to the function at path a"):
        kept("1, 2, 3")
    assert not sim_cache.exists()


def test_a_compile_cache_under_home_is_checked_where_it_is_used(tmp_path, capsys, monkeypatch):
    """A quoted --compile-cache '~/c' was checked as the relative directory '~/c' (which
    could be made) and used as $HOME/c: a file there made the run go on without the
    cache, where a --compile-cache that cannot be one is refused before anything runs."""
    from micromech.cli import main

    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c").write_text("")
    argv = ["simulate", "--scene", "drained-triaxial", "--e0", "0.6", "--steps", "5"]
    argv += ["--axial-strain-pct", "1", "--out", str(tmp_path / "r.csv")]
    code = main([*argv, "--compile-cache", "~/c"])
    err = capsys.readouterr().err
    assert code == 2 and "--compile-cache" in err and "not a directory" in err
    assert not (tmp_path / "~").exists() and not (tmp_path / "r.csv").exists()


def test_two_threads_on_a_kept_program_that_does_not_run_both_get_the_new_one(
    cache_dir, stored, monkeypatch
):
    """Two threads (a multistart's starts, a profile's refits) called a kept program
    that does not run; the first compiled afresh and marked the program as not loaded,
    and the second, seeing it so, raised JaxRuntimeError (for a program it had not
    loaded) instead of running the new one: its start or refit, so the whole fit, failed."""
    import threading
    import time

    name, blob, good = stored
    cache_dir.mkdir()
    entry = cache_dir / name
    entry.write_bytes(blob)
    again = _objective()
    calls, second = [], threading.Event()

    def broken(*args):
        calls.append(threading.current_thread().name)
        if len(calls) == 1:  # the first caller fails once the second has called too
            second.wait(60)
        else:  # the second fails once the first has compiled afresh
            second.set()
            t0 = time.monotonic()
            while again._compiled is broken and time.monotonic() - t0 < 60:
                time.sleep(0.01)
        raise jax.errors.JaxRuntimeError("NOT_FOUND: Function broadcast_add_fusion not found")

    monkeypatch.setattr(
        program_cache, "load", lambda k: broken if k == entry.stem and entry.exists() else None
    )
    again.compile(Z)
    assert again.program_loaded and again._compiled is broken
    got, errors = {}, []

    def run(tag, z):
        try:
            got[tag] = again.evaluate(z)
        except Exception as exc:  # (the failure, asserted below)
            errors.append(exc)

    z2 = Z + 0.1
    threads = [threading.Thread(target=run, args=(t, z)) for t, z in (("a", Z), ("b", z2))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(calls) == 2
    np.testing.assert_array_equal(got["a"].r, good.r)
    assert np.all(np.isfinite(got["b"].r)) and not again.program_loaded


def _objective_of(readings: int) -> obj_mod.Objective:
    """:func:`_objective` with ``readings`` q readings from 0.2 % to 2 %."""
    specs = [TestSpec("tx", scenes.drained_triaxial(100.0, 2.0, steps=5), E0)]
    model = BatchedModel(specs, GROUTED, ("fad0_n", "beta"), scheme="euler", bender=False)
    x = np.linspace(0.2, 2.0, readings)
    series = obj_mod.Series(0, "q_kPa", x, 150.0 * np.sqrt(x), sigma=0.5 + 0.1 * x)
    return obj_mod.Objective(model, [series], Transform.for_names(model.names))


def test_series_of_other_lengths_within_a_step_share_one_program(monkeypatch):
    """A calibration whose series differ only in their numbers of readings (another
    strain range, another sample's data) used to be another program, compiled again
    (seconds, each time a notebook changed its strain range). The series are padded to
    ``padded_length`` (weight 0 past their own readings, not reported), so 17 to 32
    readings share one; the residuals and Jacobian are those of the unpadded program."""
    monkeypatch.setattr(obj_mod, "_COMPILED", {})
    assert [obj_mod.padded_length(n) for n in (1, 8, 9, 17, 32, 33, 100)] == [
        8, 8, 16, 32, 32, 64, 128
    ]  # fmt: skip
    a, b = _objective_of(17), _objective_of(32)
    assert a.static_key() == b.static_key() != _objective_of(33).static_key()
    ev_b = b.evaluate(Z)
    ev_a = a.evaluate(Z)
    assert a._compiled is b._compiled  # (compiled once)
    assert ev_a.r.shape == (17,) and ev_a.J.shape == (17, 2) and a.n_residuals == 17
    assert ev_b.r.shape == (32,) and not np.allclose(ev_b.r[:17], ev_a.r)  # (its own data)
    # the same numbers as a program without padding
    monkeypatch.setattr(obj_mod, "padded_length", lambda n: n)
    monkeypatch.setattr(obj_mod, "_COMPILED", {})
    plain = _objective_of(17)
    assert plain.static_key() != a.static_key()
    ev = plain.evaluate(Z)
    np.testing.assert_allclose(ev_a.r, ev.r, rtol=1e-13, atol=0)
    np.testing.assert_allclose(ev_a.J, ev.J, rtol=1e-12, atol=1e-14)
    assert ev_a.loss == pytest.approx(ev.loss, rel=1e-13)
    assert np.all(ev.J[:, 0] != 0)  # (fad0_n; beta does nothing in 5 steps)
    r_traced = jax.jit(lambda z, arrs: a.residuals(z, arrs)[0])(Z, a.arrays())
    np.testing.assert_allclose(r_traced, ev.r, rtol=1e-13)  # (the public one: unpadded)
