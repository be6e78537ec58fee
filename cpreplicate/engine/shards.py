"""How a run's learners split into chunks and shards (memory-bounded, balanced over
workers), what every shard of a run shares (`RunJob`), and one shard trained to its end
as a worker does (`run_shard`), with its progress and interruption.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpreplicate.dataio.config import TrainParams
from cpreplicate.engine import checkpoints
from cpreplicate.engine.batch import Batch, Finished, pack_finished, Spec
from cpreplicate.engine.rows import HIDDEN, ROW
from cpreplicate.signals import StageInterrupted
from cpreplicate.task.cartpole import MAX_STEPS


@dataclass
class Progress:
    episode: int
    max_episodes: int
    active: int
    solved: int
    total: int
    recent_mean: float  # mean of the running reward 0.05 R + 0.95 running over the learners so far
    chunk: int = 0  # the batch of seeds under way (0-based), when a seed set is split (MEMORY_BUDGET)
    chunks: int = 1
    resumed: int | None = None  # the episode the seeds under way resumed from (None: they started afresh)


class Interrupted(StageInterrupted):
    """SIGINT/SIGTERM stopped training. `checkpoint` holds the run so far (None: no
    episode had been played and nothing was saved)."""

    def __init__(self, checkpoint: Path | None, episode: int, signum: int, chunk: int = 0, chunks: int = 1):
        where = f"at episode {episode}" + (f" of seed batch {chunk + 1}/{chunks}" if chunks > 1 else "")
        if checkpoint is None:
            msg = f"interrupted by signal {signum} before training started; nothing was saved"
        else:
            msg = f"interrupted {where}; checkpoint saved to {checkpoint}"
        super().__init__(msg, signum)
        self.checkpoint, self.episode, self.chunk = checkpoint, episode, chunk


# A run's seeds are trained in batches ("chunks") of as many learners as fit MEMORY_BUDGET
# bytes of working memory. A learner's run depends on its seed and the settings alone
# (solo == batch), so the split changes no result, only the peak memory; the budget is a
# fixed constant so that a run never depends on the machine.
MEMORY_BUDGET = 1 << 30


def bytes_per_learner(params: TrainParams) -> int:
    """An upper estimate of what one learner adds to the peak memory of a batch (measured
    peaks are about half of it): the update's activations and their gradients for a
    200-step episode, dropout's per-step uniforms, parameter copies and Adam's moments,
    the episode buffers, its curve and its Python objects."""
    item = np.dtype(params.dtype).itemsize
    activations = 8 * MAX_STEPS * HIDDEN * item  # hidden layer in autograd/backprop.py, forward and backward
    dropout = 3 * MAX_STEPS * HIDDEN * 8 if params.dropout > 0 else 0  # uniforms (float64), mask, scale
    rows = 8 * ROW * item  # param, grad, Adam moments, final and pre-step rows, compaction copies
    episode = MAX_STEPS * (4 * 4 + 4 * item + 8 + 8 * 8)  # obs, actions, thresholds, returns
    curve = 8 * params.max_episodes  # the list of episode lengths
    return activations + dropout + rows + episode + curve + 4096


def plan_chunks(n_seeds: int, params: TrainParams) -> list[int]:
    """Sizes of the successive batches that `n_seeds` learners train in."""
    size = max(1, MEMORY_BUDGET // bytes_per_learner(params))
    return [min(size, n_seeds - start) for start in range(0, n_seeds, size)]


# Shards: with W > 1 workers (processes, Ray tasks) a run's seeds split into contiguous
# shards pulled from a queue, so a worker that drew short-lived learners takes the next
# shard while another still trains learners that run to the budget. The compiled backend
# trains learner by learner in blocks of episodes (Batch.advance), so a small shard costs
# hardly more per learner than a large one: about SHARDS_PER_WORKER shards per worker, for
# balance, of at least MIN_SHARD learners unless that would leave a worker without one.
SHARDS_PER_WORKER = 4


MIN_SHARD = 5


# The cost model for a worker count left to the machine (workers: null): a split pays a
# worker's start and a result's hand-over (tens of ms), and is only worth it above about
# SPLIT_MIN learner-episodes of work (at most n_seeds x max_episodes; ~25 us each).
SPLIT_MIN = 20_000


def worth_splitting(n_seeds: int, params: TrainParams) -> bool:
    """Whether a run of `n_seeds` learners may gain from more than one worker at all."""
    return n_seeds > 1 and n_seeds * params.max_episodes > SPLIT_MIN


def plan_shards(n_seeds: int, params: TrainParams, workers: int, per_machine: int | None = None) -> list[int]:
    """Sizes of the shards `n_seeds` learners train in with `workers` workers at once, of
    which `per_machine` (default: all) share one machine's MEMORY_BUDGET; with one worker,
    the chunks of `plan_chunks`."""
    if workers <= 1:
        return plan_chunks(n_seeds, params)
    cap = max(1, MEMORY_BUDGET // (per_machine or workers) // bytes_per_learner(params))
    size = max(-(-n_seeds // (SHARDS_PER_WORKER * workers)), min(MIN_SHARD, -(-n_seeds // workers)))
    size = max(1, min(size, cap))
    return [min(size, n_seeds - start) for start in range(0, n_seeds, size)]


@dataclass
class RunJob:
    """What every shard of a run shares, and the run's checkpoint paths."""

    specs: list[Spec]
    plain: list[list]  # specs as plain data (seed and Choices.plain()), as checkpoints hold them
    params: TrainParams
    key: dict
    plan: list[int]
    ckpt: Path
    sdir: Path

    def bounds(self) -> list[int]:
        return np.cumsum([0, *self.plan]).tolist()

    def shard_specs(self, k: int) -> list[Spec]:
        b = self.bounds()
        return self.specs[b[k] : b[k + 1]]

    def todo(self, finished: list[Finished]) -> list[int]:
        """The shards not all of whose learners are finished, in order."""
        done, b = {f.index for f in finished}, self.bounds()
        return [k for k in range(len(self.plan)) if not set(range(b[k], b[k + 1])) <= done]

    def save(self, finished: list[Finished], chunk: int, batch: "Batch | None" = None) -> None:
        blob = {"config": self.key, "plan": self.plan, "chunk": chunk,
                "finished": pack_finished(finished, np.dtype(self.params.dtype)),
                "batch": None if batch is None else batch.state()}
        checkpoints.write_checkpoint(self.ckpt, blob)

    def shard_blob(self, k: int, state: dict | None) -> dict:
        b = self.bounds()
        return {"config": self.key, "shard": k, "learners": self.plain[b[k] : b[k + 1]], "batch": state}


