"""micromech: the Chang-Hicher microstructural model of sand and grouted sand in JAX."""

from . import scenes
from ._compile import jit
from .integrator import Config
from .observables import Result
from .orientations import Rule, get_rule
from .params import (
    CLEAN,
    FONTAINEBLEAU,
    INTRA_J,
    GroutParams,
    Material,
    SandParams,
    fad0_from_cement_content,
    from_public,
    material,
    to_public,
    void_ratio_from_density_index,
    with_public,
)
from .simulate import config_for, make_simulator, simulate

__all__ = [
    "CLEAN",
    "FONTAINEBLEAU",
    "INTRA_J",
    "Config",
    "GroutParams",
    "Material",
    "Result",
    "Rule",
    "SandParams",
    "config_for",
    "fad0_from_cement_content",
    "from_public",
    "get_rule",
    "jit",
    "make_simulator",
    "material",
    "scenes",
    "simulate",
    "to_public",
    "void_ratio_from_density_index",
    "with_public",
]
__version__ = "0.1.0"
