"""Chapter 5 reproduction: a camera-driven DQN swarm on the round trip, and its explanations.

``swarmdrl reproduce roundtrip --experiment lambda|rewards|occlusion [--preset P]``:

* ``lambda``: DQN with the deconvnet loss weight lambda = 1.0, 0.5, 0.1 (reward A), K seeds
  each: arrivals over training (Fig. 5.6) and reconstruction snapshots (Figs. 5.7-5.10).
* ``rewards``: reward settings A, B, C (lambda 0.5), each best model tested: arrivals and
  collisions (Fig. 5.12), Grad-CAM galleries (Figs. 5.13-5.15), swarm snapshots
  (Figs. 5.16-5.18).
* ``occlusion``: the best setting-A model with a grey square over every camera at five
  places: arrivals max / min / median / std (Table 5.9), and an occlusion map of one frame.

Each writes ``OUT/report-<experiment>/`` with ``chapter5_<experiment>.md``, our numbers
beside the thesis'. Runs are shared between experiments (setting A at lambda 0.5 is one
config) and resume: calling again continues unfinished runs and reuses finished ones.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from swarmdrl.algos.dqn import DQN, vector_of
from swarmdrl.checkpoint import load_checkpoint
from swarmdrl.envs import env_class
from swarmdrl.envs.roundtrip.env import reward_weights
from swarmdrl.experiments.config import ExperimentConfig, load_config
from swarmdrl.experiments.evaluate import evaluate
from swarmdrl.experiments.executors import get_executor
from swarmdrl.experiments.report import find_runs, read_episodes, write_report
from swarmdrl.experiments.rundir import BEST, FINAL, load_run_config, make_env, run_dir_for
from swarmdrl.explain.gradcam import ImagePolicy, gradcam, save_gallery
from swarmdrl.explain.occlusion import PLACES, Occluded, occlusion_map
from swarmdrl.explain.reconstruction import save_snapshot
from swarmdrl.io import atomic_write, pyplot, write_csv, write_json, write_text
from swarmdrl.thesis.base import Outcome, Request, Row, claim, compare, describe_budget, strict_best

LAMBDAS = (1.0, 0.5, 0.1)
SETTINGS = ("A", "B", "C")
PRESETS: dict[str, dict[str, Any]] = {
    # the whole pipeline in minutes: tiny images, short episodes
    "quick": {
        "image_size": 32,
        "max_steps": 200,
        "episodes": 6,
        "train_every": 4,
        "seeds": 1,
        "test_episodes": 2,
        "occlusion_episodes": 2,
    },
    # what one CPU core affords for 3 seeds x 3 lambdas in an hour: 64 px, 20 episodes of
    # 1000 steps, an update every 4 steps
    "full": {
        "image_size": 64,
        "max_steps": 1000,
        "episodes": 20,
        "train_every": 4,
        "seeds": 3,
        "test_episodes": 20,
        "occlusion_episodes": 10,
    },
    # the thesis' episode length at 64 px in ~2.5 h on 2 cores (issue 12): 60 episodes of
    # 3000 steps, four environments per learner and bfloat16 (benchmarks/dqn: 1.8x)
    "long": {
        "image_size": 64,
        "max_steps": 3000,
        "episodes": 60,
        "train_every": 4,
        "envs": 4,
        "precision": "bfloat16",
        "seeds": 2,
        "test_episodes": 8,
        "occlusion_episodes": 8,
    },
    # the thesis' episode length and its update ratio (one update per env step) at 32 px:
    # the one CPU preset whose DQN learns to travel (benchmarks/chapter5/probes); ~1 h a
    # trial on one core
    "long32": {
        "image_size": 32,
        "max_steps": 3000,
        "episodes": 60,
        "train_every": 1,
        "envs": 4,
        "precision": "bfloat16",
        "seeds": 2,
        "test_episodes": 8,
        "occlusion_episodes": 8,
    },
    # the thesis schedule (100 episodes of 3000 steps at 128 px, 5 trials): a GPU's job
    "thesis": {
        "image_size": 128,
        "max_steps": 3000,
        "episodes": 100,
        "train_every": 1,
        "seeds": 5,
        "test_episodes": 50,
        "occlusion_episodes": 30,
    },
}
# the thesis' schedule (100 episodes of 3000 steps) at 32 px on a CPU: long32 with the
# readings the probes chose (benchmarks/chapter5/probes/readings): the replay of 3000
# read as time steps (x 36 robots: 108,000 transitions) and double DQN targets (ours:
# the thesis does not say it uses them); in float32, the thesis' numerics and at 32 px
# 1.5x faster than bfloat16 on a CPU without AMX (benchmarks/dqn/precision.md); ~2 h a
# trial on one core
PRESETS["thesis32"] = {
    **PRESETS["long32"],
    "episodes": 100,
    "precision": "float32",
    "overrides": ["dqn.buffer_size=108000", "dqn.double=true"],
}
THESIS_MAX_ARRIVALS = {1.0: 74, 0.5: 81, 0.1: 69}  # Fig. 5.6, mean of 5 trials
THESIS_REWARDS = {
    "A": "best arrivals; collisions low and stable",
    "B": "fewest arrivals; most collisions",
    "C": "fewer arrivals than A; fewest collisions",
}
THESIS_OCCLUSION = "upper-left and centre cut arrivals by ~70%; other places matter less"
MAX_ARRIVALS_TOL = 0.1  # a fraction of the thesis' max arrivals
OCCLUSION_TOL = 0.3  # a fraction of the thesis' change of the mean arrivals (-70%: ±21 points)
THESIS_EPISODES, THESIS_STEPS = 100, 3000  # Section 5.2.5: episodes of at most 3000 steps


def trial_config(
    preset: str, lam: float, reward: str, out: Path, extra: list[str]
) -> ExperimentConfig:
    """The ``roundtrip_dqn`` config of one trial under ``preset``.

    ``episodes`` and ``train_every`` count single environments' episodes and steps, as the
    thesis (one environment). With ``envs`` > 1 environments per learner, the epsilon
    schedule and the start of learning are scaled so that they happen after the same
    number of environment steps (transitions) as the thesis', and the updates per
    environment step stay the same."""

    p = PRESETS[preset]
    T, E, k = p["max_steps"], p.get("envs", 1), p["train_every"]
    robots = env_class("roundtrip").default_num_agents
    parallel = (
        []
        if E == 1
        else [
            f"env.num_envs={E}",
            f"dqn.train_every={max(k // E, 1)}",
            f"dqn.gradient_steps={max(E // k, 1)}",
            f"dqn.explore_episodes={1 / E}",
            f"dqn.decay_episodes={8 / E}",
            f'dqn.precision="{p.get("precision", "float32")}"',
        ]
    )
    return load_config(
        "roundtrip_dqn",
        [
            f'run.name="ch5-{preset}-lambda{lam:g}-{reward}"',
            f'run.out_dir="{out}"',
            f"run.total_agent_steps={p['episodes'] * T * robots}",
            f"env.params.image_size={p['image_size']}",
            f"env.params.max_steps={T}",
            f'env.params.reward="{reward}"',
            f"dqn.recon_lambda={lam}",
            f"dqn.episode_steps={T}",
            f"dqn.learning_starts={T // E}",
            f"dqn.train_every={k}",
            f"dqn.iteration_steps={max(T // 10 // E, 1)}",
            *parallel,
            *p.get("overrides", []),  # the preset's readings, before the caller's
            *extra,
        ],
    )


def snapshot_callback(learner: Any, run_dir: Path, episodes: list[dict[str, Any]]) -> None:
    """After each round of finished episodes: the decoder's reconstruction of four robots'
    current frames in the first environment, ``snapshots/episode_K.png``, K the last
    episode finished (Figs. 5.7-5.10)."""

    if not episodes or not hasattr(learner.net, "reconstruct"):  # an MLP Q-net has no decoder
        return
    # episodes as episodes.csv counts them: every environment's (they end together)
    k = learner.env_steps * learner.env.num_envs // learner.cfg.episode_steps - 1
    images = learner.obs["image"][0, :4].copy()
    save_snapshot(
        learner.net,
        images,
        run_dir / "snapshots" / f"episode_{k:03d}.png",
        learner.env.current_frame,
        f"lambda = {learner.cfg.recon_lambda:g}, after episode {k}",
    )


def reward_text(cfg: ExperimentConfig) -> str:
    """The reward a trial trains on, as a report's header states it: the mode, and r_g
    where the progress term is on (e.g. ``the thesis reward as written``)."""
    params = cfg.env.typed_params()
    mode = {"thesis": "the thesis reward as written", "shaped": "the shaped reward"}
    progress = f" with r_g = {params.progress_reward:g} per metre" if params.progress_reward else ""
    return f'{mode[params.reward_mode]} (`reward_mode = "{params.reward_mode}"`){progress}'


def best_model(cfg: ExperimentConfig) -> Path:
    """The finished seed of ``cfg`` with the most arrivals in its last three episodes."""

    def score(run: Path) -> float:
        return float(read_episodes(run)["arrivals"][-3:].mean())

    return max(find_runs(run_dir_for(cfg).parent, finished=True), key=score)


def _model(run: Path) -> Path:
    """The run's trained model: its best checkpoint, else its final one."""
    return run / BEST if (run / BEST).exists() else run / FINAL


