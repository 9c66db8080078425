"""Time to collision and the Safety Check System on hand-made scenes (no simulator)."""

import numpy as np
import pytest

from swarmdrl.safety import MotionModel, Traffic, option_ttc, safety_check, ttc, ttc_one_hot

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
ACTIONS = np.array([[1, 0], [1, 1], [1, 2], [2, 1], [0, 1]])  # (speed, lane) option
MODEL = MotionModel()  # accel 3, decel 5 m/s^2, change time 1 s


def traffic(rows):
    """One scene from rows (x m, v m/s, lane, length m); the first rows are the AVs."""
    a = np.array(rows, float)[None]
    return Traffic(a[..., 0], a[..., 1], a[..., 2].astype(int), a[..., 3],
                   np.ones(a.shape[:2], bool))  # fmt: skip


def options(lanes_of_avs, speed_sets, ok=None):
    lanes = np.array([[[lane - 1, lane, lane + 1] for lane in lanes_of_avs]])
    ok = np.ones(lanes.shape, bool) if ok is None else np.array([ok])
    return lanes, np.array([speed_sets], float), ok


@pytest.mark.parametrize(
    ("rel_pos", "rel_vel", "radius", "expected"),
    [
        ((50, 0), (-10, 0), 0.0, 5.0),  # closing at 10 m/s, Eq. 4.1 centre to centre
        ((50, 0), (-10, 0), 5.0, 4.5),  # bumper to bumper
        ((50, 0), (0, 0), 0.0, np.inf),  # equal speeds
        ((50, 0), (10, 0), 0.0, np.inf),  # opening
        ((30, 40), (-3, -4), 0.0, 10.0),  # head-on along the diagonal: 50 m at 5 m/s
        ((30, 40), (-6, 0), 0.0, 50 / 3.6),  # closing speed |V| cos = 6 * 0.6
        ((50, 0), (0, 10), 0.0, np.inf),  # crossing at right angles: not closing
        ((3, 0), (-1, 0), 5.0, 0.0),  # overlapping
        ((5, 0), (-1, 0), 5.0, 0.0),  # touching (gap 0), closing
        ((5, 0), (0, 0), 5.0, 0.0),  # touching, equal speeds: a collision now all the same
        ((5, 0), (1, 0), 5.0, 0.0),  # touching, opening: likewise
    ],
)
def test_ttc_of_two_vehicles_matches_eq_4_1(rel_pos, rel_vel, radius, expected):
    assert ttc(np.array(rel_pos), np.array(rel_vel), radius) == pytest.approx(expected)


def test_option_ttc_uniform_accelerating_and_decelerating_into_a_stopped_car():
    # ego at 20 m/s in lane 1; a stopped car 55 m ahead (lengths 5: 50 m bumper gap)
    scene = traffic([(0, 20, 1, 5), (55, 0, 1, 5)])
    grid = option_ttc(scene, *options([1], [[15, 20, 25]], [[False, True, False]]), model=MODEL)
    slower, current, faster = grid[0, 0, :, 1]
    assert current == pytest.approx(50 / 20)
    # decelerating to 15 m/s takes 1 s and 17.5 m, then 32.5 m at 15 m/s
    assert slower == pytest.approx(1 + 32.5 / 15, abs=1e-6)
    # accelerating to 25 m/s takes 5/3 s and 37.5 m, then 12.5 m at 25 m/s
    assert faster == pytest.approx(5 / 3 + 0.5, abs=1e-6)
    assert (grid[0, 0, :, [0, 2]] == 0).all()  # lanes that do not exist: collision now


def test_option_ttc_equal_speeds_behind_and_adjacent_lanes():
    scene = traffic([
        (0, 20, 1, 5),  # ego
        (30, 20, 1, 5),  # same lane, same speed: never
        (-45, 30, 1, 5),  # same lane behind, 10 m/s faster, 40 m gap: 4 s
        (30, 10, 0, 5),  # left lane, 10 m/s slower, 25 m gap: 2.5 s
        (0, 20, 2, 5),  # right lane, alongside: now
    ])  # fmt: skip
    grid = option_ttc(scene, *options([1], [[20, 20, 20]]), model=MODEL)[0, 0, 1]
    assert grid == pytest.approx([2.5, 4.0, 0.0])


