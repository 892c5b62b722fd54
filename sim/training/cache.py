"""Where the self-labelled training sets are cached, and the digest that names them.

A cached set is named by a digest of the code it came from (the simulated world, its robot
and the labelling), so that a change to any of it builds the set afresh instead of training
on stale samples. One folder for all: ``$WIRING_BT_CACHE``, else ``~/.cache/wiring-bt``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path


def cache_dir() -> Path:
    """The cache folder (not created)."""
    return Path(os.environ.get("WIRING_BT_CACHE") or Path.home() / ".cache" / "wiring-bt")


def world_sources() -> list[Path]:
    """The simulator's code and scenes and the robot model: what every simulated sample
    depends on."""
    import sim
    from wiring_bt.robot import panda_urdf

    sim_dir = Path(sim.__file__).parent
    # (sim/training/ is not the world: each set adds its own labelling code to the digest.)
    return [*sorted(sim_dir.glob("*.py")), *sorted((sim_dir / "scenes").glob("*.yaml")), Path(panda_urdf())]


def sources_digest(labelling: Iterable[Path]) -> str:
    """10 hex digits of SHA-256 over :func:`world_sources` and the ``labelling`` files."""
    digest = hashlib.sha256()
    for source in [*world_sources(), *labelling]:
        digest.update(source.read_bytes())
    return digest.hexdigest()[:10]
