"""What the reshaping DQN's input carries of the scripted expert's choice: behaviour cloning,
by a net of the DQN's shape, of the expert's cell from s alone (thesis §5.5.5's input), from
s with the carry channel, and from s with all three action features
(:func:`skills.reshape.action_features`: carry, ends, fills; the departure), on the same
states. A diagnostic of the input, not of the policy (``benchmarks/reshape.py`` measures the
policy): if a net of this shape cannot learn the expert's choice from an input, a DQN that
learns from the expert's demonstrations cannot either.

The states are synthetic so that thousands come cheap: ropes drawn as the top camera sees
one (a polyline of the rope's width through the camera's model; no physics, no segmenter),
each against one of the 30 targets — a quarter random smooth curves anywhere in the view,
the rest the target's own shape (or another target's) bent by up to three smooth bumps of
up to 6 cm, turned by up to 10° and moved by up to 3 cm — with no crossing and q < 0.9, the
expert's cell from :func:`skills.reshape.expert_cell`. Training states from ``--seed``,
held-out ones from ``--seed + 1``; the four mirror images of every training state; cross-
entropy over valid cells, Adam 1e-3, batches of 64.

    python benchmarks/reshape_inputs.py [--train 2000] [--test 1000] [--epochs 25] [--seed 2]

Last line: {"s_alone": agreement, "s_and_carry": ..., "s_and_features": ..., "s_alone_near": ...,
"s_and_carry_near": ..., "s_and_features_near": ..., "train": N, "test": M} (near: within one
cell of the expert's).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from skills.reshape_shapes import ROPE_LENGTH_M  # noqa: E402

BUMPS_M = 0.06
RANDOM_SHARE = 0.25


def top_camera():
    """The reshape cell's top camera geometry (one world built for it)."""
    from sim.backend import PyBulletBackend
    from skills.reshape import TableCamera
    from wiring_bt.backend import BackendConfig
    from wiring_bt.faults import FaultPlan

    backend = PyBulletBackend(BackendConfig(kind="pybullet", scene="reshape", seed=1))
    backend.start(FaultPlan([]))
    try:
        frame = backend.capture("top")
        return TableCamera(frame.K, frame.T_world_cam, frame.image_rgb.shape[:2])
    finally:
        backend.close()


def random_curve(rng: np.random.Generator, count: int = 64) -> np.ndarray:
    """(count, 2) table points of a smooth curve the rope's length, up to ~200° of turn."""
    a, b, modes = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.choice([1, 2])
    s = np.linspace(0.0, 1.0, 400)
    kappa = math.radians(200) * (0.4 * a + 0.6 * b * np.sin(math.pi * s * modes))
    theta = np.concatenate([[0.0], np.cumsum((kappa[1:] + kappa[:-1]) / 2 * np.diff(s))]) + rng.uniform(0, 2 * math.pi)
    step = ROPE_LENGTH_M * np.diff(s)
    xy = np.zeros((len(s), 2))
    xy[1:, 0] = np.cumsum(np.cos(theta[:-1]) * step)
    xy[1:, 1] = np.cumsum(np.sin(theta[:-1]) * step)
    xy += np.array([rng.uniform(0.38, 0.52), rng.uniform(-0.12, 0.12)]) - (xy.min(axis=0) + xy.max(axis=0)) / 2
    return xy[np.linspace(0, len(s) - 1, count).round().astype(int)]


