"""Time to collision and the Safety Check System on hand-made scenes (no simulator)."""

import numpy as np
import pytest

from swarmdrl.envs.merge.safety import SafetyResult, safety_check
from swarmdrl.envs.merge.ttc import MotionModel, Traffic, option_ttc, ttc, ttc_one_hot

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
ACTIONS = np.array([[1, 0], [1, 1], [1, 2], [2, 1], [0, 1]])  # (speed, lane) option
MODEL = MotionModel()  # accel 3, decel 5 m/s^2, change time 1 s


def traffic(rows):
    """One scene from rows (x m, v m/s, lane, length m); the first rows are the AVs."""
    a = np.array(rows, float)[None]
    return Traffic(
        a[..., 0], a[..., 1], a[..., 2].astype(int), a[..., 3], np.ones(a.shape[:2], bool)
    )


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
    scene = traffic(
        [
            (0, 20, 1, 5),  # ego
            (30, 20, 1, 5),  # same lane, same speed: never
            (-45, 30, 1, 5),  # same lane behind, 10 m/s faster, 40 m gap: 4 s
            (30, 10, 0, 5),  # left lane, 10 m/s slower, 25 m gap: 2.5 s
            (0, 20, 2, 5),  # right lane, alongside: now
        ]
    )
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
        grid = option_ttc(
            traffic([(0, 20, 1, 5), other]), *options([1], [[15, 20, 25]]), model=MODEL
        )[0, 0]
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
    return safety_check(
        scene,
        np.array([actions]),
        np.ones((1, n), bool),
        *options(lanes_of_avs, speed_sets, ok),
        ACTIONS,
        threshold,
        MODEL,
    )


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
    res = check(
        scene,
        [IDLE, IDLE],
        [1, 0],
        [[15, 20, 25], [20, 25, 30]],
        ok=[[True, True, False], [False, True, True]],
    )
    assert res.order[0].tolist() == [0, 1]
    assert res.actions[0].tolist() == [LEFT, SLOWER] and res.replaced.all()
    assert res.ttc_chosen[0].tolist() == pytest.approx([1.25, 2.0])
    # alone, AV 1 had nothing to fear: its replacement comes from AV 0's broadcast
    alone = check(
        traffic([(-15, 25, 0, 5), (30, 0, 1, 5)]),
        [IDLE],
        [0],
        [[20, 25, 30]],
        ok=[[False, True, True]],
    )
    assert not alone.replaced.any()


def test_safety_check_sees_undecided_avs_only_when_asked():
    # AV 0 (lane 1) turns right into lane 2, where AV 1 drives beside it. AV 0 is most at
    # risk and decides first: Algorithm 5 ignores the undecided AV 1, so the lane change
    # stands and AV 1, beside it, is left with no safe action (TTC 0: a crash); seeing
    # AV 1 where it is, AV 0 keeps its lane and both are safe.
    scene = traffic([(0, 20, 1, 5), (0, 20, 2, 5)])
    args = (
        np.array([[RIGHT, IDLE]]),
        np.ones((1, 2), bool),
        *options([1, 2], [[15, 20, 25]] * 2, [[True, True, True], [True, True, False]]),
        ACTIONS,
        3.0,
        MODEL,
    )
    thesis = safety_check(scene, *args)
    assert thesis.order[0, 0] == 0 and thesis.actions[0].tolist() == [RIGHT, IDLE]
    assert thesis.ttc_executed[0].tolist() == [np.inf, 0.0]
    seen = safety_check(scene, *args, undecided="current")
    assert seen.replaced[0, 0] and seen.actions[0, 0] != RIGHT and not seen.replaced[0, 1]
    assert (seen.ttc_executed[0] == np.inf).all()
    with pytest.raises(ValueError, match="undecided"):
        safety_check(scene, *args, undecided="all")


