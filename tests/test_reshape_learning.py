"""The reshaping agent's learning (thesis §5.4-5.5.6): the reward of eq. 5.3, the DQN's
shape and its argmax over valid cells, the mirror images, rank-based replay, the double-DQN
target, the demonstrations' large-margin loss, and the training command reproducing its
weights from its seed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sim.training.reshape_env import K_REWARD, Observation, ReshapeEnv, reward
from sim.training.train_reshape import (
    GAMMA,
    MARGIN,
    RankReplay,
    Transition,
    _targets,
    learn,
    margin_loss,
    mirrored,
)
from skills.base import SkillFailure
from skills.learning.reshape_dqn import ReshapeDQN, best_cell, q_values, valid_cells


def _state() -> np.ndarray:
    s = np.zeros((10, 16), np.uint8)
    s[2, 3:8] = 2  # rope only
    s[2, 8:11] = 3  # both
    s[3, 8:12] = 1  # target only
    return s


def _features(s: np.ndarray) -> np.ndarray:
    """Action features for _state(): the rope-only cells far from their places, the rest
    near; the rope's first and last cells its ends; the rope-only cells' drops fill."""
    carry = np.zeros(s.shape, np.float32)
    carry[s == 2] = 3.0
    carry[s == 3] = 0.5
    rope = np.argwhere(s >= 2)
    ends = np.zeros(s.shape, np.float32)
    ends[tuple(rope[0])] = ends[tuple(rope[-1])] = 1.0
    return np.stack([carry, ends, (s == 2).astype(np.float32)])


def _transition(cell: tuple[int, int], r: float, after: np.ndarray | None, demo: bool = False) -> Transition:
    s = _state()
    return Transition(s, _features(s), cell, r, after, None if after is None else _features(after), demo)


def test_the_reward_follows_eq_5_3() -> None:
    k = K_REWARD
    assert reward(0.5, 0.75, void=False) == pytest.approx(k * (1 + 0.25 / 0.5))
    assert reward(0.0, 1.0, void=False) == pytest.approx(2 * k)  # the largest: a gain of all that was left
    assert reward(0.6, 0.4, void=False) == pytest.approx(k / 2)  # a loss: k/2, valid but always less
    assert reward(0.6, 0.6, void=False) == pytest.approx(k / 2)
    assert reward(0.6, 0.9, void=True) == 0.0  # a void grasp earns nothing
    assert all(reward(q, q + 1e-3, void=False) > k / 2 for q in (0.0, 0.5, 0.9))


def test_the_dqn_maps_a_grid_to_a_grid_and_picks_only_where_the_rope_is() -> None:
    torch.manual_seed(0)
    model = ReshapeDQN().eval()
    convolutions = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert len(convolutions) == 5 and sum(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules()) == 4
    s, features = _state(), _features(_state())
    assert q_values(model, s, features).shape == (10, 16)
    assert (valid_cells(s) == (s >= 2)).all()
    i, j = best_cell(model, s, features)
    assert s[i, j] >= 2
    q = np.where(s >= 2, q_values(model, s, features), -np.inf)
    assert q[i, j] == q.max()
    # A refused cell is left out of the argmax; the others keep the Q-values the net gave
    # them with the state as it is (the refused cell not emptied in the input).
    second = np.unravel_index(int(np.argmax(np.where(q < q[i, j], q, -np.inf))), q.shape)
    assert best_cell(model, s, features, {(i, j)}) == (int(second[0]), int(second[1]))
    assert best_cell(model, s, features, {(i, j), (0, 0)}) == best_cell(model, s, features, {(i, j)})  # (0, 0): no rope
    for channel in range(3):  # it reads each feature
        other = features.copy()
        other[channel] = 0.0
        assert not np.allclose(q_values(model, s, features), q_values(model, s, other))


def test_a_transition_and_its_mirror_images_keep_the_cell_on_the_same_rope() -> None:
    s = _state()
    after = s.copy()
    after[2, 3] = 0
    images = mirrored(_transition((2, 4), 7.0, after))
    assert len(images) == 4
    for t in images:
        assert (
            t.s[t.cell] == s[2, 4]
            and t.r == 7.0
            and (t.features[:, t.cell[0], t.cell[1]] == _features(s)[:, 2, 4]).all()
        )
        assert t.s_next is not None and t.s_next.sum() == after.sum()
    flipped = images[3]  # rows and columns both
    assert flipped.cell == (7, 11) and (flipped.s == s[::-1, ::-1]).all()
    assert (flipped.features == _features(s)[:, ::-1, ::-1]).all()
    assert (flipped.features_next == _features(after)[:, ::-1, ::-1]).all()
    assert mirrored(_transition((2, 4), 1.0, None))[1].s_next is None
    assert all(t.demo for t in mirrored(_transition((2, 4), 1.0, None, demo=True)))


def test_rank_replay_draws_the_largest_errors_most_and_weights_them_least() -> None:
    replay = RankReplay(np.random.default_rng(0))
    for n in range(20):
        replay.add(_transition((2, 4), float(n), None))
    replay.update(list(range(20)), np.arange(20, dtype=float))  # transition 19 has the largest error
    index, weights = replay.sample(4000)
    counts = np.bincount(index, minlength=20)
    assert counts[19] > counts[10] > counts[0]
    assert weights.max() == 1.0 and weights[np.asarray(index) == 19].max() < weights[np.asarray(index) == 0].min()
    replay.add(_transition((2, 5), 0.0, None))
    assert replay.errors[-1] == max(replay.errors[:-1])  # a new one is seen soon


def test_the_target_is_r_plus_gamma_q_of_the_target_net_at_the_online_net_s_choice() -> None:
    torch.manual_seed(0)
    model, target_net = ReshapeDQN().eval(), ReshapeDQN().eval()
    s = _state()
    ended = _transition((2, 4), 10.0, None)
    going = _transition((2, 4), 5.0, s)
    y = _targets(model, target_net, [ended, going])
    assert y[0].item() == pytest.approx(10.0)  # an ended episode: y = r
    a = best_cell(model, s, _features(s))  # chosen by the online net over valid cells ...
    expected = 5.0 + GAMMA * q_values(target_net, s, _features(s))[a]  # ... valued by the target net
    assert y[1].item() == pytest.approx(expected, rel=1e-5)


def test_the_margin_loss_is_zero_only_when_the_expert_s_cell_leads_every_valid_cell_by_the_margin() -> None:
    s = _state()
    valid = torch.from_numpy(valid_cells(s))[None]
    expert = torch.tensor([2 * 16 + 9])
    q = torch.zeros(1, 10, 16)
    q[0, 2, 9] = MARGIN
    q[0, 3, 9] = 100.0  # a target-only cell: not valid, never competes
    assert margin_loss(q, expert, valid).item() == 0.0
    q[0, 2, 4] = 2.0  # a valid cell within the margin of the expert's
    assert margin_loss(q, expert, valid).item() == pytest.approx(2.0)
    q[0, 2, 9] = -1.0  # the expert's cell below the margin
    assert margin_loss(q, expert, valid).item() == pytest.approx(2.0 + MARGIN + 1.0)


def test_a_demonstrated_cell_becomes_the_dqn_s_choice_and_an_explored_one_only_by_its_value() -> None:
    # A step that lost q (reward k/2): demonstrated, its cell leads by the margin; explored
    # beside a step that gained (2k), the gain leads — the TD loss alone follows the reward.
    s = _state()
    lost, gained = (2, 10), (2, 4)
    chosen = {}
    for demo in (True, False):
        torch.manual_seed(0)
        model, target_net = ReshapeDQN().eval(), ReshapeDQN().eval()
        target_net.load_state_dict(model.state_dict())
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        replay = RankReplay(np.random.default_rng(0))
        replay.add(_transition(lost, K_REWARD / 2, None, demo=demo))
        if not demo:
            replay.add(_transition(gained, 2 * K_REWARD, None))
        for _ in range(150):
            learn(model, target_net, optimiser, replay)
        chosen[demo] = best_cell(model, s, _features(s))
        q = np.where(s >= 2, q_values(model, s, _features(s)), -np.inf)
        runner_up = np.sort(q.ravel())[-2]
        assert q.max() - runner_up > 1.0  # a clear lead, not a tie broken by chance
    assert chosen[True] == lost
    assert chosen[False] == gained


@pytest.mark.slow  # ~2 min: two short trainings in the real reshape cell
def test_the_dqn_training_command_reproduces_its_weights(tmp_path) -> None:
    from sim.training.train_reshape import train_reshape_dqn

    runs = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.pt"
        figures = train_reshape_dqn(
            demonstrations=3, autonomous=2, seed=1, out=str(out), workers=1, progress=False, pretrain_updates=10
        )
        assert figures["demonstrations"] == 3 and figures["updates"] == 5 * 8 + 10
        runs.append(torch.load(out))
    for key, value in runs[0].items():
        assert torch.equal(value, runs[1][key]), key


def test_a_world_whose_arm_cannot_park_to_look_ends_the_step_as_lost_with_the_reason() -> None:
    # The catch the benchmark and the trainer's workers each had: the environment's step.
    env = ReshapeEnv.__new__(ReshapeEnv)  # no world: only the step's bookkeeping runs
    env.refused, env.steps, env.stopped = set(), 0, None

    def observe() -> Observation:
        raise SkillFailure("collision on the way to park: 12.0 N")

    env.observe = observe
    empty = Observation(np.zeros((10, 16)), 0.0, None, np.zeros((10, 16)))  # a void cell: nothing is picked
    after, r, void = env.step(empty, (0, 0))
    assert after is None and r == 0.0 and void
    assert env.stopped == "collision on the way to park: 12.0 N" and env.steps == 1
