"""What does speed cost on our road? Fixed scripted policies on ``merge-v0`` (simple task,
TTC observations, fast backend, 64 episodes each), with and without the Safety Check, in
our traffic and in the ``traffic30`` probe's (every vehicle starting at 29-31.5 m/s, the
environmental vehicles keeping it):

    taskset -c 0 python benchmarks/merge/speed/scripted.py   # writes scripted.md beside it

Policies: one action always (idle, slower, faster, lane right), or lane right half of the
decisions at random and the other action the rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmdrl.envs import make
from swarmdrl.envs.core import finished_episodes
from swarmdrl.io import write_text

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
TRAFFIC = {
    "ours": {},
    "traffic30": {"initial_speeds": [29.0, 31.5], "ev_target_speeds": [29.0, 31.5]},
}
POLICIES = {
    "idle": (IDLE, IDLE),
    "slower": (SLOWER, SLOWER),
    "faster": (FASTER, FASTER),
    "lane right": (RIGHT, RIGHT),
    "lane right / slower": (RIGHT, SLOWER),
    "lane right / idle": (RIGHT, IDLE),
    "lane right / faster": (RIGHT, FASTER),
}
METRICS = ("arrivals", "collisions", "missed", "speed", "reward")


def run(actions: tuple[int, int], episodes: int = 64, **params) -> dict[str, float]:
    env = make("merge", num_envs=episodes, seed=0, obs="ttc", **params)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = (env.num_envs, env.num_agents, 1)
    done: list[dict] = []
    while len(done) < episodes:
        _, _, _, _, info = env.step(np.where(rng.random(shape) < 0.5, *actions))
        done += [m for _, m in finished_episodes(info)]
    return {k: float(np.mean([e[k] for e in done])) for k in METRICS}


def main() -> None:
    lines = [
        "| traffic | policy | Safety Check | " + " | ".join(METRICS) + " |",
        "|---|---|---|" + "---|" * len(METRICS),
    ]
    for traffic, params in TRAFFIC.items():
        for name, actions in POLICIES.items():
            for safety in (None, 3.0):
                r = run(actions, safety=safety, **params)
                lines.append(
                    f"| {traffic} | {name} | {'3 s' if safety else 'off'} | "
                    + " | ".join(f"{r[k]:.2f}" for k in METRICS)
                    + " |"
                )
                print(lines[-1], flush=True)
    write_text(Path(__file__).parent / "scripted.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