# -- the NumPy implementation the numba kernels replaced, as the reference they must equal
def reference_option_ttc(traffic, lanes, speeds, lane_ok, visible=None, egos=None, model=MODEL):
    """:func:`option_ttc` as whole-array NumPy over ``[B, n, S, L, K, T]``."""
    B, K = traffic.x.shape
    n = lanes.shape[1]
    egos = np.broadcast_to(np.arange(n), (B, n)) if egos is None else egos
    xe, ve, le, lane_e = (
        np.take_along_axis(a, egos, 1) for a in (traffic.x, traffic.v, traffic.length, traffic.lane)
    )
    t = np.arange(0.0, model.horizon + model.dt / 2, model.dt)  # [T]
    # the ego's displacement beyond keeping its speed, under each speed option, [B, n, S, T]
    dv = speeds - ve[..., None]
    acc = np.where(dv >= 0, model.accel, -model.decel)
    ramp = np.minimum(t, (dv / acc)[..., None])
    extra = acc[..., None] * ramp * (t - ramp / 2)
    # others relative to the ego, [B, n, K] and [B, n, K, T]: from relative speeds, so that
    # at equal speeds a gap stays exactly constant (no float noise at touching distance)
    d0 = traffic.x[:, None, :] - xe[..., None]
    reach = (traffic.length[:, None, :] + le[..., None]) / 2
    seen = traffic.present[:, None, :] & (np.arange(K) != egos[..., None])
    if visible is not None:
        seen &= visible
    d_rel = d0[..., None] + (traffic.v[:, None, :] - ve[..., None])[..., None] * t
    # distances [B, n, S, K, T]; touching (gap 0) counts as a collision
    dist = np.abs(d_rel[:, :, None] - extra[:, :, :, None, :])
    hit = (dist <= reach[:, :, None, :, None]) & seen[:, :, None, :, None]
    first = hit.argmax(-1)  # [B, n, S, K]
    k = np.maximum(first, 1)
    d_prev = np.take_along_axis(dist, (k - 1)[..., None], -1)[..., 0]
    d_hit = np.take_along_axis(dist, k[..., None], -1)[..., 0]
    r = reach[:, :, None, :]
    frac = np.clip((d_prev - r) / np.maximum(d_prev - d_hit, 1e-9), 0.0, 1.0)
    when = np.where(first == 0, 0.0, t[k - 1] + frac * model.dt)
    when = np.where(hit.any(-1), when, np.inf)  # first contact, whatever the lane option
    # which others matter for each lane option, and until when: [B, n, L, K]; the window
    # is applied to the interpolated contact time, so that it does not move with dt
    lane_o = traffic.lane[:, None, None, :]
    in_target = lane_o == lanes[..., None]
    in_current = (lane_o == lane_e[..., None, None]) & (lanes != lane_e[..., None])[..., None]
    until = np.where(in_target, np.inf, np.where(in_current, model.change_time, -1.0))
    when_l = when[:, :, :, None]  # [B, n, S, 1, K]
    per_vehicle = np.where(when_l <= until[:, :, None], when_l, np.inf)
    out = per_vehicle.min(-1)  # K >= 1: the ego's own row, never seen, is inf
    return np.where(lane_ok[:, :, None, :], out, 0.0)


def reference_safety_check(
    traffic,
    actions,
    active,
    lanes,
    speeds,
    lane_ok,
    action_options,
    threshold,
    model=MODEL,
    grid=None,
):
    """:func:`safety_check` with a Python loop over the ranks around NumPy."""
    B, N = actions.shape
    rows = np.arange(B)
    opt_s, opt_l = action_options[:, 0], action_options[:, 1]
    if grid is None:
        grid = reference_option_ttc(traffic, lanes, speeds, lane_ok, model=model)
    first = grid[..., opt_s, opt_l]
    ttc0 = np.take_along_axis(first, actions[..., None], -1)[..., 0]
    order = np.argsort(np.where(active, ttc0, np.inf), axis=1, kind="stable")
    lane, v = traffic.lane.copy(), traffic.v.astype(float)
    decided = np.zeros(traffic.present.shape, bool)
    decided[:, N:] = True  # everything but the AVs is always seen
    out = SafetyResult(actions.copy(), np.zeros((B, N), bool), ttc0.copy(), ttc0.copy(), order)
    for rank in range(N):  # sequential by definition: each AV sees those before it
        ego = order[:, rank]
        now = Traffic(traffic.x, v, lane, traffic.length, traffic.present)
        pick = (rows, ego)
        grid = reference_option_ttc(
            now,
            lanes[pick][:, None],
            speeds[pick][:, None],
            lane_ok[pick][:, None],
            decided[:, None, :],
            ego[:, None],
            model,
        )[:, 0]
        per_action = np.where(lane_ok[pick][:, opt_l], grid[:, opt_s, opt_l], -np.inf)
        chosen = actions[pick]
        t_chosen = grid[rows, opt_s[chosen], opt_l[chosen]]
        best = per_action.argmax(-1)
        swap = active[pick] & (t_chosen < threshold) & (per_action[rows, best] > t_chosen)
        new = np.where(swap, best, chosen)
        out.actions[pick], out.replaced[pick] = new, swap
        out.ttc_chosen[pick] = t_chosen
        out.ttc_executed[pick] = grid[rows, opt_s[new], opt_l[new]]
        decided[pick] = active[pick]
        lane[pick] = np.where(active[pick], lanes[pick][rows, opt_l[new]], lane[pick])
        v[pick] = np.where(active[pick], speeds[pick][rows, opt_s[new]], v[pick])
    return out


