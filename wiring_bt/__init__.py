"""wiring-bt: a behaviour-tree task orchestrator for robotic wiring.

The engine (this package) knows behaviour trees, time, motion and backends, not wires:
the wiring know-how lives in the ``skills`` package and the simulated world in ``sim``.
"""

__version__ = "0.1.0"
