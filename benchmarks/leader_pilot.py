"""Pilot for the leader stage's step budgets: how many environment steps each DQN
configuration needs to meet Gym's rule (a 100-episode mean of 195 on CartPole-v0).

The stage's runs stop when the rule fires, so a budget only censors the runs that have
not met it. Every DQN run of the stage was censored at 50,000 steps (zoo's budget for
CartPole-v1, whose episodes last up to 500 steps), so that budget said nothing about
when they would meet the rule. This pilot runs each configuration on seeds disjoint
from the stage's (PILOT_SEEDS; the stage takes the first leader.n_seeds of train.seeds)
with a large budget, and records the step at which each met the rule, or that it did
not within CEILING. params.yaml's leader budgets are chosen from its output,
benchmarks/leader_pilot.json, as stated there. Steps to the rule do not depend on the
machine's load; run it at low priority beside other work:

    nice -n 19 .venv/bin/python benchmarks/leader_pilot.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "leader_pilot.json"
PILOT_SEEDS = (100, 101)  # disjoint from train.seeds (0-19, 0-39 at gamma = 1)
CEILING = 200_000  # environment steps: four times the old budget
CONFIGS = ("zoo", "leaderboard")  # PPO met the rule within 36,000 steps in every stage run


def main() -> None:
    from cpreplicate.stages import leader
    from cpreplicate.dataio.config import load_params

    params = load_params(ROOT / "params.yaml")
    jobs = []
    for config in CONFIGS:
        hyper = getattr(params.leader, config).model_dump()
        hyper["total_timesteps"] = CEILING
        jobs += [leader.Job(config, s, hyper, 0, params.evaluate.seed, params.leader.arithmetic) for s in PILOT_SEEDS]

    def progress(r, done, total):
        print(f"{done}/{total} {r.config} seed {r.seed}: {r.stopped} after {sum(r.steps)} steps, "
              f"{len(r.steps)} episodes, {r.train_seconds:.0f} s", flush=True)

    results = leader.run_jobs(jobs, params.leader.workers, progress)
    out = {"ceiling": CEILING, "seeds": list(PILOT_SEEDS), "runs": {}}
    for r in results:
        out["runs"].setdefault(r.config, {})[str(r.seed)] = {
            "stopped": r.stopped, "env_steps": sum(r.steps), "episodes": len(r.steps),
            "train_seconds": round(r.train_seconds, 1)}
    OUT.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    sys.exit(main())
