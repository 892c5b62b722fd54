"""Collisions (issue 14): planned paths checked against the cell model before anything
moves, a contact monitor on the robot's own sensing (wrist F/T, external joint torques)
that stops, backs off and fails the motion, and ``--inject collision``: a real obstacle in
the arm's path, from which the switchgear tree recovers."""

from __future__ import annotations

import json
from typing import ClassVar

import numpy as np
import pinocchio as pin
import pytest

from sim.backend import PyBulletBackend
from sim.harness import World
from tests.conftest import REPO
from wiring_bt.backend import JointState, Wrench
from wiring_bt.motion.collision import CellBody, CollisionModel
from wiring_bt.motion.kinematics import Kinematics
from wiring_bt.motion.monitor import ContactLimits, ContactMonitor
from wiring_bt.motion.trajectory import Limits, plan_joint
from wiring_bt.robot import PANDA_HOME_RAD
from wiring_bt.runner import Runner, RunOptions, prepare


def _at(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [x, y, z]
    return pose


CELL = [
    CellBody("table", (1.2, 1.2, 0.05), _at(0.35, 0.0, -0.025)),
    CellBody("rack", (0.20, 0.34, 0.08), _at(0.60, 0.0, 0.04)),
]


@pytest.fixture(scope="module")
def model() -> CollisionModel:
    return CollisionModel(cell=CELL)


@pytest.fixture(scope="module")
def kinematics() -> Kinematics:
    return Kinematics()


def _tcp_at(kinematics: Kinematics, x: float, y: float, z: float) -> np.ndarray:
    target = kinematics.frame_pose(PANDA_HOME_RAD)
    target[:3, 3] = [x, y, z]
    return kinematics.ik(target, PANDA_HOME_RAD)


def test_home_and_a_path_in_free_space_do_not_collide(model, kinematics) -> None:
    assert model.touching(PANDA_HOME_RAD, 0.02) == []
    path = plan_joint(PANDA_HOME_RAD, _tcp_at(kinematics, 0.45, -0.1, 0.25), Limits.panda())
    assert model.check(path, 0.02) is None


def test_a_path_into_the_rack_collides_naming_the_bodies_and_where(model, kinematics) -> None:
    path = plan_joint(PANDA_HOME_RAD, _tcp_at(kinematics, 0.60, 0.0, 0.04), Limits.panda())
    hit = model.check(path, 0.02)
    assert hit is not None and hit.second == "rack" and hit.first.startswith(("panda_", "tactile_pad", "right_pad"))
    assert 0.0 < hit.at_s < path.duration_s
    # The point lies on the robot near the rack's top face (z = 80 mm), within its footprint.
    assert 0.5 - 0.01 < hit.point_m[0] < 0.7 + 0.01 and abs(hit.point_m[2] - 0.08) < 0.01
    assert "against rack at (" in str(hit) and "s into the motion" in str(hit)


def test_nothing_passes_between_two_samples(kinematics) -> None:
    # A 2 mm plate across the hand's way as joint 1 swings it; checked every 50 ms the hand
    # moves ~15 mm between samples, more than plate and margins: only the subdivision (no
    # point moves more than twice the margin between two checks) catches it.
    plate = CollisionModel(cell=[CellBody("plate", (0.2, 0.002, 0.2), _at(0.46, 0.0, 0.40))])
    a, b = PANDA_HOME_RAD.copy(), PANDA_HOME_RAD.copy()
    a[0], b[0] = -0.6, 0.6
    path = plan_joint(a, b, Limits.panda())
    tcp = [kinematics.frame_pose(path.at(t)[0])[:3, 3] for t in np.arange(0.0, path.duration_s, 0.05)]
    assert max(np.linalg.norm(np.diff(tcp, axis=0), axis=1)) > 2 * (0.005 + 0.001)
    hit = plate.check(path, 0.02, period_s=0.05)
    assert hit is not None and hit.second == "plate"


def test_a_pair_touching_at_the_start_may_come_apart_but_not_go_deeper(model, kinematics) -> None:
    resting = _tcp_at(kinematics, 0.60, 0.0, 0.086)  # fingertips on the rack's top
    assert model.touching(resting, 0.0)
    up = plan_joint(resting, _tcp_at(kinematics, 0.60, 0.0, 0.20), Limits.panda())
    assert model.check(up, 0.0) is None
    down = plan_joint(resting, _tcp_at(kinematics, 0.60, 0.0, 0.05), Limits.panda())
    hit = model.check(down, 0.0)
    assert hit is not None and hit.second == "rack"


def test_a_held_wire_is_part_of_the_robot(kinematics) -> None:
    held = CollisionModel(cell=CELL)
    # The hand 2 cm above the rack's top, 3 cm in front of it: the fingers clear it; a held
    # wire's free end, 60 mm long and pointing at the rack, does not.
    q = _tcp_at(kinematics, 0.47, 0.0, 0.10)
    assert held.touching(q, 0.01) == []
    tcp = kinematics.frame_pose(q)
    toward_rack = tcp[:3, :3].T @ np.array([1.0, 0.0, -0.3])
    held.hold(0.06, 0.002, tip_in_tcp=0.06 * toward_rack / np.linalg.norm(toward_rack))
    assert [held.names(k) for k in held.touching(q, 0.01)] == [("held wire", "rack")]
    held.release()
    assert held.touching(q, 0.01) == []


def _state(model: pin.Model, q, qd, torques, t: float) -> JointState:
    return JointState(np.array(q), np.array(qd), t, None if torques is None else np.array(torques))


def test_the_monitor_sees_an_external_torque_and_a_wrist_force(kinematics) -> None:
    model = kinematics.model
    data = model.createData()
    monitor = ContactMonitor(model, 0.01)
    q, qd = PANDA_HOME_RAD, np.zeros(7)
    gravity = pin.rnea(model, data, q, qd, np.zeros(7)).copy()
    free = Wrench(np.array([0.0, 0.0, -0.5]), np.zeros(3), 0.0)
    limits = ContactLimits()
    assert monitor.update(_state(model, q, qd, gravity, 0.00), free, limits) is None  # primes q̇
    assert monitor.update(_state(model, q, qd, gravity, 0.01), free, limits) is None
    pushed = gravity.copy()
    pushed[1] += 8.0  # 8 N·m on joint 2 that the motion does not explain
    contact = monitor.update(_state(model, q, qd, pushed, 0.02), free, limits)
    assert contact is not None and contact.joint == 2 and "N·m on joint 2" in contact.describe()
    monitor.reset()
    monitor.update(_state(model, q, qd, gravity, 0.03), free, limits)
    hit = Wrench(np.array([12.0, 0.0, -0.5]), np.zeros(3), 0.04)
    contact = monitor.update(_state(model, q, qd, gravity, 0.04), hit, limits)
    assert contact is not None and contact.joint is None and contact.describe() == "12.0 N at the wrist"
    # A skill that expects 15 N at the tool is not stopped by 12 N.
    monitor.reset()
    monitor.update(_state(model, q, qd, gravity, 0.05), free, limits)
    assert monitor.update(_state(model, q, qd, gravity, 0.06), hit, limits.scaled(15.0)) is None


def test_measured_joint_torques_match_the_dynamics_model_in_free_motion() -> None:
    world = World()
    monitor = ContactMonitor(world.motion.kinematics.model, world.period_s)
    residuals = []
    handle = world.motion.move_joints(np.array([0.3, -0.1, 0.2, -2.0, 0.1, 2.2, 0.5]))
    while not handle.done:
        world.tick()
        estimate = monitor.external_torques(world.backend.joint_state())
        if estimate is not None:
            residuals.append(np.abs(estimate))
    world.close()
    worst = np.max(residuals, axis=0)
    assert np.all(worst < 0.5), worst  # measured: below 0.3 N·m on every joint
    assert np.all(worst < 0.2 * np.asarray(ContactLimits().torque_nm))


ONE_CONNECTION = """
version: 1
name: transport
include: {switchgear}
backend: {{kind: pybullet, scene: switchgear, seed: 0}}
blackboard:
  netlist: [{{wire: W1, terminal: X1.1}}]
root:
  for_each:
    items: "{{netlist}}"
    as: connection
    report: connections
    child:
      sequence:
        children:
          - subtree: grasp_until_good
          - selector:
              children:
                - subtree: to_the_side_camera
                - force_failure: {{child: {{subtree: put_back}}}}
"""


class Truth(PyBulletBackend):
    """Where W1's tip lay at the start and at the end, and whether it is held."""

    final: ClassVar[dict] = {}

    def start(self, faults) -> None:
        super().start(faults)
        Truth.final = {"tip_before": self.scene.wires["W1"].wire.tip_position()}

    def close(self) -> None:
        tip = self.scene.wires["W1"].wire.tip_position()
        Truth.final.update(held=self.grasped_wire, tip_moved_m=float(np.linalg.norm(tip - Truth.final["tip_before"])))
        super().close()


def _run(tree_file, tmp_path, inject, text=ONE_CONNECTION):
    path = tree_file(text.format(switchgear=REPO / "trees" / "switchgear.yaml"))
    options = RunOptions(out_dir=tmp_path / "run", console=None, inject=inject)
    result = Runner(prepare(path, options), options).run(backend_factory=Truth)
    events = [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    return result, events


def test_a_collision_during_transport_stops_backs_off_and_the_retry_succeeds(tree_file, tmp_path) -> None:
    result, events = _run(tree_file, tmp_path, ["collision:wire=W1"])
    assert result.status == "SUCCESS", result.summary["reason"]
    hits = [e for e in events if e["event"] == "motion.collision"]
    assert len(hits) == 1
    hit = hits[0]
    acted = [e["what"] for e in events if e["event"] == "fault.acted"]
    assert any(what.startswith("an obstacle appeared in the arm's path during transport") for what in acted)
    touched = next(e for e in events if e["event"] == "fault.acted" and e["what"].startswith("the arm hit"))
    # Detected within two ticks of the first touch, stopped within 0.2 s, backed off ~20 mm.
    assert 0.0 <= hit["detected_s"] - touched["sim_time_s"] <= 0.02 + 1e-9
    assert hit["stop_s"] <= 0.2 and hit["retreat_mm"] >= 15.0
    # The forearm hit it, not the hand: the external joint torques saw it (the wrist barely).
    assert hit["joint"] is not None and max(abs(t) for t in hit["torques_nm"]) > 3.0
    assert any(what.startswith("the obstacle withdrew (the arm backed off") for what in acted)
    failed = [e for e in events if e["event"] == "retry.attempt_failed"]
    assert [e["node_path"].split("/")[-1] for e in failed] == ["transport until clear"]
    assert failed[0]["reason"].startswith("collision during correct_pose: ")


def test_an_obstacle_left_in_place_fails_the_connection_naming_it_and_the_wire_is_put_down(tree_file, tmp_path) -> None:
    result, events = _run(tree_file, tmp_path, ["collision:wire=W1,stay=yes"])
    assert result.status == "FAILURE"
    assert result.summary["reason"].startswith("collision during ")
    assert len([e for e in events if e["event"] == "motion.collision"]) >= 2
    # Put down where it was grasped: not in the fingers, on the rack where it lay.
    assert Truth.final["held"] is None
    assert Truth.final["tip_moved_m"] < 0.01


def test_a_planned_path_through_the_rack_is_refused_before_moving(tree_file, tmp_path) -> None:
    text = "version: 1\nbackend: {{kind: pybullet}}\nroot: {{move_to: {{pose: W1, offset_m: [0.1, 0, -0.06]}}}}\n"
    result, _ = _run(tree_file, tmp_path, [], text=text)
    assert result.status == "FAILURE"
    reason = result.summary["reason"]
    assert reason.startswith("cannot reach W1: the planned path collides: ") and "against rack at (" in reason
    assert result.summary["ticks"] <= 2  # refused in the tick it was asked: nothing moved


def test_the_expect_contact_decorator_sets_the_monitors_limit_for_its_child_only(tmp_path) -> None:
    from skills.base import Skill
    from wiring_bt.testing import run_on_scripted

    seen: list[float | None] = []

    class Probe(Skill):
        """Record the contact limit the motion layer applies now."""

        NAME = "probe_contact"
        PARAMS = ()

        def run(self):
            limits = self.motion._contact_limits
            seen.append(None if limits is None else limits.force_n)
            yield

    tree = """
version: 1
root:
  sequence:
    children:
      - expect_contact: {force_n: 25.0, child: {probe_contact: {}}}
      - probe_contact: {}
      - expect_contact: {force_n: 4.0, child: {probe_contact: {}}}
"""
    result = run_on_scripted(tree, [Probe], tmp_path)
    assert result.status == "SUCCESS", result.summary["reason"]
    assert seen == [25.0, None, 4.0]
    assert ContactLimits().scaled(20.0).torque_nm[0] == pytest.approx(2 * ContactLimits().torque_nm[0])


def test_a_collision_on_the_approach_is_retried_by_the_grasp_stage(tree_file, tmp_path) -> None:
    # during=approach: the empty hand on its way to the wire (the hand camera's views, the
    # descent to the grasp); the grasp stage's own retry looks again once the hand withdrew.
    result, events = _run(tree_file, tmp_path, ["collision:wire=W1,during=approach"])
    assert result.status == "SUCCESS", result.summary["reason"]
    (hit,) = [e for e in events if e["event"] == "motion.collision"]
    failed = [e for e in events if e["event"] == "retry.attempt_failed"]
    assert [e["node_path"].split("/")[-1] for e in failed] == ["grasp until good"]
    assert "collision during " in failed[0]["reason"]
    appeared = next(e for e in events if e["event"] == "fault.acted")
    assert "during approach" in appeared["what"] and appeared["sim_time_s"] < hit["detected_s"]


def _inside(client: int, body: int, other: int, within_m: float = 0.0) -> bool:
    import pybullet as p

    return bool(p.getClosestPoints(body, other, within_m, physicsClientId=client))


@pytest.mark.parametrize(
    "velocity",
    [(0.0, 0.1, 0.0), (0.0, 0.0, -0.1)],
    ids=["sideways, first into the hand", "down, into the rack and the wires"],
)
def test_the_injected_obstacle_is_never_made_inside_the_robot_or_anything_else(velocity) -> None:
    import pybullet as p

    from sim.obstacle import CLEAR_M, TRIGGER_M, Obstacle
    from wiring_bt.faults import Scope, parse_fault

    world = World()
    try:
        above = world.backend.named_poses()["W1"].matrix()
        above[2, 3] += 0.05
        world.move_to(above)
        backend = world.backend
        client, robot = backend.client, backend.robot.body
        obstacle = Obstacle(parse_fault("collision"), client, robot)
        tcp = backend.tcp_pose()[:3, 3]
        obstacle.travelled_m, obstacle.last_tcp = TRIGGER_M, tcp.copy()
        acts = obstacle.update(1.0, Scope(wire="W1"), "transport", tcp, np.array(velocity), np.zeros(3), 0.1)
        if velocity[2] == 0.0:  # sideways there is room: it must have been made
            assert obstacle.body is not None and acts and "appeared" in acts[0][0]
        if obstacle.body is not None:
            low, _ = p.getAABB(obstacle.body, physicsClientId=client)
            assert low[2] >= -1e-9  # above the table's top (z = 0), never under or through it
            assert not _inside(client, obstacle.body, robot, CLEAR_M - 1e-4)
            others = [b for b in range(p.getNumBodies(physicsClientId=client)) if b not in (robot, obstacle.body)]
            assert not any(_inside(client, obstacle.body, b) for b in others)
    finally:
        world.close()
