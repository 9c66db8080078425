"""What a training run writes while it runs: per-episode and per-update CSV files and
TensorBoard scalars. Rows are appended and flushed every update; on resume the files are
cut back to the rows the checkpoint had seen, so no row is duplicated or lost."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from swarmdrl.io import CSV_LINE_END, truncate_csv

EPISODES_CSV = "episodes.csv"
UPDATES_CSV = "updates.csv"


class _CsvLog:
    def __init__(self, path: Path, rows_kept: int | None):
        self.path = path
        self.fields: list[str] | None = None
        self.rows = 0
        if rows_kept is not None and path.exists():
            truncate_csv(path, rows_kept)
            with path.open() as f:
                reader = csv.reader(f)
                self.fields = next(reader, None)
            self.rows = rows_kept
        elif path.exists():
            path.unlink()
        self.file = path.open("a", newline="")
        self.writer = self._writer() if self.fields else None

    def _writer(self) -> csv.DictWriter:
        assert self.fields is not None  # from the kept file's header, or the first rows
        return csv.DictWriter(
            self.file, fieldnames=self.fields, extrasaction="ignore", lineterminator=CSV_LINE_END
        )

    def write(self, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        if self.writer is None:
            self.fields = list(rows[0])
            self.writer = self._writer()
            self.writer.writeheader()
        self.writer.writerows(rows)
        self.file.flush()
        self.rows += len(rows)

    def close(self) -> None:
        self.file.close()


class Recorder:
    """CSV + TensorBoard logging of a run in ``run_dir``.

    Args:
        run_dir: the run's folder.
        rows_kept: ``{"episodes": n, "updates": m}`` from a checkpoint when resuming
            (the CSV files are cut back to these row counts), else None (fresh files).
        tensorboard: also write TensorBoard event files under ``run_dir/tb``.
        step: when resuming, the agent-step of the checkpoint's last logged update: its
            points stay, later ones (logged before the run was killed) are purged.
    """

    def __init__(
        self,
        run_dir: Path,
        rows_kept: dict[str, int] | None = None,
        tensorboard: bool = True,
        step: int = 0,
    ):
        kept = (None, None) if rows_kept is None else (rows_kept["episodes"], rows_kept["updates"])
        self.episodes = _CsvLog(run_dir / EPISODES_CSV, kept[0])
        self.updates = _CsvLog(run_dir / UPDATES_CSV, kept[1])
        self.tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # slow: only when logging

            # TensorBoard drops events at or after purge_step: keep the checkpointed update's
            self.tb = SummaryWriter(str(run_dir / "tb"), purge_step=step + 1 if rows_kept else None)

    def rows(self) -> dict[str, int]:
        return {"episodes": self.episodes.rows, "updates": self.updates.rows}

    def log(
        self, update: int, step: int, episodes: list[dict[str, Any]], stats: dict[str, Any]
    ) -> None:
        """Record the episodes finished in one update and the update's statistics."""
        self.episodes.write([{"update": update, **e} for e in episodes])
        self.updates.write([{"update": update, "agent_step": step, **stats}])
        if self.tb is not None:
            for key in episodes[0] if episodes else ():
                if key not in ("agent_step", "env"):
                    self.tb.add_scalar(f"episode/{key}", np.mean([e[key] for e in episodes]), step)
            for key, value in stats.items():
                self.tb.add_scalar(f"train/{key}", value, step)
            self.tb.flush()

    def close(self) -> None:
        self.episodes.close()
        self.updates.close()
        if self.tb is not None:
            self.tb.close()
