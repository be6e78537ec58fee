"""Time the paper-style reference loop (cpreplicate/engine/reference.py) on this machine.

Writes paper/reference_timing.json, which the report stage reads to normalise the
paper's wall time (8.86 minutes for its gamma = 1 run): the paper's time per episode against
this loop's time per step times our runs' steps per episode. Timing is not deterministic,
so it is measured here, once, and committed; the report only reads it and stays
byte-identical run to run. Rerun on a new machine:

    PYTHONPATH=. .venv/bin/python benchmarks/reference_timing.py

A small fixed sample: SEEDS learners of EPISODES episodes each at gamma = 1 (early
training, short and long episodes mixed), one thread, timed with perf_counter.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

SEEDS = (0, 1, 2)
EPISODES = 300
OUT = Path(__file__).resolve().parents[1] / "paper" / "reference_timing.json"


def main() -> None:
    import torch

    torch.set_num_threads(1)
    from cpreplicate.engine.reference import reference_train

    reference_train(5, seed=99)  # warm-up: imports, allocator, gymnasium registration
    seconds, steps, episodes = 0.0, 0, 0
    for s in SEEDS:
        t0 = time.perf_counter()
        curve = reference_train(EPISODES, gamma=1.0, seed=s)
        seconds += time.perf_counter() - t0
        steps += sum(curve)
        episodes += len(curve)
    out = {
        "seconds_per_step": seconds / steps,
        "seconds": round(seconds, 3),
        "steps": steps,
        "episodes": episodes,
        "sample": f"seeds {list(SEEDS)}, {EPISODES} episodes each, gamma 1.0, 1 torch thread",
        "machine": f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs",
        "python": platform.python_version(),
        "torch": torch.__version__,
        "command": "PYTHONPATH=. python benchmarks/reference_timing.py",
    }
    OUT.write_text(json.dumps(out, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"{steps} steps in {seconds:.2f} s: {out['seconds_per_step'] * 1e3:.4f} ms per step; wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
