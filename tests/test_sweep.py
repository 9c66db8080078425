"""Grid sweeps: every point over seeds, one report ranking the points."""

import csv
import time

import pytest

from swarmdrl.cli import main
from swarmdrl.experiments.config import load_config
from swarmdrl.experiments.sweep import grid_points, parse_grid, point_name
from swarmdrl.validation import ConfigError
from tests.test_runs import SMALL


def test_a_sweep_trains_every_point_over_seeds_and_ranks_them(tmp_path, capsys):
    sets = [
        x
        for a in [*SMALL, "run.total_agent_steps=2000", "run.tensorboard=false"]
        for x in ("--set", a)
    ]
    argv = [
        "sweep",
        "reach_ppo",
        *sets,
        "--grid",
        "ppo.lr=[1e-3, 1e-4]",
        "--grid",
        "env.params.num_agents=[3, 4]",
        "--seeds",
        "2",
        "--out",
        str(tmp_path),
        "--executor",
        "serial",
        "--no-progress",
    ]
    assert main(argv) == 0
    points = sorted(p.name for p in tmp_path.iterdir() if p.name != "report")
    assert points == [
        "ppo.lr-0.0001_env.params.num_agents-3",
        "ppo.lr-0.0001_env.params.num_agents-4",
        "ppo.lr-0.001_env.params.num_agents-3",
        "ppo.lr-0.001_env.params.num_agents-4",
    ]
    run = tmp_path / "ppo.lr-0.0001_env.params.num_agents-4" / "seed_1"
    cfg = load_config(run / "config.toml")
    assert (cfg.ppo.lr, cfg.env.params["num_agents"], cfg.run.seed) == (1e-4, 4, 1)
    with open(tmp_path / "report" / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["rank"] for r in rows] == ["1", "2", "3", "4"]
    assert {r["point"] for r in rows} == set(points) and {r["seeds"] for r in rows} == {"2"}
    rewards = [float(r["reward_mean"]) for r in rows]
    assert rewards == sorted(rewards, reverse=True)
    groups = {r["group"] for r in csv.DictReader((tmp_path / "report" / "curves.csv").open())}
    assert groups == set(points)  # one curve group per point
    out = capsys.readouterr().out
    assert "| rank | ppo.lr | env.params.num_agents | seeds | final reward |" in out
    before = (tmp_path / "report" / "sweep.csv").read_text()
    t0 = time.perf_counter()
    assert main(argv) == 0  # started again: finished runs are reused, nothing retrained
    assert time.perf_counter() - t0 < 5
    assert (tmp_path / "report" / "sweep.csv").read_text() == before


def test_grid_parsing_and_point_names():
    grid = parse_grid(["ppo.lr=[1e-4, 3e-4]", 'env.name=["reach-v0"]', "ppo.hidden=[[64, 64]]"])
    points = grid_points(grid)
    assert len(points) == 2 and points[1] == {
        "ppo.lr": 3e-4,
        "env.name": "reach-v0",
        "ppo.hidden": [64, 64],
    }
    assert point_name(points[1]) == "ppo.lr-0.0003_env.name-reach-v0_ppo.hidden-64-64"
    for bad, message in [
        ("ppo.lr=1e-3", "a TOML list"),
        ("ppo.lr=[]", "a TOML list"),
        ("run.name=[1, 2]", "set by the sweep"),
    ]:
        with pytest.raises(ConfigError, match=message):
            parse_grid([bad])
    with pytest.raises(ConfigError, match="no --grid"):
        parse_grid([])


def test_a_bad_grid_key_fails_before_anything_runs(tmp_path, capsys):
    argv = ["sweep", "reach_ppo", "--grid", "ppo.lrr=[1, 2]", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "unknown key 'lrr'; did you mean 'lr'?" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
