"""``python -m lrbo_lib.cli``: the ``lrbo`` command (the CLI is a package)."""

import sys

from . import main

sys.exit(main())
