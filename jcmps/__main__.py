"""``python -m jcmps ...`` is the ``jcmps`` command."""

import sys

from .cli import main

sys.exit(main())
