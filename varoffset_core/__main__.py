"""``python -m varoffset_core``: the ``varoffset`` command line."""

import sys

from .cli import main

sys.exit(main())
