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
``|r_s|``, and how many of the 16 environments were more than 1,000 steps into an episode
that had not ended when the budget ran out (episodes that never end in training are in no
``episodes.csv`` row). Prints a Markdown table per run group (``--write``: also to a file).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import read_episodes, run_order
from swarmdrl.experiments.rundir import load_run_config, run_finished
from swarmdrl.io import write_text

TENTHS = 10
LONG = 1_000  # env-steps: far longer than a crossing of the 1-3 m walls (~150-350)


def seed_row(run: Path, target: int, budget: int, num_steps: int) -> list[str]:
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

    updates = json.loads((run / "summary.json").read_text())["updates"]
    last_end = {int(e): d["update"][d["env"] == e].max() for e in np.unique(d["env"])}
    long_open = sum((updates - u) * num_steps > LONG for u in last_end.values())
    return [
        run.name[5:],
        series(votes),
        series(shares),
        f"{100 * (nxt == now).mean():.0f}%",
        p_target(vt > 0.3),
        p_target(vt < 0.2),
        f"{np.abs(d['lesson_bonus']).mean():.3f}",
        str(long_open),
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
        "envs > 1,000 steps into an unfinished episode at the end",
    ]
    lines = [f"Folder: `{args.dir.name}`, target lesson {target} (the 5 m wall).", ""]
    for group, runs in groups.items():
        c = load_run_config(runs[0]).curriculum
        lines += [f"**{group.name}** (`{c.teacher}`, r_s `{c.stacl_reward}`)", ""]
        lines += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        for r in runs:
            row = seed_row(r, target, cfg.run.total_agent_steps, cfg.ppo.num_steps)
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    text = "\n".join(lines)
    if args.write:
        write_text(args.write, text)
    print(text)


if __name__ == "__main__":
    main()
