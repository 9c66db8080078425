"""Time-to-collision of thesis chapter 4 (Eq. 4.1 and the TTC of every option).

Nothing here knows a simulator: vehicles are arrays, batched over ``B`` scenes of ``K``
vehicles (rows ``0 .. N-1`` of each scene are the autonomous vehicles, the AVs), with
lanes as integer slots (a lane change moves one slot) and positions along the road.
:func:`option_ttc` is a numba loop over scenes, AVs, options and vehicles, each
vehicle's time scan stopping at its first contact. The Safety Check that reads it:
:mod:`~swarmdrl.envs.merge.safety`.

* :func:`ttc`: Eq. 4.1 for two vehicles in the plane, at constant velocities.
* :func:`option_ttc`: the TTC of each AV if it drives to a lane at a target speed,
  reached under uniform speed, acceleration or deceleration (``MotionModel``), against
  every other vehicle moving at constant speed; static obstacles are vehicles of speed 0.
* :func:`ttc_one_hot`: the observation's TTC bins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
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


@nb.njit(cache=True)
def _contact(
    d0: float, dv: float, reach: float, extra: np.ndarray, t: np.ndarray, dt: float, t_end: float
) -> float:
    """First time (s) the gap ``|d0 + dv t - extra[t]| - reach`` (m) closes to <= 0 at the
    samples ``t``, linearly interpolated between the last sample apart and the first in
    contact; 0 if in contact at ``t = 0``; inf if none before a sample past ``t_end``."""
    prev = 0.0
    for j in range(t.shape[0]):
        if j > 0 and t[j - 1] > t_end:  # a contact found now would be timed after t_end
            break
        d = abs(d0 + dv * t[j] - extra[j])
        if d <= reach:
            if j == 0:
                return 0.0
            frac = min(max((prev - reach) / max(prev - d, 1e-9), 0.0), 1.0)
            return t[j - 1] + frac * dt
        prev = d
    return np.inf


@nb.njit(cache=True)
def _may_touch(
    d0: float, dv: float, reach: float, acc: float, t_ramp: float, t_last: float
) -> bool:
    """Whether the gap of :func:`_contact` can close at all within ``[0, t_last]`` s: the
    range of the relative position (quadratic while the ego's speed ramps for ``t_ramp``
    s at ``acc`` m/s^2, then linear) meets ``[-reach, reach]``. A bound taken at the
    pieces' ends and the quadratic's extremum, with a margin for rounding, so that
    skipping the scan where it is False changes nothing."""
    lo = hi = d0
    t_end = min(t_ramp, t_last)
    t_ext = dv / acc  # where the relative speed dv - acc t vanishes
    for t in (t_end, t_last, min(max(t_ext, 0.0), t_end)):
        r = min(t, t_ramp)
        f = d0 + dv * t - acc * r * (t - r / 2)
        lo, hi = min(lo, f), max(hi, f)
    return lo <= reach + 1e-6 and hi >= -reach - 1e-6


@nb.njit(cache=True)
def ego_option_ttc(
    x,
    v,
    lane,
    length,
    seen,
    ego,
    lanes,
    speeds,
    lane_ok,
    t,
    dt,
    accel,
    decel,
    change_time,
    extra,
    out,
):
    """:func:`option_ttc` of one ego in one scene: vehicles ``[K]`` (``seen``: bool, which
    it takes into account besides itself), its options ``lanes [L]``, ``speeds [S]``,
    ``lane_ok [L]``; writes ``out [S, L]`` (s), using ``extra [T]`` as scratch."""
    xe, ve, lane_e = x[ego], v[ego], lane[ego]
    for s in range(speeds.shape[0]):
        # the ego's displacement beyond keeping its speed, m; gaps come from relative
        # speeds so that at equal speeds a gap stays exactly constant (no float noise)
        dv = speeds[s] - ve
        acc = accel if dv >= 0 else -decel
        t_ramp = dv / acc
        for j in range(t.shape[0]):
            ramp = min(t[j], t_ramp)
            extra[j] = acc * ramp * (t[j] - ramp / 2)
        out[s, :] = np.inf
        for k in range(x.shape[0]):
            if k == ego or not seen[k]:
                continue
            # the lane options this vehicle matters for: its lane as the target (always),
            # or the ego's current lane while changing lanes (for change_time)
            target = current = False
            for q in range(lanes.shape[0]):
                if lanes[q] == lane[k]:
                    target = True
                elif lane[k] == lane_e:
                    current = True
            if not (target or current):
                continue
            reach = (length[k] + length[ego]) / 2
            if not _may_touch(x[k] - xe, v[k] - ve, reach, acc, t_ramp, t[-1]):
                continue
            when = _contact(
                x[k] - xe, v[k] - ve, reach, extra, t, dt, np.inf if target else change_time
            )
            for q in range(lanes.shape[0]):
                if lanes[q] == lane[k] or (lane[k] == lane_e and when <= change_time):
                    out[s, q] = min(out[s, q], when)
    for q in range(lanes.shape[0]):
        if not lane_ok[q]:
            out[:, q] = 0.0


@nb.njit(cache=True)
def _option_ttc_batch(
    x,
    v,
    lane,
    length,
    present,
    visible,
    egos,
    lanes,
    speeds,
    lane_ok,
    t,
    dt,
    accel,
    decel,
    change_time,
    out,
):
    """:func:`ego_option_ttc` for every scene ``b`` and ego ``i``: ``out [B, n, S, L]``."""
    extra = np.empty(t.shape[0])
    seen = np.empty(x.shape[1], np.bool_)
    for b in range(x.shape[0]):
        for i in range(egos.shape[1]):
            for k in range(x.shape[1]):
                seen[k] = present[b, k] and visible[b, i, k]
            ego_option_ttc(
                x[b],
                v[b],
                lane[b],
                length[b],
                seen,
                egos[b, i],
                lanes[b, i],
                speeds[b, i],
                lane_ok[b, i],
                t,
                dt,
                accel,
                decel,
                change_time,
                extra,
                out[b, i],
            )


def sample_times(model: MotionModel) -> np.ndarray:
    """The prediction's sample times ``[T]``, s: 0, dt, ... up to the horizon included."""
    return np.arange(0.0, model.horizon + model.dt / 2, model.dt)


