"""Throughput of an environment alone: random actions, whole batched steps."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from swarmdrl.envs import make


def bench_env(
    name: str, num_envs: int, steps: int, seed: int = 0, warmup: int = 10, **params: Any
) -> dict[str, Any]:
    """Time ``steps`` batched steps of ``num_envs`` environments under random actions.

    Actions are drawn before timing (a pool of 64 batches, cycled) so only the
    environment is measured: physics, sensors, observations, rewards, auto-resets.
    ``seconds`` is wall time; ``cpu_seconds`` this process's CPU time, the fairer
    measure on a core shared with other jobs (``*_per_s`` rates are per wall second).
    """
    if steps < 1:
        raise ValueError(f"steps: got {steps}, allowed: an integer >= 1")
    env = make(name, num_envs=num_envs, seed=seed, **params)
    rng = np.random.default_rng(seed)
    pool = [env.sample_actions(rng) for _ in range(64)]
    env.reset(seed=seed)
    for i in range(warmup):
        env.step(pool[i % 64])
    active = 0
    t0, cpu0 = time.perf_counter(), time.process_time()
    for i in range(steps):
        active += int(env.active.sum())
        env.step(pool[i % 64])
    dt, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    env.close()
    return {
        "env": env.env_id,
        "num_envs": num_envs,
        "num_agents": env.num_agents,
        "steps": steps,
        "seconds": dt,
        "cpu_seconds": cpu,
        "env_steps_per_s": num_envs * steps / dt,
        "agent_steps_per_s": num_envs * env.num_agents * steps / dt,
        "active_agent_steps_per_s": active / dt,
        "params": params,
    }
