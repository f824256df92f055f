"""Tests run in float64; the library itself never changes global JAX configuration."""

import jax

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``-n``, the default of pyproject's addopts, ``--dist
    loadgroup``): the tests that share a module-scoped fixture of the suite run in one
    worker, so that the fixture (a calibration, a fuzz sample) is computed once; every
    other test goes to whichever worker is free."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        for name in info.names_closure:
            defs = info.name2fixturedefs.get(name, ())
            if any(d.scope == "module" and d.func.__module__.startswith("test") for d in defs):
                item.add_marker(pytest.mark.xdist_group(item.module.__name__))
                break
