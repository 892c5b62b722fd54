"""``python -m wiring_bt``: the ``wiring-bt`` command."""

import sys

from wiring_bt.entry import main

sys.exit(main())
