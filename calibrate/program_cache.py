"""The on-disk cache of compiled programs moved to :mod:`micromech.program_cache` (the
command line's simulations keep their programs too); this name is that module."""

import sys

from micromech import program_cache

sys.modules[__name__] = program_cache
