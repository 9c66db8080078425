"""Training runs end to end: files, resume after a kill, seed runner, eval, report, CLI."""

import csv
import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.cli import main
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.evaluate import evaluate_run
from swarmdrl.experiments.report import find_runs, write_report
from swarmdrl.experiments.rundir import BEST, FINAL, LATEST, RunExistsError, finished_seeds
from swarmdrl.experiments.seeds import run_seeds
from swarmdrl.experiments.stop import Interrupted
from swarmdrl.experiments.train import train

SMALL = [
    "env.num_envs=4",
    "env.params.num_agents=4",
    "ppo.num_steps=32",
    "ppo.minibatch_size=256",
    "run.total_agent_steps=6000",
    "run.checkpoint_every=2",
]


TIMING = {"samples_per_s", "wall_time_s"}  # the only columns allowed to differ on resume


def comparable(run: Path) -> dict[str, object]:
    """A run's outputs without timing columns (and the folder it ran in)."""
    out = {}
    for name in ("episodes.csv", "updates.csv"):
        raw = (run / name).read_bytes()
        assert b"\r" not in raw, f"{name}: CRLF line endings"
        rows = list(csv.DictReader(raw.decode().splitlines()))
        out[name] = [{k: v for k, v in r.items() if k not in TIMING} for r in rows]
    summary = json.loads((run / "summary.json").read_text())
    out["summary"] = {k: v for k, v in summary.items() if k not in TIMING | {"run_dir"}}
    out["config"] = (run / "config.toml").read_text().replace(str(run.parents[1]), "OUT")
    ckpt = load_checkpoint(run / FINAL)
    out["best"], out["recent"] = ckpt["best"], ckpt["recent"]
    return out


def small_cfg(tmp_path, *more):
    return load_config("reach_ppo", [*SMALL, f'run.out_dir="{tmp_path}"', *more])


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_a_run_writes_its_results_and_refuses_to_overwrite_them(tmp_path):
    cfg = small_cfg(tmp_path)
    summary = train(cfg, progress=False)
    run = Path(summary["run_dir"])
    assert summary["agent_steps"] >= 6000
    for name in ("config.toml", "episodes.csv", "updates.csv", "summary.json", LATEST, FINAL):
        assert (run / name).exists(), name
    assert list((run / "tb").iterdir()), "no TensorBoard events"
    eps = rows(run / "episodes.csv")
    assert {"update", "agent_step", "env", "reward", "length", "arrivals"} <= set(eps[0])
    assert len(rows(run / "updates.csv")) == summary["updates"]
    assert load_config(run / "config.toml") == cfg  # the recorded config reproduces the run
    with pytest.raises(RunExistsError, match="--resume"):
        train(cfg, progress=False)
    train(cfg, progress=False, overwrite=True)


