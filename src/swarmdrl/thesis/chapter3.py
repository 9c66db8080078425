"""Chapter 3 reproduction: four curricula on collective wall jumping, and their report.

``swarmdrl reproduce walljump [--preset quick|full] [--seeds K]`` trains PPO under no,
manual, random and STACL curricula (config ``walljump_ch3``), K seeds each, then writes
``OUT/report``: episode reward / length curves (Figs. 3.7, 3.8), the lesson distribution
over training (Fig. 3.9), the flexibility test of each method's best checkpoint on 3-7 m
walls (Fig. 3.10) and ``chapter3.md``, our numbers beside the thesis'. Runs resume:
calling the command again continues unfinished runs and reuses finished ones.
"""

from __future__ import annotations

import csv
import json
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.evaluate import evaluate_run, saved_evaluation
from swarmdrl.experiments.executors import get_executor
from swarmdrl.experiments.render import render_clip
from swarmdrl.experiments.report import find_runs, read_episodes, relative_runs, write_report
from swarmdrl.experiments.rundir import BEST, FINAL, checkpoint_path, run_dir_for
from swarmdrl.experiments.stats import bootstrap_diff_ci, permutation_p
from swarmdrl.io import atomic_write, pyplot, write_csv, write_text
from swarmdrl.thesis.base import Outcome, Request, Row, claim, compare, describe_budget, strict_best

METHODS = ("none", "manual", "random", "stacl", "stacl_share")
LABELS = {
    "none": "PPO (no curriculum)",
    "manual": "manual CL",
    "random": "random CL",
    "stacl": "STACL",
    "stacl_share": "STACL, vote shares",
}
# Thesis section 3.5 (10 trials): converged episode reward and length, lesson 4 share.
THESIS = {
    "none": {"reward": "-1", "length": "5000 (never finishes)"},
    "manual": {"reward": "~0.36", "length": "~700"},
    "random": {"reward": "~0.36 (slow, unstable)", "length": "slower, unstable"},
    "stacl": {"reward": "~0.43", "length": "~350", "target_share": "> 70%"},
    "stacl_share": {"reward": "(not in the thesis)", "length": ""},  # our variant
}
# the same as numbers (None: the thesis gives none) and when ours match them
THESIS_VALUES = {
    "none": (-1.0, 5000.0),
    "manual": (0.36, 700.0),
    "random": (0.36, None),
    "stacl": (0.43, 350.0),
}
REWARD_TOL, LENGTH_TOL = 0.25, 0.25  # fractions of the thesis' reward and length
THESIS_STEPS = 10_000_000  # agent-steps per trial (Table 3.1)
FLEX_HEIGHTS = (3.0, 4.0, 5.0, 6.0, 7.0)
SWARM_SIZES = (12, 18, 36, 48)  # besides the trained 24
FAULTS = (2, 4, 8)  # robots disabled
RAY_NOISE = (0.05, 0.10)  # std of the ray distance noise, fraction of the ray range
PRESETS: dict[str, dict[str, Any]] = {
    # the whole pipeline in a few minutes on 2 cores: short episodes, a small budget
    "quick": {
        "overrides": [
            "run.total_agent_steps=480_000",
            "env.num_envs=8",
            "env.params.max_steps=300",
            "ppo.num_steps=64",
        ],
        "seeds": 1,
        "flex_episodes": 2,
    },
    # the thesis budget: 1e7 agent-steps, 5000-step episodes (thesis: 10 seeds)
    "full": {"overrides": [], "seeds": 10, "flex_episodes": 20},
    # the thesis budget with Table 3.1's minibatch of 256 (full: 2,048, ours, for CPU time),
    # and where Table 3.1 is silent ML-Agents' PPO schedules, the trainer whose names it
    # uses (a reading, issue 28): learning rate, beta and epsilon decay linearly over the
    # budget (ML-Agents: to 1e-10, 1e-5 and 0.1; here to 0, 0 and 0.1)
    "thesis": {
        "overrides": [
            "ppo.minibatch_size=256",
            "ppo.anneal_lr=true",
            "ppo.anneal_ent=true",
            "ppo.clip_end=0.1",
        ],
        "seeds": 10,
        "flex_episodes": 20,
    },
}


