"""Rope reshaping, as thesis §5.6 measured it: over 30 scenarios (a start shape drawn by a
world's seed × a target shape), the share that reaches q > 0.9 in fewer than 12 and fewer
than 18 pick-and-drops, for the DQN (the shipped weights), the scripted expert and random
valid grasps, each on the same scenarios in the same run; and the rope segmenter's IoU on
renders of worlds no training render came from.

Each episode runs the reshape cell with the real arm and the real perception (the same
code as the ``reshape_rope`` skill: :class:`sim.training.reshape_env.ReshapeEnv`), up to 17
pick-and-drops (the 18th would not count for "< 18"); random grasps up to 11, for "< 12"
(each of their steps costs as much as a policy's, and they rarely finish). Each drop is
also judged as the skill judges it, from the masks before and after (``mask_unmoved``:
the mask did not change where it should; ``mask_slipped``: the rope left the grasp point
but did not arrive), beside the grasps the gripper's width called void. A lost rope's row
says how far from the view's centre it ended (``rope_far_m``, from the simulator's state):
metres away, the physics threw it, and the report says so.

    python benchmarks/reshape.py [--scenarios 30] [--workers 2] [--policies dqn,expert,random]

Each frame's q is also computed from the rope's true pixels in the same render (the
segmentation buffer, for judging only): ``*_true`` counts an episode only where the rope
really lay at q > 0.9 when the policy stopped, and ``q_abs_error_mean`` is the perceived
q's mean error.

Last line: {"dqn_lt12": ..., "dqn_lt18": ..., "expert_lt12": ..., "random_lt12": ...,
"mask_iou": ..., "scenarios": 30, "dqn_lt12_true": ..., ...}
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
SEED_BASE = 7_000_000  # scenario i: the world of seed SEED_BASE + i (no training world is one)
MAX_STEPS = 17
RANDOM_STEPS = 11  # random grasps are measured for "< 12" only (the random_lt12)
GOAL = 0.9


def scenario(i: int) -> tuple[int, tuple[str, float]]:
    from skills.reshape_shapes import TARGET_SHAPES

    return SEED_BASE + i, TARGET_SHAPES[i % len(TARGET_SHAPES)]


THROWN_M = 1.0  # a lost rope farther than this from the view's centre was thrown by the physics


def rope_far_m(env: Any) -> float:
    """How far the rope's farthest node lies from the top camera's view centre, from the
    simulator's state (for judging a lost rope only: the view is 0.76 × 0.57 m, so a rope
    metres away was not dropped off the table but thrown by Bullet's contact solver, as in
    world 7000019, where a strand squeezed out of the fingers flew 150 m)."""
    h, w = env.camera.shape
    centre = np.append(env.camera.to_table(np.array([w / 2, h / 2]))[0], 0.0)
    rope = env.driver.backend.scene.rope.centreline()
    return round(float(np.linalg.norm(rope - centre, axis=1).max()), 3)


def void_kind(failure: str | None) -> str:
    """What made a step void, without its figures: the failure's head (``nothing grasped``,
    ``cannot reach the rope there (carrying)``, ``collision during pick_and_drop (lifting)``,
    ...), or ``no rope in the cell`` where the policy picked an empty one."""
    return "no rope in the cell" if failure is None else failure.split(":", 1)[0]


def episode(job: tuple[int, str]) -> dict:
    """One scenario with one policy: the overlap after each step."""
    import torch

    from sim.training.reshape_env import ReshapeEnv
    from skills.learning.reshape_dqn import best_cell, load_dqn
    from skills.reshape import drop_failure, expert_cell, random_cell

    torch.set_num_threads(1)
    i, policy = job
    seed, target = scenario(i)
    rng = np.random.default_rng([seed, 0xBE9C])
    env = ReshapeEnv(seed, target, truth=True)
    dqn = load_dqn() if policy == "dqn" else None
    overlaps, voids, lost = [], 0, False
    void_reasons: list[str] = []  # why each void step was void (:func:`void_kind`)
    true_overlaps: list[float | None] = []  # the same frames' q of the rope's true pixels
    unmoved, slipped = 0, 0  # drops the masks before and after call void, or a slip
    failure = None
    thrown_m = None  # a lost rope: how far from the view's centre it ended (judging only)
    try:
        observation = env.observe()
        overlaps.append(observation.q)
        true_overlaps.append(env.true_overlap(observation))
        for _ in range(RANDOM_STEPS if policy == "random" else MAX_STEPS):
            if observation.q > GOAL:
                break
            s = env.choosable(observation.s)
            if not (s >= 2).any():  # every rope cell's last step changed nothing (the skill fails so)
                failure = "no part of the rope left to grasp"
                break
            if policy == "dqn":
                cell = best_cell(dqn, observation.s, observation.features, env.refused)
            elif policy == "expert":
                cell = expert_cell(s, observation.view, env.target, observation.view.mask.shape)
            else:
                cell = random_cell(s, rng)
            after, _, void = env.step(observation, cell)
            voids += int(void)
            if void:
                void_reasons.append(void_kind(env.last_failure))
            if after is None:  # the rope left the view, or the arm could not even park
                failure, lost = env.stopped, True
                thrown_m = rope_far_m(env)
                break
            if not void:  # the skill's check of a drop, on the same masks and action
                reason = drop_failure(observation.view.mask, after.view.mask, env.last_action)
                unmoved += int(reason is not None and reason.startswith("nothing grasped"))
                slipped += int(reason is not None and "slipped" in reason)
            observation = after
            overlaps.append(observation.q)
            true_overlaps.append(env.true_overlap(observation))
    finally:
        env.close()
    reached = next((k for k, q in enumerate(overlaps) if q > GOAL), None)
    return {
        "scenario": i,
        "seed": seed,
        "target": f"{target[0]}@{target[1]:g}",
        "policy": policy,
        "steps_to_goal": reached,
        "overlaps": [round(q, 3) for q in overlaps],
        "true_overlaps": [None if q is None else round(q, 3) for q in true_overlaps],
        # The skill stops where it sees q > 0.9: was the rope really there (its true q)?
        "true_at_goal": None if reached is None else true_overlaps[reached],
        "void_grasps": voids,
        "void_reasons": void_reasons,
        "mask_unmoved": unmoved,
        "mask_slipped": slipped,
        "lost": lost,
        "rope_far_m": thrown_m,
        "failure": failure,
        "robot_s": round(env.driver.time_s, 1),
    }


def _lost(row: dict) -> str:
    if not row["lost"]:
        return ""
    far = row.get("rope_far_m")
    if far is not None and far > THROWN_M:
        return f" (rope lost: thrown {far:.0f} m by the physics)"
    return " (rope lost)"


def mask_iou(renders: int) -> tuple[float, float]:
    """The segmenter's mean IoU on renders of new worlds, as it comes and as the skill uses
    it (stray detections away from the rope dropped: :func:`skills.reshape.observe`)."""
    from sim.training.rope_data import render_rope
    from skills.learning.rope_segmenter import iou, load_segmenter, rope_mask
    from skills.perception.rope import NoRope
    from skills.reshape import observe

    model = load_segmenter()
    raw, used = [], []
    for k in range(renders):
        sample = render_rope(SEED_BASE + 500 + k)
        mask = rope_mask(model, sample.image_rgb)
        raw.append(iou(mask, sample.mask))
        try:
            used.append(iou(observe(mask).mask, sample.mask))
        except NoRope:
            used.append(0.0)
    return float(np.mean(raw)), float(np.mean(used))


def _truly(row: dict) -> bool:
    """The episode stopped at q > GOAL and the rope's true q there was above it as well."""
    truth = row.get("true_at_goal")
    return row["steps_to_goal"] is not None and truth is not None and truth > GOAL


