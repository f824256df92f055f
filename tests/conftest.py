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


#: seconds of each file's tests in one process (``pytest -n 0 --junitxml``, summed per
#: file, session 29 on a shared 2-core machine; files under 5 s left out). Only their
#: order matters: a stale number costs balance, never a test.
FILE_SECONDS = {
    "test_benchmarks.py": 129,
    "test_hard_paths.py": 160,
    "test_integrator.py": 107,
    "test_notebooks.py": 84,
    "test_program_cache.py": 84,
    "test_calibrate_twin.py": 75,
    "test_calibrate_model.py": 64,
    "test_complex_step.py": 64,
    "test_fuzz.py": 63,
    "test_cli.py": 61,
    "test_symmetry.py": 56,
    "test_gradients.py": 53,
    "test_calibrate_run.py": 50,
    "test_homogenisation.py": 33,
    "test_calibrate_interp.py": 31,
    "test_cavitation.py": 30,
    "test_bad_input.py": 22,
    "test_paper.py": 20,
    "test_calibrate_optimise.py": 20,
    "test_scenes.py": 17,
    "test_gradients_singular.py": 12,
    "test_calibrate_kfsdb.py": 11,
    "test_calibrate_sensitivity.py": 11,
    "test_contact.py": 10,
    "test_analysis.py": 10,
    "test_calibrate_threads.py": 9,
    "test_readme.py": 16,
}


def pytest_collection_modifyitems(config, items):
    """The longest files first, each file's tests in their own order (a stable sort).

    ``--dist loadfile`` hands a worker the next file of the collection when it is
    nearly done (``--no-loadscope-reorder``: xdist's default order, most tests first,
    put the long files of few tests last: the notebooks, the fuzzing, BatchedModel's
    adjoints). Longest first, the last files handed out are short and the two workers
    end together."""
    items.sort(key=lambda item: -FILE_SECONDS.get(item.path.name, 0))