def method_config(preset: str, method: str, out: Path, extra: list[str]):
    return load_config(
        "walljump_ch3",
        [
            *PRESETS[preset]["overrides"],
            f'curriculum.teacher="{method}"',
            f'run.name="ch3-{preset}-{method}"',
            f'run.out_dir="{out}"',
            *extra,
        ],
    )


def _eval_job(
    job: tuple[str, dict[str, Any], int, str, tuple[str, ...], bool],
) -> dict[str, Any] | None:
    """Evaluate a run's checkpoint (``order`` ``("best", "final")``: the best, else the
    final; ``("final",)``: the final) with ``params`` for ``episodes`` episodes, sampled
    actions (as ML-Agents runs a model) or, with ``greedy``, the most likely ones; or read
    the result an earlier call saved in the run folder (``eval_<checkpoint><tag>.json`` /
    ``.csv``: committed runs keep no checkpoints). None: neither a saved result nor a
    checkpoint."""

    run_dir, params, episodes, tag, order, greedy = job
    for ckpt in order:
        res = saved_evaluation(Path(run_dir), ckpt, tag, episodes, greedy, params)
        if res is not None:
            return {"checkpoint": ckpt, **res["metrics"]}
    ckpt = "best" if "best" in order and (Path(run_dir) / BEST).exists() else "final"
    if not (Path(run_dir) / (BEST if ckpt == "best" else FINAL)).exists():
        return None
    torch.set_num_threads(1)  # one process per core: contended threads slow torch a lot
    res = evaluate_run(
        Path(run_dir),
        episodes,
        ckpt,
        deterministic=greedy,
        num_envs=episodes,
        env_params=params,
        tag=tag,
    )
    return {"checkpoint": ckpt, **res["metrics"]}


def robustness_conditions(fault_step: int) -> list[tuple[str, dict[str, Any]]]:
    """Beyond the thesis: other swarm sizes (the arrival target stays half the swarm),
    robots disabled at the start and at ``fault_step`` (half the method's episode length
    on the target wall), and noisy rays. Each is (label, env params)."""
    return [
        *((f"{n} robots", {"num_agents": n}) for n in SWARM_SIZES),
        *((f"{k} disabled at start", {"faults": k, "fault_step": 0}) for k in FAULTS),
        *((f"{k} disabled halfway", {"faults": k, "fault_step": fault_step}) for k in FAULTS),
        *((f"ray noise {100 * x:g}%", {"ray_noise": x}) for x in RAY_NOISE),
    ]


def evaluate_methods(
    chosen: dict[str, Path],
    conditions: dict[str, list[tuple[str, dict[str, Any]]]],
    episodes: int,
    workers: int,
) -> list[dict[str, Any]]:
    """One row per (method, condition): each method's chosen run evaluated under its
    conditions (label, env params) over ``episodes`` episodes, in parallel processes."""
    keys = [(m, label, params) for m in chosen for label, params in conditions[m]]
    jobs = [
        (str(chosen[m]), params, episodes, "_" + _tag(params), ("best", "final"), False)
        for m, _, params in keys
    ]
    results = get_executor("process", workers).map(_eval_job, jobs, "evaluations")
    rows = []
    for (m, label, params), r in zip(keys, results, strict=True):
        if r is None:
            raise FileNotFoundError(
                f"{chosen[m]}: no checkpoint and no saved evaluation for {label} ({m})"
            )
        rows.append(
            {
                "method": m,
                "condition": label,
                "run": str(chosen[m]),
                "checkpoint": r["checkpoint"],
                "reward_mean": r["reward"]["mean"],
                "reward_std": r["reward"]["std"],
                "arrivals_mean": r["arrivals"]["mean"],
                "length_mean": r["length"]["mean"],
                "episodes": episodes,
                **params,
            }
        )
    return rows


def _tag(params: dict[str, Any]) -> str:
    return "_".join(f"{k}{v:g}" for k, v in sorted(params.items()))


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


