"""Occlusion tests: a grey square over a named part of every robot's camera, and a
per-frame map of how much covering each place changes the chosen action's Q-value."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from swarmdrl.envs.core import BatchedEnv, BatchedWrapper, shape_of

PLACES = ("centre", "upper_left", "upper_right", "lower_left", "lower_right")
GREY = 128


def square(place: str, size: int, side: int) -> tuple[slice, slice]:
    """Rows and columns of a ``side`` x ``side`` square at ``place`` of a ``size`` image."""
    if place not in PLACES:
        raise ValueError(f"place: got {place!r}, allowed: {', '.join(PLACES)}")
    if not 0 < side <= size:
        raise ValueError(f"side: got {side}, allowed: 1 to the image size {size}")
    lo, mid = size - side, (size - side) // 2
    r0 = {"centre": mid, "upper_left": 0, "upper_right": 0, "lower_left": lo, "lower_right": lo}
    c0 = {"centre": mid, "upper_left": 0, "upper_right": lo, "lower_left": 0, "lower_right": lo}
    return slice(r0[place], r0[place] + side), slice(c0[place], c0[place] + side)


def occlude(images: np.ndarray, place: str, side: int) -> np.ndarray:
    """Images ``[..., C, H, W]`` (uint8) with a grey square at ``place`` (in place)."""
    rows, cols = square(place, images.shape[-1], side)
    images[..., rows, cols] = GREY
    return images


class Occluded(BatchedWrapper):
    """Every robot's camera (both stacked frames) covered by a grey square at ``place``
    whose side is ``fraction`` of the image side (thesis: 64 of 128 px, 0.5); every
    observation it returns is covered (``reset``, ``step`` and its ``final_obs``,
    ``reset_envs``, ``place``)."""

    def __init__(self, env: BatchedEnv, place: str, fraction: float = 0.5):
        super().__init__(env)
        space = env.observation_space
        assert isinstance(space, spaces.Dict)  # a camera: a Dict observation with an "image"
        size = shape_of(space["image"])[-1]
        self.where, self.side = place, max(1, round(fraction * size))
        square(place, size, self.side)  # validates

    def _cover(self, obs: dict[str, Any]) -> dict[str, Any]:
        return {**obs, "image": occlude(obs["image"].copy(), self.where, self.side)}

    def reset(self, seed: int | None = None):
        obs, info = self.env.reset(seed=seed)
        return self._cover(obs), info

    def step(self, actions: np.ndarray):
        obs, rew, term, trunc, info = self.env.step(actions)
        if "final_obs" in info:
            info["final_obs"] = self._cover(info["final_obs"])
        return self._cover(obs), rew, term, trunc, info

    def reset_envs(self, env_ids: np.ndarray, **params: Any) -> dict[str, Any]:
        return self._cover(self.env.reset_envs(env_ids, **params))

    def place(self, env: int, *scene: Any, **kwargs: Any) -> dict[str, Any]:
        return self._cover(self.env.place(env, *scene, **kwargs))


@torch.no_grad()
def occlusion_map(
    model: nn.Module, image: torch.Tensor, side: int, stride: int, action: int | None = None
) -> np.ndarray:
    """How much a grey ``side`` x ``side`` patch lowers ``action``'s output (default the
    greedy one) when placed at each ``stride`` step over ``image`` (``[C, H, W]``);
    ``[H, W]`` (each pixel: the mean change of the patches covering it, positive: the
    patch hurt)."""
    x = image.float() / 255.0 if image.dtype == torch.uint8 else image.float()
    q = model(x[None])[0]
    action = int(q.argmax()) if action is None else action
    H, W = x.shape[-2:]
    starts = [
        (r, c) for r in range(0, H - side + 1, stride) for c in range(0, W - side + 1, stride)
    ]
    batch = x.expand(len(starts), -1, -1, -1).clone()
    for k, (r, c) in enumerate(starts):
        batch[k, :, r : r + side, c : c + side] = GREY / 255.0
    drop = (q[action] - model(batch)[:, action]).numpy()
    total, count = np.zeros((H, W)), np.zeros((H, W))
    for d, (r, c) in zip(drop, starts, strict=True):
        total[r : r + side, c : c + side] += d
        count[r : r + side, c : c + side] += 1
    return total / np.maximum(count, 1)
