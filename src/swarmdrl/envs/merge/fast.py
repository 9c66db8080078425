"""The merge of :mod:`~swarmdrl.envs.merge.highway` as arrays: a vectorised simulator.

Same road (:data:`LANES`, one row per highway-env lane, in the order highway-env's
road network lists them), same vehicles and same rules as the highway-env backend,
batched over ``E`` environments of ``K`` rows each:

* rows are vehicles (AVs: highway-env ``MDPVehicle``; environmental vehicles:
  :class:`~swarmdrl.envs.merge.highway.PatientIDMVehicle`) then static obstacles, in the
  order highway-env keeps them (``road.vehicles`` then ``road.objects``), which matters:
  vehicles act in that order and collisions are resolved pair by pair in it;
* the state is packed as columns: floats ``f [E, K, NF]`` (:data:`X` ...), ints
  ``i [E, K, NI]`` (:data:`KIND` ...) and routes ``route [E, K, R, 2]`` (road, wished lane
  or -1), so that a snapshot is three arrays;
* one simulation frame (numba, :func:`_frames`) does what ``road.act()``,
  ``road.step(dt)`` and :meth:`MultiAgentMerge._retire` do: each vehicle's controller
  (follow the road, MOBIL + IDM for environmental vehicles, the meta-action's steering
  and speed control for AVs), the bicycle kinematics, the closest lane, rectangle
  collisions with highway-env's impact (a collision predicted within the frame moves the
  pair apart and crashes it next frame), and the removal of crashed and finished vehicles.

highway-env's constants are read from its classes, so they cannot drift. Loops over
vehicles are numba loops: the rules are sequential (a vehicle acts seeing the lane
changes decided before it in the same frame).
"""

from __future__ import annotations

import copy

import numba as nb
import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

from swarmdrl.envs.merge.highway import PatientIDMVehicle
from swarmdrl.envs.merge.road import (
    END_MARGIN,
    EXIT_ROW,
    GOAL_ROAD,
    LANE_AMP,
    LANE_FORBIDDEN,
    LANE_ID,
    LANE_INDEX,
    LANE_LEN,
    LANE_PHASE,
    LANE_PULS,
    LANE_ROAD,
    LANE_ROW,
    LANE_SLOT,
    LANE_X0,
    LANE_Y0,
    LANES,
    MAIN_END_ROAD,
    RAMP_Y,
    ROAD_END_NODE,
    ROAD_FIRST_LANE,
    ROAD_N_LANES,
    ROAD_NEXT,
    ROAD_START_NODE,
    ROADS,
    SPEED_LIMIT,
    WIDTH,
    X_C,
    X_H,
    Placement,
    Scene,
    start_slots,
)

# -- state columns ------------------------------------------------------------------------
X, Y, HEADING, SPEED, STEER, ACC, TARGET_SPEED, TIMER, IMPACT_X, IMPACT_Y, LENGTH, VWIDTH = range(
    12
)
NF = 12
KIND, PRESENT, CRASHED, HAS_IMPACT, LANE, TARGET_LANE, AVOID, ROUTE_HEAD, ROUTE_LEN = range(9)
NI = 9
AV, EV, OBSTACLE = 0, 1, 2  # kinds
ROUTE_MAX = 8
NONE, CRASH, ARRIVE, MISS = 0, 1, 2, 3  # events
LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)  # DiscreteMetaAction indices

# -- highway-env's constants ----------------------------------------------------------------
VEHICLE_LENGTH, VEHICLE_WIDTH = Vehicle.LENGTH, Vehicle.WIDTH
OBSTACLE_LENGTH, OBSTACLE_WIDTH = RoadObject.LENGTH, RoadObject.WIDTH
MAX_SPEED, MIN_SPEED = Vehicle.MAX_SPEED, Vehicle.MIN_SPEED
TAU_PURSUIT, KP_A = ControlledVehicle.TAU_PURSUIT, ControlledVehicle.KP_A
KP_HEADING, KP_LATERAL = ControlledVehicle.KP_HEADING, ControlledVehicle.KP_LATERAL
MAX_STEERING = ControlledVehicle.MAX_STEERING_ANGLE
ACC_MAX, COMFORT_MAX, COMFORT_MIN = (
    IDMVehicle.ACC_MAX,
    IDMVehicle.COMFORT_ACC_MAX,
    IDMVehicle.COMFORT_ACC_MIN,
)
DISTANCE_WANTED, TIME_WANTED, DELTA = (
    IDMVehicle.DISTANCE_WANTED,
    IDMVehicle.TIME_WANTED,
    IDMVehicle.DELTA,
)
MIN_ACC_GAIN = IDMVehicle.LANE_CHANGE_MIN_ACC_GAIN
MAX_BRAKING = IDMVehicle.LANE_CHANGE_MAX_BRAKING_IMPOSED
CHANGE_DELAY = IDMVehicle.LANE_CHANGE_DELAY
CREEP_SPEED, CREEP_GAP = PatientIDMVehicle.CREEP_SPEED, PatientIDMVehicle.CREEP_GAP
LANE_VEHICLE_LENGTH = AbstractLane.VEHICLE_LENGTH  # lane ends are this soft, m


