"""Throughput of merge-v0 on one core, against plain highway-env stepping of the same scene.

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/merge/run.py [--before REV]

For the simple (4 AVs + 6 cars) and hard (8 + 8 + an obstacle) tasks: our batched
environment under random actions (``swarmdrl bench merge``: simulation, gathering the
scene, observations, rewards, auto-resets) on each backend (``highway``: highway-env
instances one after another, 8 environments; ``fast``: our vectorised simulator, 64) with
each observation type, with and without the Safety Check; and highway-env's own ``step``
on the same scene (:class:`MultiAgentMerge` with highway-env's multi-agent ``Kinematics``
observation of 16 vehicles, and its ``TimeToCollision`` observation, which fails with
several vehicles). Decisions are 1 s of 15 simulation frames; episodes at most 50
decisions. Then PPO training (``merge_ch4``: 32 environments, TTC + Safety Check 3 s, one
torch thread) on both backends: a few iterations after a warm-up one.

``--before REV`` also times the fast backend's TTC rows with the TTC module
(``src/swarmdrl/envs/merge/ttc.py``, before it ``src/swarmdrl/safety.py``) as it was at
git revision ``REV`` (a speed-up's "before", measured in the same run).
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import time
import types
from pathlib import Path
from unittest import mock

import numpy as np
import torch

from swarmdrl.algos.ppo import PPO
from swarmdrl.envs.merge import env as merge_env
from swarmdrl.envs.merge.env import TASKS
from swarmdrl.envs.merge.highway import MultiAgentMerge
from swarmdrl.experiments.bench import bench_env
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.rundir import make_env
from swarmdrl.io import write_text

HERE = Path(__file__).parent
E, STEPS = 8, 150
BACKENDS = {"highway": 8, "fast": 64}  # environments each (the fast one gains from batching)
VARIANTS = [("kinematic", None), ("ttc", None), ("ttc", 3.0)]
TRAIN_ITERATIONS = {"highway": 3, "fast": 15}  # timed PPO iterations (8 steps x 32 envs)


def safety_at(rev: str) -> types.ModuleType:
    """The TTC module as it was at git revision ``rev`` (a module of its own)."""
    for path in ("src/swarmdrl/envs/merge/ttc.py", "src/swarmdrl/safety.py"):  # moved
        shown = subprocess.run(
            ["git", "show", f"{rev}:{path}"], cwd=HERE, capture_output=True, text=True
        )
        if shown.returncode == 0:
            src = shown.stdout
            break
    else:
        raise SystemExit(f"--before {rev}: no TTC module at that revision")
    module = types.ModuleType(f"safety_{rev}")
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(src, f"{rev}:safety.py", "exec"), module.__dict__)
    return module


def training(task: str, backend: str, iterations: int) -> dict:
    """PPO on ``merge_ch4`` with TTC + Safety Check: agent-steps (samples) and
    env-steps per second over ``iterations`` iterations after a warm-up one."""
    cfg = load_config(
        "merge_ch4",
        [
            f'env.params.task="{task}"',
            f'env.params.backend="{backend}"',
            'env.params.obs="ttc"',
            "env.params.safety=3.0",
        ],
    )
    torch.set_num_threads(1)
    env = make_env(cfg, 0)
    ppo = PPO(env, cfg.ppo, seed=0, total_agent_steps=cfg.run.total_agent_steps)
    ppo.train_iteration()  # compilation, allocations
    steps, t0, cpu0 = ppo.agent_steps, time.perf_counter(), time.process_time()
    for _ in range(iterations):
        ppo.train_iteration()
    dt, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    env.close()
    env_steps = iterations * cfg.ppo.num_steps * cfg.env.num_envs
    return {
        "agent_steps_per_s": (ppo.agent_steps - steps) / dt,
        "agent_steps_per_cpu_s": (ppo.agent_steps - steps) / cpu,
        "env_steps_per_cpu_s": env_steps / cpu,
    }


def plain_highway_env(task: str, observation: str, steps: int) -> dict:
    """highway-env's own step loop: ``steps`` decisions, resets after 50 or when no AV is
    left; returns decisions/s, or the error highway-env raised."""
    t = TASKS[task]
    n = t["num_agents"]
    obs_cfg = {"type": observation}
    if observation == "Kinematics":
        obs_cfg["vehicles_count"] = 16
    config = {
        "controlled_vehicles": n,
        "ev_count": t["num_evs"],
        "obstacle_x": 380.0 if t["obstacle"] else None,
        "observation": {"type": "MultiAgentObservation", "observation_config": obs_cfg},
    }
    rng = np.random.default_rng(0)
    try:
        env = MultiAgentMerge(config=config)
        env.reset(seed=0)
        t0, cpu0 = time.perf_counter(), time.process_time()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(tuple(int(a) for a in rng.integers(0, 5, n)))
            if term or trunc or env.time >= 50:
                env.reset(seed=i)
        dt, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    except Exception as e:  # recorded: highway-env's multi-agent TTC grid fails
        return {"error": f"{type(e).__name__}: {e}"}
    return {
        "env_steps_per_s": steps / dt,
        "env_steps_per_cpu_s": steps / cpu,
        "agent_steps_per_cpu_s": n * steps / cpu,
    }


def env_row(label: str, task: str, obs: str, safety: float | None, backend: str) -> dict:
    envs = BACKENDS[backend]
    params = {"task": task, "obs": obs, "backend": backend}
    params |= {"safety": safety} if safety else {}
    r = bench_env("merge", envs, STEPS, seed=0, warmup=5, **params)
    steps = envs * STEPS
    row = {
        "backend": label,
        "task": task,
        "obs": obs,
        "safety": safety,
        "num_envs": envs,
        "env_steps_per_s": r["env_steps_per_s"],
        "env_steps_per_cpu_s": steps / r["cpu_seconds"],
        "agent_steps_per_cpu_s": r["num_agents"] * steps / r["cpu_seconds"],
        "active_agent_steps_per_s": r["active_agent_steps_per_s"],
    }
    print(row, flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", metavar="REV", help="also time safety.py of revision REV")
    args = parser.parse_args()
    rows, train_rows = [], []
    for task in TASKS:
        for backend, (obs, safety) in itertools.product(BACKENDS, VARIANTS):
            rows.append(env_row(f"merge-v0 {backend}", task, obs, safety, backend))
        if args.before:
            old = safety_at(args.before)
            with mock.patch.multiple(
                merge_env, option_ttc=old.option_ttc, safety_check=old.safety_check
            ):
                for obs, safety in VARIANTS[1:]:
                    label = f"merge-v0 fast, safety.py of {args.before}"
                    rows.append(env_row(label, task, obs, safety, "fast"))
        for observation in ("Kinematics", "TimeToCollision"):
            r = plain_highway_env(task, observation, E * STEPS)
            rows.append(
                {
                    "backend": "plain highway-env",
                    "task": task,
                    "obs": observation,
                    "safety": None,
                    "num_envs": 1,
                    **r,
                }
            )
            print(rows[-1], flush=True)
        for backend, iterations in TRAIN_ITERATIONS.items():
            train_rows.append(
                {
                    "backend": f"merge-v0 {backend}",
                    "task": task,
                    **training(task, backend, iterations),
                }
            )
            print(train_rows[-1], flush=True)
    write_text(
        HERE / "results.json", json.dumps({"env": rows, "training": train_rows}, indent=1) + "\n"
    )
    write_report(rows, train_rows)


def write_report(rows: list[dict], train_rows: list[dict]) -> None:
    """``results.md`` from the rows ``main`` measured (as in ``results.json``)."""
    lines = [
        "| backend | task | observation | Safety Check | environments | env-steps/s | "
        "env-steps per CPU-s | agent-steps per CPU-s | CPU ms per env-step |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        scs = f"{r['safety']:g} s" if r["safety"] else "no"
        if "error" in r:
            cells = ["fails: " + r["error"].split("\n")[0][:60], "", "", ""]
        else:
            cells = [
                f"{r['env_steps_per_s']:.1f}",
                f"{r['env_steps_per_cpu_s']:.1f}",
                f"{r['agent_steps_per_cpu_s']:.0f}",
                f"{1000 / r['env_steps_per_cpu_s']:.2f}",
            ]
        lines.append(
            f"| {r['backend']} | {r['task']} | {r['obs']} | {scs} | {r['num_envs']} | "
            + " | ".join(cells)
            + " |"
        )
    rate = {
        (r["backend"], r["task"]): r["env_steps_per_cpu_s"]
        for r in rows
        if r["obs"] == "ttc" and r["safety"]
    }
    fast = rate["merge-v0 fast", "hard"]
    before = [
        f", and {fast / r:.1f}x what it ran with {b.split(', ')[1]}"
        for (b, t), r in rate.items()
        if t == "hard" and "safety.py of" in b
    ]
    note = (
        f"\nOne core (taskset -c 1; core 0 ran another experiment, and core 1 was shared "
        "with other jobs: wall-time rates are lower than the CPU-time ones, which count "
        f"this process's CPU seconds only), random actions, {STEPS} decisions of each "
        "backend's environments (one environment for plain highway-env); an env-step "
        "is one decision (1 s, 15 frames) of one environment; agent-steps count every "
        "AV slot. Random actions crash AVs early, so these are upper bounds for trained "
        "policies. Absolute rates moved by 2-3x between runs with the machine's load: "
        "compare rows of one run. Hard task, TTC + Safety Check: the fast backend runs "
        f"{fast / rate['merge-v0 highway', 'hard']:.0f}x the highway backend's env-steps "
        f"per CPU-second{''.join(before)}.\n"
    )
    lines += [
        note,
        "PPO training (`merge_ch4`: 32 environments, TTC + Safety Check 3 s, one "
        "torch thread; agent-steps are the samples, AVs still driving), after one "
        "warm-up iteration:",
        "",
        "| backend | task | timed iterations | agent-steps/s | agent-steps per CPU-s | "
        "env-steps per CPU-s |",
        "|---|---|---|---|---|---|",
    ]
    for r in train_rows:
        iterations = TRAIN_ITERATIONS[r["backend"].split()[-1]]
        lines.append(
            f"| {r['backend']} | {r['task']} | {iterations} | "
            f"{r['agent_steps_per_s']:.0f} | {r['agent_steps_per_cpu_s']:.0f} | "
            f"{r['env_steps_per_cpu_s']:.1f} |"
        )
    write_text(HERE / "results.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
