"""``python -m flymimic``: the ``flymimic`` command."""

import sys

from flymimic.cli import main

sys.exit(main())
