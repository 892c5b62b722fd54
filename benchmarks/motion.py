"""Speed and success of the motion layer: IK on random reachable poses, Ruckig planning.

IK targets are the TCP poses of random joint configurations drawn uniformly within the
limits (so every one is reachable); each solve starts from PANDA_HOME_RAD with the default
restarts. The baseline, measured in the same run, is one bare DLS iteration (FK, Jacobian,
log6, 6x6 solve); the ratio says how many iterations' worth a solve costs, whatever the
machine. Ruckig: random 7-DoF problems (half from a moving start) within the default
limits, the offline calculation alone and through ``plan_joint``. The path check against the
switchgear cell model (table, rack, four terminal blocks; the robot's own hulls): per
configuration (random ones, all pairs) and per planned joint move (home to a random
reachable pose above the table, sampled as the executor checks it), against the same
baseline.

    python benchmarks/motion.py [--quick] [--seed N]

Last line: {"ik_median_us": ..., "ik_success_rate": ..., "ruckig_median_us": ..., ...}
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import sys
import time
from importlib.metadata import version

import numpy as np
import pinocchio as pin
import ruckig

from wiring_bt.motion import Kinematics, Limits, Unreachable, plan_joint, plan_linear
from wiring_bt.motion.collision import CellBody, CollisionModel
from wiring_bt.robot import PANDA_HOME_RAD

TARGET_IK_MEDIAN_US = 500.0
TARGET_IK_SUCCESS = 0.995
TARGET_RUCKIG_MEDIAN_US = 40.0


def time_us(call) -> float:
    start = time.perf_counter()
    call()
    return (time.perf_counter() - start) * 1e6


def us(times: list[float], decimals: int = 1) -> tuple[str, str]:
    """(median, 90th percentile) of timings in µs, for the table."""
    return f"{statistics.median(times):.{decimals}f} µs", f"{np.percentile(times, 90):.{decimals}f} µs"


def bench_ik(kin: Kinematics, targets: list[np.ndarray]) -> dict[str, tuple[list[float], int]]:
    """(µs per solve, successes) with the default restarts and with none, interleaved per
    target so that machine noise hits both alike."""
    results: dict[str, tuple[list[float], int]] = {"default": ([], 0), "no_restarts": ([], 0)}
    for target in targets:
        for name, options in (("default", {}), ("no_restarts", {"restarts": 0})):
            times, solved = results[name]
            start = time.perf_counter()
            try:
                kin.ik(target, PANDA_HOME_RAD, **options)
                solved += 1
            except Unreachable:
                pass
            times.append((time.perf_counter() - start) * 1e6)
            results[name] = (times, solved)
    return results


def bench_iteration(kin: Kinematics, targets: list[np.ndarray], q: np.ndarray) -> list[float]:
    """µs of one bare DLS step (the IK loop body) per target: the machine's baseline."""
    model, data = kin.model, kin.model.createData()
    frame_id, identity6 = model.getFrameId("tcp"), np.eye(6)
    stepped = np.empty_like(q)
    times = []
    for matrix in targets:
        goal = pin.SE3(matrix)
        start = time.perf_counter()
        pin.computeJointJacobians(model, data, q)
        error = pin.log6(pin.updateFramePlacement(model, data, frame_id).actInv(goal)).vector
        jacobian = pin.getFrameJacobian(model, data, frame_id, pin.ReferenceFrame.LOCAL)
        np.add(q, jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-6 * identity6, error), out=stepped)
        times.append((time.perf_counter() - start) * 1e6)
    return times


def ruckig_problems(kin: Kinematics, limits: Limits, count: int, rng: np.random.Generator) -> list[tuple]:
    problems = []
    for index in range(count):
        q0 = rng.uniform(kin.lower_rad, kin.upper_rad)
        q1 = rng.uniform(kin.lower_rad, kin.upper_rad)
        qd0 = rng.uniform(-0.8, 0.8, 7) * limits.velocity if index % 2 else np.zeros(7)
        problems.append((q0, q1, qd0))
    return problems


