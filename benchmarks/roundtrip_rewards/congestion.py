"""How many arrivals does the round trip allow? The privileged waypoint follower, with and
without lanes, and the reactive policy (compass + IR, one avoidance side), for several
swarm sizes and contact models (``contact``: robots that stop at a contact, slide along
it or push each other): arrivals per 3000-step episode, in total and per robot. Their
motion ignores the camera, so the image is 16 px (cheap) and the numbers hold for every
image size and reward setting.

    taskset -c 0 python benchmarks/roundtrip_rewards/congestion.py   # writes congestion.md
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from swarmdrl.envs import make
from swarmdrl.envs.core import finished_episodes
from swarmdrl.envs.roundtrip.env import CONTACTS
from swarmdrl.envs.roundtrip.scripted import POLICIES
from swarmdrl.io import write_text

NAMES = ("waypoint (privileged)", "waypoint, keep right (privileged)", "reactive, turn right")


def arrivals(
    num_agents: int, name: str, steps: int, episodes: int, contact: str
) -> dict[str, float]:
    """Mean arrivals and contact onsets of ``episodes`` episodes (one environment each)."""
    env = make(
        "roundtrip",
        num_envs=episodes,
        seed=0,
        image_size=16,
        max_steps=steps,
        num_agents=num_agents,
        contact=contact,
        threads=1,
    )
    obs, _ = env.reset(seed=0)
    policy = POLICIES[name](env)
    rows = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
        rows += [m for _, m in finished_episodes(info)]
    env.close()
    return {k: float(np.mean([r[k] for r in rows])) for k in ("arrivals", "collisions")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 12, 36])
    ap.add_argument("--contacts", nargs="+", choices=CONTACTS, default=list(CONTACTS))
    args = ap.parse_args()
    lines = [
        f"Scripted policies on roundtrip-v0, {args.steps}-step episodes, mean of "
        f"{args.episodes} (thesis, 36 robots: max 74-81 arrivals for the DQN). The "
        "waypoint followers read true positions (keep right: each direction 2.5 m to its "
        "right of the gaps' centres); the reactive policy only its own compass, "
        "destination and IR.",
        "",
        "| robots | policy | contact | arrivals per episode | per robot | contact onsets |",
        "|---|---|---|---|---|---|",
    ]
    t0 = time.perf_counter()
    for n in args.sizes:
        for name in NAMES:
            for contact in args.contacts:
                r = arrivals(n, name, args.steps, args.episodes, contact)
                lines.append(
                    f"| {n} | {name} | {contact} | {r['arrivals']:.1f} | "
                    f"{r['arrivals'] / n:.2f} | {r['collisions']:.0f} |"
                )
                print(f"{time.perf_counter() - t0:6.0f}s", lines[-1], flush=True)
    write_text(Path(__file__).parent / "congestion.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