def main() -> None:
    sys.path.insert(0, str(REPO))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=30)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--policies", default="dqn,expert,random")
    parser.add_argument("--renders", type=int, default=40, help="held-out renders for the mask IoU")
    parser.add_argument("--quick", action="store_true", help="6 scenarios, 10 renders")
    parser.add_argument("--rows", default="", help="write every episode's row here as it ends (JSON lines)")
    parser.add_argument("--resume", action="store_true", help="keep the --rows file's episodes, run the others")
    parser.add_argument(
        "--from-rows", default="", help="no episodes: the figures of a --rows file (each policy's scenarios)"
    )
    args = parser.parse_args()
    if args.quick:
        args.scenarios, args.renders = 6, 10
    policies = args.policies.split(",")
    # The policies that can finish first, over every scenario; random grasps last, so that a
    # run cut short (--from-rows) has the others whole.
    groups = ([p for p in policies if p != "random"], [p for p in policies if p == "random"])
    jobs = [(i, policy) for group in groups for i in range(args.scenarios) for policy in group]
    if args.from_rows:
        rows = [json.loads(line) for line in Path(args.from_rows).read_text().splitlines() if line.strip()]
        # A run cut short: each policy over the scenarios it finished (``*_scenarios``).
        rows = [r for r in rows if r["scenario"] < args.scenarios]
        policies = [p for p in policies if any(r["policy"] == p for r in rows)]
    else:
        rows = []
        out = Path(args.rows) if args.rows else None
        if out and args.resume and out.exists():  # keep the episodes done, run the rest
            rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()]
            done = {(r["scenario"], r["policy"]) for r in rows}
            jobs = [job for job in jobs if job not in done]
        elif out:
            out.write_text("")
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            for row in tqdm(pool.imap(episode, jobs), total=len(jobs), desc="episodes"):
                rows.append(row)
                if out:
                    with out.open("a") as stream:
                        stream.write(json.dumps(row) + "\n")
    iou, iou_used = mask_iou(args.renders)
    figures: dict = {}
    print(
        f"{'policy':<8} {'<12':>6} {'<18':>6} {'true <12':>9} {'true <18':>9} "
        f"{'median steps':>13} {'median final q':>15}"
    )
    for policy in policies:
        mine = [r for r in rows if r["policy"] == policy]
        steps = [r["steps_to_goal"] for r in mine]
        lt12 = sum(1 for s in steps if s is not None and s < 12) / len(mine)
        lt18 = sum(1 for s in steps if s is not None and s < 18) / len(mine) if policy != "random" else None
        # Reached as seen and as it was: the rope's true q > 0.9 too where the policy stopped.
        true_lt12 = sum(1 for r in mine if _truly(r) and r["steps_to_goal"] < 12) / len(mine)
        true_lt18 = sum(1 for r in mine if _truly(r) and r["steps_to_goal"] < 18) / len(mine)
        reached = [s for s in steps if s is not None]
        median_steps = statistics.median(reached) if reached else None
        final = statistics.median(r["overlaps"][-1] for r in mine)
        print(
            f"{policy:<8} {lt12:>6.3f} {'-' if lt18 is None else f'{lt18:.3f}':>6} {true_lt12:>9.3f} "
            f"{'-' if lt18 is None else f'{true_lt18:.3f}':>9} {median_steps!s:>13} {final:>15.3f}"
        )
        figures[f"{policy}_lt12"] = round(lt12, 3)
        if lt18 is not None:
            figures[f"{policy}_lt18"] = round(lt18, 3)
        figures[f"{policy}_lt12_true"] = round(true_lt12, 3)
        if lt18 is not None:
            figures[f"{policy}_lt18_true"] = round(true_lt18, 3)
        figures[f"{policy}_median_steps"] = median_steps
        figures[f"{policy}_scenarios"] = len(mine)
        figures[f"{policy}_void_grasps"] = sum(r["void_grasps"] for r in mine)
        figures[f"{policy}_mask_unmoved"] = sum(r["mask_unmoved"] for r in mine)
        figures[f"{policy}_mask_slipped"] = sum(r["mask_slipped"] for r in mine)
    for policy in policies:
        kinds = Counter(k for r in rows if r["policy"] == policy for k in r.get("void_reasons", []))
        if kinds:
            print(f"  {policy} void steps: " + "; ".join(f"{n} {kind}" for kind, n in kinds.most_common()))
    for r in rows:
        if r["steps_to_goal"] is None:
            print(f"  not reached: scenario {r['scenario']} ({r['target']}, seed {r['seed']}) {r['policy']}: "
                  f"q {r['overlaps'][0]} -> {r['overlaps'][-1]}{_lost(r)}")  # fmt: skip
    errors = [
        abs(seen - true)
        for r in rows
        for seen, true in zip(r["overlaps"], r.get("true_overlaps", []), strict=False)
        if true is not None
    ]
    if errors:
        figures["q_abs_error_mean"] = round(float(np.mean(errors)), 4)
        print(f"perceived q against the rope's true q over {len(errors)} frames: mean |error| {np.mean(errors):.3f}")
    print(f"segmenter IoU on {args.renders} held-out renders: {iou:.3f} ({iou_used:.3f} with strays dropped)")
    figures.update(
        mask_iou=round(iou, 4),
        mask_iou_used=round(iou_used, 4),
        scenarios=args.scenarios,
        seeds=f"{SEED_BASE}-{SEED_BASE + args.scenarios - 1}",
    )
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
