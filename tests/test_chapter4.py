"""The chapter 4 pipeline end to end on a tiny budget (the real runs are in benchmarks/)."""

import csv
from dataclasses import replace

from swarmdrl.experiments.report import read_episodes
from swarmdrl.thesis.base import Request
from swarmdrl.thesis.chapter4 import METHODS, THRESHOLDS, fig_sweep, thesis_rows
from swarmdrl.thesis.registry import reproduce

TINY = [
    "run.total_agent_steps=160",
    "env.num_envs=2",
    "env.params.max_steps=8",
    "ppo.hidden=[32, 32]",
    "run.tensorboard=false",
]

KEYS = [f"{k}_{s}" for k in ("collisions", "arrivals") for s in ("mean", "std")]


def test_reproduce_merge_writes_curves_sweep_and_thesis_table(tmp_path):
    request = Request("quick", tmp_path, seeds=1, workers=1, extra=TINY, progress=False)
    outcome = reproduce("merge", "simple", request)
    report = outcome.report
    rows = {r.quantity: r for r in outcome.rows}
    assert rows["TTC + Safety Check: collisions"].thesis == "0.47"
    assert rows["Safety Check threshold with the fewest collisions"].thesis == "3 s"
    assert "backend fast" in outcome.budget  # the quick preset runs on the fast backend
    for name in ("curves.png", "curves.csv", "summary.md", "sweep.png", "sweep.csv", "chapter4.md"):
        assert (report / name).stat().st_size > 0, name
    md = (report / "chapter4.md").read_text()
    assert "| TTC + Safety Check |" in md and "| 3.1 |" in md and "| 9 s |" in md
    eps = {m: read_episodes(tmp_path / f"ch4-simple-quick-{m}" / "seed_0") for m in METHODS}
    for m in METHODS:
        assert {"arrivals", "collisions", "speed", "replaced"} <= set(eps[m])
    assert eps["ttc_scs"]["replaced"].sum() > 0 and eps["ttc"]["replaced"].sum() == 0
    # PPO learnt from the executed actions and counted the replacements
    with (tmp_path / "ch4-simple-quick-ttc_scs" / "seed_0" / "updates.csv").open() as f:
        assert max(float(row["replaced_frac"]) for row in csv.DictReader(f)) > 0
    sweep = list(csv.DictReader((report / "sweep.csv").open()))
    assert [(r["method"], float(r["threshold"])) for r in sweep] == [
        ("ttc_scs", t) for t in THRESHOLDS
    ]
    # controllers trained on the fast backend behave the same on highway-env's
    ref = list(csv.DictReader((report / "reference.csv").open()))
    assert {(r["method"], r["backend"]) for r in ref} == {
        (m, b) for m in METHODS for b in ("fast", "highway")
    }
    assert all(r["identical"] == r["episodes"] == "2" for r in ref)
    assert "| TTC + Safety Check | collisions |" in md and "2 / 2 | agree |" in md
    # beyond the thesis: the Safety Check controllers with undecided AVs ignored or seen;
    # "ignore" is how they were trained, so it repeats the fast backend's reference episodes
    und = list(csv.DictReader((report / "undecided.csv").open()))
    assert [(r["method"], r["undecided"]) for r in und] == [
        ("ttc_scs", "ignore"),
        ("ttc_scs", "current"),
    ]
    fast = next(r for r in ref if r["method"] == "ttc_scs" and r["backend"] == "fast")
    assert und[0]["collisions_mean"] == fast["collisions_mean"]
    assert "| TTC + Safety Check | current |" in md
    assert "Interim" not in md
    # a study in parts: reporting 2 seeds with 1 trained is an interim report of what
    # finished, from the evaluations already saved (reused, not repeated)
    saved = (tmp_path / "ch4-simple-quick-ttc" / "seed_0" / "eval_final_highway.json").stat()
    interim = reproduce("merge", "simple", replace(request, seeds=2, report_only=True))
    assert (
        "**Interim: 3 of 6 trials have finished.**"
        in interim.report.joinpath("chapter4.md").read_text()
    )
    again = (tmp_path / "ch4-simple-quick-ttc" / "seed_0" / "eval_final_highway.json").stat()
    assert again.st_mtime_ns == saved.st_mtime_ns


def test_both_rules_are_set_beside_the_thesis_safety_check_labelled_as_ours():
    run = {"arrivals": 3.5, "collisions": 0.5, "speed": 26.0}
    finals = {m: [run] for m in METHODS}
    sweep = [{"method": "ttc_scs", "threshold": t, "collisions_mean": t} for t in THRESHOLDS]
    plain = {r.quantity for r in thesis_rows("simple", finals, sweep)}
    assert not any("ours" in q for q in plain)
    rows = {r.quantity: r for r in thesis_rows("simple", finals | {"ttc_scs_both": [run]}, sweep)}
    both = rows["both rules (ours) against TTC + Safety Check: collisions"]
    assert both.thesis == "0.47" and both.verdict.startswith("matches")
    assert len(rows) == len(plain) + 3


def test_an_interim_sweep_plots_the_thresholds_trained_so_far(tmp_path):
    rows = [
        {"method": m, "threshold": t, "episodes": 2, **dict.fromkeys(KEYS, 1.0)}
        for m, ts in (("ttc_scs", THRESHOLDS), ("ttc_scs_both", (3.0,)))
        for t in ts
    ]
    fig_sweep(rows, tmp_path)
    assert (tmp_path / "sweep.png").stat().st_size > 0


def test_each_swept_method_trains_a_controller_per_threshold_with_its_own_rules(tmp_path):
    from swarmdrl.thesis.chapter4 import method_config, sweep_name

    assert sweep_name("ttc_scs", 3.0) == "ttc_scs" and sweep_name("ttc_scs", 5.0) == "scs_5"
    both = method_config("simple", "full", sweep_name("ttc_scs_both", 7.0), tmp_path, [])
    p = both.env.typed_params()
    assert (p.safety, p.safety_undecided, both.ppo.learn_from) == (7.0, "current", "proposed")
    thesis = method_config("simple", "full", "scs_1", tmp_path, []).env.typed_params()
    assert (thesis.safety, thesis.safety_undecided) == (1.0, "ignore")
