"""Camera, sensors, physics and protocol of roundtrip-v0 (numba engine)."""

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from swarmdrl.envs import check_batched_env, make, make_pettingzoo
from swarmdrl.envs.roundtrip.env import COLOURS, REWARD_SETTINGS, SHAPED_ARRIVAL
from swarmdrl.validation import ConfigError

YELLOW, BLUE, WALL, BODY, ORANGE, SKY, FLOOR = (COLOURS[i] for i in (3, 4, 2, 6, 5, 0, 1))
IDLE, FORWARD, LEFT = 0, 1, 2  # wheel actions (0, 0), (1, 1), (0, 1)


def scene(xy, heading=0.0, dest=0, **params):
    """One environment of len(xy) robots placed by hand (no obstacles unless asked)."""
    params = {"obstacle_block": 0.0, "image_size": 64, **params}
    env = make("roundtrip", num_envs=1, seed=0, num_agents=len(xy), **params)
    obs = {k: v[None] for k, v in env.place(0, np.array(xy, float), heading, dest).items()}
    return env, obs


def step(env, actions):
    acts = np.asarray(actions, np.int64).reshape(1, env.num_agents, 1)
    return env.step(acts)


def frame(obs, robot=0):
    """The current RGB frame of ``robot``, HWC."""
    return obs["image"][0, robot, 3:].transpose(1, 2, 0)


def is_colour(pixels, colour):
    return np.all(pixels == colour, axis=-1)


def row_of_height(env, h, depth):
    """Image row where height ``h`` (m) appears at ``depth`` (m) in the camera."""
    S, p = env.p.image_size, env.p
    fy = 0.5 * S / math.tan(math.radians(p.fov) / 2)
    return int(round(S / 2 - 0.5 - fy * (h - p.camera_height) / depth))


