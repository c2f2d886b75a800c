"""``python -m caustic_addon.bench.report``: the same as ``python -m caustic_addon bench all``."""

import sys

from .cli import main

sys.exit(main())
