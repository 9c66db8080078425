"""BenchMARL's MAPPO and IPPO against our PPO on the merge simple task (thesis chapter 4:
TTC observation, without and with the Safety Check at 3 s), the thesis' budget of 3e5
agent-steps, K seeds each, evaluated alike. One core:

    taskset -c 1 python benchmarks/torchrl/compare.py --seeds 3

Writes ``compare.csv`` (one row per run) and ``compare.md`` (mean ± std over seeds) to
``--results`` (default: here); run folders go to ``--out``. Runs resume: calling it again
reuses finished runs of ours (BenchMARL's are trained again).

* **Ours:** ``swarmdrl reproduce merge``'s chapter-4 configs (``merge_ch4``, fast backend,
  32 environments) for TTC, TTC + Safety Check (learning from the executed actions,
  thesis Algorithm 4) and TTC + Safety Check learning from its proposals
  (``ppo.learn_from="proposed"``: what BenchMARL does, as it stores the actions its
  policy chose).
* **BenchMARL** on :class:`~swarmdrl.envs.benchmarl.SwarmTask` with the same environment
  parameters. ``--hyper ours`` (default): our Table 4.1 hyper-parameters mapped onto
  BenchMARL's (256 frames = 8 steps x 32 environments per batch, 4 epochs of minibatches
  of 16 frames = 64 agent-slots, Adam 5e-4, clip 0.2, entropy 0.01, GAE 0.95, value
  coefficient 0.5, gradient norm 0.5, separate 2 x 256 tanh actor and critic);
  ``--hyper benchmarl``: BenchMARL's own defaults (6,000 frames per batch, 45 minibatches
  of 400, Adam 5e-5, GAE 0.9), the budget alone set.
* **Budget:** active agent-steps (our PPO's count: AVs that have left are not samples).
  BenchMARL counts frames (an environment step: all N agent-slots); its runs stop after
  the first batch that brings its active agent-steps (``mask``) to the budget.
* **Evaluation:** the chapter-4 way, :func:`swarmdrl.experiments.evaluate.evaluate` of
  the final policy, greedy, ``--episodes`` episodes on environments seeded ``seed +
  10000`` (the same scenes for every method): arrivals, collisions (AVs per episode),
  speed (m/s), missed exits, replaced actions. Wall time: training alone.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import MlpConfig
from torchrl.envs import Compose
from torchrl.envs.utils import ExplorationType, set_exploration_type

from swarmdrl.envs.benchmarl import SwarmTask
from swarmdrl.envs.torchrl import TorchRLEnv
from swarmdrl.experiments.evaluate import evaluate, evaluate_run
from swarmdrl.experiments.rundir import make_env, with_seed
from swarmdrl.experiments.train import train
from swarmdrl.io import write_csv, write_text
from swarmdrl.thesis.chapter4 import LABELS, TASK_STEPS, method_config

HERE = Path(__file__).parent
METRICS = ("arrivals", "collisions", "speed", "missed", "replaced")
OURS = ("ttc", "ttc_scs", "ttc_scs_proposed")  # chapter-4 methods
SETTINGS = {"ttc": "MERGE_SIMPLE", "ttc_scs": "MERGE_SIMPLE_SAFETY"}  # -> BenchMARL task
ALGORITHMS = ("mappo", "ippo")
EVAL_SEED = 10_000  # evaluate_run's default offset: unseen episodes


def ours_config(method: str, seed: int, budget: int, out: Path):
    return with_seed(
        method_config("simple", "full", method, out / "ours", [f"run.total_agent_steps={budget}"]),
        seed,
    )


def run_ours(method: str, seed: int, budget: int, out: Path, episodes: int) -> dict[str, Any]:
    summary = train(ours_config(method, seed, budget, out), resume=True, progress=False)
    res = evaluate_run(
        Path(summary["run_dir"]), episodes, "final", num_envs=min(episodes, 10), reuse=True
    )
    return {
        "agent_steps": summary["agent_steps"],
        "frames": "",
        "wall_s": summary["wall_time_s"],
        **{k: res["metrics"][k]["mean"] for k in METRICS},
    }


def benchmarl_configs(hyper: str, budget: int, folder: Path):
    """BenchMARL's experiment, algorithm and model configs (see the module docstring)."""
    exp = ExperimentConfig.get_from_yaml()
    algos = {"mappo": MappoConfig.get_from_yaml(), "ippo": IppoConfig.get_from_yaml()}
    model = MlpConfig.get_from_yaml()  # 2 x 256 tanh: ours too
    if hyper == "ours":
        exp.on_policy_collected_frames_per_batch, exp.on_policy_n_envs_per_worker = 256, 32
        exp.on_policy_minibatch_size, exp.on_policy_n_minibatch_iters = 16, 4  # epochs
        exp.lr, exp.adam_eps, exp.clip_grad_norm, exp.clip_grad_val = 5e-4, 1e-5, True, 0.5
        for algo in algos.values():
            algo.clip_epsilon, algo.entropy_coef, algo.lmbda, algo.critic_coef = (
                0.2,
                0.01,
                0.95,
                0.5,
            )
    exp.gamma = 0.99
    # an upper bound: a run stops once its active agent-steps reach the budget
    exp.max_n_frames = budget
    exp.evaluation, exp.render, exp.loggers, exp.create_json = False, False, [], False
    exp.checkpoint_interval, exp.checkpoint_at_end = 0, False
    exp.save_folder = str(folder)
    return exp, algos, model


