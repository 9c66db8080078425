"""What does the round-trip reward pay for? Scripted policies, no learning.

    taskset -c 0 python benchmarks/roundtrip_rewards/run.py [--episodes 2] [--out DIR]
        [--modes thesis shaped] [--policies NAME ...]   # rows of the others are kept

Every policy of ``swarmdrl.envs.roundtrip.scripted`` (only the waypoint follower reads
true positions) runs on ``roundtrip-v0`` with 36 robots for each reward mode (``thesis``,
``shaped``), setting (A, B, C), image size (64, 128 px) and episode length (1000, 3000
steps). Per policy: the return per robot split into r_d / r_l / r_f / r_p, arrivals of the
swarm per episode, collisions (contact onsets) and the thesis' collision count (robot-
steps with an IR distance below 0.5 m). Writes ``results.csv`` and ``results.md``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from swarmdrl.envs import make
from swarmdrl.envs.core import finished_episodes
from swarmdrl.envs.roundtrip.scripted import POLICIES

MODES = ("thesis", "shaped")
COLUMNS = (
    "reward",
    "return_d",
    "return_l",
    "return_f",
    "return_p",
    "arrivals",
    "collisions",
    "near_steps",
)


def run_policy(name: str, mode: str, setting: str, size: int, steps: int, episodes: int):
    """Mean episode metrics of ``episodes`` episodes (one environment each, seeds 0..)."""
    env = make(
        "roundtrip",
        num_envs=episodes,
        seed=0,
        image_size=size,
        max_steps=steps,
        reward=setting,
        reward_mode=mode,
        threads=1,
    )
    obs, _ = env.reset(seed=0)
    policy = POLICIES[name](env)
    rows = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs))
        rows += [m for _, m in finished_episodes(info)]
    env.close()
    return {k: float(np.mean([r[k] for r in rows])) for k in COLUMNS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent))
    ap.add_argument(
        "--modes",
        nargs="+",
        default=list(MODES),
        choices=MODES,
        help="reward modes to run; the other modes' rows of an existing results.csv are kept",
    )
    ap.add_argument(
        "--policies",
        nargs="+",
        default=list(POLICIES),
        choices=list(POLICIES),
        help="policies to run; the other policies' rows are kept",
    )
    args = ap.parse_args()
    out = Path(args.out)
    old = out / "results.csv"
    results = []
    if old.exists():
        results = [
            r
            for r in csv.DictReader(old.open())
            if r["mode"] not in args.modes or r["policy"] not in args.policies
        ]
        for r in results:  # back to numbers
            r.update(
                {k: float(r[k]) for k in COLUMNS}, image=int(r["image"]), steps=int(r["steps"])
            )
    t0 = time.perf_counter()
    for mode in args.modes:
        for setting in ("A", "B", "C"):
            for size in (64, 128):
                for steps in (1000, 3000):
                    for name in args.policies:
                        r = run_policy(name, mode, setting, size, steps, args.episodes)
                        results.append(
                            {
                                "mode": mode,
                                "setting": setting,
                                "image": size,
                                "steps": steps,
                                "policy": name,
                                **r,
                            }
                        )
                        print(
                            f"{time.perf_counter() - t0:7.0f}s {mode} {setting} {size}px "
                            f"{steps} {name}: {r['reward']:.1f} ({r['arrivals']:.0f} "
                            "arrivals)",
                            flush=True,
                        )
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(results[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(results)
    order = {m: i for i, m in enumerate(MODES)}
    results.sort(
        key=lambda r: (
            order[r["mode"]],
            r["setting"],
            r["image"],
            r["steps"],
            list(POLICIES).index(r["policy"]),
        )
    )
    lines = [
        f"Scripted policies on roundtrip-v0 (36 robots, mean of {args.episodes} episodes, "
        "one environment each): return per robot and its terms, swarm arrivals, contact "
        "onsets ('collisions') and robot-steps with an IR distance below 0.5 m ('near', "
        "the thesis' collisions). The best return of each block is in bold."
    ]
    for mode in MODES:
        for setting in ("A", "B", "C"):
            for size in (64, 128):
                for steps in (1000, 3000):
                    block = [
                        r
                        for r in results
                        if (r["mode"], r["setting"], r["image"], r["steps"])
                        == (mode, setting, size, steps)
                    ]
                    best = max(r["reward"] for r in block)
                    lines += [
                        "",
                        f"**{mode}, setting {setting}, {size} px, {steps} steps**",
                        "",
                        "| policy | return | r_d | r_l | r_f | r_p | arrivals | "
                        "collisions | near |",
                        "|---|---|---|---|---|---|---|---|---|",
                    ]
                    for r in block:
                        ret = f"{r['reward']:.1f}"
                        ret = f"**{ret}**" if r["reward"] == best else ret
                        lines.append(
                            f"| {r['policy']} | {ret} | {r['return_d']:.1f} | "
                            f"{r['return_l']:.1f} | {r['return_f']:.1f} | {r['return_p']:.1f} | "
                            f"{r['arrivals']:.0f} | {r['collisions']:.0f} | {r['near_steps']:.0f} |"
                        )
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'results.csv'} and results.md in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
