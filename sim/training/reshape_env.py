"""The reshaping environment the DQN learns in (thesis §5.4-5.5): the simulated reshape
cell driven tick by tick, with the same perception, action planning and pick-and-drop as
the ``reshape_rope`` skill (:mod:`skills.reshape`), so that what the agent learns from is
what it will meet in a run: the arm really grasps and drops the rope, the state comes from
the top camera's RGB through the rope segmenter.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.training.rope_data import rope_pixels
from skills.base import SkillFailure
from skills.perception.rope import NoRope, overlap, spatial_grid, state
from skills.reshape import (
    PARK_RAD,
    Action,
    Hands,
    RopeView,
    TableCamera,
    Target,
    action_features,
    choosable,
    named_target,
    observe,
    park,
    pick_and_drop,
    plan_action,
    poses_for,
    refused_after,
)
from wiring_bt.backend import BackendConfig
from wiring_bt.drive import Driver
from wiring_bt.faults import FaultPlan, parse_fault
from wiring_bt.motion.kinematics import Unreachable

K_REWARD = 10.0  # k of eq. 5.3


def reward(q_before: float, q_after: float, void: bool, k: float = K_REWARD) -> float:
    """Eq. 5.3: k·[1 + Δq / (1 − q)] for a gain, k/2 for a loss (or no change), 0 when void."""
    if void:
        return 0.0
    gain = q_after - q_before
    if gain <= 0:
        return k / 2
    return k * (1 + gain / max(1 - q_before, 1e-6))


@dataclass
class Observation:
    s: np.ndarray  # (10, 16) state
    q: float
    view: RopeView
    features: np.ndarray  # (3, 10, 16) what a grasp in each cell would do (skills.reshape.action_features)
    # M_g of the rope's true pixels in the same frame (the renderer's segmentation buffer),
    # for judging an episode only (``ReshapeEnv(truth=True)``); never the policy's input.
    truth_grid: np.ndarray | None = None


class ReshapeEnv:
    """One reshape world of seed ``seed`` with a target shape; ``step`` does a pick-and-drop."""

    def __init__(
        self,
        seed: int,
        target: tuple[str, float],
        faults: tuple[str, ...] = (),
        segmenter: Any = None,
        truth: bool = False,
    ):
        from sim.backend import PyBulletBackend
        from skills.learning.rope_segmenter import load_segmenter, rope_mask

        model = segmenter or load_segmenter()
        self.segment = lambda image: rope_mask(model, image)
        backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="reshape", seed=seed))
        backend.start(FaultPlan([parse_fault(f) for f in faults]))  # as --inject gives them
        self.driver = Driver(backend, guarded=True)
        self.hands = Hands(backend, self.driver.motion, lambda: self.driver.time_s)
        self._run(park(self.hands, np.array(PARK_RAD), "reshape"))
        frame = backend.capture("top")
        self.camera = TableCamera(frame.K, frame.T_world_cam, frame.image_rgb.shape[:2])
        self.set_target(target)
        self.steps = 0
        self.last_failure: str | None = None
        self.last_action: Action | None = None  # the last step's pick-and-drop, None if void
        self.stopped: str | None = None  # why the world cannot go on (the arm could not park)
        self.refused: set[tuple[int, int]] = set()
        self.truth = truth  # each observation also grids the rope's true pixels (truth_grid)

    def set_target(self, target: tuple[str, float]) -> None:
        """Aim at shape ``name`` turned to ``heading`` degrees, placed as the skill places a
        named target (near the view's centre, on the grid: :func:`skills.reshape.named_target`)."""
        name, heading = target
        self.target: Target = named_target(name, heading, self.camera, label=f"{name}@{heading:g}")

    def rescore(self, observation: Observation) -> Observation:
        """The same view against the current target."""
        s = state(observation.view.grid, self.target.grid)
        view = observation.view
        return Observation(s, overlap(s), view, action_features(view, self.target, s), observation.truth_grid)

    def true_overlap(self, observation: Observation) -> float | None:
        """q(s) of the rope as it really lies (its true pixels' grid against the target), or
        None without ``truth``: what the perceived q should have been."""
        if observation.truth_grid is None:
            return None
        return overlap(state(observation.truth_grid, self.target.grid))

    def close(self) -> None:
        self.driver.close()

    def _run(self, steps: Iterator[None]) -> None:
        for _ in steps:
            self.driver.tick()

    def observe(self) -> Observation:
        """Park, look, perceive (raises NoRope if the segmenter finds no rope)."""
        self._run(park(self.hands, np.array(PARK_RAD), "reshape"))
        self.driver.wait(0.2)
        # One frame either way: the segmentation buffer comes with the same render (a frame
        # more would change the episode: Bullet's getCameraImage perturbs what follows, RGB
        # alone as much as with segmentation, deterministically).
        frame = self.driver.backend.capture("top", with_segmentation=self.truth)
        view = observe(self.segment(frame.image_rgb))
        s = state(view.grid, self.target.grid)
        truth = spatial_grid(rope_pixels(self.driver.backend, frame)) if self.truth else None
        return Observation(s, overlap(s), view, action_features(view, self.target, s), truth)

    def choosable(self, s: np.ndarray) -> np.ndarray:
        """The state as a policy should choose from it: refused cells marked empty."""
        return choosable(s, self.refused)

    def step(self, observation: Observation, cell: tuple[int, int]) -> tuple[Observation | None, float, bool]:
        """Grasp in ``cell``, drop on the projection; the next observation (None if the
        rope is lost from view, or if the arm could not park to look: then ``stopped``
        says why and the grasp counts as void), the reward (eq. 5.3) and whether the grasp
        was void."""
        void = observation.s[cell] < 2
        self.last_failure = None
        self.last_action = None
        if not void:
            action = plan_action(cell, observation.view, self.target)
            self.last_action = action
            grasp, release = poses_for(action, self.camera, self.hands.motion)
            try:
                self._run(pick_and_drop(self.hands, grasp, release))
            except SkillFailure as exc:
                # Nothing grasped, a path refused, a contact: the action did not do what
                # it meant to, and counts as void (reward 0).
                self.last_failure = str(exc)
                void = True
                if not str(exc).startswith("nothing grasped"):
                    self.driver.motion.stop()
                    self.driver.wait(0.5)
        self.steps += 1
        try:
            after = self.observe()
        except NoRope:
            return None, 0.0, void
        except (SkillFailure, Unreachable) as exc:  # the arm could not even park: a lost world
            self.stopped = str(exc)
            return None, 0.0, True
        self.refused = refused_after(self.refused, cell, observation.s, after.s, void=void)
        return after, reward(observation.q, after.q, void), void
