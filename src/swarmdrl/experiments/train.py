"""One training run: environment + PPO (or DQN) + recording + checkpoints, resumable.

Run folder layout (``out_dir/name/seed_K``)::

    config.toml          the resolved configuration of this run
    episodes.csv         one row per finished episode (update, agent_step, env, metrics)
    updates.csv          one row per PPO update / DQN iteration (losses, samples/s, ...)
    tb/                  TensorBoard events
    checkpoints/latest.pt, final.pt, best.pt (best mean reward of the last 50 episodes
                         on the target lesson, judged at each checkpoint)
    summary.json         final numbers, written when the run completes
"""

from __future__ import annotations

import dataclasses
import random
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from swarmdrl.algos.dqn import DQN
from swarmdrl.algos.ppo import PPO
from swarmdrl.curriculum import CurriculumWrapper, NoCurriculum, make_teacher
from swarmdrl.envs import make
from swarmdrl.experiments.config import ExperimentConfig, config_from_dict, to_toml
from swarmdrl.experiments.recorder import Recorder
from swarmdrl.io import atomic_write, write_json, write_text

LATEST = "checkpoints/latest.pt"
FINAL = "checkpoints/final.pt"
BEST = "checkpoints/best.pt"


class RunExistsError(FileExistsError):
    """The run folder already holds results and neither resume nor overwrite was asked."""


def run_dir_for(cfg: ExperimentConfig, seed: int | None = None) -> Path:
    seed = cfg.run.seed if seed is None else seed
    return Path(cfg.run.out_dir) / cfg.run.name / f"seed_{seed}"


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    atomic_write(path, lambda f: torch.save(state, f))


def load_checkpoint(path: Path, device: str = "cpu") -> dict[str, Any]:
    # Our own files: they hold NumPy arrays and RNG states, so not weights-only.
    return torch.load(path, map_location=device, weights_only=False)


def load_run_config(run_dir: Path) -> ExperimentConfig:
    import tomllib

    return config_from_dict(tomllib.loads((run_dir / "config.toml").read_text()))


def make_env(cfg: ExperimentConfig, seed: int, env_params: dict[str, Any] | None = None):
    """The run's batched environment, under its curriculum if it has one.

    With ``env_params`` (evaluation, flexibility tests) every episode runs with the run's
    parameters updated by them and no teacher acts; a STACL run keeps its vote branch so
    that its policy's actions fit (the votes are ignored).
    """
    params = {**cfg.env.params, **(env_params or {})}
    env = make(cfg.env.name, num_envs=cfg.env.num_envs, seed=seed, **params)
    cur = cfg.curriculum
    if cur is None:
        return env
    if env_params is None:
        return CurriculumWrapper(
            env, make_teacher(cur, cfg.run.total_agent_steps, seed), cur.lessons
        )
    if cur.teacher != "stacl":
        return env
    teacher = NoCurriculum(1, 0)
    teacher.vote_branch = len(cur.lessons)  # keep the policy's action layout
    return CurriculumWrapper(env, teacher, [{}])  # one lesson: the env as made


class BestTracker:
    """Mean episode reward of the last ``window`` episodes on the target lesson (all
    episodes without a curriculum): the criterion of ``checkpoints/best.pt``."""

    def __init__(self, cfg: ExperimentConfig, window: int = 50, best: float = -np.inf):
        cur = cfg.curriculum
        self.target = None if cur is None else cur.target % len(cur.lessons)
        self.window, self.best, self.recent = window, best, []

    def add(self, episodes: list[dict[str, Any]]) -> None:
        rs = [
            e["reward"] for e in episodes if self.target is None or e.get("lesson") == self.target
        ]
        self.recent = (self.recent + rs)[-self.window :]

    def improved(self) -> bool:
        if len(self.recent) < min(self.window, 10):
            return False
        score = float(np.mean(self.recent))
        if score > self.best:
            self.best = score
            return True
        return False


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 (the legacy global state, for user code using it)
    torch.manual_seed(seed)


