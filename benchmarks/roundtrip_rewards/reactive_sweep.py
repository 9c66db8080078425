"""How ``scripted.Reactive``'s rule was chosen: the memoryless compass + IR policy with one
avoidance side, over which IR rays count as "something there", how close (m), the turn
and the heading tolerance (rad): arrivals per 3000-step episode, 36 robots, 2 episodes
(one environment each), 32 px (the policy ignores the camera).

    taskset -c 0 python benchmarks/roundtrip_rewards/reactive_sweep.py   # writes reactive_sweep.md

Rays: 0 ahead, 1 / 2 at 45 / 90 degrees left, 7 / 6 at 45 / 90 degrees right.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from swarmdrl.envs import make
from swarmdrl.envs.core import finished_episodes
from swarmdrl.envs.roundtrip.scripted import RIGHT, _heading, _steer, _wrap
from swarmdrl.io import write_text

SLOW_RIGHT = 5
# (rays, clear m, turn, tolerance rad); the first row is scripted.Reactive("right")
VARIANTS = [
    ([0, 1, 2], 0.7, RIGHT, 0.15),
    ([0, 1, 2], 0.8, RIGHT, 0.15),
    ([0, 1, 2], 1.0, RIGHT, 0.15),
    ([0, 1, 2], 0.8, RIGHT, 0.3),
    ([0, 1, 2, 3], 0.8, RIGHT, 0.15),
    ([0, 1], 0.8, RIGHT, 0.15),
    ([0, 1, 2, 7], 0.8, RIGHT, 0.15),
    ([0, 1, 2, 6, 7], 0.8, RIGHT, 0.15),
    ([0, 1, 7], 0.8, RIGHT, 0.15),
    ([0, 1, 7], 1.0, RIGHT, 0.3),
    ([0, 1, 2, 6, 7], 1.0, RIGHT, 0.3),
    ([0, 1, 2, 6, 7], 1.0, SLOW_RIGHT, 0.3),
    (list(range(8)), 1.0, RIGHT, 0.3),
]


def arrivals(rays: list[int], clear: float, turn: int, tol: float, steps: int = 3000) -> list[int]:
    env = make("roundtrip", num_envs=2, seed=0, image_size=32, max_steps=steps, threads=1)
    obs, _ = env.reset(seed=0)
    out = []
    for _ in range(steps):
        goal = np.where(obs["destination"][..., 1] > 0.5, 0.0, np.pi)
        act = _steer(_wrap(goal - _heading(obs)), tol)
        act = np.where(obs["ir"][..., rays].min(-1) < clear, turn, act)
        obs, _, _, _, info = env.step(act[..., None])
        out += [int(m["arrivals"]) for _, m in finished_episodes(info)]
    return out


def main() -> None:
    lines = [
        "| rays | clear, m | turn | tolerance, rad | arrivals per episode | mean |",
        "|---|---|---|---|---|---|",
    ]
    t0 = time.perf_counter()
    for rays, clear, turn, tol in VARIANTS:
        a = arrivals(rays, clear, turn, tol)
        name = "right" if turn == RIGHT else "slow right"
        lines.append(f"| {rays} | {clear:g} | {name} | {tol:g} | {a} | {np.mean(a):.1f} |")
        print(f"{time.perf_counter() - t0:5.0f}s", lines[-1], flush=True)
    write_text(Path(__file__).parent / "reactive_sweep.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
