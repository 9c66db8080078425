"""Our PPO against Stable-Baselines3's PPO on Gymnasium CartPole-v1.

Same budget (1e5 samples) and hyper-parameters (SB3's defaults with 8 envs, n_steps 128,
batch 256, 4 epochs: separate 64x64 tanh actor and critic, lr 3e-4, clip 0.2, GAE 0.95,
gamma 0.99, no entropy bonus, grad-norm 0.5), K seeds each, one torch thread. Run it
pinned to one core:

    taskset -c 0 python benchmarks/ppo_reference/run.py --seeds 5

Ours runs twice: on Gymnasium's vectorised CartPole (``gym.make_vec``'s default for this
environment, what ``make("gym:CartPole-v1")`` gives) and on a ``SyncVectorEnv`` of single
CartPole environments (the same per-environment stepping as SB3's ``DummyVecEnv``), so
the table separates the trainer's speed from the environment's.

Return = mean over 20 evaluation episodes of the final policy (greedy actions, fresh
seeds, the same evaluation loop for both libraries). Samples/s = training samples over
the wall time of training alone (no imports, set-up or evaluation).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from swarmdrl.algos.ppo import PPO, PPOConfig
from swarmdrl.envs import make
from swarmdrl.io import write_csv, write_text

HERE = Path(__file__).parent
BUDGET = 100_000
N_ENVS = 8


def evaluate(act, seed: int, episodes: int = 20) -> float:
    """Mean return of ``act(obs) -> action`` over ``episodes`` CartPole-v1 episodes."""
    env = gym.make("CartPole-v1")
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += r
            done = term or trunc
        returns.append(total)
    return float(np.mean(returns))


def run_sb3(seed: int) -> dict:
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env("CartPole-v1", n_envs=N_ENVS, seed=seed)
    model = SB3PPO(
        "MlpPolicy", env, n_steps=128, batch_size=256, n_epochs=4, seed=seed, device="cpu"
    )
    t0 = time.perf_counter()
    model.learn(BUDGET)
    dt = time.perf_counter() - t0
    ret = evaluate(lambda o: int(model.predict(o, deterministic=True)[0]), 10_000 + seed * 100)
    train_ret = float(np.mean([e["r"] for e in model.ep_info_buffer]))
    return {
        "samples": model.num_timesteps,
        "seconds": dt,
        "eval_return": ret,
        "train_return_last100": train_ret,
    }


def run_ours(seed: int, vectorization: str) -> dict:
    env = make("gym:CartPole-v1", num_envs=N_ENVS, seed=seed, vectorization=vectorization)
    ppo = PPO(env, PPOConfig(num_steps=128, minibatch_size=256, epochs=4), seed=seed)
    episodes = []
    t0 = time.perf_counter()
    while ppo.agent_steps < BUDGET:
        episodes += ppo.collect()
        ppo.learn()
    dt = time.perf_counter() - t0

    def act(obs):
        return int(ppo.policy.act(torch.as_tensor(obs[None], dtype=torch.float32), True)[0, 0])

    ret = evaluate(act, 10_000 + seed * 100)
    train_ret = float(np.mean([e["reward"] for e in episodes[-100:]]))
    return {
        "samples": ppo.agent_steps,
        "seconds": dt,
        "eval_return": ret,
        "train_return_last100": train_ret,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(1)
    runs = []
    for seed in range(args.seeds):  # interleaved, so machine noise hits all alike
        for name, fn in (
            ("sb3", lambda s: run_sb3(s)),
            ("swarmdrl (vector env)", lambda s: run_ours(s, "vector")),
            ("swarmdrl (sync env)", lambda s: run_ours(s, "sync")),
        ):
            r = {"impl": name, "seed": seed, **fn(seed)}
            r["samples_per_s"] = r["samples"] / r["seconds"]
            runs.append(r)
            print(
                f"{name:>22} seed {seed}: return {r['eval_return']:6.1f}  "
                f"{r['samples_per_s']:8.0f} samples/s",
                flush=True,
            )
    fields = [
        "impl",
        "seed",
        "samples",
        "seconds",
        "samples_per_s",
        "eval_return",
        "train_return_last100",
    ]
    write_csv(HERE / "results.csv", runs, fields)
    sb3_sps = np.mean([r["samples_per_s"] for r in runs if r["impl"] == "sb3"])
    lines = [
        "| implementation | seeds | eval return (mean ± std) | train return, last 100 | samples/s (mean ± std) | speed vs SB3 |",
        "|---|---|---|---|---|---|",
    ]
    for impl in dict.fromkeys(r["impl"] for r in runs):
        rs = [r for r in runs if r["impl"] == impl]
        ret = np.array([r["eval_return"] for r in rs])
        tr = np.array([r["train_return_last100"] for r in rs])
        sps = np.array([r["samples_per_s"] for r in rs])
        lines.append(
            f"| {impl} | {len(rs)} | {ret.mean():.1f} ± {ret.std():.1f} | {tr.mean():.1f} ± {tr.std():.1f} "
            f"| {sps.mean():,.0f} ± {sps.std():,.0f} | {sps.mean() / sb3_sps:.2f}x |"
        )
    table = "\n".join(lines) + "\n"
    write_text(HERE / "results.md", table)
    print(table)


if __name__ == "__main__":
    main()