# -- lane geometry (scalar, numba) ----------------------------------------------------------
@nb.njit(cache=True)
def _local(lane: int, x: float, y: float) -> tuple[float, float]:
    """(longitudinal, lateral) coordinates of a point on ``lane``, m."""
    s = x - LANES[lane, LANE_X0]
    r = y - LANES[lane, LANE_Y0]
    amp = LANES[lane, LANE_AMP]
    if amp != 0.0:
        r -= amp * np.sin(LANES[lane, LANE_PULS] * s + LANES[lane, LANE_PHASE])
    return s, r


@nb.njit(cache=True)
def _lane_heading(lane: int, s: float) -> float:
    amp = LANES[lane, LANE_AMP]
    if amp == 0.0:
        return 0.0
    w = LANES[lane, LANE_PULS]
    return np.arctan(amp * w * np.cos(w * s + LANES[lane, LANE_PHASE]))


@nb.njit(cache=True)
def _lane_y(lane: int, s: float) -> float:
    """y of the lane's centre at longitudinal position ``s`` (lanes run along +x)."""
    y = LANES[lane, LANE_Y0]
    amp = LANES[lane, LANE_AMP]
    if amp != 0.0:
        y += amp * np.sin(LANES[lane, LANE_PULS] * s + LANES[lane, LANE_PHASE])
    return y


@nb.njit(cache=True)
def _wrap(a: float) -> float:
    return ((a + np.pi) % (2 * np.pi)) - np.pi


@nb.njit(cache=True)
def _not_zero(v: float) -> float:
    if abs(v) > 1e-2:
        return v
    return 1e-2 if v >= 0 else -1e-2


@nb.njit(cache=True)
def _lane_l1(lane: int, x: float, y: float) -> float:
    """highway-env's ``AbstractLane.distance``: |lateral| plus how far beyond the ends."""
    s, r = _local(lane, x, y)
    return abs(r) + max(s - LANES[lane, LANE_LEN], 0.0) + max(-s, 0.0)


@nb.njit(cache=True)
def _closest_lane(x: float, y: float, h: float) -> int:
    """``get_closest_lane_index``: smallest distance plus heading difference, first wins."""
    best, best_d = 0, np.inf
    for lane in range(LANES.shape[0]):
        s, _ = _local(lane, x, y)
        d = _lane_l1(lane, x, y) + abs(_wrap(h - _lane_heading(lane, s)))
        if d < best_d:
            best, best_d = lane, d
    return best


@nb.njit(cache=True)
def _reachable(lane: int, x: float, y: float) -> bool:
    if LANES[lane, LANE_FORBIDDEN] != 0.0:
        return False
    s, r = _local(lane, x, y)
    return abs(r) <= 2 * WIDTH and 0 <= s < LANES[lane, LANE_LEN] + LANE_VEHICLE_LENGTH


@nb.njit(cache=True)
def _lane_of(road: int, j: int) -> int:
    return ROAD_FIRST_LANE[road] + j


# -- one environment's rules (scalar, numba) ------------------------------------------------
@nb.njit(cache=True)
def _next_id(road: int, j: int, nxt: int, wish: int, px: float, py: float) -> tuple[int, float]:
    """``next_lane_given_next_road``: keep the lane id if the next road has as many lanes
    (or the wished one), else its lane closest to (px, py); and that lane's distance."""
    if ROAD_N_LANES[road] == ROAD_N_LANES[nxt]:
        if wish < 0:
            wish = j
    else:
        best_d = np.inf
        for q in range(ROAD_N_LANES[nxt]):
            d = _lane_l1(_lane_of(nxt, q), px, py)
            if d < best_d:
                wish, best_d = q, d
    return wish, _lane_l1(_lane_of(nxt, wish), px, py)


@nb.njit(cache=True)
def _follow_road(f, i, route, k: int) -> None:
    """At the end of the target lane, target the next lane (``follow_road``): along the
    route if it continues here (popping the finished road), else the closest one."""
    tl = i[k, TARGET_LANE]
    s, _ = _local(tl, f[k, X], f[k, Y])
    if not s > LANES[tl, LANE_LEN] - LANE_VEHICLE_LENGTH / 2:
        return
    road, j = LANE_ROAD[tl], LANE_ID[tl]
    nxt, wish = -1, -1
    head, n = i[k, ROUTE_HEAD], i[k, ROUTE_LEN]
    if head < n:
        if route[k, head, 0] == road:
            head += 1
            i[k, ROUTE_HEAD] = head
        if head < n and ROAD_START_NODE[route[k, head, 0]] == ROAD_END_NODE[road]:
            nxt, wish = route[k, head, 0], route[k, head, 1]
    px, py = LANES[tl, LANE_X0] + s, _lane_y(tl, s)  # projected on the lane centre
    if nxt < 0:
        if ROAD_NEXT[road, 0] < 0:
            return
        best_d = np.inf
        for c in range(2):
            cand = ROAD_NEXT[road, c]
            if cand < 0:
                break
            q, d = _next_id(road, j, cand, -1, px, py)
            if d < best_d:
                nxt, wish, best_d = cand, q, d
    else:
        wish, _ = _next_id(road, j, nxt, wish, px, py)
    i[k, TARGET_LANE] = _lane_of(nxt, wish)


