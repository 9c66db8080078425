"""merge-v0: protocol on both backends; accounting, routes, dead-locks on highway-env's
objects; TTC features (tests/test_merge_fast.py checks the fast backend against it)."""

import json

import numpy as np
import pytest
from highway_env.vehicle.behavior import IDMVehicle
from pettingzoo.test import parallel_api_test

from swarmdrl.cli import main
from swarmdrl.envs import check_batched_env, make, make_pettingzoo
from swarmdrl.envs.merge.highway import PatientIDMVehicle
from swarmdrl.envs.merge.road import Placement

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)


def idle(env):
    return np.full((env.num_envs, env.num_agents, 1), IDLE)


@pytest.mark.parametrize("backend", ["fast", "highway"])
@pytest.mark.parametrize(
    "params",
    [
        {"obs": "kinematic"},
        {"obs": "ttc", "safety": 3.0},
        {"task": "hard", "obs": "ttc"},
        {"task": "hard", "obs": "ttc", "safety": 3.0, "safety_undecided": "current"},
    ],
)
def test_merge_follows_the_batched_protocol(params, backend):
    env = make("merge", num_envs=2, seed=0, backend=backend, **params)
    n = 8 if params.get("task") == "hard" else 4
    assert env.num_agents == n and env.action_space.nvec.tolist() == [5]
    shape = (16, 5) if params["obs"] == "kinematic" else (3, 3, 10)
    assert env.observation_space.shape == shape
    check_batched_env(env, steps=25)


@pytest.mark.parametrize("backend", ["fast", "highway"])
def test_merge_pettingzoo_form_passes_the_parallel_api_test(backend):
    env = make_pettingzoo("merge", seed=0, obs="ttc", safety=3.0, backend=backend)
    parallel_api_test(env, num_cycles=40)


def test_same_seed_same_episodes():
    def run(seed):
        env = make("merge", num_envs=2, seed=seed, obs="ttc", safety=3.0)
        rng = np.random.default_rng(0)
        out = [env.reset(seed=seed)[0]]
        for _ in range(12):
            obs, rew, *_ = env.step(env.sample_actions(rng))
            out += [obs, rew]
        return out

    a, b, c = run(3), run(3), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_each_av_crashes_arrives_or_misses_the_exit_on_its_own():
    env = make("merge", num_envs=1, seed=0, backend="highway", num_agents=3, num_evs=0)
    env.place(
        0,
        [
            Placement(("d", "e", 2), 20.0, 25.0),  # on the exit lane: arrives
            Placement(("b", "c", 2), 40.0, 25.0),  # merge lane, 36 m from its end
            Placement(("c", "d", 0), 100.0, 25.0),
        ],
        [],
    )
    sim = env.sim.sims[0]
    ret, ended, episode = np.zeros(3), {}, None
    for t in range(30):
        was = env.active[0].copy()
        _, rew, term, trunc, info = env.step(idle(env))
        assert not trunc.any()
        ret += rew[0]
        for i in np.flatnonzero(term[0]):
            ended[i] = (t, float(rew[0, i]))
            assert was[i]
            if "_episode" not in info:  # (else the environment has started anew)
                assert not env.active[0, i]
                assert sim.controlled_vehicles[i] not in sim.road.vehicles  # off the road
        assert (rew[0][~was] == 0).all()
        if "_episode" in info:
            episode = {k: v[0] for k, v in info["episode_metrics"].items()}
            break
    assert episode is not None and set(ended) == {0, 1, 2}
    assert ended[1][0] < 3 and ended[1][1] < -49  # crashed into the merge lane's end
    assert ended[0][1] > 99 and ended[2][1] < 1  # arrival rewarded, a miss is not
    assert ended[1][0] < ended[0][0] < ended[2][0]
    assert (episode["arrivals"], episode["collisions"], episode["missed"]) == (1, 1, 1)
    assert episode["reward"] == pytest.approx(ret.mean(), rel=1e-5)
    assert 24 < episode["speed"] < 26 and episode["replaced"] == 0


def test_environmental_vehicles_stay_on_the_highway_or_take_the_off_ramp_as_routed():
    env = make("merge", num_envs=1, seed=0, backend="highway", num_agents=1, num_evs=2)
    env.place(
        0,
        [Placement(("a", "b", 0), 0.0, 20.0)],
        [
            Placement(("c", "d", 0), 20.0, 25.0, exits=True),
            Placement(("c", "d", 1), 60.0, 25.0, exits=False),
        ],
    )
    sim = env.sim.sims[0]
    leaver, stayer = sim.road.vehicles[1:]
    roads = {id(leaver): set(), id(stayer): set()}
    for _ in range(25):
        env.step(idle(env))
        for v in sim.road.vehicles[1:]:
            roads[id(v)].add(v.lane_index)
    assert ("e", "f", 0) in roads[id(leaver)] and ("f", "g", 0) in roads[id(leaver)]
    assert ("d", "e", 2) not in roads[id(stayer)] and ("e", "h", 1) in roads[id(stayer)]
    assert not (leaver in sim.road.vehicles or stayer in sim.road.vehicles)  # both left
    assert not (leaver.crashed or stayer.crashed)


