"""TorchRL ``EnvBase`` over the batched protocol: ``E`` environments of ``N`` agents as
one TorchRL environment of batch size ``[E]`` with one agent group (``pip install -e
'.[torchrl]'``).

Layout of a step's tensordict (``G`` the group, ``"agents"`` by default; ``B`` action
branches)::

    (G, "observation")              [E, N, *obs_shape]    Box; a Composite for a Dict
    (G, "mask")                     bool [E, N]           agent acts on this observation
    (G, "action")                   int64 [E, N, B]       MultiCategorical (or [E, N]:
                                                          one Categorical, discrete_actions)
    (G, "reward")                   float32 [E, N, 1]
    (G, "done" | "terminated" | "truncated")  bool [E, N, 1]
    (G, "info", "executed_action")  int64, as the action  what the env really ran
    (G, "info", "action_replaced")  bool [E, N, 1]        a safety layer replaced it
    "done" | "terminated" | "truncated"       bool [E, 1] the environment's episode ended
    ("episode_metrics", name)       float32 [E]           valid where "done" (next)

**Agents that leave** (reach their goal, crash) report ``terminated`` on that step and
stay ``done`` (``terminated``) with ``mask`` False, zero observations and zero rewards
until their environment's episode ends, as TorchRL's ``PettingZooWrapper(use_mask=True)``
shows dead agents. The environment's ``done`` is ours: every agent gone or the time
limit. TorchRL reads nested done entries as reset requests too, so use
``rollout(..., break_when_any_done=False)`` (or ``break_when_all_done=True``) to run
whole episodes; collectors and BenchMARL do.

**Auto-reset.** Our environments start a finished episode's next one in the same step.
Here ``next`` holds the finished episode's last observation (our ``final_obs``) and the
first one of the next episode is what ``_reset`` returns for that environment, so
TorchRL's ``step_and_maybe_reset`` (collectors, rollouts) sees the usual MDP. A
``_reset`` mask that names an environment in mid-episode starts a new episode there
(:meth:`~swarmdrl.envs.core.BatchedEnv.reset_envs`); without a mask every environment
restarts. An environment finished but not yet reset is stepped from its next episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, MultiCategorical, Unbounded
from torchrl.envs import EnvBase

from swarmdrl.envs.core import METRICS, BatchedEnv, obs_map

#: the metrics every environment reports (see :mod:`swarmdrl.envs.core`)
PROTOCOL_METRICS = ("reward", "length")


def box_spec(space: spaces.Box, lead: tuple[int, ...]) -> Bounded | Unbounded:
    """The TorchRL spec of a ``Box`` batched as ``[*lead, *shape]``: ``Bounded`` with its
    bounds (integer dtypes give discrete bounded specs), ``Unbounded`` where a bound is
    infinite."""
    shape = (*lead, *space.shape)
    dtype = torch.from_numpy(np.zeros(0, space.dtype)).dtype
    if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        return Unbounded(shape=shape, dtype=dtype)
    low = torch.as_tensor(np.broadcast_to(space.low, shape).copy())
    high = torch.as_tensor(np.broadcast_to(space.high, shape).copy())
    return Bounded(low=low, high=high, shape=shape, dtype=dtype)


def obs_spec(space: spaces.Space, lead: tuple[int, ...]) -> Any:
    """A ``Box`` (:func:`box_spec`) or a ``Dict`` of them (a ``Composite``)."""
    if isinstance(space, spaces.Dict):
        return Composite({k: obs_spec(s, lead) for k, s in space.spaces.items()}, shape=lead)
    assert isinstance(space, spaces.Box), f"observation space: {space}, allowed: Box or Dict"
    return box_spec(space, lead)


def _rows(flags: np.ndarray, ndim: int) -> np.ndarray:
    """``flags`` (``[E]`` or ``[E, N]``) shaped to broadcast over ``ndim`` dimensions."""
    return flags.reshape(flags.shape + (1,) * (ndim - flags.ndim))


def zero_inactive(obs: Any, active: np.ndarray) -> Any:
    """``obs`` with the observations of agents not ``active`` (bool ``[E, N]``) zeroed:
    what an agent that has left shows (our environments leave them stale)."""
    return obs_map(lambda o: np.where(_rows(active, o.ndim), o, 0).astype(o.dtype), obs)


class TorchRLEnv(EnvBase):
    """A batched environment as a TorchRL environment (see the module docstring).

    Args:
        env: the batched environment (same-step auto-reset: every registered one).
        group: the name of the agent group.
        discrete_actions: one ``Categorical`` action per agent, the product of the
            ``MultiDiscrete`` branches (first branch slowest, as the PettingZoo adapter's
            ``discrete_actions``), for libraries that take a single categorical action
            (BenchMARL); False: a ``MultiCategorical`` ``[B]``.
        metrics: the episode metrics (``info["episode_metrics"]`` names) to put under
            ``"episode_metrics"``: the protocol's ``reward`` and ``length`` by default,
            plus any the environment reports (merge: ``arrivals``, ``collisions``,
            ``speed``, ...).
        device: where the tensors live.
    """

    def __init__(
        self,
        env: BatchedEnv,
        group: str = "agents",
        discrete_actions: bool = False,
        metrics: Sequence[str] = PROTOCOL_METRICS,
        device: str | torch.device = "cpu",
    ):
        if env.autoreset != "same_step":
            raise ValueError(
                f"{env.env_id}: autoreset {env.autoreset!r} is not supported, allowed: "
                "'same_step' (a Gymnasium env: use TorchRL's GymEnv)"
            )
        super().__init__(device=device, batch_size=torch.Size([env.num_envs]))
        self.env, self.group, self.discrete_actions = env, group, discrete_actions
        self.metrics = tuple(metrics)
        E, N = env.num_envs, env.num_agents
        self.group_map = {group: [f"agent_{i}" for i in range(N)]}  # PettingZoo's names
        self._nvec = tuple(int(n) for n in env.action_space.nvec)
        if discrete_actions:
            action = Categorical(int(np.prod(self._nvec)), shape=(E, N), dtype=torch.int64)
        else:
            action = MultiCategorical(self._nvec, shape=(E, N, len(self._nvec)), dtype=torch.int64)
        flag = Categorical(2, shape=(E, N, 1), dtype=torch.bool)
        env_flag = Categorical(2, shape=(E, 1), dtype=torch.bool)
        agents = {
            "observation": obs_spec(env.observation_space, (E, N)),
            "mask": Categorical(2, shape=(E, N), dtype=torch.bool),
            "info": Composite(
                executed_action=action.clone(), action_replaced=flag.clone(), shape=(E, N)
            ),
        }
        self.full_observation_spec = Composite(
            {
                group: Composite(agents, shape=(E, N)),
                "episode_metrics": Composite(
                    {k: Unbounded(shape=(E,)) for k in self.metrics}, shape=(E,)
                ),
            },
            shape=(E,),
        )
        self.full_action_spec = Composite(
            {group: Composite(action=action, shape=(E, N))}, shape=(E,)
        )
        self.full_reward_spec = Composite(
            {group: Composite(reward=Unbounded(shape=(E, N, 1)), shape=(E, N))}, shape=(E,)
        )
        self.full_done_spec = Composite(
            {
                group: Composite(
                    {k: flag.clone() for k in ("done", "terminated", "truncated")}, shape=(E, N)
                ),
                **{k: env_flag.clone() for k in ("done", "terminated", "truncated")},
            },
            shape=(E,),
        )
        self._seed: int | None = None
        # our env's current observation (after its auto-reset), what _reset hands out; the
        # environments it already restarted that TorchRL has not reset yet; the agents
        # truncated so far this episode (done and truncated stay set once left)
        self._obs: Any = None
        self._pending = np.zeros(E, bool)
        self._truncated = np.zeros((E, N), bool)

    # -- conversions ----------------------------------------------------------------------
    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        # a copy: our environments may reuse their observation buffers on the next step
        return torch.tensor(x, device=self.device)

    def _obs_td(self, obs: Any) -> Any:
        """Observations ``[E, N, ...]`` (array or dict of arrays) as tensors."""
        if isinstance(obs, dict):
            return TensorDict(
                {k: self._tensor(v) for k, v in obs.items()},
                batch_size=self.batch_size + (self.env.num_agents,),
            )
        return self._tensor(obs)

    def _branches(self, action: torch.Tensor) -> np.ndarray:
        """The agents' actions int64 ``[E, N, B]`` for our environment."""
        a = action.detach().cpu().numpy()
        return np.stack(np.unravel_index(a, self._nvec), -1) if self.discrete_actions else a

    def _action(self, branches: np.ndarray) -> np.ndarray:
        """Our ``[E, N, B]`` actions in this environment's action layout."""
        if self.discrete_actions:
            return np.ravel_multi_index(tuple(np.moveaxis(branches, -1, 0)), self._nvec)
        return branches

    def _agents_td(
        self, obs: Any, mask: np.ndarray, executed: np.ndarray, replaced: np.ndarray
    ) -> TensorDict:
        """The group's entries besides rewards and done flags."""
        return TensorDict(
            {
                "observation": self._obs_td(obs),
                "mask": self._tensor(mask),
                "info": {
                    "executed_action": self._tensor(self._action(executed)),
                    "action_replaced": self._tensor(replaced[..., None]),
                },
            },
            batch_size=self.batch_size + (self.env.num_agents,),
            device=self.device,
        )

    def _reset_td(self) -> TensorDictBase:
        """The current observations, as ``_reset`` returns them (done entries: False)."""
        E, N, B = self.env.num_envs, self.env.num_agents, len(self._nvec)
        active = self.env.active
        agents = self._agents_td(
            zero_inactive(self._obs, active),
            active,
            np.zeros((E, N, B), np.int64),
            np.zeros((E, N), bool),
        )
        metrics = {k: torch.zeros(E, device=self.device) for k in self.metrics}
        return TensorDict(
            {self.group: agents, "episode_metrics": metrics},
            batch_size=self.batch_size,
            device=self.device,
        )

    def protocol_policy(
        self, policy: Callable[[TensorDictBase], TensorDictBase], transform: Any = None
    ) -> Callable[[Any], np.ndarray]:
        """A TorchRL ``policy`` (reads ``(group, "observation")``, writes ``(group,
        "action")``; ``transform``, e.g. a ``Compose``, applied first) as our protocol's
        ``obs -> actions [E, N, B]`` on this environment's batched env, for
        :func:`swarmdrl.experiments.evaluate.evaluate`. Run it under TorchRL's
        ``set_exploration_type`` of your choice (deterministic: the most likely action)."""

        def act(obs: Any) -> np.ndarray:
            active = self.env.active
            agents = TensorDict(
                {
                    "observation": self._obs_td(zero_inactive(obs, active)),
                    "mask": self._tensor(active),
                },
                batch_size=self.batch_size + (self.env.num_agents,),
            )
            td = TensorDict({self.group: agents}, batch_size=self.batch_size, device=self.device)
            if transform is not None:
                td = transform(td)
            return self._branches(policy(td).get((self.group, "action")))

        return act

    # -- EnvBase --------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:  # a full reset: new episodes everywhere
            self._obs, _ = self.env.reset(seed=self._seed)
            self._seed = None  # later resets continue the seeded stream
            self._pending[:] = False
            self._truncated[:] = False
            return self._reset_td()
        ids = reset.reshape(self.env.num_envs).cpu().numpy()
        # environments our env restarted when their episode ended are ready already
        restart = np.flatnonzero(ids & ~self._pending)
        if len(restart):
            first = self.env.reset_envs(restart)
            self._obs = obs_map(np.copy, self._obs)

            def put(cur: np.ndarray, new: np.ndarray) -> None:
                cur[restart] = new

            obs_map(put, self._obs, first)
            self._truncated[restart] = False
        self._pending &= ~ids
        return self._reset_td()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        E, N = self.env.num_envs, self.env.num_agents
        chosen = self._branches(tensordict.get((self.group, "action")))
        was_active = self.env.active.copy()
        obs, reward, terminated, truncated, info = self.env.step(chosen)
        ended = info.get("_episode", np.zeros(E, bool))
        last = obs
        if ended.any():  # the finished episodes' last observations, not the next ones'
            last = obs_map(
                lambda o, f: np.where(_rows(ended, o.ndim), f, o), obs, info["final_obs"]
            )
        last = zero_inactive(last, was_active)  # an agent that leaves now keeps its last
        self._obs = obs
        self._pending |= ended
        mask = self.env.active & ~ended[:, None]
        done = ~mask  # left this episode, or its episode ended
        self._truncated |= truncated
        trunc = self._truncated & done
        env_trunc = ended & trunc.any(1)
        self._truncated[ended] = False
        executed = np.asarray(info.get("executed_action", chosen), np.int64)
        replaced = np.asarray(info.get("action_replaced", np.zeros((E, N), bool)))
        agents = self._agents_td(last, mask, executed, replaced)
        agents.update(
            {
                "reward": self._tensor(reward[..., None]),
                "done": self._tensor(done[..., None]),
                "terminated": self._tensor((done & ~trunc)[..., None]),
                "truncated": self._tensor(trunc[..., None]),
            }
        )
        values = info.get(METRICS) if ended.any() else None
        missing = [] if values is None else sorted(set(self.metrics) - set(values))
        if missing and values is not None:
            raise ValueError(
                f"metrics: {self.env.env_id} reports no {missing}, allowed: {sorted(values)}"
            )
        metrics = {
            k: self._tensor(np.where(ended, values[k], 0).astype(np.float32))
            if values is not None
            else torch.zeros(E, device=self.device)
            for k in self.metrics
        }
        return TensorDict(
            {
                self.group: agents,
                "episode_metrics": metrics,
                "done": self._tensor(ended[:, None]),
                "terminated": self._tensor((ended & ~env_trunc)[:, None]),
                "truncated": self._tensor(env_trunc[:, None]),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        """The next full reset starts every environment from ``seed`` (our env's seed)."""
        self._seed = seed

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.env.close()
        super().close(raise_if_closed=raise_if_closed)
