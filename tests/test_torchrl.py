"""The TorchRL environment over the batched protocol (``swarmdrl.envs.torchrl``) and the
BenchMARL task on it (``swarmdrl.envs.benchmarl``): specs on every environment, the same
trajectories as our own loop, seeding, agents that leave, partial resets, the Safety
Check's executed actions, and BenchMARL's MAPPO / IPPO training for a few thousand frames."""

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, MultiCategorical, Unbounded
from torchrl.envs.utils import check_env_specs

from swarmdrl.envs import make, make_torchrl, registered
from swarmdrl.envs.core import obs_map
from swarmdrl.envs.torchrl import TorchRLEnv, zero_inactive

# small and short; every registered environment must be here
ENVS = {
    "merge-v0": {"obs": "ttc", "safety": 3.0, "max_steps": 8},
    "reach-v0": {"num_agents": 3, "max_steps": 6},
    "walljump-v0": {"num_agents": 3, "arrivals_to_finish": 1, "max_steps": 8},
    "roundtrip-v0": {"num_agents": 3, "image_size": 16, "max_steps": 6},
}


def test_every_registered_environment_is_checked():
    assert sorted(ENVS) == registered()


@pytest.mark.parametrize("discrete_actions", [False, True])
@pytest.mark.parametrize("name", list(ENVS))
def test_check_env_specs_passes_and_specs_are_exact(name, discrete_actions):
    env = make_torchrl(name, num_envs=2, seed=0, discrete_actions=discrete_actions, **ENVS[name])
    check_env_specs(env, seed=0, break_when_any_done="both")
    E, N = 2, env.env.num_agents
    space, spec = env.env.observation_space, env.observation_spec["agents", "observation"]
    boxes = space.spaces if hasattr(space, "spaces") else {None: space}
    for key, box in boxes.items():
        leaf = spec if key is None else spec[key]
        assert leaf.shape == (E, N, *box.shape)
        assert leaf.dtype == torch.from_numpy(np.zeros(0, box.dtype)).dtype
        if np.isfinite(box.low).all():
            assert isinstance(leaf, Bounded)
            assert torch.equal(leaf.space.low[0, 0], torch.as_tensor(box.low))
            assert torch.equal(leaf.space.high[0, 0], torch.as_tensor(box.high))
        else:
            assert isinstance(leaf, Unbounded)
    assert isinstance(spec, Composite) == (None not in boxes)
    action = env.action_spec["agents", "action"]
    nvec = [int(n) for n in env.env.action_space.nvec]
    if discrete_actions:
        assert action.shape == (E, N) and action.space.n == np.prod(nvec)
    else:
        assert isinstance(action, MultiCategorical) and action.shape == (E, N, len(nvec))
        assert action.nvec[0, 0].tolist() == nvec
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec["agents", key].shape == (E, N, 1)
        assert env.full_done_spec[key].shape == (E, 1)
    assert env.observation_spec["agents", "mask"].shape == (E, N)


def run_both(name, params, steps, discrete_actions=False, num_envs=3, seed=1):
    """The same random actions through TorchRL's ``step_and_maybe_reset`` and through our
    own loop on a twin environment; yields ``(torchrl step, next td, our step's outputs,
    our active mask before and after)`` per step."""
    env = make_torchrl(
        name,
        num_envs=num_envs,
        seed=seed,
        discrete_actions=discrete_actions,
        metrics=("reward", "length"),
        **params,
    )
    ours = make(name, num_envs=num_envs, seed=seed, **params)
    td = env.reset()
    obs = obs_map(np.copy, ours.reset()[0])
    torch.manual_seed(0)
    for _ in range(steps):
        td = env.rand_action(td)
        a = td["agents", "action"].numpy()
        branches = np.stack(np.unravel_index(a, env._nvec), -1) if discrete_actions else a
        was_active = ours.active.copy()
        out = ours.step(branches)
        step, td = env.step_and_maybe_reset(td)
        yield step, td, obs, out, was_active, ours.active.copy()
        obs = obs_map(np.copy, out[0])  # the round trip's image is overwritten next step


def as_np(x):
    return x.numpy() if isinstance(x, torch.Tensor) else {k: v.numpy() for k, v in x.items()}


def equal_obs(a, b):
    a, b = as_np(a), b
    if isinstance(a, dict):
        return all(np.array_equal(a[k], b[k]) for k in b)
    return np.array_equal(a, b)


