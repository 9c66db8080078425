"""Overhead per trial of each executor against running the trials in this process.

    taskset -c 1 python benchmarks/executors/run.py --trials 4 --repeats 3

A tiny reach-v0 trial (2000 agent-steps, about a second of training) is run ``--trials``
times per executor, ``--repeats`` times; overhead per trial = (executor wall time -
in-process wall time) / trials. ``ray (cold)`` includes starting a local Ray,
``ray (warm)`` joins one already started (a cluster's case). Writes results.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.executors import ProcessExecutor, RayExecutor, SerialExecutor
from swarmdrl.experiments.seeds import SeedJob, run_job

TINY = [
    "env.num_envs=4",
    "env.params.num_agents=4",
    "ppo.num_steps=32",
    "ppo.minibatch_size=256",
    "run.total_agent_steps=2000",
    "run.tensorboard=false",
]


def timed(executor, trials: int) -> float:
    with tempfile.TemporaryDirectory() as out:
        jobs = [
            SeedJob(
                load_config("reach_ppo", [*TINY, f'run.out_dir="{out}"', f"run.seed={s}"]),
                False,
                False,
                0,
                False,
            )
            for s in range(trials)
        ]
        t0 = time.perf_counter()
        executor.map(run_job, jobs)
        return time.perf_counter() - t0


def main() -> None:
    import ray

    p = argparse.ArgumentParser()
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=str(Path(__file__).with_name("results.json")))
    args = p.parse_args()
    walls: dict[str, list[float]] = {
        k: [] for k in ("in-process", "process", "ray (cold)", "ray (warm)")
    }
    for _ in range(args.repeats):
        walls["in-process"].append(timed(SerialExecutor(), args.trials))
        walls["process"].append(timed(ProcessExecutor(2), args.trials))
        walls["ray (cold)"].append(timed(RayExecutor(workers=2), args.trials))
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        walls["ray (warm)"].append(timed(RayExecutor(), args.trials))
        ray.shutdown()
    base = min(walls["in-process"])
    result = {
        "trials": args.trials,
        "repeats": args.repeats,
        "machine": platform.processor() or platform.machine(),
        "ray": ray.__version__,
        "wall_s": walls,
        "overhead_per_trial_s": {k: (min(v) - base) / args.trials for k, v in walls.items()},
    }
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result["overhead_per_trial_s"], indent=2))


if __name__ == "__main__":
    main()
