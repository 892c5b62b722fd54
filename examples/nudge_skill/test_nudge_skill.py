"""The example skill, tested on the scripted backend (no simulator)."""

import numpy as np
from nudge_skill import Nudge

from wiring_bt.motion import Kinematics
from wiring_bt.testing import ScriptedBackend, run_on_scripted


def test_nudge_moves_the_tcp_by_the_offset(tmp_path):
    tree = "version: 1\nroot: {nudge: {offset_m: [0.0, 0.01, -0.02], speed_m_s: 0.05}}\n"
    result = run_on_scripted(tree, [Nudge], tmp_path)
    assert result.status == "SUCCESS", result.summary["reason"]
    arm = ScriptedBackend.instances[-1]
    moved = Kinematics().frame_pose(arm.q)[:3, 3] - Kinematics().frame_pose(arm.home_rad)[:3, 3]
    assert np.allclose(moved, [0.0, 0.01, -0.02], atol=1e-4)


def test_nudge_out_of_reach_fails_with_the_servos_reason(tmp_path):
    tree = "version: 1\nroot: {nudge: {offset_m: [2.0, 0.0, 0.0], speed_m_s: 0.1}}\n"
    result = run_on_scripted(tree, [Nudge], tmp_path)
    assert result.status == "FAILURE"
    assert result.summary["reason"].startswith("servo refused the step: ")
