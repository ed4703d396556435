"""``python -m morphlib``: the same as the ``morphlib`` command."""

import sys

from morphlib.cli import main

sys.exit(main())
