"""PettingZoo ``ParallelEnv`` adapter over one environment of the batched protocol."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmdrl.envs.core import BatchedEnv, episode_metrics, obs_map


class PettingZooEnv(ParallelEnv):
    """A batched env with ``num_envs == 1`` as a PettingZoo parallel environment.

    Agents are named ``agent_0`` ... ``agent_{N-1}``. An agent leaves ``agents`` on the
    step it is terminated or truncated; the episode is over when ``agents`` is empty
    (the batched env's auto-reset is hidden: call ``reset`` to start again).
    Actions are ``MultiDiscrete`` arrays (one entry per branch).
    """

    metadata = {"render_modes": [], "is_parallelizable": True}

    def __init__(self, env: BatchedEnv):
        if env.num_envs != 1:
            raise ValueError(f"num_envs: PettingZoo form needs 1 environment, got {env.num_envs}")
        self.env = env
        self.metadata = {**self.metadata, "name": env.env_id}
        self.possible_agents = [f"agent_{i}" for i in range(env.num_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = env.observation_space
        self._act_space = env.action_space
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        obs, _ = self.env.reset(seed=seed)
        if seed is not None:
            for i, space in enumerate((self._obs_space, self._act_space)):
                space.seed(seed + i)
        self.agents = list(self.possible_agents)
        return {a: self._agent_obs(obs, a) for a in self.agents}, {a: {} for a in self.agents}

    def _agent_obs(self, obs: Any, agent: str) -> Any:
        # a copy: batched envs may reuse their observation buffers on the next step
        return obs_map(lambda v: v[0, self._index[agent]].copy(), obs)

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: missing for live agents {missing}")
        batch = np.zeros((1, self.env.num_agents, self.env.num_branches), np.int64)
        for a, act in actions.items():
            if a in self._index:
                batch[0, self._index[a]] = np.asarray(act).reshape(-1)
        obs, rew, term, trunc, info = self.env.step(batch)
        if "_episode" in info and info["_episode"][0]:
            obs = info["final_obs"]  # hide the auto-reset
            episode = episode_metrics(info, 0)
        else:
            episode = None
        live = self.agents
        obs_d = {a: self._agent_obs(obs, a) for a in live}
        rew_d = {a: float(rew[0, self._index[a]]) for a in live}
        term_d = {a: bool(term[0, self._index[a]]) for a in live}
        trunc_d = {a: bool(trunc[0, self._index[a]]) for a in live}
        if episode is not None:  # episode over: every remaining agent is done
            for a in live:
                if not (term_d[a] or trunc_d[a]):
                    trunc_d[a] = True
        info_d: dict[str, dict] = {a: {} for a in live}
        if episode is not None:
            for a in live:
                info_d[a]["episode"] = episode
        self.agents = [a for a in live if not (term_d[a] or trunc_d[a])]
        return obs_d, rew_d, term_d, trunc_d, info_d

    def close(self) -> None:
        self.env.close()
