"""``python -m nit_addon``: the `nit` command line."""

import sys

from .cli import main

sys.exit(main())
