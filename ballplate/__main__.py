"""``python -m ballplate`` is the same as the ``ballplate`` console script."""

import sys

from .cli import main

sys.exit(main())
