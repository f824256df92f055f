"""micromech._compile: the XLA:CPU options travel with each compile, never globally."""

import jax
import jax.numpy as jnp
import numpy as np

from micromech import _compile


def _f(x):
    return jnp.sin(x) * 2.0 + x


def test_lazy_jit_applies_the_options_and_matches_plain_jit(monkeypatch):
    fn = _compile.LazyJit(_f)
    x = jnp.linspace(0.0, 1.0, 5)
    np.testing.assert_array_equal(np.asarray(fn(x)), np.asarray(jax.jit(_f)(x)))
    if jax.default_backend() == "cpu":
        assert fn._options == _compile.CPU_OPTIONS
    assert fn._cache_size() == 1  # attribute access reaches the jitted function
    fn(x + 1.0)
    assert fn._cache_size() == 1  # same shapes: no second compile


def test_an_option_this_xla_does_not_know_is_dropped(monkeypatch):
    bogus = {**_compile.CPU_OPTIONS, "xla_cpu_no_such_option_micromech": True}
    monkeypatch.setattr(_compile, "CPU_OPTIONS", bogus)
    x = jnp.arange(3.0)
    if jax.default_backend() != "cpu":
        return
    fn = _compile.LazyJit(_f)
    np.testing.assert_allclose(np.asarray(fn(x)), np.asarray(_f(x)))
    assert "xla_cpu_no_such_option_micromech" not in fn._options
    lowered = jax.jit(_f).lower(x)
    compiled = _compile.compile_lowered(lowered)
    np.testing.assert_allclose(np.asarray(compiled(x)), np.asarray(_f(x)))


def test_the_library_leaves_global_configuration_alone():
    before = {k: getattr(jax.config, k) for k in ("jax_enable_x64", "jax_compilation_cache_dir")}
    _compile.LazyJit(_f)(jnp.ones(2))
    after = {k: getattr(jax.config, k) for k in before}
    assert before == after
