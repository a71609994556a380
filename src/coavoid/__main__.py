"""``python -m coavoid ARGS``: the command line, as ``coavoid ARGS``."""

import sys

from coavoid.cli import main

sys.exit(main())
