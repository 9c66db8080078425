"""Chapter 4's speed gap: which reading of Table 4.2's r_s ("the reward when the vehicle
speeds up") gives the thesis' speeds? One probe trains ``merge_ch4`` (the full preset's
config: simple task, 3e5 agent-steps, fast backend) per reading x method x seed and
writes ``results.md`` / ``results.csv`` beside this file: the last 10% of each run's
training episodes (as the chapter-4 report), mean ± std over seeds.

    taskset -c 0 python benchmarks/merge/speed/probe.py --out OUT [--seeds 2] [--report-only]

Probes: the readings of r_s (``env.params.speed_reward``): ``scaled`` (ours so far:
highway-env's scaled speed, each decision), ``faster`` (r_s for each decision whose
executed action is "faster"), ``rose`` (r_s for each decision in which the speed rose);
and the traffic's speed, which the thesis does not give: ``traffic30`` (scaled r_s, every
vehicle starting at 29-31.5 m/s and the environmental vehicles keeping it, as the main
road's traffic of highway-env's merge-v0) against ours (start at 20-25 m/s, environmental
vehicles' desired speeds 22-28 m/s).

The AVs' lowest target speed (issue 29, part 3: on the hard task the Safety Check's
remaining crashes are rear-ends at the 20 m/s floor of highway-env's 20-30 m/s), under
traffic30 and trained with it: ``floor15`` (15, 22.5, 30 m/s) and ``floor10`` (10-30 m/s
in steps of 5; "slower" goes on braking). Another task, methods and output name:

    taskset -c 0 python benchmarks/merge/speed/probe.py --out OUT --task hard \
        --methods ttc_scs_both --probes traffic30 floor15 floor10 --seeds 3 --name floor_hard

The AVs routed to the goal (``env.params.av_route``: the off-ramp from any lane), on top of
traffic30 and floor15: ``traffic30-route``, ``floor15-route``. The Safety Check at 5 s
instead of the methods' 3 s: ``traffic30-5s``, ``floor15-5s`` (defined, not yet run).

The hard task's obstacle ("in the middle of the main lane"; ours: x = 380 m, the road's
middle, on main lane 0), on top of floor15-route: on main lane 1, the lane the ramp merges
into (``floor15-route-lane1``, a reading), and no obstacle at all
(``floor15-route-no-obstacle``, not a reading: what the obstacle costs)::

    taskset -c 0 python benchmarks/merge/speed/probe.py --out OUT --task hard \
        --methods ttc_scs_both --probes floor15-route floor15-route-lane1 \
        floor15-route-no-obstacle --seeds 3 --name obstacle_hard

The scaled r_s under the 15 m/s floor: ours maps the target speeds (15-30 m/s) onto 0-1,
clipped; highway-env's merge-v0 maps its ``reward_speed_range`` [20, 30] m/s whatever the
target speeds, unclipped (negative below 20 m/s): ``floor15-route-range20``::

    taskset -c 0 python benchmarks/merge/speed/probe.py --out OUT --task hard \
        --methods ttc_scs_both --probes floor15-route floor15-route-range20 --seeds 3 \
        --name range_hard
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from swarmdrl.experiments.report import final_values
from swarmdrl.experiments.rundir import run_dir_for
from swarmdrl.experiments.train import train
from swarmdrl.io import write_csv, write_text
from swarmdrl.thesis.chapter4 import METHODS, THESIS, VARIANTS, method_config
from swarmdrl.thesis.results import TRAFFIC30

SPEED_PROBES = {  # the r_s readings and the traffic's speed (the default probes)
    "scaled": ['env.params.speed_reward="scaled"'],
    "faster": ['env.params.speed_reward="faster"'],
    "rose": ['env.params.speed_reward="rose"'],
    "traffic30": list(TRAFFIC30),
}
FLOOR_PROBES = {  # the AVs' lowest target speed, under traffic30
    "floor15": [*TRAFFIC30, "env.params.target_speeds=[15.0, 22.5, 30.0]"],
    "floor10": [*TRAFFIC30, "env.params.target_speeds=[10.0, 15.0, 20.0, 25.0, 30.0]"],
}
THRESHOLD_PROBES = {  # the Safety Check at 5 s (the thesis' 3 s is the methods' own)
    "traffic30-5s": [*TRAFFIC30, "env.params.safety=5.0"],
    "floor15-5s": [*FLOOR_PROBES["floor15"], "env.params.safety=5.0"],
}
ROUTE_PROBES = {  # AVs routed to the goal: the off-ramp from any lane (env.params.av_route)
    "traffic30-route": [*TRAFFIC30, "env.params.av_route=true"],
    "floor15-route": [*FLOOR_PROBES["floor15"], "env.params.av_route=true"],
}
OBSTACLE_PROBES = {  # the hard task's obstacle, under floor15-route
    "floor15-route-lane1": [*ROUTE_PROBES["floor15-route"], "env.params.obstacle_lane=1"],
    "floor15-route-no-obstacle": [*ROUTE_PROBES["floor15-route"], "env.params.obstacle=false"],
}
RANGE_PROBES = {  # r_s mapped as highway-env merge-v0 does: [20, 30] m/s, not clipped
    "floor15-route-range20": [
        *ROUTE_PROBES["floor15-route"],
        "env.params.speed_reward_range=[20.0, 30.0]",
    ],
}
PROBES = (
    SPEED_PROBES | FLOOR_PROBES | THRESHOLD_PROBES | ROUTE_PROBES | OBSTACLE_PROBES | RANGE_PROBES
)
METRICS = ("arrivals", "collisions", "missed", "speed", "replaced")
HERE = Path(__file__).parent


def config(task: str, method: str, probe: str, seed: int, out: Path):
    name = f"speed-{probe}-{method}" if task == "simple" else f"speed-{task}-{probe}-{method}"
    extra = [*PROBES[probe], "run.tensorboard=false", f'run.name="{name}"', f"run.seed={seed}"]
    return method_config(task, "full", method, out, extra)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/merge-speed"))
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--probes", nargs="+", default=list(SPEED_PROBES), choices=list(PROBES))
    ap.add_argument("--task", default="simple", choices=list(THESIS))
    ap.add_argument("--methods", nargs="+", default=["ttc", "ttc_scs"], choices=METHODS + VARIANTS)
    ap.add_argument("--name", default="results", help="the outputs' stem beside this file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for probe in args.probes:
        for method in args.methods:
            finals = []
            for seed in range(args.seeds):
                cfg = config(args.task, method, probe, seed, args.out)
                if not args.report_only:
                    train(cfg, resume=True)
                finals.append(final_values(run_dir_for(cfg)))
            row = {"probe": probe, "method": method, "seeds": len(finals)}
            for m in METRICS:
                v = np.array([f[m] for f in finals])
                row[f"{m}_mean"], row[f"{m}_std"] = float(v.mean()), float(v.std())
            rows.append(row)
    write_csv(HERE / f"{args.name}.csv", rows, list(rows[0]))
    t = THESIS[args.task]
    lines = [
        "| probe | method | arrivals | collisions | missed exits | speed m/s | replaced | "
        "thesis arrivals / collisions / speed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = [f"{r[f'{m}_mean']:.2f} ± {r[f'{m}_std']:.2f}" for m in METRICS]
        th = "{:g} / {:g} / {:g}".format(*t.get(r["method"], t["ttc_scs"]))
        lines.append(f"| {r['probe']} | {r['method']} | " + " | ".join(cells) + f" | {th} |")
    write_text(HERE / f"{args.name}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
