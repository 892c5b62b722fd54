"""The typed skill API (issue 9): skills see the robot through the RobotBackend protocol and
the motion layer through Motion; run() matches the declared params when the class is
defined; heavy resources load in setup(); a motion skill runs on the scripted backend,
without PyBullet."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from skills.base import Skill, SkillFailure
from tests.conftest import ScriptedBackend
from wiring_bt.backend import BackendConfig, RobotBackend
from wiring_bt.motion import Kinematics, Motion, MotionExecutor
from wiring_bt.registry import Param
from wiring_bt.runner import Runner, RunOptions, prepare


def _run(path, registry, tmp_path):
    options = RunOptions(out_dir=tmp_path / "run", console=None, backend="scripted")
    return Runner(prepare(path, options, registry), options).run()


def test_a_motion_skill_runs_on_the_scripted_backend(tree_file, registry, tmp_path) -> None:
    path = tree_file(
        """
        version: 1
        root:
          sequence:
            children:
              - move_home: {}
              - move_linear: {pose: home, offset_m: [0.0, 0.0, 0.05], speed_m_s: 0.1}
              - close_gripper: {force_n: 3.0}
        """
    )
    result = _run(path, registry, tmp_path)
    assert result.status == "SUCCESS", result.summary["reason"]
    backend = ScriptedBackend.instances[-1]
    assert isinstance(backend, RobotBackend)
    start = Kinematics().frame_pose(backend.home_rad)
    end = Kinematics().frame_pose(backend.q)
    assert end[:3, 3] - start[:3, 3] == pytest.approx([0.0, 0.0, 0.05], abs=1e-4)
    assert sum(1 for name, _ in backend.calls if name == "command_joints") > 50  # streamed, one per tick


def test_closing_on_nothing_fails_with_the_reason(tree_file, registry, tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(ScriptedBackend, "object_width_m", 0.0)
    path = tree_file("version: 1\nroot: {close_gripper: {force_n: 3.0}}\n")
    result = _run(path, registry, tmp_path)
    assert result.status == "FAILURE"
    assert result.summary["reason"] == "the gripper closed on nothing (width 0.0 mm)"


def test_the_executor_is_the_motion_protocol() -> None:
    executor = MotionExecutor(ScriptedBackend(BackendConfig(kind="scripted")), Kinematics())
    assert isinstance(executor, Motion)
    assert executor.frame_pose() == pytest.approx(Kinematics().frame_pose(ScriptedBackend.home_rad))
    # What a joint move to a pose would end at, asked without moving: the IK from the seed.
    lower, upper = executor.joint_limits_rad
    assert lower == pytest.approx(Kinematics().lower_rad) and upper == pytest.approx(Kinematics().upper_rad)
    target = executor.frame_pose()
    target[:3, 3] += [0.05, -0.03, -0.02]
    q = executor.joints_for(target)
    assert Kinematics().frame_pose(q) == pytest.approx(target, abs=1e-4)
    assert not executor.busy and executor.commanded_q == pytest.approx(ScriptedBackend.home_rad)


def test_run_must_take_exactly_the_declared_params() -> None:
    with pytest.raises(TypeError, match=r"PARAMS declares speed but run\(\) does not take it"):

        class Forgetful(Skill):
            NAME = "forgetful"
            PARAMS = (Param("speed", "float", 1.0, "how fast"),)

            def run(self) -> Iterator[None]:
                yield

    with pytest.raises(TypeError, match=r"run\(\) needs width but PARAMS does not declare it"):

        class Undeclared(Skill):
            NAME = "undeclared"

            def run(self, width: float) -> None:
                return None


def test_heavy_resources_load_in_setup_before_the_first_tick(tree_file, registry, tmp_path) -> None:
    order: list[str] = []

    class Heavy(Skill):
        """Loads a model, then uses it."""

        NAME = "heavy"

        def load(self) -> None:
            order.append("load")
            self.model = np.eye(2)

        def run(self) -> None:
            order.append("run")
            if self.model is None:
                raise SkillFailure("no model")

    registry.register(Heavy.node_type(origin="tests"))
    result = _run(tree_file("version: 1\nroot: {heavy: {}}\n"), registry, tmp_path)
    assert result.status == "SUCCESS"
    assert order == ["load", "run"]


def test_a_model_that_cannot_load_stops_the_run_before_anything_moves(tree_file, registry, tmp_path) -> None:
    class Broken(Skill):
        """Its weights are missing."""

        NAME = "broken"

        def load(self) -> None:
            raise FileNotFoundError("no weights at /nowhere: run `wiring-bt train broken`")

        def run(self) -> None:
            return None

    registry.register(Broken.node_type(origin="tests"))
    result = _run(tree_file("version: 1\nroot: {broken: {}}\n"), registry, tmp_path)
    assert result.status == "ERROR"
    assert "no weights at /nowhere" in result.summary["reason"]
    assert not any(name == "command_joints" for name, _ in ScriptedBackend.instances[-1].calls)


def test_the_readme_shows_the_example_plugin_as_it_is() -> None:
    # README, "Adding a skill", quotes examples/nudge_skill; its tests run with the project's.
    from tests.conftest import REPO

    readme = (REPO / "README.md").read_text()
    skill = (REPO / "examples/nudge_skill/nudge_skill.py").read_text()
    test = (REPO / "examples/nudge_skill/test_nudge_skill.py").read_text()
    assert skill[skill.index("class Nudge(Skill):") :] in readme
    first_test = test[test.index("def test_nudge_moves") : test.index("\n\n\ndef test_nudge_out")]
    assert first_test in readme
