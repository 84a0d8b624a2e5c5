"""``python -m wmr_cosim`` runs the ``wmr-cosim`` command line."""

import sys

from wmr_cosim.cli.main import main

sys.exit(main())
