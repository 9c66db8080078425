"""Costs of the chapter 5 DQN on this CPU: acting for 36 robots and one update of batch 32,
at 64 and 128 px, before and after each optimisation (no decoder when acting, channels-
last memory, more threads), and what a whole trial costs.

    taskset -c 0 python benchmarks/dqn/run.py      # one core; writes results.json/.md
    python benchmarks/dqn/run.py --threads 2       # both cores, adds 2-thread rows: results_threads2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from swarmdrl.algos.dqn import DQN, DQNConfig, vector_of
from swarmdrl.envs import make
from swarmdrl.experiments.bench import bench_env
from swarmdrl.io import write_json, write_text

HERE = Path(__file__).parent


def timed(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def measure(size: int, channels_last: bool, threads: int) -> dict:
    torch.set_num_threads(threads)
    env = make("roundtrip", num_envs=1, seed=0, image_size=size, threads=1)
    agent = DQN(env, DQNConfig(recon_lambda=0.5, channels_last=channels_last, learning_starts=10**9,
                               iteration_steps=100))  # fmt: skip
    agent.train_iteration()  # fill the replay
    batch = agent._batch(agent.obs)
    n = 20 if size <= 64 else 8

    def act_with_decoder():
        with torch.inference_mode():
            feat = agent.net.encode(batch["image"])
            agent.net.q_from_features(feat, vector_of(batch))
            agent.net.decode(feat)

    row = {"image": size, "channels_last": channels_last, "threads": threads,
           "act_ms": 1e3 * timed(lambda: agent.greedy(agent.obs), n),
           "act_with_decoder_ms": 1e3 * timed(act_with_decoder, n)}  # fmt: skip
    row["update_decoder_ms"] = 1e3 * timed(agent.update, n // 2)
    agent.cfg.recon_lambda = 1.0
    row["update_no_decoder_ms"] = 1e3 * timed(agent.update, n // 2)
    return row


def trial_minutes(row: dict, env_ms: float, steps: int, every: int, decoder: bool) -> float:
    upd = row["update_decoder_ms"] if decoder else row["update_no_decoder_ms"]
    return steps * (env_ms + row["act_ms"] + upd / every) / 60e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    rows = []
    for size in (64, 128):
        for cl in (False, True):
            for th in sorted({1, args.threads}):
                rows.append(measure(size, cl, th))
                print(rows[-1], flush=True)
    env_ms = {s: 1e3 / (bench_env("roundtrip", 1, 300, image_size=s, threads=1)["env_steps_per_s"])
              for s in (64, 128)}  # fmt: skip
    name = "results" if args.threads == 1 else f"results_threads{args.threads}"
    write_json(HERE / f"{name}.json", {"rows": rows, "env_step_ms": env_ms})
    head = (
        "| image | channels-last | threads | act, 36 robots (ms) | act with decoder (ms) | "
        "update, decoder (ms) | update, lambda = 1 (ms) | acting steps/s | learning steps/s |"
    )
    lines = [head, "|---" * 9 + "|"]
    for r in rows:
        lines.append(f"| {r['image']} | {r['channels_last']} | {r['threads']} | {r['act_ms']:.1f} | "
                     f"{r['act_with_decoder_ms']:.1f} | {r['update_decoder_ms']:.1f} | "
                     f"{r['update_no_decoder_ms']:.1f} | {1e3 / (r['act_ms'] + env_ms[r['image']]):.0f} | "
                     f"{1e3 / r['update_decoder_ms']:.1f} |")  # fmt: skip
    best = {s: min((r for r in rows if r["image"] == s and r["threads"] == 1),
                   key=lambda r: r["act_ms"]) for s in (64, 128)}  # fmt: skip
    cost = [
        "", "One trial, from these costs (env step + acting + update / k, one core):", "",
        "| schedule | env steps | image | update every | minutes |", "|---|---|---|---|---|",
        f"| thesis (100 x 3000) | 300,000 | 128 | 1 | {trial_minutes(best[128], env_ms[128], 300_000, 1, True):,.0f} |",
        f"| thesis (100 x 3000) | 300,000 | 64 | 4 | {trial_minutes(best[64], env_ms[64], 300_000, 4, True):,.0f} |",
        f"| `full` preset (20 x 1000) | 20,000 | 64 | 4 | {trial_minutes(best[64], env_ms[64], 20_000, 4, True):,.1f} |",
    ]  # fmt: skip
    text = ("Acting: greedy Q for the 36 robots of one environment (steps/s include the "
            f"env step: {env_ms[64]:.2f} ms at 64 px, {env_ms[128]:.2f} ms at 128 px). Learning: "
            "one update of batch 32 (steps/s = updates/s). torch "
            f"{torch.__version__}.\n\n" + "\n".join(lines + cost) + "\n")  # fmt: skip
    write_text(HERE / f"{name}.md", text)
    print(text)


if __name__ == "__main__":
    main()
