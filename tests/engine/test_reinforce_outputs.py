"""A run's output directory: exactly that run, whole or not at all; inputs refused before any work;
big seed sets trained in memory-bounded chunks with the same results."""

from __future__ import annotations

import os
import signal
import tracemalloc
from pathlib import Path

import pytest

from cpreplicate.engine import batch, checkpoints, reinforce, shards, streams
from cpreplicate.dataio import torchfile
from cpreplicate.dataio.config import MAX_SEEDS, TrainParams
from cpreplicate.errors import BadInput

P = TrainParams(workers=1, max_episodes=30, stop="none")


def _all_files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _files(out: Path) -> dict[str, bytes]:
    return {k: v for k, v in _all_files(out).items() if not k.endswith("timing.json")}


def _no_progress(prog: shards.Progress) -> None:
    raise AssertionError("trained although the input should have been refused first")


# ------------------------------------------------------------------ items 3 & 7: the directory is the run, as a set
def test_retraining_with_fewer_seeds_leaves_only_those_seeds(tmp_path):
    out = tmp_path / "run"
    reinforce.train(1.0, [0, 1, 2, 3], P, out)
    reinforce.train(1.0, [0, 1], P, out)
    assert sorted(p.name for p in out.iterdir()) == ["curves.csv", "seed-0", "seed-1", "summary.json", "timing.json"]
    reinforce.train(1.0, [0, 1], P, tmp_path / "alone")
    assert _files(out) == _files(tmp_path / "alone")