@nb.njit(cache=True)
def _steering(f, i, k: int) -> float:
    """``ControlledVehicle.steering_control`` towards the target lane's centre, rad."""
    tl = i[k, TARGET_LANE]
    v, h = f[k, SPEED], f[k, HEADING]
    s, r = _local(tl, f[k, X], f[k, Y])
    future = _lane_heading(tl, s + v * TAU_PURSUIT)
    lateral_speed = -KP_LATERAL * r
    heading_cmd = np.arcsin(min(max(lateral_speed / _not_zero(v), -1.0), 1.0))
    heading_ref = future + min(max(heading_cmd, -np.pi / 4), np.pi / 4)
    rate = KP_HEADING * _wrap(heading_ref - h)
    slip = np.arcsin(min(max(f[k, LENGTH] / 2 / _not_zero(v) * rate, -1.0), 1.0))
    steer = np.arctan(2 * np.tan(slip))
    return min(max(steer, -MAX_STEERING), MAX_STEERING)


@nb.njit(cache=True)
def _neighbours(f, i, k: int, lane: int, n_rows: int) -> tuple[int, int]:
    """``Road.neighbour_vehicles``: rows of the nearest vehicle or obstacle ahead and
    behind ``k`` on ``lane`` (-1: none); ties ahead go to the later row."""
    s, _ = _local(lane, f[k, X], f[k, Y])
    front, rear = -1, -1
    s_front, s_rear = np.inf, -np.inf
    length = LANES[lane, LANE_LEN]
    for o in range(n_rows):
        if o == k or i[o, PRESENT] == 0:
            continue
        so, ro = _local(lane, f[o, X], f[o, Y])
        if not (
            abs(ro) <= WIDTH / 2 + 1 and -LANE_VEHICLE_LENGTH <= so < length + LANE_VEHICLE_LENGTH
        ):
            continue
        if s <= so and so <= s_front:
            s_front, front = so, o
        if so < s and so > s_rear:
            s_rear, rear = so, o
    return front, rear


@nb.njit(cache=True)
def _lane_distance(f, i, k: int, o: int) -> float:
    """``lane_distance_to``: along ``k``'s current lane, from ``k`` to ``o``, m."""
    lane = i[k, LANE]
    return _local(lane, f[o, X], f[o, Y])[0] - _local(lane, f[k, X], f[k, Y])[0]


@nb.njit(cache=True)
def _desired_gap(f, k: int, o: int) -> float:
    hk, ho = f[k, HEADING], f[o, HEADING]
    dvx = f[k, SPEED] * np.cos(hk) - f[o, SPEED] * np.cos(ho)
    dvy = f[k, SPEED] * np.sin(hk) - f[o, SPEED] * np.sin(ho)
    dv = dvx * np.cos(hk) + dvy * np.sin(hk)
    v = f[k, SPEED]
    return DISTANCE_WANTED + v * TIME_WANTED + v * dv / (2 * np.sqrt(-COMFORT_MAX * COMFORT_MIN))


@nb.njit(cache=True)
def _idm(f, i, caller: int, ego: int, front: int) -> float:
    """``PatientIDMVehicle.acceleration`` as called by ``caller``: IDM of ``ego`` behind
    ``front`` (-1: none), or creeping if ``caller`` leaves an obstacle's lane, m/s^2."""
    if ego < 0 or i[ego, KIND] == OBSTACLE:
        return 0.0
    if (
        ego == caller
        and front >= 0
        and i[front, KIND] == OBSTACLE
        and i[ego, LANE] != i[ego, TARGET_LANE]
        and i[front, LANE] == i[ego, LANE]
    ):
        gap = _lane_distance(f, i, ego, front) - (f[ego, LENGTH] + f[front, LENGTH]) / 2
        if gap < CREEP_GAP:
            return COMFORT_MIN
        return COMFORT_MAX * (1 - (max(f[ego, SPEED], 0.0) / CREEP_SPEED) ** DELTA)
    target = min(max(f[ego, TARGET_SPEED], 0.0), SPEED_LIMIT)
    acc = COMFORT_MAX * (1 - (max(f[ego, SPEED], 0.0) / abs(_not_zero(target))) ** DELTA)
    if front >= 0:
        d = _lane_distance(f, i, ego, front)
        acc -= COMFORT_MAX * (_desired_gap(f, ego, front) / _not_zero(d)) ** 2
    return acc


@nb.njit(cache=True)
def _mobil(f, i, route, k: int, cand: int, n_rows: int) -> bool:
    """``PatientIDMVehicle.mobil`` (politeness 0): never into the avoided lane; safe for
    the new follower; towards the route's wished lane if any, else a gain in acceleration."""
    if cand == i[k, AVOID]:
        return False
    new_front, new_rear = _neighbours(f, i, k, cand, n_rows)
    if _idm(f, i, k, new_rear, k) < -MAX_BRAKING:
        return False
    self_pred = _idm(f, i, k, k, new_front)
    head = i[k, ROUTE_HEAD]
    if head < i[k, ROUTE_LEN] and route[k, head, 1] >= 0:
        tj = LANE_ID[i[k, TARGET_LANE]]
        if np.sign(LANE_ID[cand] - tj) != np.sign(route[k, head, 1] - tj):
            return False
        return not self_pred < -MAX_BRAKING
    old_front, _ = _neighbours(f, i, k, i[k, LANE], n_rows)
    return not self_pred - _idm(f, i, k, k, old_front) < MIN_ACC_GAIN