def reproduce(part: str, req: Request) -> Outcome:
    """Train the methods (``part``: ``curricula``, the only one), run the flexibility and
    robustness tests of each method's best seed (``req.workers`` local processes) and
    write ``req.out/report``; ``req.report_only``: report the runs that have finished (a
    study run in parts)."""
    out, preset = req.out, req.preset
    seeds = req.seeds or PRESETS[preset]["seeds"]
    cfgs = {m: method_config(preset, m, out, list(req.extra)) for m in METHODS}
    # seed-major: a study stopped early has every method's first seeds
    req.train([(cfgs[m], s) for s in range(seeds) for m in METHODS])
    groups = {m: run_dir_for(cfgs[m]).parent for m in METHODS}
    runs = {m: find_runs(groups[m], finished=True)[:seeds] for m in METHODS}
    report = out / "report"
    write_report(
        list(groups.values()),
        report,
        metrics=("reward", "length", "arrivals"),
        finished=True,
        labels={groups[m].name: LABELS[m] for m in METHODS},
    )

    cur = cfgs["stacl"].curriculum
    target = cur.target_index
    fig_lessons(runs, len(cur.lessons), report)

    # flexibility (thesis Fig. 3.10), then robustness: each method's best seed
    episodes, workers = PRESETS[preset]["flex_episodes"], req.workers
    max_steps = cfgs["none"].env.typed.max_steps
    chosen = {m: best_run(runs[m]) for m in METHODS}
    flex_conditions = [
        (f"{h:g} m", {"wall_height": h, "max_steps": max_steps}) for h in FLEX_HEIGHTS
    ]
    flex = evaluate_methods(chosen, dict.fromkeys(METHODS, flex_conditions), episodes, workers)
    for r in flex:
        r["height"] = r["wall_height"]
    write_csv(report / "flexibility.csv", relative_runs(flex, out), list(flex[0]))
    fig_flexibility(flex, report)
    target_wall = {"wall_height": target_height(cfgs["stacl"]), "max_steps": max_steps}
    half = {
        r["method"]: max(1, round(r["length_mean"] / 2))
        for r in flex
        if r["wall_height"] == target_wall["wall_height"]
    }
    robust_conditions = {
        m: [(label, {**target_wall, **params}) for label, params in robustness_conditions(half[m])]
        for m in METHODS
    }
    robust = evaluate_methods(chosen, robust_conditions, episodes, workers)
    write_csv(report / "robustness.csv", relative_runs(robust, out), _union_fields(robust))
    fig_robustness(
        robust, flex, target_wall["wall_height"], cfgs["none"].env.typed.num_agents, report
    )
    fault_clip(flex, target_wall, report)
    needed = arrivals_needed(cfgs["stacl"])
    fin = {m: final_on_target(runs[m], target, needed) for m in METHODS}
    frozen = {
        how: frozen_solves(runs, fin, target_wall, needed, episodes, workers, how == "greedy")
        for how in ("sampled", "greedy")
    }
    md, rows = summary_markdown(runs, fin, frozen, needed, flex, robust, preset, seeds, cfgs)
    write_text(report / "chapter3.md", md)
    figures = [
        report / f for f in ("curves.png", "lessons.png", "flexibility.png", "robustness.png")
    ]
    return Outcome(
        report,
        report / "chapter3.md",
        rows,
        figures,
        describe_budget(cfgs["stacl"], seeds, f"{len(METHODS)} methods"),
        thesis_share=cfgs["stacl"].run.total_agent_steps / THESIS_STEPS,
    )


def target_height(cfg) -> float:
    """The wall height of the curriculum's target lesson, m."""
    cur = cfg.curriculum
    return cfg.env.typed_params(cur.lessons[cur.target_index]).wall_height


def arrivals_needed(cfg) -> int:
    """Robots that must cross the wall for an episode to succeed, under ``cfg``'s env."""
    return cfg.env.typed_params().arrivals_needed