@pytest.mark.parametrize(
    ("name", "discrete_actions"),
    [("merge-v0", False), ("reach-v0", False), ("walljump-v0", True), ("roundtrip-v0", False)],
)
def test_trajectories_are_our_loops_with_the_auto_reset_mapped_onto_reset(name, discrete_actions):
    episodes = 0
    for step, nxt, obs, out, was_active, active in run_both(name, ENVS[name], 20, discrete_actions):
        new_obs, reward, term, trunc, info = out
        ended = info.get("_episode", np.zeros(len(reward), bool))
        # acted on our observation (agents gone: zeros), saw the finished episode's last
        assert equal_obs(step["agents", "observation"], zero_inactive(obs, was_active))
        assert np.array_equal(step["agents", "mask"].numpy(), was_active)
        last = info["final_obs"] if ended.any() else new_obs
        assert equal_obs(step["next", "agents", "observation"], zero_inactive(last, was_active))
        assert equal_obs(nxt["agents", "observation"], zero_inactive(new_obs, active))
        assert np.array_equal(nxt["agents", "mask"].numpy(), active)
        assert not nxt["done"].any() and not nxt["agents", "done"][torch.from_numpy(active)].any()
        assert np.array_equal(step["next", "agents", "reward"].numpy()[..., 0], reward)
        assert np.array_equal(step["next", "done"].numpy()[:, 0], ended)
        done = step["next", "agents", "done"].numpy()[..., 0]
        assert np.array_equal(done, ~active | ended[:, None])
        assert (step["next", "agents", "terminated"].numpy()[..., 0] >= term).all()
        assert (step["next", "agents", "truncated"].numpy()[..., 0] >= trunc).all()
        for k in ("reward", "length"):
            got = step["next", "episode_metrics", k].numpy()
            assert (
                np.allclose(got[ended], info["episode_metrics"][k][ended])
                if ended.any()
                else not got.any()
            )
        episodes += int(ended.sum())
    assert episodes > 0, "no episode ended: the test saw no auto-reset"


def rollout(env, seed, steps=12):
    env.set_seed(seed)
    torch.manual_seed(seed)
    return env.rollout(steps, break_when_any_done=False)


def test_seeded_rollouts_repeat_and_other_seeds_differ():
    params = ENVS["merge-v0"]
    a, b = (make_torchrl("merge", num_envs=2, seed=None, **params) for _ in range(2))
    first, again = rollout(a, 5), rollout(b, 5)
    assert (first == again).all()
    assert (rollout(a, 5) == first).all(), "set_seed restarts the same episodes"
    other = rollout(b, 6)
    assert not torch.equal(other["agents", "observation"], first["agents", "observation"])


def test_agents_that_leave_stay_done_masked_and_zeroed_until_their_episode_ends():
    # reach: agents leave when they reach their targets, episodes end at max_steps or
    # when all are in
    env = make_torchrl("reach", num_envs=4, seed=0, num_agents=4, max_steps=30)
    data = rollout(env, 0, 60)
    nxt = data["next"]
    gone = ~nxt["agents", "mask"]  # left by the end of the step, or the episode ended
    ended = nxt["done"][..., 0]
    departed = ~data["agents", "mask"]  # had left before the step
    assert (departed & ~ended[..., None]).any(), "no agent left in mid-episode"
    done = nxt["agents", "done"][..., 0]
    assert done[gone].all() and not done[~gone].any()
    assert nxt["agents", "terminated"][..., 0][departed].all()
    assert not nxt["agents", "truncated"][..., 0][departed].any()
    assert (nxt["agents", "reward"][..., 0][departed] == 0).all()
    assert (nxt["agents", "observation"][departed] == 0).all()
    # once gone, still gone at every later step of the same episode
    for e in range(4):
        for t in range(59):
            if not ended[e, t]:
                assert (gone[e, t + 1] >= gone[e, t]).all()
    # each step's agents acting are the last step's agents still there (after a reset: all)
    acting = data["agents", "mask"]
    assert torch.equal(acting[:, 1:], ~gone[:, :-1] | ended[:, :-1, None])
    assert acting[:, 0].all()


def test_a_partial_reset_restarts_exactly_the_masked_environments():
    params = {"num_agents": 3, "max_steps": 50}
    env = make_torchrl("reach", num_envs=3, seed=2, **params)
    twin = make("reach", num_envs=3, seed=2, **params)
    td = env.reset()
    twin.reset()
    rng = np.random.default_rng(0)
    for t in range(8):
        a = twin.sample_actions(rng)
        td["agents", "action"] = torch.from_numpy(a)
        obs = twin.step(a)[0]
        td = env.step(td)["next"]
        if t == 3:  # restart env 1 alone, in mid-episode
            td["_reset"] = torch.tensor([[False], [True], [False]])
            before = td["agents", "observation"].clone()
            td = env.reset(td)
            first = twin.reset_envs(np.array([1]))
            obs = obs.copy()
            obs[1] = first
            assert torch.equal(td["agents", "observation"][[0, 2]], before[[0, 2]])
            assert not torch.equal(td["agents", "observation"][1], before[1])
        assert np.array_equal(td["agents", "observation"].numpy(), obs)
        assert np.array_equal(td["agents", "mask"].numpy(), twin.active)


def test_the_safety_checks_executed_actions_are_reported_beside_the_proposals():
    env = make_torchrl("merge", num_envs=4, seed=0, obs="ttc", safety=3.0, max_steps=30)
    data = rollout(env, 0, 30)
    proposed, mask = data["agents", "action"][..., 0], data["agents", "mask"]
    executed = data["next", "agents", "info", "executed_action"][..., 0]
    replaced = data["next", "agents", "info", "action_replaced"][..., 0]
    assert replaced.any(), "random lane changes: the check replaced none in 30 steps"
    assert not replaced[~mask].any()
    kept = mask & ~replaced
    assert torch.equal(executed[kept], proposed[kept])
    assert (executed[replaced] != proposed[replaced]).all()


