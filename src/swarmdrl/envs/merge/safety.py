"""The Safety Check System of thesis chapter 4 (Algorithm 5), over the option TTCs of
:mod:`~swarmdrl.envs.merge.ttc`.

It acts inside :meth:`MergeEnv.step <swarmdrl.envs.merge.env.MergeEnv.step>`, between the
policy's actions and the simulator, not as a wrapper: the environment records both the
proposed and the executed actions (a learner may learn from either). Algorithm 5's loop
over the ``N`` ranks is sequential by definition (each AV sees the decisions of those
before it), a numba loop over scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numba as nb
import numpy as np

from swarmdrl.envs.merge.ttc import (
    MotionModel,
    Traffic,
    ego_option_ttc,
    option_ttc,
    sample_times,
    traffic_arrays,
)


@dataclass
class SafetyResult:
    """What :func:`safety_check` decided, arrays ``[B, N]``."""

    actions: np.ndarray  # int: the actions to execute
    replaced: np.ndarray  # bool: the policy's action was replaced
    ttc_chosen: np.ndarray  # s: TTC of the policy's action when the AV's turn came
    ttc_executed: np.ndarray  # s: TTC of the executed action, same scene (>= ttc_chosen)
    order: np.ndarray  # int: AV rows in the order they decided (lowest first TTC first)


@nb.njit(cache=True)
def _safety_batch(
    x,
    v,
    lane,
    length,
    present,
    actions,
    active,
    lanes,
    speeds,
    lane_ok,
    opt_s,
    opt_l,
    threshold,
    order,
    t,
    dt,
    accel,
    decel,
    change_time,
    see_undecided,
    out_actions,
    replaced,
    ttc_chosen,
    ttc_executed,
):
    """Step 2 of :func:`safety_check` for every scene ``b``, writing its ``[B, N]``
    outputs; ``order [B, N]`` is step 1's. Sequential over the ranks by definition: each
    AV sees the decisions of those before it."""
    B, N = actions.shape
    extra = np.empty(t.shape[0])
    grid = np.empty((speeds.shape[2], lanes.shape[2]))
    for b in range(B):
        lane_b, v_b = lane[b].copy(), v[b].copy()  # AVs' broadcast target lanes and speeds
        decided = np.zeros(x.shape[1], np.bool_)
        decided[N:] = True  # everything but the AVs is always seen
        decided[:N] = see_undecided  # undecided AVs: at their present lane and speed
        for k in range(x.shape[1]):
            decided[k] &= present[b, k]
        for rank in range(N):
            ego = order[b, rank]
            ego_option_ttc(
                x[b],
                v_b,
                lane_b,
                length[b],
                decided,
                ego,
                lanes[b, ego],
                speeds[b, ego],
                lane_ok[b, ego],
                t,
                dt,
                accel,
                decel,
                change_time,
                extra,
                grid,
            )
            chosen = actions[b, ego]
            t_chosen = grid[opt_s[chosen], opt_l[chosen]]
            best, t_best = 0, -np.inf  # the first action of the highest TTC
            for a in range(opt_s.shape[0]):
                t_a = grid[opt_s[a], opt_l[a]] if lane_ok[b, ego, opt_l[a]] else -np.inf
                if t_a > t_best:
                    best, t_best = a, t_a
            swap = active[b, ego] and t_chosen < threshold and t_best > t_chosen
            new = best if swap else chosen
            out_actions[b, ego], replaced[b, ego] = new, swap
            ttc_chosen[b, ego] = t_chosen
            ttc_executed[b, ego] = grid[opt_s[new], opt_l[new]]
            if active[b, ego]:
                decided[ego] = present[b, ego]
                lane_b[ego] = lanes[b, ego, opt_l[new]]
                v_b[ego] = speeds[b, ego, opt_s[new]]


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
    undecided: Literal["ignore", "current"] = "ignore",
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
        undecided: in step 2, AVs not yet decided are ignored ("ignore", Algorithm 5) or
            seen at their present lane and speed ("current", beyond the thesis: the AV
            most at risk, deciding first, then sees the other AVs too).
    """
    if undecided not in ("ignore", "current"):
        raise ValueError(f"undecided: got {undecided!r}, allowed: 'ignore', 'current'")
    if grid is None:
        grid = option_ttc(traffic, lanes, speeds, lane_ok, model=model)
    opt_s, opt_l = action_options[:, 0], action_options[:, 1]
    ttc0 = np.take_along_axis(grid[..., opt_s, opt_l], actions[..., None], -1)[..., 0]
    order = np.argsort(np.where(active, ttc0, np.inf), axis=1, kind="stable")
    out = SafetyResult(
        np.array(actions, np.int64), np.zeros(actions.shape, bool), ttc0.copy(), ttc0.copy(), order
    )
    _safety_batch(
        *traffic_arrays(traffic),
        np.ascontiguousarray(actions, np.int64),
        np.ascontiguousarray(active, np.bool_),
        np.ascontiguousarray(lanes, np.int64),
        np.ascontiguousarray(speeds, np.float64),
        np.ascontiguousarray(lane_ok, np.bool_),
        np.ascontiguousarray(opt_s, np.int64),
        np.ascontiguousarray(opt_l, np.int64),
        float(threshold),
        order,
        sample_times(model),
        model.dt,
        model.accel,
        model.decel,
        model.change_time,
        undecided == "current",
        out.actions,
        out.replaced,
        out.ttc_chosen,
        out.ttc_executed,
    )
    return out