def _agent(run: Path, env: Any):
    """A DQN on ``env`` holding the run's trained Q-network (:func:`_model`)."""

    cfg = load_run_config(run)
    assert cfg.dqn is not None  # chapter 5's runs are DQN runs
    agent = DQN(env, cfg.dqn, seed=cfg.run.seed)
    agent.net.load_state_dict(load_checkpoint(_model(run))["dqn"]["policy"])
    return agent


def evaluate_model(
    run: Path, episodes: int, seed: int, place: str | None = None, eps: float | None = None
) -> list[dict[str, Any]]:
    """The metrics of ``episodes`` test episodes of a run's trained model (best, else
    final), its cameras occluded at ``place`` (or not), acting epsilon-greedily with
    ``eps`` (default: the run's ``dqn.eval_epsilon``)."""

    cfg = load_run_config(run)
    assert cfg.dqn is not None  # chapter 5's runs are DQN runs
    eps = cfg.dqn.eval_epsilon if eps is None else eps
    env = make_env(cfg, seed)
    if place is not None:
        env = Occluded(env, place)
    agent = _agent(run, env)
    return evaluate(lambda obs: agent.act(obs, eps), env, episodes, seed)


def _test_job(job: tuple[str, str | None, int, int]) -> list[dict[str, Any]]:
    """:func:`evaluate_model` of ``(run, place, episodes, seed)`` in a worker process."""

    torch.set_num_threads(1)  # one process per core
    run, place, episodes, seed = job
    return evaluate_model(Path(run), episodes, seed, place)


