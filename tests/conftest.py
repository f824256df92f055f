"""Tests run in float64; the library itself never changes global JAX configuration.

The command line keeps compiled programs in ``~/.cache/micromech/jax`` by default
(micromech.program_cache); the tests that call it in-process would then share that
directory, and set it for every later test of the process. They keep nothing unless a
test names a directory of its own (``--compile-cache``, ``program_cache.set_directory``)."""

import os

import jax

jax.config.update("jax_enable_x64", True)
os.environ.setdefault("MICROMECH_COMPILE_CACHE", "off")
