"""``python -m ballplate`` is the same as the ``ballplate`` console script."""

import sys

from ballplate.cli import main

sys.exit(main())
