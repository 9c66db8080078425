"""Why STACL does not prefer the target lesson: its votes, its lesson choices and r_s, read
from a chapter-3 study's committed per-trial files only (no training):

    python benchmarks/chapter3/diagnosis/stacl_votes.py results/chapter3-thesis \
        --write benchmarks/chapter3/diagnosis/stacl_votes.md

``DIR`` is a study folder or any folder of STACL run groups (``*stacl*/seed_K``, e.g. the
probes' runs). Per STACL seed (counts, the thesis' Eq. 3.2, and vote shares, ours): the swarm's share of
votes for the target lesson (``vote_target``) over each tenth of the budget, the target
lesson's share of episodes over the same tenths, how often an environment's next lesson
is the one it just played (the lock-in), the next lesson's chance of being the target
after episodes that voted for it more (> 0.3) and less (< 0.2) than a quarter, the mean
``|r_s|``, and for a seed that solves, how many of its environments were, when the budget
ran out, in an episode already longer than any of its last 5 m crossings (episodes that
never end in training are in no ``episodes.csv`` row; ``seed_table.py``'s dagger).
Prints a Markdown table per run group (``--write``: also to a file).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarmdrl.experiments.config import ExperimentConfig
from swarmdrl.experiments.report import read_episodes, run_order
from swarmdrl.experiments.rundir import load_run_config, run_finished
from swarmdrl.io import write_text
from swarmdrl.thesis.chapter3_trials import arrivals_needed, final_on_target, open_at_end, solves

TENTHS = 10


def seed_row(run: Path, cfg: ExperimentConfig) -> list[str]:
    target, budget = cfg.curriculum.target_index, cfg.run.total_agent_steps
    d = read_episodes(run)
    tenth = np.minimum((d["agent_step"] * TENTHS / budget).astype(int), TENTHS - 1)
    on = d["lesson"] == target
    votes = [d["vote_target"][tenth == k] for k in range(TENTHS)]
    shares = [on[tenth == k] for k in range(TENTHS)]

    def series(xs: list[np.ndarray]) -> str:
        return " ".join("-" if x.size == 0 else f"{100 * x.mean():.0f}" for x in xs)

    # each environment's episodes in order: the lesson after each one
    order = np.lexsort((d["agent_step"], d["env"]))
    env, lesson, vt = d["env"][order], d["lesson"][order], d["vote_target"][order]
    has_next = env[1:] == env[:-1]
    now, nxt, vt = lesson[:-1][has_next], lesson[1:][has_next], vt[:-1][has_next]

    def p_target(sel: np.ndarray) -> str:
        return f"{100 * (nxt[sel] == target).mean():.0f}% ({sel.sum()})" if sel.any() else "-"

    fin = final_on_target([run], target, arrivals_needed(cfg))
    open_cell = "-"
    if solves(fin["finished"][0]):
        num_envs, steps = cfg.env.num_envs, cfg.ppo.num_steps
        open_cell = str(open_at_end(run, num_envs, steps, fin["longest_met"][0]))
    return [
        run.name[5:],
        series(votes),
        series(shares),
        f"{100 * (nxt == now).mean():.0f}%",
        p_target(vt > 0.3),
        p_target(vt < 0.2),
        f"{np.abs(d['lesson_bonus']).mean():.3f}",
        open_cell,
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--write", type=Path, help="also write the tables to this file")
    args = ap.parse_args()
    groups = {
        g: sorted((r for r in g.glob("seed_*") if run_finished(r)), key=run_order)
        for g in sorted(args.dir.glob("*stacl*"))
        if g.is_dir()
    }
    groups = {g: rs for g, rs in groups.items() if rs}
    if not groups:
        raise SystemExit(f"{args.dir}: no finished run in any *stacl*/seed_K folder")
    cfg = load_run_config(next(iter(groups.values()))[0])
    target = cfg.curriculum.target_index
    head = [
        "seed",
        f"votes for the target, % by tenth of {cfg.run.total_agent_steps:.0e} agent-steps",
        "target-lesson share of episodes, % by tenth",
        "next lesson = this one",
        "P(next = target), target votes > 30% (episodes)",
        "P(next = target), target votes < 20%",
        "mean abs r_s",
        f"solving: of {cfg.env.num_envs} envs, in an episode longer than its last crossings at the end",
    ]
    lines = [f"Folder: `{args.dir.name}`, target lesson {target} (the 5 m wall).", ""]
    for group, runs in groups.items():
        c = load_run_config(runs[0]).curriculum
        lines += [f"**{group.name}** (`{c.teacher}`, r_s `{c.stacl_reward}`)", ""]
        lines += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        for r in runs:
            row = seed_row(r, cfg)
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    text = "\n".join(lines)
    if args.write:
        write_text(args.write, text)
    print(text)


if __name__ == "__main__":
    main()
