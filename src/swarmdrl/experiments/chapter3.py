"""Chapter 3 reproduction: four curricula on collective wall jumping, and their report.

``swarmdrl reproduce walljump [--preset quick|full] [--seeds K]`` trains PPO under no,
manual, random and STACL curricula (config ``walljump_ch3``), K seeds each, then writes
``OUT/report``: episode reward / length curves (Figs. 3.7, 3.8), the lesson distribution
over training (Fig. 3.9), the flexibility test of each method's best checkpoint on 3-7 m
walls (Fig. 3.10) and ``chapter3.md``, our numbers beside the thesis'. Runs resume:
calling the command again continues unfinished runs and reuses finished ones.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.executors import get_executor
from swarmdrl.experiments.report import find_runs, read_episodes, write_report
from swarmdrl.experiments.seeds import train_trials
from swarmdrl.experiments.train import BEST, FINAL, run_dir_for
from swarmdrl.io import atomic_write, write_csv, write_text

METHODS = ("none", "manual", "random", "stacl", "stacl_share")
LABELS = {"none": "PPO (no curriculum)", "manual": "manual CL", "random": "random CL",
          "stacl": "STACL", "stacl_share": "STACL, vote shares"}  # fmt: skip
# Thesis section 3.5 (10 trials): converged episode reward and length, lesson 4 share.
THESIS = {
    "none": {"reward": "-1", "length": "5000 (never finishes)"},
    "manual": {"reward": "~0.36", "length": "~700"},
    "random": {"reward": "~0.36 (slow, unstable)", "length": "slower, unstable"},
    "stacl": {"reward": "~0.43", "length": "~350", "target_share": "> 70%"},
    "stacl_share": {"reward": "(not in the thesis)", "length": ""},  # our variant
}
FLEX_HEIGHTS = (3.0, 4.0, 5.0, 6.0, 7.0)
PRESETS: dict[str, dict[str, Any]] = {
    # the whole pipeline in minutes on 2 cores: short episodes, a small budget
    "quick": {
        "overrides": [
            "run.total_agent_steps=1_200_000",
            "env.num_envs=8",
            "env.params.max_steps=1000",
            "ppo.num_steps=64",
        ],  # fmt: skip
        "seeds": 1,
        "flex_episodes": 4,
    },
    # the thesis budget: 1e7 agent-steps, 5000-step episodes (thesis: 10 seeds)
    "full": {"overrides": [], "seeds": 10, "flex_episodes": 20},
}


def method_config(preset: str, method: str, out: Path, extra: list[str]):
    return load_config(
        "walljump_ch3",
        [*PRESETS[preset]["overrides"], f'curriculum.teacher="{method}"',
         f'run.name="ch3-{preset}-{method}"', f'run.out_dir="{out}"', *extra],
    )  # fmt: skip


def _flex_job(job: tuple[str, float, int, int]) -> dict[str, Any]:
    import torch

    from swarmdrl.experiments.evaluate import evaluate_run

    torch.set_num_threads(1)  # one process per core: contended threads slow torch a lot
    run_dir, height, episodes, max_steps = job
    ckpt = "best" if (Path(run_dir) / BEST).exists() else "final"
    res = evaluate_run(Path(run_dir), episodes, ckpt, deterministic=False, num_envs=episodes,
                       env_params={"wall_height": height, "max_steps": max_steps},
                       tag=f"_wall{height:g}")  # fmt: skip
    return {"run_dir": run_dir, "height": height, "checkpoint": ckpt, **res["metrics"]}


def best_run(runs: list[Path]) -> Path:
    """The seed whose best checkpoint scored highest on the target lesson."""

    def score(r: Path) -> float:
        summary = r / "summary.json"
        if summary.exists():  # also where checkpoints were not kept (committed results)
            return float(json.loads(summary.read_text()).get("best", -np.inf))
        path = r / BEST if (r / BEST).exists() else r / FINAL
        return float(load_checkpoint(path).get("best", -np.inf))

    return max(runs, key=score)


def lesson_shares(runs: list[Path], lessons: int, points: int = 40):
    """Grid ``[points]`` of agent-steps and the share of the episodes ending in each
    interval that trained each lesson, ``[lessons, points]``, averaged over seeds."""
    data = [read_episodes(r) for r in runs]
    end = min(d["agent_step"].max() for d in data)
    grid = np.linspace(0, end, points + 1)
    shares = []
    for d in data:
        idx = np.clip(np.searchsorted(grid, d["agent_step"], side="left") - 1, 0, points - 1)
        counts = np.zeros((lessons, points))
        np.add.at(counts, (d["lesson"].astype(int), idx), 1)
        share = counts / np.maximum(counts.sum(0, keepdims=True), 1)
        for i in range(1, points):  # no episode ended in this interval: as before
            if counts[:, i].sum() == 0:
                share[:, i] = share[:, i - 1]
        shares.append(share)
    return (grid[1:] + grid[:-1]) / 2, np.mean(shares, 0)


def reproduce(
    preset: str = "quick",
    seeds: int | None = None,
    out: str | Path = "runs/chapter3",
    workers: int = 2,
    extra: list[str] | None = None,
    progress: bool = True,
) -> Path:
    """Train the four methods, run the flexibility test and write the report folder."""
    if preset not in PRESETS:
        raise ValueError(f"preset: got {preset!r}, allowed: {', '.join(PRESETS)}")
    out = Path(out)
    seeds = seeds or PRESETS[preset]["seeds"]
    cfgs = {m: method_config(preset, m, out, extra or []) for m in METHODS}
    train_trials([(cfgs[m], s) for s in range(seeds) for m in METHODS], workers, progress)
    groups = {m: run_dir_for(cfgs[m]).parent for m in METHODS}
    report = out / "report"
    write_report(list(groups.values()), report, metrics=("reward", "length", "arrivals"))

    lessons = cfgs["stacl"].curriculum.lessons
    target = cfgs["stacl"].curriculum.target % len(lessons)
    fig_lessons(groups, len(lessons), report)

    # flexibility: each method's best checkpoint on higher and lower walls
    episodes = PRESETS[preset]["flex_episodes"]
    max_steps = cfgs["none"].env.params.get("max_steps", 5000)
    chosen = {m: best_run(find_runs(groups[m])) for m in METHODS}
    flex_jobs = [(str(chosen[m]), h, episodes, max_steps) for m in METHODS for h in FLEX_HEIGHTS]
    flex = get_executor("process", workers).map(_flex_job, flex_jobs)
    rows = [{"method": m, "height": j[1], "run": j[0], "checkpoint": r["checkpoint"],
             "reward_mean": r["reward"]["mean"], "reward_std": r["reward"]["std"],
             "arrivals_mean": r["arrivals"]["mean"], "length_mean": r["length"]["mean"],
             "episodes": episodes}
            for m, j, r in zip([m for m in METHODS for _ in FLEX_HEIGHTS], flex_jobs, flex,
                               strict=True)]  # fmt: skip
    write_csv(report / "flexibility.csv", rows, list(rows[0]))
    fig_flexibility(rows, report)
    write_text(report / "chapter3.md", summary_markdown(groups, target, rows, preset, seeds, cfgs))
    return report


def fig_lessons(groups: dict[str, Path], lessons: int, report: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in METHODS if m != "none" and m in groups]
    fig, axes = plt.subplots(1, len(methods), figsize=(4.5 * len(methods), 3.2), squeeze=False)
    for ax, m in zip(axes[0], methods, strict=True):
        x, share = lesson_shares(find_runs(groups[m]), lessons)
        ax.stackplot(x, share, labels=[f"lesson {k + 1}" for k in range(lessons)], alpha=0.85)
        ax.set_title(f"{LABELS[m]}: lessons trained")
        ax.set_xlabel("agent steps")
        ax.set_ylim(0, 1)
    axes[0][0].set_ylabel("share of episodes")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    atomic_write(report / "lessons.png", lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def fig_flexibility(rows: list[dict[str, Any]], report: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.4))
    width = 0.8 / len(METHODS)
    for i, m in enumerate(METHODS):
        rs = [r for r in rows if r["method"] == m]
        x = np.arange(len(rs)) + (i - (len(METHODS) - 1) / 2) * width
        ax.bar(x, [r["reward_mean"] for r in rs], width, yerr=[r["reward_std"] for r in rs],
               label=LABELS[m], capsize=2)  # fmt: skip
    ax.set_xticks(np.arange(len(FLEX_HEIGHTS)), [f"{h:g} m" for h in FLEX_HEIGHTS])
    ax.set_ylabel("episode reward")
    ax.set_title("Flexibility: best checkpoint on other wall heights")
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_write(report / "flexibility.png", lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def _final_on_target(runs: list[Path], target: int, frac: float = 0.1) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {"reward": [], "length": [], "share": []}
    for r in runs:
        d = read_episodes(r)
        on = d["lesson"] == target
        n = max(1, int(on.sum() * frac))
        out["reward"].append(float(d["reward"][on][-n:].mean()) if on.any() else np.nan)
        out["length"].append(float(d["length"][on][-n:].mean()) if on.any() else np.nan)
        out["share"].append(float(on.mean()))
    return out


def summary_markdown(groups, target, flex_rows, preset, seeds, cfgs) -> str:
    cfg = cfgs["stacl"]
    lines = [
        f"# Chapter 3 reproduction ({preset} preset, {seeds} seed(s) per method)",
        "",
        f"Budget {cfg.run.total_agent_steps:,} agent-steps per trial, {cfg.env.num_envs} "
        f"environments x 24 robots, episodes of at most {cfg.env.params.get('max_steps', 5000)} "
        "steps. Ours: the last 10% of each seed's episodes on the target lesson (5 m wall), "
        "mean ± std over seeds.",
        "",
        "| method | reward (ours) | reward (thesis) | length (ours) | length (thesis) | "
        "target-lesson share (ours) | target share (thesis) |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        fin = _final_on_target(find_runs(groups[m]), target)

        def ms(v):
            v = np.array(v, float)
            return "n/a" if np.isnan(v).all() else f"{np.nanmean(v):.3f} ± {np.nanstd(v):.3f}"

        share = f"{100 * np.mean(fin['share']):.0f}%"
        lines.append(
            f"| {LABELS[m]} | {ms(fin['reward'])} | {THESIS[m]['reward']} | "
            f"{ms(fin['length']).replace('.000', '')} | {THESIS[m]['length']} | {share} | "
            f"{THESIS[m].get('target_share', '')} |"
        )
    lines += ["", "Flexibility (best checkpoint of each method, reward mean ± std over "
              f"{flex_rows[0]['episodes']} episodes per height; thesis Fig. 3.10: STACL best "
              "with least variance at every height):", "",
              "| method | " + " | ".join(f"{h:g} m" for h in FLEX_HEIGHTS) + " |",
              "|---" * (len(FLEX_HEIGHTS) + 1) + "|"]  # fmt: skip
    for m in METHODS:
        rs = [r for r in flex_rows if r["method"] == m]
        cells = [f"{r['reward_mean']:.3f} ± {r['reward_std']:.3f}" for r in rs]
        lines.append(f"| {LABELS[m]} | " + " | ".join(cells) + " |")
    lines += ["", "Figures: `curves.png` (reward, length, arrivals: all episodes, as Figs. "
              "3.7-3.8), `lessons.png` (Fig. 3.9), `flexibility.png` (Fig. 3.10)."]  # fmt: skip
    return "\n".join(lines) + "\n"
