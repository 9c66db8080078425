"""The multi-vehicle ramp merge on highway-env: road, vehicles, per-agent accounting.

highway-env's ``MergeEnv`` tracks one controlled vehicle and its road ends after the
merge. :class:`MultiAgentMerge` subclasses it with

* the merge road (two main lanes, an on-ramp whose merge lane ends at an obstacle)
  extended by an auxiliary exit lane and an off-ramp after the merge section;
* several controlled vehicles (AVs, highway-env ``MDPVehicle``) and environmental
  vehicles (:class:`PatientIDMVehicle`: IDM + MOBIL), all placed at random on the two
  main lanes and the on-ramp, or by hand (:meth:`MultiAgentMerge.populate`);
* per-agent crash and arrival: after every simulation frame, crashed vehicles, AVs at
  the off-ramp's end (arrived) or at the main road's end (missed the exit), and
  environmental vehicles at the end of their road leave the road, so that neither
  wrecks nor finished vehicles block anyone.

The road itself (geometry, lanes, start slots): :mod:`~swarmdrl.envs.merge.road`.

It is also a (slow) highway-env environment in its own right, stepped with a tuple of
``DiscreteMetaAction`` indices and observed with highway-env's own observation types:
the "plain highway-env" baseline of ``benchmarks/merge``.
"""

from __future__ import annotations

import numpy as np
from highway_env import utils
from highway_env.envs.merge_env import MergeEnv
from highway_env.road.lane import LineType, SineLane, StraightLane
from highway_env.road.road import LaneIndex, Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.objects import Obstacle

from swarmdrl.envs.merge.road import (
    AMPLITUDE,
    END_MARGIN,
    EXIT_LANE,
    GOAL_LANE,
    LANE_ROW,
    LANE_SLOT,
    MAIN_ROADS,
    RAMP_Y,
    SPEED_LIMIT,
    WIDTH,
    X_B,
    X_C,
    X_D,
    X_E,
    X_F,
    X_G,
    X_H,
    X_K,
    Placement,
    Scene,
    start_slots,
)


class PatientIDMVehicle(IDMVehicle):
    """IDM + MOBIL that does not dead-lock behind a static obstacle.

    highway-env's MOBIL never tries a lane change below 1 m/s, so a car that stopped
    behind an obstacle (the hard task's, or the merge lane's end) waits forever, and
    while it changes lane its IDM still brakes for the obstacle in its current lane.
    Here a stopped car keeps trying MOBIL (with its safety criterion), and once a lane
    change away from an obstacle is under way it ignores that obstacle, creeping at
    ``CREEP_SPEED`` while it is more than ``CREEP_GAP`` behind it. It never changes
    into the lanes in ``avoid`` (a car that stays on the highway avoids the exit lane).
    """

    CREEP_SPEED = 5.0  # m/s
    CREEP_GAP = 1.0  # m, bumper to bumper
    avoid: frozenset = frozenset()
    # IDMVehicle's attributes that this class assigns (highway-env has no type information)
    timer: float
    target_lane_index: LaneIndex

    def change_lane_policy(self) -> None:
        if abs(self.speed) >= 1 or self.lane_index != self.target_lane_index:
            super().change_lane_policy()
            return
        if not utils.do_every(self.LANE_CHANGE_DELAY, self.timer):
            return
        self.timer = 0
        for lane_index in self.road.network.side_lanes(self.lane_index):
            lane = self.road.network.get_lane(lane_index)
            if lane.is_reachable_from(self.position) and self.mobil(lane_index):
                self.target_lane_index = lane_index
                return

    def mobil(self, lane_index: LaneIndex) -> bool:
        return lane_index not in self.avoid and super().mobil(lane_index)

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        leaving = (
            ego_vehicle is self
            and isinstance(front_vehicle, Obstacle)
            and self.lane_index != self.target_lane_index
            and front_vehicle.lane_index == self.lane_index
        )
        if not leaving:
            return super().acceleration(ego_vehicle, front_vehicle, rear_vehicle)
        gap = self.lane_distance_to(front_vehicle) - (self.LENGTH + front_vehicle.LENGTH) / 2
        if gap < self.CREEP_GAP:
            return self.COMFORT_ACC_MIN
        return self.COMFORT_ACC_MAX * (1 - (max(self.speed, 0) / self.CREEP_SPEED) ** self.DELTA)


