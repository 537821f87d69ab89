"""``python -m varoffset_core``: the ``varoffset`` command line."""

from .cli import console_main

console_main()
