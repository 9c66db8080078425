"""Time-to-collision and the Safety Check System of thesis chapter 4 (Eq. 4.1, Algorithm 5).

Nothing here knows a simulator: vehicles are arrays, batched over ``B`` scenes of ``K``
vehicles (rows ``0 .. N-1`` of each scene are the autonomous vehicles, the AVs), with
lanes as integer slots (a lane change moves one slot) and positions along the road.
Every function is vectorised over scenes, AVs, options and vehicles with NumPy; the
only Python loop is the one over the ``N`` ranks of Algorithm 5, which is sequential by
definition (each AV sees the decisions of the AVs before it).

* :func:`ttc`: Eq. 4.1 for two vehicles in the plane, at constant velocities.
* :func:`option_ttc`: the TTC of each AV if it drives to a lane at a target speed,
  reached under uniform speed, acceleration or deceleration (``MotionModel``), against
  every other vehicle moving at constant speed; static obstacles are vehicles of speed 0.
* :func:`ttc_one_hot`: the observation's TTC bins.
* :func:`safety_check`: Algorithm 5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def ttc(rel_pos: np.ndarray, rel_vel: np.ndarray, radius: float | np.ndarray = 0.0) -> np.ndarray:
    """Time to collision of two vehicles at constant velocities (thesis Eq. 4.1).

    ``TTC = |R| / (|V| cos<R, -V>)``: the distance over the speed at which it closes.

    Args:
        rel_pos: ``R``, position of the other vehicle minus the ego's, m, ``[..., 2]``.
        rel_vel: ``V``, velocity of the other vehicle minus the ego's, m/s, ``[..., 2]``.
        radius: subtracted from ``|R|`` (the distance at which they touch, m), ``[...]``;
            0 gives Eq. 4.1 as printed (centre to centre).

    Returns:
        seconds ``[...]``: 0 where touching or closer (``|R| <= radius``), whatever the
        relative velocity (the convention of :func:`option_ttc`); else inf where not
        closing.
    """
    rel_pos, rel_vel = np.asarray(rel_pos, float), np.asarray(rel_vel, float)
    dist = np.linalg.norm(rel_pos, axis=-1)
    closing = -(rel_pos * rel_vel).sum(-1) / np.where(dist > 0, dist, 1.0)
    gap = dist - radius
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(closing > 0, gap / closing, np.inf)
    return np.where(gap <= 0, 0.0, out)


@dataclass(frozen=True)
class MotionModel:
    """How an AV's future is predicted for its TTC (seconds, m/s^2).

    The AV goes from its speed to the option's target speed at constant ``accel`` or
    ``decel`` (uniform speed when they are equal) and keeps it; everyone else keeps their
    speed and lane. Collisions are looked for every ``dt`` up to ``horizon`` and timed by
    linear interpolation between samples (exact for uniform motion). During a lane change,
    vehicles in the AV's current lane still count for collisions timed within
    ``change_time`` (``<=``, whatever ``dt``: the window applies to the interpolated time).
    """

    horizon: float = 10.0
    dt: float = 0.1
    accel: float = 3.0
    decel: float = 5.0
    change_time: float = 1.0


@dataclass
class Traffic:
    """``B`` scenes of ``K`` vehicles; rows ``0 .. N-1`` are the AVs. Arrays ``[B, K]``."""

    x: np.ndarray  # position along the road, m
    v: np.ndarray  # speed along the road, m/s (0: a static obstacle)
    lane: np.ndarray  # int lane slot
    length: np.ndarray  # m
    present: np.ndarray  # bool: on the road (absent rows are ignored)


def option_ttc(
    traffic: Traffic,
    lanes: np.ndarray,
    speeds: np.ndarray,
    lane_ok: np.ndarray,
    visible: np.ndarray | None = None,
    egos: np.ndarray | None = None,
    model: MotionModel = MotionModel(),
) -> np.ndarray:
    """TTC of AVs for every combination of a target speed and a target lane.

    Vehicles are intervals along the road (their lengths); a collision is the first
    time two intervals touch. Touching or overlapping already (gap <= 0) is TTC 0, a
    collision now, whatever the relative speed: a safety system treats contact as a
    collision, the value then cannot flip between 0, noise and inf with float rounding
    of equal speeds, and it matches :func:`ttc`.

    What the options mean is the caller's: ``merge-v0`` gives each AV the target speeds
    its slower / idle / faster actions would set (``MDPVehicle``: one speed index below
    or above the index of its present speed, or its target speed kept), so the "current
    speed" option is the AV's *target* speed, not its present one as the thesis words it
    (section 4.3.2): it is where the idle action drives, and they only differ while the
    AV is still reaching a target it was given.

    Args:
        traffic: the scenes.
        lanes: int ``[B, n, L]`` lane slots the ego AVs may drive to.
        speeds: ``[B, n, S]`` target speeds they may take, m/s.
        lane_ok: bool ``[B, n, L]``: that lane exists here (else the TTC is 0).
        visible: bool ``[B, n, K]``: which vehicles each ego takes into account
            (default: every present vehicle); an ego never sees itself.
        egos: int ``[B, n]`` rows of the ego AVs (default: ``0 .. N-1`` with ``n = N``).
        model: the prediction (see :class:`MotionModel`).

    Returns:
        seconds ``[B, n, S, L]``; inf where no collision is predicted within the horizon.
    """
    B, K = traffic.x.shape
    n = lanes.shape[1]
    egos = np.broadcast_to(np.arange(n), (B, n)) if egos is None else egos
    xe, ve, le, lane_e = (np.take_along_axis(a, egos, 1)
                          for a in (traffic.x, traffic.v, traffic.length, traffic.lane))  # fmt: skip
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


def ttc_one_hot(ttc_s: np.ndarray, bins: int = 10, bin_s: float = 1.0) -> np.ndarray:
    """One-hot of ``ttc_s`` (seconds, ``[...]``) in ``bins`` bins of ``bin_s`` seconds,
    float32 ``[..., bins]``; all zeros when the TTC is beyond the last bin."""
    idx = np.floor(np.asarray(ttc_s) / bin_s)
    hot = idx[..., None] == np.arange(bins)
    return hot.astype(np.float32)


@dataclass
class SafetyResult:
    """What :func:`safety_check` decided, arrays ``[B, N]``."""

    actions: np.ndarray  # int: the actions to execute
    replaced: np.ndarray  # bool: the policy's action was replaced
    ttc_chosen: np.ndarray  # s: TTC of the policy's action when the AV's turn came
    ttc_executed: np.ndarray  # s: TTC of the executed action, same scene (>= ttc_chosen)
    order: np.ndarray  # int: AV rows in the order they decided (lowest first TTC first)


def safety_check(
    traffic: Traffic,
    actions: np.ndarray,
    active: np.ndarray,
    lanes: np.ndarray,
    speeds: np.ndarray,
    lane_ok: np.ndarray,
    action_options: np.ndarray,
    threshold: float,
    model: MotionModel = MotionModel(),
    grid: np.ndarray | None = None,
) -> SafetyResult:
    """The Safety Check System (thesis Algorithm 5) for ``N`` AVs in each of ``B`` scenes.

    1. Every active AV computes the TTC of its chosen action, seeing every vehicle, and
       the AVs are sorted by it, lowest (most at risk) first.
    2. In that order each AV, seeing the environmental vehicles, the obstacles and the
       AVs already decided (at the target lane and speed they broadcast; undecided AVs
       are ignored), recomputes the TTC of each of its actions; if that of its chosen
       action is below ``threshold`` it takes the action with the highest TTC (keeping
       its own on ties), then broadcasts the new action's target lane and speed.

    Args:
        traffic: the scenes; AVs are rows ``0 .. N-1``.
        actions: int ``[B, N]`` chosen by the policy.
        active: bool ``[B, N]``: AVs still driving (the others keep their action).
        lanes, speeds, lane_ok: each AV's options, as for :func:`option_ttc`
            (``[B, N, L]``, ``[B, N, S]`` m/s, ``[B, N, L]``).
        action_options: int ``[A, 2]``: the (speed option, lane option) of each action.
        threshold: TTC below which an action is replaced, s.
        model: the prediction.
        grid: :func:`option_ttc` of this scene and these options, ``[B, N, S, L]``, if
            already computed (a TTC observation): saves step 1's computation.
    """
    B, N = actions.shape
    rows = np.arange(B)
    opt_s, opt_l = action_options[:, 0], action_options[:, 1]
    if grid is None:
        grid = option_ttc(traffic, lanes, speeds, lane_ok, model=model)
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
        grid = option_ttc(now, lanes[pick][:, None], speeds[pick][:, None],
                          lane_ok[pick][:, None], decided[:, None, :], ego[:, None],
                          model)[:, 0]  # fmt: skip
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