@nb.njit(cache=True)
def _side_lanes(lane: int) -> tuple[int, int]:
    """Lanes left and right of ``lane`` on its road (-1: none)."""
    road, j = LANE_ROAD[lane], LANE_ID[lane]
    left = lane - 1 if j > 0 else -1
    right = lane + 1 if j < ROAD_N_LANES[road] - 1 else -1
    return left, right


@nb.njit(cache=True)
def _change_lane(f, i, route, k: int, n_rows: int) -> None:
    """``PatientIDMVehicle.change_lane_policy``."""
    x, y = f[k, X], f[k, Y]
    lane, target = i[k, LANE], i[k, TARGET_LANE]
    stopped = abs(f[k, SPEED]) < 1
    if lane != target:  # abort if someone closer is changing into the same lane
        if LANE_ROAD[lane] == LANE_ROAD[target]:
            for o in range(n_rows):
                if (
                    o != k
                    and i[o, PRESENT] != 0
                    and i[o, KIND] != OBSTACLE
                    and i[o, LANE] != target
                    and i[o, TARGET_LANE] == target
                ):
                    d = _lane_distance(f, i, k, o)
                    if 0 < d < _desired_gap(f, k, o):
                        i[k, TARGET_LANE] = lane
                        break
        return
    if not f[k, TIMER] > CHANGE_DELAY:
        return
    f[k, TIMER] = 0.0
    sides = _side_lanes(lane)
    for c in range(2):
        cand = sides[c]
        if cand < 0 or not _reachable(cand, x, y):
            continue
        if stopped:  # ours: a stopped car keeps trying, and takes the first good side
            if _mobil(f, i, route, k, cand, n_rows):
                i[k, TARGET_LANE] = cand
                return
        elif _mobil(f, i, route, k, cand, n_rows):  # highway-env: the last good side wins
            i[k, TARGET_LANE] = cand


@nb.njit(cache=True)
def _act_ev(f, i, route, k: int, n_rows: int) -> None:
    """``IDMVehicle.act``: follow the road, MOBIL, steering, IDM in both lanes while
    changing (the lower), clipped to +-ACC_MAX."""
    _follow_road(f, i, route, k)
    _change_lane(f, i, route, k, n_rows)
    f[k, STEER] = _steering(f, i, k)
    front, _ = _neighbours(f, i, k, i[k, LANE], n_rows)
    acc = _idm(f, i, k, k, front)
    if i[k, LANE] != i[k, TARGET_LANE]:
        front, _ = _neighbours(f, i, k, i[k, TARGET_LANE], n_rows)
        acc = min(acc, _idm(f, i, k, k, front))
    f[k, ACC] = min(max(acc, -ACC_MAX), ACC_MAX)


@nb.njit(cache=True)
def _speed_index(v: float, speeds) -> int:
    """``MDPVehicle.speed_to_index`` (assumes evenly spaced target speeds)."""
    x = (v - speeds[0]) / (speeds[-1] - speeds[0])
    return int(min(max(np.round(x * (len(speeds) - 1)), 0), len(speeds) - 1))


@nb.njit(cache=True)
def _decide(f, i, route, action: int, speeds, k: int) -> None:
    """``MDPVehicle.act(meta-action)``: new target speed or lane (the control follows)."""
    if action in (FASTER, SLOWER):
        idx = _speed_index(f[k, SPEED], speeds) + (1 if action == FASTER else -1)
        f[k, TARGET_SPEED] = speeds[min(max(idx, 0), len(speeds) - 1)]
    _follow_road(f, i, route, k)
    if action in (LEFT, RIGHT):
        tl = i[k, TARGET_LANE]
        road = LANE_ROAD[tl]
        j = min(max(LANE_ID[tl] + (1 if action == RIGHT else -1), 0), ROAD_N_LANES[road] - 1)
        cand = _lane_of(road, j)
        if _reachable(cand, f[k, X], f[k, Y]):
            i[k, TARGET_LANE] = cand


@nb.njit(cache=True)
def _corners(f, k: int):
    """The rectangle's 4 corners ``[4, 2]`` in highway-env's order, m."""
    c, s = np.cos(f[k, HEADING]), np.sin(f[k, HEADING])
    hl, hw = f[k, LENGTH] / 2, f[k, VWIDTH] / 2
    out = np.empty((4, 2))
    for q, (px, py) in enumerate(((-hl, -hw), (-hl, hw), (hl, hw), (hl, -hw))):
        out[q, 0] = c * px - s * py + f[k, X]
        out[q, 1] = s * px + c * py + f[k, Y]
    return out


@nb.njit(cache=True)
def _interval_distance(min_a: float, max_a: float, min_b: float, max_b: float) -> float:
    return min_b - max_a if min_a < min_b else min_a - max_b


