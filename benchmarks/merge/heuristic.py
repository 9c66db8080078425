"""Is the exit reachable from TTC features alone? A hand-written TTC-only policy.

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/merge/heuristic.py

The 3 x 3 x 10 TTC observation holds no position, yet one rule drives to the goal: take
the lane to the right whenever it exists and is free for 10 s at the current speed,
else keep going. From main lane 1 a lane to the right only exists at the exit (changing
into the merge lane is forbidden), so AVs drift right and leave by the off-ramp.
20 episodes per row, with and without the Safety Check (3 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarmdrl.envs import make
from swarmdrl.io import write_text

HERE = Path(__file__).parent
EPISODES = 20
METRICS = ("arrivals", "collisions", "missed", "speed", "replaced")


def rule(obs: np.ndarray) -> np.ndarray:
    """Actions ``[E, N, 1]`` from TTC observations ``[E, N, 3, 3, 10]``: lane right (2)
    where that lane exists and no collision is predicted there at the current speed,
    else idle (1)."""
    right_free = obs[:, :, 1, 2].sum(-1) == 0  # current speed, right lane: no bin set
    return np.where(right_free, 2, 1)[..., None]


def run(task: str, safety: float | None) -> dict[str, float]:
    env = make("merge", num_envs=4, seed=1, task=task, obs="ttc", safety=safety)
    obs, _ = env.reset(seed=1)
    rows: list[dict[str, float]] = []
    while len(rows) < EPISODES:
        obs, _, _, _, info = env.step(rule(obs))
        if "_episode" in info:
            rows += [
                {k: float(info["episode_metrics"][k][e]) for k in METRICS}
                for e in np.flatnonzero(info["_episode"])
            ]
    return {k: float(np.mean([r[k] for r in rows[:EPISODES]])) for k in METRICS}


def main() -> None:
    lines = ["| task | Safety Check | " + " | ".join(METRICS) + " |", "|---" * 7 + "|"]
    for task in ("simple", "hard"):
        for safety in (None, 3.0):
            r = run(task, safety)
            scs = f"{safety:g} s" if safety else "no"
            lines.append(f"| {task} | {scs} | " + " | ".join(f"{r[k]:.2f}" for k in METRICS) + " |")
            print(lines[-1], flush=True)
    note = f"\nMeans over {EPISODES} episodes (4 environments, seed 1) of the rule above.\n"
    write_text(HERE / "heuristic.md", "\n".join(lines) + "\n" + note)


if __name__ == "__main__":
    main()
