"""Experience replay for DQN: a ring buffer of transitions, uniform or prioritized, and
an n-step accumulator in front of it (ours, opt-in: thesis Eq. 5.2 is one-step)."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces

from swarmdrl.envs.core import shape_of


class Replay:
    """Ring buffer of transitions (observations in their own dtype: images stay uint8).

    Prioritized: proportional priorities ``p^alpha`` (new transitions get the current
    maximum), sampled with importance weights ``(N p)^-beta`` normalised by their max.
    """

    def __init__(self, obs_space: spaces.Space, capacity: int, prioritized: bool, alpha: float):
        self.capacity, self.size, self.pos = capacity, 0, 0
        parts = obs_space.spaces if isinstance(obs_space, spaces.Dict) else {"obs": obs_space}
        self.keys = list(parts)
        self.obs = {k: np.zeros((capacity, *shape_of(s)), s.dtype) for k, s in parts.items()}
        self.next_obs = {k: np.zeros_like(v) for k, v in self.obs.items()}
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.terminal = np.zeros(capacity, np.bool_)
        self.discount = np.zeros(capacity, np.float32)  # gamma^k of n-step returns
        self.prioritized, self.alpha = prioritized, alpha
        self.priority = np.zeros(capacity, np.float64)

    def add(
        self,
        obs: dict,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: dict,
        terminal: np.ndarray,
        discount: np.ndarray | None = None,
    ) -> None:
        """Add ``n`` transitions (each array's first axis); ``discount``: the factor of
        each one's bootstrap (n-step returns; unused by one-step targets)."""
        n = len(action)
        idx = (self.pos + np.arange(n)) % self.capacity
        if n > self.capacity:  # only the newest fit
            idx, sl = idx[-self.capacity :], slice(n - self.capacity, n)
        else:
            sl = slice(0, n)
        for k in self.keys:
            self.obs[k][idx] = obs[k][sl]
            self.next_obs[k][idx] = next_obs[k][sl]
        self.action[idx], self.reward[idx], self.terminal[idx] = (
            action[sl],
            reward[sl],
            terminal[sl],
        )
        if discount is not None:
            self.discount[idx] = discount[sl]
        top = self.priority[: self.size].max() if self.size else 1.0
        self.priority[idx] = top
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, n: int, rng: np.random.Generator, beta: float):
        """Indices ``[n]`` and importance weights ``[n]`` (ones when uniform)."""
        if not self.prioritized:
            return rng.integers(0, self.size, n), np.ones(n, np.float32)
        p = self.priority[: self.size] ** self.alpha
        p /= p.sum()
        idx = rng.choice(self.size, n, p=p)
        w = (self.size * p[idx]) ** (-beta)
        return idx, (w / w.max()).astype(np.float32)

    def update_priorities(self, idx: np.ndarray, td: np.ndarray) -> None:
        self.priority[idx] = np.abs(td) + 1e-6

    def state_dict(self) -> dict[str, Any]:
        return {k: copy.deepcopy(v) for k, v in vars(self).items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        vars(self).update(state)


class NStep:
    """Turns one-step transitions of ``M`` robots into n-step ones: each robot's
    ``sum_k gamma^k r_{t+k}`` over ``n`` steps with the observation ``n`` steps on, or
    fewer where its episode ended (cut there: the final observation, its ``terminal``,
    the bootstrap factor ``gamma^k``). Batched over robots; a transition leaves after
    ``n - 1`` more steps. Every robot must act at every step (the round trip's do)."""

    def __init__(self, n: int, gamma: float):
        self.n, self.gamma = n, gamma
        self.window: list[dict[str, Any]] = []

    def push(
        self,
        obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: dict[str, np.ndarray],
        terminal: np.ndarray,
        done: np.ndarray,
    ) -> tuple[Any, ...] | None:
        """Add one step (rows ``[M]``; ``done``: the robot's episode ended, terminal or
        truncated); returns ``(obs, action, return, next_obs, terminal, discount)`` of the
        step ``n - 1`` before, or None while the window fills."""
        self.window.append(
            dict(obs=obs, action=action, reward=reward, next=next_obs, terminal=terminal, done=done)
        )
        if len(self.window) < self.n:
            return None
        w, self.window = self.window, self.window[1:]
        done_k = np.stack([s["done"] for s in w])  # [n, M]
        done_k[-1] = True  # the window's end cuts every return
        cut = done_k.argmax(0)  # the first step that ends the return, per robot
        rows = np.arange(len(cut))
        k = np.arange(self.n)[:, None]
        weights = np.where(k <= cut, self.gamma ** k.astype(np.float32), 0.0)
        ret = (weights * np.stack([s["reward"] for s in w])).sum(0).astype(np.float32)
        # the last step's observations, but where an episode ended inside the window (no
        # stack of all n steps' images to pick one row each)
        ended = cut < self.n - 1
        nxt = {}
        for key in obs:
            nxt[key] = w[-1]["next"][key].copy() if ended.any() else w[-1]["next"][key]
            for j in np.unique(cut[ended]):
                nxt[key][cut == j] = w[j]["next"][key][cut == j]
        terminal_ = np.stack([s["terminal"] for s in w])[cut, rows]
        discount = (self.gamma ** (cut + 1.0)).astype(np.float32)
        return w[0]["obs"], w[0]["action"], ret, nxt, terminal_, discount

    def state_dict(self) -> dict[str, Any]:
        return {"window": copy.deepcopy(self.window)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.window = copy.deepcopy(state["window"])