def random_scenes(rng, B=64, N=6, K=16):
    """Random scenes with stopped vehicles, absent rows, exactly touching pairs at equal
    speeds and AVs mid-transition between target speeds."""
    x = np.round(rng.uniform(0, 300, (B, K)), 1)
    v = np.where(rng.random((B, K)) < 0.2, 0.0, rng.uniform(15, 30, (B, K)))
    length = rng.choice([4.0, 5.0, 6.0], (B, K))
    touch = rng.random(B) < 0.3  # row 1 bumper to bumper behind AV 0, same speed
    x[touch, 1] = x[touch, 0] - (length[touch, 0] + length[touch, 1]) / 2
    v[touch, 1] = v[touch, 0]
    lane = rng.integers(0, 3, (B, K))
    lane[touch, 1] = lane[touch, 0]
    scene = Traffic(x, v, lane, length, rng.random((B, K)) < 0.9)
    lanes = lane[:, :N, None] + np.array([-1, 0, 1])
    ok = (lanes >= 0) & (lanes <= 2)
    speeds = np.stack([np.clip(v[:, :N] + d, 0, 30) for d in (-5, 0, 5)], -1)
    speeds[:, :, 1] = rng.choice([20.0, 25.0, 30.0], (B, N))  # target speeds
    return scene, lanes, speeds, ok


@pytest.mark.parametrize(
    "model", [MODEL, MotionModel(dt=0.25, horizon=5.0), MotionModel(dt=0.07, change_time=0.5)]
)
def test_numba_kernels_equal_the_numpy_reference_on_random_scenes(model):
    rng = np.random.default_rng(1)
    for _ in range(3):
        scene, lanes, speeds, ok = random_scenes(rng)
        B, K = scene.x.shape
        N = lanes.shape[1]
        grid = option_ttc(scene, lanes, speeds, ok, model=model)
        np.testing.assert_array_equal(
            grid, reference_option_ttc(scene, lanes, speeds, ok, model=model)
        )
        assert np.isfinite(grid).any() and np.isinf(grid).any() and (grid == 0).any()
        # a subset of egos, seeing a random subset of vehicles
        egos = np.stack([rng.permutation(N)[:3] for _ in range(B)])
        sub = [np.take_along_axis(a, egos[..., None], 1) for a in (lanes, speeds, ok)]
        visible = rng.random((B, 3, K)) < 0.7
        np.testing.assert_array_equal(
            option_ttc(scene, *sub, visible, egos, model),
            reference_option_ttc(scene, *sub, visible, egos, model),
        )
        actions = rng.integers(0, 5, (B, N))
        active = scene.present[:, :N] & (rng.random((B, N)) < 0.9)
        for threshold in (1.0, 3.0, 9.0):
            res = safety_check(scene, actions, active, lanes, speeds, ok, ACTIONS, threshold, model)
            ref = reference_safety_check(
                scene, actions, active, lanes, speeds, ok, ACTIONS, threshold, model
            )
            for field in ("actions", "replaced", "ttc_chosen", "ttc_executed", "order"):
                np.testing.assert_array_equal(getattr(res, field), getattr(ref, field), field)
            assert res.replaced.any()