def frozen_solves(
    runs: dict[str, list[Path]],
    fin: dict[str, dict[str, list[float]]],
    wall: dict[str, Any],
    needed: int,
    episodes: int,
    workers: int,
    greedy: bool = False,
) -> dict[str, list[float | None]]:
    """Per method and seed: the share of ``episodes`` episodes on the target ``wall`` in
    which the seed's final checkpoint, frozen (no more updates), got ``needed`` robots
    across, its actions sampled or (``greedy``) the most likely; None for seeds that do
    not solve the wall in training (``fin``, from :func:`final_on_target`), which are not
    evaluated, and NaN where the checkpoint is gone and no result was saved (a committed
    study run before the greedy check). A seed whose success needs the updates that go on
    during training shows up here."""
    tag = "_" + _tag(wall) + ("_greedy" if greedy else "")
    keys = [(m, i) for m in METHODS for i, x in enumerate(fin[m]["finished"]) if _solves(x)]
    jobs = [(str(runs[m][i]), wall, episodes, tag, ("final",), greedy) for m, i in keys]
    done = get_executor("process", workers).map(_eval_job, jobs, "frozen checks")
    out: dict[str, list[float | None]] = {m: [None] * len(runs[m]) for m in METHODS}
    for (m, i), res in zip(keys, done, strict=True):
        if res is None:
            out[m][i] = float("nan")
            continue
        with open(runs[m][i] / f"eval_final{tag}.csv", newline="") as f:
            arrivals = np.array([float(r["arrivals"]) for r in csv.DictReader(f)])
        out[m][i] = float((arrivals >= needed).mean())
    return out


def best_on_wall(flex: list[dict[str, Any]], height: float) -> dict[str, Any] | None:
    """The flexibility row with the highest mean reward at wall ``height`` (None: none)."""
    on_wall = [r for r in flex if r["wall_height"] == height]
    return max(on_wall, key=lambda r: r["reward_mean"]) if on_wall else None


CLIP_FAULTS = 4  # robots disabled from the start in the clip of the best controller


def fault_clip(flex: list[dict[str, Any]], wall: dict[str, Any], report: Path) -> Path | None:
    """``faults4.gif``: the best controller (highest mean reward on the target ``wall``
    in the flexibility test) on that wall with ``CLIP_FAULTS`` robots disabled from the
    start (drawn red), seen from above, a frame every 20 decisions; None (an earlier
    clip kept) where the run's checkpoint is not here (committed runs keep none). A clip
    newer than its checkpoint is kept: rebuilding a report does not render it again."""

    best = best_on_wall(flex, wall["wall_height"])
    assert best is not None  # the flexibility test covers the target wall's height
    try:
        ckpt = checkpoint_path(Path(best["run"]), best["checkpoint"])
    except FileNotFoundError:
        return None
    out = report / f"faults{CLIP_FAULTS}.gif"
    if out.exists() and out.stat().st_mtime > ckpt.stat().st_mtime:
        return out
    render_clip(
        "walljump",
        best["run"],
        out,
        steps=wall["max_steps"],
        every=20,
        view="top",
        params={**wall, "faults": CLIP_FAULTS, "fault_step": 0},
        checkpoint=best["checkpoint"],
    )
    return out


def _union_fields(rows: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r))


def fig_lessons(runs: dict[str, list[Path]], lessons: int, report: Path) -> None:
    plt = pyplot()

    methods = [m for m in METHODS if m != "none" and m in runs]
    fig, axes = plt.subplots(1, len(methods), figsize=(4.5 * len(methods), 3.2), squeeze=False)
    for ax, m in zip(axes[0], methods, strict=True):
        x, share = lesson_shares(runs[m], lessons)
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
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(7, 3.4))
    width = 0.8 / len(METHODS)
    for i, m in enumerate(METHODS):
        rs = [r for r in rows if r["method"] == m]
        x = np.arange(len(rs)) + (i - (len(METHODS) - 1) / 2) * width
        ax.bar(
            x,
            [r["reward_mean"] for r in rs],
            width,
            yerr=[r["reward_std"] for r in rs],
            label=LABELS[m],
            capsize=2,
        )
    ax.set_xticks(np.arange(len(FLEX_HEIGHTS)), [f"{h:g} m" for h in FLEX_HEIGHTS])
    ax.set_ylabel("episode reward")
    ax.set_title("Flexibility: best checkpoint on other wall heights")
    # below the axes: inside, it hides the bars of some height whatever the results
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.1))
    fig.tight_layout()
    atomic_write(
        report / "flexibility.png",
        lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"),
    )
    plt.close(fig)


