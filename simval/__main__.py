"""``python -m simval``: the ``simval`` command line."""

import sys

from simval.cli import main

sys.exit(main())
