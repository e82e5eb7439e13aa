"""``python -m robustloc.inference``: the ``robustloc-stream`` command."""

import sys

from robustloc.inference.cli import main

sys.exit(main())