@nb.njit(cache=True)
def _collide(f, i, a: int, b: int, dt: float) -> None:
    """``RoadObject.handle_collisions(a, b)``: separating axes of the two rectangles, now
    (crash) and with their displacement over ``dt`` (impact: the pair is pushed apart
    by the smallest overlap, half each, or all of it for ``a`` against an obstacle)."""
    diag_a = np.sqrt(f[a, LENGTH] ** 2 + f[a, VWIDTH] ** 2)
    diag_b = np.sqrt(f[b, LENGTH] ** 2 + f[b, VWIDTH] ** 2)
    if np.hypot(f[b, X] - f[a, X], f[b, Y] - f[a, Y]) > (diag_a + diag_b) / 2 + f[a, SPEED] * dt:
        return
    pa, pb = _corners(f, a), _corners(f, b)
    dx = (f[a, SPEED] * np.cos(f[a, HEADING]) - f[b, SPEED] * np.cos(f[b, HEADING])) * dt
    dy = (f[a, SPEED] * np.sin(f[a, HEADING]) - f[b, SPEED] * np.sin(f[b, HEADING])) * dt
    cx = (pa[:, 0].sum() - pb[:, 0].sum()) / 4
    cy = (pa[:, 1].sum() - pb[:, 1].sum()) / 4
    intersecting = will = True
    min_dist, ax, ay = np.inf, 0.0, 0.0
    for poly in range(2):
        p = pa if poly == 0 else pb
        for e in range(4):
            q = (e + 1) % 4
            nx, ny = p[e, 1] - p[q, 1], p[q, 0] - p[e, 0]
            norm = np.hypot(nx, ny)
            nx, ny = nx / norm, ny / norm
            proj_a = pa[:, 0] * nx + pa[:, 1] * ny
            proj_b = pb[:, 0] * nx + pb[:, 1] * ny
            min_a, max_a, min_b, max_b = proj_a.min(), proj_a.max(), proj_b.min(), proj_b.max()
            if _interval_distance(min_a, max_a, min_b, max_b) > 0:
                intersecting = False
            vp = nx * dx + ny * dy
            if vp < 0:
                min_a += vp
            else:
                max_a += vp
            dist = _interval_distance(min_a, max_a, min_b, max_b)
            if dist > 0:
                will = False
            if not intersecting and not will:
                return
            if abs(dist) < min_dist:
                min_dist = abs(dist)
                sign = 1.0 if cx * nx + cy * ny > 0 else -1.0
                ax, ay = sign * nx, sign * ny
    if will:
        tx, ty = min_dist * ax, min_dist * ay
        if i[b, KIND] == OBSTACLE:
            f[a, IMPACT_X], f[a, IMPACT_Y], i[a, HAS_IMPACT] = tx, ty, 1
        else:
            f[a, IMPACT_X], f[a, IMPACT_Y], i[a, HAS_IMPACT] = tx / 2, ty / 2, 1
            f[b, IMPACT_X], f[b, IMPACT_Y], i[b, HAS_IMPACT] = -tx / 2, -ty / 2, 1
    if intersecting:
        i[a, CRASHED] = 1
        i[b, CRASHED] = 1


@nb.njit(cache=True)
def _move(f, i, k: int, dt: float) -> None:
    """``Vehicle.step``: the kinematic bicycle over ``dt``, a pending impact (which
    crashes the vehicle), then the closest lane."""
    acc = f[k, ACC]
    v = f[k, SPEED]
    if v > MAX_SPEED:
        acc = min(acc, 1.0 * (MAX_SPEED - v))
    elif v < MIN_SPEED:
        acc = max(acc, 1.0 * (MIN_SPEED - v))
    beta = np.arctan(1 / 2 * np.tan(f[k, STEER]))
    f[k, X] += v * np.cos(f[k, HEADING] + beta) * dt
    f[k, Y] += v * np.sin(f[k, HEADING] + beta) * dt
    if i[k, HAS_IMPACT]:
        f[k, X] += f[k, IMPACT_X]
        f[k, Y] += f[k, IMPACT_Y]
        i[k, CRASHED], i[k, HAS_IMPACT] = 1, 0
    f[k, HEADING] += v * np.sin(beta) / (f[k, LENGTH] / 2) * dt
    f[k, SPEED] += acc * dt
    i[k, LANE] = _closest_lane(f[k, X], f[k, Y], f[k, HEADING])


@nb.njit(cache=True)
def _frame(f, i, route, dt: float, events) -> None:
    """One simulation frame of one environment (``road.act``, ``road.step``, retire);
    ``events [K]`` gets each retired vehicle's :data:`CRASH` / :data:`ARRIVE` / :data:`MISS`."""
    n = f.shape[0]
    for k in range(n):  # road.act(), in road order
        if i[k, PRESENT] == 0:
            continue
        if i[k, KIND] == EV:
            _act_ev(f, i, route, k, n)
        elif i[k, KIND] == AV:
            _follow_road(f, i, route, k)
            f[k, STEER] = _steering(f, i, k)
            f[k, ACC] = KP_A * (f[k, TARGET_SPEED] - f[k, SPEED])
    for k in range(n):  # road.step(dt): move everyone, then collisions pair by pair
        if i[k, PRESENT] != 0 and i[k, KIND] != OBSTACLE:
            if i[k, KIND] == EV:
                f[k, TIMER] += dt
            _move(f, i, k, dt)
    for a in range(n):
        if i[a, PRESENT] == 0 or i[a, KIND] == OBSTACLE:
            continue
        for b in range(a + 1, n):
            if i[b, PRESENT] != 0 and i[b, KIND] != OBSTACLE:
                _collide(f, i, a, b, dt)
        for b in range(n):
            if i[b, PRESENT] != 0 and i[b, KIND] == OBSTACLE:
                _collide(f, i, a, b, dt)
    for k in range(n):  # retire crashed vehicles and those at the end of the last lanes
        if i[k, PRESENT] == 0 or i[k, KIND] == OBSTACLE:
            continue
        lane = i[k, LANE]
        road = LANE_ROAD[lane]
        if i[k, CRASHED]:
            events[k] = CRASH
        elif (road in (GOAL_ROAD, MAIN_END_ROAD)) and _local(lane, f[k, X], f[k, Y])[0] > LANES[
            lane, LANE_LEN
        ] - END_MARGIN:
            events[k] = ARRIVE if road == GOAL_ROAD else MISS
        else:
            continue
        i[k, PRESENT] = 0


