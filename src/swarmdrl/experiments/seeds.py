"""The seed runner: K seeds of one config, in parallel, then one aggregate report; and the
progress view over a group of trials."""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from tqdm import tqdm

from swarmdrl.experiments.config import ExperimentConfig
from swarmdrl.experiments.executors import Executor, get_executor
from swarmdrl.experiments.report import write_report
from swarmdrl.experiments.rundir import LATEST, PROGRESS, run_dir_for, run_finished, with_seed
from swarmdrl.experiments.train import train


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
    return train(
        job.cfg,
        resume=job.resume,
        overwrite=job.overwrite,
        progress=job.progress,
        position=job.position,
        callback=job.callback,
    )


def train_trials(
    trials: list[tuple[ExperimentConfig, int]],
    executor: Executor,
    progress: bool = True,
    callback: Callable[..., None] | None = None,
) -> list[dict[str, Any]]:
    """Train each ``(config, seed offset)`` trial on ``executor``, resuming unfinished
    runs and reusing finished ones (what ``swarmdrl reproduce`` and sweeps do). With
    ``progress``, several trials show one :class:`TrialsView` instead of a bar each."""
    cfgs = [with_seed(c, c.run.seed + s) for c, s in trials]
    view = progress and len(cfgs) > 1
    jobs = [
        SeedJob(
            c,
            resume=True,
            overwrite=False,
            position=i,
            progress=progress and not view,
            callback=callback,
        )
        for i, c in enumerate(cfgs)
    ]
    if not view:
        return executor.map(run_job, jobs)
    with TrialsView([run_dir_for(c) for c in cfgs], [c.run.total_agent_steps for c in cfgs]):
        return executor.map(run_job, jobs)


class TrialsView:
    """One progress line over a group of trials, read from their run folders (so it works
    whatever runs them: processes, Ray, a cluster on a shared filesystem): trials done /
    running / queued, agent-steps of all, elapsed time and the time left at the rate so
    far. On entering it says which trials it reuses (finished) and which resume.

    A trial is *done* when its ``summary.json`` exists, *running* when its
    ``progress.json`` changed since the view started, else *queued*.
    """

    def __init__(
        self, run_dirs: list[Path], totals: list[int], interval_s: float = 1.0, file: Any = None
    ):
        self.run_dirs, self.totals, self.interval_s = run_dirs, totals, interval_s
        self.file = file or sys.stderr
        self.started = time.time()
        self._stop = threading.Event()

    def state(self) -> tuple[dict[str, int], int]:
        """Counts of done / running / queued trials, and the agent-steps of all."""
        counts = dict.fromkeys(("done", "running", "queued"), 0)
        steps = 0
        for run, total in zip(self.run_dirs, self.totals, strict=True):
            if run_finished(run):
                counts["done"] += 1
                steps += total
                continue
            p = run / PROGRESS
            try:
                steps += min(json.loads(p.read_text())["agent_steps"], total)
                fresh = p.stat().st_mtime >= self.started
            except (OSError, ValueError, KeyError):  # not started, or being replaced
                fresh = False
            counts["running" if fresh else "queued"] += 1
        return counts, steps

    def describe_start(self) -> str:
        finished = sum(map(run_finished, self.run_dirs))
        resumed = sum((r / LATEST).exists() and not run_finished(r) for r in self.run_dirs)
        fresh = len(self.run_dirs) - finished - resumed
        return (
            f"{len(self.run_dirs)} trials: reusing {finished} finished, resuming {resumed} "
            f"from their last checkpoint, starting {fresh}"
        )

    def _refresh(self, bar: tqdm) -> None:
        counts, steps = self.state()
        bar.set_postfix_str(", ".join(f"{v} {k}" for k, v in counts.items()), refresh=False)
        bar.update(steps - bar.n)

    def _poll(self, bar: tqdm) -> None:
        while not self._stop.wait(self.interval_s):
            self._refresh(bar)

    def __enter__(self) -> TrialsView:
        print(self.describe_start(), file=self.file, flush=True)
        _, steps = self.state()
        self.bar = tqdm(
            total=sum(self.totals),
            initial=steps,
            unit="step",
            unit_scale=True,
            desc="trials",
            file=self.file,
            dynamic_ncols=True,
        )
        self.thread = threading.Thread(target=self._poll, args=(self.bar,), daemon=True)
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join()
        self._refresh(self.bar)
        self.bar.close()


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
