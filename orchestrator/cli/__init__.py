"""The ``wmr-cosim`` command: :mod:`.main` (the parser, ``run``, ``build-fmus``),
:mod:`.supervise` (``run`` in a supervised worker), :mod:`.validate`."""

from .main import main

__all__ = ["main"]
