"""The seed runner: K seeds of one config, in parallel, then one aggregate report."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from swarmdrl.experiments.config import ExperimentConfig
from swarmdrl.experiments.executors import Executor, get_executor
from swarmdrl.experiments.report import write_report
from swarmdrl.experiments.train import run_dir_for, train, with_seed


@dataclass
class SeedJob:
    cfg: ExperimentConfig
    resume: bool
    overwrite: bool
    position: int
    progress: bool
    callback: Callable[..., None] | None = None  # a module-level function: picklable

    def for_retry(self) -> SeedJob:
        """After its worker died: continue from the run's last checkpoint (an overwrite
        already happened; doing it again would discard what the dead worker trained)."""
        return replace(self, resume=True, overwrite=False)


def run_job(job: SeedJob) -> dict[str, Any]:  # module level: picklable for worker processes
    return train(job.cfg, resume=job.resume, overwrite=job.overwrite,
                 progress=job.progress, position=job.position, callback=job.callback)  # fmt: skip


def train_trials(
    trials: list[tuple[ExperimentConfig, int]],
    executor: Executor,
    progress: bool = True,
    callback: Callable[..., None] | None = None,
) -> list[dict[str, Any]]:
    """Train each ``(config, seed offset)`` trial on ``executor``, resuming unfinished
    runs and reusing finished ones (what ``swarmdrl reproduce`` and sweeps do)."""
    jobs = [SeedJob(with_seed(c, c.run.seed + s), resume=True, overwrite=False, position=i,
                    progress=progress, callback=callback)
            for i, (c, s) in enumerate(trials)]  # fmt: skip
    return executor.map(run_job, jobs)


def run_seeds(
    cfg: ExperimentConfig,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    executor: Executor | None = None,
) -> tuple[list[dict[str, Any]], Path]:
    """Train ``cfg.run.seeds`` seeds (``seed``, ``seed + 1``, ...) on ``executor``
    (default: ``cfg.run.executor`` over ``cfg.run.workers``), then write
    ``out_dir/name/report``.

    Returns:
        the per-seed summaries and the report folder.
    """
    seeds = [cfg.run.seed + i for i in range(cfg.run.seeds)]
    jobs = [SeedJob(with_seed(cfg, s), resume, overwrite, i, progress) for i, s in enumerate(seeds)]
    executor = executor or get_executor(cfg.run.executor, cfg.run.workers)
    summaries = executor.map(run_job, jobs)
    group = run_dir_for(cfg).parent
    report_dir = write_report([group], group / "report")
    return summaries, report_dir
