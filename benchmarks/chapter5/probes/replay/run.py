"""The replay probe: 20-episode `long32` trials (shaped reward with r_g = 5, lambda 1.0,
setting A, seed 0) with the replay read as 3000 transitions (ours) or as 3000 env steps
of 36 robots (108,000 transitions, ~1.3 GB at 32 px):

    python benchmarks/chapter5/probes/replay/run.py 3000 OUT      # one core each
    python benchmarks/chapter5/probes/replay/run.py 108000 OUT
    python benchmarks/chapter5/test_gap.py OUT/replay3000/seed_0 --eps 0.05 --episodes 4
"""

import sys
from pathlib import Path

from swarmdrl.experiments.chapter5 import snapshot_callback, trial_config
from swarmdrl.experiments.executors import ProcessExecutor
from swarmdrl.experiments.seeds import train_trials

buffer, out = int(sys.argv[1]), Path(sys.argv[2])
extra = ['env.params.reward_mode="shaped"', "env.params.progress_reward=5.0",
         f"run.total_agent_steps={20 * 3000 * 36}", f"dqn.buffer_size={buffer}",
         f'run.name="replay{buffer}"', "run.tensorboard=false"]  # fmt: skip
cfg = trial_config("long32", 1.0, "A", out, extra)
train_trials([(cfg, 0)], ProcessExecutor(1), True, snapshot_callback)
