import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from swarmdrl.envs.core import BatchedEnv, wrap_step_info  # noqa: E402

torch.set_num_threads(1)


class CounterEnv(BatchedEnv):
    """A stub on the batched protocol with known rewards, for trainer tests.

    Every agent gets reward 1 per step; agent 0 of each environment leaves (terminates)
    after ``leave_at`` steps; episodes are truncated after ``length`` steps. Observation:
    the step counter and agent index. Actions: branches of sizes ``nvec``.
    """

    env_id = "counter-v0"

    def __init__(self, num_envs=2, num_agents=3, length=5, leave_at=2, nvec=(2, 3)):
        from gymnasium import spaces

        self.num_envs, self.num_agents = num_envs, num_agents
        self.length, self.leave_at = length, leave_at
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.MultiDiscrete(list(nvec))
        self.t = np.zeros(num_envs, np.int64)
        self._active = np.ones((num_envs, num_agents), bool)
        self.ep_return = np.zeros((num_envs, num_agents))
        self.last_actions = None

    @property
    def active(self):
        return self._active

    def _obs(self):
        E, N = self.num_envs, self.num_agents
        t = np.broadcast_to(self.t[:, None], (E, N))
        return np.stack([t, np.broadcast_to(np.arange(N), (E, N))], -1).astype(np.float32)

    def reset(self, seed=None):
        self.t[:] = 0
        self._active[:] = True
        self.ep_return[:] = 0
        return self._obs(), {}

    def step(self, actions):
        self.last_actions = self.check_actions(actions).copy()
        act = self._active.copy()
        reward = act.astype(np.float32)
        self.ep_return += reward
        self.t += 1
        term = np.zeros_like(act)
        term[:, 0] = act[:, 0] & (self.t == self.leave_at)
        self._active = act & ~term
        timeout = self.t >= self.length
        trunc = self._active & timeout[:, None]
        done = timeout | ~self._active.any(1)
        obs = self._obs()
        metrics = final = None
        if done.any():
            metrics = {"reward": self.ep_return.mean(1).astype(np.float32), "length": self.t.copy()}
            final = obs.copy()
            self.t[done] = 0
            self._active[done] = True
            self.ep_return[done] = 0
            obs[done] = self._obs()[done]
        return obs, reward, term, trunc, wrap_step_info({}, done, final, metrics)


@pytest.fixture
def counter_env():
    return CounterEnv()
