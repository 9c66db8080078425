"""What the training loop (:func:`swarmdrl.experiments.train.train`) needs of a learner;
:class:`~swarmdrl.algos.ppo.PPO` and :class:`~swarmdrl.algos.dqn.DQN` provide it."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from swarmdrl.envs.core import BatchedEnv


@runtime_checkable
class Learner(Protocol):
    """A learner on one batched environment, trained one iteration at a time."""

    env: BatchedEnv
    #: active agent-steps collected so far (the budget counts these)
    agent_steps: int
    #: iterations done (a PPO rollout and its update; a DQN run of ``iteration_steps``)
    updates: int
    #: actions the environment replaced (``info["action_replaced"]``) so far
    replaced: int
    #: the observations the next iteration acts on (the environment's, as it returned
    #: them: ``[E, N, ...]`` arrays, or a dict of them); callbacks may read them
    obs: Any

    def train_iteration(self) -> tuple[list[dict[str, Any]], dict[str, float]]:
        """Collect experience and learn from it once; returns the episodes that ended
        (``agent_step``, ``env`` and the environment's metrics each) and the iteration's
        statistics (losses, diagnostics: one ``updates.csv`` row)."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything to continue exactly (networks, optimiser, RNGs, environment)."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""
        ...
