import os
import tomllib

import pytest

from swarmdrl.experiments.config import (
    apply_overrides,
    config_from_dict,
    load_config,
    packaged_configs,
    to_toml,
)
from swarmdrl.validation import ConfigError


def write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text,message",
    [
        ("[ppo]\nlrr = 0.1\n", r"ppo: unknown key 'lrr'; did you mean 'lr'\?.*valid keys"),
        ("[rnu]\nseed = 1\n", r"config: unknown key 'rnu'; did you mean 'run'\?"),
        ("[ppo]\nlr = -1.0\n", r"ppo\.lr: got -1\.0, allowed: > 0"),
        ("[ppo]\ngamma = 1.5\n", r"ppo\.gamma: got 1\.5, allowed: >= 0 and <= 1"),
        ("[ppo]\nepochs = 'four'\n", r"ppo\.epochs: got 'four' \(str\), allowed: an integer"),
        (
            "[ppo]\nactivation = 'gelu'\n",
            r"ppo\.activation: got 'gelu', allowed: one of 'tanh', 'relu'",
        ),
        ("[ppo]\nhidden = [64, true]\n", r"ppo\.hidden\[1\]: .*allowed: an integer"),
        ("[run]\ndevice = 'gpu'\n", r"run\.device: got 'gpu', allowed: 'cpu', 'cuda', 'cuda:N'"),
        ("[env]\nname = 'rech'\n", r"unknown environment 'rech'; did you mean 'reach-v0'"),
        (
            "[env]\nparams = { speeed = 2.0 }\n",
            r"env\.params: unknown key 'speeed'; did you mean 'speed'",
        ),
        ("[env]\nnum_envs = 0\n", r"env\.num_envs: got 0, allowed: >= 1"),
        ("[ppo\n", r"not valid TOML"),
    ],
)
def test_bad_configs_fail_with_a_message_naming_the_field(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_overrides_are_parsed_as_toml_values(tmp_path):
    cfg = load_config(
        write(tmp_path, "[run]\nname = 'x'\n"),
        [
            "ppo.lr=1e-3",
            "ppo.hidden=[32, 32]",
            "env.params.num_agents=4",
            "run.name=y",
            "run.total_agent_steps=2e5",
            "ppo.norm_adv=false",
        ],
    )
    assert cfg.ppo.lr == 1e-3 and cfg.ppo.hidden == [32, 32] and cfg.ppo.norm_adv is False
    assert cfg.env.params == {"num_agents": 4} and cfg.run.name == "y"
    assert cfg.run.total_agent_steps == 200_000 and isinstance(cfg.run.total_agent_steps, int)
    with pytest.raises(ConfigError, match="expected key=value"):
        apply_overrides({}, ["ppo.lr"])


def test_env_name_is_resolved_to_its_version_and_config_round_trips():
    cfg = config_from_dict({"env": {"name": "reach", "params": {"num_agents": 3}}})
    assert cfg.env.name == "reach-v0"
    again = config_from_dict(tomllib.loads(to_toml(cfg.to_dict())))
    assert again == cfg


@pytest.mark.parametrize("name", packaged_configs())
def test_packaged_configs_load(name):
    assert load_config(name).run.total_agent_steps > 0


def test_unknown_config_name_lists_packaged_configs():
    with pytest.raises(ConfigError, match="packaged: .*reach_ppo"):
        load_config("no_such_config")


def test_configs_lists_each_packaged_config_with_what_it_is_for(capsys):
    from swarmdrl.cli import main

    assert main(["configs"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    named = [line for line in lines if not line.startswith(" ")]
    assert [line.split()[0] for line in named] == packaged_configs()
    reach = next(line for line in lines if line.startswith("reach_ppo "))
    assert "Shared-policy PPO on the built-in reach-v0 swarm task" in reach
    assert all(len(line) < 130 for line in lines)
    # whole sentences, wrapped, never cut with "..." ("Fig. 5.5" does not end one)
    assert "..." not in out and "the Fig. 5.5 network" in " ".join(out.split())


def test_workers_default_to_the_cores_the_process_may_use_and_the_header_says_so():
    import subprocess
    import sys

    code = (
        "import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
        "from swarmdrl.experiments.config import load_config; "
        "from swarmdrl.thesis.base import Request; from swarmdrl.thesis.registry import machine; "
        "print(load_config('reach_ppo').run.workers, Request().workers); print(machine())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    workers, header = out.stdout.splitlines()
    assert workers == "1 1"  # as under `taskset -c 0`
    if (os.cpu_count() or 1) > 1:
        assert "(1 usable by this process)" in header


def test_env_config_keeps_its_typed_params_and_make_takes_them():
    from swarmdrl.envs import make

    cfg = load_config("merge_ch4", ['env.params.task="hard"'])
    typed = cfg.env.typed
    assert typed is cfg.env.typed  # built once, at validation
    assert (typed.num_agents, typed.obstacle) == (8, True)  # the task's, filled in
    env = make(cfg.env.name, 2, 0, typed=typed)
    assert (env.num_envs, env.num_agents) == (2, 8)
    cfg.env.params["num_agents"] = 6  # changed since: built (and checked) again
    assert cfg.env.typed.num_agents == 6
    with pytest.raises(ConfigError, match="typed: got MergeParams and \\['safety'\\]"):
        make(cfg.env.name, 1, 0, typed=typed, safety=3.0)
