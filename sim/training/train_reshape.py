"""``wiring-bt train reshape-dqn``: the reshaping agent of thesis §5.5.6, trained in the
simulated cell with the real arm and the real perception (:mod:`sim.training.reshape_env`).

As §5.5.6 says:
- the shaped reward of eq. 5.3 (k = 10; k/2 for an overlap loss; 0 for a void grasp);
- prioritised experience replay, stochastic rank-based (P(i) ∝ rank(i)^-α, α = 0.7, with
  importance weights, β = 0.5), batches of 132, Adam at 1e-4, γ = 0.5;
- first demonstrations (the scripted expert picks, the agent only records: 400 transitions,
  §5.5.6 has 200 of its 500; see :data:`DEMONSTRATIONS`),
  then autonomous exploration
  (ε-greedy from 0.7 down to 0.1; q_Th raised by 0.1 every 50 transitions up to 0.8: to 0.6
  in the default 100);
- 30 target shapes (:data:`skills.reshape_shapes.TARGET_SHAPES`), changed every 15
  transitions or whenever q reaches q_Th.
Two departures: the demonstrated transitions also carry DQfD's large-margin loss (see
:data:`MARGIN`), so that the expert's cells lead the DQN's choice; and a demonstration's
target is changed when q reaches the skill's goal, 0.9, not q_Th = 0.5 (see
:data:`DEMO_Q_THRESHOLD`). DQfD's pre-training on the demonstrations before the agent acts
is an option (``pretrain_updates``), off: it did worse (see :data:`PRETRAIN_UPDATES`).
The target y = r + γ·Q(s', argmax_a' Q(s', a')) takes a' over valid cells (the rope's), with
a target network refreshed every 100 updates; a transition that reaches q_Th ends its
episode (y = r). Mirror images of every transition (the cell and its physics are
symmetric under a flip of the image) are replayed too.

Two worlds run side by side in worker processes (``workers``); the learner decides their
actions in turn. Deterministic for a seed and a worker count: world w's seeds are
``seed * 100000 + 1000 * w + k``, the learner's draws come from its own generator, and
torch runs on one thread with deterministic algorithms.
"""

from __future__ import annotations

import multiprocessing
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from skills.learning.reshape_dqn import WEIGHTS, ReshapeDQN, best_cell, dqn_input, save_dqn, valid_cells
from skills.reshape_shapes import TARGET_SHAPES

# The thesis' scale, 500 transitions, split 400 demonstrated + 100 autonomous rather than its
# 200 + 300: with the targets placed on the grid (skills.reshape.named_target) a DQN trained
# on more of the expert's choices did better: 0.600 / 0.767 (< 12 / < 18) against 0.500 /
# 0.733 with 200 + 300 (seed 0 both, benchmarks/reshape.py at f5887e1, the drop at 2 cm/s,
# the expert 0.800 / 0.867). With the drop at 1 cm/s (c0c6725) the expert reaches 0.900 /
# 0.967 and this DQN 0.600 / 0.800; 200 + 300 was not retrained at 1 cm/s. With 100
# autonomous transitions q_Th rises from 0.5 to 0.6 only (Q_STEP every Q_EVERY).
DEMONSTRATIONS = 400
AUTONOMOUS = 100
GAMMA = 0.5
BATCH = 132
LEARNING_RATE = 1e-4
ALPHA, BETA = 0.7, 0.5
EPSILON = (0.7, 0.1)
Q_THRESHOLD = (0.5, 0.8)
# The demonstrations' q_Th (§5.5.6 has 0.5): the skill's goal. With 0.5 hardly a demonstrated
# transition started above q 0.5, so the DQN never saw the expert's choice where it then
# failed: the DQN of 100 + 150 transitions so brought the rope to q 0.7-0.85 and then
# picked cells that moved it a little each time (0.500 in < 12 steps); with 0.9 and
# 200 + 300 transitions, 0.600 (benchmarks/reshape.py, 30 scenarios, targets centred on the
# view as they were then).
DEMO_Q_THRESHOLD = 0.9
Q_STEP, Q_EVERY = 0.1, 50
RETARGET_EVERY = 15
UPDATES_PER_TRANSITION = 8
# DQfD's pre-training (Hester et al. 2018): once the demonstrations are in, this many updates
# on them alone before the agent acts (~0.1 s each). Off: with 2000 (seed 0, 200 + 300
# transitions) the DQN reached q > 0.9 in < 12 steps on 14 of the benchmark's 30 scenarios,
# without it on 18.
PRETRAIN_UPDATES = 0
# Demonstrations as DQfD uses them (a departure from §5.5.6, where they only fill the
# replay): a large-margin loss keeps the expert's cell above every other valid cell by
# MARGIN (k/2: a gain's reward above a loss'). Without it, 100 + 150 transitions left a DQN
# whose cells did worse than random valid ones (0.300 vs 0.533 in < 12 steps, 30 scenarios):
# cells never demonstrated nor tried kept the arbitrary Q-values they started with.
MARGIN = 5.0
MARGIN_WEIGHT = 1.0
TARGET_SYNC = 100


