"""Gymnasium single-agent environments on the batched protocol (``gym:ID`` in ``make``).

``E`` copies of a Gymnasium environment, made by ``gymnasium.make_vec`` (its vectorised
implementation where it has one, as ``CartPole-v1`` does, else a ``SyncVectorEnv``), are
presented as ``E`` environments of one agent each, so swarmdrl's trainers run unchanged
on any discrete-action Gymnasium task (our PPO reference benchmark uses
``gym:CartPole-v1``).

Gymnasium's vectorised environments reset a finished sub-environment on the *next* step,
ignoring that step's action. That step is shown as one step in which the agent is
inactive (``autoreset = "next_step"``), so trainers mask it out like any inactive step.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from swarmdrl.envs.core import BatchedEnv, Info, wrap_step_info
from swarmdrl.validation import ConfigError, close_matches_hint


def check_gym_params(gym_id: str, params: dict[str, Any], where: str = "params") -> None:
    """Fail with a :class:`ConfigError` naming the id or parameter unless
    ``gym.make(gym_id, **params)`` works (``vectorization`` is ours, not the env's)."""
    try:
        gym.spec(gym_id)
    except gym.error.Error as e:
        valid = sorted(gym.registry)
        raise ConfigError(
            f"env name: unknown Gymnasium id {gym_id!r}{close_matches_hint(gym_id, valid)} "
            f"({e}; `python -c 'import gymnasium; gymnasium.pprint_registry()'` lists them)"
        ) from None
    kwargs = {k: v for k, v in params.items() if k != "vectorization"}
    try:
        gym.make(gym_id, **kwargs).close()
    except (TypeError, ValueError, gym.error.Error) as e:
        raise ConfigError(f"{where} of gym:{gym_id}: {e}") from None


class GymnasiumEnv(BatchedEnv):
    """``E`` copies of ``gymnasium.make(gym_id, **kwargs)`` as ``E`` x 1 agents."""

    def __init__(
        self,
        gym_id: str,
        num_envs: int = 1,
        seed: int | None = None,
        vectorization: Literal["auto", "vector", "sync"] = "auto",
        **kwargs: Any,
    ):
        """``vectorization``: ``"vector"`` Gymnasium's vectorised implementation, ``"sync"``
        a ``SyncVectorEnv`` of single environments (same-step reset), ``"auto"`` the first
        when the environment has one (``gymnasium.make_vec``'s default)."""
        self.env_id = f"gym:{gym_id}"
        self.num_envs, self.num_agents = num_envs, 1
        if vectorization not in ("auto", "vector", "sync"):
            raise ValueError(
                f"vectorization: got {vectorization!r}, allowed: 'auto', 'vector', 'sync'"
            )
        check_gym_params(gym_id, kwargs, "params")
        has_vector = gym.spec(gym_id).vector_entry_point is not None
        if vectorization == "vector" or (vectorization == "auto" and has_vector):
            self.venv = gym.make_vec(
                gym_id, num_envs, vectorization_mode="vector_entry_point", **kwargs
            )
        else:
            self.venv = SyncVectorEnv(
                [lambda: gym.make(gym_id, **kwargs) for _ in range(num_envs)],
                autoreset_mode=AutoresetMode.SAME_STEP,
            )
        mode = self.venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise ValueError(f"gym:{gym_id}: unsupported autoreset mode {mode}")
        self.autoreset = "same_step" if mode == AutoresetMode.SAME_STEP else "next_step"
        obs_space = self.venv.single_observation_space
        act_space = self.venv.single_action_space
        if not isinstance(obs_space, spaces.Box):
            raise ValueError(f"gym:{gym_id}: observation space must be a Box, got {obs_space}")
        self.observation_space = spaces.Box(
            obs_space.low.astype(np.float32), obs_space.high.astype(np.float32), dtype=np.float32
        )
        if isinstance(act_space, spaces.Discrete):
            self._start = np.array([act_space.start])
            self.action_space = spaces.MultiDiscrete([int(act_space.n)])
        elif isinstance(act_space, spaces.MultiDiscrete):
            self._start = np.asarray(act_space.start).ravel()
            self.action_space = spaces.MultiDiscrete(np.asarray(act_space.nvec).ravel())
        else:
            raise ValueError(
                f"gym:{gym_id}: action space must be Discrete or MultiDiscrete, got {act_space}"
            )
        self._discrete = isinstance(act_space, spaces.Discrete)
        self._active = np.ones((num_envs, 1), bool)
        self._seed = seed
        self.ep_return = np.zeros(num_envs)
        self.ep_length = np.zeros(num_envs, np.int64)

    @property
    def active(self) -> np.ndarray:
        return self._active

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, Info]:
        seed = self._seed if seed is None else seed
        obs, _ = self.venv.reset(seed=seed)
        self._active[:] = True
        self.ep_return[:] = 0
        self.ep_length[:] = 0
        return obs.astype(np.float32)[:, None], {}

    def step(self, actions: np.ndarray):
        actions = self.check_actions(actions)[:, 0] + self._start
        if self._discrete:
            actions = actions[:, 0]
        obs, rew, term, trunc, vinfo = self.venv.step(actions)
        live = self._active[:, 0]  # False: this step only resets (next-step auto-reset)
        rew = np.where(live, rew, 0.0).astype(np.float32)
        self.ep_return += rew
        self.ep_length += live
        done = (term | trunc) & live
        metrics: dict[str, np.ndarray] | None = None
        final_obs = None
        obs = obs.astype(np.float32)[:, None]
        if done.any():
            metrics = {"reward": self.ep_return.astype(np.float32), "length": self.ep_length.copy()}
            final_obs = obs.copy()
            if self.autoreset == "same_step":
                idx = np.flatnonzero(done)
                final_obs[idx, 0] = np.stack([vinfo["final_obs"][i] for i in idx])
            self.ep_return = np.where(done, 0.0, self.ep_return)
            self.ep_length = np.where(done, 0, self.ep_length)
        if self.autoreset == "next_step":
            self._active = ~done[:, None]
        info = wrap_step_info({}, done, final_obs, metrics)
        return obs, rew[:, None], (term & live)[:, None], (trunc & live)[:, None], info

    def close(self) -> None:
        self.venv.close()