TEST_SEED = 10_000  # test episodes start from scenes no training episode saw
FROZEN_TEST = "test_frozen.json"  # a lambda trial's frozen test, kept in its run folder


def frozen_test(job: tuple[str, int]) -> dict[str, Any] | None:
    """``(run, episodes)``: the arrivals and collisions of ``episodes`` test episodes of
    the run's trained model, frozen, at its ``dqn.eval_epsilon``, saved in the run as
    :data:`FROZEN_TEST` and read from there when it was taken with the same episodes
    (committed runs keep no checkpoints); None when neither is there."""
    run, episodes = Path(job[0]), job[1]
    path = run / FROZEN_TEST
    if path.exists():
        saved = json.loads(path.read_text())
        if saved["episodes"] == episodes:
            return saved
    model = _model(run)
    if not model.exists():
        return None
    torch.set_num_threads(1)  # one process per core
    tests = evaluate_model(run, episodes, TEST_SEED)
    cfg = load_run_config(run)
    assert cfg.dqn is not None
    result = {
        "episodes": episodes,
        "epsilon": cfg.dqn.eval_epsilon,
        "seed": TEST_SEED,
        "checkpoint": model.stem,
        **{k: [float(t[k]) for t in tests] for k in ("arrivals", "collisions")},
    }
    write_json(path, result)
    return result


