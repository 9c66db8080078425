import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test

from swarmdrl.envs import BatchedEnv, check_batched_env, make, make_pettingzoo, registered
from swarmdrl.validation import ConfigError


@pytest.mark.parametrize("num_envs,num_agents", [(1, 1), (3, 2), (8, 16)])
def test_reach_follows_batched_protocol(num_envs, num_agents):
    env = make(
        "reach-v0",
        num_envs=num_envs,
        seed=0,
        num_agents=num_agents,
        neighbours=min(2, num_agents - 1),
        max_steps=20,
    )
    check_batched_env(env, steps=100)


@pytest.mark.parametrize("vectorization", ["vector", "sync"])
def test_gymnasium_envs_follow_batched_protocol(vectorization):
    env = make("gym:CartPole-v1", num_envs=4, seed=0, vectorization=vectorization)
    assert env.autoreset == ("next_step" if vectorization == "vector" else "same_step")
    check_batched_env(env, steps=300)


def test_gymnasium_episode_returns_match_gymnasium():
    """CartPole pays 1 per step: an episode's return equals its length either way."""
    for vectorization in ("vector", "sync"):
        env = make("gym:CartPole-v1", num_envs=4, seed=1, vectorization=vectorization)
        env.reset(seed=1)
        rng = np.random.default_rng(0)
        seen = 0
        for _ in range(300):
            _, _, _, _, info = env.step(env.sample_actions(rng))
            if "_episode" in info:
                done = info["_episode"]
                np.testing.assert_array_equal(
                    info["episode_metrics"]["reward"][done], info["episode_metrics"]["length"][done]
                )
                seen += done.sum()
        assert seen > 10


def test_pettingzoo_adapter_passes_parallel_api_test():
    parallel_api_test(make_pettingzoo("reach", seed=0, num_agents=4, max_steps=30), num_cycles=200)


def test_pettingzoo_agents_leave_when_they_arrive():
    env = make_pettingzoo("reach-v0", num_agents=2, neighbours=1, goal_radius=100.0)
    obs, _ = env.reset(seed=0)
    _, rew, term, _, _ = env.step({a: np.array([1, 1]) for a in env.agents})
    assert all(term.values()) and env.agents == []  # every goal within 100 m: all arrive
    assert all(r >= 1.0 for r in rew.values())


def test_same_seed_same_trajectory_and_different_seed_differs():
    def rollout(seed):
        env = make("reach", num_envs=4, seed=seed)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(123)
        out = [obs]
        for _ in range(120):  # crosses auto-resets (max_steps 50)
            obs, rew, *_ = env.step(env.sample_actions(rng))
            out += [obs, rew[..., None]]
        return np.concatenate([o.reshape(-1) for o in out])

    np.testing.assert_array_equal(rollout(7), rollout(7))
    assert not np.array_equal(rollout(7), rollout(8))


def test_reach_state_snapshot_continues_identically():
    env = make("reach", num_envs=3, seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        env.step(env.sample_actions(rng))
    state = env.get_state()
    actions = [env.sample_actions(rng) for _ in range(40)]
    first = [env.step(a)[0] for a in actions]
    env.set_state(state)
    second = [env.step(a)[0] for a in actions]
    np.testing.assert_array_equal(np.stack(first), np.stack(second))


def test_reach_agents_stay_in_arena_and_arrivals_are_counted():
    env = make("reach", num_envs=8, seed=3, num_agents=6, max_steps=40)
    rng = np.random.default_rng(3)
    terminated_total = arrivals_total = 0
    env.reset(seed=3)
    half = env.p.arena_size / 2
    for _ in range(400):
        _, rew, term, trunc, info = env.step(env.sample_actions(rng))
        assert (np.abs(env.pos) <= half - env.p.agent_radius + 1e-9).all()
        assert not (term & trunc).any()
        terminated_total += term.sum()
        if "_episode" in info:
            arrivals_total += info["episode_metrics"]["arrivals"][info["_episode"]].sum()
    # every arrival is one terminated agent; unfinished episodes hold the difference
    assert 0 < arrivals_total <= terminated_total
    assert terminated_total - arrivals_total <= env.num_envs * env.num_agents


def test_reach_collisions_push_overlapping_agents_apart():
    env = make("reach", num_envs=1, num_agents=2, neighbours=1, seed=0)
    env.pos[0] = [[0.0, 0.0], [0.1, 0.0]]  # overlapping discs of radius 0.25
    env.goal[0] = [[4.0, 4.0], [-4.0, -4.0]]
    _, rew, *_ = env.step(np.ones((1, 2, 2), np.int64))  # stand still
    gap = np.linalg.norm(env.pos[0, 0] - env.pos[0, 1])
    assert gap == pytest.approx(2 * env.p.agent_radius)
    assert (rew < 0).all()  # the contact penalty outweighs the tiny shaping gain


def test_unknown_names_and_parameters_list_the_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown environment 'rech'.*did you mean 'reach-v0'"):
        make("rech")
    with pytest.raises(ConfigError, match=r"unknown key 'num_agent'.*'num_agents'.*valid keys"):
        make("reach", num_agent=3)
    with pytest.raises(ConfigError, match=r"speed: got -1.0, allowed: > 0"):
        make("reach", speed=-1)
    with pytest.raises(ConfigError, match=r"neighbours.*<= num_agents - 1"):
        make("reach", num_agents=2, neighbours=3)
    with pytest.raises(ConfigError, match="num_envs"):
        make("reach", num_envs=0)
    assert "reach-v0" in registered()


def test_bad_actions_are_refused_with_the_expected_shape():
    env = make("reach", num_envs=2)
    with pytest.raises(ValueError, match=r"expected shape \(2, 8, 2\)"):
        env.step(np.zeros((2, 8), np.int64))
    with pytest.raises(ValueError, match="nvec"):
        env.step(np.full((2, 8, 2), 3))


class UnevenEnv(BatchedEnv):
    """Environment e's episodes last e * 5 + 1 steps (one agent, reward = env index)."""

    def __init__(self, num_envs=2):
        self.num_envs, self.num_agents = num_envs, 1
        self.observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = spaces.MultiDiscrete([2])
        self.t = np.zeros(num_envs, int)

    @property
    def active(self):
        return np.ones((self.num_envs, 1), bool)

    def reset(self, seed=None):
        self.t[:] = 0
        return np.zeros((self.num_envs, 1, 1), np.float32), {}

    def step(self, actions):
        self.t += 1
        done = self.t >= np.arange(self.num_envs) * 5 + 1
        info = {}
        if done.any():
            info = {
                "_episode": done,
                "final_obs": np.zeros((self.num_envs, 1, 1), np.float32),
                "episode_metrics": {
                    "reward": np.arange(self.num_envs, dtype=float),
                    "length": self.t.copy(),
                },
            }
            self.t[done] = 0
        zeros = np.zeros((self.num_envs, 1), bool)
        return (
            np.zeros((self.num_envs, 1, 1), np.float32),
            np.zeros((self.num_envs, 1), np.float32),
            zeros,
            done[:, None].copy(),
            info,
        )


def test_evaluation_takes_episodes_round_by_round_not_the_shortest_first():
    from swarmdrl.experiments.evaluate import evaluate

    env = UnevenEnv(num_envs=2)
    rows = evaluate(lambda obs: np.zeros((2, 1, 1), np.int64), env, episodes=4)
    assert [r["reward"] for r in rows] == [0.0, 1.0, 0.0, 1.0]
