"""The ``wiring-bt`` command's entry point: catch stop signals first, then import the rest
(see :mod:`wiring_bt.signals`)."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    from .signals import catch

    with catch():
        from .cli import main as cli_main

        return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
