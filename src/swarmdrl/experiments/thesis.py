"""The thesis reproduced with one command: every chapter's experiments behind one registry,
and one report that sets each thesis number beside ours with a verdict.

``swarmdrl reproduce walljump|merge|roundtrip [--part P]`` runs one part of one chapter;
``swarmdrl reproduce all`` runs every part of every chapter and writes ``OUT/thesis.md``
and ``OUT/thesis.html`` (the figures inline). Each chapter module defines
``reproduce(part, request) -> Outcome``; a new chapter is one :data:`CHAPTERS` entry.
"""

from __future__ import annotations

import base64
import importlib
import os
import platform
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmdrl.experiments.executors import Executor, ProcessExecutor, usable_cores
from swarmdrl.io import write_text
from swarmdrl.validation import ConfigError

if TYPE_CHECKING:  # the CLI imports this module: no torch at start-up
    from swarmdrl.experiments.config import ExperimentConfig


@dataclass(frozen=True)
class Request:
    """What every chapter's ``reproduce`` takes.

    preset: the budget (``quick``: minutes on 2 cores; ``full``: the thesis' budget, or
        what one machine affords where the chapter says so). seeds: per method (None: the
        preset's). out: the folder of the runs and reports. workers: local processes for
        trials (without ``executor``) and for evaluations. extra: ``key=value`` config
        overrides for every trial. report_only: train nothing, report the finished runs.
    """

    preset: str = "quick"
    out: Path = Path("runs")
    seeds: int | None = None
    workers: int = field(default_factory=usable_cores)
    extra: tuple[str, ...] = ()
    progress: bool = True
    report_only: bool = False
    executor: Executor | None = None

    def train(
        self,
        trials: list[tuple[ExperimentConfig, int]],
        callback: Callable[..., None] | None = None,
    ) -> None:
        """Train ``(config, seed offset)`` trials on the executor, resuming unfinished and
        reusing finished runs; nothing with ``report_only``."""
        from swarmdrl.experiments.seeds import train_trials

        if not self.report_only:
            executor = self.executor or ProcessExecutor(self.workers)
            train_trials(trials, executor, self.progress, callback)


@dataclass(frozen=True)
class Row:
    """One thesis number or claim beside ours: where (``table``), what, both values as
    text, and the verdict (``matches`` / ``differs``, and by how much, or ``not
    comparable``: ours sits at a cap or nothing was learned, so agreeing would mean
    nothing)."""

    table: str
    quantity: str
    thesis: str
    ours: str
    verdict: str

    @property
    def comparable(self) -> bool:
        return not self.verdict.startswith(("not comparable", "no result"))


NOT_COMPARABLE = "not comparable: "


def compare(table: str, quantity: str, thesis: float, ours: Sequence[float] | float,
            rel_tol: float, digits: int = 2, thesis_text: str | None = None,
            not_comparable: str | None = None) -> Row:  # fmt: skip
    """A numeric row: ``ours`` (one value per seed; NaN = no result) matches ``thesis``
    when its mean is within ``rel_tol`` x ``|thesis|`` of it. ``not_comparable``: why ours
    cannot be set against the thesis' (the verdict says so, whatever the numbers)."""
    v = np.atleast_1d(np.asarray(ours, float))
    v = v[~np.isnan(v)]
    text = thesis_text or f"{thesis:g}"
    if not v.size:
        return Row(table, quantity, text, "n/a", "no result")
    mean, diff = float(v.mean()), float(v.mean() - thesis)
    ours_text = f"{mean:.{digits}f}" + (f" ± {v.std():.{digits}f}" if v.size > 1 else "")
    tol = rel_tol * abs(thesis)
    if not_comparable:
        verdict = NOT_COMPARABLE + not_comparable
    elif abs(diff) <= tol:
        verdict = f"matches ({diff:+.{digits}f}, within ±{100 * rel_tol:.0f}%)"
    else:
        rel = f", {100 * diff / abs(thesis):+.0f}%" if thesis else ""
        verdict = f"differs by {diff:+.{digits}f}{rel}"
    return Row(table, quantity, text, ours_text, verdict)


