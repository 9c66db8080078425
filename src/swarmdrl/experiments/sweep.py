"""Grid sweeps: every combination of the values given for some config keys, each point
trained over seeds on any executor, then one report comparing the points.

Layout (``OUT`` default ``runs/NAME-sweep``)::

    OUT/POINT/seed_K     the runs of one point (POINT: e.g. ppo.lr-0.0001_env.params.safety-3)
    OUT/report/          curves.png (one curve group per point), curves.csv, summary.csv/md
                         sweep.csv, sweep.md: the points ranked by final reward
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import numpy as np

from swarmdrl.experiments.config import ExperimentConfig, load_config, parse_value, toml_value
from swarmdrl.experiments.executors import Executor
from swarmdrl.experiments.report import final_values, find_runs, write_report
from swarmdrl.experiments.seeds import train_trials
from swarmdrl.io import write_csv, write_text
from swarmdrl.validation import ConfigError

#: Keys a sweep decides itself (where each point's runs go, how many seeds).
RESERVED = ("run.name", "run.out_dir", "run.seeds")
RANK_BY = "reward"


def parse_grid(items: list[str]) -> dict[str, list[Any]]:
    """``--grid`` items ``key=[v1, v2, ...]`` (TOML lists) as ``{key: values}``."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        values = parse_value(text.strip())
        if not sep or not isinstance(values, list) or not values:
            raise ConfigError(f"--grid {item!r}: expected key=[v1, v2, ...] (a TOML list)")
        if key in RESERVED:
            raise ConfigError(f"--grid {key}: set by the sweep, allowed: any other config key")
        if key in grid:
            raise ConfigError(f"--grid {key}: given twice")
        grid[key] = values
    if not grid:
        raise ConfigError("sweep: no --grid key=[v1, v2, ...] given")
    return grid


def point_name(point: dict[str, Any]) -> str:
    """A folder name for one grid point, e.g. ``ppo.lr-0.0001_env.params.safety-3``."""

    def text(v: Any) -> str:
        if isinstance(v, list | tuple):
            return "-".join(text(x) for x in v)
        return f"{v:g}" if isinstance(v, float) else str(v)

    return "_".join(re.sub(r"[^\w.-]", "-", f"{k}-{text(v)}") for k, v in point.items())


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, in the order given (last key fastest)."""
    return [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]


def sweep(
    config: str | Path,
    grid: dict[str, list[Any]],
    executor: Executor,
    out: str | Path | None = None,
    seeds: int | None = None,
    extra: list[str] | None = None,
    progress: bool = True,
) -> Path:
    """Train every point of ``grid`` (over ``seeds`` seeds, default the config's
    ``run.seeds``) on ``executor`` and write ``OUT/report``; returns the report folder.
    Unfinished runs are resumed and finished ones reused, so an interrupted sweep
    continues when started again."""
    extra = extra or []
    base = load_config(config, extra)  # fails at once on a bad config or --set
    out = Path(out or Path(base.run.out_dir) / f"{base.run.name}-sweep").resolve()
    seeds = seeds or base.run.seeds
    points = grid_points(grid)
    names = [point_name(p) for p in points]
    if len(set(names)) < len(names):
        raise ConfigError(f"--grid: points with the same folder name: {', '.join(names)}")
    cfgs: dict[str, ExperimentConfig] = {}
    for name, point in zip(names, points, strict=True):
        sets = [f"{k}={toml_value(v)}" for k, v in point.items()]
        cfgs[name] = load_config(
            config, [*extra, *sets, f'run.name="{name}"', f"run.out_dir={toml_value(str(out))}"]
        )
    # seed-major: a sweep stopped early has every point's first seeds
    train_trials([(cfgs[n], s) for s in range(seeds) for n in names], executor, progress)
    report = out / "report"
    write_report([out / n for n in names], report)
    rows = ranking(out, names, points)
    fields = ["rank", "point", *grid, "seeds", f"{RANK_BY}_mean", f"{RANK_BY}_std"]
    write_csv(report / "sweep.csv", rows, fields)
    write_text(report / "sweep.md", ranking_markdown(rows, list(grid), seeds))
    return report


def ranking(out: Path, names: list[str], points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The points by final reward (mean of the last 10% of episodes, mean over seeds),
    best first."""
    rows = []
    for name, point in zip(names, points, strict=True):
        finals = [final_values(r)[RANK_BY] for r in find_runs(out / name)]
        rows.append(
            {
                "point": name,
                **point,
                "seeds": len(finals),
                f"{RANK_BY}_mean": float(np.mean(finals)),
                f"{RANK_BY}_std": float(np.std(finals)),
            }
        )
    rows.sort(key=lambda r: -r[f"{RANK_BY}_mean"])
    return [{"rank": i + 1, **r} for i, r in enumerate(rows)]


def ranking_markdown(rows: list[dict[str, Any]], keys: list[str], seeds: int) -> str:
    md = [
        "| rank | " + " | ".join(keys) + f" | seeds | final {RANK_BY} |",
        "|---" * (len(keys) + 3) + "|",
    ]
    for r in rows:
        cells = [toml_value(r[k]) for k in keys]
        score = f"{r[f'{RANK_BY}_mean']:.4g} ± {r[f'{RANK_BY}_std']:.2g}"
        md.append(f"| {r['rank']} | " + " | ".join(cells) + f" | {r['seeds']} | {score} |")
    note = (
        f"Final {RANK_BY}: mean over the last 10% of each seed's episodes, mean ± std "
        f"over {seeds} seed(s); curves per point in curves.png."
    )
    return "\n".join(md) + "\n\n" + note + "\n"
