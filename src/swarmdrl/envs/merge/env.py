"""``merge-v0``: autonomous vehicles merge onto a highway and leave it by the off-ramp
(thesis chapter 4), on one of two backends (``backend``):

* ``"highway"`` (the reference): ``E`` highway-env simulations
  (:class:`~swarmdrl.envs.merge.highway.MultiAgentMerge`) stepped one after another;
* ``"fast"``: the same road, vehicles and rules as arrays
  (:class:`~swarmdrl.envs.merge.fast.FastMerge`, numba), trajectory for trajectory the
  same as highway-env's from the same state (``tests/test_merge_fast.py``), and the same
  random scenes from the same seed.

Either backend's scene is an ``[E, K]`` :class:`~swarmdrl.envs.merge.road.Scene`; the
observations, rewards and the Safety Check are computed on it at once
(:mod:`~swarmdrl.envs.merge.ttc`, :mod:`~swarmdrl.envs.merge.safety`).

Per decision step (1 s, 15 simulation frames by default) each AV picks one of
highway-env's meta-actions (0 lane left, 1 idle, 2 lane right, 3 faster, 4 slower; target
speeds 20, 25, 30 m/s). With ``safety`` set, the Safety Check System (Algorithm 5)
replaces actions whose time to collision is below ``safety`` seconds; the executed actions
are in ``info["executed_action"]``, the replaced ones in ``info["action_replaced"]``.

Reward per AV and step (Eq. 4.2, Table 4.2): -50 when it crashes, +100 when it arrives at
the off-ramp's end, 0.2 x its speed scaled from 20-30 m/s to 0-1 while it drives (other
readings of this r_s: ``speed_reward``), -0.05 for a lane-change action. An AV that crashes, arrives, or reaches the main road's end
(missed the exit) is terminated and taken off the road. An episode ends when no AV is
left, or is truncated after ``max_steps`` decision steps (50 s: an AV starting last at
20 m/s needs about 37 s to the goal). Episode metrics: ``reward`` (mean per AV),
``length``, ``arrivals``, ``collisions`` (crashed AVs), ``missed``, ``speed`` (mean AV
speed while driving, m/s, over all AV-steps), ``speed_per_av`` (each AV's mean speed, then
the mean over AVs, m/s), ``replaced`` (actions the Safety Check replaced).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium import spaces

from swarmdrl.envs.core import BatchedEnv, Info, wrap_step_info
from swarmdrl.envs.merge.fast import FastMerge
from swarmdrl.envs.merge.highway import HighwayBatch
from swarmdrl.envs.merge.road import X_H, Placement, lane_options, start_slots
from swarmdrl.envs.merge.safety import safety_check
from swarmdrl.envs.merge.ttc import MotionModel, Traffic, option_ttc, ttc_one_hot
from swarmdrl.validation import ConfigError, build, param

TASKS = {  # thesis section 4.3.1
    "simple": {"num_agents": 4, "num_evs": 6, "obstacle": False},
    "hard": {"num_agents": 8, "num_evs": 8, "obstacle": True},
}
LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)
# (speed option, lane option) of each action; options: slower/current/faster, left/current/right
ACTION_OPTIONS = np.array([[1, 0], [1, 1], [1, 2], [2, 1], [0, 1]])
KIN_ROWS = 16
KIN_X, KIN_Y, KIN_V = 100.0, 15.0, 40.0  # normalisation of the kinematic features, m, m/s
TTC_BINS = 10
SPAWN_SPACING = 20.0  # m between random starts


@dataclass
class MergeParams:
    """Parameters of ``merge-v0`` (metres, seconds, m/s). ``num_agents``, ``num_evs``
    and ``obstacle`` default to the task's (simple: 4, 6, no; hard: 8, 8, yes)."""

    task: Literal["simple", "hard"] = param("simple", doc="thesis task: 'simple' or 'hard'")
    backend: Literal["highway", "fast"] = param(
        "fast", doc="simulator: our vectorised one, or highway-env (the reference)"
    )
    obs: Literal["kinematic", "ttc"] = param("kinematic", doc="16 x 5 kinematics or 3 x 3 x 10 TTC")
    safety: float | None = param(None, gt=0, doc="Safety Check threshold, s (None: off)")
    safety_undecided: Literal["ignore", "current"] = param(
        "ignore",
        doc="Safety Check: AVs not yet decided are ignored (thesis Algorithm 5) or seen at "
        "their present lane and speed",
    )
    num_agents: int | None = param(None, ge=1, le=12, doc="AVs (None: the task's)")
    num_evs: int | None = param(None, ge=0, le=16, doc="environmental vehicles (None: the task's)")
    obstacle: bool | None = param(None, doc="static obstacle on a main lane (None: the task's)")
    obstacle_x: float = param(380.0, ge=0, le=X_H, doc="x of that obstacle, m")
    obstacle_lane: int = param(
        0,
        ge=0,
        le=1,
        doc="main lane of that obstacle: 0 (the left, ours) or 1 (the one the ramp merges "
        "into); the thesis says only 'in the middle of the main lane'",
    )
    ev_exit_prob: float = param(0.3, ge=0, le=1, doc="chance an environmental vehicle exits")
    initial_speeds: list[float] = param(
        default_factory=lambda: [20.0, 25.0], ge=0, doc="range of every vehicle's start speed, m/s"
    )
    ev_target_speeds: list[float] = param(
        default_factory=lambda: [22.0, 28.0],
        ge=0,
        doc="range of the environmental vehicles' target (IDM desired) speeds, m/s",
    )
    av_route: bool = param(
        False,
        doc="the AVs follow a route to the goal (highway-env's plan_route_to, a reading): at "
        "the end of the exit section they take the off-ramp from any lane; False: only "
        "from the exit lane (else they miss the exit)",
    )
    max_steps: int = param(50, ge=1, doc="decision steps before truncation")
    simulation_frequency: int = param(15, ge=1, doc="highway-env frames per second")
    policy_frequency: int = param(1, ge=1, doc="decisions per second")
    target_speeds: list[float] = param(
        default_factory=lambda: [20.0, 25.0, 30.0],
        doc="speeds the AVs' faster / slower actions track",
    )
    collision_reward: float = param(-50.0, doc="reward when an AV crashes")
    arrival_reward: float = param(100.0, doc="reward when an AV reaches the off-ramp's end")
    high_speed_reward: float = param(0.2, doc="r_s: see speed_reward")
    speed_reward: Literal["scaled", "faster", "rose"] = param(
        "scaled",
        doc="Table 4.2's r_s ('the reward when the vehicle speeds up'), readings: 'scaled' "
        "(highway-env's term: r_s x the speed mapped from the slowest to the fastest target "
        "speed onto 0-1, each decision), 'faster' (r_s for each decision whose executed "
        "action is 'faster'), 'rose' (r_s for each decision in which the AV's speed rose)",
    )
    speed_reward_range: list[float] | None = param(
        None,
        doc="speeds the 'scaled' r_s maps onto 0-1, m/s: None (ours) the slowest and "
        "fastest target speeds, clipped to 0-1; [low, high] as highway-env merge-v0's "
        "reward_speed_range (its [20, 30] whatever the target speeds), not clipped: "
        "below low the term is negative",
    )
    lane_change_reward: float = param(-0.05, doc="reward per lane-change action")
    ttc_horizon: float = param(
        10.0, gt=0, doc="horizon of the TTC prediction (observation and Safety Check), s"
    )

    def validate(self, where: str) -> None:
        task = TASKS[self.task]
        for key in ("num_agents", "num_evs", "obstacle"):
            if getattr(self, key) is None:
                setattr(self, key, task[key])
        assert self.num_agents is not None and self.num_evs is not None  # the task's, or set
        slots = len(start_slots(SPAWN_SPACING))
        if self.num_agents + self.num_evs > slots:
            raise ConfigError(
                f"{where}.num_evs: num_agents + num_evs must be <= {slots} (start slots)"
            )
        if len(self.target_speeds) < 2 or sorted(self.target_speeds) != self.target_speeds:
            raise ConfigError(f"{where}.target_speeds: allowed: >= 2 increasing speeds")
        rng = self.speed_reward_range
        if rng is not None and (len(rng) != 2 or rng[0] >= rng[1]):
            raise ConfigError(
                f"{where}.speed_reward_range: allowed: None or [low, high], low < high"
            )
        for key in ("initial_speeds", "ev_target_speeds"):
            lo_hi = getattr(self, key)
            if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
                raise ConfigError(f"{where}.{key}: allowed: [low, high] with low <= high, m/s")


