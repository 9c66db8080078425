"""Whether bfloat16 pays on this CPU at the thesis32 preset's shapes (issue 27: a trial's
cost): the chapter-5 learning loop of ``swarmdrl reproduce roundtrip --preset thesis32``
(32 px, 4 environments of 36 robots, 4 gradient steps of batch 32 per vector step,
double DQN) timed with ``dqn.precision`` float32 and bfloat16, interleaved, after the
replay holds enough to learn.

    taskset -c 0 python benchmarks/dqn/precision.py --iterations 3   # one core; ~3 min

bfloat16 convolutions are fast where oneDNN has AMX or AVX512-BF16 (``benchmarks/dqn``
was measured on such a CPU); without them they are emulated. Prints a Markdown table and
the CPU's flags that matter.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from swarmdrl.algos.dqn import DQN
from swarmdrl.experiments.rundir import make_env
from swarmdrl.thesis.chapter5_trials import trial_config

FLAGS = ("amx_bf16", "avx512_bf16", "avx512f", "avx2")


def learner(precision: str) -> DQN:
    cfg = trial_config("thesis32", 1.0, "A", Path("/tmp"), [f'dqn.precision="{precision}"'])
    assert cfg.dqn is not None
    cfg.dqn.learning_starts = 1  # learn from the first vector step
    env = make_env(cfg, 0)
    return DQN(env, cfg.dqn, seed=0, total_agent_steps=cfg.run.total_agent_steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=3, help="timed iterations per variant")
    args = ap.parse_args()
    torch.set_num_threads(1)
    learners = {p: learner(p) for p in ("float32", "bfloat16")}
    for dqn in learners.values():
        dqn.train_iteration()  # warm-up: the replay fills, kernels are chosen
    best = dict.fromkeys(learners, float("inf"))
    for _ in range(args.iterations):  # interleaved: a slow moment hits both
        for p, dqn in learners.items():
            t = time.perf_counter()
            dqn.train_iteration()
            steps = dqn.cfg.iteration_steps
            best[p] = min(best[p], (time.perf_counter() - t) / steps)
    info = Path("/proc/cpuinfo")
    cpu = info.read_text() if info.exists() else ""
    flags = [f for f in FLAGS if f" {f} " in cpu or f" {f}\n" in cpu]
    print(f"CPU flags: {', '.join(flags) or 'none of ' + ', '.join(FLAGS)}")
    print("| precision | ms per vector step (4 envs x 36 robots, 4 updates) | vs float32 |")
    print("|---|---|---|")
    for p, s in best.items():
        print(f"| {p} | {1000 * s:.0f} | {best['float32'] / s:.2f}x |")


if __name__ == "__main__":
    main()