def traffic_arrays(
    traffic: Traffic,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernels' contiguous arrays of ``traffic`` (one dtype each: one compilation):
    ``x, v, lane, length, present`` (five: a type checker counts the kernels' arguments)."""
    return (
        np.ascontiguousarray(traffic.x, np.float64),
        np.ascontiguousarray(traffic.v, np.float64),
        np.ascontiguousarray(traffic.lane, np.int64),
        np.ascontiguousarray(traffic.length, np.float64),
        np.ascontiguousarray(traffic.present, np.bool_),
    )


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
    visible = np.ones((B, n, K), bool) if visible is None else visible
    out = np.empty((B, n, speeds.shape[2], lanes.shape[2]))
    _option_ttc_batch(
        *traffic_arrays(traffic),
        np.ascontiguousarray(visible, np.bool_),
        np.ascontiguousarray(egos, np.int64),
        np.ascontiguousarray(lanes, np.int64),
        np.ascontiguousarray(speeds, np.float64),
        np.ascontiguousarray(lane_ok, np.bool_),
        sample_times(model),
        model.dt,
        model.accel,
        model.decel,
        model.change_time,
        out,
    )
    return out


def ttc_one_hot(ttc_s: np.ndarray, bins: int = 10, bin_s: float = 1.0) -> np.ndarray:
    """One-hot of ``ttc_s`` (seconds, ``[...]``) in ``bins`` bins of ``bin_s`` seconds,
    float32 ``[..., bins]``; all zeros when the TTC is beyond the last bin."""
    idx = np.floor(np.asarray(ttc_s) / bin_s)
    hot = idx[..., None] == np.arange(bins)
    return hot.astype(np.float32)