def fig_robustness(
    robust: list[dict[str, Any]],
    flex: list[dict[str, Any]],
    height: float,
    robots: int,
    report: Path,
) -> None:
    plt = pyplot()

    base = {r["method"]: r for r in flex if r["wall_height"] == height}
    trained = f"{robots} robots (trained)"
    labels = [trained] + list(dict.fromkeys(r["condition"] for r in robust))
    fig, ax = plt.subplots(figsize=(12, 3.8))
    width = 0.8 / len(METHODS)
    for i, m in enumerate(METHODS):
        by_label = {trained: base[m], **{r["condition"]: r for r in robust if r["method"] == m}}
        x = np.arange(len(labels)) + (i - (len(METHODS) - 1) / 2) * width
        ax.bar(
            x,
            [by_label[k]["reward_mean"] for k in labels],
            width,
            yerr=[by_label[k]["reward_std"] for k in labels],
            label=LABELS[m],
            capsize=1.5,
        )
    ax.set_xticks(np.arange(len(labels)), [textwrap.fill(k, 11) for k in labels], fontsize=7)
    ax.set_ylabel("episode reward")
    ax.set_title(
        f"Robustness of the best checkpoint ({height:g} m wall; 'halfway': at half the method's "
        "episode length)"
    )
    ax.legend(fontsize=7, ncol=len(METHODS))
    fig.tight_layout()
    atomic_write(report / "robustness.png", lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def final_on_target(
    runs: list[Path], target: int, needed: int, frac: float = 0.1
) -> dict[str, list[float]]:
    """Per seed, over the last ``frac`` of its episodes on the target lesson: mean reward
    and length, the target lesson's share of all episodes (``share``) and of all their
    steps (``step_share``: episodes weighted by their length), and the share of those
    last episodes that met the arrival target (``needed`` robots over the wall)."""
    out: dict[str, list[float]] = {
        "reward": [],
        "length": [],
        "share": [],
        "step_share": [],
        "finished": [],
    }
    for r in runs:
        d = read_episodes(r)
        on = d["lesson"] == target
        n = max(1, int(on.sum() * frac))
        last = {k: d[k][on][-n:] for k in ("reward", "length", "arrivals")}
        for key in ("reward", "length"):
            out[key].append(float(last[key].mean()) if on.any() else np.nan)
        out["share"].append(float(on.mean()))
        out["step_share"].append(float(d["length"][on].sum() / max(d["length"].sum(), 1)))
        out["finished"].append(float((last["arrivals"] >= needed).mean()) if on.any() else 0.0)
    return out


#: A seed *solves* the target wall when at least this share of its last target-lesson
#: episodes ends with the arrival target met (not by the 5000-step timeout).
SOLVED = 0.9


def _solves(share: float | None) -> bool:
    return share is not None and share >= SOLVED


def thesis_rows(
    fin: dict[str, dict[str, list[float]]], flex_rows: list[dict[str, Any]], max_steps: int
) -> list[Row]:
    """The thesis' chapter-3 numbers and claims beside ours (final values per seed ``fin``
    from :func:`final_on_target`, the flexibility rows, the episode cap ``max_steps``).
    Not comparable: rewards and lengths where no seed of any method crossed the target
    wall, a length at our cap (unless the thesis' is that cap too), the flexibility claim
    where no method crossed any wall."""
    rows = []
    learnt = any(f > 0 for m in fin for f in fin[m]["finished"])
    nothing = None if learnt else "no seed of any method crossed the target wall"
    for m, (reward, length) in THESIS_VALUES.items():
        rows.append(
            compare(
                "§3.5, Fig. 3.7",
                f"{LABELS[m]}: final reward",
                reward,
                fin[m]["reward"],
                REWARD_TOL,
                3,
                THESIS[m]["reward"],
                nothing,
            )
        )
        if length is not None:
            capped = np.nanmean(fin[m]["length"]) >= 0.99 * max_steps and length != max_steps
            why = nothing or (f"ours at the episode cap ({max_steps} steps)" if capped else None)
            rows.append(
                compare(
                    "§3.5, Fig. 3.8",
                    f"{LABELS[m]}: episode length",
                    length,
                    fin[m]["length"],
                    LENGTH_TOL,
                    0,
                    THESIS[m]["length"],
                    why,
                )
            )
    share, steps = (float(np.mean(fin["stacl"][k])) for k in ("share", "step_share"))
    rows.append(
        claim(
            "§3.5, Fig. 3.9",
            "STACL: share of episodes on the target lesson",
            "> 70%",
            f"{100 * share:.0f}% (of steps: {100 * steps:.0f}%)",
            share > 0.7,
        )
    )
    thesis_methods = list(THESIS_VALUES)
    best = {
        h: strict_best(
            {
                r["method"]: r["reward_mean"]
                for r in flex_rows
                if r["wall_height"] == h and r["method"] in thesis_methods
            }
        )
        for h in FLEX_HEIGHTS
    }
    ours = ", ".join(f"{h:g} m: {LABELS[m] if m else 'tie'}" for h, m in best.items())
    crossed = any(r["reward_mean"] > -1 + 1e-6 for r in flex_rows)
    rows.append(
        claim(
            "Fig. 3.10",
            "flexibility: best method per wall height",
            "STACL at every height 3-7 m",
            ours,
            all(m == "stacl" for m in best.values()),
            None if crossed else "no method crossed any wall",
        )
    )
    return rows


def summary_markdown(
    runs, fin, frozen, needed, flex_rows, robust_rows, preset, seeds, cfgs
) -> tuple[str, list[Row]]:
    """``chapter3.md`` and the thesis rows of ``thesis.md`` (``fin`` from
    :func:`final_on_target`, ``frozen`` from :func:`frozen_solves`)."""
    cfg, episodes = cfgs["stacl"], flex_rows[0]["episodes"]
    counts = ", ".join(f"{LABELS[m]} {len(runs[m])}" for m in METHODS)
    lines = [
        f"# Chapter 3 reproduction ({preset} preset, {seeds} seed(s) per method)",
        "",
        f"Finished seeds: {counts}. Budget {cfg.run.total_agent_steps:,} agent-steps per "
        f"trial, {cfg.env.num_envs} environments x {cfg.env.typed.num_agents} robots, episodes "
        f"of at most {cfg.env.typed.max_steps} steps. Ours: the last 10% of each seed's "
        "episodes on the target lesson (5 m wall), mean ± std over seeds. A seed *solves* "
        f"the wall when >= {SOLVED:.0%} of those episodes end with {needed} robots across; "
        f"*frozen*, when its final checkpoint also does so in >= {SOLVED:.0%} of "
        f"{episodes} evaluation episodes without the updates that go on in training, its "
        "actions sampled as in training (ML-Agents runs a model so) or the most likely "
        "(greedy). The target lesson's share of all episodes (the thesis' measure: "
        "ML-Agents counts episodes) and of all their steps.",
        "",
        "| method | reward (ours) | reward (thesis) | length (ours) | length (thesis) | "
        "target-lesson share, episodes / steps (ours) | target share (thesis) | "
        "seeds solving | frozen, sampled | frozen, greedy |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def count(xs: list[float | None]) -> str:  # n/a: a checkpoint gone, nothing saved
        missing = any(x is not None and np.isnan(x) for x in xs)
        return "n/a" if missing else str(sum(_solves(x) for x in xs))

    def ms(v, digits=3):
        v = np.array(v, float)
        return (
            "n/a"
            if np.isnan(v).all()
            else f"{np.nanmean(v):.{digits}f} ± {np.nanstd(v):.{digits}f}"
        )

    for m in METHODS:
        f = fin[m]
        solved = sum(_solves(x) for x in f["finished"])
        lines.append(
            f"| {LABELS[m]} | {ms(f['reward'])} | {THESIS[m]['reward']} | "
            f"{ms(f['length'], 0)} | {THESIS[m]['length']} | "
            f"{100 * np.mean(f['share']):.0f}% / {100 * np.mean(f['step_share']):.0f}% | "
            f"{THESIS[m].get('target_share', '')} | {solved} / {len(f['finished'])} | "
            f"{count(frozen['sampled'][m])} | {count(frozen['greedy'][m])} |"
        )
    lines += [
        "",
        f"Frozen final checkpoints of the seeds that solve the wall in training: "
        f"share of {episodes} episodes with {needed} robots across.",
        "",
        "| method | " + " | ".join(f"seed {i}" for i in range(seeds)) + " |",
        "|---" * (seeds + 1) + "|",
    ]
    for m in METHODS:
        for how, shares in frozen.items():
            cells = [
                "" if x is None else "n/a" if np.isnan(x) else f"{100 * x:.0f}%" for x in shares[m]
            ]
            cells += [""] * (seeds - len(cells))
            lines.append(f"| {LABELS[m]}, {how} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Do the methods differ? Final target-lesson reward, difference of the seed "
        "means (row minus column method), its 95% bootstrap interval and a two-sided "
        "permutation test over seeds (no normality assumed: seeds are often bimodal).",
        "",
        "| A | B | mean(A) - mean(B) | 95% CI | p | at 5% |",
        "|---|---|---|---|---|---|",
    ]
    for i, a in enumerate(METHODS):
        for b in METHODS[i + 1 :]:
            ra, rb = fin[a]["reward"], fin[b]["reward"]
            diff = np.nanmean(ra) - np.nanmean(rb)
            lo, hi = bootstrap_diff_ci(ra, rb)
            pval = permutation_p(ra, rb)
            verdict = "differ" if pval < 0.05 else "no evidence"
            lines.append(
                f"| {LABELS[a]} | {LABELS[b]} | {diff:+.3f} | [{lo:+.3f}, {hi:+.3f}] "
                f"| {pval:.3f} | {verdict} |"
            )
    lines += [
        "",
        "Flexibility (best checkpoint of each method, reward mean ± std over "
        f"{episodes} episodes per height; thesis Fig. 3.10: STACL best "
        "with least variance at every height):",
        "",
        "| method | " + " | ".join(f"{h:g} m" for h in FLEX_HEIGHTS) + " |",
        "|---" * (len(FLEX_HEIGHTS) + 1) + "|",
    ]
    for m in METHODS:
        rs = [r for r in flex_rows if r["method"] == m]
        cells = [f"{r['reward_mean']:.3f} ± {r['reward_std']:.3f}" for r in rs]
        lines.append(f"| {LABELS[m]} | " + " | ".join(cells) + " |")
    labels = list(dict.fromkeys(r["condition"] for r in robust_rows))
    lines += [
        "",
        "Robustness, beyond the thesis (same best checkpoints, 5 m wall, reward mean "
        "/ arrivals mean over the same number of episodes; the arrival target stays half "
        "the swarm; 'halfway': at half the method's own mean episode length at 5 m; rewards are per robot that was never disabled):",
        "",
        "| method | " + " | ".join(labels) + " |",
        "|---" * (len(labels) + 1) + "|",
    ]
    for m in METHODS:
        by_label = {r["condition"]: r for r in robust_rows if r["method"] == m}
        cells = [
            f"{by_label[k]['reward_mean']:.3f} / {by_label[k]['arrivals_mean']:.1f}" for k in labels
        ]
        lines.append(f"| {LABELS[m]} | " + " | ".join(cells) + " |")
    best = best_on_wall(flex_rows, target_height(cfg))
    clip = (
        (
            f", `faults{CLIP_FAULTS}.gif` ({LABELS[best['method']]}'s best checkpoint, the "
            f"best on the 5 m wall, with {CLIP_FAULTS} robots disabled from the start, in "
            "red, from above)"
        )
        if best
        else ""
    )
    lines += [
        "",
        "Figures: `curves.png` (reward, length, arrivals: all episodes, mean ± std "
        "and each seed faintly, as Figs. 3.7-3.8), `lessons.png` (Fig. 3.9), "
        f"`flexibility.png` (Fig. 3.10), `robustness.png`{clip}.",
    ]
    return "\n".join(lines) + "\n", thesis_rows(fin, flex_rows, cfg.env.typed_params().max_steps)
