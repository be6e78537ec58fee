"""Reading data/leader/ back: one configuration's directory, validated across its files.

Kept apart from cpreplicate.stages.leader (which trains) so that a reader (the figures, the
report) depends on the formats alone, not on stable-baselines3 or the training code.
Layout and formats: docs/formats.md, `data/leader/`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import get_args

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.errors import BadInput

REFERENCE = "reference"
DIRS: tuple[formats.LeaderConfigName, ...] = get_args(formats.LeaderConfigName)  # LEADER_CONFIGS, then REFERENCE


@dataclass(frozen=True)
class LeaderRun:
    """One configuration's directory, validated across its files."""

    summary: formats.LeaderSummary
    curves: dict[int, np.ndarray]  # seed -> steps per episode
    wall: dict[int, np.ndarray]  # seed -> elapsed ms at the end of each episode
    timing: formats.LeaderTiming | None
    evaluation: formats.EvalRun | None


def read_config_dir(d: Path) -> LeaderRun:
    d = Path(d)
    summary = formats.load(formats.LeaderSummary, d / formats.SUMMARY_NAME)
    if summary.config != d.name:
        raise BadInput(f"{d / formats.SUMMARY_NAME}: config {summary.config!r} in the directory {d.name!r}")
    episodes = {int(k): v.episodes for k, v in summary.seeds.items()}
    curves = formats.read_curves(d / formats.CURVES_NAME, episodes)
    for k, v in summary.seeds.items():
        if int(curves[int(k)].sum()) != v.env_steps:
            raise BadInput(f"{d / formats.CURVES_NAME}: seed {k}'s steps do not sum to summary.json's env_steps {v.env_steps}")
    wall = formats.read_wall(d / formats.WALL_NAME, episodes)
    timing = formats.load(formats.LeaderTiming, d / formats.TIMING_NAME) if (d / formats.TIMING_NAME).is_file() else None
    if timing is not None and set(timing.per_seed) != set(summary.seeds):
        raise BadInput(f"{d / formats.TIMING_NAME}: its seeds are not summary.json's")
    evaluation = formats.load(formats.EvalRun, d / formats.EVAL_NAME) if (d / formats.EVAL_NAME).is_file() else None
    if evaluation is not None:
        for m, r in evaluation.modes.items():
            if {k: v.stopped for k, v in r.per_seed.items()} != {k: v.stopped for k, v in summary.seeds.items()}:
                raise BadInput(f"{d / formats.EVAL_NAME}: modes.{m} does not evaluate summary.json's seeds")
    return LeaderRun(summary, curves, wall, timing, evaluation)


def read_leader(data_dir: Path) -> dict[str, LeaderRun]:
    """config -> its run, for every directory under data_dir/leader ({} if none)."""
    root = Path(data_dir) / "leader"
    if not root.is_dir():
        return {}
    out: dict[str, LeaderRun] = {}
    for p in sorted(root.iterdir()):
        if p.name.startswith("."):
            continue
        if p.name not in DIRS or not p.is_dir():
            raise BadInput(f"{p}: not a leader configuration's directory ({', '.join(DIRS)})")
        out[p.name] = read_config_dir(p)
    return out


def expected_configs(params) -> list[str]:
    """The leader stage's directories params call for: leader.configs, and the reference loop
    when leader.reference_seeds > 0 (params: a config.Params)."""
    return [*params.leader.configs, *([REFERENCE] if params.leader.reference_seeds else [])]
