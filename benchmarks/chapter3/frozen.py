"""The frozen check of a chapter-3 study in parts, without its flexibility and robustness
tests (those evaluate each method's best seed, run once all seeds are in: the thesis
preset's took 27 min on two cores).

    python benchmarks/chapter3/frozen.py STUDY [--episodes 20] [--workers 1]

For every seed that solves the 5 m wall in training, its final checkpoint, frozen, on
that wall for ``--episodes`` episodes with sampled and with greedy actions: the share
with the arrival target met. The results are saved in each run folder
(``eval_final_<wall><_greedy>.csv`` / ``.json``, kept when the study is committed), where
``swarmdrl reproduce walljump --report-only`` reads them instead of the checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from swarmdrl.thesis.chapter3_trials import (
    LABELS,
    METHODS,
    arrivals_needed,
    final_on_target,
    frozen_solves,
    study_config,
    study_runs,
    target_wall,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("study", type=Path)
    parser.add_argument("--episodes", type=int, default=20)  # the full and thesis presets'
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    runs = study_runs(args.study)
    try:
        cfg = study_config(runs, args.study)
    except FileNotFoundError as e:
        raise SystemExit(str(e)) from None
    needed = arrivals_needed(cfg)
    wall = target_wall(cfg)  # as the report tests it: the report reuses these results
    fin = {m: final_on_target(runs[m], cfg.curriculum.target_index, needed) for m in METHODS}
    frozen = {
        how: frozen_solves(runs, fin, wall, needed, args.episodes, args.workers, how == "greedy")
        for how in ("sampled", "greedy")
    }
    print("| method | seed | solves in training | frozen, sampled | frozen, greedy |")
    print("|---|---|---|---|---|")
    for m in METHODS:
        for i, run in enumerate(runs[m]):
            shares = [frozen[how][m][i] for how in ("sampled", "greedy")]
            # blank: not solving in training; n/a: checkpoint gone and nothing saved
            cells = ["" if x is None else "n/a" if x != x else f"{100 * x:.0f}%" for x in shares]
            solved = f"{100 * fin[m]['finished'][i]:.0f}%"
            print(f"| {LABELS[m]} | {run.name[5:]} | {solved} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
