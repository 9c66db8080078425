"""Interim table of a chapter-4 study in parts: per method, the last 10% of each finished
seed's training episodes (as the report), mean ± std over the seeds finished so far,
beside the thesis. The report (``swarmdrl reproduce merge --report-only``) needs every
trial; this needs none but those in the folder.

    python benchmarks/merge/interim.py results/chapter4-simple-floor15-route --task simple
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import final_values, find_runs
from swarmdrl.thesis.chapter4 import METHODS, THESIS, VARIANTS

METRICS = ("arrivals", "collisions", "missed", "speed", "replaced")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("study", type=Path)
    ap.add_argument("--task", default="simple", choices=list(THESIS))
    args = ap.parse_args()
    print(
        "| method | seeds | arrivals | collisions | missed exits | speed m/s | replaced | "
        "thesis arrivals / collisions / speed |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for m in METHODS + VARIANTS:
        group = args.study / f"ch4-{args.task}-full-{m}"
        finals = (
            [final_values(r) for r in find_runs(group, finished=True)] if group.is_dir() else []
        )
        if not finals:
            continue
        cells = [
            f"{np.mean([f[k] for f in finals]):.2f} ± {np.std([f[k] for f in finals]):.2f}"
            for k in METRICS
        ]
        t = THESIS[args.task].get(m, THESIS[args.task]["ttc_scs"])
        print(
            f"| {m} | {len(finals)} | " + " | ".join(cells) + " | {:g} / {:g} / {:g} |".format(*t)
        )


if __name__ == "__main__":
    main()
