"""Training throughput: the batched engine against the straightforward per-step loop.

Run: `python -m pytest benchmarks` (not part of the default test run). Every run trains
from a fresh initialisation for the same number of episodes per learner at gamma = 1, so
all of them see the same early-learning mix of short and long episodes. The ratio table
is printed at the end, measured side by side in the same process.
"""

from __future__ import annotations

import pytest
import torch

from cpreplicate.config import TrainParams
from cpreplicate.reference import reference_train
from cpreplicate.reinforce import train

from conftest import RESULTS

EPISODES = 100  # per learner
ROUNDS = 3


def _record(name: str, benchmark, steps: int) -> None:
    rate = steps / benchmark.stats.stats.mean
    benchmark.extra_info.update(learner_steps=steps, learner_steps_per_second=rate)
    RESULTS[name] = rate


def test_reference_loop(benchmark):
    torch.set_num_threads(1)
    curves = benchmark.pedantic(reference_train, args=(EPISODES,), rounds=ROUNDS, iterations=1)
    _record("reference", benchmark, sum(curves))


@pytest.mark.parametrize("backend", ["torch", "numpy"])
@pytest.mark.parametrize("learners", [1, 10, 100])
def test_engine(benchmark, tmp_path, learners, backend):
    params = TrainParams(max_episodes=EPISODES, stop="none", backend=backend)

    def run():
        return train(1.0, list(range(learners)), params, tmp_path)

    summary = benchmark.pedantic(run, rounds=ROUNDS, iterations=1)
    _record(f"engine {backend} x{learners}", benchmark, sum(v["env_steps"] for v in summary["seeds"].values()))


def test_engine_100_learners_two_threads(benchmark, tmp_path):
    """The same 100-learner run with `threads: 2` (torch's intra-op threads for the update,
    which dominates at this size; the curves are identical to threads: 1)."""
    params = TrainParams(max_episodes=EPISODES, stop="none", threads=2)
    summary = benchmark.pedantic(lambda: train(1.0, list(range(100)), params, tmp_path), rounds=ROUNDS, iterations=1)
    _record("engine torch x100 2thr", benchmark, sum(v["env_steps"] for v in summary["seeds"].values()))
    torch.set_num_threads(1)
