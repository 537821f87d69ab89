"""``python -m meshlab_plugin``: see ``meshlab_plugin.cli``."""

import sys

from .cli import main

sys.exit(main())