def test_option_ttc_counts_the_current_lane_during_a_lane_change_only():
    near = traffic([(0, 20, 1, 5), (12, 0, 1, 5)])  # 7 m gap: hit after 0.35 s
    far = traffic([(0, 20, 1, 5), (40, 0, 1, 5)])  # 35 m gap: 1.75 s, after the change
    opts = options([1], [[20, 20, 20]])
    assert option_ttc(near, *opts, model=MODEL)[0, 0, 1, 0] == pytest.approx(0.35)
    assert option_ttc(far, *opts, model=MODEL)[0, 0, 1, 0] == np.inf
    assert option_ttc(far, *opts, model=MODEL)[0, 0, 1, 1] == pytest.approx(1.75)


@pytest.mark.parametrize("dt", [0.05, 0.1, 0.2, 0.25, 0.3])
def test_option_ttc_counts_the_current_lane_for_exactly_the_change_time_whatever_dt(dt):
    model = MotionModel(dt=dt)  # change time 1 s
    opts = options([1], [[20, 20, 20]])
    for hit_s, counts in ((0.5, True), (0.95, True), (0.99, True), (1.01, False), (1.5, False)):
        # a stopped car in the current lane, 20 m/s * hit_s ahead (lengths 5)
        scene = traffic([(0, 20, 1, 5), (5 + 20 * hit_s, 0, 1, 5)])
        left = option_ttc(scene, *opts, model=model)[0, 0, 1, 0]
        assert left == (pytest.approx(hit_s) if counts else np.inf), (dt, hit_s)


def test_option_ttc_touching_or_overlapping_is_a_collision_now_whatever_the_speeds():
    # touching (bumper to bumper) ahead and behind, and overlapping, in the current lane;
    # the ego's options go slower (opening), keep the speed, faster (closing)
    for other in ((5, 20, 1, 5), (-5, 20, 1, 5), (3, 20, 1, 5), (5, 30, 1, 5), (5, 10, 1, 5)):
        grid = option_ttc(traffic([(0, 20, 1, 5), other]), *options([1], [[15, 20, 25]]),
                          model=MODEL)[0, 0]  # fmt: skip
        assert (grid[:, 1] == 0).all(), other  # current lane
        assert (grid[:, 0] == 0).all() and (grid[:, 2] == 0).all()  # during a lane change
    # equal speeds anywhere: touching is 0 or inf (as x0 + 5 rounds), never float noise
    rng = np.random.default_rng(0)
    for x0, v in zip(rng.uniform(0, 700, 200), rng.uniform(0, 30, 200), strict=True):
        for gap in (0.0, 1e-9, 0.5):
            scene = traffic([(x0, v, 1, 5), (x0 + 5 + gap, v, 1, 5)])
            t = option_ttc(scene, *options([1], [[v, v, v]]), model=MODEL)[0, 0, 1, 1]
            assert t in ((0.0, np.inf) if gap == 0 else (np.inf,)), (x0, v, gap, t)


def test_ttc_one_hot_bins():
    hot = ttc_one_hot(np.array([0.0, 0.99, 2.5, 9.99, 10.0, np.inf]))
    assert hot.shape == (6, 10) and hot.dtype == np.float32
    assert hot[:4].argmax(1).tolist() == [0, 0, 2, 9] and (hot[:4].sum(1) == 1).all()
    assert (hot[4:] == 0).all()


def check(scene, actions, lanes_of_avs, speed_sets, ok=None, threshold=3.0):
    n = len(actions)
    return safety_check(scene, np.array([actions]), np.ones((1, n), bool),
                        *options(lanes_of_avs, speed_sets, ok), ACTIONS, threshold, MODEL)  # fmt: skip


