"""The chapter-5 readings probes' table (issue 27, part 1): per probe, arrivals per training
episode, their max and mean over episodes 11-20, and the frozen test (``test_gap.py``'s
row, saved as ``NAME/test.md``):

    python benchmarks/chapter5/probes/readings/table.py   # prints the Markdown tables

Each probe folder holds its run's ``config.toml``, ``episodes.csv``, ``updates.csv``,
``summary.json`` and ``test.md``. The first table's probes change one thing of
``../replay/replay108000`` (lambda 1.0, long32); the second's, Eq. 5.3's reduction, one
thing of the ``thesis32`` study's lambda-0.5 trial (its first 20 episodes, from
``results/chapter5-thesis32/``; lambda 1.0 beside it, whose loss has no reconstruction);
the third's, the target network and the learning rate, one thing of its lambda-1.0 trial;
the fourth's one thing of the ``thesis32-target100`` preset's lambda-1.0 trial; the
fifth's the replay's size of the ``thesis32-nstep3`` preset; the sixth's one thing of
that preset against the frozen swarm's knots; the seventh's pushing robots; the eighth's the
thesis reward as written under pushing.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from swarmdrl.experiments.report import read_columns, read_episodes

HERE = Path(__file__).parent
BASE = HERE.parent / "replay" / "replay108000"
# what each probe changes from the base (the readings the thesis leaves open, and ours)
PROBES = {
    "base: replay 108,000 transitions (../replay/replay108000)": BASE,
    "double DQN": HERE / "double",
    "target copy every 2,000 gradient steps (base: 500)": HERE / "target2000",
    "Huber Bellman loss (base: squared, Eq. 5.2)": HERE / "huber",
    "learning rate 1e-4 (base: 2.5e-4)": HERE / "lr1e-4",
    "one gradient step per env step of the learner (4 envs; base: one per env step of each)": HERE
    / "perlearner",
}
RESULTS = HERE.parents[3] / "results"
THESIS32 = RESULTS / "chapter5-thesis32"


def study_seeds(trial: Path, what: str) -> dict[str, Path]:
    """A committed study's ``trial`` folder's three seeds, labelled ``what`` and the seed
    (their first 20 episodes: the spread a probe has to beat)."""
    return {f"{what} seed {s} (first 20 episodes)": trial / f"seed_{s}" for s in range(3)}


RECONSTRUCTION = {  # thesis32, 20 episodes: Eq. 5.3 per value (the study's) or per image
    "lambda 1.0 (thesis32 study, first 20 episodes)": THESIS32
    / "ch5-thesis32-lambda1-A"
    / "seed_0",
    "lambda 0.5, mean over values (thesis32 study, first 20 episodes)": THESIS32
    / "ch5-thesis32-lambda0.5-A"
    / "seed_0",
    "lambda 0.5, sum over each image (recsum_lambda0.5)": HERE / "recsum_lambda0.5",
}
# thesis32, 20 episodes: one change each of the study's own trial (lambda 1.0, seed 0;
# the lead again with seed 1 and at lambda 0.5), beside the study's three seeds' first 20
# episodes (the spread a change has to beat)
STUDY = THESIS32 / "ch5-thesis32-lambda1-A"
THESIS32_PROBES = {
    **study_seeds(STUDY, "lambda 1.0, thesis32 study"),
    "no target network: Eq. 5.2's max over Q(s', a'; theta) (target1)": HERE / "target1",
    "target copy every 50 gradient steps (target50)": HERE / "target50",
    "target copy every 100 gradient steps (target100; study: 500)": HERE / "target100",
    "target100, seed 1": HERE / "target100_seed1",
    "target100, seed 2": HERE / "target100_seed2",
    "learning rate 5e-4 (lr5e-4; study: 2.5e-4)": HERE / "lr5e-4",
    "learning rate 1e-3 (lr1e-3)": HERE / "lr1e-3",
    **study_seeds(THESIS32 / "ch5-thesis32-lambda0.5-A", "lambda 0.5, thesis32 study"),
    "lambda 0.5, target100": HERE / "target100_lambda0.5",
    "lambda 0.5, target100, seed 1": HERE / "target100_lambda0.5_seed1",
}
# thesis32-target100, 20 episodes: one change each of its lambda-1.0 seed-0 trial (the
# target100 probe: the same config), the readings after the target period
TARGET100_PROBES = {
    "target100 (the thesis32-target100 preset; seed 0)": HERE / "target100",
    "ChainerRL's DQN defaults: Huber error, Adam lr 1e-3 with eps 1e-2": HERE
    / "chainerrl_target100",
    "dueling heads (dueling_target100)": HERE / "dueling_target100",
    "prioritized replay (prioritized_target100)": HERE / "prioritized_target100",
    "one gradient step per env step of the learner, a copy every 25 (perlearner_target100)": HERE
    / "perlearner_target100",
    "no gradient clipping (noclip_target100; ours: max norm 10)": HERE / "noclip_target100",
    "one environment of 36 robots, as the thesis (env1_target100)": HERE / "env1_target100",
    "3-step returns (nstep3_target100; ours)": HERE / "nstep3_target100",
    "3-step returns, seed 1": HERE / "nstep3_target100_seed1",
    "3-step returns and dueling heads (duelnstep3_target100; n-step ours)": HERE
    / "duelnstep3_target100",
    "target100, seed 1 (the probe of the third table)": HERE / "target100_seed1",
}
# thesis32-nstep3, 20 episodes: the replay as the thesis' window of 3000 time steps of
# every environment (4 x 3000 x 36 transitions), beside the preset's own first episodes
NSTEP3 = RESULTS / "chapter5-thesis32-nstep3"
# the thesis32-nstep3 preset's two 20-episode seeds, the baseline of the tables below
NSTEP3_SEEDS = {
    "3-step returns (nstep3_target100; the thesis32-nstep3 preset)": HERE / "nstep3_target100",
    "3-step returns, seed 1": HERE / "nstep3_target100_seed1",
}
NSTEP3_PROBES = {
    **NSTEP3_SEEDS,
    "replay 432,000 transitions (buf432k_nstep3; preset: 108,000)": HERE / "buf432k_nstep3",
    "replay 432,000, seed 1": HERE / "buf432k_nstep3_seed1",
    **study_seeds(NSTEP3 / "ch5-thesis32-nstep3-lambda0.5-A", "lambda 0.5, thesis32-nstep3 study"),
    "lambda 0.5, replay 432,000 (buf432k_nstep3_lambda0.5)": HERE / "buf432k_nstep3_lambda0.5",
}
# thesis32-nstep3, 20 episodes, lambda 1.0: what the frozen swarm's knots suggest
# (results/chapter5-thesis32-nstep3/stalls/): sliding contacts, r_p on every refused move,
# 5-step returns, beside the preset's two seeds
STALL_PROBES = {
    **NSTEP3_SEEDS,
    "contacts slide (slide_nstep3; preset: a refused robot stays)": HERE / "slide_nstep3",
    "contacts slide, seed 1": HERE / "slide_nstep3_seed1",
    "5-step returns (nstep5; preset: 3)": HERE / "nstep5",
    "5-step returns, seed 1": HERE / "nstep5_seed1",
}
# thesis32-nstep3, 20 episodes, lambda 1.0: robots that push each other, as the thesis'
# Unity rigid bodies would (the thesis32-nstep3-push preset), beside the preset's two seeds
PUSH_SEEDS = {
    "robots push each other (push_nstep3; preset: a refused robot stays)": HERE / "push_nstep3",
    "robots push each other, seed 1": HERE / "push_nstep3_seed1",
}
PUSH_PROBES = {**NSTEP3_SEEDS, **PUSH_SEEDS}
# the thesis32-nstep3-push preset under the thesis reward as written (reward_mode "thesis",
# no progress term), beside the push probes under the shaped reward
THESIS_REWARD_PROBES = {
    **PUSH_SEEDS,
    "push, the thesis reward as written (push_thesisreward)": HERE / "push_thesisreward",
    "push, the thesis reward, seed 1": HERE / "push_thesisreward_seed1",
}
EPISODES = 20
EPISODE_STEPS = 36 * 3000  # agent-steps of one episode of one environment (36 robots)
_ARRIVALS = re.compile(r"\| 0\.05 \| frozen \| \[([0-9, ]+)\] \| ([0-9.]+) \|")


def frozen(run: Path) -> str:
    test = run / "test.md"
    if not test.exists():
        return "-"
    m = _ARRIVALS.search(test.read_text())
    return f"[{m.group(1)}]: {m.group(2)}" if m else "-"


def table(probes: dict[str, Path]) -> None:
    """One Markdown table of ``probes``' first :data:`EPISODES` episodes. The wall time
    and frozen test are a run's own (a longer study's whole run: "-")."""
    print(
        "| probe | arrivals per training episode | max | mean, episodes 11-20 | frozen test "
        "at epsilon 0.05 (4 episodes) | gradient steps | wall time |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, run in probes.items():
        if not (run / "summary.json").exists():
            continue
        # one row per episode of one environment (36 robots), as the thesis
        per = read_episodes(run)["arrivals"][:EPISODES]
        updates = read_columns(run / "updates.csv")
        steps = updates["optimizer_steps"][updates["agent_step"] <= per.size * EPISODE_STEPS].sum()
        summary = json.loads((run / "summary.json").read_text())
        whole = summary["agent_steps"] <= EPISODES * EPISODE_STEPS
        wall = f"{summary['wall_time_s'] / 60:.0f} min" if whole else "-"
        print(
            f"| {label} | {' '.join(f'{a:g}' for a in per)} | {per.max():g} | "
            f"{np.mean(per[10:]):.1f} | {frozen(run) if whole else '-'} | {steps:,.0f} | {wall} |"
        )


def main() -> None:
    table(PROBES)
    print()
    table(RECONSTRUCTION)
    print()
    table(THESIS32_PROBES)
    print()
    table(TARGET100_PROBES)
    print()
    table(NSTEP3_PROBES)
    print()
    table(STALL_PROBES)
    print()
    table(PUSH_PROBES)
    print()
    table(THESIS_REWARD_PROBES)


if __name__ == "__main__":
    main()
