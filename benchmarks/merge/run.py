"""Throughput of merge-v0 on one core, against plain highway-env stepping of the same scene.

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/merge/run.py

For the simple (4 AVs + 6 cars) and hard (8 + 8 + an obstacle) tasks: our batched
environment under random actions (``swarmdrl bench merge``: simulation, gathering the
scene, observations, rewards, auto-resets) on each backend (``highway``: highway-env
instances one after another, 8 environments; ``fast``: our vectorised simulator, 64) with
each observation type, with and without the Safety Check; and highway-env's own ``step`` on the same scene
(:class:`MultiAgentMerge` with highway-env's multi-agent ``Kinematics`` observation of 16
vehicles, and its ``TimeToCollision`` observation, which fails with several vehicles).
Decisions are 1 s of 15 simulation frames; episodes at most 50 decisions.
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np

from swarmdrl.envs.merge.env import TASKS
from swarmdrl.envs.merge.highway import MultiAgentMerge
from swarmdrl.experiments.bench import bench_env
from swarmdrl.io import write_text

HERE = Path(__file__).parent
E, STEPS = 8, 150
BACKENDS = {"highway": 8, "fast": 64}  # environments each (the fast one gains from batching)
VARIANTS = [("kinematic", None), ("ttc", None), ("ttc", 3.0)]


def plain_highway_env(task: str, observation: str, steps: int) -> dict:
    """highway-env's own step loop: ``steps`` decisions, resets after 50 or when no AV is
    left; returns decisions/s, or the error highway-env raised."""
    t = TASKS[task]
    n = t["num_agents"]
    obs_cfg = {"type": observation}
    if observation == "Kinematics":
        obs_cfg["vehicles_count"] = 16
    config = {"controlled_vehicles": n, "ev_count": t["num_evs"],
              "obstacle_x": 380.0 if t["obstacle"] else None,
              "observation": {"type": "MultiAgentObservation", "observation_config": obs_cfg}}  # fmt: skip
    rng = np.random.default_rng(0)
    try:
        env = MultiAgentMerge(config=config)
        env.reset(seed=0)
        t0 = time.perf_counter()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(tuple(int(a) for a in rng.integers(0, 5, n)))
            if term or trunc or env.time >= 50:
                env.reset(seed=i)
        dt = time.perf_counter() - t0
    except Exception as e:  # recorded: highway-env's multi-agent TTC grid fails
        return {"error": f"{type(e).__name__}: {e}"}
    return {"env_steps_per_s": steps / dt, "agent_steps_per_s": n * steps / dt}


def main() -> None:
    rows = []
    for task in TASKS:
        for (backend, envs), (obs, safety) in itertools.product(BACKENDS.items(), VARIANTS):
            params = {"task": task, "obs": obs, "backend": backend}
            params |= {"safety": safety} if safety else {}
            r = bench_env("merge", envs, STEPS, seed=0, warmup=5, **params)
            rows.append({"backend": f"merge-v0 {backend}", "task": task, "obs": obs,
                         "safety": safety, "num_envs": envs,
                         "env_steps_per_s": r["env_steps_per_s"],
                         "agent_steps_per_s": r["agent_steps_per_s"],
                         "active_agent_steps_per_s": r["active_agent_steps_per_s"]})  # fmt: skip
            print(rows[-1], flush=True)
        for observation in ("Kinematics", "TimeToCollision"):
            r = plain_highway_env(task, observation, E * STEPS)
            rows.append({"backend": "plain highway-env", "task": task, "obs": observation,
                         "safety": None, "num_envs": 1, **r})  # fmt: skip
            print(rows[-1], flush=True)
    write_text(HERE / "results.json", json.dumps(rows, indent=1) + "\n")
    lines = ["| backend | task | observation | Safety Check | env-steps/s | agent-steps/s | "
             "ms per env-step |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        scs = f"{r['safety']:g} s" if r["safety"] else "no"
        if "error" in r:
            cells = ["fails: " + r["error"].split("\n")[0][:60], "", ""]
        else:
            cells = [f"{r['env_steps_per_s']:.1f}", f"{r['agent_steps_per_s']:.0f}",
                     f"{1000 / r['env_steps_per_s']:.1f}"]  # fmt: skip
        lines.append(f"| {r['backend']} | {r['task']} | {r['obs']} | {scs} | " + " | ".join(cells)
                     + " |")  # fmt: skip
    note = (f"\nOne core (taskset -c 1; core 0 ran another experiment), random actions, "
            f"{STEPS} decisions of each backend's environments (one environment for plain "
            "highway-env); an env-step is one decision "
            "(1 s, 15 frames) of one environment; agent-steps count every AV slot. Random "
            "actions crash AVs early, so these are upper bounds for trained policies; "
            "repeated runs on this shared machine varied by up to a third.\n")  # fmt: skip
    write_text(HERE / "results.md", "\n".join(lines) + "\n" + note)


if __name__ == "__main__":
    main()
