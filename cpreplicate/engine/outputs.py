"""A run's output directory: policy.pt per seed (and policy-<rule>.pt), curves.csv,
summary.json and timing.json, written whole into a staging directory.
"""

from __future__ import annotations

import csv
import itertools
import platform
import time
from pathlib import Path

import numpy as np

from cpreplicate.dataio import formats, torchfile
from cpreplicate.dataio.config import STOP_RULES, TrainParams
from cpreplicate.dataio.files import staged_dir, write_bytes_atomic
from cpreplicate.engine.batch import Finished
from cpreplicate.engine.rows import state_dict_of
from cpreplicate.engine.stops import ema_solved_at, first_perfect, gym_solved_at


def versions() -> dict[str, str]:
    from importlib.metadata import version

    out = {"python": platform.python_version()}
    for pkg in ("cpreplicate", "torch", "numpy", "gymnasium"):
        try:
            out[pkg] = version(pkg)
        except Exception:  # pragma: no cover - a source tree without metadata
            out[pkg] = "unknown"
    return out


def encode_policy(path: Path, row: np.ndarray) -> bytes:
    """policy.pt's bytes for `row` (torch.save's format, by cpreplicate.dataio.torchfile). They pass
    the checks load_policy reads them through (float32 tensors of exactly their storage's
    size, as torchfile writes every array; finite values); `path` names the file in errors."""
    sd = state_dict_of(row)
    if not all(bool(np.isfinite(v).all()) for v in sd.values()):
        raise ValueError(f"{path}: a policy to write holds non-finite parameters")  # a bug, never a result
    return torchfile.dumps(sd)


def policy_files(f: Finished) -> dict[str, bytes]:
    """A finished learner's policy files, by path inside the run's directory: policy.pt,
    and policy-<rule>.pt per fired rule with stop none or all. A sharded run's driver
    encodes them as each shard finishes, while the others still train (executors)."""
    rows = {formats.POLICY_NAME: f.row, **{formats.snapshot_name(rule): row for rule, row in sorted(f.snapshots.items())}}
    return {f"seed-{f.seed}/{name}": encode_policy(Path(f"seed-{f.seed}") / name, row) for name, row in rows.items()}


def write_curves(path: Path, finished: list[Finished]) -> None:
    """curves.csv streamed learner by learner (csv.writer, as write_csv_atomic writes it):
    up to MAX_SEEDS x max_episodes rows need not be one string in memory. The file is
    inside a staging directory, which is what makes it appear whole or not at all, and
    durable (files.sync_tree) before it appears."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["seed", "episode", "steps"])
        for f in finished:
            writer.writerows(zip(itertools.repeat(f.seed), range(1, len(f.steps) + 1), f.steps.tolist()))


def write_outputs(gamma: float, finished: list[Finished], params: TrainParams, out: Path) -> dict:
    """policy.pt per seed (policy-<rule>.pt per fired rule with stop none or all),
    curves.csv, summary.json — everything bit-reproducible. `out` is a staged directory
    (write_run), made durable as a whole: no fsync per file."""
    summary = {
        "gamma": gamma,
        "params": params.model_dump(exclude={"gammas", "seeds", *formats.EXECUTION_KEYS}),  # not executor, workers: never a result
        "versions": versions(),
        "threads": params.threads,
        "seeds": {str(f.seed): _seed_summary(f) for f in finished},
    }
    checked = formats.validate(formats.TrainSummary, summary, out / formats.SUMMARY_NAME)  # the schema readers hold it to
    for f in finished:
        for name, data in (f.files if f.files is not None else policy_files(f)).items():
            write_bytes_atomic(out / name, data, sync=False)
    write_curves(out / formats.CURVES_NAME, finished)
    formats.write(out / formats.SUMMARY_NAME, checked)
    return summary


def _seed_summary(f: Finished) -> dict:
    steps = f.steps.tolist()
    return {
        "episodes": len(steps),
        "solved_gym": gym_solved_at(steps),
        "solved_ema": ema_solved_at(steps),
        "first_perfect": first_perfect(steps),
        "env_steps": int(sum(steps)),
        "stopped": f.stopped,
        "stops": {r: f.fired.get(r) for r in STOP_RULES},
    }


def write_run(gamma: float, finished: list[Finished], params: TrainParams, out: Path, started: float) -> dict:
    """A run's whole output directory, written into a staging directory renamed into place."""
    with staged_dir(out) as staging:
        summary = write_outputs(gamma, finished, params, staging)
        timing = {"wall_seconds": time.perf_counter() - started, "threads": params.threads}
        formats.write(staging / formats.TIMING_NAME, formats.validate(formats.Timing, timing, out / formats.TIMING_NAME))
    return summary
