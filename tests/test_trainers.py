"""Outside trainers on our environments, with tiny budgets: Stable-Baselines3 through
SuperSuit, and RLlib on the PettingZoo adapter (the README's "Use with other trainers"
recipes, run as written there)."""

import numpy as np
import pytest
import supersuit as ss
from stable_baselines3 import DQN, PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from swarmdrl.envs import make_pettingzoo


@pytest.fixture(autouse=True)
def sb3_logs_in_tmp_path(tmp_path, monkeypatch):
    """SB3's logger makes a folder per model (default: the system's temp folder)."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))


# small and short: each run takes seconds
ENVS = {
    "reach": ("reach", {"num_agents": 4, "max_steps": 20}),
    "walljump": ("walljump", {"num_agents": 4, "arrivals_to_finish": 2, "max_steps": 30}),
    "merge": ("merge", {"max_steps": 20}),
    "merge-ttc": ("merge", {"obs": "ttc", "safety": 3.0, "max_steps": 20}),
    "roundtrip": ("roundtrip", {"num_agents": 4, "image_size": 36, "max_steps": 20}),
}


def sb3_env(key, copies, discrete_actions=False):
    """The README recipe: departed agents kept (zeroed), SuperSuit's vector env of the
    agents, ``copies`` environments concatenated, SB3's episode statistics."""
    name, params = ENVS[key]
    pz = make_pettingzoo(
        name, seed=0, keep_departed=True, discrete_actions=discrete_actions, **params
    )
    venv = ss.pettingzoo_env_to_vec_env_v1(pz)
    venv = ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")
    return VecMonitor(venv), pz.max_num_agents


class EpisodeCheck(BaseCallback):
    """At every episode end: SB3's per-agent statistics (VecMonitor's ``episode``)
    against our metrics, which every agent's info carries on that step."""

    def __init__(self, num_agents):
        super().__init__()
        self.N, self.episodes = num_agents, 0

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        for start in range(0, len(infos), self.N):
            block = range(start, start + self.N)  # the agents of one environment
            if not dones[start]:
                continue
            assert all(dones[i] for i in block), "an environment's agents end together"
            ours = infos[start]["episode_metrics"]
            r = [infos[i]["episode"]["r"] for i in block]
            assert np.mean(r) == pytest.approx(ours["reward"], rel=1e-4, abs=1e-5)
            assert all(infos[i]["episode"]["l"] == ours["length"] for i in block)
            self.episodes += 1
        return True


@pytest.mark.parametrize("key", list(ENVS))
@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_stable_baselines3_trains_through_supersuit(key, algo):
    slow = key.startswith("merge")  # highway-env: ~15 ms a step, more to reset
    venv, N = sb3_env(key, copies=1 if slow else 2, discrete_actions=algo == "dqn")
    policy = "MultiInputPolicy" if key == "roundtrip" else "MlpPolicy"
    if algo == "ppo":
        model = PPO(policy, venv, n_steps=64, batch_size=128, n_epochs=1, device="cpu")
    else:
        model = DQN(policy, venv, learning_starts=256, buffer_size=2048, train_freq=4, device="cpu")
    check = EpisodeCheck(N)
    steps = 1024 if slow else 2048
    model.learn(steps, callback=check)
    assert model.num_timesteps >= steps
    assert check.episodes > 0 and len(model.ep_info_buffer) >= check.episodes
    assert all(set(ep) >= {"r", "l"} for ep in model.ep_info_buffer)
    venv.close()


# -- RLlib ----------------------------------------------------------------------------------
RLLIB_ENVS = {
    **ENVS,
    "roundtrip": ("roundtrip", {"num_agents": 4, "image_size": 16, "max_steps": 20}),
}


@pytest.fixture(scope="module")
def ray_session():
    import ray

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def rllib_env_class():
    """The README recipe's RLlib environment (RLlib's wrapper, episode end fixed)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    class SwarmEnv(ParallelPettingZooEnv):
        """RLlib ends an episode on ``__all__``, which its wrapper sets only when every
        agent of the step is terminated (or every one truncated); ours can end with
        some of each, so the episode is over when the adapter's ``agents`` is empty."""

        def step(self, action_dict):
            obs, rew, term, trunc, info = super().step(action_dict)
            over = not self.par_env.agents
            term["__all__"] = over and all(v for k, v in term.items() if k != "__all__")
            trunc["__all__"] = over and not term["__all__"]
            return obs, rew, term, trunc, info

    return SwarmEnv


@pytest.mark.parametrize("key", ["reach", "walljump", "merge-ttc", "roundtrip"])
def test_rllib_multi_agent_ppo_with_one_shared_policy(key, ray_session):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import FlattenObservations
    from ray.tune.registry import register_env

    name, params = RLLIB_ENVS[key]
    SwarmEnv = rllib_env_class()
    register_env(key, lambda _: SwarmEnv(make_pettingzoo(name, seed=0, **params)))
    batch = 200 if key.startswith("merge") else 400
    config = (
        PPOConfig()
        .environment(key)
        .env_runners(
            num_env_runners=0,
            rollout_fragment_length=batch // 2,
            # RLlib's default encoders take 1-D boxes (and images); flatten
            # merge's [16, 5] / [3, 3, 10] and roundtrip's Dict
            env_to_module_connector=lambda *_, **__: FlattenObservations(multi_agent=True),
        )
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda *_, **__: "shared")
        .training(train_batch_size_per_learner=batch, minibatch_size=100, num_epochs=1)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
    finally:
        algo.stop()
    runners = result["env_runners"]
    assert runners["num_env_steps_sampled"] >= batch
    assert runners["num_episodes"] > 0 and np.isfinite(runners["episode_return_mean"])
