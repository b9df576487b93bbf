"""``python -m glassgrain``: the command line (see :mod:`glassgrain.cli`)."""

import sys

from .cli import main

sys.exit(main())
