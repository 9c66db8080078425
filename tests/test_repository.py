"""The repository as a reader's clone sees it."""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT = (".md", ".toml", ".json", ".csv", ".txt", ".html", ".yml", ".yaml")
# an absolute path: a slash starting a line, a quoted string, an assignment, a CSV field
# or a word, then at least two path components (URLs' "//host/..." do not match)
ABSOLUTE = re.compile(r"""(?:^|["'=(, ])(/[A-Za-z][\w.+-]*/[\w.+-]+)""", re.M)


def committed_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [ROOT / f for f in out.splitlines()]


def test_no_committed_text_file_holds_an_absolute_path_of_the_machine_that_wrote_it():
    """Results, configs and READMEs; the docs' example commands (a cluster's shared
    folder, a temporary worktree) name paths on purpose."""
    found = {}
    for path in committed_files():
        if path.suffix in TEXT and path.is_file() and path.parts[len(ROOT.parts)] != "docs":
            hits = ABSOLUTE.findall(path.read_text(errors="replace"))
            if hits:
                found[str(path.relative_to(ROOT))] = hits[:3]
    assert not found, f"{len(found)} files, e.g. {dict(list(found.items())[:5])}"
