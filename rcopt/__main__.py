"""``python -m rcopt``: the same as the ``rcopt`` command."""

import sys

from rcopt.cli import main

sys.exit(main())
