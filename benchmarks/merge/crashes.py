"""Whom the AVs of trained chapter-4 controllers crash into (issue 11: why collisions differ).

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/merge/crashes.py \
        --groups OUT/hard/ch4-hard-full-ttc OUT/hard/ch4-hard-full-ttc_scs_proposed \
        --out results/chapter4-hard/report

Every seed's final controller of each run group (checkpoints needed), greedy, on the fast
backend, ``--envs`` environments x ``--decisions`` decisions from the evaluation seed. Each
AV crash is put in one class by what else crashed in the same environment and decision
(1 s): a car that was *behind* the AV before the decision (it ran into the AV, or the AV
cut in front of it), a car *ahead* (the AV ran into it, or it cut in), another AV, or
nothing else (an obstacle: the hard task's, or the end of the merge lane). A car's crash
is attributed to the nearest crashed AV. Writes ``crashes.md`` / ``crashes.csv``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from controllers import final_controller, parse_args  # beside this script

from swarmdrl.envs.merge.fast import CRASH
from swarmdrl.io import write_csv, write_text

CLASSES = ("car behind", "car ahead", "another AV", "obstacle")


@torch.inference_mode()
def classify(run: Path, envs: int, decisions: int) -> dict[str, int]:
    """Counts of AV crashes per class of :data:`CLASSES`, and of decisions taken."""
    env, policy, obs = final_controller(run, envs, {"backend": "fast"})
    sim, n_av, n_ev = env.sim, env.num_agents, env.sim.n_ev
    counts = dict.fromkeys(CLASSES, 0) | {"decisions": 0}
    for _ in range(decisions):
        x = sim.scene().x.copy()  # before the decision
        counts["decisions"] += int(env.active.sum())
        obs, *_ = env.step(policy(obs))
        crashed = sim.events == CRASH  # every vehicle's events of that decision, not only the AVs'
        for e in np.flatnonzero(crashed[:, :n_av].any(1)):
            avs = np.flatnonzero(crashed[e, :n_av])
            cars = n_av + np.flatnonzero(crashed[e, n_av : n_av + n_ev])
            partner = {a: [] for a in avs}
            for c in cars:  # each crashed car goes with the nearest crashed AV
                partner[avs[np.abs(x[e, avs] - x[e, c]).argmin()]].append(c)
            for a in avs:
                if partner[a]:
                    c = min(partner[a], key=lambda c: abs(x[e, c] - x[e, a]))
                    counts["car behind" if x[e, c] < x[e, a] else "car ahead"] += 1
                else:
                    counts["another AV" if len(avs) > 1 else "obstacle"] += 1
    env.close()
    return counts


def main() -> None:
    args = parse_args(__doc__)
    rows = []
    for group in args.groups:
        total = dict.fromkeys((*CLASSES, "decisions"), 0)
        for run in sorted(group.glob("seed_*")):
            for k, v in classify(run, args.envs, args.decisions).items():
                total[k] += v
        crashes = sum(total[c] for c in CLASSES)
        rows.append(
            {
                "group": group.name,
                "crashes": crashes,
                "per_1000_decisions": 1000 * crashes / max(total["decisions"], 1),
                **{c: total[c] / max(crashes, 1) for c in CLASSES},
            }
        )
    write_csv(args.out / "crashes.csv", rows, list(rows[0]))
    lines = [
        f"AV crashes of the final controllers, every seed, greedy, fast backend, "
        f"{args.envs} environments x {args.decisions} decisions "
        "(`benchmarks/merge/crashes.py`): per 1000 AV decisions, and the share of "
        "each partner (judged by what else crashed in the same decision).",
        "",
        "| group | AV crashes | per 1000 decisions | " + " | ".join(CLASSES) + " |",
        "|---|---|---|" + "---|" * len(CLASSES),
    ]
    lines += [
        f"| {r['group']} | {r['crashes']} | {r['per_1000_decisions']:.1f} | "
        + " | ".join(f"{r[c]:.0%}" for c in CLASSES)
        + " |"
        for r in rows
    ]
    write_text(args.out / "crashes.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
