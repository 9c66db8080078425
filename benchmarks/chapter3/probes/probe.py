"""Chapter 3 probes (issue 28): the first agent-steps of a study trial under another
reading, stopped with a checkpoint (so the trial can be continued to the full budget):

    taskset -c 1 python benchmarks/chapter3/probes/probe.py NAME METHOD SEED [KEY=VALUE ...] \\
        [--stop-at 3000000] [--preset full] [--out DIR]

e.g. ``probe.py mb256 stacl 2 ppo.minibatch_size=256``. The trial is the ``--preset``'s
(``full``: ``walljump_ch3``; ``thesis``: its Table 3.1 minibatch and ML-Agents schedules;
both 1e7 agent-steps), so schedules over the budget (``ppo.anneal_lr``) keep their
full-length meaning. ``table.py`` beside this file tabulates the probes; the runs and
what they showed: ``README.md``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from swarmdrl.experiments import stop
from swarmdrl.experiments.train import train
from swarmdrl.thesis.chapter3_trials import method_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("name")
    ap.add_argument("method")
    ap.add_argument("seed", type=int)
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--stop-at", type=int, default=3_000_000, help="agent-steps")
    ap.add_argument("--preset", default="full", choices=["full", "thesis"])
    ap.add_argument("--out", default="runs/chapter3-probes")
    args = ap.parse_args()
    torch.set_num_threads(1)  # one core per job on these machines
    extra = [
        f'run.name="{args.name}-{args.method}"',
        f"run.seed={args.seed}",
        "run.tensorboard=false",
        *args.overrides,
    ]
    cfg = method_config(args.preset, args.method, Path(args.out), extra)

    def stop_at(learner, run_dir, episodes) -> None:
        if learner.agent_steps >= args.stop_at:
            stop.request()

    try:
        train(cfg, resume=True, callback=stop_at)
    except stop.Interrupted as e:
        print(e)


if __name__ == "__main__":
    main()