@nb.njit(cache=True)
def _run(f, i, route, actions, speeds, frames: int, dt: float, events) -> None:
    """For every environment: the AVs' meta-actions ``actions [E, K]`` (-1: none), then
    ``frames`` frames; ``events [E, K]`` gets what happened to each retired vehicle."""
    for e in range(f.shape[0]):
        for k in range(f.shape[1]):
            if i[e, k, PRESENT] != 0 and i[e, k, KIND] == AV and actions[e, k] >= 0:
                _decide(f[e], i[e], route[e], actions[e, k], speeds, k)
        for _ in range(frames):
            _frame(f[e], i[e], route[e], dt, events[e])


# -- batched simulator (Python side) ----------------------------------------------------------
_ROAD_OF = {road: n for n, road in enumerate(ROADS)}


def _route(start_road: int, exits: bool) -> list[tuple[int, int]]:
    """The route ``plan_route_to`` gives a car starting on ``start_road`` (a-b or j-k),
    as (road, wished lane id or -1) rows: to the off-ramp's end if it ``exits`` (wishing
    the exit lane on d-e), else to the main road's end."""
    roads, r = [start_road], start_road
    while ROAD_NEXT[r, 0] >= 0:  # main line first; at e the off-ramp if exiting
        r = ROAD_NEXT[r, 1] if exits and ROAD_NEXT[r, 1] >= 0 else ROAD_NEXT[r, 0]
        roads.append(int(r))
    wish = _ROAD_OF[LANE_INDEX[EXIT_ROW][:2]]
    return [(q, LANE_ID[EXIT_ROW] if exits and q == wish else -1) for q in roads]


