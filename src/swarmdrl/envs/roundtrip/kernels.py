"""numba kernels of the round-trip engine: the scene, ray hits, differential-drive
physics and IR rays, batched over ``[E, N]`` robots (the camera: :mod:`.camera`).

The scene is a rectangle of walls centred on the origin (``|x| <= hx``, ``|y| <= hy``),
``K`` axis-aligned box obstacles, two landmark semicircles (the halves inside the field of
circles centred at ``(-hx, 0)`` and ``(+hx, 0)``), and ``N`` disc robots per environment.
Every object stands on the floor and is a vertical prism with a flat top, so one
horizontal ray per image column finds everything the column can show (2.5-D).

Object ids (``OBJ_*``) tell a ray (the camera's) what it hit; robot ``j`` is ``OBJ_ROBOT + j`` and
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
def circle_hit(ox, oy, dx, dy, cx, cy, r):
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
def wall_hit(sc, ox, oy, dx, dy):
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
def box_hit(box, ox, oy, dx, dy):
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
def landmark_hit(sc, side, ox, oy, dx, dy):
    """Nearest hit of the landmark semicircle ``side`` (0: x = -hx, 1: x = +hx) surface."""
    cx = -sc.hx if side == 0 else sc.hx
    t1, t2 = circle_hit(ox, oy, dx, dy, cx, 0.0, sc.land_r)
    for t in (t1, t2):
        if t > 1e-9 and t < np.inf and abs(ox + t * dx) <= sc.hx:
            return t
    return np.inf


@njit(cache=True, inline="always")
def _contact(sc, pos, e, i, x, y, n):
    """Whether robot ``i`` of env ``e`` would overlap something at (x, y) (a wall, an
    obstacle or another robot), the unit normal of the first such contact, towards the
    robot ((0, 0) where it fits or the normal is undefined), and the index of the robot
    touched (-1: none, or a wall or an obstacle)."""
    r = sc.radius
    if x > sc.hx - r or x < r - sc.hx:
        return True, (-1.0 if x > 0 else 1.0), 0.0, -1
    if y > sc.hy - r or y < r - sc.hy:
        return True, 0.0, (-1.0 if y > 0 else 1.0), -1
    obs = sc.obstacles
    for k in range(obs.shape[0]):
        qx = min(max(x, obs[k, 0]), obs[k, 1])
        qy = min(max(y, obs[k, 2]), obs[k, 3])
        d2 = (x - qx) ** 2 + (y - qy) ** 2
        if d2 < r * r:
            d = math.sqrt(d2)
            if d == 0.0:  # the centre on the box: no normal
                return True, 0.0, 0.0, -1
            return True, (x - qx) / d, (y - qy) / d, -1
    for j in range(n):
        if j == i:
            continue
        dx, dy = x - pos[e, j, 0], y - pos[e, j, 1]
        d2 = dx * dx + dy * dy
        if d2 < 4.0 * r * r:
            d = math.sqrt(d2)
            if d == 0.0:
                return True, 0.0, 0.0, j
            return True, dx / d, dy / d, j
    return False, 0.0, 0.0, -1


@njit(cache=True, inline="always")
def _disc_free(sc, pos, e, i, x, y, n):
    """Whether robot ``i`` of env ``e`` fits at (x, y): inside the field, outside every
    obstacle and every other robot."""
    return not _contact(sc, pos, e, i, x, y, n)[0]


@njit(cache=True, parallel=True)
def physics_step(sc, pos, heading, wheels, actions, speed, wheelbase, dt, blocked, contact):
    """Move every robot one decision step (in place).

    ``wheels``: float64 [A, 2] target (v_left, v_right) per action, in units of ``speed``
    (m/s); ``actions``: int64 [E, N]. Robots turn freely; a robot moves forward only if its
    new position is free (robots move in index order, so no two ever overlap), else
    ``blocked[e, i]`` is set (a collision) and, by ``contact``: 0 (stop) it stays; 1
    (slide) it moves by the part of its step along what it touched (the tangent of the
    first contact) where that is free, as a rigid body pressed on a frictionless surface;
    2 (push) a robot it touched is pushed by half the normal part of the step (equal
    masses) where that robot fits, and it follows by the tangent and that half, or else
    slides.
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
                dx, dy = v * math.cos(th), v * math.sin(th)
                x, y = pos[e, i, 0] + dx, pos[e, i, 1] + dy
                hit, nx, ny, j = _contact(sc, pos, e, i, x, y, N)
                if not hit:
                    pos[e, i, 0], pos[e, i, 1] = x, y
                    continue
                blocked[e, i] = True
                into = dx * nx + dy * ny  # < 0: the step presses on the contact
                if contact == 0 or into >= 0.0:
                    continue
                if contact == 2 and j >= 0:
                    jx, jy = pos[e, j, 0] + 0.5 * into * nx, pos[e, j, 1] + 0.5 * into * ny
                    if _disc_free(sc, pos, e, j, jx, jy, N):
                        pos[e, j, 0], pos[e, j, 1] = jx, jy
                        x, y = x - 0.5 * into * nx, y - 0.5 * into * ny
                        if _disc_free(sc, pos, e, i, x, y, N):
                            pos[e, i, 0], pos[e, i, 1] = x, y
                            continue
                x, y = pos[e, i, 0] + dx - into * nx, pos[e, i, 1] + dy - into * ny
                if _disc_free(sc, pos, e, i, x, y, N):
                    pos[e, i, 0], pos[e, i, 1] = x, y


@njit(cache=True, inline="always")
def ir_rays(sc, pos, e, i, th, n, out):
    """8 IR distances (m, from the robot's surface, capped at ``ir_range``), rays every
    45 degrees starting straight ahead. Landmarks are floor zones: IR does not see them."""
    ox, oy = pos[e, i, 0], pos[e, i, 1]
    r = sc.radius
    obs = sc.obstacles
    for k in range(8):
        a = th + k * (math.pi / 4.0)
        dx, dy = math.cos(a), math.sin(a)
        t = min(wall_hit(sc, ox, oy, dx, dy), r + sc.ir_range)
        for b in range(obs.shape[0]):
            t = min(t, box_hit(obs[b], ox, oy, dx, dy))
        for j in range(n):
            if j != i:
                t1, _ = circle_hit(ox, oy, dx, dy, pos[e, j, 0], pos[e, j, 1], r)
                if t1 > 0.0:
                    t = min(t, t1)
        out[k] = max(t - r, 0.0)