def test_killed_run_resumes_to_the_same_result_as_an_uninterrupted_one(tmp_path):
    args = [
        *SMALL,
        "env.num_envs=16",
        "run.total_agent_steps=100000",
        "run.checkpoint_every=3",
        "run.tensorboard=false",
    ]
    sets = [x for a in args for x in ("--set", a)]

    def cli(out, *extra):
        cmd = [
            sys.executable,
            "-m",
            "swarmdrl.cli",
            "train",
            "reach_ppo",
            *sets,
            "--set",
            f'run.out_dir="{out}"',
            "--no-progress",
            *extra,
        ]
        return cmd

    run_a = tmp_path / "a" / "reach-ppo" / "seed_0"
    proc = subprocess.Popen(cli(tmp_path / "a"), stdout=subprocess.DEVNULL)
    deadline = time.time() + 120

    def past_checkpoint():  # rows logged after the checkpoint must be discarded on resume
        updates = run_a / "updates.csv"
        return (run_a / LATEST).exists() and len(updates.read_text().splitlines()) >= 5

    while not past_checkpoint() and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (run_a / "summary.json").exists(), "the run finished before it was killed"
    killed_at = load_checkpoint(run_a / LATEST)["ppo"]["agent_steps"]
    assert 0 < killed_at < 100_000
    subprocess.run(cli(tmp_path / "a", "--resume"), check=True, stdout=subprocess.DEVNULL)
    subprocess.run(cli(tmp_path / "b"), check=True, stdout=subprocess.DEVNULL)
    run_b = tmp_path / "b" / "reach-ppo" / "seed_0"

    a, b = (json.loads((r / "summary.json").read_text()) for r in (run_a, run_b))
    assert a["agent_steps"] == b["agent_steps"] and a["updates"] == b["updates"]
    # every episode identical (env state, RNGs and optimiser were restored exactly), and
    # every output byte for byte but for timing columns (summary, best score included)
    assert (run_a / "episodes.csv").read_bytes() == (run_b / "episodes.csv").read_bytes()
    assert comparable(run_a) == comparable(run_b)
    pa, pb = (load_checkpoint(r / FINAL)["ppo"]["policy"] for r in (run_a, run_b))
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    result = evaluate_run(run_a, episodes=8)
    assert result["metrics"]["arrivals"]["mean"] > 2  # a working policy (random: ~0.5)
    # a saved evaluation is reused only when it is the same evaluation: committed runs
    # keep their results, not their checkpoints
    (run_a / FINAL).unlink()
    assert evaluate_run(run_a, episodes=8, reuse=True)["metrics"] == result["metrics"]
    for changed in ({"episodes": 9}, {"deterministic": False}, {"env_params": {"goal": 1}}):
        with pytest.raises(FileNotFoundError):
            evaluate_run(run_a, **{"episodes": 8, **changed}, reuse=True)


def test_latest_every_s_writes_latest_less_often_and_changes_no_result(tmp_path, monkeypatch):
    from swarmdrl.experiments import train as train_module

    written = []
    save = train_module.save_checkpoint

    def counting(path, state):
        written.append(Path(path).name)
        save(path, state)

    monkeypatch.setattr(train_module, "save_checkpoint", counting)
    runs, latest_writes = {}, {}
    for every in (0, 3600):
        written.clear()
        cfg = small_cfg(
            tmp_path / str(every), "run.tensorboard=false", f"run.latest_every_s={every}"
        )
        runs[every] = train(cfg, progress=False)["run_dir"]
        latest_writes[every] = written.count("latest.pt")
    updates = json.loads((Path(runs[0]) / "summary.json").read_text())["updates"]
    assert latest_writes[0] == updates // 2 + 1  # every checkpoint (checkpoint_every=2), the end
    assert latest_writes[3600] == 2  # the first checkpoint, and the end

    def outputs(run):  # all but the config's latest_every_s line
        out = comparable(Path(run))
        lines = out["config"].splitlines()
        return {**out, "config": [x for x in lines if not x.startswith("latest_every_s")]}

    assert outputs(runs[0]) == outputs(runs[3600])
    # where latest.pt is written decides nothing: a resume may change it
    cfg = small_cfg(tmp_path / "0", "run.tensorboard=false", "run.latest_every_s=60")
    train(cfg, resume=True, progress=False)


def test_seed_runner_runs_seeds_in_processes_and_aggregates(tmp_path):
    cfg = small_cfg(tmp_path, "run.seeds=2", "run.workers=2", "run.tensorboard=false")
    summaries, report = run_seeds(cfg, progress=False)
    assert [s["seed"] for s in summaries] == [0, 1]
    assert summaries[0]["final"] != summaries[1]["final"]  # seeds really differ
    for name in ("curves.png", "curves.csv", "summary.csv", "summary.md"):
        assert (report / name).stat().st_size > 0
    summary = rows(report / "summary.csv")
    assert summary[0]["seeds"] == "2" and float(summary[0]["arrivals_std"]) >= 0
    assert "| reach-ppo | 2 |" in (report / "summary.md").read_text()


