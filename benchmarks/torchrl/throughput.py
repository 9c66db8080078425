"""Throughput of the merge simple task (TTC observation) under random actions, one core:
our own batched loop, the native TorchRL environment, the PettingZoo adapter, and
TorchRL's ``PettingZooWrapper`` over that adapter (the route the docs sketched before
the native environment). One run each, environments only (no policy, no learning):

    taskset -c 1 python benchmarks/torchrl/throughput.py --envs 32 --steps 300

Writes ``throughput.json`` here and prints the Markdown table of ``README.md``.

Rates per wall second: ``env-steps/s`` (one environment advanced one decision step),
``agent-steps/s`` (the active agent-steps among them: the samples a trainer learns from;
departed AVs are not counted). The batched paths step ``E`` environments at once; the
PettingZoo ones hold one environment each (the adapter's form) and step ``E`` of them one
after another, as a vector environment over them would. Actions are drawn before timing.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarmdrl.envs import make_pettingzoo, make_torchrl
from swarmdrl.experiments.bench import bench_env

HERE = Path(__file__).parent
PARAMS = {"task": "simple", "obs": "ttc"}


def timed(step_fn, steps: int, warmup: int = 10) -> tuple[float, int]:
    """Seconds for ``steps`` calls of ``step_fn(i) -> active agent-steps``, and their sum."""
    for i in range(warmup):
        step_fn(i)
    active, t0 = 0, time.perf_counter()
    for i in range(warmup, warmup + steps):
        active += step_fn(i)
    return time.perf_counter() - t0, active


def bench_torchrl(num_envs: int, steps: int, seed: int = 0) -> tuple[float, int]:
    """``step_and_maybe_reset`` of the native environment, as TorchRL's collectors step."""
    env = make_torchrl("merge", num_envs=num_envs, seed=seed, **PARAMS)
    torch.manual_seed(seed)
    pool = [env.action_spec.rand() for _ in range(64)]
    td = env.reset()

    def step(i: int) -> int:
        nonlocal td
        acting = int(td["agents", "mask"].sum())
        td["agents", "action"] = pool[i % 64]["agents", "action"]
        _, td = env.step_and_maybe_reset(td)
        return acting

    return timed(step, steps)


def pettingzoo_envs(num_envs: int, seed: int) -> list[Any]:
    return [make_pettingzoo("merge", seed=seed + e, **PARAMS) for e in range(num_envs)]


def bench_pettingzoo(num_envs: int, steps: int, seed: int = 0) -> tuple[float, int]:
    """``E`` adapters stepped in turn, each reset when its episode ends."""
    envs = pettingzoo_envs(num_envs, seed)
    for env in envs:
        env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    pool = rng.integers(0, 5, (64, envs[0].max_num_agents, 1))

    def step(i: int) -> int:
        acting = 0
        for env in envs:
            acting += len(env.agents)
            env.step({a: pool[i % 64, k] for k, a in enumerate(env.agents)})
            if not env.agents:
                env.reset()
        return acting

    return timed(step, steps)


def bench_pettingzoo_wrapper(num_envs: int, steps: int, seed: int = 0) -> tuple[float, int]:
    """TorchRL's ``PettingZooWrapper`` over each adapter, stepped in turn (``use_mask``:
    AVs leave; ``done_on_any=False``: its default for parallel environments ends the
    episode when the first AV leaves)."""
    from torchrl.envs import PettingZooWrapper

    envs = [
        PettingZooWrapper(
            env, use_mask=True, categorical_actions=True, seed=seed, done_on_any=False
        )
        for env in pettingzoo_envs(num_envs, seed)
    ]
    torch.manual_seed(seed)
    pool = [envs[0].action_spec.rand() for _ in range(64)]
    tds = [env.reset() for env in envs]
    group = next(iter(envs[0].group_map))

    def step(i: int) -> int:
        acting = 0
        for k, env in enumerate(envs):
            acting += int(tds[k][group, "mask"].sum())
            tds[k][group, "action"] = pool[i % 64][group, "action"]
            _, tds[k] = env.step_and_maybe_reset(tds[k])
        return acting

    return timed(step, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, default=32, help="E, environments (chapter 4: 32)")
    ap.add_argument("--steps", type=int, default=300, help="decision steps of each path")
    args = ap.parse_args()
    torch.set_num_threads(1)
    E, steps = args.envs, args.steps
    ours = bench_env("merge", E, steps, **PARAMS)
    results = {
        "ours (batched loop)": (ours["seconds"], ours["active_agent_steps_per_s"] * ours["seconds"])
    }
    for label, fn in (
        ("TorchRL (native)", bench_torchrl),
        ("PettingZoo adapter", bench_pettingzoo),
        ("TorchRL PettingZooWrapper", bench_pettingzoo_wrapper),
    ):
        results[label] = fn(E, steps)
    rows = [
        {
            "path": label,
            "num_envs": E,
            "steps": steps,
            "seconds": dt,
            "env_steps_per_s": E * steps / dt,
            "agent_steps_per_s": active / dt,
        }
        for label, (dt, active) in results.items()
    ]
    (HERE / "throughput.json").write_text(json.dumps(rows, indent=1) + "\n")
    base = rows[0]["env_steps_per_s"]
    print("| path | env-steps/s | agent-steps/s | vs ours |")
    print("|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['path']} | {r['env_steps_per_s']:,.0f} | {r['agent_steps_per_s']:,.0f} | "
            f"{r['env_steps_per_s'] / base:.2f}x |"
        )


if __name__ == "__main__":
    main()