def test_a_stopped_car_gets_around_the_obstacles_where_highway_env_idm_dead_locks(monkeypatch):
    def run():
        env = make(
            "merge", num_envs=1, seed=0, backend="highway", task="hard", num_agents=1, num_evs=2
        )
        # the AV far behind; two cars stopped at IDM's jam distance behind the hard task's
        # obstacle (x = 380, main lane 0) and the merge lane's end (x = 310)
        env.place(
            0,
            [Placement(("a", "b", 0), 0.0, 20.0)],
            [
                Placement(("c", "d", 0), 380.0 - 310.0 - 10.0, 0.0),
                Placement(("b", "c", 2), 80.0 - 10.0, 0.0),
            ],
        )
        cars = env.sim.sims[0].road.vehicles[1:]
        for _ in range(12):
            env.step(idle(env))
        return cars

    passed = run()
    assert passed[0].position[0] > 390 and passed[1].position[0] > 320
    assert not any(c.crashed for c in passed)
    monkeypatch.setattr(PatientIDMVehicle, "change_lane_policy", IDMVehicle.change_lane_policy)
    monkeypatch.setattr(PatientIDMVehicle, "acceleration", IDMVehicle.acceleration)
    stuck = run()
    assert stuck[0].position[0] < 380 and stuck[1].position[0] < 310
    assert all(c.speed < 0.1 for c in stuck)


def test_ttc_observation_sees_the_static_obstacle_and_the_safety_check_avoids_it():
    # the AV on main lane 0 at 25 m/s, 50 m (bumper to bumper) behind the obstacle: 2 s
    scene = [Placement(("c", "d", 0), 380.0 - 310.0 - 53.5, 25.0)]
    env = make("merge", num_envs=1, seed=0, task="hard", num_agents=1, num_evs=0, obs="ttc")
    obs = env.place(0, scene, [])[0]  # [speed, lane, bin]
    assert obs[1, 1].argmax() == 2 and obs[1, 1].sum() == 1  # current speed and lane
    assert (obs[:, 0, 0] == 1).all()  # no lane to the left: a collision now
    assert (obs[:, 2] == 0).all()  # lane 1 is free
    kin = make("merge", num_envs=1, seed=0, task="hard", num_agents=1, num_evs=0)
    rows = kin.place(0, scene, [])[0]
    # nearest first: the merge lane's end (16.5 m behind, 8 m right), then the obstacle
    assert (rows[1:3, 0] == 1).all() and (rows[3:, 0] == 0).all()
    assert rows[1:3, 1] == pytest.approx([-0.165, 0.535], abs=1e-3)
    safe = make("merge", num_envs=1, seed=0, task="hard", num_agents=1, num_evs=0, safety=3.0)
    safe.place(0, scene, [])
    _, _, _, _, info = safe.step(idle(safe))
    assert info["action_replaced"][0, 0] and info["executed_action"][0, 0, 0] == RIGHT


@pytest.mark.parametrize("backend", ["fast", "highway"])
def test_obstacle_lane_puts_the_hard_tasks_obstacle_on_main_lane_1(backend):
    # an AV on main lane 1 at 25 m/s, 2 s behind x = 380: the Safety Check steers it left
    # only when the obstacle is on its lane
    scene = [Placement(("c", "d", 1), 380.0 - 310.0 - 53.5, 25.0)]
    kw = {"task": "hard", "num_agents": 1, "num_evs": 0, "safety": 3.0, "backend": backend}
    for lane, replaced in ((0, False), (1, True)):
        env = make("merge", num_envs=1, seed=0, obstacle_lane=lane, **kw)
        env.place(0, scene, [])
        assert env.sim.scene().y[0, -1] == pytest.approx(4.0 * lane)  # the last row
        _, _, _, _, info = env.step(idle(env))
        assert info["action_replaced"][0, 0] == replaced
        if replaced:
            assert info["executed_action"][0, 0, 0] == LEFT
    from swarmdrl.validation import ConfigError

    with pytest.raises(ConfigError, match="obstacle_lane"):
        make("merge", task="hard", obstacle_lane=2)


