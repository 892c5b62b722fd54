"""The PyBullet world: the ``pybullet`` backend, scenes, wire and rope models, the tactile
pad, cameras and fault application (DESIGN §7). Imports ``wiring_bt``, never ``skills``."""
