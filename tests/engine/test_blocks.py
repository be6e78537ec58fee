"""The compiled backend's blocks of episodes (Batch.advance -> compiled.learn_block) give the
bits of Algorithm 2 run one episode at a time (Batch.play_and_learn): the same output files,
and the same batch state (curves, stop rules, streams, parameters, optimizer moments, rule
snapshots) after every block, whether learners stop inside a block or not."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from cpreplicate.engine import batch, reinforce
from cpreplicate.dataio.config import TrainParams


def _files(out: Path) -> dict[str, str]:
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


def _one_at_a_time(monkeypatch) -> None:
    monkeypatch.setattr(batch.Batch, "advance", lambda self, params: self.play_and_learn(params))


CASES = {
    "gym, learners stop at different episodes": (1.0, [0, 1, 2, 3], dict(max_episodes=400)),
    "float64, stop none, gamma 0.9": (0.9, [0, 1], dict(max_episodes=150, stop="none", dtype="float64")),
    "stop all: rule snapshots, odd checkpoints": (1.0, [3, 11], dict(max_episodes=500, stop="all", checkpoint_every=7)),
    "sgd, ema": (0.99, [0, 1], dict(max_episodes=200, stop="ema", optimizer="sgd", lr=1e-3)),
    "adam diverges at once": (1.0, [0, 1], dict(max_episodes=20, stop="none", lr=1e300)),
    "sgd diverges after a few updates": (1.0, list(range(6)), dict(max_episodes=30, stop="all", optimizer="sgd",
                                                                normalize_returns=False, lr=1e34)),
    "perfect-100, raw returns with gamma^t weights": (1.0, [5], dict(max_episodes=600, stop="perfect-100",
                                                                     discount_weights=True, normalize_returns=False)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_blocks_write_the_files_of_one_episode_at_a_time(case, tmp_path, monkeypatch):
    gamma, seeds, kw = CASES[case]
    p = TrainParams(workers=1, **kw)
    reinforce.train(gamma, seeds, p, tmp_path / "blocks")
    _one_at_a_time(monkeypatch)
    reinforce.train(gamma, seeds, p, tmp_path / "episodes")
    assert _files(tmp_path / "blocks") == _files(tmp_path / "episodes")


def test_blocks_of_mixed_choices_write_the_files_of_one_episode_at_a_time(tmp_path, monkeypatch):
    """Learners of several runs in one batch: groups of other optimizers and step sizes."""
    base = TrainParams(workers=1, max_episodes=300, stop="gym")

    def runs(where: str) -> list[reinforce.Run]:
        return [reinforce.Run(1.0, [0, 1], base, tmp_path / where / "a"),
                reinforce.Run(0.9, [2], base.model_copy(update={"optimizer": "sgd", "lr": 0.005}), tmp_path / where / "b"),
                reinforce.Run(0.5, [3], base.model_copy(update={"lr": 0.02, "normalize_returns": False}), tmp_path / where / "c")]

    reinforce.train_many(runs("blocks"), tmp_path / "blocks.ckpt")
    _one_at_a_time(monkeypatch)
    reinforce.train_many(runs("episodes"), tmp_path / "episodes.ckpt")
    for sub in "abc":
        assert _files(tmp_path / "blocks" / sub) == _files(tmp_path / "episodes" / sub)


def _same(a, b, where: str = "state") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):  # states hold numpy arrays (checkpoints write them as tensors)
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b), where
    else:
        assert a == b, where


def test_the_batch_state_after_a_block_is_that_of_its_episodes_one_at_a_time():
    """Checkpoints hold this state: the streams of a learner that stopped inside a block
    are rewound to where its last episode left them."""
    p = TrainParams(workers=1, max_episodes=300, stop="ema", checkpoint_every=50)
    specs = batch.specs_of(1.0, [0, 1, 2, 4], p)
    blocks, episodes = batch.Batch.start(specs, p), batch.Batch.start(specs, p)
    stopped_inside = 0
    while blocks.learning(p):
        before = blocks.episode
        blocks.advance(p)
        while episodes.episode < blocks.episode:
            episodes.play_and_learn(p)
        stopped_inside += sum(len(l.steps) < blocks.episode for l in blocks.learners if l.stopped)
        assert blocks.episode > before
        _same(blocks.state(), episodes.state())
    assert stopped_inside  # some learner stopped before the end of its block