def reproduce(part: str, req: Request) -> Outcome:
    """Run one chapter 5 experiment (``part``) end to end, its tests on ``req.workers``
    local processes; its report goes to ``req.out/report-<part>``."""
    preset, out, extra = req.preset, req.out, list(req.extra)
    report = out / f"report-{part}"
    cfgs: dict[Any, ExperimentConfig]  # by lambda, or by reward setting
    if part == "lambda":
        seeds = req.seeds or PRESETS[preset]["seeds"]
        cfgs = {lam: trial_config(preset, lam, "A", out, extra) for lam in LAMBDAS}
        rows, figures = _lambda_report(_train(req, cfgs, seeds), report, preset, req.workers)
    elif part == "rewards":
        seeds = req.seeds or 1
        cfgs = {s: trial_config(preset, 0.5, s, out, extra) for s in SETTINGS}
        rows, figures = _rewards_report(_train(req, cfgs, seeds), report, preset, req.workers)
    else:
        seeds = req.seeds or 1
        cfgs = {"A": trial_config(preset, 0.5, "A", out, extra)}
        rows, figures = _occlusion_report(
            _train(req, cfgs, seeds)["A"], report, preset, req.workers
        )
    cfg = next(iter(cfgs.values()))
    p = PRESETS[preset]
    budget = describe_budget(
        cfg, seeds, f"episodes of {p['max_steps']} steps at {p['image_size']} px"
    )
    share = p["episodes"] * p["max_steps"] / (THESIS_EPISODES * THESIS_STEPS)  # env-steps
    return Outcome(
        report, report / f"chapter5_{part}.md", rows, figures, budget, thesis_share=share
    )


def _train(
    req: Request, cfgs: dict[Any, ExperimentConfig], seeds: int
) -> dict[Any, ExperimentConfig]:
    req.train([(c, s) for s in range(seeds) for c in cfgs.values()], callback=snapshot_callback)
    return cfgs


