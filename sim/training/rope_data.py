"""Self-labelled top-camera renders of the reshape rope, for the rope segmenter.

Each sample is a fresh reshape scene of its own seed with domain randomisation on: the
table's texture and flat clutter (paper, labels, strips of tape like the rope but flat),
the rope's colour varied about the scene's, a start shape drawn by the seed (one in six
crossed over itself, as ``rope_tangle``), the light from anywhere above. The arm is parked
out of the view, the rope left 0.3 s to settle, and one frame taken with the simulator's
segmentation buffer: the rope's pixels are the label (a chroma key, thesis §6.3, that
needs no green screen).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from wiring_bt.backend import BackendConfig
from wiring_bt.faults import FaultPlan, parse_fault

PARK_RAD = np.array([0.0, -1.2, 0.0, -2.9, 0.0, 1.9, 0.785])  # out of the top camera's view
TANGLED_SHARE = 1 / 6


@dataclass(frozen=True)
class RopeRender:
    image_rgb: np.ndarray  # (H, W, 3) uint8
    mask: np.ndarray  # (H, W) bool: the rope's pixels


def rope_pixels(backend: Any, frame: Any) -> np.ndarray:
    """(H, W) bool: the rope's pixels in ``frame`` (taken with the segmentation buffer): the
    segmenter's label, and the truth the reshape benchmark judges the perceived q by."""
    from sim.camera import decode_segmentation

    objects, _ = decode_segmentation(frame.segmentation)
    return objects == backend.scene.rope.body


def render_rope(seed: int) -> RopeRender:
    """One labelled render in the world of ``seed``."""
    from sim.backend import PyBulletBackend

    rng = np.random.default_rng([seed, 0x209E])
    faults = [parse_fault("rope_tangle")] if rng.random() < TANGLED_SHARE else []
    backend = PyBulletBackend(
        BackendConfig(kind="pybullet", scene="reshape", seed=seed, options={"domain_randomization": True})
    )
    backend.start(FaultPlan(faults))
    try:
        backend.reset_arm(PARK_RAD)
        for _ in range(30):
            backend.step(0.01)
        frame = backend.capture("top", with_segmentation=True)
        return RopeRender(frame.image_rgb.copy(), rope_pixels(backend, frame))
    finally:
        backend.close()
