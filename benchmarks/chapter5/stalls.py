"""Where a chapter-5 run's frozen Q-network stalls: the share of each greedy action, the
share of robots that have not moved 1 cm for 50 steps or more (every 100 steps), the
arrivals so far, and a top view of environment 0 at the end:

    python benchmarks/chapter5/stalls.py RUN_DIR --eps 0 0.1 --steps 1500 --png OUT_PREFIX \
        [--contact stop|slide|push]

``--contact`` tests the model under another contact model than it was trained with.

The model is the one the frozen tests take (best.pt, else final.pt), reset with the tests'
seed (10,000). One core (``torch.set_num_threads(1)``); 1500 steps of 4 environments at
32 px take ~1 min.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from swarmdrl.envs.roundtrip.env import CONTACTS
from swarmdrl.experiments.rundir import load_run_config, make_env
from swarmdrl.thesis.chapter5_trials import trained_agent

STILL = 50  # steps without moving that count a robot as stalled
MOVED = 0.01  # m a step that counts as moving


def stalls(
    run: Path, eps: float, steps: int, contact: str | None = None, seed: int = 10_000
) -> dict[str, object]:
    """Greedy action shares ``[A]`` and their names, stalled shares every 100 steps,
    arrivals ``[E]`` and the final top view of environment 0 (RGB ``[H, W, 3]``) of
    ``steps`` test steps, under ``contact`` (None: the run's)."""
    torch.manual_seed(seed)
    cfg = load_run_config(run)
    if contact is not None:
        cfg.env.params = {**cfg.env.params, "contact": contact}
    env = make_env(cfg, seed)
    agent = trained_agent(run, env)
    obs, _ = env.reset(seed=seed)
    counts = np.zeros(agent.n_actions)
    still = np.zeros((env.num_envs, env.num_agents), np.int64)
    stalled = []
    for t in range(steps):
        counts += np.bincount(agent.greedy(obs), minlength=agent.n_actions)
        before = env.pos.copy()
        obs, *_ = env.step(agent.act(obs, eps))
        moved = np.linalg.norm(env.pos - before, axis=-1) > MOVED
        still = np.where(moved, 0, still + 1)
        if t % 100 == 99:
            stalled.append(float((still >= STILL).mean()))
    return {
        "actions": counts / counts.sum(),
        "stalled": np.array(stalled),
        "arrivals": env.ep_arrivals.copy(),
        "top": env.render(0, "top"),
        "names": env.action_names[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--eps", nargs="+", type=float, default=[0.0])
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--png", type=Path, help="save the top view as PREFIX_epsE.png")
    ap.add_argument("--contact", choices=CONTACTS, help="default: the run's")
    args = ap.parse_args()
    torch.set_num_threads(1)
    for eps in args.eps:
        out = stalls(args.run, eps, args.steps, args.contact)
        pairs = zip(out["names"], out["actions"], strict=True)
        shares = ", ".join(f"{n} {s:.0%}" for n, s in pairs)
        print(f"epsilon {eps:g}: greedy actions {shares}")
        print(f"  stalled share every 100 steps: {np.round(out['stalled'], 2).tolist()}")
        print(f"  mean {out['stalled'].mean():.2f}; arrivals so far {out['arrivals'].tolist()}")
        if args.png:
            path = args.png.with_name(f"{args.png.name}_eps{eps:g}.png")
            Image.fromarray(out["top"]).save(path)
            print(f"  top view of environment 0: {path}")


if __name__ == "__main__":
    main()