# -- reports ---------------------------------------------------------------------------------
def _lambda_report(
    cfgs: dict[float, ExperimentConfig], report: Path, preset: str, workers: int
) -> tuple[list[Row], list[Path]]:
    groups = {lam: run_dir_for(c).parent for lam, c in cfgs.items()}
    p = PRESETS[preset]
    # finished runs only: a study reported in parts has seeds (or lambdas) still training
    found = {lam: _finished(group) for lam, group in groups.items()}
    write_report(
        [g for lam, g in groups.items() if found[lam]],
        report,
        points=p["episodes"],
        metrics=("arrivals", "collisions", "reward"),
        finished=True,
        labels={g.name: f"lambda {lam:g}" for lam, g in groups.items()},
    )
    every = "step" if p["train_every"] == 1 else f"{p['train_every']} steps"
    lines = [
        f"# Chapter 5, lambda experiment ({preset} preset)",
        "",
        f"{p['episodes']} episodes of {p['max_steps']} steps, {p['image_size']} px "
        f"cameras, reward setting A under {reward_text(next(iter(cfgs.values())))}, "
        f"an update every {every} (thesis: 100 "
        "episodes of 3000 steps, 128 px, every step). Max arrivals: the highest "
        "episode of the seed-mean arrivals curve (as the thesis), while learning. "
        f"Frozen test: each seed's trained model (best, else final) in {p['test_episodes']} "
        "test episodes without updates, epsilon 0.05, mean ± std over all of them "
        "(n/a: a seed's model is gone and its test was not saved).",
        "",
        "| lambda | seeds | max arrivals (ours) | max arrivals (thesis) | "
        "last-episode arrivals (ours) | frozen test arrivals (ours) |",
        "|---|---|---|---|---|---|",
    ]
    rows, per_episode = [], {}
    jobs = [(str(r), p["test_episodes"]) for runs in found.values() for r in runs]
    tested = dict(
        zip(
            (j[0] for j in jobs),
            get_executor("process", workers).map(frozen_test, jobs, "frozen tests"),
            strict=True,
        )
    )
    for lam, runs in found.items():
        if not runs:  # a study reported in parts: this lambda has no finished seed yet
            nan = float("nan")
            rows.append(
                {"lambda": lam, "seeds": 0, "max_arrivals": nan, "last_mean": nan, "last_std": nan}
            )
            lines.append(f"| {lam:g} | 0 | - | {THESIS_MAX_ARRIVALS[lam]} | - | - |")
            continue
        frozen = [tested[str(r)] for r in runs]
        test = "n/a"
        if all(t is not None for t in frozen):
            a = np.concatenate([t["arrivals"] for t in frozen if t is not None])
            test = f"{a.mean():.1f} ± {a.std():.1f}"
        arr = [read_episodes(r)["arrivals"] for r in runs]
        n = min(len(a) for a in arr)
        per_episode[lam] = np.array([a[:n] for a in arr], float)  # [seeds, episodes]
        curve = per_episode[lam].mean(0)
        last = np.array([a[n - 1] for a in arr])
        rows.append(
            {
                "lambda": lam,
                "seeds": len(runs),
                "max_arrivals": float(curve.max()),
                "last_mean": float(last.mean()),
                "last_std": float(last.std()),
            }
        )
        lines.append(
            f"| {lam:g} | {len(runs)} | {curve.max():.1f} | {THESIS_MAX_ARRIVALS[lam]} "
            f"| {last.mean():.1f} ± {last.std():.1f} | {test} |"
        )
        # the first seed that saved snapshots (a run placed in the study may have none)
        snaps = next((s for r in runs if (s := sorted(r.glob("snapshots/episode_*.png")))), [])
        for snap in snaps[:1] + snaps[-1:]:  # early and late, as Figs. 5.7-5.10
            shutil.copyfile(snap, report / f"reconstruction_lambda{lam:g}_{snap.name}")
    write_csv(report / "lambda.csv", rows, list(rows[0]))
    _fig_arrivals(per_episode, report / "arrivals.png")
    lines += [
        "",
        "Figures: `arrivals.png` (arrivals per episode, the seed mean whose highest "
        "point is the table's max: Fig. 5.6), `curves.png` (arrivals, collisions and "
        "reward against agent-steps, mean ± std over seeds; with several environments "
        "a point averages the episodes that end together, so it stays below the max), "
        "`reconstruction_lambda*_episode_*.png` (input above reconstruction, early and "
        "late in training: Figs. 5.7-5.10).",
    ]
    write_text(report / "chapter5_lambda.md", "\n".join(lines) + "\n")
    nothing = None if any(r["max_arrivals"] > 0 for r in rows) else "no arrival in any episode"
    thesis = [
        compare(
            "Fig. 5.6",
            f"lambda {r['lambda']:g}: max arrivals per episode",
            THESIS_MAX_ARRIVALS[r["lambda"]],
            r["max_arrivals"],
            MAX_ARRIVALS_TOL,
            1,
            not_comparable=nothing,
        )
        for r in rows
    ]
    ran = {r["lambda"]: r["max_arrivals"] for r in rows if r["seeds"]}
    best = strict_best(ran) if ran else None
    missing = [f"{r['lambda']:g}" for r in rows if not r["seeds"]]
    thesis.append(
        claim(
            "Fig. 5.6",
            "lambda with the most arrivals",
            "0.5",
            "tie" if best is None else f"{best:g}",
            best == 0.5,
            nothing or (f"no finished seed at lambda {', '.join(missing)}" if missing else None),
        )
    )
    return thesis, [report / "arrivals.png", report / "curves.png"]


