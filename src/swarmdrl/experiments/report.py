"""Aggregating runs: learning curves as mean +/- std over seeds, and summary tables.

A *run* is a folder with ``episodes.csv``; a *group* is a folder of runs (``seed_*``).
Each folder given becomes one curve / one table row, so several groups (methods) can be
compared in one figure.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import Any

import numpy as np

from swarmdrl.io import atomic_write, pyplot, write_csv, write_text

SKIP = {"update", "agent_step", "env"}


def find_runs(folder: Path, finished: bool = False) -> list[Path]:
    """The run folders in ``folder`` (itself if it is one); with ``finished``, only those
    that completed (``summary.json``), leaving out runs still training."""
    folder = Path(folder)
    if (folder / "episodes.csv").exists():
        runs = [folder]
    else:
        runs = sorted((p.parent for p in folder.glob("*/episodes.csv")), key=run_order)
    if finished:
        runs = [r for r in runs if (r / "summary.json").exists()]
    if not runs:
        what = "finished run (summary.json)" if finished else "episodes.csv"
        raise FileNotFoundError(f"{folder}: no {what} in it or in its sub-folders")
    return runs


def run_order(run: Path) -> tuple[str | int, ...]:
    """Sort key of a run folder that orders its numbers as numbers (``seed_2`` before
    ``seed_10``), so tables and curves list seeds as they count."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", run.name))


def relative_runs(rows: list[dict[str, Any]], out: Path) -> list[dict[str, Any]]:
    """``rows`` with each ``run`` relative to the study folder ``out`` (a committed CSV
    then names the same runs on every machine)."""
    return [{**r, "run": str(Path(r["run"]).resolve().relative_to(out.resolve()))} for r in rows]


