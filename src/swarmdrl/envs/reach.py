"""``reach-v0``: N disc agents on a square plane, each must reach its own goal.

A small built-in swarm task on the batched protocol, vectorised over ``[E, N]`` in NumPy,
so trainers can be tested in seconds. Agents collide with each other (discs pushed apart,
a penalty per step in contact); an agent that reaches its goal is terminated and leaves
the plane (inactive, out of the way), like a wall-jumping robot that reached the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from swarmdrl.envs.core import BatchedEnv, Info, check_memory, check_state, wrap_step_info
from swarmdrl.validation import ConfigError, param


@dataclass
class ReachParams:
    """Parameters of ``reach-v0`` (lengths in metres, times in seconds)."""

    num_agents: int = param(8, ge=1, le=1024, doc="agents per environment")
    arena_size: float = param(10.0, gt=0, doc="side of the square plane, m")
    agent_radius: float = param(0.25, gt=0, doc="disc radius, m")
    goal_radius: float = param(0.75, gt=0, doc="an agent within this distance arrives, m")
    speed: float = param(1.0, gt=0, doc="speed per axis, m/s")
    dt: float = param(0.5, gt=0, doc="decision period, s")
    max_steps: int = param(50, ge=1, doc="decision steps before truncation")
    neighbours: int = param(2, ge=0, doc="nearest other agents in the observation")
    goal_reward: float = param(1.0, doc="reward on arrival")
    shaping: float = param(0.1, ge=0, doc="reward per metre moved towards the goal")
    collision_penalty: float = param(0.05, ge=0, doc="penalty per step in contact")

    def validate(self, where: str) -> None:
        if self.neighbours > self.num_agents - 1:
            raise ConfigError(
                f"{where}.neighbours: got {self.neighbours}, allowed: <= num_agents - 1 "
                f"= {self.num_agents - 1}"
            )
        if 4 * self.agent_radius >= self.arena_size:
            raise ConfigError(f"{where}.agent_radius: must be < arena_size / 4")


class ReachEnv(BatchedEnv):
    """Observation per agent (float32, ``2 + 2 + 2 * neighbours``), positions divided by
    half the arena side: own position, goal minus own position, then each of the nearest
    active neighbours minus own position (zeros where fewer exist).

    Actions: two branches of 3, velocity ``(a - 1) * speed`` along x and y.
    Reward: ``shaping`` x metres gained towards the goal + ``goal_reward`` on arrival
    - ``collision_penalty`` per step touching another agent.
    Episode metrics: ``reward`` (mean per-agent return), ``length``, ``arrivals``,
    ``collisions`` (agent-steps in contact).
    """

    env_id = "reach-v0"
    Params = ReachParams
    default_num_agents = 8
    action_names = (("-x", "stay", "+x"), ("-y", "stay", "+y"))

    def __init__(
        self, num_envs: int = 1, seed: int | None = None, params: ReachParams | None = None
    ):
        self.p = p = params or ReachParams()
        # collisions and neighbours compare all pairs: ~5 float64 [E, N, N] arrays a step
        check_memory(
            self.env_id,
            40.0 * num_envs * p.num_agents**2,
            "pairwise distances",
            "use fewer agents (num_agents) or environments (num_envs)",
        )
        self.num_envs, self.num_agents = num_envs, p.num_agents
        self.half = p.arena_size / 2
        obs_dim = 4 + 2 * p.neighbours
        self.observation_space = spaces.Box(-2.0, 2.0, (obs_dim,), np.float32)
        self.action_space = spaces.MultiDiscrete([3, 3])
        self.rng = np.random.default_rng(seed)
        E, N = num_envs, p.num_agents
        self.pos = np.zeros((E, N, 2))
        self.goal = np.zeros((E, N, 2))
        self._active = np.ones((E, N), bool)
        self.t = np.zeros(E, np.int64)
        self.ep_return = np.zeros((E, N))
        self.ep_arrivals = np.zeros(E, np.int64)
        self.ep_collisions = np.zeros(E, np.int64)
        self._reset_envs(np.ones(E, bool))

    # -- protocol -------------------------------------------------------------------------
    @property
    def active(self) -> np.ndarray:
        return self._active

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, Info]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.ones(self.num_envs, bool))
        return self._obs(), {}

    def step(self, actions: np.ndarray):
        p = self.p
        actions = self.check_actions(actions)
        act = self._active
        old_dist = np.linalg.norm(self.goal - self.pos, axis=-1)
        vel = (actions - 1) * p.speed * act[..., None]
        lim = self.half - p.agent_radius
        self.pos = np.clip(self.pos + vel * p.dt, -lim, lim)
        touching = self._resolve_collisions()
        dist = np.linalg.norm(self.goal - self.pos, axis=-1)
        arrived = act & (dist < p.goal_radius)
        reward = (
            p.shaping * (old_dist - dist) + p.goal_reward * arrived - p.collision_penalty * touching
        )
        reward = np.where(act, reward, 0.0).astype(np.float32)
        self.ep_return += reward
        self.ep_arrivals += arrived.sum(1)
        self.ep_collisions += touching.sum(1)
        self.t += 1
        terminated = arrived
        self._active = act & ~arrived
        timeout = self.t >= p.max_steps
        truncated = self._active & timeout[:, None]
        done = timeout | ~self._active.any(1)
        obs = self._obs()
        metrics = None
        if done.any():
            metrics = {
                "reward": self.ep_return.mean(1).astype(np.float32),
                "length": self.t.copy(),
                "arrivals": self.ep_arrivals.copy(),
                "collisions": self.ep_collisions.copy(),
            }
            final_obs = obs.copy()
            self._reset_envs(done)
            obs[done] = self._obs()[done]
        else:
            final_obs = None
        info = wrap_step_info({}, done, final_obs, metrics)
        return obs, reward, terminated, truncated, info

    def reset_envs(self, env_ids: np.ndarray, **params: Any) -> np.ndarray:
        if params:
            raise ConfigError(f"reset_envs: {self.env_id} has no reset-time parameters")
        mask = np.zeros(self.num_envs, bool)
        mask[np.asarray(env_ids, np.int64)] = True
        self._reset_envs(mask)
        return self._obs()[np.asarray(env_ids, np.int64)]

    _STATE = ("pos", "goal", "_active", "t", "ep_return", "ep_arrivals", "ep_collisions")

    def get_state(self) -> dict[str, Any]:
        state = {k: getattr(self, k).copy() for k in self._STATE}
        state["rng"] = self.rng.bit_generator.state
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        check_state(self, state, {k: getattr(self, k) for k in self._STATE})
        for k in self._STATE:
            setattr(self, k, np.array(state[k], dtype=getattr(self, k).dtype))
        self.rng.bit_generator.state = state["rng"]

    # -- internals ------------------------------------------------------------------------
    def _reset_envs(self, mask: np.ndarray) -> None:
        n = int(mask.sum())
        lim = self.half - self.p.agent_radius
        self.pos[mask] = self.rng.uniform(-lim, lim, (n, self.num_agents, 2))
        self.goal[mask] = self.rng.uniform(-lim, lim, (n, self.num_agents, 2))
        self._active[mask] = True
        self.t[mask] = 0
        self.ep_return[mask] = 0.0
        self.ep_arrivals[mask] = 0
        self.ep_collisions[mask] = 0

    def _pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Offsets ``[E, N, N, 2]`` (j minus i) and distances ``[E, N, N]``; inf for self
        and for pairs involving an inactive agent."""
        diff = self.pos[:, None, :, :] - self.pos[:, :, None, :]
        dist = np.linalg.norm(diff, axis=-1)
        both = self._active[:, :, None] & self._active[:, None, :]
        both &= ~np.eye(self.num_agents, dtype=bool)
        return diff, np.where(both, dist, np.inf)

    def _resolve_collisions(self) -> np.ndarray:
        """Push overlapping discs apart (each by half the overlap); bool ``[E, N]`` touching."""
        r2 = 2 * self.p.agent_radius
        diff, dist = self._pairs()
        overlap = np.clip(r2 - dist, 0.0, None)  # inf distance -> 0
        touching = (overlap > 0).any(-1)
        if touching.any():
            safe = np.where(np.isfinite(dist) & (dist > 1e-9), dist, 1.0)
            push = (overlap / safe)[..., None] * diff * 0.5
            lim = self.half - self.p.agent_radius
            self.pos = np.clip(self.pos - push.sum(2), -lim, lim)
        return touching

    def _obs(self) -> np.ndarray:
        E, N, k = self.num_envs, self.num_agents, self.p.neighbours
        scale = 1.0 / self.half
        parts = [self.pos * scale, (self.goal - self.pos) * scale]
        if k:
            diff, dist = self._pairs()
            idx = np.argsort(dist, axis=-1)[..., :k]  # [E, N, k]
            near = np.take_along_axis(diff, idx[..., None], axis=2)  # [E, N, k, 2]
            valid = np.isfinite(np.take_along_axis(dist, idx, axis=2))[..., None]
            parts.append((np.where(valid, near, 0.0) * scale).reshape(E, N, 2 * k))
        return np.concatenate(parts, axis=-1).astype(np.float32)