def _finished(group: Path) -> list[Path]:
    """The finished runs in ``group``; none where it has none yet."""
    try:
        return find_runs(group, finished=True)
    except FileNotFoundError:
        return []


def _fig_arrivals(per_episode: dict[float, np.ndarray], path: Path) -> None:
    """Arrivals per episode (``[seeds, episodes]`` per lambda): each seed faint, the
    seed mean bold, its max marked (Fig. 5.6)."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for lam, arr in per_episode.items():
        x = np.arange(1, arr.shape[1] + 1)
        mean = arr.mean(0)
        (line,) = ax.plot(x, mean, label=f"lambda {lam:g} (max {mean.max():.1f})")
        for seed in arr:
            ax.plot(x, seed, color=line.get_color(), alpha=0.25, lw=0.8)
        ax.plot(x[mean.argmax()], mean.max(), "o", color=line.get_color())
    ax.set_xlabel("episode")
    ax.set_ylabel("arrivals per episode")
    ax.legend()
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def _rewards_report(
    cfgs: dict[str, ExperimentConfig], report: Path, preset: str, workers: int
) -> tuple[list[Row], list[Path]]:
    p = PRESETS[preset]
    best = {s: best_model(c) for s, c in cfgs.items()}
    jobs = [(str(best[s]), None, p["test_episodes"], TEST_SEED) for s in SETTINGS]
    tests = dict(
        zip(
            SETTINGS,
            get_executor("process", workers).map(_test_job, jobs, "test episodes"),
            strict=True,
        )
    )
    keys = ("arrivals", "collisions", "near_steps")
    rows = [
        {"setting": s, "episode": i, **{k: r[k] for k in keys}}
        for s in SETTINGS
        for i, r in enumerate(tests[s])
    ]
    report.mkdir(parents=True, exist_ok=True)
    write_csv(report / "tests.csv", rows, list(rows[0]))
    _fig_tests(tests, report / "tests.png")
    for s in SETTINGS:
        _explain_model(best[s], s, report)
    lines = [
        f"# Chapter 5, reward settings ({preset} preset)",
        "",
        f"Best model of each setting (lambda 0.5; {reward_text(cfgs['A'])}), "
        f"{p['test_episodes']} test episodes "
        f"of {p['max_steps']} steps at epsilon 0.05 (thesis: 50 episodes).",
        "",
        "| setting | (r_d, r_l, r_f, r_p) | arrivals (ours) | collisions (ours) | "
        "r_p events (the thesis' count) | thesis |",
        "|---|---|---|---|---|---|",
    ]

    for s in SETTINGS:
        a = np.array([r["arrivals"] for r in tests[s]], float)
        c = np.array([r["collisions"] for r in tests[s]], float)
        near = np.array([r["near_steps"] for r in tests[s]], float)
        w = ", ".join(f"{x:g}" for x in reward_weights(cfgs[s].env.typed_params())[:4])
        lines.append(
            f"| {s} | ({w}) | {a.mean():.1f} ± {a.std():.1f} | "
            f"{c.mean():.0f} ± {c.std():.0f} | {near.mean():.0f} ± {near.std():.0f} | "
            f"{THESIS_REWARDS[s]} |"
        )
    lines += [
        "",
        "Collisions: onsets of contact (a robot's move refused after a free step); "
        "r_p events: robot-steps with an IR distance below 0.5 m, what the thesis' "
        "r_p counts. Figures: `tests.png` "
        "(Fig. 5.12), `gradcam_<setting>.png` (Figs. 5.13-5.15), `swarm_<setting>.png` "
        "(Figs. 5.16-5.18).",
    ]
    write_text(report / "chapter5_rewards.md", "\n".join(lines) + "\n")
    mean = {
        k: {s: np.mean([r[k] for r in tests[s]]) for s in SETTINGS}
        for k in ("arrivals", "collisions")
    }
    ours = {k: ", ".join(f"{s} {v[s]:.1f}" for s in SETTINGS) for k, v in mean.items()}
    arrivals, collisions = mean["arrivals"], mean["collisions"]
    twins = [
        f"{x} and {y}"
        for i, x in enumerate(SETTINGS)
        for y in SETTINGS[i + 1 :]
        if tests[x] == tests[y]
    ]
    why = (
        f"settings {twins[0]} played identical test episodes"
        if twins
        else None
        if sum(arrivals.values()) > 0
        else "no setting made an arrival in the tests"
    )
    thesis = [
        claim(
            "Fig. 5.12",
            "setting with the most arrivals",
            "A",
            ours["arrivals"],
            strict_best(arrivals) == "A",
            why,
        ),
        claim(
            "Fig. 5.12",
            "setting with the fewest arrivals and most collisions",
            "B",
            f"{ours['arrivals']}; collisions {ours['collisions']}",
            strict_best(arrivals, highest=False) == "B" and strict_best(collisions) == "B",
            why,
        ),
        claim(
            "Fig. 5.12",
            "setting with the fewest collisions",
            "C",
            ours["collisions"],
            strict_best(collisions, highest=False) == "C",
            why,
        ),
    ]
    return thesis, [report / "tests.png", report / "gradcam_A.png", report / "swarm_A.png"]


def _explain_model(run: Path, setting: str, report: Path, steps: int = 120) -> None:
    """Grad-CAM gallery of six robots' frames and a top-down snapshot after ``steps``."""

    cfg = load_run_config(run)
    assert cfg.dqn is not None  # chapter 5's runs are DQN runs
    env = make_env(cfg, 20_000)
    agent = _agent(run, env)
    obs, _ = env.reset(seed=20_000)
    for _ in range(steps):
        obs, *_ = env.step(agent.act(obs, cfg.dqn.eval_epsilon))
    robots = np.arange(6)
    images = torch.as_tensor(obs["image"][0, robots])
    vec = vector_of({k: torch.as_tensor(v[0, robots]) for k, v in obs.items()})
    heats, frames, titles = [], [], []
    (names,) = env.action_names  # one branch: the wheel speeds
    for i, r in enumerate(robots):
        policy = ImagePolicy(agent.net, vec[i : i + 1])
        heat = gradcam(policy, agent.net.last_conv, images[i : i + 1])[0]
        a = int(policy(images[i : i + 1].float() / 255).argmax())
        heats.append(heat)
        frames.append(obs["image"][0, r, env.current_frame].transpose(1, 2, 0))
        titles.append(f"robot {r}: {names[a]}")
    save_gallery(frames, heats, report / f"gradcam_{setting}.png", titles)
    frame = env.render(0, "top")
    atomic_write(report / f"swarm_{setting}.png", lambda f: Image.fromarray(frame).save(f, "PNG"))