def claim(table: str, quantity: str, thesis: str, ours: str, holds: bool,
          not_comparable: str | None = None) -> Row:  # fmt: skip
    """A qualitative row: the thesis' claim holds for ours or not (or cannot be judged:
    ``not_comparable`` says why)."""
    if not_comparable:
        return Row(table, quantity, thesis, ours, NOT_COMPARABLE + not_comparable)
    return Row(table, quantity, thesis, ours, "matches" if holds else "differs")


def strict_best(values: dict[Any, float], highest: bool = True) -> Any:
    """The key of the single highest (lowest) value; None on a tie: a claim that one
    method is best does not hold when several share the best value."""
    sign = 1 if highest else -1
    best = max(sign * v for v in values.values())
    keys = [k for k, v in values.items() if sign * v == best]
    return keys[0] if len(keys) == 1 else None


def plural(n: int, word: str) -> str:
    return f"{n} {word}{'s' * (n != 1)}"


@dataclass(frozen=True)
class Outcome:
    """What one part of a chapter produced: its report folder and Markdown, the thesis
    comparison rows, its main figures, a one-line budget (per trial, seeds) and that
    budget as a share of the thesis' (training steps per trial; None: not stated)."""

    report: Path
    markdown: Path
    rows: list[Row]
    figures: list[Path]
    budget: str
    wall_s: float = 0.0
    thesis_share: float | None = None


@dataclass(frozen=True)
class Chapter:
    """A chapter of the thesis: its parts (run in order), presets, the module holding its
    ``reproduce(part, request)``, and its folder under ``reproduce all``'s OUT
    (``{part}`` is replaced by the part)."""

    number: int
    title: str
    parts: tuple[str, ...]
    presets: tuple[str, ...]
    module: str
    folder: str
    part_titles: dict[str, str] = field(default_factory=dict)

    def folder_for(self, part: str) -> str:
        return self.folder.format(part=part)


CHAPTERS: dict[str, Chapter] = {
    "walljump": Chapter(
        3, "STACL: a self-teaching curriculum for collective wall jumping", ("curricula",),
        ("quick", "full"), "swarmdrl.experiments.chapter3", "chapter3",
        {"curricula": "none, manual, random and STACL curricula"},
    ),
    "merge": Chapter(
        4, "Time-to-collision features and the Safety Check on the highway merge",
        ("simple", "hard"), ("quick", "full"), "swarmdrl.experiments.chapter4",
        "chapter4-{part}", {"simple": "simple task (4 AVs)", "hard": "hard task (8 AVs)"},
    ),
    "roundtrip": Chapter(
        5, "Explainable DQN for a camera-driven swarm on the round trip",
        ("lambda", "rewards", "occlusion"), ("quick", "full", "long", "long32", "thesis"),
        "swarmdrl.experiments.chapter5", "chapter5",
        {"lambda": "the deconvnet loss weight", "rewards": "reward settings A, B, C",
         "occlusion": "occlusion test"},
    ),
}  # fmt: skip
# the presets every chapter has (``reproduce all``), and those any chapter has (the CLI)
ALL_PRESETS = tuple(p for p in CHAPTERS["walljump"].presets
                    if all(p in c.presets for c in CHAPTERS.values()))  # fmt: skip
ANY_PRESETS = tuple(dict.fromkeys(p for c in CHAPTERS.values() for p in c.presets))


def check_choice(name: str, value: str, allowed: Sequence[str]) -> None:
    if value not in allowed:
        raise ConfigError(f"{name}: got {value!r}, allowed: {', '.join(allowed)}")


