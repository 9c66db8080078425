import copy
import math

import numpy as np
import pytest
import torch

from swarmdrl.algos.ppo import PPO, ActorCritic, PPOConfig, log_prob, log_prob_entropy, sample
from swarmdrl.envs import make
from swarmdrl.envs.core import BatchedWrapper, check_batched_env

from .conftest import CounterEnv


def zero_value(ppo: PPO) -> None:
    with torch.no_grad():
        ppo.policy.critic_head.weight.zero_()
        ppo.policy.critic_head.bias.zero_()


def test_gae_cuts_at_termination_and_truncation_and_masks_inactive_agents():
    env = CounterEnv(num_envs=2, num_agents=3, length=5, leave_at=2)
    ppo = PPO(env, PPOConfig(num_steps=8, gamma=0.9, gae_lambda=1.0), seed=0)
    zero_value(ppo)  # V = 0: returns are plain discounted rewards within each episode
    episodes = ppo.collect()
    adv, ret = ppo._advantages()
    g = 0.9
    # agent 0 leaves after 2 steps, in both episodes (t = 0..4 and t = 5..7)
    np.testing.assert_allclose(ret[[0, 1, 5, 6], 0], [1 + g, 1, 1 + g, 1], rtol=1e-6)
    # agents 1, 2: five steps then truncation (bootstrap V = 0), then a cut rollout
    first = [sum(g**k for k in range(5 - t)) for t in range(5)]
    second = [1 + g + g * g, 1 + g, 1]  # rollout ends: bootstrapped with V = 0
    np.testing.assert_allclose(ret[:, 1], first + second, rtol=1e-6)
    mask = ppo.buf.mask.reshape(8, 2, 3)
    assert not mask[[2, 3, 4, 7], :, 0].any() and mask[:, :, 1:].all()
    assert ppo.agent_steps == 2 * (12 + 8) == int(mask.sum())
    assert [e["reward"] for e in episodes] == [pytest.approx((2 + 5 + 5) / 3)] * 2


@pytest.mark.parametrize("shared", [True, False])
def test_fused_acting_network_equals_training_network(shared):
    cfg = PPOConfig(hidden=[32, 16], shared_trunk=shared)
    net = ActorCritic(5, [2, 3, 5], cfg)
    x = torch.randn(64, 5)
    logits, value = net(x)
    f_logits, f_value = net.forward_fused(x, net.fused())
    torch.testing.assert_close(f_logits, logits)
    torch.testing.assert_close(f_value, value)


@pytest.mark.parametrize("shared", [True, False])
def test_separate_actor_and_critic_share_no_gradient(shared):
    net = ActorCritic(5, [2, 3], PPOConfig(hidden=[32, 16], shared_trunk=shared))
    value = net(torch.randn(64, 5))[1]
    value.pow(2).mean().backward()
    assert net.actor_head.weight.grad is None
    actor_trunk_grads = [lin.weight.grad for lin in net.actor_trunk]
    assert all(g is not None and g.any() for g in actor_trunk_grads) == shared


def test_multidiscrete_branches_of_unequal_size():
    net = ActorCritic(3, [2, 3, 5], PPOConfig())
    with torch.no_grad():
        net.actor_head.weight.zero_()  # uniform policy
    logits, _ = net(torch.randn(4000, 3))
    actions = sample(logits)
    for b, n in enumerate([2, 3, 5]):
        counts = torch.bincount(actions[:, b], minlength=5)
        assert counts[n:].sum() == 0  # padding is never sampled
        assert (counts[:n].float() / 4000 - 1 / n).abs().max() < 0.04
    logp, ent = log_prob_entropy(logits, actions)
    torch.testing.assert_close(logp, torch.full((4000,), -math.log(30.0)))
    torch.testing.assert_close(ent, torch.full((4000,), math.log(30.0)))


class ReplaceBranch0(BatchedWrapper):
    """A safety-layer stand-in: always executes 0 on branch 0 and says so."""

    def step(self, actions):
        executed = actions.copy()
        executed[..., 0] = 0
        out = self.env.step(executed)
        out[4]["executed_action"] = executed
        out[4]["action_replaced"] = (executed != actions).any(-1)
        return out


def test_trainer_learns_from_executed_actions_and_counts_replacements():
    env = ReplaceBranch0(CounterEnv(num_envs=4, num_agents=3, nvec=(2, 3)))
    ppo = PPO(env, PPOConfig(num_steps=16), seed=0)
    ppo.collect()
    buf = ppo.buf
    assert (buf.actions[..., 0] == 0).all()
    frac = buf.stats["replaced_frac"]
    assert 0.3 < frac < 0.7  # branch 0 is sampled 1 about half the time
    assert ppo.replaced == round(frac * buf.mask.sum())
    with torch.no_grad():  # stored log-probabilities are those of the executed actions
        logits, _ = ppo.policy(torch.as_tensor(buf.obs.reshape(-1, 2)))
        expect = log_prob(logits, torch.as_tensor(buf.actions.reshape(-1, 2)))
    np.testing.assert_allclose(buf.logp.reshape(-1), expect.numpy(), rtol=1e-5, atol=1e-6)
    assert ppo.learn()["replaced_frac"] == frac