def _fig_tests(tests: dict[str, list[dict[str, Any]]], path: Path) -> None:
    plt = pyplot()

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    titles = {
        "arrivals": "arrivals",
        "collisions": "collisions (ours)",
        "near_steps": "r_p events (IR < 0.5 m)",
    }
    for ax, (key, title) in zip(axes, titles.items(), strict=True):
        ax.boxplot([[r[key] for r in tests[s]] for s in SETTINGS], tick_labels=list(SETTINGS))
        ax.set_title(f"{title} per test episode", fontsize=10)
        ax.set_xlabel("reward setting")
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def _occlusion_report(
    cfg: ExperimentConfig, report: Path, preset: str, workers: int
) -> tuple[list[Row], list[Path]]:
    p = PRESETS[preset]
    run = best_model(cfg)
    places: list[str | None] = [None, *PLACES]
    jobs = [(str(run), place, p["occlusion_episodes"], 30_000) for place in places]
    results = get_executor("process", workers).map(_test_job, jobs, "occlusion tests")
    report.mkdir(parents=True, exist_ok=True)
    rows = []
    for place, eps in zip(places, results, strict=True):
        a = np.array([e["arrivals"] for e in eps], float)
        rows.append(
            {
                "occlusion": place or "none",
                "episodes": len(a),
                "max": a.max(),
                "min": a.min(),
                "median": float(np.median(a)),
                "std": a.std(),
                "mean": a.mean(),
                "reward": np.mean([e["reward"] for e in eps]),
                "collisions": np.mean([e["collisions"] for e in eps]),
            }
        )
    write_csv(report / "occlusion.csv", rows, list(rows[0]))
    base = rows[0]["mean"]
    # no arrivals without occlusion: no change to measure
    change = {r["occlusion"]: 100 * (r["mean"] - base) / base if base else np.nan for r in rows[1:]}
    lines = [
        f"# Chapter 5, occlusion ({preset} preset)",
        "",
        f"Best setting-A model (lambda 0.5; {reward_text(cfg)}), a grey square of half "
        "the image side over "
        f"every robot's camera, {p['occlusion_episodes']} episodes per place (thesis: 30; "
        f"Table 5.9). Thesis: {THESIS_OCCLUSION}.",
        "",
        "Arrivals per episode (the thesis' measure), and the mean episode reward and "
        "collisions (what the policy was trained on, and its side effect).",
        "",
        "| occlusion | arrivals max | min | median | std | change of the mean | reward "
        "| reward change | collisions |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        first = r is rows[0]
        c = change.get(r["occlusion"], np.nan)
        text = "" if first else "n/a (none to cut)" if np.isnan(c) else f"{c:+.0f}%"
        ref = max(abs(rows[0]["reward"]), 1e-9)
        rchange = "" if first else f"{100 * (r['reward'] - rows[0]['reward']) / ref:+.0f}%"
        lines.append(
            f"| {r['occlusion']} | {r['max']:.0f} | {r['min']:.0f} | "
            f"{r['median']:.1f} | {r['std']:.1f} | {text} | {r['reward']:.0f} | "
            f"{rchange} | {r['collisions']:.0f} |"
        )
    # one frame: how much covering each place lowers the chosen action's Q-value

    env = make_env(load_run_config(run), 40_000)
    agent = _agent(run, env)
    obs = agent.obs
    vec = vector_of({k: torch.as_tensor(v[0, :1]) for k, v in obs.items()})
    image = torch.as_tensor(obs["image"][0, 0])
    size = image.shape[-1]
    drop = occlusion_map(ImagePolicy(agent.net, vec), image, max(size // 8, 1), max(size // 16, 1))
    _fig_occlusion_map(
        obs["image"][0, 0, env.current_frame].transpose(1, 2, 0), drop, report / "occlusion_map.png"
    )
    lines += [
        "",
        "Figure: `occlusion_map.png`, one frame and the drop of its chosen action's "
        "Q-value when a grey patch covers each place.",
    ]
    write_text(report / "chapter5_occlusion.md", "\n".join(lines) + "\n")
    thesis = [
        compare(
            "Table 5.9",
            f"occluded {place.replace('_', '-')}: change of the mean arrivals, %",
            -70.0,
            change[place],
            OCCLUSION_TOL,
            0,
            "~-70%",
        )
        for place in ("upper_left", "centre")
    ]
    return thesis, [report / "occlusion_map.png"]


def _fig_occlusion_map(frame: np.ndarray, drop: np.ndarray, path: Path) -> None:
    plt = pyplot()

    fig, axes = plt.subplots(1, 2, figsize=(7, 3.2))
    axes[0].imshow(frame)
    axes[0].set_title("camera frame")
    im = axes[1].imshow(drop, cmap="RdBu_r", vmin=-abs(drop).max(), vmax=abs(drop).max())
    axes[1].set_title("Q drop when occluded")
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)