def read_episodes(run: Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``episodes.csv`` as float arrays (:func:`read_columns`)."""
    return read_columns(run / "episodes.csv")


def read_columns(path: Path) -> dict[str, np.ndarray]:
    """Columns of a numeric CSV file (a run's ``episodes.csv``, ``updates.csv``) as float
    arrays; ``{}`` for a file without rows.

    Raises:
        ValueError: naming the file and line of a row that is short, long or not numeric.
    """
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            rows = list(reader)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None
    if not header or not rows:
        return {}
    values = np.empty((len(rows), len(header)))
    for i, row in enumerate(rows):
        line = i + 2  # 1-based, after the header
        if len(row) != len(header):
            raise ValueError(f"{path} line {line}: {len(row)} fields, the header has {len(header)}")
        try:
            values[i] = [float(x) for x in row]
        except ValueError:
            bad = next(x for x in row if not _is_number(x))
            raise ValueError(f"{path} line {line}: {bad!r} is not a number") from None
    return {k: values[:, j] for j, k in enumerate(header)}


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def binned_curve(steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Mean of ``values`` of episodes ending in each interval ``(grid[i-1], grid[i]]``
    (the first: ``<= grid[0]``); empty intervals repeat the previous value."""
    idx = np.searchsorted(grid, steps, side="left")
    sums = np.bincount(idx, values, minlength=len(grid) + 1)[: len(grid)]
    counts = np.bincount(idx, minlength=len(grid) + 1)[: len(grid)]
    out = np.full(len(grid), np.nan)
    have = counts > 0
    out[have] = sums[have] / counts[have]
    for i in range(1, len(out)):  # forward fill
        if np.isnan(out[i]):
            out[i] = out[i - 1]
    return out


def group_curves(runs: list[Path], points: int = 50) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Common agent-step grid ``[points]`` and, per metric, curves ``[seeds, points]``."""
    if points < 1:
        raise ValueError(f"points: got {points}, allowed: an integer >= 1")
    data = [read_episodes(r) for r in runs]
    data = [d for d in data if d]
    if not data:
        raise ValueError(f"no finished episodes in {', '.join(map(str, runs))}")
    # cover only the steps every seed reached, from where each has finished an episode
    start = max(d["agent_step"].min() for d in data)
    end = min(d["agent_step"].max() for d in data)
    grid = np.linspace(start, end, points)
    metrics = [k for k in data[0] if k not in SKIP]
    curves = {
        m: np.stack([binned_curve(d["agent_step"], d[m], grid) for d in data]) for m in metrics
    }
    return grid, curves


def final_values(run: Path, frac: float = 0.1) -> dict[str, float]:
    """Mean of each metric over the last ``frac`` of a run's episodes."""
    d = read_episodes(run)
    n = max(1, int(len(d["agent_step"]) * frac))
    return {k: float(v[-n:].mean()) for k, v in d.items() if k not in SKIP}


def write_report(
    folders: list[Path] | dict[str, list[Path]],
    out: Path,
    points: int = 50,
    metrics: tuple[str, ...] | None = None,
    finished: bool = False,
    labels: dict[str, str] | None = None,
) -> Path:
    """Write ``curves.png`` (one panel per metric, mean +/- std over seeds, each seed a
    faint line), ``curves.csv``, ``summary.csv`` and ``summary.md`` into ``out``;
    ``metrics``: the episode metrics to show (default: all); ``finished``: only runs
    that completed; ``labels``: names for the groups (folder name -> label, e.g. the
    method a run folder holds) in legends and tables. ``folders`` may instead map each
    group's name to its runs (the seeds a study names; empty groups left out)."""
    plt = pyplot()
    from matplotlib.ticker import EngFormatter  # matplotlib on use (see io.pyplot)

    out = Path(out)
    labels = labels or {}
    if isinstance(folders, dict):
        groups = {name: runs for name, runs in folders.items() if runs}
        if not groups:
            raise FileNotFoundError(f"{out}: no runs to report in any group")
    else:
        groups = {
            labels.get(Path(f).name, Path(f).name): find_runs(Path(f), finished) for f in folders
        }
    curves = {name: group_curves(runs, points) for name, runs in groups.items()}
    shown = [m for m in next(iter(curves.values()))[1] if metrics is None or m in metrics]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.4), squeeze=False)
    curve_rows = []
    for name, (grid, per_metric) in curves.items():
        for ax, m in zip(axes[0], shown, strict=True):
            if m not in per_metric:
                continue
            mean, std = np.nanmean(per_metric[m], 0), np.nanstd(per_metric[m], 0)
            n = per_metric[m].shape[0]
            (line,) = ax.plot(grid, mean, label=f"{name} ({n} seed{'s' * (n > 1)})")
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2, color=line.get_color())
            for seed_curve in per_metric[m] if n > 1 else ():
                ax.plot(grid, seed_curve, color=line.get_color(), alpha=0.25, lw=0.6)
            ax.set_title(m)
            ax.set_xlabel("agent steps")
            ax.xaxis.set_major_formatter(EngFormatter())  # 2M, not 2000000: labels stay apart
            for x, mu, sd in zip(grid, mean, std, strict=True):
                curve_rows.append(
                    {
                        "group": name,
                        "metric": m,
                        "agent_step": int(x),
                        "mean": mu,
                        "std": sd,
                        "seeds": n,
                    }
                )
    # one legend below the panels: inside the first one, long labels cover its curves and
    # squeeze the panels apart
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.tight_layout()
    fig.legend(
        handles,
        names,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=min(len(names), 3),
        fontsize=8,
        frameon=False,
    )
    atomic_write(
        out / "curves.png",
        lambda f: fig.savefig(f, format="png", dpi=110, bbox_inches="tight"),
    )
    plt.close(fig)
    write_csv(
        out / "curves.csv", curve_rows, ["group", "metric", "agent_step", "mean", "std", "seeds"]
    )

    rows = []
    for name, runs in groups.items():
        finals = [final_values(r) for r in runs]
        row = {"group": name, "seeds": len(runs)}
        for m in shown:
            vals = np.array([f[m] for f in finals if m in f])
            row[f"{m}_mean"], row[f"{m}_std"] = float(vals.mean()), float(vals.std())
        rows.append(row)
    fields = ["group", "seeds"] + [f"{m}_{s}" for m in shown for s in ("mean", "std")]
    write_csv(out / "summary.csv", rows, fields)
    md = ["| group | seeds | " + " | ".join(shown) + " |", "|---" * (len(shown) + 2) + "|"]
    for r in rows:
        cells = [f"{r[f'{m}_mean']:.4g} ± {r[f'{m}_std']:.2g}" for m in shown]
        md.append(f"| {r['group']} | {r['seeds']} | " + " | ".join(cells) + " |")
    note = "Final values: mean over the last 10% of each seed's episodes; ± is the std over seeds."
    write_text(out / "summary.md", "\n".join(md) + "\n\n" + note + "\n")
    return out
