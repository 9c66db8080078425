"""Trials on Ray Tune (a local 2-CPU Ray): the same numbers as local processes, and a
trial whose worker is killed resumes from its checkpoint to the uninterrupted result."""

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.cli import main
from swarmdrl.experiments.executors import RayExecutor
from swarmdrl.experiments.rundir import LATEST
from swarmdrl.experiments.seeds import SeedJob, run_job, run_seeds
from swarmdrl.experiments.train import train
from tests.test_runs import SMALL, comparable, small_cfg

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (starting one costs seconds); its workers import
    ``tests`` (the kill test's callback) from the repository root."""
    import ray

    before = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), str(ROOT / "src"), before]))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()
    if before is None:
        del os.environ["PYTHONPATH"]
    else:
        os.environ["PYTHONPATH"] = before


def without_config(run: Path) -> dict[str, object]:
    """``comparable`` but the recorded config (run.executor differs between executors)."""
    return {k: v for k, v in comparable(run).items() if k != "config"}


def test_ray_trials_give_the_numbers_of_local_processes(tmp_path, local_ray, capsys):
    sets = [*SMALL, "run.tensorboard=false", "run.seeds=2"]
    run_seeds(small_cfg(tmp_path / "process", *sets), progress=False)
    args = [x for a in [*sets, f'run.out_dir="{tmp_path / "ray"}"'] for x in ("--set", a)]
    assert (
        main(
            [
                "train",
                "reach_ppo",
                *args,
                "--executor",
                "ray",
                "--cpus-per-trial",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "report:" in capsys.readouterr().out
    for seed in (0, 1):
        a, b = (tmp_path / ex / "reach-ppo" / f"seed_{seed}" for ex in ("process", "ray"))
        assert (a / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()
        assert without_config(a) == without_config(b)
    assert (tmp_path / "ray" / "reach-ppo" / "report" / "summary.md").exists()


def test_ray_options_need_the_ray_executor(tmp_path, capsys):
    assert main(["train", "reach_ppo", "--address", "auto"]) == 2
    assert "--address: Ray options, allowed only with --executor ray" in capsys.readouterr().err


def record_pid(learner, run_dir: Path, episodes) -> None:
    """A seed-job callback: the worker processes that trained this run, one line each;
    each iteration takes at least 0.2 s, so that the test's killer, polling every 10 ms,
    always strikes before the run ends, however loaded the machine."""
    time.sleep(0.2)
    pids = run_dir / "pids"
    seen = pids.read_text().split() if pids.exists() else []
    if str(os.getpid()) not in seen:
        with pids.open("a") as f:
            f.write(f"{os.getpid()}\n")


def test_a_killed_ray_trial_resumes_from_its_checkpoint(tmp_path, local_ray):
    cfg = small_cfg(
        tmp_path / "a",
        "env.num_envs=16",
        "run.total_agent_steps=40000",
        "run.checkpoint_every=3",
        "run.tensorboard=false",
    )
    run = tmp_path / "a" / "reach-ppo" / "seed_0"
    killed: list[int] = []

    def kill_past_checkpoint() -> None:  # rows after the checkpoint must go on resume
        # no tight deadline: on a loaded machine Ray's start alone can take minutes
        deadline = time.time() + 900

        def ready() -> bool:
            files = [run / LATEST, run / "pids", run / "updates.csv"]
            return all(f.exists() for f in files) and len(files[2].read_text().splitlines()) >= 5

        while time.time() < deadline and not (run / "summary.json").exists():
            if ready():
                killed.append(load_checkpoint(run / LATEST)["ppo"]["agent_steps"])
                os.kill(int((run / "pids").read_text().split()[0]), signal.SIGKILL)
                return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_past_checkpoint)
    killer.start()
    job = SeedJob(
        cfg, resume=False, overwrite=False, position=0, progress=False, callback=record_pid
    )
    [summary] = RayExecutor(max_failures=1).map(run_job, [job])
    killer.join()
    assert killed and 0 < killed[0] < 40_000, "the trial finished before it was killed"
    assert len((run / "pids").read_text().split()) == 2  # a second worker finished it
    assert summary["agent_steps"] >= 40_000
    uninterrupted = train(
        small_cfg(
            tmp_path / "b",
            "env.num_envs=16",
            "run.total_agent_steps=40000",
            "run.checkpoint_every=3",
            "run.tensorboard=false",
        ),
        progress=False,
    )
    b = Path(uninterrupted["run_dir"])
    assert (run / "episodes.csv").read_bytes() == (b / "episodes.csv").read_bytes()
    assert comparable(run) == comparable(b)
