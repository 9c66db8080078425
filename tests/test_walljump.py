"""Physics and protocol of walljump-v0 (MuJoCo)."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from swarmdrl.envs import check_batched_env, make, make_pettingzoo

FORWARD_JUMP = np.array([2, 1, 1, 1])  # forward, no side, no turn, jump
IDLE = np.array([1, 1, 1, 0])


def lone_robot(wall_height):
    env = make(
        "walljump",
        num_envs=1,
        seed=0,
        num_agents=1,
        arrivals_to_finish=1,
        wall_height=wall_height,
        goal_jitter=0.0,
        max_steps=3000,
    )
    env.place(0, [[-6.0, 0.0, 0.5]], yaw=0.0)  # facing the wall (+x)
    return env


def drive(env, action, steps):
    """Apply one action to every robot; return x positions [steps, N] and episodes."""
    xs, episodes = [], []
    acts = np.broadcast_to(action, (1, env.num_agents, 4))
    for _ in range(steps):
        _, _, _, _, info = env.step(acts)
        xs.append(env.qpos.reshape(env.num_agents, 4)[:, 0].copy())
        if "_episode" in info:
            episodes.append({k: v[0] for k, v in info["episode_metrics"].items()})
            break
    return np.array(xs), episodes


def test_a_lone_robot_jumps_a_1m_wall_and_reaches_the_goal():
    env = lone_robot(1.0)
    _, episodes = drive(env, FORWARD_JUMP, 400)
    assert episodes and episodes[0]["arrivals"] == 1
    assert episodes[0]["reward"] > 0.9


def test_a_lone_robot_cannot_cross_a_2m_wall():
    env = lone_robot(2.0)
    xs, episodes = drive(env, FORWARD_JUMP, 1500)
    assert not episodes
    assert xs.max() < -0.5 - 0.5 + 0.05  # pressed against the wall's near face, no further


def staircase():
    """A 4-3-2-1 staircase of 10 robots against the wall, and a climber 8 m away."""
    xyz = [
        [-1.01 * (i + 1), 0.0, 0.5 + layer]
        for layer, n in enumerate((4, 3, 2, 1))
        for i in range(n)
    ]
    xyz = [[x - 0.5, y, z] for x, y, z in xyz]  # the wall's near face is at x = -0.5
    return np.array([*xyz, [-9.0, 0.0, 0.5]])


def test_a_staircase_of_10_robots_stands_and_a_robot_climbs_it_over_a_5m_wall():
    env = make(
        "walljump",
        num_envs=1,
        seed=0,
        num_agents=11,
        arrivals_to_finish=1,
        wall_height=5.0,
        goal_jitter=0.0,
    )
    start = staircase()
    env.place(0, start, yaw=0.0)
    idle = np.broadcast_to(IDLE, (1, 11, 4))
    for _ in range(100):  # 10 s
        env.step(idle)
    pos = env.qpos.reshape(11, 4)[:, :3]
    drift = np.linalg.norm(pos[:10] - start[:10], axis=1)
    assert drift.max() < 0.05, f"staircase drifted {drift.max():.3f} m"
    assert env.overhead[0, [0, 1, 2, 4, 5, 7]].all()  # robots under others hold still
    acts = np.array(idle)
    acts[0, 10] = FORWARD_JUMP  # only the climber moves
    for _ in range(300):
        _, _, _, _, info = env.step(acts)
        if "_episode" in info:
            break
    assert "_episode" in info and info["episode_metrics"]["arrivals"][0] == 1, (
        "the climber did not cross"
    )


def test_random_robots_stay_in_the_arena_never_pass_the_wall_and_stay_finite():
    env = make("walljump", num_envs=1, seed=1, wall_height=5.0, max_steps=2500)
    rng = np.random.default_rng(1)
    lx, ly = env.lx, env.ly
    for _ in range(10_000):
        obs, rew, *_ = env.step(env.sample_actions(rng))
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        q = env.qpos.reshape(1, -1, 4)
        out = env.active  # parked (arrived) robots are outside by design
        assert (np.abs(q[..., 0][out]) <= lx).all() and (np.abs(q[..., 1][out]) <= ly).all()
        assert (q[..., 0][out] < -0.5 + 0.05).all(), "a robot got into or through the wall"
        # soft contacts (time constant 2 x 0.02 s) let a landing sink by some cm, not through
        assert (q[..., 2] > 0.3).all(), "a robot sank into the floor"


def test_same_seed_same_trajectory():
    def run(seed):
        env = make("walljump", num_envs=2, seed=seed, wall_height=1.0)
        rng = np.random.default_rng(5)
        return np.stack([env.step(env.sample_actions(rng))[0] for _ in range(60)])

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_walljump_follows_the_protocol_and_the_pettingzoo_api():
    env = make("walljump", num_envs=3, seed=0, wall_height=1.0, max_steps=40)
    check_batched_env(env, steps=90)
    parallel_api_test(make_pettingzoo("walljump", seed=0, max_steps=30), num_cycles=60)


def test_wall_height_is_set_per_environment_for_the_next_episode():
    env = make("walljump", num_envs=3, seed=0, max_steps=5)
    env.set_wall_height([0, 2], [1.0, 3.0])
    rng = np.random.default_rng(0)
    for _ in range(5):
        _, _, _, _, info = env.step(env.sample_actions(rng))
    assert info["episode_metrics"]["wall_height"].tolist() == [5.0, 5.0, 5.0]  # the old episode
    np.testing.assert_allclose(env.wall_height, [1.0, 5.0, 3.0])
    top = env.mocap[:, env.ids.wall_mocap, 2] + 5.0  # WALL_DEPTH / 2
    np.testing.assert_allclose(top, [1.0, 5.0, 3.0])
    with pytest.raises(ValueError, match="height"):
        env.set_wall_height([0], 12.0)


def test_the_scripted_staircase_demo_gets_12_robots_over_a_5m_wall():
    from swarmdrl.envs.walljump.scripted import staircase_demo

    env = make("walljump", num_envs=1, seed=0, wall_height=5.0)
    policy = staircase_demo(env)
    for _ in range(600):
        _, _, _, _, info = env.step(policy(None))
        if "_episode" in info:
            break
    assert info["episode_metrics"]["arrivals"][0] == 12
    assert info["episode_metrics"]["reward"][0] > 0.4  # thesis: STACL converges to ~0.43


def test_render_writes_a_gif_of_the_scripted_demo(tmp_path):
    from PIL import Image

    from swarmdrl.experiments.render import render_clip

    out = render_clip("walljump", "scripted", tmp_path / "clip.gif", steps=6, every=2, view="top")
    with Image.open(out["out"]) as im:
        assert im.n_frames == out["frames"] == 4 and im.size == (480, 360)
        im.seek(im.n_frames - 1)
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3)
        assert len(np.unique(pixels, axis=0)) > 10  # a real picture, not a blank


def test_state_snapshot_continues_identically():
    env = make("walljump", num_envs=2, seed=0, wall_height=1.0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        env.step(env.sample_actions(rng))
    state = env.get_state()
    actions = [env.sample_actions(rng) for _ in range(40)]
    first = np.stack([env.step(a)[0] for a in actions])
    env.set_state(state)
    second = np.stack([env.step(a)[0] for a in actions])
    np.testing.assert_array_equal(first, second)


def test_no_jump_off_a_robot_in_the_air():
    """B jumps from the floor; A lands on B mid-flight and keeps pressing jump. A may
    ride B up, but not jump off B while B is airborne (e.g. at B's still apex)."""
    env = make("walljump", num_envs=1, seed=0, num_agents=2, arrivals_to_finish=1)
    env.place(0, [[-10.0, 0.0, 0.5], [-10.0, 0.0, 2.4]], yaw=0.0)  # B on the floor, A above
    jump = np.array([[[1, 1, 1, 1], [1, 1, 1, 1]]])
    top = []
    for _ in range(30):
        env.step(jump)
        top.append(env.qpos.reshape(2, 4)[1, 2])
    # A's centre: B's apex top (0.5 + 1.2 + 0.5) + A's half height, plus a little
    # momentum from the collision; a jump off B at its apex would add 1.2 m
    assert max(top) < 2.7 + 0.4, f"A rose to {max(top):.2f} m"


def test_the_arrival_target_is_half_the_swarm_unless_set():
    for n, needed in ((24, 12), (12, 6), (48, 24), (1, 1)):
        assert make("walljump", num_envs=1, num_agents=n).p.arrivals_needed == needed
    assert make("walljump", num_envs=1, num_agents=24, arrivals_to_finish=5).p.arrivals_needed == 5


def test_faulty_robots_leave_the_task_but_stay_as_motionless_obstacles():
    env = make(
        "walljump", num_envs=2, seed=0, num_agents=6, faults=2, fault_step=3, wall_height=1.0
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = np.broadcast_to(FORWARD_JUMP, (2, 6, 4))
    for _ in range(2):
        env.step(acts)
    assert env.active.all()
    _, _, term, _, _ = env.step(acts)  # step 3: two robots per environment fail
    failed = ~env.active
    assert (failed.sum(1) == 2).all() and (term == failed).all()
    q0 = env.qpos.reshape(2, 6, 4)[failed].copy()
    for _ in range(40):
        _, _, term, _, _ = env.step(env.sample_actions(rng))
        assert not (term & failed).any()  # terminated once only
    q1 = env.qpos.reshape(2, 6, 4)[failed]
    # where they failed (a robot failing mid-jump falls straight down), at rest on the floor
    assert np.abs(q1[:, :2] - q0[:, :2]).max() < 0.05 and np.allclose(q1[:, 2], 0.5, atol=0.02)
    start = make("walljump", num_envs=3, seed=1, num_agents=6, faults=4, arrivals_to_finish=2)
    assert (start.active.sum(1) == 2).all()  # fault_step 0: disabled from the start
    idle = make("walljump", num_envs=1, seed=0, num_agents=6, faults=2, max_steps=5)
    _, episodes = drive(idle, IDLE, 5)
    assert episodes[0]["reward"] == pytest.approx(-1.0)  # per robot never disabled
    with pytest.raises(Exception, match="<= num_agents - faults = 2"):
        make("walljump", num_agents=6, faults=4, arrivals_to_finish=3)


def test_render_shows_disabled_robots_in_red():
    from swarmdrl.envs.walljump.env import DISABLED_RGBA

    def red_pixels(env) -> int:
        img = env.render(0, "top", size=(120, 160)).astype(int)
        return int(((img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)).sum())

    faulty = make("walljump", num_envs=1, seed=0, num_agents=6, faults=2, arrivals_to_finish=2)
    healthy = make("walljump", num_envs=1, seed=0, num_agents=6)
    assert red_pixels(faulty) > 0 and red_pixels(healthy) == 0
    gid = faulty.model.geom(f"robot{np.flatnonzero(faulty.failed[0])[0]}").id
    assert tuple(faulty.model.geom_rgba[gid]) != DISABLED_RGBA  # the model is left as it was


def test_ray_noise_perturbs_only_the_ray_distances():
    clean = make("walljump", num_envs=1, seed=0, num_agents=4)
    noisy = make("walljump", num_envs=1, seed=0, num_agents=4, ray_noise=0.1)
    a, _ = clean.reset(seed=3)
    b, _ = noisy.reset(seed=3)
    dist = np.zeros(a.shape[-1], bool)
    dist[9::5] = True  # per ray: distance, then the 4-way one-hot
    np.testing.assert_array_equal(a[..., ~dist], b[..., ~dist])
    diff = (b - a)[..., dist]
    assert 0.03 < diff.std() < 0.12 and (b[..., dist] >= 0).all() and (b[..., dist] <= 1).all()
