"""``python -m orchestrator`` runs the ``wmr-cosim`` command line."""

import sys

from .cli import main

sys.exit(main())
