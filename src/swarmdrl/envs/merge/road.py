"""The merge road, shared by both backends: its geometry, its lanes as arrays, where
vehicles start, and the scene a backend reports after a step.

Road (x along the road, y to the right; lanes 4 m wide; node names in brackets)::

    y=0   main lane 0  [a]----------------[b]-------[c]--------------[d]-------[e]------------[h]
    y=4   main lane 1  [a]----------------[b]-------[c]--------------[d]-------[e]------------[h]
    y=8   merge lane 2                    [b]-------[c]x   aux lane 2 [d]-------[e]
    y=14.5 on-ramp   [j]--------[k]~~~~~~/  (x: merge-lane end)          off-ramp \\~~~~~[f]---[g]
    x:    0          150        230     310              460       560    640   740    760

highway-env's backend (:mod:`~swarmdrl.envs.merge.highway`) builds this road as a
highway-env ``RoadNetwork``; the fast backend (:mod:`~swarmdrl.envs.merge.fast`) reads
the lane rows :data:`LANES` (the same lanes, in highway-env's network order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import AbstractLane
from highway_env.road.road import LaneIndex

# x of the nodes along the main road, m
X_B, X_C, X_D, X_E, X_H = 230.0, 310.0, 460.0, 560.0, 760.0
X_K, X_F, X_G = 150.0, 640.0, 740.0
WIDTH = AbstractLane.DEFAULT_WIDTH
RAMP_Y = 14.5  # lateral position of the on- and off-ramp, m
AMPLITUDE = (RAMP_Y - 2 * WIDTH) / 2  # of the sine lanes joining ramps and lane 2
SPEED_LIMIT = 30.0  # m/s, on every lane (highway-env's default of 20 would cap the IDM)
END_MARGIN = 5.0  # a vehicle this close to the end of a last lane has left it, m
MAIN_ROADS = (("a", "b"), ("b", "c"), ("c", "d"), ("d", "e"), ("e", "h"))
RAMP_ROADS = (("j", "k"), ("k", "b"), ("e", "f"), ("f", "g"))
EXIT_LANE: LaneIndex = ("d", "e", 2)
GOAL_LANE: LaneIndex = ("f", "g", 0)
SPAWN_LANES: tuple[LaneIndex, ...] = (("a", "b", 0), ("a", "b", 1), ("j", "k", 0))


def start_slots(spacing: float) -> list[tuple[LaneIndex, float]]:
    """Random starts are drawn from these (lane, x) slots, ``spacing`` m apart on the two
    main lanes before the merge and on the on-ramp's straight part."""
    return [
        (lane, float(x))
        for lane in SPAWN_LANES
        for x in np.arange(spacing / 2, (X_K if lane[0] == "j" else X_B) - spacing, spacing)
    ]


@dataclass
class Placement:
    """One vehicle of a hand-made scene: ``lane`` index, position ``x`` along it (m),
    ``speed`` (m/s) and, for environmental vehicles, whether it takes the exit."""

    lane: LaneIndex
    x: float
    speed: float
    exits: bool = False


