"""What an environment step of chapter-5 learning costs on this CPU (64 px and 128 px):
the whole loop (env step, epsilon-greedy acting for 36 robots, replay, one update of
batch 32 every 4 env steps with the deconvnet decoder, lambda = 0.5), before and after
each optimisation, measured in the same run; and what a whole trial costs.

    taskset -c 0 python benchmarks/dqn/run.py          # one core; writes results.json/.md
    python benchmarks/dqn/run.py --report-only         # results.md again from results.json
    git worktree add /tmp/dqn-before b8a7eaa           # the code before issue 12's part 3
    taskset -c 0 python benchmarks/dqn/run.py --baseline-src /tmp/dqn-before/src

``--baseline-src``: the ``before`` variant is also run on that source tree (in a child
process, interleaved with the others), as the row ``before (REV code)``: the code as it
was before the speed-ups, beside today's code under the same configuration.

Variants (the algorithm stays the thesis': shared Q, replay, target net, epsilon by
episode, one update of batch 32 per 4 env steps = 144 transitions):

* ``before``: as ``roundtrip_dqn`` runs today (float32, channels-last, one environment);
* ``bf16``: the forward passes in bfloat16 autocast (``dqn.precision``; weights, Adam and
  the losses stay float32): this CPU has AMX, which oneDNN uses for bfloat16 convolutions;
* ``4 envs``: four environments per learner (144 robots act in one forward pass), one
  update per vector step (``train_every = 1``): the same updates per env step;
* ``4 envs + bf16``: both.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

from swarmdrl.algos.dqn import DQN, DQNConfig
from swarmdrl.envs import make
from swarmdrl.io import write_json, write_text

HERE = Path(__file__).parent
VARIANTS = {
    "before": {"envs": 1, "precision": "float32"},
    "bf16": {"envs": 1, "precision": "bfloat16"},
    "4 envs": {"envs": 4, "precision": "float32"},
    "4 envs + bf16": {"envs": 4, "precision": "bfloat16"},
}
EVERY = 4  # env steps per update, as the presets (the thesis: 1)


def learner(size: int, envs: int, precision: str, steps: int) -> DQN:
    env = make("roundtrip", num_envs=envs, seed=0, image_size=size, threads=1)
    # precision only when asked: a baseline tree from before the option has no such key
    extra = {} if precision == "float32" else {"precision": precision}
    cfg = DQNConfig(
        recon_lambda=0.5,
        channels_last=True,
        learning_starts=32,
        train_every=max(EVERY // envs, 1),
        iteration_steps=steps,
        **extra,
    )
    return DQN(env, cfg)


def ms_per_env_step(size: int, envs: int, precision: str, iterations: int) -> dict:
    steps = 48 // envs  # 48 env steps (12 updates) per timed iteration
    agent = learner(size, envs, precision, steps)
    agent.train_iteration()  # warm up: replay, oneDNN kernels
    agent.train_iteration()
    t0 = time.perf_counter()
    for _ in range(iterations):
        agent.train_iteration()
    per_step = (time.perf_counter() - t0) / (iterations * steps * envs)
    # the parts: acting (one forward pass for every robot) and one update
    obs = agent.obs
    t0 = time.perf_counter()
    for _ in range(10):
        agent.greedy(obs)
    act = (time.perf_counter() - t0) / 10 / envs
    t0 = time.perf_counter()
    for _ in range(6):
        agent.gradient_step()
    update = (time.perf_counter() - t0) / 6
    return {
        "image": size,
        "envs": envs,
        "precision": precision,
        "ms_per_env_step": 1e3 * per_step,
        "act_ms_per_env": 1e3 * act,
        "update_ms": 1e3 * update,
    }


def on_tree(src: str, size: int, iterations: int) -> dict:
    """The ``before`` variant measured with the swarmdrl found in ``src`` (a child process)."""
    env = {**os.environ, "PYTHONPATH": src}
    cmd = [sys.executable, __file__, "--child", str(size), "--iterations", str(iterations)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def markdown(rows: list[dict]) -> str:
    lines = [
        "| image | variant | ms per env step | speed-up | acting ms per env (36 robots) "
        "| one update (ms) |",
        "|---|---|---|---|---|---|",
    ]

    def baseline(size: int) -> dict:  # the old tree's row where there is one
        at = [r for r in rows if r["image"] == size and r["variant"].startswith("before")]
        return min(at, key=lambda r: r["variant"] == "before")

    for r in rows:
        base = baseline(r["image"])
        lines.append(
            f"| {r['image']} | {r['variant']} | {r['ms_per_env_step']:.1f} | "
            f"{base['ms_per_env_step'] / r['ms_per_env_step']:.2f}x | "
            f"{r['act_ms_per_env']:.1f} | {r['update_ms']:.1f} |"
        )

    def minutes(r: dict, steps: int, every: int) -> float:
        # the measured loop has an update every EVERY steps; rescale the update share
        rest = r["ms_per_env_step"] - r["update_ms"] / EVERY
        return steps * (rest + r["update_ms"] / every) / 60e3

    cost = [
        "",
        "One trial (300,000 env steps = 100 episodes of 3000) from these costs, one core:",
        "",
        "| image | update every | before (min) | fastest variant | its minutes |",
        "|---|---|---|---|---|",
    ]
    for size, every in ((128, 1), (64, 4), (64, 1)):
        at = [r for r in rows if r["image"] == size]
        if not at:
            continue
        base = baseline(size)
        fast = min(at, key=lambda r: r["ms_per_env_step"])
        cost.append(
            f"| {size} | {every} | {minutes(base, 300_000, every):,.0f} | "
            f"{fast['variant']} | {minutes(fast, 300_000, every):,.0f} |"
        )
    return (
        f"One core (pinned with `taskset`, nothing else on it), torch {torch.__version__}, "
        f"the whole learning loop with an update of batch 32 every {EVERY} env steps "
        "(lambda 0.5, decoder on); an env step is one environment's step (36 robots); "
        "each variant's fastest of the interleaved repeats; speed-up against the "
        "old code's `before` where it was measured.\n\n" + "\n".join(lines + cost) + "\n"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=2, help="interleaved; the fastest counts")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128], help="image sizes, px")
    ap.add_argument("--report-only", action="store_true", help="results.md from results.json")
    ap.add_argument("--baseline-src", help="also run `before` on this source tree")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)  # on_tree's child: image size
    args = ap.parse_args()
    if args.child:
        torch.set_num_threads(1)
        print(json.dumps(ms_per_env_step(args.child, 1, "float32", args.iterations)))
        return
    variants = dict(VARIANTS)
    if args.baseline_src:
        tree = Path(args.baseline_src).resolve()
        git = ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"]
        rev = subprocess.run(git, capture_output=True, text=True).stdout.strip() or tree.name
        variants = {f"before ({rev} code)": None, **variants}
    if args.report_only:
        rows = json.loads((HERE / "results.json").read_text())["rows"]
    else:
        torch.set_num_threads(1)
        rows = []
        for size in args.sizes:
            best: dict[str, dict] = {}
            for _ in range(args.repeats):  # interleaved: a noisy neighbour hits every variant
                for name, v in variants.items():
                    if v is None:
                        r = on_tree(str(tree), size, args.iterations)
                    else:
                        r = ms_per_env_step(size, v["envs"], v["precision"], args.iterations)
                    print(name, r, flush=True)
                    if name not in best or r["ms_per_env_step"] < best[name]["ms_per_env_step"]:
                        best[name] = {"variant": name, **r}
            rows += best.values()
        write_json(
            HERE / "results.json", {"rows": rows, "torch": torch.__version__, "update_every": EVERY}
        )
    text = markdown(rows)
    write_text(HERE / "results.md", text)
    print(text)


if __name__ == "__main__":
    main()
