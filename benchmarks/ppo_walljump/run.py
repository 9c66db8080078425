"""Where a chapter-3 PPO iteration spends its time, against the limits of one core.

    taskset -c 0 python benchmarks/ppo_walljump/run.py [--iterations 4] [--out DIR]

One iteration of ``walljump_ch3`` (STACL, 16 environments x 24 robots x 54 steps =
20,736 agent-steps, 3 epochs of minibatch 2048, 2 x 256 actor and critic) split into:
the environment's steps, acting (the policy's forward pass and sampling), GAE, and the
update (forward, backward, clipping, Adam). Beside it: the network's FLOPs per sample,
the single-core float32 matrix-multiply rate measured on the same shapes (the limit of
the update), the environment alone, the thesis' minibatch 256, and bfloat16 autocast
(which changes the numerics: not used by the trainer). Writes ``results.json`` and
``results.md`` next to this file.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from swarmdrl.algos.ppo import PPO
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.rundir import make_env


def network_flops(obs_dim: int, hidden: list[int], outputs: int) -> dict[str, float]:
    """Multiply-add FLOPs (2 per MAC) per sample of actor + critic: forward, and an
    update (forward + backward: ~3x the forward; no input gradient at the first layer)."""
    sizes = [obs_dim, *hidden]
    trunk = sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True))
    macs = 2 * trunk + hidden[-1] * outputs + hidden[-1]  # actor + critic trunks, heads
    first = 2 * obs_dim * hidden[0]  # its input gradient is not computed
    return {"forward": 2.0 * macs, "update": 2.0 * (3 * macs - first)}


def gemm_rate(m: int, k: int, n: int, dtype: torch.dtype, reps: int = 200) -> float:
    """FLOP/s of an [m, k] x [k, n] matrix multiply on this core."""
    a, w = torch.randn(m, k, dtype=dtype), torch.randn(k, n, dtype=dtype)
    for _ in range(10):
        a @ w
    t = time.perf_counter()
    for _ in range(reps):
        a @ w
    return 2.0 * m * k * n * reps / (time.perf_counter() - t)


def profile_iterations(overrides: list[str], iterations: int, autocast: bool = False):
    """Seconds per iteration in each phase (after one warm-up iteration)."""
    cfg = load_config("walljump_ch3", overrides)
    env = make_env(cfg, 0)
    ppo = PPO(env, cfg.ppo, seed=0, total_agent_steps=cfg.run.total_agent_steps)
    clock = {"env": 0.0}
    step = env.step

    def timed_step(actions):
        t = time.perf_counter()
        out = step(actions)
        clock["env"] += time.perf_counter() - t
        return out

    env.step = timed_step
    advantages = ppo._advantages

    def timed_gae():
        t = time.perf_counter()
        out = advantages()
        clock["gae"] = clock.get("gae", 0.0) + time.perf_counter() - t
        return out

    ppo._advantages = timed_gae
    if autocast:  # the update's forward (and so its backward) in bfloat16
        forward = ppo.policy.forward

        def bf16_forward(obs):
            with torch.autocast("cpu", dtype=torch.bfloat16):
                logits, value = forward(obs)
            return logits.float(), value.float()

        ppo.policy.forward = bf16_forward
    rows = []
    for i in range(iterations + 1):
        clock.update(env=0.0, gae=0.0)
        t0 = time.perf_counter()
        ppo.collect()
        t1 = time.perf_counter()
        stats = ppo.learn()
        t2 = time.perf_counter()
        if i:  # the first iteration warms caches and allocators
            rows.append(
                {
                    "env": clock["env"],
                    "acting": t1 - t0 - clock["env"],
                    "gae": clock["gae"],
                    "update": t2 - t1 - clock["gae"],
                    "total": t2 - t0,
                    "samples": stats["samples"],
                }
            )
    env.close()
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--out", default=str(Path(__file__).parent))
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config("walljump_ch3")
    obs_dim = 44
    outputs = 3 + 3 + 3 + 2 + len(cfg.curriculum.lessons)  # action branches + STACL vote
    flops = network_flops(obs_dim, cfg.ppo.hidden, outputs)
    mb = cfg.ppo.minibatch_size
    peak32 = gemm_rate(mb, 256, 256, torch.float32)
    peak16 = gemm_rate(mb, 256, 256, torch.bfloat16)
    results = {
        "machine": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "flops_per_sample": flops,
        "gemm_flops_per_s": {"float32": peak32, "bfloat16": peak16},
        "runs": {},
    }
    for name, overrides, autocast in (
        ("walljump_ch3 (minibatch 2048)", [], False),
        ("thesis minibatch 256", ["ppo.minibatch_size=256"], False),
        ("minibatch 2048, bfloat16 autocast", [], True),
    ):
        r = profile_iterations(overrides, args.iterations, autocast)
        epochs = cfg.ppo.epochs
        r["update_flops_per_s"] = flops["update"] * r["samples"] * epochs / r["update"]
        r["agent_steps_per_s"] = r["samples"] / r["total"]
        r["trial_minutes"] = cfg.run.total_agent_steps / r["agent_steps_per_s"] / 60
        results["runs"][name] = r
        print(name, json.dumps(r))
    base = results["runs"]["walljump_ch3 (minibatch 2048)"]
    floor = (
        base["env"]
        + base["acting"]
        + base["gae"]
        + (flops["update"] * base["samples"] * cfg.ppo.epochs / peak32)
    )
    results["floor_s_per_iteration_float32"] = floor
    out = Path(args.out)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = [
        f"One walljump_ch3 PPO iteration ({base['samples']:.0f} agent-steps), one core, "
        f"torch {torch.__version__}; seconds per iteration, mean of {args.iterations}.",
        "",
        "| run | env | acting | GAE | update | total | agent-steps/s | trial (1e7), min | "
        "update GFLOP/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results["runs"].items():
        lines.append(
            f"| {name} | {r['env']:.3f} | {r['acting']:.3f} | {r['gae']:.3f} | "
            f"{r['update']:.3f} | {r['total']:.3f} | {r['agent_steps_per_s']:,.0f} | "
            f"{r['trial_minutes']:.1f} | {r['update_flops_per_s'] / 1e9:.0f} |"
        )
    lines += [
        "",
        f"Network: {flops['forward'] / 1e3:.0f} kFLOP per sample forward, "
        f"{flops['update'] / 1e3:.0f} kFLOP per sample and epoch in the update. "
        f"Matrix multiply [{mb}, 256] x [256, 256] on this core: "
        f"{peak32 / 1e9:.0f} GFLOP/s float32, {peak16 / 1e9:.0f} GFLOP/s bfloat16.",
        f"Float32 floor of an iteration (env + acting + GAE as measured, the update at the "
        f"multiply rate): {floor:.3f} s, i.e. at most {base['total'] / floor:.2f}x faster "
        "than now without changing the numerics.",
    ]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