@dataclass
class Transition:
    s: np.ndarray
    features: np.ndarray  # s's action features (skills.reshape.action_features), the DQN's other inputs
    cell: tuple[int, int]
    r: float
    s_next: np.ndarray | None  # None: the episode ended (q reached q_Th, or the rope was lost)
    features_next: np.ndarray | None
    demo: bool = False  # the expert chose the cell


def mirrored(t: Transition) -> list[Transition]:
    """The transition and its three mirror images (left-right, up-down, both)."""
    rows, cols = t.s.shape
    out = []
    for flip_rows in (False, True):
        for flip_cols in (False, True):

            def f(a: np.ndarray | None, fr: bool = flip_rows, fc: bool = flip_cols) -> np.ndarray | None:
                if a is None:
                    return None
                return a[..., :: -1 if fr else 1, :: -1 if fc else 1].copy()  # the grid's axes, the last two

            i, j = t.cell
            cell = (rows - 1 - i if flip_rows else i, cols - 1 - j if flip_cols else j)
            out.append(Transition(f(t.s), f(t.features), cell, t.r, f(t.s_next), f(t.features_next), t.demo))  # type: ignore[arg-type]
    return out


class RankReplay:
    """Stochastic rank-based prioritised replay (Schaul et al., the thesis' [123])."""

    def __init__(self, rng: np.random.Generator):
        self.items: list[Transition] = []
        self.errors: list[float] = []
        self.rng = rng

    def add(self, transition: Transition) -> None:
        self.items.append(transition)
        self.errors.append(max(self.errors, default=1.0))  # new ones are seen soon

    def sample(self, size: int) -> tuple[list[int], np.ndarray]:
        order = np.argsort(-np.asarray(self.errors), kind="stable")
        ranks = np.empty(len(order), dtype=float)
        ranks[order] = np.arange(1, len(order) + 1)
        p = ranks**-ALPHA
        p /= p.sum()
        index = self.rng.choice(len(self.items), size=size, p=p)
        weights = (len(self.items) * p[index]) ** -BETA
        return list(index), weights / weights.max()

    def update(self, index: list[int], errors: np.ndarray) -> None:
        for i, e in zip(index, errors, strict=True):
            self.errors[i] = float(e)


def _targets(model: ReshapeDQN, target_net: ReshapeDQN, batch: list[Transition]) -> torch.Tensor:
    y = torch.tensor([t.r for t in batch], dtype=torch.float32)
    nexts = [(n, t.s_next, t.features_next) for n, t in enumerate(batch) if t.s_next is not None]
    if nexts:
        states = torch.from_numpy(np.array([dqn_input(s, features) for _, s, features in nexts]))
        valid = torch.from_numpy(np.array([valid_cells(s) for _, s, _ in nexts]))
        with torch.no_grad():
            chosen = model(states).masked_fill(~valid, -1e9).flatten(1).argmax(dim=1)
            value = target_net(states).flatten(1).gather(1, chosen[:, None])[:, 0]
            value = torch.where(valid.flatten(1).any(dim=1), value, torch.zeros_like(value))
        for (n, _, _), v in zip(nexts, value, strict=True):
            y[n] += GAMMA * v
    return y


