"""The robots' camera: a 2.5-D column ray-cast (one horizontal ray per image column finds
everything the column shows, since every object is a vertical prism on the floor), and
:func:`sense`, which renders every robot's camera and reads its IR rays, batched over
``[E, N]`` robots. The scene and the ray hits: :mod:`.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from swarmdrl.envs.roundtrip.kernels import (
    COL_BODY,
    COL_FLOOR,
    COL_LAND0,
    COL_LAND1,
    COL_OBSTACLE,
    COL_SKY,
    COL_WALL,
    OBJ_LANDMARK0,
    OBJ_LANDMARK1,
    OBJ_ROBOT,
    OBJ_WALL,
    box_hit,
    circle_hit,
    ir_rays,
    landmark_hit,
    wall_hit,
)


@njit(cache=True)
def _camera(sc, pos, dest, e, i, th, fov_h, fov_v, img, c0):
    """Render robot ``i``'s camera into ``img[c0:c0 + 3]`` (uint8 [3, H, W]); return the
    pixels of its destination landmark and of LEDs of robots sharing its destination."""
    H, W = img.shape[1], img.shape[2]
    n = dest.shape[1]
    m_max = n + 3 + sc.obstacles.shape[0]  # hits a column can have
    hits_t = np.empty(m_max)
    hits_id = np.empty(m_max, np.int64)
    cand = np.empty((n, 3), np.int64)
    seg_start = np.empty((W, 3 * m_max + 1), np.int16)  # <= 3 segments a hit, plus sky
    seg_col = np.empty((W, 3 * m_max + 1), np.uint8)
    ox, oy = pos[e, i, 0], pos[e, i, 1]
    fwx, fwy = math.cos(th), math.sin(th)
    rtx, rty = math.sin(th), -math.cos(th)  # right of forward, seen from above
    fx = 0.5 * W / math.tan(0.5 * fov_h)
    fy = 0.5 * H / math.tan(0.5 * fov_v)
    r = sc.radius
    my_dest = dest[e, i]
    col = sc.colours
    # robots that can be in view, with the columns they may cover
    nc = 0
    half = 0.5 * fov_h
    for j in range(n):
        if j == i:
            continue
        vx, vy = pos[e, j, 0] - ox, pos[e, j, 1] - oy
        z, x = vx * fwx + vy * fwy, vx * rtx + vy * rty
        d = math.sqrt(z * z + x * x)
        if z <= -r or d <= r:
            continue
        phi, alpha = math.atan2(x, z), math.asin(r / d)
        lo, hi = max(phi - alpha, -half), min(phi + alpha, half)
        if lo >= hi:
            continue
        cand[nc, 0] = j
        cand[nc, 1] = max(int(math.floor(0.5 * W + fx * math.tan(lo) - 0.5)), 0)
        cand[nc, 2] = min(int(math.ceil(0.5 * W + fx * math.tan(hi) - 0.5)), W - 1)
        nc += 1
    land_px, led_px = 0, 0
    for c in range(W):
        u = (c + 0.5 - 0.5 * W) / fx
        dx, dy = fwx + u * rtx, fwy + u * rty  # t along this ray is depth
        hits_t[0] = wall_hit(sc, ox, oy, dx, dy)
        hits_id[0] = OBJ_WALL
        m = 1
        for s in range(2):
            t = landmark_hit(sc, s, ox, oy, dx, dy)
            if t < hits_t[0]:
                hits_t[m] = t
                hits_id[m] = OBJ_LANDMARK0 + s
                m += 1
        for b in range(sc.obstacles.shape[0]):
            t = box_hit(sc.obstacles[b], ox, oy, dx, dy)
            if t < hits_t[0]:
                hits_t[m] = t
                hits_id[m] = -1 - b
                m += 1
        for k in range(nc):
            if cand[k, 1] <= c <= cand[k, 2]:
                j = cand[k, 0]
                t1, _ = circle_hit(ox, oy, dx, dy, pos[e, j, 0], pos[e, j, 1], r)
                if 0.0 < t1 < hits_t[0]:
                    hits_t[m] = t1
                    hits_id[m] = OBJ_ROBOT + j
                    m += 1
        # insertion sort, nearest first (few hits per column)
        for a in range(1, m):
            t, idv = hits_t[a], hits_id[a]
            b = a - 1
            while b >= 0 and hits_t[b] > t:
                hits_t[b + 1] = hits_t[b]
                hits_id[b + 1] = hits_id[b]
                b -= 1
            hits_t[b + 1] = t
            hits_id[b + 1] = idv
        # segments of the column, bottom-up: rows [cur, H) are decided; each hit, nearest
        # first, shows on the rows between its top and ``cur`` (floor where its foot is
        # below the view ray); farther hits only show above nearer ones
        cur, q = H, 0
        for a in range(m):
            if cur <= 0:
                break
            t, oid = hits_t[a], hits_id[a]
            r_top = _row_ceil(0.5 * H - 0.5 - fy * (_top(sc, oid) - sc.cam_h) / t, H)
            if r_top >= cur:
                continue  # hidden behind nearer hits
            r_floor = _row_floor(0.5 * H - 0.5 + fy * sc.cam_h / t, H) + 1
            if r_floor < cur:
                cur = max(r_floor, r_top)
                seg_start[c, q], seg_col[c, q] = cur, COL_FLOOR
                q += 1
            if cur <= r_top:
                continue
            if oid >= OBJ_ROBOT:
                j = oid - OBJ_ROBOT
                r_body = _row_floor(0.5 * H - 0.5 - fy * (sc.body_h - sc.cam_h) / t, H) + 1
                if r_body < cur:
                    cur = max(r_body, r_top)
                    seg_start[c, q], seg_col[c, q] = cur, COL_BODY
                    q += 1
                if cur > r_top:  # the LED band: the colour of the landmark *not* sought
                    if dest[e, j] == my_dest:  # rows [max(r_top, 0), cur) are in view
                        led_px += cur - max(r_top, 0)
                    seg_start[c, q], seg_col[c, q] = r_top, COL_LAND1 - dest[e, j]
                    q += 1
            else:
                if oid == OBJ_WALL:
                    ci = COL_WALL
                elif oid < 0:
                    ci = COL_OBSTACLE
                else:
                    ci = COL_LAND0 + oid - OBJ_LANDMARK0
                    if oid - OBJ_LANDMARK0 == my_dest:  # r_top is -1 above the image
                        land_px += cur - max(r_top, 0)
                seg_start[c, q], seg_col[c, q] = r_top, ci
                q += 1
            cur = r_top
        seg_start[c, q], seg_col[c, q] = 0, COL_SKY
    # write row by row (contiguous in memory), each column walking its segments
    ptr = np.zeros(W, np.int64)
    for row in range(H - 1, -1, -1):
        for c in range(W):
            q = ptr[c]
            while row < seg_start[c, q]:
                q += 1
            ptr[c] = q
            ci = seg_col[c, q]
            img[c0, row, c] = col[ci, 0]
            img[c0 + 1, row, c] = col[ci, 1]
            img[c0 + 2, row, c] = col[ci, 2]
    return land_px, led_px


@njit(cache=True, inline="always")
def _row_ceil(x, H):
    return int(math.ceil(min(max(x, -1.0), H + 1.0)))


@njit(cache=True, inline="always")
def _row_floor(x, H):
    return int(math.floor(min(max(x, -1.0), H + 1.0)))


@njit(cache=True, inline="always")
def _top(sc, oid):
    """Height of the top of object ``oid`` (m)."""
    if oid == OBJ_WALL:
        return sc.wall_h
    if OBJ_LANDMARK0 <= oid <= OBJ_LANDMARK1:
        return sc.land_h
    if oid < 0:
        return sc.obstacles[-1 - oid, 4]
    return sc.led_h


@njit(cache=True, parallel=True)
def sense(sc, pos, heading, dest, fov_h, fov_v, images, shift, ir, land_px, led_px):
    """Cameras and IR of every robot (in place).

    ``images``: uint8 [E, N, 6, H, W], channels 0-2 the previous frame, 3-5 the current
    one; with ``shift`` the current frame first moves to the previous slot, else both
    slots get the new frame (a reset). ``ir``: float32 [E, N, 8] (m);
    ``land_px`` / ``led_px``: int64 [E, N] pixel counts for the rewards.
    """
    E, N = dest.shape
    for k in prange(E * N):
        e, i = k // N, k % N
        img = images[e, i]
        if shift:
            img[0:3] = img[3:6]
        land_px[e, i], led_px[e, i] = _camera(
            sc, pos, dest, e, i, heading[e, i], fov_h, fov_v, img, 3
        )
        if not shift:
            img[0:3] = img[3:6]
        irv = np.empty(8)
        ir_rays(sc, pos, e, i, heading[e, i], N, irv)
        for q in range(8):
            ir[e, i, q] = irv[q]


@njit(cache=True)
def render_camera(sc, pos, heading, dest, e, i, fov_h, fov_v, img):
    """One robot's camera frame into ``img`` (uint8 [3, H, W]), for viewing."""
    _camera(sc, pos, dest, e, i, heading[e, i], fov_h, fov_v, img, 0)
