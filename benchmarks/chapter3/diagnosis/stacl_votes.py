"""Why STACL does not prefer the target lesson: its votes, its lesson choices and r_s, read
from a chapter-3 study's committed per-trial files only (no training):

    python benchmarks/chapter3/diagnosis/stacl_votes.py results/chapter3-thesis

Per STACL seed (counts, the thesis' Eq. 3.2, and vote shares, ours): the swarm's share of
votes for the target lesson (``vote_target``) over each tenth of the budget, the target
lesson's share of episodes over the same tenths, how often an environment's next lesson
is the one it just played (the lock-in), the next lesson's chance of being the target
after episodes that voted for it more (> 0.3) and less (< 0.2) than a quarter, the mean
``|r_s|``, and how many of the 16 environments were more than 1,000 steps into an episode
that had not ended when the budget ran out (episodes that never end in training are in no
``episodes.csv`` row). Writes ``stacl_votes.md`` beside this file.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import read_episodes
from swarmdrl.io import write_text
from swarmdrl.thesis.chapter3_trials import LABELS, study_config, study_runs

HERE = Path(__file__).parent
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
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/chapter3-thesis")
    runs = study_runs(root)
    cfg = study_config(runs, root)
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
    lines = [f"Study: `{root.name}`, target lesson {target} (the 5 m wall).", ""]
    for m in ("stacl", "stacl_share"):
        lines += [f"**{LABELS[m]}**", "", "| " + " | ".join(head) + " |"]
        lines.append("|---" * len(head) + "|")
        for r in runs[m]:
            row = seed_row(r, target, cfg.run.total_agent_steps, cfg.ppo.num_steps)
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    text = "\n".join(lines)
    write_text(HERE / "stacl_votes.md", text)
    print(text)


if __name__ == "__main__":
    main()