def train(
    cfg: ExperimentConfig,
    run_dir: Path | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    position: int = 0,
    callback: Callable[[Any, Path, list[dict[str, Any]]], None] | None = None,
) -> dict[str, Any]:
    """Train PPO (DQN where ``cfg.dqn`` is set) as ``cfg`` says; returns the run's summary.

    Args:
        cfg: the validated experiment configuration (its ``run.seed`` is this run's seed).
        run_dir: where to write; default ``out_dir/name/seed_K``.
        resume: continue from ``checkpoints/latest.pt`` if it exists.
        overwrite: discard earlier results in ``run_dir`` (otherwise refused).
        progress: show a progress bar (``position`` stacks bars of parallel seeds).
        callback: called after each iteration with (learner, run_dir, finished episodes),
            e.g. to save reconstruction snapshots.

    Raises:
        RunExistsError: ``run_dir`` holds results and neither ``resume`` nor ``overwrite``.
    """
    run_dir = Path(run_dir) if run_dir is not None else run_dir_for(cfg)
    seed = cfg.run.seed
    ckpt_path = run_dir / LATEST
    has_results = (run_dir / "episodes.csv").exists() or ckpt_path.exists()
    if has_results and not (resume or overwrite):
        raise RunExistsError(
            f"{run_dir} already holds a run: pass --resume to continue it or --overwrite "
            "to start again (or choose another run.name)"
        )
    if (run_dir / "summary.json").exists() and resume:
        return _read_summary(run_dir)
    if has_results and overwrite and not resume:
        shutil.rmtree(run_dir)
    torch.set_num_threads(cfg.run.threads)
    seed_everything(seed)
    env = make_env(cfg, seed)
    # both learners offer collect() -> episodes, learn() -> stats, agent_steps, updates
    algo_class, hyper = (PPO, cfg.ppo) if cfg.dqn is None else (DQN, cfg.dqn)
    learner = algo_class(
        env, hyper, seed=seed, device=cfg.run.device, total_agent_steps=cfg.run.total_agent_steps
    )
    rows_kept = None
    best = BestTracker(cfg)
    if resume and ckpt_path.exists():
        state = load_checkpoint(ckpt_path, cfg.run.device)
        learner.load_state_dict(state[cfg.algo])
        rows_kept = state["rows"]
        best = BestTracker(cfg, best=state.get("best", -np.inf))
        random.setstate(state["python_rng"])
        np.random.set_state(state["numpy_rng"])  # noqa: NPY002
        torch.set_rng_state(state["torch_rng"])
    write_text(run_dir / "config.toml", to_toml(cfg.to_dict()))
    rec = Recorder(run_dir, rows_kept, cfg.run.tensorboard, learner.agent_steps)
    total = cfg.run.total_agent_steps
    bar = tqdm(
        total=total, initial=min(learner.agent_steps, total), unit="step", unit_scale=True,
        desc=f"{cfg.run.name}/seed_{seed}", position=position, disable=not progress,
        dynamic_ncols=True, leave=True,
    )  # fmt: skip
    recent: list[dict[str, Any]] = []
    start_steps, t_start = learner.agent_steps, time.perf_counter()

    def checkpoint(path: Path) -> None:
        save_checkpoint(
            path,
            {
                cfg.algo: learner.state_dict(),
                "rows": rec.rows(),
                "python_rng": random.getstate(),
                "numpy_rng": np.random.get_state(),  # noqa: NPY002
                "torch_rng": torch.get_rng_state(),
                "config": cfg.to_dict(),
                "best": best.best,
            },
        )

    try:
        while learner.agent_steps < total:
            t0 = time.perf_counter()
            before = learner.agent_steps
            episodes = learner.collect()
            stats = learner.learn()
            stats["samples_per_s"] = (learner.agent_steps - before) / (time.perf_counter() - t0)
            rec.log(learner.updates, learner.agent_steps, episodes, stats)
            if callback is not None:
                callback(learner, run_dir, episodes)
            recent = (recent + episodes)[-100:]
            best.add(episodes)
            bar.update(min(learner.agent_steps, total) - bar.n)
            if recent:
                bar.set_postfix(
                    reward=f"{np.mean([e['reward'] for e in recent]):.3g}",
                    length=f"{np.mean([e['length'] for e in recent]):.3g}",
                    sps=f"{stats['samples_per_s']:.3g}",
                    refresh=False,
                )
            if learner.updates % cfg.run.checkpoint_every == 0:
                if best.improved():
                    checkpoint(run_dir / BEST)
                checkpoint(run_dir / LATEST)
        checkpoint(run_dir / LATEST)
        checkpoint(run_dir / FINAL)
    finally:
        bar.close()
        rec.close()
        env.close()
    elapsed = time.perf_counter() - t_start
    summary = {
        "run_dir": str(run_dir),
        "seed": seed,
        "agent_steps": learner.agent_steps,
        "updates": learner.updates,
        "episodes": rec.rows()["episodes"],
        "wall_time_s": elapsed,
        "samples_per_s": (learner.agent_steps - start_steps) / max(elapsed, 1e-9),
        "replaced_actions": learner.replaced,
        "final": {
            k: float(np.mean([e[k] for e in recent]))
            for k in (recent[0] if recent else {})
            if k not in ("agent_step", "env")
        },
    }
    write_json(run_dir / "summary.json", summary)
    return summary


def _read_summary(run_dir: Path) -> dict[str, Any]:
    import json

    return json.loads((run_dir / "summary.json").read_text())


def with_seed(cfg: ExperimentConfig, seed: int) -> ExperimentConfig:
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, seed=seed))
