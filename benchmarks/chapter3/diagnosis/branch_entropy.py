"""Entropy per action branch of chapter-3 controllers on the target wall, frozen: why a
controller that crosses with sampled actions may not with greedy ones.

    python benchmarks/chapter3/diagnosis/branch_entropy.py RUN_DIR [RUN_DIR ...] \
        [--steps 1500] [--envs 4]

Each run's final checkpoint acts, sampled and frozen, on the 5 m wall (the run's target
lesson, 5000-step cap) in ``--envs`` environments for ``--steps`` steps from their first
reset; over every active robot-step: each branch's mean entropy (nats) and mean
probability of its most likely action (1: greedy and sampled agree). Needs the runs'
checkpoints (a study's OUT folder, not the committed results). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from swarmdrl.algos.ppo import ActorCritic, sample
from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.envs.core import shape_of
from swarmdrl.experiments.rundir import checkpoint_path, load_run_config, make_env
from swarmdrl.thesis.chapter3_trials import target_wall


@torch.inference_mode()
def branch_stats(run: Path, steps: int, envs: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Branch names, mean entropy ``[B]`` and mean top-action probability ``[B]``."""
    cfg = load_run_config(run)
    cfg.env.num_envs = envs
    env = make_env(cfg, cfg.run.seed + 10_000, target_wall(cfg))
    state = load_checkpoint(checkpoint_path(run, "final"), "cpu")
    net = ActorCritic(
        int(np.prod(shape_of(env.observation_space))), list(env.action_space.nvec), cfg.ppo
    )
    net.load_state_dict(state["ppo"]["policy"])
    torch.manual_seed(0)
    obs, _ = env.reset(seed=cfg.run.seed + 10_000)
    E, N = env.num_envs, env.num_agents
    ent_sum = top_sum = 0.0
    count = 0
    for _ in range(steps):
        logits, _ = net(torch.as_tensor(obs.reshape(E * N, -1), dtype=torch.float32))
        logp = torch.log_softmax(logits, -1)  # [M, B, n]; padded entries have p = 0
        p = logp.exp()
        active = torch.as_tensor(env.active.reshape(-1))
        ent = -(p * logp.clamp_min(-1e4)).sum(-1)  # [M, B]
        ent_sum = ent_sum + ent[active].sum(0)
        top_sum = top_sum + p.max(-1).values[active].sum(0)
        count += int(active.sum())
        obs, _, _, _, _ = env.step(sample(logits).numpy().reshape(E, N, -1))
    env.close()
    names = ["forward", "side", "rotate", "jump", "vote"][: len(env.action_space.nvec)]
    return names, (ent_sum / count).numpy(), (top_sum / count).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--envs", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| run | entropy per branch, nats | top-action probability per branch |")
    print("|---|---|---|")
    for run in args.runs:
        names, ent, top = branch_stats(run, args.steps, args.envs)
        e = ", ".join(f"{n} {v:.2f}" for n, v in zip(names, ent, strict=True))
        t = ", ".join(f"{n} {v:.2f}" for n, v in zip(names, top, strict=True))
        print(f"| {run.parent.name}/{run.name} | {e} | {t} |")


if __name__ == "__main__":
    main()
