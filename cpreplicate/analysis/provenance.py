"""What the report says about where it came from: the errata file, the code state of the
git checkout (commit, dirty paths) and the provenance of the data (library versions, params,
the code that wrote each stage's outputs)."""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import re
import subprocess
from pathlib import Path
from typing import Sequence

from cpreplicate.dataio import formats
from cpreplicate.analysis.tables import leader_arithmetic
from cpreplicate.dataio.yamlfile import read_yaml_file
from cpreplicate.errors import BadInput
from cpreplicate.dataio.rundata import (
    RunData,
)


def load_errata(path: Path) -> list[dict] | None:
    if not path.is_file():
        return None
    raw = read_yaml_file(path, "errata files")  # as params.yaml and published.yaml are read
    if isinstance(raw, dict) and "errata" in raw:
        raw = raw["errata"]
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise BadInput(f"{path}: expected a list of entries with where, printed, corrected, why")
    out = []
    for i, e in enumerate(raw):
        if not isinstance(e, dict):
            raise BadInput(f"{path}: entry {i} is not a mapping")
        missing = [k for k in ("where", "printed", "corrected", "why") if k not in e]
        if missing:
            raise BadInput(f"{path}: entry {i} lacks {', '.join(missing)}")
        out.append({k: " ".join(str(e[k]).split()) for k in ("where", "printed", "corrected", "why")})
    return out


CODE_PATHS = ("cpreplicate", "params.yaml", "dvc.yaml")
"""What produces the results: a change here that is not committed means the report's
numbers may not come from the commit it names."""


def _git(args: Sequence[str], cwd: Path) -> str | None:
    """git's stdout, or None when git is missing, fails or this is not a checkout."""
    try:
        r = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout if r.returncode == 0 else None


def code_state(repo_dir: Path | str | None = None) -> dict:
    """The commit of the code that produced the results, and whether the working tree has
    uncommitted changes under CODE_PATHS, at report time.

    The commit is the last one that changed CODE_PATHS (not HEAD): committing the report
    and dvc.lock afterwards does not change it, so `dvc repro` on a clean checkout writes
    the committed report again byte for byte. Without git: "unknown"."""
    cwd = Path(repo_dir) if repo_dir is not None else Path.cwd()
    top = _git(["rev-parse", "--show-toplevel"], cwd)
    log = _git(["log", "-1", "--format=%H", "--", *CODE_PATHS], Path(top.strip())) if top else None
    status = _git(["status", "--porcelain", "--untracked-files=all", "--", *CODE_PATHS], Path(top.strip())) if top else None
    commit = log.strip() if log and re.fullmatch(r"[0-9a-f]{40}", log.strip()) else None
    paths = "cpreplicate/, params.yaml, dvc.yaml"
    if commit is None or status is None:
        return {"commit": "unknown", "dirty": None, "changed": [], "warning": "",
                "note": f"unknown: no git, or no commit changing {paths}"}
    changed = sorted({line[3:].strip() for line in status.splitlines() if line.strip()})
    if not changed:
        return {"commit": commit, "dirty": False, "changed": [], "warning": "",
                "note": f"the last commit changing {paths}; no uncommitted changes there"}
    shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5 else "")
    return {"commit": commit, "dirty": True, "changed": changed,
            "warning": f"dirty: results may not match commit {commit}",
            "note": f"the last commit changing {paths}; dirty: results may not match it, uncommitted changes: {shown}"}


_LIBS = ("cpreplicate", "torch", "numpy", "gymnasium", "matplotlib", "jinja2", "pyyaml", "pydantic")


def provenance(run: RunData, params_path: Path | None, repo_dir: Path | str | None = None) -> dict:
    data_versions: dict[str, set[str]] = {}
    threads: set[str] = set()
    backends: set[str] = set()
    for g in run.gammas():
        s = run.summary(g)
        if s is None:
            continue
        for k, v in s.versions.items():
            data_versions.setdefault(str(k), set()).add(str(v))
        threads.add(str(s.threads))
        backends.add(str(s.params.get("backend", "torch")))
    names = list(_LIBS) + sorted(set(data_versions) - set(_LIBS))
    versions = []
    for n in names:
        try:
            installed = importlib.metadata.version(n)
        except importlib.metadata.PackageNotFoundError:
            installed = "n/a"
        versions.append({"name": n, "data": ", ".join(sorted(data_versions.get(n, ()))) or "n/a",
                         "installed": installed})
    if params_path is not None and Path(params_path).is_file():
        sha = hashlib.sha256(Path(params_path).read_bytes()).hexdigest()
        params_file = str(params_path)
    else:
        sha = "absent (all defaults)"
        params_file = str(params_path) if params_path is not None else "not given"
    code = code_state(repo_dir)
    return {
        "commit": code["commit"],
        "code_note": code["note"],
        "dirty": code["warning"],
        "params_file": params_file,
        "params_sha256": sha,
        "versions": versions,
        "threads": ", ".join(sorted(threads)) or "unknown",
        "backend": ", ".join(sorted(backends)) or "unknown",
        "arithmetic": ("bit-identical on every CPU (docs/arithmetic.md)" if backends == {"compiled"}
                       else "reproducible only on the CPU that made it" if backends else "unknown"),
        "fingerprint": hashlib.sha256(formats.FINGERPRINTS.read_bytes()).hexdigest()[:16],
        "leader_arithmetic": leader_arithmetic(run),
        "machine": f"{platform.system()} {platform.release()} {platform.machine()}, {os.cpu_count()} CPUs",
        "python": platform.python_version(),
    }
