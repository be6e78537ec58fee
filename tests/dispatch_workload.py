"""The forced-dispatch test's workload, run in a subprocess per environment variant:
`python tests/dispatch_workload.py OUT_DIR [BACKEND]` trains and evaluates small runs into
OUT_DIR and prints their fingerprints (verify.fingerprint_run) as one JSON object.

Runs: gamma 1.0 and 0.9 in float32 and float64 (seeds 0-2, 300 episodes, stop none, so
every rule's snapshot is written), one `stop: all` run, one with dropout, and the sensitivity stage's path
(`train_many`: two cells trained together, Adam with standardised returns beside SGD on raw
returns); each evaluated with 20 trials in both modes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cpreplicate.dataio.config import TrainParams
from cpreplicate.stages.evaluate import evaluate_run
from cpreplicate.engine.reinforce import Run, train, train_many
from cpreplicate.verify import fingerprint_run


def main(out: Path, backend: str) -> dict:
    base = TrainParams(max_episodes=300, stop="none", workers=1, backend=backend)
    runs = {f"g{g}-{dt}": (g, [0, 1, 2], base.model_copy(update={"dtype": dt}))
            for g in (1.0, 0.9) for dt in ("float32", "float64")}
    runs["stop-all"] = (1.0, [4], base.model_copy(update={"stop": "all", "max_episodes": 400}))
    runs["dropout"] = (1.0, [0, 1], base.model_copy(update={"dropout": 0.2, "max_episodes": 200}))
    for name, (gamma, seeds, params) in runs.items():
        train(gamma, seeds, params, out / name)
    sgd = base.model_copy(update={"optimizer": "sgd", "lr": 1e-4, "normalize_returns": False})
    cells = [Run(1.0, [0, 1], base, out / "cell-default"), Run(1.0, [0, 1], sgd, out / "cell-sgd")]
    train_many(cells, out / ".cells.ckpt")
    result = {}
    for name in [*runs, "cell-default", "cell-sgd"]:
        evaluate_run(out / name, None, trials=20, mode="both", seed=0, out=out / f"{name}.eval.json")
        result[name] = fingerprint_run(out / name, out / f"{name}.eval.json")
    return result


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "compiled")))
