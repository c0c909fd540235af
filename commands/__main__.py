"""``python -m commands``: the ``multilayer`` command."""

import sys

from commands import main

sys.exit(main())
