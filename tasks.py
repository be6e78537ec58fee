#!/usr/bin/env python3
"""One-command entry points that set themselves up from a fresh clone.

    python3 tasks.py repro    # create .venv if needed, install, run the whole pipeline (dvc repro)
    python3 tasks.py test     # create .venv if needed, install, run the test suite (a worker per core)
    python3 tasks.py test --fast  # the fast tier (tests not marked slow; about a minute)
    python3 tasks.py bench    # the throughput benchmarks (not part of `test`)
    python3 tasks.py verify   # does this machine reproduce the committed arithmetic? (~30 s)
    python3 tasks.py lint     # ruff and mypy, with pyproject.toml's configuration (CI runs it)
    python3 tasks.py fuzz     # tests/test_fuzz.py with many more examples (the suite runs a few)

Needs only Python >= 3.11 and git. Extra arguments go to the underlying tool
(`python3 tasks.py test -k physics`, `python3 tasks.py repro --force`).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".cpreplicate-installed"


def _run(cmd: list[str], **kw) -> int:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.call(cmd, cwd=ROOT, **kw)


def ensure_env() -> None:
    """Create .venv and install the package with its test and cluster extras (the tests
    exercise the Ray executor), once per pyproject.toml."""
    if sys.version_info < (3, 11):
        sys.exit(f"Python >= 3.11 is required, this is {sys.version.split()[0]}")
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == want:
        return
    if not (BIN / "python").exists():
        venv.create(VENV, with_pip=True)
    # torch is pinned to 2.13.0 in pyproject.toml: that CPU build is what pip finds on the
    # project's machines; an unpinned request could pull a multi-GB CUDA build.
    rc = _run([str(BIN / "python"), "-m", "pip", "install", "--quiet", "-e", ".[test,cluster]"])
    if rc:
        sys.exit(rc)
    STAMP.write_text(want)


def _env() -> dict[str, str]:
    return {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("test", "repro", "bench", "verify", "fuzz", "lint"):
        print(__doc__)
        return 2
    task, rest = argv[0], argv[1:]
    ensure_env()
    if task == "test":
        if "--fast" in rest:  # the fast tier: the tests not marked slow (the full suite is what CI runs)
            rest = ["-m", "not slow", *[a for a in rest if a != "--fast"]]
        if not any(a == "-n" or a.startswith(("-n", "--numprocesses")) for a in rest):
            # pytest-xdist, a worker per core: no test shares state with another; the Ray
            # cluster tests keep to one worker (conftest), which starts the cluster once
            rest = ["-n", "auto", "--dist", "loadgroup", *rest]
        return _run([str(BIN / "python"), "-m", "pytest", *rest], env=_env())
    if task == "lint":  # mypy from a cold cache takes about a minute: not a test, so the suite stays short
        rc = _run([str(BIN / "python"), "-m", "ruff", "check", ".", *rest], env=_env())
        return rc or _run([str(BIN / "python"), "-m", "mypy", "cpreplicate"], env=_env())
    if task == "verify":
        return _run([str(BIN / "cpreplicate"), "verify", *rest], env=_env())
    if task == "fuzz":  # the "fuzz" profile of tests/test_fuzz.py: 300 examples per target, not 8
        env = {**_env(), "HYPOTHESIS_PROFILE": os.environ.get("HYPOTHESIS_PROFILE", "fuzz")}
        return _run([str(BIN / "python"), "-m", "pytest", "tests/test_fuzz.py", *rest], env=env)
    if task == "bench":
        return _run([str(BIN / "python"), "-m", "pytest", "benchmarks", *rest], env=_env())
    return _run([str(BIN / "dvc"), "repro", *rest], env=_env())


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
