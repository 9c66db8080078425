"""Arrivals of a chapter-5 run's trained Q-network in test episodes, at chosen epsilons.

The training episodes of a `long32` run show what the network did *while it learnt*; this
tests the frozen network (best.pt, else final.pt) as the rewards and occlusion reports
do, so the two can be compared:

    python benchmarks/chapter5/test_gap.py RUN_DIR [RUN_DIR ...] --eps 0.05 0.1 --episodes 4

One core (``torch.set_num_threads(1)``); an episode of 3000 steps at 32 px takes ~10-20 s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from swarmdrl.experiments.chapter5 import evaluate_model
from swarmdrl.experiments.report import read_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--eps", nargs="+", type=float, default=[0.05])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=10_000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print("| run | epsilon | test arrivals per episode | mean | collisions | training, last 10% |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        train = read_episodes(run)["arrivals"]
        last = train[-max(len(train) // 10, 1) :].mean()
        for eps in args.eps:
            rows = evaluate_model(run, args.episodes, args.seed, eps=eps)
            a = [int(e["arrivals"]) for e in rows]
            c = np.mean([e["collisions"] for e in rows])
            print(f"| {run} | {eps:g} | {a} | {np.mean(a):.2f} | {c:,.0f} | {last:.1f} |")


if __name__ == "__main__":
    main()
