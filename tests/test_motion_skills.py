"""Motion skills in trees on the simulator: reaching, unreachable targets, halting mid-motion."""

from __future__ import annotations

import numpy as np
import pybullet as p

from sim.backend import PyBulletBackend
from sim.scene import load_scene_file
from wiring_bt.motion.kinematics import Kinematics
from wiring_bt.robot import panda_urdf
from wiring_bt.runner import Runner, RunOptions, prepare


def _run(tree_file, tmp_path, text: str, backend_class=PyBulletBackend, **options):
    opts = RunOptions(out_dir=tmp_path / "run", console=None, **options)
    return Runner(prepare(tree_file(text), opts), opts).run(backend_factory=backend_class)


def test_pinocchio_and_pybullet_agree_on_the_tcp() -> None:
    kinematics = Kinematics(panda_urdf())
    client = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(panda_urdf()), useFixedBase=True, physicsClientId=client)
        names = {
            p.getJointInfo(body, j, physicsClientId=client)[12].decode(): j
            for j in range(p.getNumJoints(body, physicsClientId=client))
        }
        rng = np.random.default_rng(0)
        for _ in range(20):
            q = rng.uniform(kinematics.lower_rad, kinematics.upper_rad)
            for joint, angle in enumerate(q):
                p.resetJointState(body, joint, angle, physicsClientId=client)
            for frame in ("tcp", "tactile_pad", "hand_camera", "flange"):
                state = p.getLinkState(body, names[frame], computeForwardKinematics=True, physicsClientId=client)
                expected = kinematics.frame_pose(q, frame)
                np.testing.assert_allclose(state[4], expected[:3, 3], atol=1e-6)
                rotation = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
                np.testing.assert_allclose(rotation, expected[:3, :3], atol=1e-6)
    finally:
        p.disconnect(physicsClientId=client)


def test_move_to_a_named_pose_then_home(tree_file, tmp_path) -> None:
    reached: dict[str, np.ndarray] = {}

    class Probe(PyBulletBackend):
        def step(self, period_s: float) -> None:
            super().step(period_s)
            reached["tcp"] = self.tcp_pose()
            reached["q"] = self.joint_state().positions_rad

    result = _run(
        tree_file,
        tmp_path,
        """
        version: 1
        backend: {kind: pybullet}
        root:
          sequence:
            children:
              - move_to: {pose: inspection, offset_m: [0, -0.05, 0]}
              - move_home: {}
        """,
        backend_class=Probe,
    )
    assert result.status == "SUCCESS", result.summary["reason"]
    home = load_scene_file("switchgear")["robot"]["home_rad"]
    np.testing.assert_allclose(reached["q"], home, atol=2e-3)


def test_an_unreachable_target_fails_with_the_reason(tree_file, tmp_path) -> None:
    result = _run(
        tree_file,
        tmp_path,
        "version: 1\nbackend: {kind: pybullet}\nroot: {move_to: {pose: W1, offset_m: [1.5, 0, 0]}}\n",
    )
    assert result.status == "FAILURE" and result.exit_code == 1
    assert result.summary["reason"].startswith("cannot reach W1: ")
    assert result.summary["failed_node"] == "move_to"


def test_a_timeout_halts_the_arm_with_a_controlled_stop(tree_file, tmp_path) -> None:
    speeds: list[float] = []

    class Probe(PyBulletBackend):
        def step(self, period_s: float) -> None:
            super().step(period_s)
            speeds.append(float(np.abs(self.joint_state().velocities_rad_s).max()))

    result = _run(
        tree_file,
        tmp_path,
        """
        version: 1
        backend: {kind: pybullet}
        root:
          timeout:
            seconds: 1.0
            child: {move_to: {pose: W4, offset_m: [0, 0.1, 0.1], speed: 0.3}}
        """,
        backend_class=Probe,
    )
    assert result.summary["reason"] == "timed out after 1 s"
    moving = max(speeds[:100])
    assert moving > 0.05  # it was moving when the timeout fired
    assert speeds[-1] < 0.01  # and came to rest before the safe stop
    # Braking, not a jolt: no tick-to-tick speed change larger than the arm's deceleration allows.
    assert np.max(np.abs(np.diff(speeds[90:]))) < 0.05


def test_simulated_runs_are_deterministic_for_a_seed(tree_file, tmp_path) -> None:
    text = """
    version: 1
    backend: {kind: pybullet, seed: 4}
    root:
      sequence:
        children:
          - open_gripper: {width_m: 0.02}
          - move_to: {pose: W2, offset_m: [0, 0, 0.03]}
          - move_linear: {offset_m: [0, 0, -0.03]}
          - close_gripper: {force_n: 3.0}
    """
    tips = []

    class Probe(PyBulletBackend):
        def close(self) -> None:
            tips.append(self.scene.wires["W2"].wire.tip_position())
            super().close()

    first = _run(tree_file, tmp_path / "a", text, backend_class=Probe)
    second = _run(tree_file, tmp_path / "b", text, backend_class=Probe)
    assert first.status == second.status == "SUCCESS"
    assert first.summary["ticks"] == second.summary["ticks"]
    np.testing.assert_array_equal(tips[0], tips[1])
