"""BenchMARL tasks on our environments (``pip install -e '.[benchmarl]'``).

>>> from benchmarl.algorithms import MappoConfig
>>> from benchmarl.experiment import Experiment, ExperimentConfig
>>> from benchmarl.models import MlpConfig
>>> from swarmdrl.envs.benchmarl import SwarmTask
>>> task = SwarmTask.MERGE_SIMPLE_SAFETY.get_task()   # or get_task({"params": {...}})
>>> Experiment(task, MappoConfig.get_from_yaml(), MlpConfig.get_from_yaml(),
...            seed=0, config=ExperimentConfig.get_from_yaml()).run()

Each task is one of our environments through :class:`~swarmdrl.envs.torchrl.TorchRLEnv`
(one group ``"agents"``, one ``Categorical`` action per agent: BenchMARL's discrete
algorithms take no ``MultiCategorical``, so walljump's four branches are flattened into
54 actions). Its config: ``env`` (the registered name), ``params`` (the environment's
parameters, merged into the task's defaults) and ``metrics`` (the episode metrics logged
as ``collection/swarmdrl/<name>``, the mean over the episodes that ended in a batch).
Observations are flattened to vectors (BenchMARL's MLP takes 1-D features; the round
trip's image also cast to float and scaled to 0-1), so the default ``MlpConfig`` runs
on every task.

The tasks are Python objects, not BenchMARL's Hydra registry (``benchmarl/run.py`` reads
task YAML files from BenchMARL's own package): build experiments in Python.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from benchmarl.environments.common import Task, TaskClass
from tensordict import TensorDictBase
from torchrl.data import Composite
from torchrl.envs import (
    DTypeCastTransform,
    EnvBase,
    FlattenObservation,
    ObservationNorm,
    Transform,
)

from swarmdrl.envs import make
from swarmdrl.envs.torchrl import PROTOCOL_METRICS, TorchRLEnv

GROUP = "agents"
MERGE_METRICS = ("arrivals", "collisions", "missed", "speed", "replaced")
#: each task's default config; the merge tasks: thesis section 4.3.1 (TTC observation,
#: Safety Check at 3 s), the round trip at a small camera image
CONFIGS: dict[str, dict[str, Any]] = {
    "MERGE_SIMPLE": {
        "env": "merge",
        "params": {"task": "simple", "obs": "ttc"},
        "metrics": MERGE_METRICS,
    },
    "MERGE_SIMPLE_SAFETY": {
        "env": "merge",
        "params": {"task": "simple", "obs": "ttc", "safety": 3.0},
        "metrics": MERGE_METRICS,
    },
    "MERGE_HARD": {
        "env": "merge",
        "params": {"task": "hard", "obs": "ttc"},
        "metrics": MERGE_METRICS,
    },
    "MERGE_HARD_SAFETY": {
        "env": "merge",
        "params": {"task": "hard", "obs": "ttc", "safety": 3.0},
        "metrics": MERGE_METRICS,
    },
    "WALLJUMP": {"env": "walljump", "params": {}, "metrics": ("arrivals",)},
    "ROUNDTRIP": {
        "env": "roundtrip",
        "params": {"image_size": 16},
        "metrics": ("arrivals", "collisions", "near_steps"),
    },
}


def _group_entry(env: EnvBase, key: str) -> Composite:
    """``{GROUP: {key: spec}}`` of ``env``'s observation spec, without the batch ``[E]``."""
    group = env.full_observation_spec_unbatched[GROUP]
    return Composite({GROUP: Composite({key: group[key]}, shape=group.shape)})


class SwarmTaskClass(TaskClass):
    """A BenchMARL task over one of our environments (config: see the module docstring)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any):
        cfg = copy.deepcopy(self.config)
        metrics = (*PROTOCOL_METRICS, *cfg["metrics"])
        return lambda: TorchRLEnv(
            make(cfg["env"], num_envs=num_envs, seed=seed, **cfg["params"]),
            GROUP,
            discrete_actions=True,
            metrics=metrics,
            device=device,
        )

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False  # BenchMARL renders through torchvision (see pyproject.toml)

    def max_steps(self, env: EnvBase) -> int:
        return int(env.env.p.max_steps)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def observation_spec(self, env: EnvBase) -> Composite:
        return _group_entry(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _group_entry(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return None  # MAPPO's critic then reads every agent's observation

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        """Every observation flattened to ``[N, features]`` (images cast, scaled to 0-1)."""
        spec = env.observation_spec[GROUP, "observation"]
        leaves = (
            {(GROUP, "observation", k): s for k, s in spec.items()}
            if isinstance(spec, Composite)
            else {(GROUP, "observation"): spec}
        )
        transforms: list[Transform] = []
        for key, leaf in leaves.items():
            if leaf.dtype == torch.uint8:  # a camera image, 0-255
                transforms += [
                    DTypeCastTransform(torch.uint8, torch.float32, in_keys=[key]),
                    ObservationNorm(loc=0.0, scale=1 / 255, in_keys=[key]),
                ]
            feature_dims = len(leaf.shape) - len(env.batch_size) - 1
            if feature_dims > 1:
                transforms.append(FlattenObservation(-feature_dims, -1, in_keys=[key]))
        return transforms

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Our episode metrics, mean over the episodes that ended in ``batch``."""
        ended = batch.get(("next", "done"))[..., 0]
        if not ended.any():
            return {}
        metrics = batch.get(("next", "episode_metrics"))
        return {f"collection/swarmdrl/{k}": v[ended].mean().item() for k, v in metrics.items()}

    @staticmethod
    def env_name() -> str:
        return "swarmdrl"


class SwarmTask(Task):
    """Our environments as BenchMARL tasks (defaults: :data:`CONFIGS`)."""

    MERGE_SIMPLE = None
    MERGE_SIMPLE_SAFETY = None
    MERGE_HARD = None
    MERGE_HARD_SAFETY = None
    WALLJUMP = None
    ROUNDTRIP = None

    @staticmethod
    def associated_class():
        return SwarmTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        """The task with its default config, ``config``'s keys replacing them (its
        ``params`` merged into the defaults'); not BenchMARL's YAML files."""
        cfg = copy.deepcopy(CONFIGS[self.name])
        given = copy.deepcopy(config or {})
        cfg["params"].update(given.pop("params", {}))
        cfg.update(given)
        unknown = sorted(set(cfg) - {"env", "params", "metrics"})
        if unknown:
            raise ValueError(
                f"{self.name} config: unknown keys {unknown}, allowed: 'env', 'params', 'metrics'"
            )
        cfg["metrics"] = tuple(cfg["metrics"])
        return self.associated_class()(name=self.name, config=cfg)
