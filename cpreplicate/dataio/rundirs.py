"""One training run's directory (data/train/gamma-<G>/): its summary.json, its seed-N/
directories checked against it, its curves against its summary, and the digest an
evaluation names it by. The evaluate and sensitivity stages read a run through these;
cpreplicate.dataio.rundata reads the whole data tree.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Mapping

import numpy as np

from cpreplicate.dataio import formats
from cpreplicate.dataio.config import gamma_dirname, STOP_RULES
from cpreplicate.errors import BadInput


def read_summary(train_dir: Path) -> formats.TrainSummary:
    """<train_dir>/summary.json, validated; BadInput if it is missing."""
    path = Path(train_dir) / formats.SUMMARY_NAME
    if not path.is_file():
        raise BadInput(f"{path}: not found; a training run's directory holds its summary.json "
                       f"(which lists its seeds)")
    return formats.load(formats.TrainSummary, path)


def check_seed_dirs(train_dir: Path, summary: formats.TrainSummary, *, require_policies: bool) -> dict[int, Path]:
    """The seed-N/ directories of a training run must be exactly summary.json's seeds (an
    older, larger run's leftovers would otherwise be read as part of this one). With
    `require_policies`, every listed seed needs its seed-N/policy.pt. Returns seed -> policy path."""
    train_dir = Path(train_dir)
    expected = {f"seed-{s}": s for s in summary.seed_ids()}
    listed = ", ".join(map(str, summary.seed_ids()))
    for p in sorted(train_dir.glob("seed-*")):
        if p.name not in expected:
            raise BadInput(f"{p}: not a seed of {train_dir / formats.SUMMARY_NAME} (its seeds: {listed}); "
                           "a leftover of another run? remove it or train again")
    policies = {}
    for name, s in expected.items():
        policy = train_dir / name / formats.POLICY_NAME
        if require_policies and not policy.is_file():
            raise BadInput(f"{policy}: not found, but {train_dir / formats.SUMMARY_NAME} lists seed {s}")
        policies[s] = policy
    return policies


def run_digest(train_dir: Path, summary: formats.TrainSummary) -> str:
    """SHA-256 (hex) of what a training run's evaluation depends on: its summary.json and
    every seed's policy files (policy.pt and the stop rules' snapshots), each named and
    length-prefixed so no two runs share a digest. Recorded in the evaluation (EvalRun
    train_run) and compared by the report: a retrained run is never paired with an
    evaluation of the old one. timing.json is left out: wall time is not a result."""
    train_dir = Path(train_dir)
    h = hashlib.sha256()
    names = [formats.SUMMARY_NAME] + [f"seed-{s}/{name}" for s in summary.seed_ids()
                                for name in (formats.POLICY_NAME, *map(formats.snapshot_name, STOP_RULES))]
    for name in names:
        path = train_dir / name
        if name != formats.SUMMARY_NAME and not path.is_file():
            continue  # a snapshot of a rule that never fired
        try:
            with open(path, "rb") as fh:
                data = fh.read(MAX_DIGEST_BYTES + 1)
        except OSError as exc:
            raise BadInput(f"{path}: cannot read ({exc.strerror})") from exc
        if len(data) > MAX_DIGEST_BYTES:
            raise BadInput(f"{path}: larger than {MAX_DIGEST_BYTES} bytes; not a training run's file")
        h.update(f"{name}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


MAX_DIGEST_BYTES = 1 << 28  # summary.json of 10,000 seeds is about 3 MB, a policy 8 KB


derived_from_curve = formats.derived_from_curve  # what TrainSeed holds that follows from a curve


def check_curves(path: Path, summary: formats.TrainSummary, curves: Mapping[int, np.ndarray]) -> None:
    """Each seed's summary.json numbers must be what its curve gives (derived_from_curve)."""
    for k, v in summary.seeds.items():
        want = derived_from_curve(curves[int(k)])
        for name, value in want.items():
            got = getattr(v, name)
            if got != value:
                if name == "env_steps":
                    raise BadInput(f"{path}: seed {k}'s steps sum to {value}, summary.json env_steps is {got}")
                raise BadInput(f"{path}: seed {k}: summary.json {name} is {got}, its curve gives {value}; "
                               "the files are not of one run")


def _check_gamma_matches(where: Path, stated: float, expected: float) -> None:
    if stated != expected:
        raise BadInput(f"{where}: gamma {stated!r} does not match its name ({gamma_dirname(expected)})")
