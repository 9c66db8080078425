"""Throughput of walljump-v0 on one core, against raw MuJoCo stepping of the same scene.

    taskset -c 0 python benchmarks/walljump/run.py

For E = 1, 16, 64 environments of 24 robots: the whole environment step under random
actions (controls, jumps, 5 physics steps, arrivals, 9 rays per robot, observations,
rewards, auto-resets), the batch's physics alone (``Batch.step(nstep=5)``), the rays
alone (both timed inside the whole step), and a plain Python loop of ``mujoco.mj_step``
over E ``MjData`` of the same scene (5 per decision).
"""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path

import mujoco
import numpy as np

from swarmdrl.envs import make
from swarmdrl.experiments.bench import bench_env
from swarmdrl.io import write_text

HERE = Path(__file__).parent
STEPS = {1: 2000, 16: 600, 64: 200}


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def timed_call_time(fn, steps: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - t0) / steps


class TimedBatch:
    """Forwards to a ``mujoco.batch.Batch``, timing its ``step`` and ``ray`` calls."""

    def __init__(self, batch):
        self.batch, self.seconds = batch, {"step": 0.0, "ray": 0.0}

    def __getattr__(self, name):
        fn = getattr(self.batch, name)
        if name not in self.seconds:
            return fn

        def timed_call(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            self.seconds[name] += time.perf_counter() - t0
            return out

        return timed_call


def main() -> None:
    # memory first, before the allocator holds freed blocks of earlier runs
    rng = np.random.default_rng(0)
    before = rss_mb()
    one = make("walljump", num_envs=1, seed=0)
    one.step(one.sample_actions(rng))
    mid = rss_mb()
    many = make("walljump", num_envs=64, seed=0)
    many.step(many.sample_actions(rng))
    after = rss_mb()
    per_env = (after - mid) / 64
    del one, many
    rows = []
    for E, steps in STEPS.items():
        whole = bench_env("walljump", E, steps, seed=0, warmup=20, wall_height=5.0)
        env = make("walljump", num_envs=E, seed=0, wall_height=5.0)
        N = env.num_agents
        env.batch = timed = TimedBatch(env.batch)
        rng = np.random.default_rng(0)
        for _ in range(steps):
            env.step(env.sample_actions(rng))
        physics, rays = timed.seconds["step"] / steps, timed.seconds["ray"] / steps
        datas = [timed.batch.get_data(e) for e in range(E)]
        model = env.model

        def raw(datas=datas, model=model):
            for d in datas:
                for _ in range(5):
                    mujoco.mj_step(model, d)

        raw_t = timed_call_time(raw, max(10, steps // 4))
        row = {
            "num_envs": E,
            "num_agents": N,
            "agent_steps_per_s": whole["agent_steps_per_s"],
            "ms_per_env_step": 1e3 / whole["env_steps_per_s"] * E,
            "physics_ms": physics * 1e3,
            "rays_ms": rays * 1e3,
            "raw_mj_step_agent_steps_per_s": E * N / raw_t,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
        env.close()
    lines = [
        "| E | agent-steps/s (whole step) | ms per batched step | of which physics | of which rays | raw mj_step loop, agent-steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_envs']} | {r['agent_steps_per_s']:,.0f} | {r['ms_per_env_step']:.2f} "
            f"| {r['physics_ms']:.2f} | {r['rays_ms']:.2f} "
            f"| {r['raw_mj_step_agent_steps_per_s']:,.0f} |"
        )
    lines.append("")
    lines.append(
        f"Memory: {per_env:.2f} MB per environment (resident memory of 64 environments minus "
        f"one, over 64; the first with the model: {mid - before:.1f} MB). 24 robots, 5 m wall, "
        "one core, random actions."
    )
    table = "\n".join(lines) + "\n"
    write_text(HERE / "results.md", table)
    write_text(HERE / "results.json", json.dumps(rows, indent=2) + "\n")
    print(table)


if __name__ == "__main__":
    main()
