"""Probe: what does the chapter-5 DQN learn, and how fast? One trial of a chapter-5
preset (default ``full``: 20 episodes of 1000 steps; lambda as given, reward setting A,
seed 0), with any config overrides; resumable.

    taskset -c 1 python benchmarks/chapter5/probes/probe.py NAME LAMBDA [KEY=VALUE ...] \
        [--preset full|long|long32|thesis32|...] [--out DIR]

e.g. ``probe.py prog1 0.5 'env.params.reward_mode="shaped"' env.params.progress_reward=1``.
The runs and what they showed: ``README.md`` beside this file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from swarmdrl.experiments.train import train
from swarmdrl.thesis.chapter5_trials import PRESETS, trial_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("name")
    ap.add_argument("lam", type=float)
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--preset", default="full", choices=sorted(PRESETS))
    ap.add_argument("--out", default="runs/chapter5-probes")
    args = ap.parse_args()
    torch.set_num_threads(1)  # one core per job on these machines
    extra = [f'run.name="{args.name}"', *args.overrides]
    cfg = trial_config(args.preset, args.lam, "A", Path(args.out), extra)
    print(train(cfg, resume=True))


if __name__ == "__main__":
    main()
