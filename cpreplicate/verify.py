"""`cpreplicate verify`: does this machine reproduce the committed arithmetic?

It trains a fixed small slice with the default (compiled) backend, evaluates it, and
compares the SHA-256 of each output with the fingerprints committed beside this module
(`fingerprints.json`, package data). Every committed result comes from the same
arithmetic, so a match says that `dvc repro` here rewrites the committed files byte for
byte; a mismatch names the output that differs and what follows for `dvc repro`.

The slice: gamma = 1, seeds 0-3, 300 episodes, stop none (so the stop rules' snapshots
are written too), then a 20-trial evaluation in both modes. summary.json is fingerprinted
without its `versions` (a newer Python or numpy changes that record, not a result), and
the evaluation without `train_run` (its digest of the run, summary.json included).
"""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path

from cpreplicate.dataio import formats

FINGERPRINTS = formats.FINGERPRINTS
GAMMA, SEEDS, EPISODES, TRIALS = 1.0, [0, 1, 2, 3], 300, 20

# What a differing output means for `dvc repro` on this machine, by output
MEANING = {
    "curves.csv": "training follows other trajectories here: `dvc repro` would rewrite every training output, "
                  "evaluation, figure and the report, and verdicts may move",
    "summary.json": "the training summaries differ: `dvc repro` would rewrite the training outputs and what follows",
    "policies": "the trained parameters differ in some bits: `dvc repro` would rewrite the policies and may move "
                "evaluations",
    "eval.json": "evaluation plays the policies differently here: `dvc repro` would rewrite the evaluations, "
                 "figures and the report",
}


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def fingerprint_run(train_dir: Path, eval_path: Path | None = None) -> dict[str, str]:
    """SHA-256 per output of a training run (and its evaluation): curves.csv, summary.json
    less its versions, every policy file (one digest over their sorted paths and bytes),
    the evaluation less its digest of the run (which covers summary.json's versions)."""
    train_dir = Path(train_dir)
    summary = json.loads((train_dir / formats.SUMMARY_NAME).read_text())
    summary.pop("versions", None)
    policies = hashlib.sha256()
    for path in sorted(train_dir.glob("seed-*/*.pt")):
        policies.update(str(path.relative_to(train_dir)).encode() + b"\0" + path.read_bytes())
    out = {
        "curves.csv": sha256((train_dir / formats.CURVES_NAME).read_bytes()),
        "summary.json": sha256(json.dumps(summary, sort_keys=True).encode()),
        "policies": policies.hexdigest(),
    }
    if eval_path is not None:
        evaluation = json.loads(Path(eval_path).read_text())
        evaluation.pop("train_run", None)  # a digest of summary.json, versions included
        out["eval.json"] = sha256(json.dumps(evaluation, sort_keys=True).encode())
    return out


def run_slice(work: Path) -> dict[str, str]:
    """Train and evaluate the slice into `work`; its fingerprints."""
    from cpreplicate.dataio.config import TrainParams
    from cpreplicate.stages.evaluate import evaluate_run
    from cpreplicate.engine.reinforce import train

    params = TrainParams(max_episodes=EPISODES, stop="none", workers=1)
    train(GAMMA, SEEDS, params, work / "train")
    evaluate_run(work / "train", GAMMA, trials=TRIALS, mode="both", seed=0, out=work / "eval.json")
    return fingerprint_run(work / "train", work / "eval.json")


def verify(update: bool = False) -> tuple[bool, list[str]]:
    """(ok, lines to print). `update` rewrites the committed fingerprints with this
    machine's (for a change that moves the arithmetic on purpose)."""
    with tempfile.TemporaryDirectory(prefix="cpreplicate-verify-") as tmp:
        got = run_slice(Path(tmp))
    if update:
        FINGERPRINTS.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
        return True, [f"wrote {FINGERPRINTS} ({len(got)} fingerprints)"]
    want = json.loads(FINGERPRINTS.read_text())
    differ = [k for k in want if got.get(k) != want[k]]
    what = f"gamma {GAMMA:g}, seeds {SEEDS[0]}-{SEEDS[-1]}, {EPISODES} episodes, a {TRIALS}-trial evaluation"
    if not differ:
        return True, [f"verify: this machine reproduces the committed arithmetic ({what}: "
                      f"{', '.join(want)} all match)"]
    lines = [f"verify: this machine does NOT reproduce the committed arithmetic ({what})"]
    lines += [f"  {k} differs: {MEANING[k]}" for k in differ]
    return False, lines
