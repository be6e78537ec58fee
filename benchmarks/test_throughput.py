"""Training throughput: the batched engine against the straightforward per-step loop.

Run: `python -m pytest benchmarks` (not part of the default test run). Every run trains
from a fresh initialisation for the same number of episodes per learner at gamma = 1, so
all of them see the same early-learning mix of short and long episodes. The ratio table
is printed at the end, measured side by side in the same process.
"""

from __future__ import annotations

import pytest
import torch

from cpreplicate.dataio.config import TrainParams
from cpreplicate.engine.reference import reference_train
from cpreplicate.engine.reinforce import train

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


@pytest.mark.parametrize("backend", ["compiled", "torch", "numpy"])
@pytest.mark.parametrize("learners", [1, 10, 100])
def test_engine(benchmark, tmp_path, learners, backend):
    params = TrainParams(max_episodes=EPISODES, stop="none", backend=backend, workers=1)  # one core

    def run():
        return train(1.0, list(range(learners)), params, tmp_path)

    # a warm-up round first: the kernels' first call loads them (or compiles them, cold)
    summary = benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=1)
    _record(f"engine {backend} x{learners}", benchmark, sum(v["env_steps"] for v in summary["seeds"].values()))


def test_engine_100_learners_two_threads(benchmark, tmp_path):
    """The same 100-learner run with `threads: 2` (torch's intra-op threads for the update,
    which dominates at this size; the curves are identical to threads: 1)."""
    params = TrainParams(max_episodes=EPISODES, stop="none", threads=2, workers=1, backend="torch")
    summary = benchmark.pedantic(lambda: train(1.0, list(range(100)), params, tmp_path), rounds=ROUNDS, iterations=1)
    _record("engine torch x100 2thr", benchmark, sum(v["env_steps"] for v in summary["seeds"].values()))
    torch.set_num_threads(1)


# Workers: 200 learners (two shards of 100 with two workers; one batch of 200 with one,
# which trains in this process) for 2,000 episodes each, one round, with the default
# (compiled) backend. Every run includes starting its workers (forks of the driver; Ray's
# are fresh interpreters that import torch and numba), as a real run does; the run is long enough that this
# weighs about as little as in a real one (a train stage runs up to 10,000 episodes), where
# the 300 episodes this benchmark once ran were ~8 s, a quarter of it start-up. stop "none"
# keeps every shard equally long. `idle` is the workers' idle share of the wall time,
# `start-up` the wall time not spent training (wall minus the longest shard).
WORKER_LEARNERS, WORKER_EPISODES = 200, 2_000


def _record_workers(name: str, benchmark, summary: dict, stats: dict) -> None:
    _record(name, benchmark, sum(v["env_steps"] for v in summary["seeds"].values()))
    idle = max(0.0, 1 - sum(stats["busy"]) / (stats["workers"] * stats["wall"]))  # in-process: busy is the wall
    startup = max(0.0, stats["wall"] - max(stats["busy"]))
    benchmark.extra_info.update(workers=stats["workers"], shards=stats["shards"], idle_share=idle, startup_seconds=startup)
    print(f"\n{name}: {stats['workers']} workers, {stats['shards']} shards, idle share {idle:.1%}, "
          f"start-up {startup:.1f} s of {stats['wall']:.1f} s")


# The pipeline's own size as well: gamma = 1 trains 40 seeds (`cpreplicate train --gamma 1.0
# --seeds 0-39 --stop none --max-episodes 1500` is this run).
PIPELINE_LEARNERS, PIPELINE_EPISODES = 40, 1_500


@pytest.mark.parametrize("learners, episodes", [(PIPELINE_LEARNERS, PIPELINE_EPISODES), (WORKER_LEARNERS, WORKER_EPISODES)])
@pytest.mark.parametrize("workers", [1, 2])
def test_local_workers(benchmark, tmp_path, workers, learners, episodes):
    params = TrainParams(max_episodes=episodes, stop="none", workers=workers)
    stats: dict = {}

    def run():
        return train(1.0, list(range(learners)), params, tmp_path, stats=stats)

    pipeline = learners == PIPELINE_LEARNERS  # three rounds after a warm-up; the long run once
    summary = benchmark.pedantic(run, rounds=ROUNDS if pipeline else 1, iterations=1, warmup_rounds=int(pipeline))
    _record_workers(f"local {workers} worker{'s' * (workers > 1)} x{learners}", benchmark, summary, stats)


@pytest.mark.parametrize("nodes", [1, 2])
def test_ray_nodes(benchmark, tmp_path, nodes, monkeypatch):
    """Ray tasks on a `ray.cluster_utils.Cluster` of `nodes` one-CPU nodes on this machine
    (connecting to it is part of every run, starting it is not)."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        for _ in range(nodes - 1):
            cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        monkeypatch.setenv("RAY_ADDRESS", cluster.address)
        params = TrainParams(max_episodes=WORKER_EPISODES, stop="none", executor="ray")
        stats: dict = {}

        def run():
            return train(1.0, list(range(WORKER_LEARNERS)), params, tmp_path, stats=stats)

        summary = benchmark.pedantic(run, rounds=1, iterations=1)
        _record_workers(f"ray {nodes} node{'s' * (nodes > 1)} x{WORKER_LEARNERS}", benchmark, summary, stats)
    finally:
        cluster.shutdown()