def test_a_landmark_straight_ahead_fills_the_centre_columns_with_its_colour():
    env, obs = scene([[0.0, 0.0]], heading=math.pi)  # facing yellow (x = -20)
    img, S = frame(obs), env.p.image_size
    horizon = S // 2
    centre = img[horizon - 8 : horizon + 1, S // 2 - 4 : S // 2 + 4]  # foot at row 33
    assert is_colour(centre, YELLOW).all()
    assert is_colour(img[0], SKY).all() and is_colour(img[-1], FLOOR).all()


def test_turning_180_degrees_shows_the_other_landmark():
    env, obs = scene([[0.0, 0.0]], heading=0.0)
    S = env.p.image_size
    centre = frame(obs)[S // 2 - 8 : S // 2, S // 2 - 4 : S // 2 + 4]
    assert is_colour(centre, BLUE).all()


def test_a_nearer_object_occludes_a_farther_one():
    env, obs = scene([[0.0, 0.0], [-3.0, 0.0]], heading=[math.pi, 0.0], dest=[0, 0])
    img, S = frame(obs), env.p.image_size
    col = img[:, S // 2]
    led_top = row_of_height(env, 0.7, 2.5)
    # the robot 2.5 m ahead hides the landmark where it stands, the landmark shows above
    assert not is_colour(col[led_top + 1 : S // 2 + 4], YELLOW).any()
    assert is_colour(col[led_top - 4 : led_top - 1], YELLOW).all()


def test_a_robots_led_shows_its_colour_at_the_right_height():
    # the robot ahead heads for yellow, so its LED is blue; the LED band is 0.5-0.7 m
    env, obs = scene([[0.0, 0.0], [-3.0, 0.0]], heading=[math.pi, 0.0], dest=[1, 0], image_size=128)
    col = frame(obs)[:, 64]
    depth = 2.5  # centre to centre 3 m, minus the radius
    led_rows = range(row_of_height(env, 0.68, depth), row_of_height(env, 0.52, depth) + 1)
    body_rows = range(row_of_height(env, 0.48, depth), row_of_height(env, 0.02, depth) + 1)
    assert len(led_rows) >= 4 and len(body_rows) >= 10
    assert is_colour(col[list(led_rows)], BLUE).all()
    assert is_colour(col[list(body_rows)], BODY).all()
    assert is_colour(col[row_of_height(env, 0.0, depth) + 2], FLOOR)


def test_a_symmetric_scene_gives_a_mirror_symmetric_image():
    env, obs = scene([[0.0, 0.0], [-4.0, 0.0]], heading=[math.pi, 0.0], image_size=128)
    img = frame(obs)
    assert np.mean(np.all(img == img[:, ::-1], axis=-1)) > 0.999
    assert not np.array_equal(img[:, 0], img[:, 64])  # and not blank


def test_obstacles_show_in_orange():
    env, obs = scene([[0.0, 0.0]], heading=math.pi, obstacle_block=2 / 3)
    S = env.p.image_size
    # the left obstacle rises from the bottom wall up to y = 5: below the robot's line
    left_half = frame(obs)[S // 2 - 2 : S // 2 + 2, S // 2 :]
    assert is_colour(left_half, ORANGE).any()


def test_ir_distances_match_the_geometry():
    hx = 20.0
    env, obs = scene([[0.0, 0.0], [1.3, 0.0]], heading=[0.0, math.pi])
    assert obs["ir"][0, 0, 0] == pytest.approx(0.3, abs=1e-5)  # robot ahead: 1.3 - 2 * 0.5
    assert obs["ir"][0, 0, 4] == pytest.approx(1.0)  # nothing behind within range
    env, obs = scene([[hx - 0.7, 0.0]], heading=0.0)  # 0.2 m from the wall
    ir = obs["ir"][0, 0]
    assert ir[0] == pytest.approx(0.2, abs=1e-5)
    assert ir[1] == pytest.approx(0.7 / math.cos(math.pi / 4) - 0.5, abs=1e-5)
    assert ir[2] == pytest.approx(1.0) and ir[6] == pytest.approx(1.0)


@pytest.mark.parametrize("contact", ["stop", "slide", "push"])
def test_robots_never_overlap_leave_the_field_or_enter_obstacles(contact):
    env = make("roundtrip", num_envs=2, seed=3, image_size=8, max_steps=100_000, contact=contact)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    forwardish = np.array([0.1, 0.5, 0.15, 0.15, 0.05, 0.05])  # mostly driving
    sc, r = env.scene, env.scene.radius
    worst_gap, collisions = np.inf, 0
    for _ in range(10_000):
        acts = rng.choice(6, size=(2, env.num_agents, 1), p=forwardish)
        _, _, _, _, _ = env.step(acts)
        collisions += int(env.blocked.sum())
        pos = env.pos
        d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        d[:, np.arange(env.num_agents), np.arange(env.num_agents)] = np.inf
        worst_gap = min(worst_gap, d.min() - 2 * r)
        assert (np.abs(pos[..., 0]) <= sc.hx - r + 1e-9).all()
        assert (np.abs(pos[..., 1]) <= sc.hy - r + 1e-9).all()
        for b in sc.obstacles:
            qx = pos[..., 0].clip(b[0], b[1])
            qy = pos[..., 1].clip(b[2], b[3])
            assert (np.hypot(pos[..., 0] - qx, pos[..., 1] - qy) >= r - 1e-9).all()
    assert worst_gap >= -1e-9
    assert collisions > 0  # the test pushed robots into things
    assert env.ep_arrivals.sum() > 0  # and they travelled


@pytest.mark.parametrize(
    "params, r_d",
    [
        ({}, REWARD_SETTINGS["A"][0]),
        ({"reward_mode": "shaped"}, SHAPED_ARRIVAL),
        ({"reward_mode": "shaped", "arrival_reward": 42.0}, 42.0),
        ({"reward": "C", "arrival_reward": 2.0}, 2.0),
    ],
)
def test_arrival_switches_the_destination_and_pays_r_d(params, r_d):
    hx, R = 20.0, 10.0
    env, _ = scene([[-(hx - R) + 0.05, 0.0]], heading=math.pi, dest=0, max_steps=3, **params)
    _, reward, *_ = step(env, [FORWARD])
    assert env.dest[0, 0] == 1
    # the shaped pixel terms of this step are at most r_l = 1 (a lone robot sees no LEDs)
    tol = 1.0 if params.get("reward_mode") == "shaped" else 1e-9
    assert reward[0, 0] == pytest.approx(r_d, abs=tol)
    *_, info = step(env, [IDLE])
    *_, info = step(env, [IDLE])
    assert info["_episode"][0] and info["episode_metrics"]["arrivals"][0] == 1


def test_path_distance_goes_round_the_obstacles():
    from swarmdrl.envs.roundtrip.paths import path_distance

    env = make("roundtrip", num_envs=1, seed=0, image_size=16)
    sc = env.scene
    pts = np.array([[0.0, 0.0], [9.0, 0.0], [15.0, 2.0], [-3.0, 7.0], [5.0, -12.0]])
    to_blue = path_distance(sc, pts, np.ones(len(pts), np.int64))
    # the right obstacle (x = 8, y from -5 to 15) stands between the centre and blue:
    # round its free corner (8.5, -5) rather than the straight 10 m
    corner = math.dist((0, 0), (7.5, -5)) + 1.0 + (math.dist((8.5, -5), (20, 0)) - 10)
    assert to_blue[0] == pytest.approx(corner, rel=0.03)
    assert to_blue[1] == pytest.approx(1.0, abs=0.05)  # clear line to the semicircle
    assert to_blue[2] == 0.0  # inside it
    assert to_blue[4] == pytest.approx(math.dist((5, -12), (20, 0)) - 10, rel=0.03)
    # the layout is symmetric under a half turn that swaps the landmarks
    to_yellow = path_distance(sc, -pts, np.zeros(len(pts), np.int64))
    np.testing.assert_allclose(to_yellow, to_blue, atol=1e-9)


def test_progress_reward_pays_path_distance_gained_and_not_the_next_leg():
    hx, R, g = 20.0, 10.0, 2.0
    env, _ = scene(
        [[0.0, 0.0]], heading=0.0, dest=1, progress_reward=g, reward_mode="shaped", max_steps=50
    )
    for _ in range(5):
        step(env, [FORWARD])  # 1 m/s for 0.5 s towards blue
    assert env.ep_terms[0, 0, 4] == pytest.approx(g * 0.5, rel=1e-6)
    start = env.dist[0, 0] + 0.5
    for _ in range(15):
        step(env, [LEFT])  # pivoting on the left wheel moves the centre: the terms telescope
    assert env.ep_terms[0, 0, 4] == pytest.approx(g * (start - env.dist[0, 0]), rel=1e-6)
    # an arrival pays r_d and the last metres, and is not charged the next 20 m leg
    env, _ = scene([[hx - R - 0.05, 0.0]], heading=0.0, dest=1, progress_reward=g)
    _, reward, *_ = step(env, [FORWARD])
    assert env.dest[0, 0] == 0
    assert env.ep_terms[0, 0, 4] == pytest.approx(g * 0.05, rel=1e-6)
    assert env.dist[0, 0] == pytest.approx(2 * (hx - R) + 0.05, rel=1e-6)  # to yellow
    assert reward[0, 0] >= REWARD_SETTINGS["A"][0]


def test_r_l_when_the_destination_landmark_grows_in_view():
    # yellow just inside the left edge of the view
    env, _ = scene([[0.0, 0.0]], heading=3 * math.pi / 4 - 0.05, dest=0)
    before = env.land_px[0, 0]
    _, reward, *_ = step(env, [LEFT])  # turning left, towards yellow
    assert env.land_px[0, 0] > before
    assert reward[0, 0] == pytest.approx(REWARD_SETTINGS["A"][1])
    _, reward, *_ = step(env, [IDLE])  # no change: no reward
    assert reward[0, 0] == 0.0


def test_r_f_when_fellow_leds_grow_in_view():
    # both head for blue (behind the observer); the observer drives towards its fellow
    env, _ = scene([[0.0, 0.0], [-2.0, 0.0]], heading=math.pi, dest=1, reward="B")
    before = env.led_px[0, 0]
    _, reward, *_ = step(env, [FORWARD, IDLE])
    assert env.led_px[0, 0] > before
    assert reward[0, 0] == pytest.approx(REWARD_SETTINGS["B"][2])
    assert reward[0, 1] == 0.0


def test_r_p_when_anything_is_closer_than_half_a_metre():
    env, _ = scene([[20.0 - 0.8, 0.0]], heading=math.pi / 2, reward="C")  # wall 0.3 m right
    _, reward, *_ = step(env, [IDLE])
    assert reward[0, 0] == pytest.approx(REWARD_SETTINGS["C"][3])


def test_a_refused_move_is_a_collision_and_pressing_on_counts_once():
    env, _ = scene([[20.0 - 0.55, 0.0]], heading=0.0, max_steps=4)
    step(env, [FORWARD])
    assert env.pos[0, 0, 0] == pytest.approx(20.0 - 0.55)  # against the wall, no further
    step(env, [FORWARD])
    step(env, [IDLE])
    *_, info = step(env, [FORWARD])  # a new collision after a step without one
    assert info["episode_metrics"]["collisions"][0] == 2


@pytest.mark.parametrize("contact", ["stop", "slide"])
def test_a_robot_pressed_on_a_wall_at_45_degrees_stops_or_slides_along_it(contact):
    env, _ = scene([[20.0 - 0.55, 0.0]], heading=math.pi / 4, contact=contact)
    step(env, [FORWARD])  # 0.1 m at 45 degrees: 0.07 m into the wall, 0.07 m along it
    along = 0.1 / math.sqrt(2) if contact == "slide" else 0.0
    assert env.pos[0, 0] == pytest.approx([20.0 - 0.55, along])
    assert env.blocked[0, 0]  # sliding or not, it touched the wall


def test_a_robot_slides_round_another_along_the_tangent_and_head_on_stays():
    xy = [[0.0, 0.0], [1.05, 0.3]]  # robot 1 ahead and to the left of robot 0
    env, _ = scene(xy, heading=0.0, contact="slide")
    step(env, [FORWARD, IDLE])
    d = env.pos[0, 1] - env.pos[0, 0]
    assert np.linalg.norm(d) >= 1.0 - 1e-9 and env.pos[0, 0, 1] < 0  # pushed off to the right
    assert env.pos[0, 0, 0] > 0  # and on along the tangent
    env, _ = scene([[0.0, 0.0], [1.05, 0.0]], heading=0.0, contact="slide")
    step(env, [FORWARD, IDLE])
    assert env.pos[0, 0] == pytest.approx([0.0, 0.0])  # no tangent to slide along


def test_a_robot_pushes_another_by_half_its_step_and_head_on_pushes_cancel():
    env, _ = scene([[0.0, 0.0], [1.05, 0.0]], heading=0.0, contact="push")
    step(env, [FORWARD, IDLE])  # 0.1 m ahead, into robot 1: both move 0.05 m, a pair
    assert env.pos[0, 0] == pytest.approx([0.05, 0.0])  # of equal masses at half speed
    assert env.pos[0, 1] == pytest.approx([1.1, 0.0])
    assert env.blocked[0, 0] and not env.blocked[0, 1]
    env, _ = scene([[0.0, 0.0], [1.0, 0.0]], heading=[0.0, math.pi], contact="push")
    for _ in range(5):
        step(env, [FORWARD, FORWARD])  # equal and opposite: neither gains ground
    assert abs(env.pos[0, 0, 0]) < 0.06 and abs(env.pos[0, 1, 0] - 1.0) < 0.06
    env, _ = scene([[20.0 - 0.55, 0.0]], heading=0.0, contact="push")
    step(env, [FORWARD])  # a wall does not yield
    assert env.pos[0, 0] == pytest.approx([20.0 - 0.55, 0.0])


@pytest.mark.parametrize(
    "charge, charged",
    [("contact", [1, 0, 0]), ("blocked", [1, 1, 0]), ("near", [1, 1, 1])],
)
def test_shaped_r_p_charges_a_contact_once_every_refused_move_or_every_step_near(charge, charged):
    env, _ = scene(
        [[20.0 - 0.55, 0.0]], reward_mode="shaped", proximity_charge=charge
    )  # against the wall, facing it
    paid = [step(env, [a])[1][0, 0] for a in (FORWARD, FORWARD, IDLE)]
    assert paid == pytest.approx([REWARD_SETTINGS["A"][3] * c for c in charged])


def test_seeded_runs_are_identical_and_state_restores_exactly():
    def run(env, n=15, seed=5):
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(n):
            obs, rew, *_ = env.step(env.sample_actions(rng))
            out.append((obs["image"].copy(), obs["ir"].copy(), rew.copy()))
        return out

    a = make("roundtrip", num_envs=2, seed=11, image_size=32)
    b = make("roundtrip", num_envs=2, seed=11, image_size=32)
    a.reset(seed=11)
    b.reset(seed=11)
    ra, rb = run(a), run(b)
    assert all(
        np.array_equal(x, y)
        for pa, pb in zip(ra, rb, strict=True)
        for x, y in zip(pa, pb, strict=True)
    )
    state = a.get_state()
    after = run(a)
    a.set_state(state)
    again = run(a)
    assert all(
        np.array_equal(x, y)
        for pa, pb in zip(after, again, strict=True)
        for x, y in zip(pa, pb, strict=True)
    )


def test_protocol_auto_reset_and_pettingzoo_api():
    env = make("roundtrip", num_envs=2, seed=0, image_size=16, num_agents=9, max_steps=20)
    check_batched_env(env, steps=45)
    pz = make_pettingzoo("roundtrip", seed=0, image_size=16, num_agents=4, max_steps=30)
    parallel_api_test(pz, num_cycles=40)


def test_bad_parameters_name_the_field_and_the_allowed_values():
    with pytest.raises(ConfigError, match=r"reward.*'A'.*'B'.*'C'"):
        make("roundtrip", reward="D")
    with pytest.raises(ConfigError, match="num_agents"):
        make("roundtrip", num_agents=400)  # does not fit between the obstacles


def test_render_shows_the_field_beside_the_camera():
    env = make("roundtrip", num_envs=1, seed=0, image_size=16)
    img = env.render(0, "top")
    assert img.dtype == np.uint8 and img.shape[0] == 360 and img.shape[1] > 480 + 360
    assert is_colour(img, YELLOW).any() and is_colour(img, ORANGE).any()
    with pytest.raises(ValueError, match="view"):
        env.render(0, "side")


def test_landmark_pixels_are_counted_exactly_when_the_rim_rises_above_the_image():
    env = make("roundtrip", num_envs=1, seed=0, num_agents=1, image_size=32, threads=1)
    obs = env.place(0, [[-9.4, 0.0]], heading=np.pi, dest=0)  # 0.6 m from the yellow rim
    frame = obs["image"][0, env.current_frame]
    yellow = (frame == COLOURS[3][:, None, None]).all(0)
    assert yellow[0].all()  # the rim fills the top row: its top edge is above the image
    assert env.land_px[0, 0] == yellow.sum() < 32 * 32


def test_the_keep_right_waypoint_follower_puts_the_two_directions_in_lanes():
    from swarmdrl.envs.roundtrip.scripted import WaypointFollower

    env = make("roundtrip", num_envs=1, seed=0, num_agents=2, image_size=8, threads=1)
    obs = env.place(0, [[-12.0, 0.0], [12.0, 0.0]], heading=0.0, dest=[1, 0])  # blue, yellow
    wx0, wy0 = WaypointFollower(env).waypoint(obs)
    wx, wy = WaypointFollower(env, lane=2.5).waypoint(obs)
    np.testing.assert_array_equal(wx, wx0)
    np.testing.assert_allclose(wy - wy0, [[-2.5, 2.5]])  # each on its own right (+x: -y)


def shaped_returns(mode, steps=600, **params):
    from swarmdrl.envs.roundtrip.scripted import POLICIES

    out = {}
    for name in ("navigator_memory", "turn", "spread_turn", "alternate", "still", "random"):
        env = make(
            "roundtrip",
            num_envs=2,
            seed=0,
            image_size=32,
            max_steps=steps,
            reward_mode=mode,
            threads=1,
            **params,
        )
        obs, _ = env.reset(seed=0)
        policy = POLICIES[name](env)
        for _ in range(steps):
            obs, _, _, _, info = env.step(policy(obs))
        out[name] = {k: float(v.mean()) for k, v in info["episode_metrics"].items()}
    return out


def test_under_the_shaped_reward_travelling_pays_best():
    """The thesis reward pays turning on the spot more than arriving (see
    benchmarks/roundtrip_rewards); the shaped mode must rank the navigator first."""
    shaped = shaped_returns("shaped")
    nav = shaped["navigator_memory"]
    assert nav["arrivals"] >= 2
    for name, r in shaped.items():
        if name != "navigator_memory":
            assert nav["reward"] > r["reward"], name
    # the terms add up to the reward; pixel shaping telescopes, so it stays small
    terms = sum(nav[f"return_{k}"] for k in "dlfpg")
    assert terms == pytest.approx(nav["reward"], rel=1e-4, abs=1e-3)
    assert abs(nav["return_l"]) + abs(nav["return_f"]) < 6
    # so does the progress term (the learning runs' r_g = 5)
    progress = shaped_returns("shaped", progress_reward=5.0)
    assert max(progress, key=lambda k: progress[k]["reward"]) == "navigator_memory"
    thesis = shaped_returns("thesis")
    assert thesis["spread_turn"]["reward"] > thesis["navigator_memory"]["reward"]
    assert thesis["navigator_memory"]["near_steps"] == nav["near_steps"]  # same motion


def test_a_reactive_swarm_with_one_avoidance_side_makes_round_trips():
    """Compass + IR alone, no memory: turning one fixed way at whatever is ahead lets 36
    robots slide past the obstacles and each other (the arena allows a reactive policy
    many arrivals); the memoryless navigator, turning to the freer side, dithers."""
    from swarmdrl.envs.roundtrip.scripted import POLICIES

    arrivals = {}
    for name in ("reactive, turn right", "navigator"):
        env = make("roundtrip", num_envs=2, seed=0, image_size=8, max_steps=1000, threads=1)
        obs, _ = env.reset(seed=0)
        policy = POLICIES[name](env)
        for _ in range(1000):
            obs, _, _, _, info = env.step(policy(obs))
        arrivals[name] = info["episode_metrics"]["arrivals"]
    assert (arrivals["reactive, turn right"] >= 15).all(), arrivals
    assert (arrivals["navigator"] <= 5).all(), arrivals
