"""Path distance to each landmark around the obstacles, for the progress reward.

A robot's straight-line distance to its destination says nothing about the detour round
an obstacle that blocks two thirds of the field, so the progress term of
``roundtrip-v0`` (``progress_reward``) uses the length of the shortest path that stays
out of the obstacles: a distance field on a grid of nodes ``spacing`` apart, computed
once per geometry (16-neighbour relaxation: it overestimates a free straight line by at
most 3%), read at the robots' positions by bilinear interpolation. Robot centres keep
one radius from the obstacles, so the four nodes around a centre are free when
``spacing`` is at most the radius / sqrt(2).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from swarmdrl.envs.roundtrip.kernels import Scene

#: (row, column) steps of the 16-neighbour relaxation (the 8 neighbours and the knight's
#: moves), in units of the grid spacing
_MOVES = [
    (di, dj, math.hypot(di, dj))
    for di in range(-2, 3)
    for dj in range(-2, 3)
    if (di or dj) and math.gcd(di, dj) == 1
]


def grid_spacing(scene: Scene) -> float:
    """Node spacing of the distance field (m): 0.2 m, finer for small robots."""
    return min(0.2, scene.radius / math.sqrt(2) * 0.99)


@functools.lru_cache(maxsize=8)
def _fields(hx: float, hy: float, land_r: float, boxes: tuple, h: float) -> np.ndarray:
    nx, ny = int(math.ceil(2 * hx / h)) + 1, int(math.ceil(2 * hy / h)) + 1
    x = -hx + np.arange(nx) * h
    y = -hy + np.arange(ny) * h
    gx, gy = np.meshgrid(x, y)  # [ny, nx]
    free = np.ones_like(gx, bool)
    for x0, x1, y0, y1, _ in boxes:
        free &= ~((gx >= x0) & (gx <= x1) & (gy >= y0) & (gy <= y1))
    out = np.empty((2, ny, nx))
    for side, cx in enumerate((-hx, hx)):
        # exact distances in a band round the semicircle, propagated from there
        gap = np.maximum(np.hypot(gx - cx, gy) - land_r, 0.0)
        d = np.where(gap < 2 * h, gap, np.inf)
        while True:  # relax until no node improves (a few hundred sweeps of numpy work)
            pad = np.pad(d, 2, constant_values=np.inf)
            best = d.copy()
            for di, dj, c in _MOVES:
                best = np.minimum(best, pad[2 + di : 2 + di + ny, 2 + dj : 2 + dj + nx] + c * h)
            best[~free] = np.inf
            if np.array_equal(best, d):
                break
            d = best
        out[side] = d
    return out


def distance_fields(scene: Scene) -> np.ndarray:
    """float64 ``[2, ny, nx]``: path distance (m) from each grid node to the yellow (0)
    and blue (1) landmark's semicircle; ``inf`` inside obstacles. Cached per geometry."""
    boxes = tuple(tuple(float(v) for v in b) for b in scene.obstacles)
    return _fields(scene.hx, scene.hy, scene.land_r, boxes, grid_spacing(scene))


def path_distance(scene: Scene, pos: np.ndarray, dest: np.ndarray) -> np.ndarray:
    """Path distance (m) from positions ``pos`` (``[..., 2]``) to landmarks ``dest``
    (int ``[...]``, 0 yellow, 1 blue); 0 inside the destination's semicircle."""
    fields, h = distance_fields(scene), grid_spacing(scene)
    ny, nx = fields.shape[1:]
    fx = np.clip((pos[..., 0] + scene.hx) / h, 0, nx - 1.000001)
    fy = np.clip((pos[..., 1] + scene.hy) / h, 0, ny - 1.000001)
    j, i = fx.astype(np.int64), fy.astype(np.int64)
    u, v = fx - j, fy - i
    flat = fields.ravel()
    base = np.asarray(dest, np.int64) * (ny * nx) + i * nx + j
    d00, d01 = flat[base], flat[base + 1]
    d10, d11 = flat[base + nx], flat[base + nx + 1]
    return (1 - v) * ((1 - u) * d00 + u * d01) + v * ((1 - u) * d10 + u * d11)