def reproduce(key: str, part: str | None, request: Request) -> Outcome:
    """Run one part (default: the first) of chapter ``key`` as ``request`` says."""
    check_choice("experiment", key, list(CHAPTERS))
    chapter = CHAPTERS[key]
    part = part or chapter.parts[0]
    check_choice(f"part of {key}", part, chapter.parts)
    check_choice(f"preset for {key}", request.preset, chapter.presets)
    module = importlib.import_module(chapter.module)
    t0 = time.perf_counter()
    outcome: Outcome = module.reproduce(part, replace(request, out=Path(request.out)))
    return replace(outcome, wall_s=time.perf_counter() - t0)


def reproduce_all(request: Request) -> Path:
    """Every part of every chapter, each in ``OUT/<its folder>``, then ``OUT/thesis.md``
    and ``OUT/thesis.html``; returns the Markdown's path."""
    check_choice("preset for all", request.preset, ALL_PRESETS)
    out = Path(request.out)
    t0 = time.perf_counter()
    outcomes: dict[tuple[str, str], Outcome] = {}
    for key, chapter in CHAPTERS.items():
        for part in chapter.parts:
            if request.progress:
                print(f"\n== chapter {chapter.number}, {chapter.part_titles[part]} ==", flush=True)
            sub = replace(request, out=out / chapter.folder_for(part))
            outcomes[key, part] = reproduce(key, part, sub)
    md = thesis_markdown(outcomes, request, time.perf_counter() - t0)
    write_text(out / "thesis.md", md)
    write_text(out / "thesis.html", to_html(md, out))
    return out / "thesis.md"