def test_safety_check_replaces_an_action_into_a_stopped_car_and_keeps_safe_ones():
    speeds = [15, 20, 25]
    close = traffic([(0, 20, 1, 5), (55, 0, 1, 5)])  # 2.5 s ahead, below 3 s
    res = check(close, [IDLE], [1], [speeds])
    assert res.replaced[0, 0] and res.actions[0, 0] in (LEFT, RIGHT)
    assert res.ttc_chosen[0, 0] == pytest.approx(2.5) and res.ttc_executed[0, 0] == np.inf
    far = traffic([(0, 20, 1, 5), (105, 0, 1, 5)])  # 5 s ahead, above 3 s
    res = check(far, [FASTER], [1], [speeds])
    assert not res.replaced[0, 0] and res.actions[0, 0] == FASTER
    # a lane that does not exist is never chosen: only slowing down helps here
    res = check(close, [IDLE], [1], [speeds], ok=[[False, True, False]])
    assert res.actions[0, 0] == SLOWER


def test_safety_check_never_lowers_the_ttc_of_the_chosen_action():
    rng = np.random.default_rng(0)
    B, N, K = 64, 4, 10
    x = rng.uniform(0, 200, (B, K))
    v = np.where(rng.random((B, K)) < 0.2, 0.0, rng.uniform(15, 30, (B, K)))
    lane = rng.integers(0, 3, (B, K))
    scene = Traffic(x, v, lane, np.full((B, K), 5.0), rng.random((B, K)) < 0.9)
    lanes = lane[:, :N, None] + np.array([-1, 0, 1])
    ok = (lanes >= 0) & (lanes <= 2)
    speeds = np.clip(v[:, :N, None] + np.array([-5, 0, 5]), 0, 30)
    actions = rng.integers(0, 5, (B, N))
    active = scene.present[:, :N]
    res = safety_check(scene, actions, active, lanes, speeds, ok, ACTIONS, 3.0, MODEL)
    assert (res.ttc_executed >= res.ttc_chosen).all()
    assert (res.ttc_chosen[res.replaced] < 3.0).all()
    assert res.replaced.any() and not res.replaced[~active].any()
    assert (res.actions[~res.replaced] == actions[~res.replaced]).all()
    assert (np.sort(res.order, 1) == np.arange(N)).all()
    grid = option_ttc(scene, lanes, speeds, ok, model=MODEL)  # as a TTC observation has it
    again = safety_check(scene, actions, active, lanes, speeds, ok, ACTIONS, 3.0, MODEL, grid)
    assert (again.actions == res.actions).all() and (again.order == res.order).all()


def test_safety_check_decides_in_ttc_order_and_broadcasts_targets():
    # AV 0 (lane 1) is 1.25 s from an obstacle; AV 1 drives 15 m behind it in lane 0,
    # 5 m/s faster. AV 0 decides first, ignoring the undecided AV 1, and moves left;
    # AV 1 then sees AV 0 ahead in its lane (2 s) and slows down.
    scene = traffic([(0, 20, 1, 5), (-15, 25, 0, 5), (30, 0, 1, 5)])
    res = check(scene, [IDLE, IDLE], [1, 0], [[15, 20, 25], [20, 25, 30]],
                ok=[[True, True, False], [False, True, True]])  # fmt: skip
    assert res.order[0].tolist() == [0, 1]
    assert res.actions[0].tolist() == [LEFT, SLOWER] and res.replaced.all()
    assert res.ttc_chosen[0].tolist() == pytest.approx([1.25, 2.0])
    # alone, AV 1 had nothing to fear: its replacement comes from AV 0's broadcast
    alone = check(traffic([(-15, 25, 0, 5), (30, 0, 1, 5)]), [IDLE], [0], [[20, 25, 30]],
                  ok=[[False, True, True]])  # fmt: skip
    assert not alone.replaced.any()
