"""The fast merge backend against highway-env: road, scenes, trajectories, protocol."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from swarmdrl.envs import check_batched_env, make, make_pettingzoo
from swarmdrl.envs.merge import fast as F
from swarmdrl.envs.merge import road
from swarmdrl.envs.merge.highway import MultiAgentMerge

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
TOL = np.array([0.05, 0.01, 0.05])  # m, rad, m/s per frame (issue 11)


def highway_sim(obstacle_x=None, n_av=1, n_ev=0):
    config = {
        "controlled_vehicles": n_av,
        "ev_count": n_ev,
        "obstacle_x": obstacle_x,
        "observation": {"type": "Kinematics"},
    }
    sim = MultiAgentMerge(config=config)
    sim.reset(seed=0)
    return sim


def run_both(sim, actions):
    """Step ``sim`` and a fast copy of its state frame by frame under the AVs' ``actions``
    ``[decisions, n_av]``; returns the largest position, heading and speed differences
    and the AV events of both."""
    fm = F.FastMerge.from_highway(sim)
    rows = list(sim.road.vehicles)
    worst, events = np.zeros(3), ({}, {})
    dt = 1 / sim.config["simulation_frequency"]
    for t, act in enumerate(actions):
        sim.action_type.act(tuple(int(a) for a in act))
        sim.events = {}  # (MultiAgentMerge.advance would clear them)
        for frame in range(fm.frames):
            sim.road.act()
            sim.road.step(dt)
            sim._retire()
            ev = fm.advance(np.asarray(act)[None] if frame == 0 else None, frames=1)[0]
            events[0].update({(t, i): e for i, e in sim.events.items()})
            events[1].update(
                {
                    (t, int(k)): ("", "crashed", "arrived", "missed")[ev[k]]
                    for k in np.flatnonzero(ev[: fm.n_av])
                }
            )
            on_road = {id(v) for v in sim.road.vehicles}
            for k, v in enumerate(rows):
                assert (id(v) in on_road) == bool(fm.i[0, k, F.PRESENT]), (t, frame, k)
                if id(v) in on_road:
                    f = fm.f[0, k]
                    d = [
                        np.hypot(*(v.position - f[[F.X, F.Y]])),
                        abs(v.heading - f[F.HEADING]),
                        abs(v.speed - f[F.SPEED]),
                    ]
                    worst = np.maximum(worst, d)
                    assert (np.array(d) < TOL).all(), (t, frame, k, d)
    return worst, events


def test_road_table_is_highway_envs_network():  # the table in road.py, fast.py's lookups
    net = highway_sim().road.network
    lanes = net.lanes_dict()
    assert list(lanes) == road.LANE_INDEX
    for row, lane in enumerate(lanes.values()):
        assert road.LANES[row, road.LANE_LEN] == pytest.approx(lane.length)
        assert bool(road.LANES[row, road.LANE_FORBIDDEN]) == lane.forbidden
        for s in np.linspace(-10, lane.length + 10, 7):
            x, y = lane.position(s, 0.7)
            assert F._local(row, x, y) == pytest.approx(lane.local_coordinates(np.array([x, y])))
            assert F._lane_heading(row, s) == pytest.approx(lane.heading_at(s))
    rng = np.random.default_rng(0)
    for x, y, h in zip(
        rng.uniform(-10, 770, 300),
        rng.uniform(-3, 17, 300),
        rng.uniform(-0.3, 0.3, 300),
        strict=True,
    ):
        assert road.LANE_INDEX[F._closest_lane(x, y, h)] == net.get_closest_lane_index(
            np.array([x, y]), h
        )


@pytest.mark.parametrize("task", ["simple", "hard"])
def test_same_seed_same_scenes_on_both_backends(task):
    scenes = [
        make("merge", num_envs=3, seed=5, task=task, backend=b).sim.scene()
        for b in ("highway", "fast")
    ]
    for key in ("x", "y", "vx", "present", "lane", "target_speed"):
        np.testing.assert_allclose(getattr(scenes[0], key), getattr(scenes[1], key), atol=1e-12)


def scene_sim(avs, evs, obstacle_x=None, av_route=False):
    sim = highway_sim(obstacle_x, n_av=len(avs), n_ev=len(evs))
    sim.config["av_route"] = av_route
    sim.np_random = np.random.default_rng(1)  # the cars' target speeds
    sim.populate(avs, evs)
    return sim


def test_idm_following_is_highway_envs():
    # a column on main lane 1 behind a slow leader, lane 0 blocked by a column as fast
    cars = [road.Placement(("a", "b", 1), x, v) for x, v in ((60, 26), (40, 27), (20, 28))]
    cars += [road.Placement(("a", "b", 0), x, 20.0) for x in (75, 55, 35, 15)]
    sim = scene_sim([road.Placement(("j", "k", 0), 5.0, 20.0)], cars)
    speed0 = [v.speed for v in sim.road.vehicles[1:4]]
    run_both(sim, np.full((12, 1), IDLE))
    assert any(v.speed < s for v, s in zip(sim.road.vehicles[1:4], speed0, strict=True))


def test_single_av_lane_change_is_highway_envs():
    sim = scene_sim(
        [road.Placement(("a", "b", 1), 50.0, 25.0)], [road.Placement(("a", "b", 0), 10.0, 22.0)]
    )
    worst, _ = run_both(sim, [[LEFT]] + [[IDLE]] * 9 + [[FASTER]])
    av = sim.controlled_vehicles[0]
    assert av.lane_index[2] == 0 and worst[1] < 1e-9


def test_merge_from_the_on_ramp_is_highway_envs():
    sim = scene_sim(
        [road.Placement(("a", "b", 0), 100.0, 25.0), road.Placement(("a", "b", 1), 120.0, 22.0)],
        [road.Placement(("j", "k", 0), 100.0, 22.0), road.Placement(("j", "k", 0), 70.0, 24.0)],
    )
    cars = sim.road.vehicles[2:]
    # the second car merges at once; the first slows on the merge lane and goes last
    run_both(sim, [[IDLE, IDLE]] * 6 + [[RIGHT, SLOWER]] * 2 + [[IDLE, IDLE]] * 6)
    assert [c.lane_index[:2] for c in cars] == [("c", "d")] * 2
    assert all(c in sim.road.vehicles for c in cars)


@pytest.mark.parametrize("av_route", [False, True])
def test_an_av_on_lane_1_at_the_exit_takes_the_off_ramp_only_with_a_route(av_route):
    sim = scene_sim([road.Placement(("d", "e", 1), 40.0, 25.0)], [], av_route=av_route)
    _, (hw, fast) = run_both(sim, [[IDLE]] * 12)
    assert hw == fast and list(hw.values()) == ["arrived" if av_route else "missed"]


def test_braking_behind_the_obstacle_is_highway_envs():
    # a car on main lane 0 towards the hard task's obstacle, lane 1 busy: it brakes, stops,
    # then (PatientIDM) creeps around it
    evs = [road.Placement(("c", "d", 0), 10.0, 25.0)]
    evs += [road.Placement(("c", "d", 1), x, 22.0) for x in (0.0, 25.0, 50.0)]
    sim = scene_sim([road.Placement(("a", "b", 0), 0.0, 20.0)], evs, obstacle_x=380.0)
    car = sim.road.vehicles[1]
    slowest = []
    for _ in range(2):
        run_both(sim, np.full((6, 1), SLOWER))
        slowest.append(car.speed)
    assert min(slowest) < 10 and not car.crashed


def test_av_crash_is_highway_envs():
    # an AV on the merge lane, 36 m before its end, and two AVs side by side that collide
    sim = scene_sim(
        [
            road.Placement(("b", "c", 2), 40.0, 25.0),
            road.Placement(("a", "b", 0), 100.0, 25.0),
            road.Placement(("a", "b", 1), 100.0, 25.0),
        ],
        [road.Placement(("a", "b", 0), 30.0, 24.0)],
    )
    _, (hw, fast) = run_both(sim, [[IDLE, RIGHT, IDLE]] + [[IDLE, IDLE, IDLE]] * 10)
    assert hw == fast and list(hw.values()).count("crashed") == 3


@pytest.mark.parametrize("seed", [0, 1])
def test_random_hard_scenes_under_random_actions_are_highway_envs(seed):
    env = make("merge", num_envs=1, seed=seed, task="hard", backend="highway")
    sim = env.sim.sims[0]
    run_both(sim, np.random.default_rng(seed).integers(0, 5, (12, 8)))


@pytest.mark.parametrize(
    "params", [{"obs": "kinematic"}, {"obs": "ttc", "safety": 3.0}, {"task": "hard", "obs": "ttc"}]
)
def test_fast_backend_follows_the_batched_protocol(params):
    check_batched_env(make("merge", num_envs=3, seed=0, backend="fast", **params), steps=60)


def test_fast_backend_passes_the_parallel_api_test():
    env = make_pettingzoo("merge", seed=0, obs="ttc", safety=3.0, backend="fast")
    parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize(
    "params",
    [
        {"obs": "ttc", "safety": 3.0},
        {"task": "hard"},
        {"initial_speeds": [25.0, 30.0], "ev_target_speeds": [29.0, 31.5]},
        {"task": "hard", "obs": "ttc", "safety": 3.0, "av_route": True},
    ],
)
def test_both_backends_give_the_same_episodes(params):
    envs = [make("merge", num_envs=2, seed=3, backend=b, **params) for b in ("highway", "fast")]
    rng = np.random.default_rng(0)
    for _ in range(30):
        actions = envs[0].sample_actions(rng)
        out = [env.step(actions) for env in envs]
        (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) = out
        np.testing.assert_allclose(r1, r2, atol=1e-5)
        assert (t1 == t2).all() and (u1 == u2).all()
        assert (i1["executed_action"] == i2["executed_action"]).all()
        np.testing.assert_allclose(o1, o2, atol=1e-5)
        if "_episode" in i1:
            for key, value in i1["episode_metrics"].items():
                np.testing.assert_allclose(value, i2["episode_metrics"][key], atol=1e-5)


def test_fast_render_is_a_top_view():
    env = make("merge", num_envs=1, seed=0, backend="fast", task="hard")
    img = env.render(0)
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    green = (img == (50, 200, 50)).all(-1).sum()
    assert green > 8 * 10  # eight AVs of 10 x 4 px
    assert img.shape[1] < 4 * img.shape[0]  # the road folded into strips: readable
