"""How long does a learner trained alone agree with the same learner trained in a batch?

    python benchmarks/agreement.py [--seed 3] [--batch 0-9] [--episodes 10000] [--gamma 1.0]
                                   [--dtype float32] [--backend compiled]

Trains --seed alone and inside --batch for --episodes episodes with stop rule `none` (so
every learner plays the full budget) and prints the first episode whose length differs,
and whether the final policies are byte-identical. About a minute for the defaults.
(policy.pt is float32: in float64 the curves are the sensitive comparison.)
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

from cpreplicate.cli import parse_seeds
from cpreplicate.dataio.config import TrainParams
from cpreplicate.engine.reinforce import train


def curve(out: Path, seed: int) -> list[int]:
    with open(out / "curves.csv") as fh:
        return [int(r["steps"]) for r in csv.DictReader(fh) if int(r["seed"]) == seed]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--batch", default="0-9")
    ap.add_argument("--episodes", type=int, default=10_000)
    ap.add_argument("--gamma", type=float, default=1.0)
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    ap.add_argument("--backend", choices=["compiled", "torch", "numpy"], default="compiled")
    args = ap.parse_args()
    params = TrainParams(max_episodes=args.episodes, stop="none", dtype=args.dtype, backend=args.backend)
    with tempfile.TemporaryDirectory() as tmp:
        solo, batch = Path(tmp) / "solo", Path(tmp) / "batch"
        train(args.gamma, [args.seed], params, solo)
        train(args.gamma, parse_seeds(args.batch), params, batch)
        a, b = curve(solo, args.seed), curve(batch, args.seed)
        diff = [i for i, (x, y) in enumerate(zip(a, b)) if x != y]
        same_policy = (solo / f"seed-{args.seed}/policy.pt").read_bytes() == (batch / f"seed-{args.seed}/policy.pt").read_bytes()
    print(json.dumps({
        "seed": args.seed, "batch": args.batch, "gamma": args.gamma, "dtype": args.dtype,
        "backend": args.backend, "episodes": len(a),
        "curves_identical": a == b, "first_differing_episode": diff[0] + 1 if diff else None,
        "policy_identical": same_policy,
    }))  # fmt: skip


if __name__ == "__main__":
    main()
