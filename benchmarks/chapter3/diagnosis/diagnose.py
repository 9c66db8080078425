"""Where do the chapter-3 study's failing seeds part from the solving ones? Read from the
committed per-trial files only (no training):

    python benchmarks/chapter3/diagnosis/diagnose.py results/chapter3

Per method and seed: whether it solves the 5 m wall (as the report), the agent-step of its
first episode with the arrival target met on each lesson, its lesson shares in the first
3M agent-steps and overall (by episodes and by agent-steps), its arrivals per episode on
the 1-3 m lessons in the first 3M agent-steps, and PPO's diagnostics (entropy, approximate
KL, clip fraction, explained variance) at 1M, 3M and the end. Writes ``diagnosis.md`` and
``diagnosis.csv`` beside this file.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import read_columns, read_episodes
from swarmdrl.experiments.rundir import load_run_config
from swarmdrl.io import write_csv, write_text
from swarmdrl.thesis.chapter3_trials import (
    LABELS,
    METHODS,
    SOLVED,
    arrivals_needed,
    final_on_target,
)

HERE = Path(__file__).parent
EARLY = 3_000_000  # agent-steps: the first part of a trial, where failing seeds part
AT = (1_000_000, 3_000_000)
DIAG = ("entropy", "approx_kl", "clip_frac", "explained_var")


def seed_row(run: Path, target: int, needed: int, lessons: int) -> dict[str, float]:
    d = read_episodes(run)
    u = read_columns(run / "updates.csv")
    fin = final_on_target([run], target, needed)
    row: dict[str, float] = {
        "seed": int(run.name[5:]),
        "solves": float(fin["finished"][0] >= SOLVED),
    }
    met = d["arrivals"] >= needed
    # one env-episode of N robots is N agent-episodes: weight lessons by length for steps
    steps = d["length"].astype(float)
    early = d["agent_step"] <= EARLY
    for k in range(lessons):
        on = d["lesson"] == k
        first = d["agent_step"][on & met]
        row[f"first_met_l{k}_M"] = float(first.min()) / 1e6 if first.size else np.nan
        row[f"share_early_l{k}"] = float((on & early).sum() / max(early.sum(), 1))
        row[f"share_eps_l{k}"] = float(on.mean())
        row[f"share_steps_l{k}"] = float(steps[on].sum() / steps.sum())
        if k < target:
            row[f"arrivals_early_l{k}"] = (
                float(d["arrivals"][on & early].mean()) if (on & early).any() else np.nan
            )
    for key in DIAG:
        vals = np.asarray(u[key], float)
        at = np.asarray(u["agent_step"], float)
        for step in AT:
            i = np.searchsorted(at, step)  # NaN for a run that has not got there
            row[f"{key}@{step // 1_000_000}M"] = float(vals[i]) if i < len(vals) else np.nan
        row[f"{key}@end"] = float(vals[-10:].mean())
    return row


def main() -> None:
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "results/chapter3")
    rows = []
    for m in METHODS:
        runs = sorted((root / f"ch3-full-{m}").glob("seed_*"), key=lambda p: int(p.name[5:]))
        cfg = load_run_config(runs[0])
        cur = cfg.curriculum
        lessons = len(cur.lessons) if cur is not None else 1
        target = cur.target_index if cur is not None else 0
        needed = arrivals_needed(cfg)
        rows += [{"method": m, **seed_row(r, target, needed, lessons)} for r in runs]
    fields = list(dict.fromkeys(k for r in rows for k in r))
    write_csv(HERE / "diagnosis.csv", rows, fields)
    write_text(HERE / "diagnosis.md", markdown(rows))
    print(markdown(rows))


def markdown(rows: list[dict]) -> str:
    """One row per seed (solving seeds first within each method): seeds are bimodal, so
    group means would hide the modes."""
    cols = [
        ("first success 1 / 2 / 3 / 5 m, M steps", "first_met", 1),
        ("5 m share: first 3M / episodes / agent-steps", "share", 2),
        ("arrivals 1 / 2 / 3 m, first 3M", "arrivals_early", 1),
        ("entropy 1M / 3M / end", "entropy", 2),
        ("KL 1M / 3M / end", "approx_kl", 4),
        ("clip frac 1M / 3M / end", "clip_frac", 3),
        ("explained var 1M / 3M / end", "explained_var", 2),
    ]
    lines = [
        "| method | seed | solves | " + " | ".join(c[0] for c in cols) + " |",
        "|---" * (len(cols) + 3) + "|",
    ]

    def fmt(v: float | None, digits: int) -> str:
        return "-" if v is None or np.isnan(v) else f"{v:.{digits}f}"

    def cell(r: dict, key: str, digits: int) -> str:
        if key == "first_met":
            keys = [f"first_met_l{k}_M" for k in range(4)]
        elif key == "share":
            keys = ["share_early_l3", "share_eps_l3", "share_steps_l3"]
        elif key == "arrivals_early":
            keys = [f"arrivals_early_l{k}" for k in range(3)]
        else:
            keys = [f"{key}@{w}" for w in ("1M", "3M", "end")]
        return " / ".join(fmt(r.get(k), digits) for k in keys)

    for m in METHODS:
        for r in sorted((r for r in rows if r["method"] == m), key=lambda r: -r["solves"]):
            lines.append(
                f"| {LABELS[m]} | {int(r['seed'])} | {'yes' if r['solves'] else 'no'} | "
                + " | ".join(cell(r, k, d) for _, k, d in cols)
                + " |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