def test_report_compares_several_groups(tmp_path):
    for lr in ("1e-3", "1e-4"):
        train(small_cfg(tmp_path, f"run.name=lr{lr}", "run.tensorboard=false"), progress=False)
    out = write_report([tmp_path / "lr1e-3", tmp_path / "lr1e-4" / "seed_0"], tmp_path / "cmp")
    groups = [r["group"] for r in rows(out / "summary.csv")]
    assert groups == ["lr1e-3", "seed_0"]
    curve = [r for r in rows(out / "curves.csv") if r["metric"] == "reward"]
    assert len(curve) == 2 * 50


def test_a_study_reports_the_seeds_its_command_names(tmp_path):
    # `--seeds 2 --set run.seed=1` trains seeds 1 and 2: the report takes those, not
    # whichever seeds finished first in the folder (seed 0 here)
    train(small_cfg(tmp_path, "run.tensorboard=false"), progress=False)
    cfg = small_cfg(tmp_path, "run.tensorboard=false", "run.seed=1", "run.seeds=2")
    run_seeds(cfg, progress=False)
    runs = finished_seeds(cfg, 2)
    assert [r.name for r in runs] == ["seed_1", "seed_2"]
    (runs[1] / "summary.json").unlink()  # seed 2 still training: left out
    assert [r.name for r in finished_seeds(cfg, 2)] == ["seed_1"]
    out = write_report({"named": finished_seeds(cfg, 2)}, tmp_path / "named")
    assert [(r["group"], r["seeds"]) for r in rows(out / "summary.csv")] == [("named", "1")]
    with pytest.raises(FileNotFoundError, match="no runs"):
        write_report({"none": finished_seeds(cfg, 0)}, tmp_path / "none")


def test_find_runs_lists_seeds_in_numeric_order(tmp_path):
    for seed in (10, 2, 0):
        (tmp_path / f"seed_{seed}").mkdir()
        (tmp_path / f"seed_{seed}" / "episodes.csv").write_text("episode\n")
    assert [r.name for r in find_runs(tmp_path)] == ["seed_0", "seed_2", "seed_10"]