class MergeEnv(BatchedEnv):
    """Observations (float32), per AV:

    * ``kinematic``: ``[16, 5]`` rows (presence, x, y, vx, vy): the AV itself (x / 760 m,
      y / 15 m, velocity / 40 m/s), then the 15 nearest vehicles and obstacles relative to
      it (x / 100 m, y / 15 m, velocity / 40 m/s, clipped to [-1, 1]); absent rows are 0.
    * ``ttc``: ``[3, 3, 10]``: for each target speed (slower, current, faster) and lane
      (left, current, right) a one-hot of the TTC in 1-s bins (zeros: none within 10 s;
      a lane that does not exist here reads as a collision now).

    Actions: ``MultiDiscrete([5])`` (see the module docstring).
    """

    env_id = "merge-v0"
    Params = MergeParams
    default_num_agents = TASKS["simple"]["num_agents"]
    action_names = (("lane left", "idle", "lane right", "faster", "slower"),)

    def __init__(
        self, num_envs: int = 1, seed: int | None = None, params: MergeParams | None = None
    ):
        self.p = p = params or build(MergeParams, {}, "merge-v0 params")
        # MergeParams.validate filled in the task's
        assert p.num_agents is not None and p.num_evs is not None and p.obstacle is not None
        self.num_envs, self.num_agents = E, N = num_envs, p.num_agents
        # [low, high] pairs (MergeParams.validate checked)
        speed_range = (p.initial_speeds[0], p.initial_speeds[1])
        ev_target_speed_range = (p.ev_target_speeds[0], p.ev_target_speeds[1])
        config: dict[str, Any] = {
            "controlled_vehicles": N,
            "ev_count": p.num_evs,
            "ev_exit_prob": p.ev_exit_prob,
            "obstacle_x": p.obstacle_x if p.obstacle else None,
            "obstacle_lane": p.obstacle_lane,
            "spawn_spacing": SPAWN_SPACING,
            "speed_range": speed_range,
            "ev_target_speed_range": ev_target_speed_range,
            "av_route": p.av_route,
            "simulation_frequency": p.simulation_frequency,
            "policy_frequency": p.policy_frequency,
            "action": {
                "type": "MultiAgentAction",
                "action_config": {"type": "DiscreteMetaAction", "target_speeds": p.target_speeds},
            },
            "observation": {"type": "Kinematics"},  # computed by highway-env at reset only
        }
        self.num_obstacles = 1 + int(p.obstacle)
        self.K = N + p.num_evs + self.num_obstacles
        self.sim: FastMerge | HighwayBatch
        if p.backend == "fast":
            self.sim = FastMerge(
                E,
                N,
                p.num_evs,
                config["obstacle_x"],
                obstacle_lane=p.obstacle_lane,
                target_speeds=tuple(p.target_speeds),
                simulation_frequency=p.simulation_frequency,
                policy_frequency=p.policy_frequency,
                ev_exit_prob=p.ev_exit_prob,
                spawn_spacing=SPAWN_SPACING,
                speed_range=speed_range,
                ev_target_speed_range=ev_target_speed_range,
                av_route=p.av_route,
            )
        else:
            self.sim = HighwayBatch(E, config, N, p.num_evs, self.num_obstacles)
        self.speeds = np.asarray(p.target_speeds, float)
        self.model = MotionModel(horizon=p.ttc_horizon)
        self.observation_space = (
            spaces.Box(-1.0, 1.0, (KIN_ROWS, 5), np.float32)
            if p.obs == "kinematic"
            else spaces.Box(0.0, 1.0, (3, 3, TTC_BINS), np.float32)
        )
        self.action_space = spaces.MultiDiscrete([5])
        self.rng = np.random.default_rng(seed)
        self._active = np.ones((E, N), bool)
        self.t = np.zeros(E, np.int64)
        self.ep: dict[str, np.ndarray] = {
            k: np.zeros((E, N)) for k in ("return", "speed", "driving")
        }
        self.ep_count: dict[str, np.ndarray] = {
            k: np.zeros(E, np.int64) for k in ("arrived", "crashed", "missed", "replaced")
        }
        self._reset_envs(np.arange(E))
        self._scene()

    # -- protocol -------------------------------------------------------------------------
    @property
    def active(self) -> np.ndarray:
        return self._active

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, Info]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs))
        return self._scene(), {}

    def reset_envs(self, env_ids: np.ndarray, **params: Any) -> np.ndarray:
        if params:
            raise ConfigError(f"reset_envs: {self.env_id} has no reset-time parameters")
        ids = np.asarray(env_ids, np.int64)
        self._reset_envs(ids)
        return self._scene()[ids]

    def place(self, env: int, avs: list[Placement], evs: list[Placement]) -> np.ndarray:
        """A hand-made scene in environment ``env`` (exactly ``num_agents`` AVs, at most
        ``num_evs`` environmental vehicles), as a new episode; returns its observations
        ``[N, *obs_shape]`` (tests and demonstrations)."""
        if len(avs) != self.num_agents or len(evs) > self.p.num_evs:
            raise ValueError(f"place: need {self.num_agents} AVs and <= {self.p.num_evs} others")
        self._reset_envs(np.array([env]))
        self.sim.place(env, avs, evs)
        return self._scene()[env]

    def step(self, actions: np.ndarray):
        p, E, N = self.p, self.num_envs, self.num_agents
        chosen = self.check_actions(actions)[..., 0]
        act = self._active.copy()
        # the speeds before the step, for the 'rose' reading of r_s only (a hot path)
        speed_before = self.traffic.v[:, :N].copy() if p.speed_reward == "rose" else None
        executed, replaced = chosen, np.zeros((E, N), bool)
        if p.safety is not None:
            res = safety_check(
                self.traffic,
                chosen,
                act,
                *self.options,
                ACTION_OPTIONS,
                p.safety,
                self.model,
                self.grid,
                p.safety_undecided,
            )
            executed, replaced = np.where(act, res.actions, chosen), res.replaced & act
        events = self.sim.advance(np.where(act, executed, IDLE))[:, :N]
        crashed, arrived, missed = ((events == code) & act for code in (1, 2, 3))
        left = crashed | arrived | missed
        self._active = act & ~left
        obs = self._scene()
        speed = self.traffic.v[:, :N]
        driving = act & ~left
        reward = (
            p.collision_reward * crashed
            + p.arrival_reward * arrived
            + p.high_speed_reward * self._speed_term(speed, speed_before, executed) * driving
            + p.lane_change_reward * ((executed == LEFT) | (executed == RIGHT))
        )
        reward = np.where(act, reward, 0.0).astype(np.float32)
        self.ep["return"] += reward
        self.ep["speed"] += np.where(driving, speed, 0.0)
        self.ep["driving"] += driving
        for key, flags in (
            ("arrived", arrived),
            ("crashed", crashed),
            ("missed", missed),
            ("replaced", replaced),
        ):
            self.ep_count[key] += flags.sum(1)
        self.t += 1
        timeout = self.t >= p.max_steps
        truncated = self._active & timeout[:, None]
        done = timeout | ~self._active.any(1)
        metrics = final_obs = None
        if done.any():
            metrics = {
                "reward": self.ep["return"].mean(1).astype(np.float32),
                "length": self.t.copy(),
                "arrivals": self.ep_count["arrived"].copy(),
                "collisions": self.ep_count["crashed"].copy(),
                "missed": self.ep_count["missed"].copy(),
                "speed": (self.ep["speed"].sum(1) / np.maximum(self.ep["driving"].sum(1), 1)),
                "speed_per_av": self._speed_per_av(),
                "replaced": self.ep_count["replaced"].copy(),
            }
            final_obs = obs.copy()
            ids = np.flatnonzero(done)
            self._reset_envs(ids)
            obs[ids] = self._scene()[ids]
        info = {"executed_action": executed[..., None], "action_replaced": replaced}
        return obs, reward, left & act, truncated, wrap_step_info(info, done, final_obs, metrics)

    def _speed_per_av(self) -> np.ndarray:
        """Each AV's mean speed while it drove, averaged over the AVs that drove, ``[E]``
        m/s: every AV counts once, where ``speed`` weights each by its driving steps (so
        a queued AV more than one that arrived fast); the thesis' "velocity of autonomous
        vehicles" may be either."""
        drove = self.ep["driving"] > 0
        own = self.ep["speed"] / np.maximum(self.ep["driving"], 1)
        return np.where(drove, own, 0.0).sum(1) / np.maximum(drove.sum(1), 1)

    def _speed_term(
        self, speed: np.ndarray, before: np.ndarray | None, executed: np.ndarray
    ) -> np.ndarray:
        """What ``high_speed_reward`` multiplies, ``[E, N]``, under :attr:`speed_reward`."""
        if self.p.speed_reward == "faster":
            return (executed == FASTER).astype(float)
        if self.p.speed_reward == "rose":
            assert before is not None  # step keeps the speeds before it for this reading
            return (speed > before + 1e-6).astype(float)
        if self.p.speed_reward_range is not None:  # highway-env merge-v0's lmap
            lo, hi = self.p.speed_reward_range
            return (speed - lo) / (hi - lo)
        lo, hi = self.speeds[0], self.speeds[-1]
        return np.clip((speed - lo) / (hi - lo), 0, 1)

    def render(self, env: int = 0, view: str | None = "top") -> np.ndarray:
        """An RGB frame ``[H, W, 3]`` of environment ``env`` from above, whatever ``view``
        says (highway-env's renderer, or the fast backend's top view of the whole road)."""
        return self.sim.render(env)

    def close(self) -> None:
        if isinstance(self.sim, HighwayBatch):
            self.sim.close()

    def get_state(self) -> dict[str, Any]:
        """A snapshot (fast backend only: highway-env's objects have no state arrays)."""
        if not isinstance(self.sim, FastMerge):
            raise NotImplementedError("merge-v0: get_state() needs backend='fast'")
        return copy.deepcopy(
            {
                "sim": self.sim.get_state(),
                "rng": self.rng.bit_generator.state,
                "active": self._active,
                "t": self.t,
                "ep": self.ep,
                "ep_count": self.ep_count,
            }
        )

    def set_state(self, state: dict[str, Any]) -> None:
        if not isinstance(self.sim, FastMerge):
            raise NotImplementedError("merge-v0: set_state() needs backend='fast'")
        state = copy.deepcopy(state)
        self.sim.set_state(state["sim"])
        self.rng.bit_generator.state = state["rng"]
        self._active[:], self.t[:] = state["active"], state["t"]
        for key in self.ep:
            self.ep[key][:] = state["ep"][key]
        for key in self.ep_count:
            self.ep_count[key][:] = state["ep_count"][key]
        self._scene()  # the traffic and options the next step's Safety Check reads

    # -- internals ------------------------------------------------------------------------
    def _reset_envs(self, ids: np.ndarray) -> None:
        # one seed per scene, drawn alike for both backends: the same seed, the same scenes
        self.sim.reset(ids, [int(self.rng.integers(2**31)) for _ in ids])
        self._active[ids] = True
        self.t[ids] = 0
        for arr in (*self.ep.values(), *self.ep_count.values()):
            arr[ids] = 0

    def _scene(self) -> np.ndarray:
        """Gather every simulation into arrays (``self.traffic``, the AVs' lane and speed
        options ``self.options``) and return the observations ``[E, N, *obs_shape]``."""
        N = self.num_agents
        sc = self.sim.scene()
        x, y, vx, vy, lane, present = sc.x, sc.y, sc.vx, sc.vy, sc.slot, sc.present
        _, lane_id, right_ok = lane_options(sc.lane[:, :N])  # on the AV's current road
        target = sc.target_speed[:, :N]
        self.traffic = Traffic(x, vx, lane, sc.length, present)
        # options: lanes left / current / right, target speeds slower / current / faster
        slot = lane[:, :N]
        lanes = slot[..., None] + np.array([-1, 0, 1])
        lane_ok = np.stack([lane_id > 0, np.ones_like(right_ok), right_ok], -1)
        idx = np.abs(vx[:, :N, None] - self.speeds).argmin(-1)  # MDPVehicle.speed_to_index
        top = len(self.speeds) - 1
        speeds = np.stack(
            [self.speeds[np.maximum(idx - 1, 0)], target, self.speeds[np.minimum(idx + 1, top)]], -1
        )
        self.options = (lanes, speeds, lane_ok)
        self.grid = None  # the option TTCs [E, N, 3, 3], kept for the Safety Check
        if self.p.obs == "ttc":
            self.grid = option_ttc(self.traffic, lanes, speeds, lane_ok, model=self.model)
            obs = ttc_one_hot(self.grid, TTC_BINS)
        else:
            obs = self._kinematics(x, y, vx, vy, present)
        obs[~self._active] = 0.0
        return obs

    def _kinematics(self, x, y, vx, vy, present) -> np.ndarray:
        """The ``[E, N, 16, 5]`` kinematic observation from ``[E, K]`` arrays."""
        E, N = self.num_envs, self.num_agents
        feat = np.stack([present, x, y, vx, vy], -1).astype(float)  # [E, K, 5]
        ego = feat[:, :N]
        rel = feat[:, None, :, 1:] - ego[:, :, None, 1:]  # [E, N, K, 4]
        dist = np.hypot(rel[..., 0], rel[..., 1])
        seen = present[:, None, :] & ~np.eye(N, self.K, dtype=bool)
        dist = np.where(seen, dist, np.inf)
        near = np.argsort(dist, axis=-1, kind="stable")[..., : KIN_ROWS - 1]
        rel_near = np.take_along_axis(rel, near[..., None], 2) / [KIN_X, KIN_Y, KIN_V, KIN_V]
        valid = np.isfinite(np.take_along_axis(dist, near, 2))[..., None]
        obs = np.zeros((E, N, KIN_ROWS, 5), np.float32)
        obs[:, :, 0] = np.stack(
            [
                present[:, :N],
                x[:, :N] / X_H,
                y[:, :N] / KIN_Y,
                vx[:, :N] / KIN_V,
                vy[:, :N] / KIN_V,
            ],
            -1,
        )
        rows = np.concatenate([np.ones_like(valid, float), np.clip(rel_near, -1, 1)], -1)
        obs[:, :, 1 : 1 + near.shape[-1]] = np.where(valid, rows, 0.0)
        return obs