def test_unsupported_next_step_auto_reset_is_refused():
    with pytest.raises(ValueError, match="same_step"):
        TorchRLEnv(make("gym:CartPole-v1", num_envs=2))


def test_reset_output_is_not_the_environments_buffer():
    env = make_torchrl("reach", num_envs=2, seed=0, num_agents=3, max_steps=5)
    td = env.reset()
    kept = td["agents", "observation"].clone()
    env.step(env.rand_action(td))
    assert torch.equal(td["agents", "observation"], kept)
    assert isinstance(td, TensorDict)


# -- BenchMARL ------------------------------------------------------------------------------
TASK_PARAMS = {  # small versions of each task's environment
    "MERGE_SIMPLE": {"max_steps": 8},
    "MERGE_SIMPLE_SAFETY": {"max_steps": 8},
    "MERGE_HARD": {"max_steps": 8},
    "MERGE_HARD_SAFETY": {"max_steps": 8},
    "WALLJUMP": ENVS["walljump-v0"],
    "ROUNDTRIP": ENVS["roundtrip-v0"],
}


@pytest.mark.parametrize("name", list(TASK_PARAMS))
def test_each_benchmarl_task_gives_flat_observations_within_its_specs(name):
    from torchrl.envs import Compose, TransformedEnv

    from swarmdrl.envs.benchmarl import SwarmTask

    task = SwarmTask[name].get_task({"params": TASK_PARAMS[name]})
    base = task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")()
    env = TransformedEnv(base, Compose(*task.get_env_transforms(base)))
    check_env_specs(env, seed=0)
    N = base.env.num_agents
    spec = task.observation_spec(env)["agents", "observation"]
    for leaf in spec.values(True, True) if isinstance(spec, Composite) else [spec]:
        assert len(leaf.shape) == 2 and leaf.shape[0] == N, leaf.shape
        assert leaf.dtype == torch.float32
    assert task.group_map(env) == {"agents": [f"agent_{i}" for i in range(N)]}
    assert task.max_steps(env) == base.env.p.max_steps
    assert task.action_spec(env)["agents", "action"].shape == (N,)


@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_benchmarl_trains_on_the_merge_task_with_the_safety_check(algorithm, tmp_path):
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from swarmdrl.envs.benchmarl import SwarmTask

    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames, cfg.on_policy_collected_frames_per_batch = 2000, 1000
    cfg.on_policy_n_envs_per_worker, cfg.on_policy_n_minibatch_iters = 8, 2
    cfg.on_policy_minibatch_size = 250
    cfg.evaluation, cfg.evaluation_interval, cfg.evaluation_episodes = True, 1000, 2
    cfg.loggers, cfg.render, cfg.create_json, cfg.save_folder = ["csv"], False, False, tmp_path
    algo = (MappoConfig if algorithm == "mappo" else IppoConfig).get_from_yaml()
    task = SwarmTask.MERGE_SIMPLE_SAFETY.get_task({"params": {"max_steps": 20}})
    exp = Experiment(
        task=task,
        algorithm_config=algo,
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=cfg,
    )
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.total_frames == 2000 and exp.n_iters_performed == 2
    assert any(not torch.equal(a, b) for a, b in zip(before, exp.policy.parameters(), strict=True))
    logged = {p.stem: p for p in tmp_path.rglob("*.csv")}
    for metric in ("arrivals", "collisions", "speed", "replaced"):  # our episode metrics
        rows = logged[f"collection_swarmdrl_{metric}"].read_text().split()
        assert rows and all(np.isfinite(float(r.split(",")[1])) for r in rows)
    assert "eval_reward_episode_reward_mean" in logged


def test_a_torchrl_policy_runs_in_our_evaluation_loop():
    from swarmdrl.experiments.evaluate import evaluate

    env = make_torchrl("walljump", num_envs=2, seed=0, discrete_actions=True, **ENVS["walljump-v0"])
    seen = []

    def policy(td):  # action 7 everywhere: branches (0, 1, 0, 1) of nvec (3, 3, 3, 2)
        seen.append(td["agents", "observation"].clone())
        td["agents", "action"] = torch.full(td["agents", "mask"].shape, 7)
        return td

    act = env.protocol_policy(policy)
    obs, _ = env.env.reset(seed=0)
    assert act(obs).tolist() == [[[0, 1, 0, 1]] * 3] * 2
    assert torch.equal(seen[0], torch.from_numpy(obs))
    rows = evaluate(act, env.env, episodes=2, seed=0)
    assert len(rows) == 2 and all(r["length"] <= 8 for r in rows)


def test_a_metric_the_environment_does_not_report_is_named():
    env = make_torchrl("reach", num_envs=1, seed=0, num_agents=3, max_steps=2, metrics=("speed",))
    td = env.reset()
    with pytest.raises(ValueError, match=r"reports no \['speed'\].*'arrivals'"):
        for _ in range(3):
            td = env.step_and_maybe_reset(env.rand_action(td))[1]
