"""``python -m micromech``: the same command line as the ``micromech`` script."""

from .cli import main

raise SystemExit(main())