class FastMerge:
    """``E`` merge scenes of ``K = n_av + n_ev + n_obstacles`` rows (AVs, environmental
    vehicles, obstacles), stepped by :func:`_run`.

    Args:
        num_envs: ``E``.
        n_av, n_ev: AVs and environmental vehicles per scene.
        obstacle_x: x of the hard task's obstacle on main lane ``obstacle_lane`` (m), or None.
        target_speeds: the AVs' target speeds, m/s (evenly spaced, as highway-env assumes).
        simulation_frequency, policy_frequency: frames and decisions per second.
        ev_exit_prob, spawn_spacing, speed_range, ev_target_speed_range: as
            :class:`~swarmdrl.envs.merge.highway.MultiAgentMerge`'s config.
    """

    def __init__(
        self,
        num_envs: int,
        n_av: int,
        n_ev: int,
        obstacle_x: float | None = None,
        obstacle_lane: int = 0,
        target_speeds: tuple[float, ...] = (20.0, 25.0, 30.0),
        simulation_frequency: int = 15,
        policy_frequency: int = 1,
        ev_exit_prob: float = 0.3,
        spawn_spacing: float = 20.0,
        speed_range: tuple[float, float] = (20.0, 25.0),
        ev_target_speed_range: tuple[float, float] = (22.0, 28.0),
        av_route: bool = False,
    ):
        self.E, self.n_av, self.n_ev = num_envs, n_av, n_ev
        self.av_route = av_route
        self.obstacles = [(X_C, 2 * WIDTH)]  # the merge lane's end
        if obstacle_x is not None:
            self.obstacles.append((float(obstacle_x), obstacle_lane * WIDTH))
        self.K = n_av + n_ev + len(self.obstacles)
        self.speeds = np.asarray(target_speeds, float)
        self.frames = int(simulation_frequency // policy_frequency)
        self.dt = 1 / simulation_frequency
        self.ev_exit_prob, self.spacing = ev_exit_prob, spawn_spacing
        self.speed_range, self.ev_target_speed_range = speed_range, ev_target_speed_range
        self.slots = start_slots(spawn_spacing)
        # each scene's generator, which (as highway-env's np_random after its reset) also
        # draws the target speeds of cars placed by hand
        self.rngs = [np.random.default_rng(0) for _ in range(num_envs)]
        self._init_arrays()

    # -- scenes ---------------------------------------------------------------------------
    def reset(self, env_ids: np.ndarray, seeds: np.ndarray | list[int]) -> None:
        """New random scenes in ``env_ids``, each drawn from ``np.random.default_rng(seed)``
        exactly as :class:`MultiAgentMerge` draws its scene from the same seed."""
        for e, seed in zip(np.asarray(env_ids), np.asarray(seeds), strict=True):
            rng = np.random.default_rng(int(seed))
            n = self.n_av + self.n_ev
            if n > len(self.slots):
                raise ValueError(f"{n} vehicles do not fit in {len(self.slots)} start slots")
            pick = rng.permutation(len(self.slots))[:n]
            jitter = rng.uniform(-0.2 * self.spacing, 0.2 * self.spacing, n)
            speeds = rng.uniform(*self.speed_range, n)
            exits = rng.random(self.n_ev) < self.ev_exit_prob
            lanes = [self.slots[k][0] for k in pick]
            xs = np.array([self.slots[k][1] for k in pick]) + jitter
            place = [Placement(lane, x, v) for lane, x, v in zip(lanes, xs, speeds, strict=True)]
            for p, ex in zip(place[self.n_av :], exits, strict=True):
                p.exits = bool(ex)
            self.rngs[e] = rng
            self.place(int(e), place[: self.n_av], place[self.n_av :])

    def place(self, env: int, avs: list[Placement], evs: list[Placement]) -> None:
        """Put vehicles on scene ``env`` as :meth:`MultiAgentMerge.populate` does (AV rows
        first; absent rows are off the road); the scene's generator draws the cars'
        target speeds."""
        rng = self.rngs[env]
        if len(avs) > self.n_av or len(evs) > self.n_ev:
            raise ValueError(f"place: at most {self.n_av} AVs and {self.n_ev} others")
        f, i, route = self.f[env], self.i[env], self.route[env]
        f[:], i[:], route[:] = 0.0, 0, -1
        i[:, AVOID] = -1
        lo, hi = self.ev_target_speed_range
        rows = [(k, p) for k, p in enumerate(avs)] + [(self.n_av + k, p) for k, p in enumerate(evs)]
        for k, p in rows:
            lane = LANE_ROW[p.lane]
            x, y = LANES[lane, LANE_X0] + p.x, _lane_y(lane, p.x)
            is_av = k < self.n_av
            heading = 0.0 if is_av else _lane_heading(lane, p.x)  # MDPVehicle starts at 0
            f[k, [X, Y, HEADING, SPEED, LENGTH, VWIDTH]] = (
                x,
                y,
                heading,
                p.speed,
                VEHICLE_LENGTH,
                VEHICLE_WIDTH,
            )
            i[k, [KIND, PRESENT]] = AV if is_av else EV, 1
            i[k, LANE] = i[k, TARGET_LANE] = _closest_lane(x, y, heading)
            r: list[tuple[int, int]] = []
            if is_av:  # MDPVehicle snaps its target speed to the nearest allowed one
                f[k, TARGET_SPEED] = self.speeds[_speed_index(p.speed, self.speeds)]
                if self.av_route:  # plan_route_to("g"): no lane wish
                    r = [(q, -1) for q, _ in _route(LANE_ROAD[i[k, LANE]], True)]
            else:
                f[k, TARGET_SPEED] = float(rng.uniform(lo, hi))
                f[k, TIMER] = (np.sum([x, y]) * np.pi) % CHANGE_DELAY
                r = _route(LANE_ROAD[i[k, LANE]], p.exits)
                i[k, AVOID] = -1 if p.exits else EXIT_ROW
            if r:
                route[k, : len(r)] = r
                i[k, ROUTE_LEN] = len(r)
        for n, (x, y) in enumerate(self.obstacles):
            k = self.n_av + self.n_ev + n
            f[k, [X, Y, LENGTH, VWIDTH]] = x, y, OBSTACLE_LENGTH, OBSTACLE_WIDTH
            i[k, [KIND, PRESENT]] = OBSTACLE, 1
            i[k, LANE] = i[k, TARGET_LANE] = _closest_lane(x, y, 0.0)

    @classmethod
    def from_highway(cls, sim, target_speeds=(20.0, 25.0, 30.0)) -> FastMerge:
        """One scene holding the state of a highway-env ``MultiAgentMerge`` ``sim``: its
        road's vehicles (AVs and cars, in road order, rows ``0 ..``) then its objects
        (validation: both backends from the same state)."""
        vehicles, objects = sim.road.vehicles, sim.road.objects
        avs = {id(v) for v in sim.controlled_vehicles}
        n_av = sum(id(v) in avs for v in vehicles)
        cfg = sim.config
        out = cls(
            1,
            n_av,
            len(vehicles) - n_av,
            target_speeds=target_speeds,
            simulation_frequency=cfg["simulation_frequency"],
            policy_frequency=cfg["policy_frequency"],
        )
        out.obstacles = [tuple(o.position) for o in objects]
        out.K = len(vehicles) + len(objects)
        out._init_arrays()
        f, i, route = out.f[0], out.i[0], out.route[0]
        i[:, AVOID] = -1
        for k, v in enumerate(vehicles + objects):
            f[k, [X, Y, HEADING, SPEED, LENGTH, VWIDTH]] = (
                *v.position,
                v.heading,
                v.speed,
                v.LENGTH,
                v.WIDTH,
            )
            i[k, PRESENT], i[k, CRASHED] = 1, int(v.crashed)
            i[k, LANE] = LANE_ROW[v.lane_index]
            if k >= len(vehicles):
                i[k, KIND], i[k, TARGET_LANE] = OBSTACLE, i[k, LANE]
                continue
            i[k, KIND] = AV if id(v) in avs else EV
            i[k, TARGET_LANE] = LANE_ROW[v.target_lane_index]
            f[k, TARGET_SPEED] = v.target_speed
            if v.impact is not None:
                f[k, [IMPACT_X, IMPACT_Y]], i[k, HAS_IMPACT] = v.impact, 1
            rows = [(_ROAD_OF[r[:2]], -1 if r[2] is None else int(r[2])) for r in v.route or []]
            if rows:
                route[k, : len(rows)] = rows
                i[k, ROUTE_LEN] = len(rows)
            if i[k, KIND] == EV:
                f[k, TIMER] = v.timer
                i[k, AVOID] = LANE_ROW[next(iter(v.avoid))] if v.avoid else -1
        return out

    def _init_arrays(self) -> None:
        self.f = np.zeros((self.E, self.K, NF))
        self.i = np.zeros((self.E, self.K, NI), np.int64)
        self.route = np.full((self.E, self.K, ROUTE_MAX, 2), -1, np.int64)
        self.events = np.zeros((self.E, self.K), np.int64)

    # -- dynamics -----------------------------------------------------------------------------
    def advance(self, actions: np.ndarray | None, frames: int | None = None) -> np.ndarray:
        """The AVs' meta-actions ``actions [E, n_av]`` (None or -1: no decision), then
        ``frames`` frames (default: one decision's); returns ``events [E, K]``
        (:data:`CRASH`, :data:`ARRIVE`, :data:`MISS` for vehicles retired meanwhile)."""
        act = np.full((self.E, self.K), -1, np.int64)
        if actions is not None:
            act[:, : self.n_av] = actions
        self.events[:] = NONE
        _run(
            self.f,
            self.i,
            self.route,
            act,
            self.speeds,
            self.frames if frames is None else frames,
            self.dt,
            self.events,
        )
        return self.events

    def scene(self) -> Scene:
        """The state as :class:`Scene` arrays."""
        f, i = self.f, self.i
        v, h = f[..., SPEED], f[..., HEADING]
        return Scene(
            f[..., X],
            f[..., Y],
            v * np.cos(h),
            v * np.sin(h),
            LANE_SLOT[i[..., LANE]],
            f[..., LENGTH],
            i[..., PRESENT] != 0,
            i[..., LANE],
            f[..., TARGET_SPEED],
        )

    def get_state(self) -> dict:
        """The scenes' arrays and generators (copies)."""
        return {
            "f": self.f.copy(),
            "i": self.i.copy(),
            "route": self.route.copy(),
            "rngs": [copy.deepcopy(g.bit_generator.state) for g in self.rngs],
        }

    def set_state(self, state: dict) -> None:
        for key in ("f", "i", "route"):
            getattr(self, key)[:] = state[key]
        for g, st in zip(self.rngs, state["rngs"], strict=True):
            g.bit_generator.state = copy.deepcopy(st)

    # -- top view -------------------------------------------------------------------------------
    def render(self, env: int = 0, scale: float = 2.0, strips: int = 3) -> np.ndarray:
        """RGB top view ``[H, W, 3]`` uint8 of scene ``env``, ``scale`` px per m: lanes grey,
        AVs green, cars blue, obstacles and crashed vehicles red. The 760 m road is cut
        into ``strips`` pieces along x, stacked top to bottom (white lines between), so
        that a frame is readable: one strip would be 70 times wider than high."""
        ys = np.arange(-4.0, RAMP_Y + 4.0, 1 / scale)
        xs = np.arange(0.0, X_H, 1 / scale)
        gx, gy = np.meshgrid(xs, ys)
        img = np.full((*gx.shape, 3), (60, 130, 60), np.uint8)  # grass
        on_lane = np.zeros(gx.shape, bool)
        for lane in range(len(LANES)):  # a handful of lanes, each one array operation
            s = gx - LANES[lane, LANE_X0]
            yc = LANES[lane, LANE_Y0] + LANES[lane, LANE_AMP] * np.sin(
                LANES[lane, LANE_PULS] * s + LANES[lane, LANE_PHASE]
            )
            on_lane |= (abs(gy - yc) <= WIDTH / 2) & (s >= 0) & (s <= LANES[lane, LANE_LEN])
        img[on_lane] = (100, 100, 100)
        f, i = self.f[env], self.i[env]
        rows = np.flatnonzero(i[:, PRESENT] != 0)
        c, s = np.cos(f[rows, HEADING]), np.sin(f[rows, HEADING])
        dx, dy = gx[..., None] - f[rows, X], gy[..., None] - f[rows, Y]  # [H, W, n]
        inside = (abs(c * dx + s * dy) <= f[rows, LENGTH] / 2) & (
            abs(-s * dx + c * dy) <= f[rows, VWIDTH] / 2
        )
        colour = np.where(
            (i[rows, KIND] == OBSTACLE) | (i[rows, CRASHED] != 0),
            0,
            np.where(i[rows, KIND] == AV, 1, 2),
        )
        palette = np.array([(200, 50, 50), (50, 200, 50), (50, 100, 220)], np.uint8)
        hit = inside.any(-1)
        img[hit] = palette[colour[inside[hit].argmax(-1)]]
        width = -(-img.shape[1] // strips)
        img = np.pad(img, ((0, 0), (0, width * strips - img.shape[1]), (0, 0)))
        sep = np.full((3, width, 3), 255, np.uint8)
        out = [img[:, :width]]
        for k in range(1, strips):
            out += [sep, img[:, k * width : (k + 1) * width]]
        return np.concatenate(out)
