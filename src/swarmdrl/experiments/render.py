"""Short clips of one episode: a policy (trained, random or scripted) acting in an
environment, rendered by the environment's own ``render`` and written as a GIF."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from swarmdrl.io import atomic_write


def policy_from(spec: str, env: Any, seed: int = 0):
    """``"random"``, ``"scripted"`` (the environment's demo scene) or a run folder."""
    if spec == "random":
        rng = np.random.default_rng(seed)
        return lambda obs: env.sample_actions(rng)
    if spec == "scripted":
        if env.env_id.startswith("walljump"):
            from swarmdrl.envs.walljump.scripted import staircase_demo

            return staircase_demo(env)
        raise ValueError(f"policy: {env.env_id} has no scripted demo (try 'random' or a run)")
    run = Path(spec)
    if not (run / "config.toml").exists():
        raise FileNotFoundError(
            f"policy: {spec!r} is neither 'random', 'scripted' nor a run folder"
        )
    import torch

    from swarmdrl.algos.ppo import ActorCritic
    from swarmdrl.experiments.train import FINAL, LATEST, load_checkpoint, load_run_config

    cfg = load_run_config(run)
    ckpt = run / FINAL if (run / FINAL).exists() else run / LATEST
    net = ActorCritic(
        int(np.prod(env.observation_space.shape)), list(env.action_space.nvec), cfg.ppo
    )
    net.load_state_dict(load_checkpoint(ckpt)["ppo"]["policy"])
    M = env.num_envs * env.num_agents

    def act(obs: np.ndarray) -> np.ndarray:
        flat = torch.as_tensor(obs.reshape(M, -1), dtype=torch.float32)
        return net.act(flat).numpy().reshape(env.num_envs, env.num_agents, -1)

    return act


def render_clip(
    env_name: str,
    policy: str,
    out: str | Path,
    steps: int = 600,
    every: int = 2,
    view: str = "side",
    decision_seconds: float = 0.1,
    seed: int = 0,
    params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one episode (at most ``steps`` decisions) and write every ``every``-th frame
    to ``out`` (.gif). Returns the episode's metrics (or the partial ones)."""
    from PIL import Image

    from swarmdrl.envs import make

    out = Path(out)
    if out.suffix.lower() != ".gif":
        raise ValueError(f"out: got {out.name!r}, allowed: a .gif file")
    env = make(env_name, num_envs=1, seed=seed, **(params or {}))
    obs, _ = env.reset(seed=seed)
    act = policy_from(policy, env, seed)
    frames = [env.render(0, view)]
    episode: dict[str, Any] = {}
    for t in range(steps):
        obs, _, _, _, info = env.step(act(obs))
        if "_episode" in info:
            episode = {k: np.asarray(v[0]).item() for k, v in info["episode"].items()}
            break
        if t % every == 0:
            frames.append(env.render(0, view))
    images = [Image.fromarray(f) for f in frames]
    duration = int(1000 * decision_seconds * every / 2)  # played at twice real time
    atomic_write(out, lambda f: images[0].save(f, format="GIF", save_all=True,
                                               append_images=images[1:], duration=duration,
                                               loop=0))  # fmt: skip
    env.close()
    return {"frames": len(images), "steps": t + 1, "episode": episode, "out": str(out)}