def test_cli_train_eval_report_bench(tmp_path, capsys):
    sets = [x for a in [*SMALL, f'run.out_dir="{tmp_path}"'] for x in ("--set", a)]
    assert main(["train", "reach_ppo", *sets, "--no-progress"]) == 0
    run = tmp_path / "reach-ppo" / "seed_0"
    assert main(["eval", str(run), "--episodes", "5", "--json"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out[out.rindex('{\n  "run_dir"') :])["episodes"] == 5
    assert (run / "eval_final.json").exists()
    assert main(["report", str(run.parent)]) == 0
    assert (run.parent / "report" / "curves.png").exists()
    capsys.readouterr()
    assert main(["bench", "reach", "--envs", "4", "--steps", "50", "--json"]) == 0
    bench = json.loads(capsys.readouterr().out)
    assert {"agent_steps_per_s", "env_steps_per_s", "num_envs", "num_agents"} <= set(bench)
    assert bench["num_envs"] == 4 and bench["num_agents"] == 8
    assert main(["train", "reach_ppo", "--set", "ppo.lrr=1"]) == 2
    assert "did you mean 'lr'" in capsys.readouterr().err
    assert main(["train", "reach_ppo", *sets]) == 2  # exists: refuses, loses nothing
    assert "--resume" in capsys.readouterr().err
    assert main(["envs"]) == 0 and "num_agents" in capsys.readouterr().out


def test_cli_entry_point_is_installed():
    out = subprocess.run(["swarmdrl", "--help"], capture_output=True, text=True, env=os.environ)
    assert out.returncode == 0 and "train" in out.stdout


def summary_steps(run: Path) -> int:
    return json.loads((run / "summary.json").read_text())["agent_steps"]


def tensorboard_points(run: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag's (step, value) points as TensorBoard shows them (purges applied)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    return {t: [(e.step, e.value) for e in acc.Scalars(t)] for t in acc.Tags()["scalars"]}


def test_a_run_crashed_and_resumed_several_times_reproduces_every_file(tmp_path):
    """What the README promises of a resumed run, file by file: CSV files byte for byte but
    the timing column, summary.json and config.toml equal but for timing, checkpoints equal
    in content but for wall_s, every TensorBoard tag one point per update with the
    uninterrupted run's values (the timing tag's steps only), the same files, and
    progress.json only a progress view."""
    crash_after = {5, 9, 14}  # updates; checkpoints every 2, so each loses logged updates

    def crash(learner, run_dir, episodes):
        if learner.updates in crash_after:
            crash_after.remove(learner.updates)
            raise RuntimeError("killed")  # after the update was logged, as a SIGKILL would

    cfg_a, cfg_b = small_cfg(tmp_path / "a"), small_cfg(tmp_path / "b")
    for _ in range(3):
        with pytest.raises(RuntimeError, match="killed"):
            train(cfg_a, progress=False, resume=True, callback=crash)
    run_a = Path(train(cfg_a, progress=False, resume=True, callback=crash)["run_dir"])
    run_b = Path(train(cfg_b, progress=False)["run_dir"])
    updates = len(rows(run_b / "updates.csv"))
    assert updates > 14
    files = {p.relative_to(run_b).as_posix() for p in run_b.rglob("*") if p.is_file()}
    assert {
        p.relative_to(run_a).as_posix()
        for p in run_a.rglob("*")
        if p.is_file()
        if not p.name.startswith("events.")
    } == {f for f in files if "events." not in f}
    assert comparable(run_a) == comparable(run_b)  # CSV, summary, config
    # progress.json is a progress view, written at most once a second: only its budget
    pa, pb = (json.loads((r / "progress.json").read_text()) for r in (run_a, run_b))
    assert pa["total"] == pb["total"] and 0 < pa["agent_steps"] <= summary_steps(run_a)
    for name in (FINAL, LATEST, BEST):
        ca, cb = (load_checkpoint(r / name) for r in (run_a, run_b))
        assert ca.pop("wall_s") > 0 and cb.pop("wall_s") > 0
        # tensors print their values; the config names its out_dir
        text_a, text_b = (
            repr(c).replace(str(r.parents[1]), "OUT") for c, r in ((ca, run_a), (cb, run_b))
        )
        assert text_a == text_b, name
    ta, tb = tensorboard_points(run_a), tensorboard_points(run_b)
    assert set(ta) == set(tb) and "train/samples_per_s" in ta
    for tag in tb:
        assert len(ta[tag]) == len({s for s, _ in ta[tag]}), f"{tag}: a step twice"
        if tag == "train/samples_per_s":
            assert [s for s, _ in ta[tag]] == [s for s, _ in tb[tag]]
        else:
            assert ta[tag] == tb[tag], tag
    assert len(ta["train/explained_var"]) == updates


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_stops_a_run_at_once_with_a_checkpoint_and_resume_ends_as_uninterrupted(
    tmp_path, sig
):
    def press_ctrl_c(learner, run_dir, episodes):  # in this process: the single-run path
        if learner.updates == 3:
            os.kill(os.getpid(), sig)

    cfg = small_cfg(tmp_path / "a", "run.tensorboard=false")
    with pytest.raises(Interrupted, match=r"stopped at \d+ agent-steps, checkpoint saved"):
        train(cfg, progress=False, callback=press_ctrl_c)
    run_a = tmp_path / "a" / "reach-ppo" / "seed_0"
    stopped = load_checkpoint(run_a / LATEST)
    assert stopped["ppo"]["updates"] == 3  # not a periodic one (2, 4)
    train(cfg, progress=False, resume=True)
    text = (run_a / "summary.json").read_text()
    assert json.loads(text)["wall_time_s"] > stopped["wall_s"] > 0  # both processes' time
    assert str(tmp_path) not in text  # no path: a run folder may be moved
    run_b = Path(
        train(small_cfg(tmp_path / "b", "run.tensorboard=false"), progress=False)["run_dir"]
    )
    assert comparable(run_a) == comparable(run_b)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_stops_the_seed_runner_and_nothing_new_starts(tmp_path, sig):
    """One SIGINT (Ctrl-C) or SIGTERM (`kill PID`) to `swarmdrl train --seeds 3` over two
    worker processes: both running seeds save a checkpoint, the third never starts, no
    worker outlives the driver, and the printed command resumes."""
    # a budget of ~60 updates: a seed must not finish before the other has started
    # and passed a checkpoint, even when a loaded machine starts one worker late
    budget = 64_000
    args = [
        *SMALL,
        "env.num_envs=8",
        f"run.total_agent_steps={budget}",
        "run.checkpoint_every=3",
        "run.tensorboard=false",
        "run.workers=2",
        f'run.out_dir="{tmp_path}"',
    ]
    argv = [
        "train",
        "reach_ppo",
        *[x for a in args for x in ("--set", a)],
        "--seeds",
        "3",
        "--no-progress",
    ]
    cmd = [sys.executable, "-m", "swarmdrl.cli"]
    proc = subprocess.Popen(
        [*cmd, *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    runs = [tmp_path / "reach-ppo" / f"seed_{s}" for s in range(3)]

    def both_past_a_checkpoint():
        updates = [r / "updates.csv" for r in runs[:2]]
        return all(u.exists() and len(u.read_text().splitlines()) >= 5 for u in updates)

    deadline = time.time() + 120
    while not both_past_a_checkpoint() and time.time() < deadline:
        time.sleep(0.01)
    workers = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    proc.send_signal(sig)
    t0 = time.time()
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert time.time() - t0 < 15, "did not stop at once"
    while any(Path(f"/proc/{w}").exists() for w in workers) and time.time() < t0 + 20:
        time.sleep(0.05)  # multiprocessing's resource tracker ends soon after its driver
    assert not [w for w in workers if Path(f"/proc/{w}").exists()], "a worker outlived the driver"
    assert not runs[2].exists(), "a new trial started after Ctrl-C"
    for run in runs[:2]:
        assert not (run / "summary.json").exists()
        assert 0 < load_checkpoint(run / LATEST)["ppo"]["agent_steps"] < budget
    assert "Traceback" not in err
    resume = err.strip().splitlines()[-1].removeprefix("to continue: swarmdrl ")
    assert resume.endswith("--resume")
    subprocess.run([*cmd, *shlex.split(resume)], check=True, stdout=subprocess.DEVNULL)
    cfg = load_config("reach_ppo", [*args, "run.seeds=3", f'run.out_dir="{tmp_path / "b"}"'])
    run_b = Path(train(cfg, progress=False)["run_dir"])
    assert comparable(runs[0]) == comparable(run_b)


@pytest.mark.parametrize("how", ["background", "nohup"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_run_started_in_the_background_stops_cleanly_on_a_signal(tmp_path, how, sig):
    """`cmd &` in a script (or under nohup) inherits SIGINT ignored: the run must not take
    itself for a worker. `kill PID` / `kill -INT PID` stop it with a checkpoint, the
    resume hint, and exit code 130."""
    args = [
        *SMALL,
        "run.total_agent_steps=200000",
        "run.tensorboard=false",
        f'run.out_dir="{tmp_path}"',
    ]
    cmd = shlex.join(
        [
            sys.executable,
            "-m",
            "swarmdrl.cli",
            "train",
            "reach_ppo",
            *[x for a in args for x in ("--set", a)],
            "--no-progress",
        ]
    )
    log = tmp_path / "log.txt"
    prefix = "nohup " if how == "nohup" else ""
    script = f"{prefix}{cmd} > {log} 2>&1 & echo $!; wait $!; echo rc=$? >> {log}"
    shell = subprocess.Popen(["sh", "-c", script], stdout=subprocess.PIPE, text=True)
    pid = int(shell.stdout.readline())
    run = tmp_path / "reach-ppo" / "seed_0"
    deadline = time.time() + 120
    while not (run / LATEST).exists() and time.time() < deadline:
        time.sleep(0.05)
    os.kill(pid, sig)
    shell.wait(timeout=60)
    text = log.read_text()
    assert "rc=130" in text and "checkpoint saved" in text and "--resume" in text, text
    assert 0 < load_checkpoint(run / LATEST)["ppo"]["agent_steps"] < 200_000