def margin_loss(q_all: torch.Tensor, cells: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """DQfD's large-margin loss (Hester et al. 2018) per demonstrated transition:
    max over valid cells a of [Q(s, a) + l(a_E, a)] − Q(s, a_E), with l = MARGIN for every
    cell but the expert's a_E. Zero once the expert's cell leads every other by the margin."""
    flat, valid = q_all.flatten(1), valid.flatten(1)
    bonus = torch.full_like(flat, MARGIN).scatter(1, cells[:, None], 0.0)
    best = (flat + bonus).masked_fill(~valid, -1e9).max(dim=1).values
    return best - flat.gather(1, cells[:, None])[:, 0]


def learn(model: ReshapeDQN, target_net: ReshapeDQN, optimiser: Any, replay: RankReplay) -> float:
    index, weights = replay.sample(min(BATCH, len(replay.items)))
    batch = [replay.items[i] for i in index]
    states = torch.from_numpy(np.array([dqn_input(t.s, t.features) for t in batch]))
    cells = torch.tensor([t.cell[0] * t.s.shape[1] + t.cell[1] for t in batch])
    y = _targets(model, target_net, batch)
    model.train()
    q_all = model(states)
    q = q_all.flatten(1).gather(1, cells[:, None])[:, 0]
    w = torch.from_numpy(weights.astype(np.float32))
    loss = (w * torch.nn.functional.smooth_l1_loss(q, y, reduction="none")).mean()
    demo = torch.tensor([t.demo for t in batch])
    if MARGIN_WEIGHT and bool(demo.any()):
        valid = torch.from_numpy(np.array([valid_cells(t.s) for t in batch]))
        loss = loss + MARGIN_WEIGHT * (w * margin_loss(q_all, cells, valid) * demo).sum() / len(batch)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    model.eval()
    replay.update(index, (q - y).abs().detach().numpy())
    return float(loss.item())


# -- the worlds, in worker processes --------------------------------------------------------
def _worker(connection: Any, seeds: list[int]) -> None:
    from skills.perception.rope import NoRope
    from skills.reshape import expert_cell

    from .reshape_env import ReshapeEnv

    torch.set_num_threads(1)
    seeds = list(seeds)
    env: ReshapeEnv | None = None
    observation = None

    def fresh(target: tuple[str, float]) -> Any:
        nonlocal env
        while True:
            if env is not None:
                env.close()
            env = ReshapeEnv(seeds.pop(0), target)
            try:
                return env.observe()
            except NoRope:
                continue

    while True:
        command, argument = connection.recv()
        if command == "close":
            if env is not None:
                env.close()
            connection.send(None)
            return
        if command == "target":  # a new target on the same rope (§5.5.6), or a new world
            target, new_world = argument
            if new_world or env is None:
                observation = fresh(target)
            else:
                env.set_target(target)
                observation = env.rescore(observation)
            connection.send(
                (
                    observation.s,
                    observation.q,
                    observation.view.loops,
                    frozenset(env.refused),
                    observation.features,
                )
            )
        elif command == "act":  # argument: a cell, or None for the expert's choice
            choosable = env.choosable(observation.s)
            cell = argument or expert_cell(choosable, observation.view, env.target, observation.view.mask.shape)
            after, r, void = env.step(observation, cell)  # None: a lost rope or a lost world
            if after is not None:
                observation = after
            answer = (
                None if after is None else (after.s, after.q, after.view.loops, frozenset(env.refused), after.features)
            )
            connection.send((cell, r, void, answer))


class Worlds:
    """``count`` reshape worlds in worker processes."""

    def __init__(self, count: int, seed: int):
        context = multiprocessing.get_context("spawn")
        self.connections, self.processes = [], []
        for w in range(count):
            mine, theirs = context.Pipe()
            seeds = [seed * 100000 + 1000 * w + k for k in range(1000)]
            process = context.Process(target=_worker, args=(theirs, seeds), daemon=True)
            process.start()
            self.connections.append(mine)
            self.processes.append(process)

    def ask(self, w: int, command: str, argument: Any) -> None:
        self.connections[w].send((command, argument))

    def answer(self, w: int) -> Any:
        return self.connections[w].recv()

    def close(self) -> None:
        for w in range(len(self.connections)):
            self.ask(w, "close", None)
            self.answer(w)
        for process in self.processes:
            process.join(timeout=10)


def train_reshape_dqn(
    demonstrations: int = DEMONSTRATIONS,
    autonomous: int = AUTONOMOUS,
    seed: int = 0,
    out: str = "",
    workers: int = 2,
    progress: bool = True,
    pretrain_updates: int = PRETRAIN_UPDATES,
) -> dict[str, Any]:
    """Demonstrations, then autonomous exploration, learning after every transition."""
    from skills.reshape import choosable, random_cell

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng([seed, 0xD09])
    started = time.perf_counter()
    model, target_net = ReshapeDQN(), ReshapeDQN()
    target_net.load_state_dict(model.state_dict())
    model.eval()
    target_net.eval()
    optimiser = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE)
    replay = RankReplay(rng)
    worlds = Worlds(workers, seed)
    total = demonstrations + autonomous
    pretrain = pretrain_updates if demonstrations and autonomous else 0  # once, between the phases
    done = 0
    updates = 0
    losses: list[float] = []
    rewards: list[float] = []
    reached = 0
    voids = 0
    # Per world: (s, q, loops, refused cells, action features), its target's transitions so far.
    current: list[Any] = [None] * workers
    since_target = [0] * workers
    bar = tqdm(total=total, desc="reshape transitions", disable=not progress)
    try:

        def retarget(w: int, new_world: bool) -> None:
            name, heading = TARGET_SHAPES[int(rng.integers(len(TARGET_SHAPES)))]
            worlds.ask(w, "target", ((name, heading), new_world))
            current[w] = worlds.answer(w)
            since_target[w] = 0

        for w in range(workers):
            retarget(w, True)
        while done < total:
            demo = done < demonstrations
            q_threshold = DEMO_Q_THRESHOLD
            if not demo:
                q_threshold = min(Q_THRESHOLD[1], Q_THRESHOLD[0] + Q_STEP * ((done - demonstrations) // Q_EVERY))
            epsilon = EPSILON[0] + (EPSILON[1] - EPSILON[0]) * max(0, done - demonstrations) / max(1, autonomous)
            batch = list(range(min(workers, total - done)))
            asked = []
            for w in batch:
                s, refused, features = current[w][0], current[w][3], current[w][4]
                if demo:
                    choice = None
                elif rng.random() < epsilon:
                    choice = random_cell(choosable(s, refused), rng)
                else:
                    choice = best_cell(model, s, features, refused)
                worlds.ask(w, "act", choice)
                asked.append(w)
            for w in asked:
                cell, r, void, after = worlds.answer(w)
                s, features = current[w][0], current[w][4]
                ended = after is None or after[1] >= q_threshold
                s_next, features_next = (None, None) if ended else (after[0], after[4])
                for t in mirrored(Transition(s, features, cell, r, s_next, features_next, demo)):
                    replay.add(t)
                rewards.append(r)
                voids += int(void)
                reached += int(after is not None and after[1] >= q_threshold)
                done += 1
                since_target[w] += 1
                bar.update(1)
                last_demo = demo and done == demonstrations
                for _ in range(UPDATES_PER_TRANSITION + (pretrain if last_demo else 0)):
                    losses.append(learn(model, target_net, optimiser, replay))
                    updates += 1
                    if updates % TARGET_SYNC == 0:
                        target_net.load_state_dict(model.state_dict())
                if after is None or after[2] > 0:  # lost or crossed: a fresh world
                    retarget(w, True)
                elif ended or since_target[w] >= RETARGET_EVERY:
                    current[w] = after
                    retarget(w, False)
                else:
                    current[w] = after
            bar.set_postfix(reward=f"{np.mean(rewards[-20:]):.1f}", reached=reached)
    finally:
        bar.close()
        worlds.close()
        torch.set_num_threads(threads)
    figures = {
        "demonstrations": demonstrations,
        "autonomous": autonomous,
        "seed": seed,
        "workers": workers,
        "updates": updates,
        "pretrain_updates": pretrain,
        "demo_q_threshold": DEMO_Q_THRESHOLD,
        "targets_reached": reached,
        "void_grasps": voids,
        "mean_reward_demonstrations": round(float(np.mean(rewards[:demonstrations])), 3),
        "mean_reward_autonomous": round(float(np.mean(rewards[demonstrations:])), 3) if autonomous else None,
        "loss_last": round(float(np.mean(losses[-100:])), 4) if losses else None,
        "seconds": round(time.perf_counter() - started, 1),
    }
    save_dqn(model, Path(out) if out else WEIGHTS, figures)
    return figures
