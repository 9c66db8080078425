"""PettingZoo ``ParallelEnv`` adapter over one environment of the batched protocol."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from swarmdrl.envs.core import (
    METRICS,
    BatchedEnv,
    episode_metrics,
    obs_map,
    require_integers,
    zeros_obs,
)


class PettingZooEnv(ParallelEnv):
    """A batched env with ``num_envs == 1`` as a PettingZoo parallel environment.

    Agents are named ``agent_0`` ... ``agent_{N-1}``. The batched env's auto-reset is
    hidden: the episode is over when ``agents`` is empty; call ``reset`` to start again.

    Args:
        env: the batched environment (one environment).
        render_mode: ``None`` or ``"rgb_array"`` (``render()`` returns the env's frame).
        keep_departed: an agent that leaves the task (reaches its goal, crashes) stays
            in ``agents`` until the episode ends, with zero observations and rewards and
            both flags False, and reports ``terminated`` at the episode's end. For
            trainers that need every agent at every step (SuperSuit's vector
            environments; what its ``black_death`` wrapper means to do). False: the
            agent leaves ``agents`` on the step it is terminated or truncated.
        discrete_actions: one ``Discrete`` action per agent (the product of the
            ``MultiDiscrete`` branches, first branch slowest) instead of a
            ``MultiDiscrete`` array, for trainers such as DQN that need one.

    Per-agent infos carry the episode's metrics under ``"episode_metrics"`` on its last step.
    """

    metadata = {"render_modes": ["rgb_array"], "is_parallelizable": True}

    def __init__(
        self,
        env: BatchedEnv,
        render_mode: str | None = None,
        keep_departed: bool = False,
        discrete_actions: bool = False,
    ):
        if env.num_envs != 1:
            raise ValueError(f"num_envs: PettingZoo form needs 1 environment, got {env.num_envs}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: got {render_mode!r}, allowed: None, 'rgb_array'")
        self.env = env
        self.render_mode = render_mode
        self.keep_departed = keep_departed
        self.metadata = {**self.metadata, "name": env.env_id}
        self.possible_agents = [f"agent_{i}" for i in range(env.num_agents)]
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_space = env.observation_space
        self._nvec = tuple(int(n) for n in env.action_space.nvec)
        self._act_space = (
            spaces.Discrete(int(np.prod(self._nvec))) if discrete_actions else env.action_space
        )
        self._zero_obs = zeros_obs(self._obs_space)
        self.agents: list[str] = []
        self._departed: set[str] = set()

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict]]:
        obs, _ = self.env.reset(seed=seed)
        if seed is not None:
            for i, space in enumerate((self._obs_space, self._act_space)):
                space.seed(seed + i)
        self.agents = list(self.possible_agents)
        self._departed = set()
        return {a: self._agent_obs(obs, a) for a in self.agents}, {a: {} for a in self.agents}

    def _agent_obs(self, obs: Any, agent: str) -> Any:
        if agent in self._departed:
            return obs_map(np.copy, self._zero_obs)
        # a copy: batched envs may reuse their observation buffers on the next step
        return obs_map(lambda v: v[0, self._index[agent]].copy(), obs)

    def _branches(self, action: Any) -> np.ndarray:
        action = np.asarray(action)
        if isinstance(self._act_space, spaces.Discrete):
            require_integers(action, np.array([self._act_space.n]))
            return np.array(np.unravel_index(action.reshape(()), self._nvec))
        return action.reshape(-1)

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions: missing for live agents {missing}")
        rows = {
            self._index[a]: self._branches(act)
            for a, act in actions.items()
            if a in self._index and a not in self._departed
        }
        # the given dtype, so that the batched env rejects floats rather than a cast
        # truncating them; agents without an action are inactive, and 0 is always valid
        dtype = np.result_type(np.int64, *rows.values())
        batch = np.zeros((1, self.env.num_agents, len(self._nvec)), dtype)
        for i, row in rows.items():
            batch[0, i] = row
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
                if a in self._departed:
                    term_d[a] = True
                elif not (term_d[a] or trunc_d[a]):
                    trunc_d[a] = True
        elif self.keep_departed:  # agents that left now stay, zeroed, until the end
            for a in live:
                if term_d[a] or trunc_d[a]:
                    self._departed.add(a)
                    term_d[a] = trunc_d[a] = False
        info_d: dict[str, dict] = {a: {} for a in live}
        if episode is not None:
            for a in live:
                info_d[a][METRICS] = episode
        self.agents = [a for a in live if not (term_d[a] or trunc_d[a])]
        return obs_d, rew_d, term_d, trunc_d, info_d

    def render(self) -> np.ndarray | None:
        """The environment's RGB frame ``[H, W, 3]`` (None unless ``render_mode`` is set)."""
        return self.env.render(0) if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self.env.close()
