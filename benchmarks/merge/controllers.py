"""What ``proposals.py`` and ``crashes.py`` share: their arguments, and a run's final
controller acting greedily on unseen episodes."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch

from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.experiments.evaluate import Policy, policy_for
from swarmdrl.experiments.rundir import FINAL, load_run_config, make_env


def parse_args(doc: str) -> argparse.Namespace:
    """``--groups`` (run folders holding ``seed_*``), ``--out``, ``--envs``, ``--decisions``;
    torch on one thread (the scripts run pinned to one core)."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("--groups", type=Path, nargs="+", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--decisions", type=int, default=50)
    torch.set_num_threads(1)
    return ap.parse_args()


def final_controller(
    run: Path, envs: int, env_params: dict[str, Any] | None = None
) -> tuple[Any, Policy, Any]:
    """The run's env (``envs`` environments, ``env_params`` over the run's), its final
    controller (greedy) and the first observations, from ``evaluate_run``'s unseen seed."""
    cfg = load_run_config(run)
    cfg.env.num_envs = envs
    seed = cfg.run.seed + 10_000
    env = make_env(cfg, seed, env_params)
    policy = policy_for(cfg, load_checkpoint(run / FINAL), env, "cpu", True)
    obs, _ = env.reset(seed=seed)
    return env, policy, obs
