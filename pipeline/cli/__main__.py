"""``python -m pipeline.cli``: the ``synthstab`` command."""

import sys

from pipeline.cli import main

sys.exit(main())
