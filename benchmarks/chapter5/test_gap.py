"""Arrivals of a chapter-5 run's trained Q-network in test episodes, at chosen epsilons,
frozen and still learning.

The training episodes of a `long32` run show what the network did *while it learnt*; this
tests the frozen network (best.pt, else final.pt) as the rewards and occlusion reports
do, so the two can be compared:

    python benchmarks/chapter5/test_gap.py RUN_DIR [RUN_DIR ...] --eps 0.05 0.1 --episodes 4

With ``--learning`` it also plays one episode per environment from the same start while
the run goes on learning from its last checkpoint (latest.pt: replay, optimiser, target
net), once at the run's learning rate and once at learning rate 0 (the training loop's
acting without a change of weights: the control). Frozen and learning at one epsilon
differ only in the updates, so a gap between them is the policy's change while it plays.

One core (``torch.set_num_threads(1)``); an episode of 3000 steps at 32 px takes ~10-20 s
frozen, a learning one ~4 min for 4 environments.
"""

from __future__ import annotations

import argparse
import dataclasses
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarmdrl.algos.dqn import DQN
from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.experiments.report import read_episodes
from swarmdrl.experiments.rundir import LATEST, load_run_config, make_env
from swarmdrl.thesis.chapter5_trials import evaluate_model


def learning_episodes(run: Path, seed: int, eps: float, lr: float | None) -> list[dict[str, Any]]:
    """One episode per environment of ``run``'s env (reset with ``seed``, as a test),
    the learner continuing from latest.pt at epsilon ``eps`` and learning rate ``lr``
    (None: the run's)."""
    cfg = load_run_config(run)
    env = make_env(cfg, seed)
    learner = DQN(env, dataclasses.replace(cfg.dqn, eps_end=eps), seed=cfg.run.seed)
    learner.load_state_dict(load_checkpoint(run / LATEST)["dqn"])
    for group in learner.optimizer.param_groups:  # the checkpoint restored the run's lr
        group["lr"] = cfg.dqn.lr if lr is None else lr
    learner.obs, _ = env.reset(seed=seed)
    done: dict[int, dict[str, Any]] = {}
    while len(done) < env.num_envs:
        for e in learner.train_iteration()[0]:
            done.setdefault(e["env"], e)
    return [done[e] for e in sorted(done)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--eps", nargs="+", type=float, default=[0.05])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=10_000)
    ap.add_argument("--learning", action="store_true", help="also test while learning")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(
        "| run | epsilon | network | test arrivals per episode | mean | collisions "
        "| training, last 10% |"
    )
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        train = read_episodes(run)["arrivals"]
        last = train[-max(len(train) // 10, 1) :].mean()
        for eps in args.eps:
            tests = {"frozen": partial(evaluate_model, run, args.episodes, args.seed, eps=eps)}
            if args.learning:
                tests["learning"] = partial(learning_episodes, run, args.seed, eps, None)
                tests["learning, lr 0"] = partial(learning_episodes, run, args.seed, eps, 0.0)
            for name, test in tests.items():
                rows = test()
                a = [int(e["arrivals"]) for e in rows]
                c = np.mean([e["collisions"] for e in rows])
                print(
                    f"| {run} | {eps:g} | {name} | {a} | {np.mean(a):.2f} | {c:,.0f} "
                    f"| {last:.1f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