# -- road -------------------------------------------------------------------------------
#: roads (from node, to node); a road id is its position here
ROADS = (
    ("a", "b"),
    ("b", "c"),
    ("c", "d"),
    ("d", "e"),
    ("e", "h"),
    ("j", "k"),
    ("k", "b"),
    ("e", "f"),
    ("f", "g"),
)
_MID = 2 * WIDTH + AMPLITUDE  # centre line of the two sine lanes, m
_XS = {"a": 0.0, "b": X_B, "c": X_C, "d": X_D, "e": X_E, "h": X_H}
#: lanes as in highway-env's network order: (road, id, x0, y0, length, amplitude,
#: pulsation, phase, forbidden); all lanes run along +x (straight: amplitude 0)
_LANE_ROWS = (
    # main lanes 0, 1 on every main road; lane 2 beside them on b-c (the merge lane, which
    # one may not change into, as in highway-env) and d-e (the exit lane)
    [
        (r, j, _XS[a], j * WIDTH, _XS[b] - _XS[a], 0.0, 0.0, 0.0, float((a, b, j) == ("b", "c", 2)))
        for r, (a, b) in enumerate(ROADS[:5])
        for j in range(3 if (a, b) in (("b", "c"), ("d", "e")) else 2)
    ]
    # the ramps: on-ramp, its sine down to lane 2, the off-ramp's sine, the off-ramp
    + [
        (5, 0, 0.0, RAMP_Y, X_K, 0.0, 0.0, 0.0, 1.0),
        (6, 0, X_K, _MID, X_B - X_K, AMPLITUDE, np.pi / (X_B - X_K), np.pi / 2, 1.0),
        (7, 0, X_E, _MID, X_F - X_E, AMPLITUDE, np.pi / (X_F - X_E), -np.pi / 2, 1.0),
        (8, 0, X_F, RAMP_Y, X_G - X_F, 0.0, 0.0, 0.0, 1.0),
    ]
)
# highway-env orders lanes by the network's dict: e's roads are e-h (added first), e-f
_LANE_ROWS.sort(key=lambda row: [0, 1, 2, 3, 4, 6, 7, 5, 8][row[0]] * 10 + row[1])
LANES = np.array([row[2:] for row in _LANE_ROWS])  # [L, 7] float
LANE_X0, LANE_Y0, LANE_LEN, LANE_AMP, LANE_PULS, LANE_PHASE, LANE_FORBIDDEN = range(7)
LANE_ROAD = np.array([row[0] for row in _LANE_ROWS])
LANE_ID = np.array([row[1] for row in _LANE_ROWS])
#: highway-env lane index (from, to, id) of each lane row
LANE_INDEX = [(*ROADS[r], j) for r, j in zip(LANE_ROAD, LANE_ID, strict=True)]
ROAD_N_LANES = np.bincount(LANE_ROAD, minlength=len(ROADS))
ROAD_FIRST_LANE = np.array([int(np.flatnonzero(r == LANE_ROAD)[0]) for r in range(len(ROADS))])
#: roads leaving each road's end node, in highway-env's order (-1: none)
ROAD_NEXT = np.full((len(ROADS), 2), -1)
for _r, (_, _to) in enumerate(ROADS):
    _nxt = sorted(
        {LANE_ROAD[k] for k in range(len(LANES)) if ROADS[LANE_ROAD[k]][0] == _to},
        key=lambda q: int(np.flatnonzero(q == LANE_ROAD)[0]),
    )
    ROAD_NEXT[_r, : len(_nxt)] = _nxt
_NODES = sorted({n for road in ROADS for n in road})
ROAD_START_NODE = np.array([_NODES.index(a) for a, _ in ROADS])
ROAD_END_NODE = np.array([_NODES.index(b) for _, b in ROADS])
#: the lateral slot of each lane (0, 1 main lanes; 2 ramps, merge and exit lanes)
LANE_SLOT = np.where(np.isin(LANE_ROAD, [5, 6, 7, 8]), 2, LANE_ID)
EXIT_ROW = LANE_INDEX.index(EXIT_LANE)  # the lane row of the exit lane
MERGE_ROW = LANE_INDEX.index(("b", "c", 2))  # the lane row of the merge lane
GOAL_ROAD, MAIN_END_ROAD = ROADS.index(("f", "g")), ROADS.index(("e", "h"))
#: lane row of each highway-env lane index
LANE_ROW = {index: n for n, index in enumerate(LANE_INDEX)}


def lane_options(lane: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For lane rows ``lane [...]``: lanes on their road, their id there, and whether a
    lane to the right exists and may be changed into (not forbidden)."""
    n, j = ROAD_N_LANES[LANE_ROAD[lane]], LANE_ID[lane]
    right = np.minimum(lane + 1, len(LANES) - 1)
    return n, j, (j + 1 < n) & (LANES[right, LANE_FORBIDDEN] == 0)


@dataclass
class Scene:
    """What the environment reads after a step, arrays ``[E, K]`` (K: all rows)."""

    x: np.ndarray  # m
    y: np.ndarray  # m
    vx: np.ndarray  # m/s
    vy: np.ndarray  # m/s
    slot: np.ndarray  # int lateral slot of the current lane
    length: np.ndarray  # m
    present: np.ndarray  # bool
    lane: np.ndarray  # int lane row (:data:`LANES`)
    target_speed: np.ndarray  # m/s
