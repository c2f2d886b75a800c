"""``python -m caustic_addon``: see cli.py."""

import sys

from .cli import main

sys.exit(main())
