"""The chapter-3 study's per-seed table for the README (seeds as rows, methods as columns).

    python benchmarks/chapter3/seed_table.py results/chapter3   # or a run folder, any preset

A study in parts works too: methods or seeds not yet finished are left blank.

Per seed, over the last 10% of its target-lesson (5 m) episodes: mean reward, the share
that met the arrival target (bold where the seed solves the wall) and, in brackets, the
share of all its episodes on the 5 m lesson. A dagger marks a solving seed with half or
more of its environments, when training stopped, in an episode already longer than any of
those last crossings (:func:`open_at_end`): its finished episodes say it solves, the
episodes it was in at the end did not finish.
"""

from __future__ import annotations

import sys
from pathlib import Path

from swarmdrl.thesis.chapter3_trials import (
    LABELS,
    METHODS,
    SOLVED,
    arrivals_needed,
    final_on_target,
    open_at_end,
    solves,
    study_config,
    study_runs,
)

root = Path(sys.argv[1])
runs = study_runs(root)
try:  # the target lesson and the arrivals an episode needs, as the study's runs were set
    cfg = study_config(runs, root)
except FileNotFoundError as e:
    sys.exit(str(e))
target = cfg.curriculum.target_index
needed = arrivals_needed(cfg)
cols = {}
for m in METHODS:
    f = final_on_target(runs[m], target, needed)
    cols[m] = {
        int(r.name[5:]): (
            f["reward"][i],
            f["finished"][i],
            f["share"][i],
            # the dagger: solving on finished episodes, half the envs stuck at the end
            solves(f["finished"][i])
            and 2 * open_at_end(r, cfg.env.num_envs, cfg.ppo.num_steps, f["longest_met"][i])
            >= cfg.env.num_envs,
        )
        for i, r in enumerate(runs[m])
    }
seeds = sorted(set().union(*[c.keys() for c in cols.values()]))
print("| seed | " + " | ".join(LABELS[m] for m in METHODS) + " |")
print("|---" * (len(METHODS) + 1) + "|")
for s in seeds:
    cells = []
    for m in METHODS:
        if s not in cols[m]:
            cells.append("")
            continue
        r, fin, sh, late = cols[m][s]
        mark = "**" if fin >= SOLVED else ""
        share = "" if m == "none" else f" ({sh:.0%})"
        dagger = " †" if late else ""
        cells.append(f"{mark}{r:+.2f}, {fin:.0%}{mark}{share}{dagger}")
    print(f"| {s} | " + " | ".join(cells) + " |")
print(
    "| solving | "
    + " | ".join(
        f"{sum(v[1] >= SOLVED for v in cols[m].values())} / {len(cols[m])}" for m in METHODS
    )
    + " |"
)
if any(v[3] for c in cols.values() for v in c.values()):
    print(
        f"\n† when training stopped, half or more of its {cfg.env.num_envs} environments were "
        "in an episode already longer than any of the crossings counted"
    )
