"""The load steps of ``micromech.paper``'s tests, apart so that the command line's help
can name them without importing the paper module (matplotlib)."""

STEPS = 400
QUICK_STEPS = 120