def test_learning_from_proposed_actions_keeps_the_policys_own_and_still_counts():
    env = ReplaceBranch0(CounterEnv(num_envs=4, num_agents=3, nvec=(2, 3)))
    ppo = PPO(env, PPOConfig(num_steps=16, learn_from="proposed"), seed=0)
    ppo.collect()
    buf = ppo.buf
    assert 0.3 < (buf.actions[..., 0] == 1).mean() < 0.7  # sampled, not replaced by 0
    assert 0.3 < buf.stats["replaced_frac"] < 0.7


class VoteAndBonus(BatchedWrapper):
    """A curriculum stand-in: one extra action branch (a vote among 4 lessons) and a
    bonus of 10 on an episode's last step, kept out of the reported episode reward."""

    def __init__(self, env):
        from gymnasium import spaces

        super().__init__(env)
        self.action_space = spaces.MultiDiscrete([*env.action_space.nvec, 4])
        self.votes = np.zeros(4, np.int64)

    def step(self, actions):
        active = self.env.active.copy()
        self.votes += np.bincount(actions[..., -1][active], minlength=4)
        obs, rew, term, trunc, info = self.env.step(actions[..., :-1])
        rew = (rew + 10.0 * (term | trunc)).astype(np.float32)
        return obs, rew, term, trunc, info


def test_extra_branch_and_end_of_episode_reward_need_no_trainer_change():
    check_batched_env(VoteAndBonus(CounterEnv()), steps=20)
    env = VoteAndBonus(CounterEnv(num_envs=2, num_agents=3, length=5, leave_at=2))
    ppo = PPO(env, PPOConfig(num_steps=10), seed=0)
    episodes = ppo.collect()
    ppo.learn()
    assert ppo.buf.actions.shape[-1] == 3 and env.votes.sum() == ppo.agent_steps
    assert ppo.buf.rewards.max() >= 10  # the bonus is learnt from ...
    assert [e["reward"] for e in episodes] == [pytest.approx(4.0)] * 4  # ... not reported


def test_same_seed_same_training_and_state_dict_resumes_exactly():
    def trained(iters, seed=0):
        ppo = PPO(make("reach", num_envs=4, seed=seed), PPOConfig(num_steps=16), seed=seed)
        for _ in range(iters):
            ppo.collect()
            ppo.learn()
        return ppo

    a, b = trained(3), trained(3)
    for pa, pb in zip(a.policy.parameters(), b.policy.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    # resume: a fresh trainer loading a's state continues exactly like a
    state = copy.deepcopy(a.state_dict())
    c = PPO(make("reach", num_envs=4, seed=99), PPOConfig(num_steps=16), seed=99)
    c.load_state_dict(state)
    for ppo in (a, c):
        ppo.collect()
        ppo.learn()
    for pa, pc in zip(a.policy.parameters(), c.policy.parameters(), strict=True):
        torch.testing.assert_close(pa, pc, rtol=0, atol=0)
    assert a.agent_steps == c.agent_steps
    different = trained(3, seed=1)
    assert not torch.equal(different.policy.actor_head.weight, a.policy.actor_head.weight)


def test_ml_agents_schedule_decays_lr_and_entropy_to_zero_and_the_clip_to_its_end():
    env = make("reach", num_envs=4, seed=0)
    cfg = PPOConfig(
        num_steps=16, lr=1e-3, ent_coef=0.01, anneal_lr=True, anneal_ent=True, clip_end=0.1
    )
    total = 4 * 16 * env.num_agents * 4  # about four updates (agents that arrive leave)
    ppo = PPO(env, cfg, seed=0, total_agent_steps=total)
    seen = []
    while ppo.agent_steps < total:
        _, stats = ppo.train_iteration()
        left = max(0, 1 - ppo.agent_steps / total)  # each update: the budget after its rollout
        assert stats["lr"] == pytest.approx(1e-3 * left)
        assert stats["ent_coef"] == pytest.approx(0.01 * left)
        assert stats["clip"] == pytest.approx(0.1 + 0.1 * left)  # 0.2 -> 0.1, as ML-Agents'
        seen.append(stats["ent_coef"])
    assert seen == sorted(seen, reverse=True) and seen[-1] == pytest.approx(0.0, abs=1e-12)
    plain = PPO(make("reach", num_envs=4, seed=0), PPOConfig(num_steps=16), seed=0)
    assert not {"ent_coef", "clip"} & set(plain.train_iteration()[1])  # constant: not logged


def mean_arrivals(episodes):
    return np.mean([e["arrivals"] for e in episodes])


def test_ppo_learns_the_reach_swarm_task_in_seconds():
    cfg = PPOConfig(num_steps=64, minibatch_size=1024, lr=1e-3, ent_coef=0.01)
    env = make("reach", num_envs=16, seed=0, num_agents=8)
    ppo = PPO(env, cfg, seed=0)
    first = ppo.collect()  # the untrained policy: a few lucky arrivals
    ppo.learn()
    episodes = []
    while ppo.agent_steps < 150_000:
        episodes = ppo.collect()
        ppo.learn()
    assert mean_arrivals(first) < 3
    assert mean_arrivals(episodes) >= 7.5  # of 8


def test_ppo_learns_cartpole_through_the_gymnasium_adapter():
    ppo = PPO(make("gym:CartPole-v1", num_envs=8, seed=0), PPOConfig(), seed=0)
    episodes = []
    while ppo.agent_steps < 80_000:
        episodes += ppo.collect()
        ppo.learn()
    first = np.mean([e["reward"] for e in episodes[:20]])
    last = np.mean([e["reward"] for e in episodes[-20:]])
    assert first < 40 and last > 150