def run_shard(specs: list[Spec], params: TrainParams, state: dict | None, save, report, should_stop, offset: int = 0):
    """Train one shard (a Batch) to its end, as a worker does. `state`: where to resume (None:
    from scratch); `save(state)` stores a checkpoint (every checkpoint_every episodes);
    `report(batch)` after each episode; `should_stop()` polled before each episode: then
    the shard is saved and None returned. Returns `pack_finished` of its learners, whose
    indices in the run start at `offset`."""
    batch = Batch.restore(state, specs, params) if state is not None else Batch.start(specs, params)
    unsaved = False
    while batch.learning(params):
        if should_stop():
            if unsaved:
                save(batch.state())
            return None
        batch.advance(params)
        unsaved = True
        if batch.episode % params.checkpoint_every == 0 and batch.active:
            save(batch.state())
            unsaved = False
        report(batch)
    return pack_finished(batch.finished(offset), np.dtype(params.dtype))


def set_threads(params: TrainParams) -> None:
    """torch's intra-op threads, for the backends that compute with torch; the compiled
    backend's kernels are single-threaded, and loading torch only to set them would cost
    its ~2 s import."""
    if params.backend != "compiled":
        import torch

        torch.set_num_threads(params.threads)


def keep_freed_memory() -> None:
    """Ask glibc to serve the update's ~10 MB temporaries from the heap and keep them when
    freed. By default each is a fresh mmap, and first-touch page faults then cost as much
    as the arithmetic (the CPU tuning guide of PyTorch recommends a caching allocator for
    the same reason). Results do not change; elsewhere than glibc this does nothing."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 * 1024 * 1024)  # M_MMAP_THRESHOLD: its maximum on 64-bit
        libc.mallopt(-1, 256 * 1024 * 1024)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass
