"""The PyBullet world: the ``pybullet`` backend, scenes, wire and rope models, the tactile
pad, cameras and fault application (DESIGN §7). Imports ``wiring_bt``, never ``skills``."""

import os
import sys


def _import_pybullet_quietly() -> None:
    # pybullet's C module writes "pybullet build time: ..." on stderr when first imported:
    # noise in every run's console. Imported once here with file descriptor 2 on /dev/null.
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)


_import_pybullet_quietly()