def test_failure_while_writing_outputs_leaves_the_previous_run_whole(tmp_path, monkeypatch):
    out = tmp_path / "run"
    reinforce.train(1.0, [0, 1, 2, 3], P, out)
    before = _all_files(out)  # timing.json included: nothing of it may change
    real, calls = torchfile.dumps, []

    def failing_save(*args, **kwargs):  # the 3rd file written: a policy.pt of the new run
        calls.append(1)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real(*args, **kwargs)

    new = P.model_copy(update={"lr": 0.02})
    monkeypatch.setattr(torchfile, "dumps", failing_save)
    with pytest.raises(OSError):
        reinforce.train(1.0, [0, 1, 2, 3], new, out)
    monkeypatch.undo()
    assert _all_files(out) == before
    ckpt = checkpoints.checkpoint_path(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([ckpt.name, "run"])  # no temporary siblings
    reinforce.train(1.0, [0, 1, 2, 3], new, out)  # resumes from the kept checkpoint and finishes
    reinforce.train(1.0, [0, 1, 2, 3], new, tmp_path / "ref")
    assert _files(out) == _files(tmp_path / "ref") and not ckpt.exists()



def test_outputs_are_on_disk_before_the_directory_appears_with_one_sync(tmp_path, monkeypatch):
    """Policies and curves are not fsynced one by one (3 ms each): the staged directory is
    synced as a whole (files.sync_tree) once everything is in it, before it is renamed."""
    from cpreplicate.dataio import files

    seen, fsyncs, real_sync, real_fsync = [], [], files.sync_tree, os.fsync
    monkeypatch.setattr(files, "sync_tree", lambda root: (seen.append(sorted(_all_files(root))), real_sync(root)))
    monkeypatch.setattr(os, "fsync", lambda fd: (fsyncs.append(fd), real_fsync(fd)))
    out = tmp_path / "run"
    reinforce.train(1.0, [0, 1, 2], P, out)
    assert seen == [sorted(_all_files(out))]
    assert len(fsyncs) == 3  # the run checkpoint, summary.json and timing.json; no policy, no curves.csv
    monkeypatch.setattr(files, "_SYNCFS", None)  # without syncfs(2): an fsync per file
    fsyncs.clear()
    real_sync(out)
    assert len(fsyncs) == len(_all_files(out))

# ------------------------------------------------------------------ item 4 and other refused inputs
@pytest.mark.parametrize(
    "seeds, needles",
    [
        ([1, 1, 2], ["more than once: 1;", "each seed may appear once"]),
        ([3, 0, 3, 0, 5], ["more than once: 0, 3;"]),
        ([], ["no seeds"]),
        ([-1], ["seed -1", ">= 0"]),
        ([1.5], ["seed 1.5", "integers"]),
        (range(1_000_001), ["1000001 seeds", "at most 10000 seeds per run"]),  # MAX_SEEDS
    ],
)
def test_bad_seed_sets_are_refused_before_any_work(tmp_path, seeds, needles):
    tracemalloc.start()
    try:
        with pytest.raises(BadInput) as info:
            reinforce.train(1.0, seeds, P, tmp_path / "run", progress=_no_progress)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20  # nothing allocated per seed (a million-seed list alone is ~40 MB)
    msg = str(info.value)
    assert "\n" not in msg and all(n in msg for n in needles), msg
    assert list(tmp_path.iterdir()) == []


def test_output_path_problems_are_found_before_any_work(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(BadInput) as info:
        reinforce.train(1.0, [0], P, tmp_path / "file", progress=_no_progress)
    assert str(tmp_path / "file") in str(info.value) and "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # no checkpoint, no staging directory


def test_nonfinite_learning_rate_is_refused_before_any_work(tmp_path):
    for lr in (float("inf"), float("nan"), 0.0):
        with pytest.raises(BadInput, match="lr"):
            reinforce.train(1.0, [0], P.model_copy(update={"lr": lr}), tmp_path / "run", progress=_no_progress)
    with pytest.raises(BadInput, match="numpy"):
        reinforce.train(1.0, [0], P.model_copy(update={"backend": "numpy", "dropout": 0.2}), tmp_path / "run", progress=_no_progress)
    assert list(tmp_path.iterdir()) == []


def test_seeds_in_any_order_give_the_sorted_run(tmp_path):
    reinforce.train(1.0, [2, 0, 1], P, tmp_path / "shuffled")
    reinforce.train(1.0, [0, 1, 2], P, tmp_path / "sorted")
    assert _files(tmp_path / "shuffled") == _files(tmp_path / "sorted")


# ------------------------------------------------------------------ item 9: memory-bounded chunks
def _chunks_of(monkeypatch, size: int, params: TrainParams) -> None:
    monkeypatch.setattr(shards, "MEMORY_BUDGET", size * shards.bytes_per_learner(params))
    assert set(shards.plan_chunks(6, params)[:-1]) == {size}


@pytest.fixture(scope="module")
def one_batch(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("one") / "run"
    reinforce.train(0.99, range(6), TrainParams(workers=1, max_episodes=40, stop="none", checkpoint_every=10), out)
    return _files(out)


def test_chunks_give_the_files_of_one_batch_and_exist_one_at_a_time(tmp_path, monkeypatch, one_batch, every_episode):
    p = TrainParams(workers=1, max_episodes=40, stop="none", checkpoint_every=10)
    _chunks_of(monkeypatch, 2, p)
    made, batches = [], []
    real_streams, real_block = streams.Streams.for_seed, batch.Batch.learn_block
    monkeypatch.setattr(streams.Streams, "for_seed", classmethod(lambda cls, s: made.append(s) or real_streams(s)))
    monkeypatch.setattr(batch.Batch, "learn_block", lambda self, *a: batches.append((len(self.active), len(made))) or real_block(self, *a))
    progress = []
    reinforce.train(0.99, range(6), p, tmp_path / "run", progress=progress.append)
    assert _files(tmp_path / "run") == one_batch
    assert max(n for n, _ in batches) == 2  # never more than a chunk at once
    # a chunk's learners are made when it starts: the 3rd chunk's not before the 2nd chunk is done
    assert [made_so_far for _, made_so_far in batches][::40] == [2, 4, 6]
    assert [(q.chunk, q.chunks, q.total) for q in progress][::40] == [(0, 3, 6), (1, 3, 6), (2, 3, 6)]


def test_interrupted_chunked_run_resumes_to_the_files_of_one_batch(tmp_path, monkeypatch, one_batch, every_episode):
    p = TrainParams(workers=1, max_episodes=40, stop="none", checkpoint_every=10)
    _chunks_of(monkeypatch, 2, p)

    def stop_in_second_chunk(prog: shards.Progress) -> None:
        if prog.chunk == 1 and prog.episode == 25:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(shards.Interrupted) as info:
        reinforce.train(0.99, range(6), p, tmp_path / "run", progress=stop_in_second_chunk)
    assert (info.value.chunk, info.value.episode) == (1, 25) and "seed batch 2/3" in str(info.value)
    saved = checkpoints.read_checkpoint(checkpoints.checkpoint_path(tmp_path / "run"))
    assert saved["chunk"] == 1 and saved["finished"]["seeds"] == [0, 1]
    monkeypatch.setattr(shards, "MEMORY_BUDGET", 1 << 40)  # the resumed run keeps the plan it started with
    reinforce.train(0.99, range(6), p, tmp_path / "run")
    assert _files(tmp_path / "run") == one_batch


def test_chunk_plan_bounds_the_batch_for_the_largest_seed_set():
    for params in (TrainParams(workers=1), TrainParams(workers=1, dtype="float64", dropout=0.5, max_episodes=100_000)):
        plan = shards.plan_chunks(MAX_SEEDS, params)
        assert sum(plan) == MAX_SEEDS and len(plan) > 1
        assert max(plan) * shards.bytes_per_learner(params) <= shards.MEMORY_BUDGET
    assert shards.plan_chunks(10, TrainParams(workers=1)) == [10]  # the paper's run is one batch, as before
    assert shards.plan_chunks(3, TrainParams(workers=1, max_episodes=10**12)) == [1, 1, 1]  # curves alone exceed the budget
