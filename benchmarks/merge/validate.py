"""Outcome-level validation of the fast merge backend against highway-env (issue 11, part 2).

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/merge/validate.py [--episodes 200]

For each task and fixed policy (always idle; uniform random; the TTC rule of
``heuristic.py``: the lane to the right whenever it exists and is free for 10 s at the
current speed, else idle), both backends run the same seeds (so the same first scenes)
without the Safety Check, ``--envs`` environments of ``--episodes / --envs`` episodes each
(each environment's first episodes: no bias towards short episodes). Per episode:
arrivals, collisions, missed exits (AVs per episode) and the mean AV speed (m/s). Writes
``validation.md`` (and ``validation.json``) next to this file: each backend's mean with
its 95% confidence interval (normal, 1.96 standard errors), the 95% bootstrap interval of
the difference (fast - highway), and "agree" where that interval holds 0.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from heuristic import rule  # benchmarks/merge/heuristic.py, beside this script

from swarmdrl.envs import make
from swarmdrl.experiments.stats import bootstrap_diff_ci
from swarmdrl.io import write_text

HERE = Path(__file__).parent
METRICS = ("arrivals", "collisions", "missed", "speed")
POLICIES = ("idle", "random", "heuristic")
IDLE = 1


def act(policy: str, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Actions ``[E, N, 1]`` of a fixed policy from TTC observations ``[E, N, 3, 3, 10]``."""
    if policy == "idle":
        return np.full((*obs.shape[:2], 1), IDLE)
    if policy == "random":
        return rng.integers(0, 5, (*obs.shape[:2], 1))
    return rule(obs)


def episodes(task: str, policy: str, backend: str, envs: int, per_env: int) -> dict:
    """The first ``per_env`` episodes of each of ``envs`` environments: metrics
    ``{name: [envs * per_env]}``, and the wall time, s."""
    env = make("merge", num_envs=envs, seed=0, task=task, obs="ttc", backend=backend)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    rows: list[list[dict[str, float]]] = [[] for _ in range(envs)]
    t0 = time.perf_counter()
    while min(len(r) for r in rows) < per_env:
        obs, _, _, _, info = env.step(act(policy, obs, rng))
        for e in np.flatnonzero(info.get("_episode", [])):
            if len(rows[e]) < per_env:
                rows[e].append({k: float(info["episode_metrics"][k][e]) for k in METRICS})
    env.close()
    flat = [row for r in rows for row in r]
    return {
        "metrics": {k: [row[k] for row in flat] for k in METRICS},
        "seconds": time.perf_counter() - t0,
    }


def mean_ci(x: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its normal 95% confidence interval."""
    a = np.asarray(x, float)
    return float(a.mean()), float(1.96 * a.std(ddof=1) / np.sqrt(len(a)))


def write_report(results: list[dict], out: Path) -> None:
    """``out`` (markdown) from the runs of :func:`main` (as in its json)."""
    lines = [
        "| task | policy | metric | highway | fast | fast - highway (95% bootstrap) | "
        "verdict | identical episodes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        h_all, f_all = r["highway"]["metrics"], r["fast"]["metrics"]
        # same seeds, so episode i of environment e starts alike on both backends
        same = np.all([np.isclose(h_all[k], f_all[k], rtol=0, atol=1e-6) for k in METRICS], 0)
        for k in METRICS:
            h, f = h_all[k], f_all[k]
            lo, hi = bootstrap_diff_ci(f, h)
            cells = [f"{m:.2f} ± {c:.2f}" for m, c in (mean_ci(h), mean_ci(f))]
            verdict = "agree" if lo <= 0 <= hi else "differ"
            lines.append(
                f"| {r['task']} | {r['policy']} | {k} | {cells[0]} | {cells[1]} | "
                f"{np.mean(f) - np.mean(h):+.2f} [{lo:+.2f}, {hi:+.2f}] | {verdict} | "
                f"{same.sum()} / {len(same)} |"
            )
    n = len(results[0]["fast"]["metrics"][METRICS[0]])
    wall = {b: sum(r[b]["seconds"] for r in results) for b in ("highway", "fast")}
    note = (
        f"\n{n} episodes per task, policy and backend (each environment's first "
        "episodes, seed 0, TTC observation, no Safety Check); means ± the half-width of "
        "their 95% confidence interval (1.96 standard errors); verdict: agree where the "
        "95% bootstrap interval of the difference of means holds 0; identical episodes: "
        "episode i of environment e has the same four metrics on both backends (the "
        "same seeds give the same first scenes). Arrivals, collisions and missed exits "
        "are AVs per episode, speed the mean AV speed while driving (m/s). Wall time "
        f"(one core, shared): highway {wall['highway'] / 60:.1f} min, fast "
        f"{wall['fast'] / 60:.1f} min.\n"
    )
    write_text(out, "\n".join(lines) + "\n" + note)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=200, help="per task, policy, backend")
    parser.add_argument("--envs", type=int, default=8, help="environments per run")
    parser.add_argument("--tasks", nargs="+", default=["simple", "hard"])
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--out", type=Path, default=HERE / "validation.md")
    args = parser.parse_args()
    per_env = -(-args.episodes // args.envs)
    results = []
    for task in args.tasks:
        for policy in args.policies:
            runs = {b: episodes(task, policy, b, args.envs, per_env) for b in ("highway", "fast")}
            results.append({"task": task, "policy": policy, **runs})
            print(task, policy, {b: f"{r['seconds']:.0f} s" for b, r in runs.items()}, flush=True)
    write_text(args.out.with_suffix(".json"), json.dumps(results) + "\n")
    write_report(results, args.out)


if __name__ == "__main__":
    main()