def bench_ruckig(problems: list[tuple], limits: Limits) -> list[float]:
    """µs of Ruckig's offline calculate alone (inputs set beforehand)."""
    otg = ruckig.Ruckig(7)
    times = []
    for q0, q1, qd0 in problems:
        inputs = ruckig.InputParameter(7)
        inputs.current_position, inputs.current_velocity, inputs.target_position = q0, qd0, q1
        inputs.max_velocity, inputs.max_acceleration, inputs.max_jerk = (
            limits.velocity,
            limits.acceleration,
            limits.jerk,
        )
        trajectory = ruckig.Trajectory(7)
        start = time.perf_counter()
        result = otg.calculate(inputs, trajectory)
        times.append((time.perf_counter() - start) * 1e6)
        assert result == ruckig.Result.Working, result
    return times


def switchgear_cell() -> list[CellBody]:
    """The switchgear scene's cell model as the simulator gives it (nominal poses)."""
    from sim.backend import PyBulletBackend
    from wiring_bt.backend import BackendConfig
    from wiring_bt.faults import FaultPlan

    backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="switchgear", seed=0))
    backend.start(FaultPlan())
    try:
        return backend.cell_model()
    finally:
        backend.close()


def bench_collision(
    kin: Kinematics, rng: np.random.Generator, count: int
) -> tuple[list[float], list[float], list[int]]:
    """(µs per configuration, ms per joint move, samples per move) of the path check."""
    model = CollisionModel(cell=switchgear_cell())
    configs = rng.uniform(kin.lower_rad, kin.upper_rad, size=(count, 7))
    per_q = [time_us(lambda q=q: model.touching(q, 0.02)) for q in configs]
    per_move, samples = [], []
    tcp = kin.frame_pose(PANDA_HOME_RAD)
    limits = Limits.panda()
    for _ in range(max(10, count // 20)):
        target = tcp.copy()
        target[:3, 3] = [rng.uniform(0.3, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(0.15, 0.45)]
        try:
            goal = kin.ik(target, PANDA_HOME_RAD)
        except Unreachable:
            continue
        path = plan_joint(PANDA_HOME_RAD, goal, limits)
        per_move.append(time_us(lambda path=path: model.check(path, 0.02)) / 1e3)
        samples.append(int(np.ceil(path.duration_s / 0.01)))
    return per_q, per_move, samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="100 IK poses, 200 Ruckig problems (a smoke run)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random poses and problems")
    args = parser.parse_args()
    poses, problems_count, lines = (100, 200, 3) if args.quick else (1000, 1000, 10)

    kin = Kinematics()
    limits = Limits.panda()
    rng = np.random.default_rng(args.seed)
    targets = [kin.frame_pose(q) for q in rng.uniform(kin.lower_rad, kin.upper_rad, size=(poses, 7))]
    kin.ik(targets[0], PANDA_HOME_RAD)  # warm-up: the reach estimate is computed once per frame

    iteration_us = statistics.median(bench_iteration(kin, targets, PANDA_HOME_RAD.copy()))
    ik = bench_ik(kin, targets)
    (ik_us, ik_solved), (seed_only_us, seed_only_solved) = ik["default"], ik["no_restarts"]
    problems = ruckig_problems(kin, limits, problems_count, rng)
    ruckig_us = bench_ruckig(problems, limits)
    plan_us = [time_us(lambda p=p: plan_joint(p[0], p[1], limits, p[2])) for p in problems]
    bounds = (kin.lower_rad, kin.upper_rad)
    checked_us = []
    for q0, q1, qd0 in problems:
        start = time.perf_counter()
        with contextlib.suppress(Unreachable):  # a fast start may overshoot a limit: timed all the same
            plan_joint(q0, q1, limits, qd0, position_limits=bounds)
        checked_us.append((time.perf_counter() - start) * 1e6)
    line_target = kin.frame_pose(PANDA_HOME_RAD)
    line_target[:3, 3] += [0.06, 0.06, -0.05]
    line_ms = [time_us(lambda: plan_linear(kin, PANDA_HOME_RAD, line_target)) / 1e3 for _ in range(lines)]

    collision_us, collision_ms, collision_samples = bench_collision(kin, rng, problems_count)

    ik_median = statistics.median(ik_us)
    ik_rate = ik_solved / poses
    ruckig_median = statistics.median(ruckig_us)
    plan_median = statistics.median(plan_us)
    checked_median = statistics.median(checked_us)
    line_median = statistics.median(line_ms)
    figures = {
        "ik_median_us": round(ik_median, 1),
        "ik_success_rate": round(ik_rate, 4),
        "ruckig_median_us": round(ruckig_median, 2),
        "ik_p90_us": round(float(np.percentile(ik_us, 90)), 1),
        "ik_success_rate_no_restarts": round(seed_only_solved / poses, 4),
        "ik_iteration_us": round(iteration_us, 2),
        "ik_vs_iteration_ratio": round(ik_median / iteration_us, 2),
        "plan_joint_median_us": round(plan_median, 1),
        "plan_joint_checked_median_us": round(checked_median, 1),
        "plan_joint_vs_ruckig_ratio": round(plan_median / ruckig_median, 2),
        "plan_linear_10cm_median_ms": round(line_median, 2),
        "collision_check_per_config_median_us": round(statistics.median(collision_us), 1),
        "collision_check_vs_iteration_ratio": round(statistics.median(collision_us) / iteration_us, 2),
        "collision_check_per_move_median_ms": round(statistics.median(collision_ms), 2),
        "collision_check_moves": len(collision_ms),
        "collision_check_samples_per_move_median": int(statistics.median(collision_samples)),
        "ik_poses": poses,
        "ruckig_problems": problems_count,
        "seed": args.seed,
    }

    python = ".".join(map(str, sys.version_info[:3]))
    ik_target = f"<= {TARGET_IK_MEDIAN_US:.0f} µs, >= {TARGET_IK_SUCCESS}"
    print(
        f"motion benchmark, seed {args.seed}: {poses} IK poses (FK of uniform random q within the limits, "
        f"solved from PANDA_HOME_RAD), {problems_count} Ruckig 7-DoF problems (half from a moving start)"
    )
    print(f"Python {python}, pin {version('pin')}, ruckig {version('ruckig')}; medians of single calls")
    print(f"{'figure':<46}{'median':>12}{'p90':>12}{'success':>10}   target")
    rows = [
        ("IK, 16 restarts (default)", us(ik_us), f"{ik_rate:.3f}", ik_target),
        ("IK from the seed only (no restarts)", us(seed_only_us), f"{seed_only_solved / poses:.3f}", ""),
        ("one DLS iteration (baseline)", (f"{iteration_us:.1f} µs", ""), "", ""),
        ("IK / one iteration", (f"{ik_median / iteration_us:.2f}", ""), "", ""),
        ("Ruckig calculate, 7-DoF offline", us(ruckig_us, 2), "", f"<= {TARGET_RUCKIG_MEDIAN_US:.0f} µs"),
        ("plan_joint (Ruckig + wrapping)", us(plan_us), "", ""),
        ("plan_joint with position-limit check", us(checked_us), "", ""),
        (f"plan_linear, 10 cm at 5 cm/s ({lines} runs)", (f"{line_median:.2f} ms", ""), "", ""),
        ("path check, one configuration (all pairs)", us(collision_us), "", ""),
        ("path check / one iteration", (f"{statistics.median(collision_us) / iteration_us:.2f}", ""), "", ""),
        (
            f"path check, a joint move from home ({len(collision_ms)} moves)",
            (f"{statistics.median(collision_ms):.2f} ms", f"{np.percentile(collision_ms, 90):.2f} ms"),
            "",
            "",
        ),
    ]
    for name, (median, p90), success, target in rows:
        print(f"{name:<46}{median:>12}{p90:>12}{success:>10}   {target}")
    met = ik_median <= TARGET_IK_MEDIAN_US and ik_rate >= TARGET_IK_SUCCESS and ruckig_median <= TARGET_RUCKIG_MEDIAN_US
    print(f"targets {'met' if met else 'NOT met'}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
