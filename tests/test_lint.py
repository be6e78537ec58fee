"""The tree passes ruff with the project's configuration (pyproject.toml [tool.ruff]); mypy
runs in CI as `python3 tasks.py lint` (a minute from a cold cache, too long for a test)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise", "."], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_suppression_says_why():
    """A `# noqa: CODE` or `# type: ignore[code]` is followed by its reason ("# why" or " - why")."""
    import re

    bare = []
    for path in sorted([*ROOT.glob("cpreplicate/**/*.py"), *ROOT.glob("tests/**/*.py"), *ROOT.glob("benchmarks/*.py")]):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            # the suppression, its codes, then a reason after "#" or " - "
            m = re.search(r"#\s*(?:noqa(?::\s*[A-Z]+\d+(?:\s*,\s*[A-Z]+\d+)*)?|type:\s*ignore(?:\[[\w\-, ]+\])?)(.*)$", line)
            if m and not m.group(1).strip(" #-"):
                bare.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:90]}")
    assert not bare, "\n".join(bare)
