"""The MuJoCo scene of the collective wall-jumping task (thesis section 3.4.1).

World frame: x along the arena's 80 m length, the wall across it at ``x = 0``, robots
start at ``x < 0`` and the goal lies beyond the wall at ``x > 0``; z is up, the floor at
``z = 0``. Each robot is a 1 m cube on slide joints x, y, z and a yaw hinge, so it stays
upright (SPEC: an upright robot stacks stably; a free box tips). Velocity servos drive
x, y and yaw; z is left to gravity and contacts, and a jump sets the z velocity.

The middle wall and the goal are mocap bodies: their height / position can differ per
simulation of one batch (the wall box reaches below the floor, its top at the lesson's
height). The goal is a tall volume that rays hit and robots pass through (a flat goal
would be invisible to horizontal rays).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

WALL_DEPTH = 10.0  # m of the mocap wall box; its top is placed at the wall height
GOAL_HEIGHT = 3.0  # m: tall enough to be seen by rays at any stacking height that matters

# geom categories, as the rays report them
WALL, GOAL, ROBOT, NOTHING, FLOOR = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class SceneIds:
    """Indices into the model that the environment needs."""

    robot_body: np.ndarray  # [N] body ids
    category: np.ndarray  # [ngeom + 1] geom id -> category; index -1 (last) is NOTHING
    wall_mocap: int
    goal_mocap: int


def build_model(
    num_robots: int,
    arena: tuple[float, float],
    wall_thickness: float,
    goal_size: tuple[float, float],
    robot_size: float,
    robot_mass: float,
    timestep: float,
    servo_gain: float,
    max_force: float,
) -> tuple[mujoco.MjModel, SceneIds]:
    """Compile the scene. Lengths in m, mass in kg, gain in N/(m/s), force in N."""
    lx, ly = arena[0] / 2, arena[1] / 2
    h = robot_size / 2
    gx, gy = goal_size[1] / 2, goal_size[0] / 2  # goal: 48 m across (y) by 12 m deep (x)
    robots = []
    actuators = []
    for i in range(num_robots):
        robots.append(f"""
    <body name="robot{i}" pos="0 0 0">
      <joint name="r{i}x" type="slide" axis="1 0 0"/>
      <joint name="r{i}y" type="slide" axis="0 1 0"/>
      <joint name="r{i}z" type="slide" axis="0 0 1"/>
      <joint name="r{i}yaw" type="hinge" axis="0 0 1"/>
      <geom name="robot{i}" type="box" size="{h} {h} {h}" mass="{robot_mass}"
            friction="0 0 0" condim="1" rgba="0.2 0.4 0.9 1"/>
      <geom type="box" size="{h * 0.3} {h * 0.15} {h * 0.15}" pos="{h} 0 {h * 0.5}"
            contype="0" conaffinity="0" mass="0" group="3" rgba="1 0.9 0.1 1"/>
    </body>""")
        for axis in ("x", "y", "yaw"):
            actuators.append(
                f'<velocity joint="r{i}{axis}" kv="{servo_gain * (1 if axis != "yaw" else 0.2)}" '
                f'forcerange="{-max_force} {max_force}" forcelimited="true"/>'
            )
    xml = f"""
<mujoco model="walljump">
  <option timestep="{timestep}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <default><geom condim="3"/></default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.55 0.55 0.55" rgb2="0.6 0.6 0.6"/>
    <material name="grid" texture="grid" texrepeat="40 30"/>
  </asset>
  <worldbody>
    <light pos="0 0 60" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="{lx + 60} {ly + 60} 0.1" material="grid" friction="0.5"/>
    <geom name="bound_n" type="box" size="{lx} 0.5 3" pos="0 {ly + 0.5} 3" priority="1" condim="1" friction="0 0 0" rgba="0.4 0.3 0.3 1"/>
    <geom name="bound_s" type="box" size="{lx} 0.5 3" pos="0 {-ly - 0.5} 3" priority="1" condim="1" friction="0 0 0" rgba="0.4 0.3 0.3 1"/>
    <geom name="bound_e" type="box" size="0.5 {ly} 3" pos="{lx + 0.5} 0 3" priority="1" condim="1" friction="0 0 0" rgba="0.4 0.3 0.3 1"/>
    <geom name="bound_w" type="box" size="0.5 {ly} 3" pos="{-lx - 0.5} 0 3" priority="1" condim="1" friction="0 0 0" rgba="0.4 0.3 0.3 1"/>
    <body name="wall" mocap="true" pos="0 0 {5 - WALL_DEPTH / 2}">
      <geom name="wall" type="box" size="{wall_thickness / 2} {ly} {WALL_DEPTH / 2}"
            priority="1" condim="1" friction="0 0 0" rgba="0.8 0.5 0.3 1"/>
    </body>
    <body name="goal" mocap="true" pos="{lx - gx - 2} 0 {GOAL_HEIGHT / 2}">
      <geom name="goal" type="box" size="{gx} {gy} {GOAL_HEIGHT / 2}" contype="0"
            conaffinity="0" rgba="0.2 0.8 0.3 0.35"/>
    </body>
    {"".join(robots)}
  </worldbody>
  <actuator>
    {"".join(actuators)}
  </actuator>
</mujoco>
"""
    model = mujoco.MjModel.from_xml_string(xml)
    category = np.full(model.ngeom + 1, NOTHING, np.int64)
    for gid in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, gid) or ""
        if name == "floor":
            category[gid] = FLOOR
        elif name == "goal":
            category[gid] = GOAL
        elif name.startswith("robot") or model.geom_bodyid[gid] >= model.body("robot0").id:
            category[gid] = ROBOT
        else:
            category[gid] = WALL
    robot_body = np.array([model.body(f"robot{i}").id for i in range(num_robots)])
    ids = SceneIds(
        robot_body=robot_body,
        category=category,
        wall_mocap=int(model.body("wall").mocapid[0]),
        goal_mocap=int(model.body("goal").mocapid[0]),
    )
    return model, ids