def bent(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``points`` bent by 1-3 smooth bumps, turned and moved a little."""
    p = points.copy()
    index = np.arange(len(p))
    for _ in range(int(rng.integers(1, 4))):
        centre, width, angle = rng.uniform(0, len(p) - 1), rng.uniform(3, 16), rng.uniform(0, 2 * math.pi)
        push = rng.uniform(0, BUMPS_M) * np.array([math.cos(angle), math.sin(angle)])
        p += np.exp(-0.5 * ((index - centre) / width) ** 2)[:, None] * push
    turn = math.radians(rng.uniform(-10, 10))
    rotation = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    middle = p.mean(axis=0)
    return (p - middle) @ rotation.T + middle + rng.uniform(-0.03, 0.03, 2)


def states(count: int, seed: int, camera, targets, progress: bool) -> dict[str, np.ndarray]:
    """``count`` (s, action features, expert cell) triples."""
    from skills.perception.rope import NoRope, overlap, state
    from skills.reshape import _rope_pixels, action_features, drawn_mask, expert_cell, observe

    rng = np.random.default_rng(seed)
    out: dict[str, list] = {"s": [], "features": [], "cell": []}
    bar = tqdm(total=count, desc=f"states (seed {seed})", disable=not progress)
    while len(out["s"]) < count:
        target = targets[int(rng.integers(len(targets)))]
        if rng.random() < RANDOM_SHARE:
            xy = random_curve(rng)
        else:
            source = target if rng.random() < 0.8 else targets[int(rng.integers(len(targets)))]
            xy = bent(source.points_m, rng)
        try:
            view = observe(drawn_mask(_rope_pixels(xy, camera), camera))
        except NoRope:
            continue
        s = state(view.grid, target.grid)
        if view.loops or overlap(s) >= 0.9:
            continue
        out["s"].append(s)
        out["features"].append(action_features(view, target, s))
        out["cell"].append(expert_cell(s, view, target, view.mask.shape))
        bar.update(1)
    bar.close()
    return {k: np.array(v) for k, v in out.items()}


def inputs(data: dict[str, np.ndarray], channels: int) -> np.ndarray:
    """The DQN's input channels, the first ``channels`` of them (s, carry, ends, fills)."""
    from skills.learning.reshape_dqn import dqn_input

    x = np.array([dqn_input(s, f) for s, f in zip(data["s"], data["features"], strict=True)])
    return x[:, :channels]


def mirrors(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every state's four mirror images, as the trainer replays them
    (:func:`sim.training.train_reshape.mirrored`)."""
    from sim.training.train_reshape import Transition, mirrored

    per_state = [
        mirrored(Transition(s, features, (int(cell[0]), int(cell[1])), 0.0, None, None))
        for s, features, cell in zip(data["s"], data["features"], data["cell"], strict=True)
    ]
    images = [state[m] for m in range(4) for state in per_state]  # each mirror's states together
    return {
        "s": np.array([t.s for t in images]),
        "features": np.array([t.features for t in images]),
        "cell": np.array([t.cell for t in images]),
    }


INPUTS = {"s alone": 1, "s and carry": 2, "s and features": 4}  # the DQN's first channels


def clone(train: dict[str, np.ndarray], test: dict[str, np.ndarray], name: str, epochs: int, progress: bool):
    """Held-out agreement with the expert (exact, within one cell) of a net cloned from the input."""
    from skills.learning.reshape_dqn import ReshapeDQN, valid_cells

    torch.manual_seed(0)
    net = ReshapeDQN()
    channels = INPUTS[name]
    first = net.layers[0]
    net.layers[0] = torch.nn.Conv2d(channels, first.out_channels, 3, padding=1)  # seeded as before for each input
    images = mirrors(train)
    x, cells = torch.from_numpy(inputs(images, channels)), images["cell"]
    y = torch.from_numpy(cells[:, 0] * 16 + cells[:, 1])
    valid = torch.from_numpy(valid_cells(images["s"])).flatten(1)
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in tqdm(range(epochs), desc=f"cloning from {name}", disable=not progress):
        net.train()
        order = torch.randperm(len(x))
        for start in range(0, len(x), 64):
            batch = order[start : start + 64]
            logits = net(x[batch]).flatten(1).masked_fill(~valid[batch], -1e9)
            loss = torch.nn.functional.cross_entropy(logits, y[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    net.eval()
    with torch.no_grad():
        q = net(torch.from_numpy(inputs(test, channels))).numpy()
    q = np.where(valid_cells(test["s"]), q, -np.inf)
    chosen = np.array([np.unravel_index(int(np.argmax(a)), a.shape) for a in q])
    exact = float(np.mean((chosen == test["cell"]).all(axis=1)))
    near = float(np.mean(np.abs(chosen - test["cell"]).max(axis=1) <= 1))
    return round(exact, 3), round(near, 3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", type=int, default=2000, help="training states")
    parser.add_argument("--test", type=int, default=1000, help="held-out states")
    parser.add_argument("--epochs", type=int, default=25, help="epochs over the training states' mirror images")
    parser.add_argument("--seed", type=int, default=2, help="the training states' seed (held-out: seed + 1)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    args = parser.parse_args(argv)
    from skills.reshape import named_target
    from skills.reshape_shapes import TARGET_SHAPES

    torch.set_num_threads(args.threads)
    started = time.perf_counter()
    camera = top_camera()
    targets = [named_target(name, heading, camera) for name, heading in TARGET_SHAPES]
    train = states(args.train, args.seed, camera, targets, True)
    test = states(args.test, args.seed + 1, camera, targets, True)
    results = {name: clone(train, test, name, args.epochs, True) for name in INPUTS}
    print(f"expert's cell, held out ({args.test} states; trained on {args.train}, seed {args.seed}):")
    for name, (exact, near) in results.items():
        print(f"  from {name:<15} {exact:.3f}  (within one cell {near:.3f})")
    print(f"  ({time.perf_counter() - started:.0f} s)")
    figures: dict[str, float | int] = {}
    for name, (exact, near) in results.items():
        key = name.replace(" ", "_")
        figures[key], figures[f"{key}_near"] = exact, near
    figures |= {
        "train": args.train,
        "test": args.test,
        "epochs": args.epochs,
        "seed": args.seed,
    }
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
