"""``python -m daemon.cli``: the ``sockd`` command without the console script."""

import sys

from daemon.cli import main

sys.exit(main())
