"""numba kernels of the round-trip engine: differential-drive physics, IR rays and the
2.5-D column ray-cast camera, batched over ``[E, N]`` robots.

The scene is a rectangle of walls centred on the origin (``|x| <= hx``, ``|y| <= hy``),
``K`` axis-aligned box obstacles, two landmark semicircles (the halves inside the field of
circles centred at ``(-hx, 0)`` and ``(+hx, 0)``), and ``N`` disc robots per environment.
Every object stands on the floor and is a vertical prism with a flat top, so one
horizontal ray per image column finds everything the column can show (2.5-D).

Object ids (``OBJ_*``) tell the camera what it hit; robot ``j`` is ``OBJ_ROBOT + j`` and
obstacle ``b`` is ``-1 - b``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

OBJ_WALL, OBJ_LANDMARK0, OBJ_LANDMARK1, OBJ_ROBOT = 0, 1, 2, 3  # obstacle b: -1 - b
#: rows of ``Scene.colours`` (RGB uint8)
COL_SKY, COL_FLOOR, COL_WALL, COL_LAND0, COL_LAND1, COL_OBSTACLE, COL_BODY = range(7)


class Scene(NamedTuple):
    """Static geometry (metres) and colours shared by all environments of a batch."""

    hx: float  # half length of the field (x)
    hy: float  # half width of the field (y)
    wall_h: float
    land_r: float  # landmark semicircle radius
    land_h: float
    obstacles: np.ndarray  # float64 [K, 5]: xmin, xmax, ymin, ymax, height
    radius: float  # robot radius
    body_h: float  # robot body height (the LED band sits on top of it)
    led_h: float  # height of the top of the LED band
    cam_h: float  # camera height
    ir_range: float  # IR range beyond the robot's surface
    colours: np.ndarray  # uint8 [7, 3], rows COL_*


@njit(cache=True, inline="always")
def _circle_hit(ox, oy, dx, dy, cx, cy, r):
    """Smallest ray parameter t > 0 with |o + t d - c| = r (both roots: nearest first);
    returns (t1, t2), inf where none."""
    fx, fy = ox - cx, oy - cy
    a = dx * dx + dy * dy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - a * c
    if disc < 0.0:
        return np.inf, np.inf
    s = math.sqrt(disc)
    return (-b - s) / a, (-b + s) / a


@njit(cache=True, inline="always")
def _wall_hit(sc, ox, oy, dx, dy):
    """Ray parameter where a ray from inside the field leaves it."""
    tx = np.inf
    if dx > 1e-12:
        tx = (sc.hx - ox) / dx
    elif dx < -1e-12:
        tx = (-sc.hx - ox) / dx
    ty = np.inf
    if dy > 1e-12:
        ty = (sc.hy - oy) / dy
    elif dy < -1e-12:
        ty = (-sc.hy - oy) / dy
    return min(tx, ty)


@njit(cache=True, inline="always")
def _box_hit(box, ox, oy, dx, dy):
    """Entry parameter of a ray into an axis-aligned box (inf if missed or behind)."""
    t0, t1 = -np.inf, np.inf
    for ax in range(2):
        o = ox if ax == 0 else oy
        d = dx if ax == 0 else dy
        lo, hi = box[2 * ax], box[2 * ax + 1]
        if abs(d) < 1e-12:
            if o < lo or o > hi:
                return np.inf
        else:
            a, b = (lo - o) / d, (hi - o) / d
            if a > b:
                a, b = b, a
            t0, t1 = max(t0, a), min(t1, b)
    if t0 > t1 or t0 <= 0.0:
        return np.inf
    return t0


@njit(cache=True, inline="always")
def _landmark_hit(sc, side, ox, oy, dx, dy):
    """Nearest hit of the landmark semicircle ``side`` (0: x = -hx, 1: x = +hx) surface."""
    cx = -sc.hx if side == 0 else sc.hx
    t1, t2 = _circle_hit(ox, oy, dx, dy, cx, 0.0, sc.land_r)
    for t in (t1, t2):
        if t > 1e-9 and t < np.inf and abs(ox + t * dx) <= sc.hx:
            return t
    return np.inf


@njit(cache=True, inline="always")
def _disc_free(sc, pos, e, i, x, y, n):
    """Whether robot ``i`` of env ``e`` fits at (x, y): inside the field, outside every
    obstacle and every other robot."""
    r = sc.radius
    if abs(x) > sc.hx - r or abs(y) > sc.hy - r:
        return False
    obs = sc.obstacles
    for k in range(obs.shape[0]):
        qx = min(max(x, obs[k, 0]), obs[k, 1])
        qy = min(max(y, obs[k, 2]), obs[k, 3])
        if (x - qx) ** 2 + (y - qy) ** 2 < r * r:
            return False
    d2 = 4.0 * r * r
    for j in range(n):
        if j != i and (pos[e, j, 0] - x) ** 2 + (pos[e, j, 1] - y) ** 2 < d2:
            return False
    return True


@njit(cache=True, parallel=True)
def physics_step(sc, pos, heading, wheels, actions, speed, wheelbase, dt, blocked):
    """Move every robot one decision step (in place).

    ``wheels``: float64 [A, 2] target (v_left, v_right) per action, in units of ``speed``
    (m/s); ``actions``: int64 [E, N]. Robots turn freely; a robot moves forward only if its
    new position is free (robots move in index order, so no two ever overlap), else it
    stays and ``blocked[e, i]`` is set: a collision.
    """
    E, N = actions.shape
    for e in prange(E):
        for i in range(N):
            vl = wheels[actions[e, i], 0] * speed
            vr = wheels[actions[e, i], 1] * speed
            th = heading[e, i] + (vr - vl) / wheelbase * dt
            th = (th + math.pi) % (2.0 * math.pi) - math.pi
            heading[e, i] = th
            v = 0.5 * (vl + vr) * dt
            blocked[e, i] = False
            if v > 0.0:
                x = pos[e, i, 0] + v * math.cos(th)
                y = pos[e, i, 1] + v * math.sin(th)
                if _disc_free(sc, pos, e, i, x, y, N):
                    pos[e, i, 0] = x
                    pos[e, i, 1] = y
                else:
                    blocked[e, i] = True


@njit(cache=True, inline="always")
def _ir(sc, pos, e, i, th, n, out):
    """8 IR distances (m, from the robot's surface, capped at ``ir_range``), rays every
    45 degrees starting straight ahead. Landmarks are floor zones: IR does not see them."""
    ox, oy = pos[e, i, 0], pos[e, i, 1]
    r = sc.radius
    obs = sc.obstacles
    for k in range(8):
        a = th + k * (math.pi / 4.0)
        dx, dy = math.cos(a), math.sin(a)
        t = min(_wall_hit(sc, ox, oy, dx, dy), r + sc.ir_range)
        for b in range(obs.shape[0]):
            t = min(t, _box_hit(obs[b], ox, oy, dx, dy))
        for j in range(n):
            if j != i:
                t1, _ = _circle_hit(ox, oy, dx, dy, pos[e, j, 0], pos[e, j, 1], r)
                if t1 > 0.0:
                    t = min(t, t1)
        out[k] = max(t - r, 0.0)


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
        hits_t[0] = _wall_hit(sc, ox, oy, dx, dy)
        hits_id[0] = OBJ_WALL
        m = 1
        for s in range(2):
            t = _landmark_hit(sc, s, ox, oy, dx, dy)
            if t < hits_t[0]:
                hits_t[m] = t
                hits_id[m] = OBJ_LANDMARK0 + s
                m += 1
        for b in range(sc.obstacles.shape[0]):
            t = _box_hit(sc.obstacles[b], ox, oy, dx, dy)
            if t < hits_t[0]:
                hits_t[m] = t
                hits_id[m] = -1 - b
                m += 1
        for k in range(nc):
            if cand[k, 1] <= c <= cand[k, 2]:
                j = cand[k, 0]
                t1, _ = _circle_hit(ox, oy, dx, dy, pos[e, j, 0], pos[e, j, 1], r)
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
        _ir(sc, pos, e, i, heading[e, i], N, irv)
        for q in range(8):
            ir[e, i, q] = irv[q]


@njit(cache=True)
def render_camera(sc, pos, heading, dest, e, i, fov_h, fov_v, img):
    """One robot's camera frame into ``img`` (uint8 [3, H, W]), for viewing."""
    _camera(sc, pos, dest, e, i, heading[e, i], fov_h, fov_v, img, 0)
