"""Safe points of long library runs where the command line may stop for an interrupt.

A SIGINT's KeyboardInterrupt raised inside a callback where Python ignores exceptions
(JAX's garbage-collection callback, a ``__del__``) is printed as ``Exception ignored
in: ...`` and lost: the run went on to the end and exited 0. The command line records
every interrupt it receives and sets :data:`checkpoint` to raise KeyboardInterrupt where
one was recorded; the library calls it at points where stopping leaves its outputs as
documented (micromech.paper: after each test, and before ``summary.json`` is written).
The library's own default does nothing, and changes no signal handler.
"""

from __future__ import annotations


def _nothing() -> None:
    return None


#: called at the safe points; replaced only by micromech.cli's main, for its command
checkpoint = _nothing
