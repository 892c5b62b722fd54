"""Speed of the simulated switchgear cell: real-time factor while the arm carries a wire,
and the cost of a camera frame at the detector's resolution.

Baselines measured in the same run: the same carry with every wire simulated awake (the
naive world, no sleeping), and the same camera at 640×480.

    python benchmarks/sim_speed.py [--quick]

Last line: {"real_time_factor": ..., "render_ms": ..., "render_resolution": [w, h], ...}
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from sim.backend import PyBulletBackend
from sim.camera import CameraSpec, MountedCamera
from sim.harness import World

CARRY_MOVES = ([0.0, 0.08, 0.04], [0.0, -0.08, -0.04])  # m: out and back with the wire


class AllAwake(PyBulletBackend):
    """The naive world: every wire simulated all the time."""

    def _set_asleep(self, name: str, asleep: bool) -> None:
        super()._set_asleep(name, False)

    def _manage_sleep(self) -> None:
        return None


def carry_rtf(backend_class: type[PyBulletBackend], repeats: int, seed: int) -> list[float]:
    """Robot seconds per wall second while W1 is carried, one figure per out-and-back."""
    world = World(seed=seed, backend_class=backend_class)
    try:
        world.pick("W1")
        assert world.backend.grasped_wire == "W1", "the grasp failed: nothing to carry"
        figures = []
        for _ in range(repeats):
            start_sim, start_wall = world.time_s, time.perf_counter()
            for move in CARRY_MOVES:
                world.move_by(move, speed_m_s=0.1)
            figures.append((world.time_s - start_sim) / (time.perf_counter() - start_wall))
        assert world.backend.grasped_wire == "W1", "the wire was dropped while carried"
        return figures
    finally:
        world.close()


def render_ms(width: int, height: int, frames: int, seed: int) -> list[float]:
    world = World(seed=seed)
    try:
        backend = world.backend
        hand = backend._cameras["hand"]
        camera = MountedCamera.on_link(
            CameraSpec("hand", width_px=width, height_px=height, fov_y_deg=hand.spec.fov_y_deg),
            backend.robot.body,
            backend.robot.links["hand_camera"],
            hand.mount.T_link_cam,
        )
        above = backend.named_poses()["W1"].matrix()
        above[2, 3] += 0.15
        world.follow(world.motion.move_to_pose(above))
        times = []
        for _ in range(frames):
            start = time.perf_counter()
            camera.capture(backend.client, world.time_s)
            times.append((time.perf_counter() - start) * 1000)
        return times
    finally:
        world.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    repeats, frames = (2, 5) if args.quick else (5, 30)

    ours = carry_rtf(PyBulletBackend, repeats, args.seed)
    naive = carry_rtf(AllAwake, repeats, args.seed)
    small = render_ms(320, 240, frames, args.seed)
    large = render_ms(640, 480, frames, args.seed)
    rtf, rtf_naive = statistics.median(ours), statistics.median(naive)
    ms, ms_large = statistics.median(small), statistics.median(large)

    print(f"switchgear scene, seed {args.seed}: carrying W1 out and back {repeats} times (medians)")
    print(f"{'world':<34}{'real-time factor':>18}")
    print(f"{'sleeping wires (wiring-bt)':<34}{rtf:>18.2f}   (target >= 2)")
    print(f"{'every wire awake (naive baseline)':<34}{rtf_naive:>18.2f}")
    print(f"{'ratio':<34}{rtf / rtf_naive:>18.2f}")
    print(f"\nhand camera, ER_TINY_RENDERER, {frames} frames (medians)")
    print(f"{'resolution':<34}{'ms per frame':>18}")
    print(f"{'320x240 (detector)':<34}{ms:>18.1f}   (target <= 80)")
    print(f"{'640x480 (baseline)':<34}{ms_large:>18.1f}")
    print(
        json.dumps(
            {
                "real_time_factor": round(rtf, 2),
                "render_ms": round(ms, 1),
                "render_resolution": [320, 240],
                "naive_real_time_factor": round(rtf_naive, 2),
                "rtf_vs_naive_ratio": round(rtf / rtf_naive, 2),
                "render_ms_640x480": round(ms_large, 1),
                "carry_repeats": repeats,
                "frames": frames,
                "seed": args.seed,
            }
        )
    )


if __name__ == "__main__":
    main()
