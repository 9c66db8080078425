"""The chapter-5 readings probes' table (issue 27, part 1): per probe, arrivals per training
episode, their max and mean over episodes 11-20, and the frozen test (``test_gap.py``'s
row, saved as ``NAME/test.md``):

    python benchmarks/chapter5/probes/readings/table.py   # prints the Markdown table

Each probe folder holds its run's ``config.toml``, ``episodes.csv``, ``updates.csv``,
``summary.json`` and ``test.md``; ``../replay/replay108000`` is the base all of them change
one thing of.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import read_columns, read_episodes

HERE = Path(__file__).parent
BASE = HERE.parent / "replay" / "replay108000"
# what each probe changes from the base (the readings the thesis leaves open, and ours)
PROBES = {
    "base: replay 108,000 transitions (../replay/replay108000)": BASE,
    "double DQN": HERE / "double",
    "target copy every 2,000 gradient steps (base: 500)": HERE / "target2000",
    "Huber Bellman loss (base: squared, Eq. 5.2)": HERE / "huber",
    "learning rate 1e-4 (base: 2.5e-4)": HERE / "lr1e-4",
    "one gradient step per env step of the learner (4 envs; base: one per env step of each)": HERE
    / "perlearner",
}
_ARRIVALS = re.compile(r"\| \[([0-9, ]+)\] \| ([0-9.]+) \|")


def frozen(run: Path) -> str:
    test = run / "test.md"
    if not test.exists():
        return "-"
    m = _ARRIVALS.search(test.read_text())
    return f"[{m.group(1)}]: {m.group(2)}" if m else "-"


def main() -> None:
    print(
        "| probe | arrivals per training episode | max | mean, episodes 11-20 | frozen test "
        "at epsilon 0.05 (4 episodes) | gradient steps | wall time |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, run in PROBES.items():
        if not (run / "summary.json").exists():
            continue
        d = read_episodes(run)
        per = d["arrivals"]  # one row per episode of one environment (36 robots), as the thesis
        summary = json.loads((run / "summary.json").read_text())
        steps = f"{read_columns(run / 'updates.csv')['optimizer_steps'].sum():,.0f}"
        wall = f"{summary['wall_time_s'] / 60:.0f} min"
        print(
            f"| {label} | {' '.join(f'{a:g}' for a in per)} | {per.max():g} | "
            f"{np.mean(per[10:]):.1f} | {frozen(run)} | {steps} | {wall} |"
        )


if __name__ == "__main__":
    main()
