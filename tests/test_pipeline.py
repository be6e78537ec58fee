"""End to end: the DVC pipeline in a scratch git repo with tiny params.

Checks what a user of `dvc repro` relies on: every stage runs, a second repro runs
nothing, a params change reruns exactly the stages downstream of it, `dvc exp run -S`
works, and `dvc metrics show` lists the metrics.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

TINY = {
    "baseline": {"controllers": ["paper", "pole-and-cart", "lqr"], "trials": 3, "seed": 0},
    "train": {
        "gammas": [1.0, 0.5], "seeds": [0, 1], "gamma1_seeds": 2, "optimizer": "adam", "lr": 0.01, "normalize_returns": True,
        "discount_weights": False, "dropout": 0.0, "max_episodes": 30, "stop": "gym", "threads": 1, "checkpoint_every": 10,
        "backend": "compiled", "dtype": "float32",
    },
    "evaluate": {"trials": 3, "mode": "both", "seed": 0},
    "figures": {"window": 10},
    "report": {"confidence": 0.95, "reference_timing": "paper/reference_timing.json", "published": "paper/published.yaml",
               "fresh_seeds": [2, 3], "fresh_gamma1_seeds": 2, "stability_resamples": 5},
    # the sensitivity study: two cells, two seeds, a few episodes
    "sensitivity": {
        "seeds": 2, "sweep_seeds": 2, "sweep": ["default"], "max_episodes": 20, "default": "default",
        "pilot": {"lrs": [0.0001], "seeds": [100], "episodes": 50},
        "cells": {"default": {"describe": "defaults"},
                  "sgd": {"describe": "sgd", "optimizer": "sgd", "lr": "pilot", "normalize_returns": False}},
    },
    # the leader stage: one seed, a few hundred steps per configuration, in this process;
    # the keys not given keep each configuration's defaults (config.LeaderParams)
    "leader": {
        "configs": ["leaderboard", "zoo", "ppo"], "n_seeds": 1, "workers": 1, "reference_seeds": 1,
        "reference_max_episodes": 5, "leaderboard": {"total_timesteps": 300}, "zoo": {"total_timesteps": 300},
        "ppo": {"total_timesteps": 300},
    },
}  # fmt: skip


def _sh(*args: str, cwd: Path) -> str:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    env.pop("CI", None)
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"{' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout + proc.stderr


def _ran(output: str) -> set[str]:
    return set(re.findall(r"Running stage '([^']+)'", output))


@pytest.fixture(scope="module")
def repo(tmp_path_factory) -> Path:
    repo = tmp_path_factory.mktemp("pipeline")
    shutil.copytree(ROOT / "cpreplicate", repo / "cpreplicate", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "paper", repo / "paper", ignore=shutil.ignore_patterns("figures", "report.md", "report.tex", "*.pdf", "*.aux", "*.log"))
    shutil.copy(ROOT / "dvc.yaml", repo / "dvc.yaml")
    (repo / "params.yaml").write_text(yaml.safe_dump(TINY, sort_keys=False))
    (repo / ".gitignore").write_text("data/train/.*.ckpt\n__pycache__/\n")
    _sh("git", "init", "-q", "-b", "main", cwd=repo)
    _sh("git", "config", "user.email", "ci@example.invalid", cwd=repo)
    _sh("git", "config", "user.name", "ci", cwd=repo)
    _sh("dvc", "init", "-q", cwd=repo)
    _sh("dvc", "config", "core.analytics", "false", cwd=repo)
    return repo


def test_pipeline_end_to_end(repo):
    stages = set(yaml.safe_load((repo / "dvc.yaml").read_text())["stages"])
    first = _sh("dvc", "repro", cwd=repo)
    ran = _ran(first)
    baselines = {f"baseline@{c}" for c in TINY["baseline"]["controllers"]}
    per_gamma = ("train", "evaluate", "train-fresh", "evaluate-fresh")
    expected = baselines | {f"{s}@{g}" for s in per_gamma for g in ("1.0", "0.5")} | (stages - {"baseline", *per_gamma})
    assert ran == expected
    for g in ("1.0", "0.5"):
        assert (repo / f"data/train/gamma-{g}/curves.csv").exists()
        assert (repo / f"data/eval/gamma-{g}.json").exists()

    # nothing changed -> nothing runs
    assert _ran(_sh("dvc", "repro", cwd=repo)) == set()

    metrics = _sh("dvc", "metrics", "show", cwd=repo)
    lines = metrics.splitlines()
    assert {"paper/metrics/gamma-1.0.json", "paper/metrics/gamma-0.5.json", "paper/metrics/tally.json"} <= {
        ln.split()[0] for ln in lines if ln.strip()}
    assert "solved" in lines[0] and "per_seed" not in metrics and max(map(len, lines)) <= 120

    _sh("git", "add", "-A", cwd=repo)
    _sh("git", "commit", "-qm", "tiny pipeline", cwd=repo)
    # the README's variant command: runs the experiment, leaves the committed results alone;
    # a train param reruns train, evaluate and everything after them, but not the baseline
    before = {p: p.read_bytes() for p in [repo / "params.yaml", *sorted((repo / "data").rglob("*.json"))]}
    rerun = _ran(_sh("dvc", "exp", "run", "--temp", "-S", "train.lr=0.005", cwd=repo))
    assert not rerun & baselines
    assert rerun == expected - baselines
    assert {p: p.read_bytes() for p in before} == before