class MultiAgentMerge(MergeEnv):
    """highway-env merge with AVs and environmental vehicles, an exit and per-agent
    accounting (see the module docstring). Extra config keys:

    ``controlled_vehicles`` (AVs), ``ev_count``, ``ev_exit_prob`` (chance that an
    environmental vehicle takes the exit), ``obstacle_x`` (x of a static obstacle on main
    lane ``obstacle_lane``, m; None: none), ``spawn_spacing`` (m between random starts),
    ``speed_range`` (initial speeds, m/s), ``ev_target_speed_range`` (m/s).

    After :meth:`advance`, ``events`` maps each AV index to ``"crashed"``, ``"arrived"``
    or ``"missed"`` for AVs that left the road during that decision step.
    """

    @classmethod
    def default_config(cls) -> dict:
        cfg = super().default_config()
        cfg.update(
            {
                "controlled_vehicles": 4,
                "ev_count": 6,
                "ev_exit_prob": 0.3,
                "obstacle_x": None,
                "obstacle_lane": 0,
                "spawn_spacing": 20.0,
                "speed_range": (20.0, 25.0),
                "ev_target_speed_range": (22.0, 28.0),
                "av_route": False,
                "action": {
                    "type": "MultiAgentAction",
                    "action_config": {"type": "DiscreteMetaAction", "target_speeds": [20, 25, 30]},
                },
                "observation": {
                    "type": "MultiAgentObservation",
                    "observation_config": {"type": "Kinematics", "vehicles_count": 16},
                },
            }
        )
        return cfg

    # -- scene ----------------------------------------------------------------------------
    def _reset(self) -> None:
        self._make_road()
        self.events: dict[int, str] = {}
        self.populate(*self._random_placements())

    def _make_road(self) -> None:
        net = RoadNetwork()
        c, s, n = LineType.CONTINUOUS_LINE, LineType.STRIPED, LineType.NONE

        def straight(a, b, x0, x1, y, lines, forbidden=False):
            lane = StraightLane(
                [x0, y], [x1, y], line_types=lines, forbidden=forbidden, speed_limit=SPEED_LIMIT
            )
            net.add_lane(a, b, lane)
            return lane

        xs = {"a": 0.0, "b": X_B, "c": X_C, "d": X_D, "e": X_E, "h": X_H}
        for a, b in MAIN_ROADS:
            open_right = (a, b) in (("b", "c"), ("d", "e"))  # lane 2 beside lane 1
            straight(a, b, xs[a], xs[b], 0.0, [c, s])
            straight(a, b, xs[a], xs[b], WIDTH, [n, s if open_right else c])
        # lane 2: the merge lane (changing into it is forbidden, as in highway-env) ...
        merge = straight("b", "c", X_B, X_C, 2 * WIDTH, [n, c], forbidden=True)
        # ... and the auxiliary lane that leads to the off-ramp
        straight("d", "e", X_D, X_E, 2 * WIDTH, [n, c])
        # on-ramp: straight, then a half sine down to lane 2; the off-ramp mirrors it
        straight("j", "k", 0.0, X_K, RAMP_Y, [c, c], forbidden=True)
        mid = 2 * WIDTH + AMPLITUDE
        pulsation = np.pi / (X_B - X_K)
        net.add_lane(
            "k",
            "b",
            SineLane(
                [X_K, mid],
                [X_B, mid],
                AMPLITUDE,
                pulsation,
                np.pi / 2,
                line_types=[c, c],
                forbidden=True,
                speed_limit=SPEED_LIMIT,
            ),
        )
        net.add_lane(
            "e",
            "f",
            SineLane(
                [X_E, mid],
                [X_F, mid],
                AMPLITUDE,
                np.pi / (X_F - X_E),
                -np.pi / 2,
                line_types=[c, c],
                forbidden=True,
                speed_limit=SPEED_LIMIT,
            ),
        )
        straight("f", "g", X_F, X_G, RAMP_Y, [c, c], forbidden=True)
        road = Road(
            network=net, np_random=self.np_random, record_history=self.config["show_trajectories"]
        )
        road.objects.append(Obstacle(road, merge.position(merge.length, 0)))
        if self.config["obstacle_x"] is not None:  # main lanes are straight: y = lane x width
            y = self.config["obstacle_lane"] * WIDTH
            road.objects.append(Obstacle(road, [self.config["obstacle_x"], y]))
        self.road = road

    def _random_placements(self) -> tuple[list[Placement], list[Placement]]:
        """Random distinct start slots on the three spawn lanes (``spawn_spacing`` apart,
        jittered), speeds from ``speed_range``; AVs and EVs mixed at random."""
        cfg, rng = self.config, self.np_random
        gap = cfg["spawn_spacing"]
        slots = start_slots(gap)
        n_av, n_ev = cfg["controlled_vehicles"], cfg["ev_count"]
        if n_av + n_ev > len(slots):
            raise ValueError(f"{n_av + n_ev} vehicles do not fit in {len(slots)} start slots")
        pick = rng.permutation(len(slots))[: n_av + n_ev]
        jitter = rng.uniform(-0.2 * gap, 0.2 * gap, n_av + n_ev)
        speeds = rng.uniform(*cfg["speed_range"], n_av + n_ev)
        exits = rng.random(n_ev) < cfg["ev_exit_prob"]
        place = [
            Placement(slots[k][0], slots[k][1] + j, v)
            for k, j, v in zip(pick, jitter, speeds, strict=True)
        ]
        for p, e in zip(place[n_av:], exits, strict=True):
            p.exits = bool(e)
        return place[:n_av], place[n_av:]

    def populate(self, avs: list[Placement], evs: list[Placement]) -> None:
        """Put AVs and environmental vehicles on the road (replacing any vehicles)."""
        road, cfg = self.road, self.config
        road.vehicles = []
        self.events = {}
        self.controlled_vehicles = []
        make_av = self.action_type.vehicle_class
        for p in avs:
            v = make_av(road, road.network.get_lane(p.lane).position(p.x, 0.0), speed=p.speed)
            if cfg["av_route"]:  # follow_road then takes the off-ramp at e from any lane
                v.plan_route_to("g")
            self.controlled_vehicles.append(v)
            road.vehicles.append(v)
        lo, hi = cfg["ev_target_speed_range"]
        for p in evs:
            lane = road.network.get_lane(p.lane)
            v = PatientIDMVehicle(road, lane.position(p.x, 0.0), lane.heading_at(p.x), p.speed)
            v.target_speed = float(self.np_random.uniform(lo, hi))
            v.plan_route_to("g" if p.exits else "h")
            # Lane wishes along the route steer MOBIL: an exiting car heads for the exit
            # lane; no other wish (plan_route_to pins the first road's lane: no change).
            v.route = [(*r[:2], 2 if p.exits and r[:2] == EXIT_LANE[:2] else None) for r in v.route]
            v.avoid = frozenset() if p.exits else frozenset({EXIT_LANE})
            road.vehicles.append(v)
        self.define_spaces()  # bind the action and observation types to the new AVs

    # -- dynamics -------------------------------------------------------------------------
    def advance(self, actions: tuple[int, ...]) -> None:
        """One decision step: AV ``actions`` (``DiscreteMetaAction`` indices), then
        ``simulation_frequency / policy_frequency`` frames; fills ``events``."""
        self.time += 1 / self.config["policy_frequency"]
        self._simulate(actions)

    def _simulate(self, action=None) -> None:
        frames = int(self.config["simulation_frequency"] // self.config["policy_frequency"])
        dt = 1 / self.config["simulation_frequency"]
        self.events = {}
        if action is not None:
            self.action_type.act(action)
        for _ in range(frames):
            self.road.act()
            self.road.step(dt)
            self.steps += 1
            self._retire()

    def _retire(self) -> None:
        """Take crashed and finished vehicles off the road, recording AV events."""
        index = {id(v): i for i, v in enumerate(self.controlled_vehicles)}
        keep = []
        for v in self.road.vehicles:
            i = index.get(id(v))
            lane = self.road.network.get_lane(v.lane_index)
            at_end = (
                v.lane_index[:2] in (GOAL_LANE[:2], ("e", "h"))
                and lane.local_coordinates(v.position)[0] > lane.length - END_MARGIN
            )
            if v.crashed:
                event = "crashed"
            elif at_end:
                event = "arrived" if v.lane_index[:2] == GOAL_LANE[:2] else "missed"
            else:
                keep.append(v)
                continue
            if i is not None:
                self.events[i] = event
        self.road.vehicles = keep

    # -- plain highway-env interface (the benchmark baseline) -------------------------------
    def _rewards(self, action) -> dict[str, float]:
        return {
            "arrived": sum(e == "arrived" for e in self.events.values()),
            "crashed": sum(e == "crashed" for e in self.events.values()),
        }

    def _reward(self, action) -> float:
        r = self._rewards(action)
        return 100.0 * r["arrived"] - 50.0 * r["crashed"]

    def _is_terminated(self) -> bool:
        on_road = {id(v) for v in self.road.vehicles}
        return not any(id(v) in on_road for v in self.controlled_vehicles)

    def _info(self, obs, action=None) -> dict:
        return {"events": dict(self.events)}


class HighwayBatch:
    """``E`` :class:`MultiAgentMerge` simulations stepped one after another, with the
    interface of :class:`~swarmdrl.envs.merge.fast.FastMerge` (the reference backend of
    ``merge-v0``): rows of :meth:`scene` are the AVs (by index, present while on the
    road), then the cars on the road, then the obstacles."""

    def __init__(self, num_envs: int, config: dict, n_av: int, n_ev: int, n_obstacles: int):
        self.sims = [MultiAgentMerge(config=config) for _ in range(num_envs)]
        self.E, self.n_av, self.K = num_envs, n_av, n_av + n_ev + n_obstacles

    def reset(self, env_ids: np.ndarray, seeds: np.ndarray | list[int]) -> None:
        for e, seed in zip(env_ids, seeds, strict=True):
            self.sims[e].reset(seed=int(seed))

    def place(self, env: int, avs: list[Placement], evs: list[Placement]) -> None:
        self.sims[env].populate(avs, evs)

    def advance(self, actions: np.ndarray) -> np.ndarray:
        """Meta-actions ``[E, n_av]``; returns each AV's event ``[E, n_av]`` (0 none,
        1 crashed, 2 arrived, 3 missed: :mod:`~swarmdrl.envs.merge.fast`'s codes)."""
        codes = {"crashed": 1, "arrived": 2, "missed": 3}
        events = np.zeros((self.E, self.n_av), np.int64)
        for e, sim in enumerate(self.sims):
            sim.advance(tuple(int(a) for a in actions[e]))
            for k, event in sim.events.items():
                events[e, k] = codes[event]
        return events

    def scene(self):
        """The simulations gathered into a :class:`~swarmdrl.envs.merge.road.Scene`."""
        E, N, K = self.E, self.n_av, self.K
        x, y, vx, vy, length, target = (np.zeros((E, K)) for _ in range(6))
        lane = np.zeros((E, K), np.int64)
        present = np.zeros((E, K), bool)
        for e, sim in enumerate(self.sims):
            on_road = {id(v) for v in sim.road.vehicles}
            rows = [(i, v) for i, v in enumerate(sim.controlled_vehicles) if id(v) in on_road]
            avs = {id(v) for v in sim.controlled_vehicles}
            others = [v for v in sim.road.vehicles if id(v) not in avs] + sim.road.objects
            rows += list(enumerate(others, start=N))
            for k, v in rows:
                x[e, k], y[e, k] = v.position
                vx[e, k], vy[e, k] = v.speed * np.cos(v.heading), v.speed * np.sin(v.heading)
                lane[e, k], length[e, k], present[e, k] = LANE_ROW[v.lane_index], v.LENGTH, True
                target[e, k] = getattr(v, "target_speed", 0.0)
        return Scene(x, y, vx, vy, LANE_SLOT[lane], length, present, lane, target)

    def render(self, env: int = 0) -> np.ndarray:
        sim = self.sims[env]
        sim.render_mode = "rgb_array"
        return sim.render()

    def close(self) -> None:
        for sim in self.sims:
            sim.close()
