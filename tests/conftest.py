"""Tests run in float64; the library itself never changes global JAX configuration.

The command line keeps compiled programs in ``~/.cache/micromech/jax`` by default
(micromech.program_cache); the tests that call it in-process would then share that
directory, and set it for every later test of the process. They keep nothing unless a
test names a directory of its own (``--compile-cache``, ``program_cache.set_directory``),
also where the shell sets ``$MICROMECH_COMPILE_CACHE``, and a test that sets one sets it
for itself only (JAX's own ``JAX_COMPILATION_CACHE_DIR``, where the shell sets it, puts
the command line's programs beside its entries: within that test)."""

import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)
os.environ["MICROMECH_COMPILE_CACHE"] = "off"


@pytest.fixture(autouse=True)
def kept_programs_for_one_test():
    """Where compiled programs are kept, as nowhere after each test."""
    from micromech import program_cache

    yield
    program_cache.set_directory(None)