class BudgetReached(Exception):
    """Raised by :class:`Budget` after the batch that spent the budget trained."""


class Budget(Callback):
    """Counts the active agent-steps (``mask``) collected; stops the run at ``budget``."""

    def __init__(self, budget: int):
        super().__init__()
        self.budget, self.agent_steps = budget, 0

    def on_batch_collected(self, batch) -> None:
        self.agent_steps += int(batch.get(("agents", "mask")).sum())

    def on_train_end(self, training_td, group: str) -> None:
        if self.agent_steps >= self.budget:
            raise BudgetReached


def run_benchmarl(
    algorithm: str, setting: str, seed: int, budget: int, out: Path, episodes: int, hyper: str
) -> dict[str, Any]:
    cfg = ours_config(setting, seed, budget, out)  # the same environment as ours
    task = SwarmTask[SETTINGS[setting]].get_task({"params": dict(cfg.env.params)})
    folder = out / "benchmarl" / f"{algorithm}-{setting}-{hyper}" / f"seed_{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    exp_cfg, algos, model = benchmarl_configs(hyper, budget, folder)
    budget_cb = Budget(budget)
    exp = Experiment(
        task=task,
        algorithm_config=algos[algorithm],
        model_config=model,
        critic_model_config=model,
        seed=seed,
        config=exp_cfg,
        callbacks=[budget_cb],
    )
    t0 = time.perf_counter()
    with contextlib.suppress(BudgetReached):  # the usual end of a run
        exp.run()
    wall = time.perf_counter() - t0
    # the chapter-4 evaluation: our loop on the run's environment, BenchMARL's policy
    cfg.env.num_envs = min(episodes, 10)
    env = make_env(cfg, cfg.run.seed + EVAL_SEED)
    trl = TorchRLEnv(env, discrete_actions=True)
    act = trl.protocol_policy(exp.policy, Compose(*task.get_env_transforms(trl)))
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rows = evaluate(act, env, episodes, cfg.run.seed + EVAL_SEED)
    env.close()
    return {
        "agent_steps": budget_cb.agent_steps,
        "frames": exp.total_frames,
        "wall_s": wall,
        **{k: float(np.mean([r[k] for r in rows])) for k in METRICS},
    }


def table(rows: list[dict[str, Any]], budget: int, episodes: int, hyper: str) -> str:
    seeds = sorted({int(r["seed"]) for r in rows})
    lines = [
        f"Merge simple task, {budget:,} active agent-steps per run, seeds {seeds}, "
        f"{episodes} greedy evaluation episodes per run (seeds + {EVAL_SEED}); mean ± "
        f"std over seeds. BenchMARL hyper-parameters: {hyper}.",
        "",
        "| method | arrivals | collisions | speed m/s | missed | replaced | agent-steps | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method in dict.fromkeys(r["method"] for r in rows):
        runs = [r for r in rows if r["method"] == method]
        cells = [
            f"{np.mean([r[k] for r in runs]):.2f} ± {np.std([r[k] for r in runs]):.2f}"
            for k in METRICS
        ]
        steps = np.mean([r["agent_steps"] for r in runs])
        wall = np.mean([r["wall_s"] for r in runs])
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {steps:,.0f} | {wall:,.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="run seeds FIRST .. FIRST+SEEDS-1; compare.csv keeps the other seeds' rows "
        "(a study in parts)",
    )
    ap.add_argument(
        "--budget",
        type=int,
        default=TASK_STEPS["simple"],
        help="active agent-steps per run (thesis: 3e5)",
    )
    ap.add_argument("--episodes", type=int, default=50, help="evaluation episodes per run")
    ap.add_argument("--hyper", choices=("ours", "benchmarl"), default="ours")
    ap.add_argument("--out", type=Path, default=Path("runs/torchrl-compare"))
    ap.add_argument("--results", type=Path, default=HERE)
    ap.add_argument(
        "--table-only",
        action="store_true",
        help="train nothing: write compare.md from the rows of compare.csv",
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = args.out.resolve()
    csv_path = args.results / "compare.csv"
    mine = range(args.first_seed, args.first_seed + args.seeds)
    kept = [] if not csv_path.exists() else list(csv.DictReader(csv_path.open()))
    rows: list[dict[str, Any]] = [
        {k: v if k == "method" or v == "" else float(v) for k, v in r.items()}
        for r in kept
        if args.table_only or int(float(r["seed"])) not in mine
    ]

    def add(method: str, seed: int, row: dict[str, Any]) -> None:
        rows.append({"method": method, "seed": seed, **row})
        print(rows[-1], flush=True)
        args.results.mkdir(parents=True, exist_ok=True)
        write_csv(csv_path, rows, list(rows[0]))  # after every run: a part survives a stop

    for seed in [] if args.table_only else mine:
        for method in OURS:
            add(
                f"ours: PPO, {LABELS[method]}",
                seed,
                run_ours(method, seed, args.budget, out, args.episodes),
            )
        for setting in SETTINGS:
            for algo in ALGORITHMS:
                row = run_benchmarl(
                    algo, setting, seed, args.budget, out, args.episodes, args.hyper
                )
                add(f"BenchMARL {algo.upper()}, {LABELS[setting]}", seed, row)
    md = table(rows, args.budget, args.episodes, args.hyper)
    write_text(args.results / "compare.md", md)
    print(md)


if __name__ == "__main__":
    main()
