"""The round-trip scene in VMAS (no camera: VMAS has none): 36 disc robots in a walled
40 m x 30 m field with the two obstacles, 8-ray LiDAR of 1 m beyond the body, collisions.

Used by ``run.py`` to compare physics throughput with our numba engine.
"""

from __future__ import annotations

import torch
from vmas import make_env
from vmas.simulator.core import Agent, Box, Landmark, Line, Sphere, World
from vmas.simulator.scenario import BaseScenario
from vmas.simulator.sensors import Lidar

HX, HY, N = 20.0, 15.0, 36


class RoundTripScene(BaseScenario):
    def make_world(self, batch_dim: int, device: torch.device, **kwargs) -> World:
        world = World(batch_dim, device, dt=0.1, substeps=1)
        for i in range(N):
            lidar = Lidar(world, n_rays=8, max_range=1.5, entity_filter=lambda e: True)
            world.add_agent(
                Agent(
                    f"robot_{i}",
                    shape=Sphere(0.5),
                    sensors=[lidar],
                    max_speed=1.0,
                    u_multiplier=1.0,
                )
            )
        for name, length, pos, rot in (
            ("wall_top", 2 * HX, (0, HY), 0.0),
            ("wall_bottom", 2 * HX, (0, -HY), 0.0),
            ("wall_left", 2 * HY, (-HX, 0), torch.pi / 2),
            ("wall_right", 2 * HY, (HX, 0), torch.pi / 2),
        ):
            wall = Landmark(name, collide=True, shape=Line(length=length))
            wall._init = (pos, rot)
            world.add_landmark(wall)
        for name, pos in (("obstacle_left", (-8.0, -5.0)), ("obstacle_right", (8.0, 5.0))):
            box = Landmark(name, collide=True, shape=Box(length=1.0, width=20.0))
            box._init = (pos, 0.0)
            world.add_landmark(box)
        return world

    def reset_world_at(self, env_index: int | None = None) -> None:
        grid = (torch.arange(6) - 2.5) * 1.5
        cells = torch.stack(torch.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 2)
        for agent, cell in zip(self.world.agents, cells, strict=True):
            agent.set_pos(cell.expand(self.world.batch_dim, 2).clone(), batch_index=env_index)
        for lm in self.world.landmarks:
            pos, rot = lm._init
            lm.set_pos(
                torch.tensor(pos, dtype=torch.float32).expand(self.world.batch_dim, 2).clone(),
                batch_index=env_index,
            )
            lm.set_rot(torch.full((self.world.batch_dim, 1), float(rot)), batch_index=env_index)

    def observation(self, agent: Agent) -> torch.Tensor:
        return torch.cat([agent.state.pos, agent.state.vel, agent.sensors[0].measure()], -1)

    def reward(self, agent: Agent) -> torch.Tensor:
        return torch.zeros(self.world.batch_dim)


def make(num_envs: int):
    return make_env(
        RoundTripScene(),
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        seed=0,
        dict_spaces=False,
    )
