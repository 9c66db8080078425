"""The chapter 3 pipeline end to end on a tiny budget (the real runs are in benchmarks/)."""

from swarmdrl.experiments.chapter3 import METHODS, reproduce
from swarmdrl.experiments.report import read_episodes

TINY = ["run.total_agent_steps=4000", "env.num_envs=2", "env.params.max_steps=12",
        "ppo.num_steps=12", "ppo.minibatch_size=256", "ppo.hidden=[32, 32]",
        "run.tensorboard=false"]  # fmt: skip


def test_reproduce_walljump_writes_every_figure_and_table(tmp_path):
    report = reproduce("quick", seeds=1, out=tmp_path, workers=1, extra=TINY, progress=False)
    for name in ("curves.png", "lessons.png", "flexibility.png", "flexibility.csv",
                 "summary.md", "chapter3.md"):  # fmt: skip
        assert (report / name).stat().st_size > 0, name
    md = (report / "chapter3.md").read_text()
    assert "| STACL |" in md and "~0.43" in md and "7 m" in md
    lessons = {
        m: set(read_episodes(tmp_path / f"ch3-quick-{m}" / "seed_0")["lesson"]) for m in METHODS
    }
    assert lessons["none"] == {3.0}  # the target only
    assert lessons["manual"] <= {0.0, 1.0, 2.0, 3.0} and 0.0 in lessons["manual"]
    # a trained STACL policy (with its vote branch) renders on a fixed wall
    from swarmdrl.experiments.render import render_clip

    clip = render_clip("walljump", str(tmp_path / "ch3-quick-stacl" / "seed_0"), tmp_path / "s.gif",
                       steps=2, every=1, params={"wall_height": 6.0})  # fmt: skip
    assert clip["frames"] == 3
    # running it again reuses the finished runs
    again = reproduce("quick", seeds=1, out=tmp_path, workers=1, extra=TINY, progress=False)
    assert again == report