def test_bench_merge_command_prints_json(capsys):
    assert (
        main(
            [
                "bench",
                "merge",
                "--envs",
                "1",
                "--steps",
                "3",
                "--json",
                "--set",
                'obs="ttc"',
                "--set",
                "safety=3.0",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["env"] == "merge-v0" and result["env_steps_per_s"] > 0
    assert result["params"] == {"obs": "ttc", "safety": 3.0}


def test_render_clip_of_a_random_policy(tmp_path):
    from swarmdrl.experiments.render import render_clip

    clip = render_clip("merge", "random", tmp_path / "m.gif", steps=2, every=1, seed=0)
    assert clip["frames"] == 3 and (tmp_path / "m.gif").stat().st_size > 0


def test_bad_parameters_name_the_field():
    from swarmdrl.validation import ConfigError

    with pytest.raises(ConfigError, match="num_evs: num_agents \\+ num_evs must be <= 26"):
        make("merge", num_agents=12, num_evs=16)
    with pytest.raises(ConfigError, match="obs: got 'pixels'"):
        make("merge", obs="pixels")


@pytest.mark.parametrize("reading", ["scaled", "faster", "rose"])
def test_speed_reward_readings(reading):
    """Table 4.2's r_s under each reading: one AV alone at 20 m/s on the main road."""
    env = make(
        "merge",
        num_envs=1,
        seed=0,
        num_agents=1,
        num_evs=0,
        speed_reward=reading,
        lane_change_reward=0.0,
    )
    env.place(0, [Placement(("a", "b", 0), 20.0, 20.0)], [])
    rewards = [float(env.step(np.full((1, 1, 1), a))[1][0, 0]) for a in (IDLE, FASTER, IDLE)]
    # idle at 20 m/s; faster (speed rises towards 25 m/s); idle again (holds 25 m/s)
    expected = {
        "scaled": lambda r: r[0] == pytest.approx(0.0, abs=1e-3) and 0 < r[1] < r[2] <= 0.1 + 1e-3,
        "faster": lambda r: r == [0.0, pytest.approx(0.2), 0.0],
        "rose": lambda r: r[0] == 0.0 and r[1] == pytest.approx(0.2),
    }
    assert expected[reading](rewards), rewards


def test_speed_reward_range_maps_as_highway_env_merge_v0_unclipped():
    # target speeds 15-30 m/s: ours maps 15-30 onto 0-1; merge-v0's [20, 30] pays less
    # at 22.5 m/s and is negative at 15 m/s
    kw = {"num_envs": 1, "seed": 0, "num_agents": 1, "num_evs": 0}
    kw |= {"target_speeds": [15.0, 22.5, 30.0], "lane_change_reward": 0.0}
    for rng, at15, at22 in ((None, 0.0, 0.1), ([20.0, 30.0], -0.1, 0.05)):
        env = make("merge", speed_reward_range=rng, **kw)
        rewards = []
        for v in (15.0, 22.5):
            env.place(0, [Placement(("a", "b", 0), 20.0, v)], [])
            rewards.append(float(env.step(idle(env))[1][0, 0]))
        assert rewards == [pytest.approx(at15, abs=2e-3), pytest.approx(at22, abs=2e-3)]
    from swarmdrl.validation import ConfigError

    with pytest.raises(ConfigError, match="speed_reward_range"):
        make("merge", speed_reward_range=[30.0, 20.0])


def test_speed_per_av_counts_every_av_once_where_speed_weights_its_steps():
    env = make(
        "merge", num_envs=1, seed=0, num_agents=2, num_evs=0, target_speeds=[15.0, 22.5, 30.0]
    )
    env.place(
        0,
        [Placement(("d", "e", 2), 20.0, 30.0), Placement(("a", "b", 0), 20.0, 15.0)],
        [],
    )  # one arrives soon at 30 m/s, the other drives on at 15 m/s
    sums, steps, info = np.zeros(2), np.zeros(2), {}
    while "_episode" not in info:
        was = env.active[0].copy()
        _, _, term, _, info = env.step(idle(env))
        driving = was & ~term[0]
        if "_episode" not in info:  # (else the scene has started anew)
            sums, steps = sums + np.where(driving, env.traffic.v[0, :2], 0.0), steps + driving
    episode = {k: v[0] for k, v in info["episode_metrics"].items()}
    assert episode["speed_per_av"] == pytest.approx((sums / steps).mean())
    assert episode["speed"] == pytest.approx(sums.sum() / steps.sum())
    assert episode["speed_per_av"] > episode["speed"] + 2
