"""Evaluation speed: the compiled `evaluate_batch` against the gymnasium reference.

Run: `python -m pytest benchmarks/test_evaluate_speed.py`. A 20-policy, 100-trial
evaluation (one gamma's run, per mode) of the real trained policies in tests/data/policies/
(the six repeated), against the reference's 100 trials of one of them (a gamma-1.0 policy,
mostly 200-step episodes: the slow case). Not part of the training-throughput table
(benchmarks/results.md): these rows go to pytest-benchmark's own output only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.engine.policy import MODES, load_policy
from cpreplicate.engine.trials import evaluate_batch, evaluate_policy

POLICIES = sorted((Path(__file__).parents[1] / "tests" / "data" / "policies").glob("*.pt"))
N, TRIALS = 20, 100


def _batch() -> tuple[dict[str, np.ndarray], list[int]]:
    params = [load_policy(POLICIES[n % len(POLICIES)]) for n in range(N)]
    return {k: np.concatenate([p[k] for p in params]) for k in PARAM_SHAPES}, list(range(N))


@pytest.mark.parametrize("mode", MODES)
def test_compiled_20_policies(benchmark, mode):
    params, seeds = _batch()
    returns = benchmark.pedantic(evaluate_batch, args=(params, seeds, TRIALS, mode, 0), rounds=3, iterations=1,
                                 warmup_rounds=1)  # the warm-up loads (or compiles) the kernel
    benchmark.extra_info.update(policies=N, trials=TRIALS, env_steps=int(returns.sum()))


@pytest.mark.parametrize("mode", MODES)
def test_reference_one_policy(benchmark, mode):
    params, _ = _batch()
    one = {k: v[5:6] for k, v in params.items()}  # gamma-1.0-seed-35
    returns = benchmark.pedantic(evaluate_policy, args=(one, TRIALS, mode, 0, 5), rounds=1, iterations=1)
    benchmark.extra_info.update(policies=1, trials=TRIALS, env_steps=int(sum(returns)))