def machine() -> str:
    """One line: CPU, cores, memory, Python and torch."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
        memory = f", {mem:.0f} GiB"
    except (OSError, ValueError):
        memory = ""
    cores, usable = os.cpu_count(), usable_cores()
    mine = "" if usable == cores else f" ({usable} usable by this process)"
    return (f"{cpu}, {cores} cores{mine}{memory}; Python {platform.python_version()}, "
            f"torch {torch.__version__}")  # fmt: skip


def verdict_counts(rows: Sequence[Row]) -> str:
    """``Verdicts: M of C comparable thesis numbers and claims match ours ...; K of N are
    not comparable ...``: the headline of a report, counting comparable rows only."""
    comparable = [r for r in rows if r.comparable]
    matches = sum(r.verdict.startswith("matches") for r in comparable)
    return (f"Verdicts: {matches} of {len(comparable)} comparable thesis numbers and claims "
            "match ours (a number matches within the tolerance its row states, a fraction of "
            f"the thesis' value); {len(rows) - len(comparable)} of {len(rows)} are not "
            "comparable (ours at a cap, nothing learned, or no result).")  # fmt: skip


def _percent(share: float) -> str:
    """``0.004`` -> ``0.4%``, ``0.05`` -> ``5%``, ``1.0`` -> ``100%``."""
    pct = 100 * share
    return f"{pct:.1f}%" if pct < 1 else f"{pct:.0f}%"


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min"


def thesis_markdown(outcomes: dict[tuple[str, str], Outcome], request: Request,
                    wall_s: float) -> str:  # fmt: skip
    """The whole-thesis report: a header (preset, seeds, machine, wall time), a verdict
    count, then per chapter part its budget, the thesis-beside-ours table and figures."""
    out = Path(request.out)
    rows = [r for o in outcomes.values() for r in o.rows]
    shares = [f"chapter {CHAPTERS[k].number} {p}: {_percent(o.thesis_share)}"
              for (k, p), o in outcomes.items() if o.thesis_share is not None]  # fmt: skip
    seeds = request.seeds or "each preset's"
    executor = type(request.executor or ProcessExecutor(1)).__name__
    lines = [
        f"# The thesis reproduced ({request.preset} preset)", "",
        f"- Seeds per method: {seeds}; executor: "
        f"{executor.removesuffix('Executor').lower()}, {plural(request.workers, 'worker')}.",
        f"- Machine: {machine()}.",
        f"- Wall time: {_minutes(wall_s)} in all"
        + ("" if not request.report_only else " (reporting only: the runs were trained before)")
        + ".",
        *([f"- Budget per trial, as a share of the thesis': {'; '.join(shares)}."]
          if shares else []),
        f"- {verdict_counts(rows)}"
        + (" The quick budgets check the pipeline; its verdicts say nothing about the "
           "thesis." if request.preset == "quick" else ""),
        "",
    ]  # fmt: skip
    for (key, part), o in outcomes.items():
        chapter = CHAPTERS[key]
        rel = o.markdown.relative_to(out) if o.markdown.is_relative_to(out) else o.markdown
        lines += [f"## Chapter {chapter.number}: {chapter.title} ({chapter.part_titles[part]})",
                  "", f"{o.budget}. Wall time {_minutes(o.wall_s)}. Details: [{rel}]({rel}).",
                  "", "| thesis | quantity | thesis value | ours | verdict |",
                  "|---|---|---|---|---|"]  # fmt: skip
        lines += [f"| {r.table} | {r.quantity} | {r.thesis} | {r.ours} | {r.verdict} |"
                  for r in o.rows]  # fmt: skip
        lines.append("")
        for fig in o.figures:
            if fig.exists():
                rel_fig = fig.relative_to(out) if fig.is_relative_to(out) else fig
                lines += [f"![{fig.stem}]({rel_fig})", ""]
    return "\n".join(lines)


_IMG = re.compile(r'<img alt="([^"]*)" src="([^"]+\.png)" />')
_MD_LINK = re.compile(r'<a href="([^"#:]+\.md)">([^<]*)</a>')


def _embed_images(html: str, folder: Path) -> str:
    """PNG ``<img>`` sources relative to ``folder`` -> data URIs."""

    def embed(m: re.Match[str]) -> str:
        path = folder / m.group(2)
        if not path.is_file():
            return m.group(0)
        data = base64.b64encode(path.read_bytes()).decode()
        return f'<img alt="{m.group(1)}" src="data:image/png;base64,{data}" />'

    return _IMG.sub(embed, html)


def to_html(markdown_text: str, folder: Path) -> str:
    """A self-contained page: the Markdown rendered, its PNG figures (paths relative to
    ``folder``) embedded as data URIs, and each linked Markdown file (a chapter's
    details) appended as a collapsible section the link jumps to, so the page works when
    moved or opened on its own."""
    import markdown

    def render(text: str) -> str:
        return markdown.markdown(text, extensions=["tables"])

    sections: dict[str, str] = {}  # linked file -> its section's id

    def to_section(m: re.Match[str]) -> str:
        if not (folder / m.group(1)).is_file():
            return m.group(0)
        anchor = sections.setdefault(m.group(1), f"details-{len(sections) + 1}")
        return f'<a href="#{anchor}">{m.group(2)}</a>'

    body = _embed_images(_MD_LINK.sub(to_section, render(markdown_text)), folder)
    for rel, anchor in sections.items():
        path = folder / rel
        inner = _embed_images(render(path.read_text()), path.parent)
        body += f'\n<details id="{anchor}"><summary>{rel}</summary>\n{inner}\n</details>'
    style = ("body{font-family:sans-serif;max-width:70em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.2em .5em}"
             "img{max-width:100%}summary{cursor:pointer;font-weight:bold;margin:1em 0}")  # fmt: skip
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>swarmdrl: the "
            f"thesis reproduced</title><style>{style}</style></head><body>\n{body}\n"
            "</body></html>\n")  # fmt: skip


def describe_budget(cfg: ExperimentConfig, seeds: int, extra: str = "") -> str:
    """``"480,000 agent-steps per trial, 8 environments, 1 seed per method"``."""
    text = (f"{cfg.run.total_agent_steps:,} agent-steps per trial, "
            f"{plural(cfg.env.num_envs, 'environment')}, {plural(seeds, 'seed')} per method")  # fmt: skip
    return text + (f", {extra}" if extra else "")
