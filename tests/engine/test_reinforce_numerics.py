"""Numerics of the engine: divergence, a learner's independence of its batch in every dtype,
the compiled policy against the differentiated one, and the gym stop rule."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np
import pytest
import torch

from cpreplicate.engine import reinforce, stops, update
from cpreplicate.engine import batch as batch_module
from cpreplicate.engine import rows as rows_module
from cpreplicate.engine import streams as streams_module
from cpreplicate.task import cartpole
from cpreplicate.dataio.config import TrainParams


def _curve(out: Path, seed: int) -> list[int]:
    with open(out / "curves.csv") as fh:
        return [int(r["steps"]) for r in csv.DictReader(fh) if int(r["seed"]) == seed]


def _policy(out: Path, seed: int) -> dict[str, torch.Tensor]:
    return torch.load(out / f"seed-{seed}" / "policy.pt", weights_only=True)


# ------------------------------------------------------------------ item 5: divergence
def test_absurd_learning_rate_diverges_and_keeps_the_last_finite_policy(tmp_path):
    p = TrainParams(workers=1, max_episodes=20, stop="none", lr=1e300)  # lr * step = inf in float32
    summary = reinforce.train(1.0, [0, 1], p, tmp_path)
    for s in (0, 1):
        info = summary["seeds"][str(s)]
        assert info["stopped"] == "diverged" and info["episodes"] == 1  # its first update diverged
        assert len(_curve(tmp_path, s)) == 1
        # its last finite parameters are the ones it played that episode with: the initial ones
        want = rows_module.state_dict_of(rows_module.initial_row(streams_module.Streams.for_seed(s).init_seed))
        got = _policy(tmp_path, s)
        assert all(torch.isfinite(v).all() and torch.equal(v, torch.from_numpy(want[k])) for k, v in got.items())


@pytest.fixture(scope="module")
def sgd_raw(tmp_path_factory):
    """SGD on raw returns with a huge lr: some learners overflow at their 2nd update, some never."""
    p = TrainParams(workers=1, max_episodes=30, stop="none", optimizer="sgd", normalize_returns=False, lr=1e34)
    out = tmp_path_factory.mktemp("sgd") / "batch"
    return p, out, reinforce.train(1.0, list(range(8)), p, out)


def test_diverged_learners_leave_the_batch_and_the_others_are_unaffected(tmp_path, sgd_raw):
    p, batch, summary = sgd_raw
    stopped = {int(s): v["stopped"] for s, v in summary["seeds"].items()}
    diverged = [s for s, why in stopped.items() if why == "diverged"]
    kept = [s for s, why in stopped.items() if why == "max_episodes"]
    assert diverged and kept, stopped
    for s in diverged:
        assert summary["seeds"][str(s)]["episodes"] == len(_curve(batch, s)) < p.max_episodes
        assert all(torch.isfinite(v).all() for v in _policy(batch, s).values())
    for s in (diverged[0], kept[0]):  # solo == batch, diverging or not
        reinforce.train(1.0, [s], p, tmp_path / f"solo-{s}")
        assert _curve(tmp_path / f"solo-{s}", s) == _curve(batch, s)
        assert (tmp_path / f"solo-{s}/seed-{s}/policy.pt").read_bytes() == (batch / f"seed-{s}/policy.pt").read_bytes()
    # the diverged learner's policy is the one after its last finite update
    s = diverged[0]
    n = summary["seeds"][str(s)]["episodes"]
    reinforce.train(1.0, [s], p.model_copy(update={"max_episodes": n - 1}), tmp_path / "before")
    assert (tmp_path / f"before/seed-{s}/policy.pt").read_bytes() == (batch / f"seed-{s}/policy.pt").read_bytes()


@pytest.mark.parametrize("backend, dtype", [("torch", "float32"), ("numpy", "float64")])
def test_an_infinite_step_is_divergence_not_a_crash(backend, dtype):
    """train() refuses lr=inf (it cannot be recorded in summary.json); the update itself copes."""
    p = TrainParams(workers=1, max_episodes=5, stop="none", backend=backend, dtype=dtype).model_copy(update={"lr": float("inf")})
    batch = batch_module.Batch.start(batch_module.specs_of(1.0, [0, 1], p), p)
    with np.errstate(all="raise"):  # nor may it warn
        batch.play_and_learn(p)
    assert [l.stopped for l in batch.learners] == ["diverged", "diverged"] and not batch.active
    assert np.isfinite(batch.final_rows).all()


# ------------------------------------------------------------------ item 17: independence in every dtype
def test_standardised_returns_do_not_depend_on_the_batch():
    rng = np.random.default_rng(0)
    lengths = rng.integers(1, 201, size=40)
    mask = np.arange(200) < lengths[:, None]
    for gamma in (1.0, 0.99, 0.9, 0.5):
        batch = update.episode_returns(mask, gamma, normalize=True)
        for n in range(len(lengths)):
            assert np.array_equal(update.episode_returns(mask[n : n + 1], gamma, normalize=True)[0], batch[n]), (gamma, n)


def _updated_rows(seeds: list[int], gamma: float, dtype: str, backend: str, episodes: int) -> np.ndarray:
    """The engine's update loop by hand (no stop rule): every learner's parameters after `episodes`."""
    streams = [streams_module.Streams.for_seed(s) for s in seeds]
    opt = update.TorchOptimizer.start("adam", 1e-2, np.stack([rows_module.initial_row(s.init_seed) for s in streams]).astype(dtype))
    for _ in range(episodes):
        ep = update.rollout(opt.param, streams, 0.0, np.dtype(dtype))
        opt.step(update.compute_gradient(backend, opt.param, ep, update.episode_returns(ep.mask, gamma, True)))
    return opt.param


COMBOS = list(itertools.product([1.0, 0.9, 0.5], ["float32", "float64"], ["torch", "numpy"]))


@pytest.mark.parametrize("gamma, dtype, backend", COMBOS)
def test_parameters_alone_equal_parameters_in_a_batch_bit_for_bit(gamma, dtype, backend):
    """In the parameters' own precision (policy.pt rounds to float32 and would hide float64 differences)."""
    solo = _updated_rows([3], gamma, dtype, backend, 25)
    batch = _updated_rows(list(range(5)), gamma, dtype, backend, 25)
    assert solo[0].tobytes() == batch[3].tobytes()


@pytest.mark.parametrize("gamma, dtype, backend", COMBOS)
def test_seed_alone_equals_seed_in_a_batch_for_every_dtype_and_backend(tmp_path, gamma, dtype, backend):
    p = TrainParams(workers=1, max_episodes=60, stop="none", dtype=dtype, backend=backend)
    reinforce.train(gamma, [3], p, tmp_path / "solo")
    reinforce.train(gamma, list(range(5)), p, tmp_path / "batch")
    assert _curve(tmp_path / "solo", 3) == _curve(tmp_path / "batch", 3)
    assert (tmp_path / "solo/seed-3/policy.pt").read_bytes() == (tmp_path / "batch/seed-3/policy.pt").read_bytes()


# ------------------------------------------------------------------ item 18: compiled policy == differentiated policy
@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_rollout_actions_are_the_torch_networks_decisions(dropout):
    seeds = [0, 1, 2, 3]
    streams = [streams_module.Streams.for_seed(s) for s in seeds]
    rows = np.stack([rows_module.initial_row(s.init_seed) for s in streams])
    rows[1:] *= np.array([[2.0], [4.0], [8.0]], dtype=np.float32)  # decisive policies too: long episodes, large gaps
    checked = 0
    for _ in range(25):
        ep = update.rollout(rows, streams, dropout, np.dtype("float32"))
        for n in range(len(seeds)):
            net = rows_module.make_policy()
            net.load_state_dict({k: torch.from_numpy(v) for k, v in rows_module.state_dict_of(rows[n]).items()})
            t = int(ep.lengths[n])
            with torch.no_grad():
                h = torch.relu(net[0](torch.from_numpy(ep.obs[n, :t])))
                if ep.drop is not None:
                    h = h * torch.from_numpy(ep.drop[n, :t])
                logits = net[2](h).double()
            gap = (logits[:, 1] - logits[:, 0]).numpy()
            u = ep.uniforms[n, :t]
            with np.errstate(divide="ignore"):
                thr = np.log(u) - np.log1p(-u)  # u < logistic(gap) iff gap > logit(u)
            clear = np.abs(gap - thr) > 1e-4 * (1 + np.abs(gap))  # away from a rounding tie
            assert np.array_equal(ep.actions[n, :t][clear], (gap > thr)[clear].astype(np.int64)), (n, dropout)
            assert clear.mean() > 0.99
            checked += int(clear.sum())
    assert checked > 1000


# ------------------------------------------------------------------ item 19: the gym stop rule
@pytest.mark.parametrize(
    "steps, fires_at",
    [
        ([10] * 50 + [200] * 150, 148),  # mean(steps[48:148]) >= 195, mean(steps[47:147]) < 195
        ([195] * 100, 100),  # exactly 195 counts (>=)
        ([195] * 99 + [194] + [196] * 5, 101),  # one short at 100, made up at 101
        ([200] * 99, None),  # never a full window
    ],
)
def test_gym_rule_fires_on_the_first_episode_with_a_trailing_mean_of_195(steps, fires_at):
    learner = batch_module.Learner(0, streams_module.Streams.for_seed(0), batch_module.Choices.of(1.0, TrainParams()))
    fired = None
    for i, length in enumerate(steps, start=1):
        learner.record(length, "gym")
        if learner.stopped == "gym":
            fired = i
            break
    assert fired == fires_at
    solved = stops.gym_solved_at(steps[: fires_at or len(steps)])
    assert solved == (None if fires_at is None else fires_at - cartpole.GYM_WINDOW)
    if fires_at is not None:
        assert stops.gym_solved_at(steps[: fires_at - 1]) is None  # not one episode earlier


def test_gym_rule_agrees_with_gym_solved_at_on_random_curves():
    rng = np.random.default_rng(1)
    for _ in range(200):
        steps = np.clip(rng.integers(150, 260, size=400), 1, 200).tolist()
        learner = batch_module.Learner(0, streams_module.Streams.for_seed(0), batch_module.Choices.of(1.0, TrainParams()))
        for i, length in enumerate(steps, start=1):
            learner.record(length, "gym")
            if learner.stopped:
                break
        solved = stops.gym_solved_at(steps)
        assert (learner.stopped == "gym") == (solved is not None)
        if solved is not None:
            assert i == solved + cartpole.GYM_WINDOW


def test_a_learner_stops_the_episode_it_meets_gyms_rule(tmp_path):
    # with the default settings, seed 3 meets the rule within 400 episodes at gamma = 1
    summary = reinforce.train(1.0, [3], TrainParams(workers=1, max_episodes=400, stop="gym"), tmp_path / "gym")
    info = summary["seeds"]["3"]
    assert info["stopped"] == "gym" and info["episodes"] == info["solved_gym"] + cartpole.GYM_WINDOW < 400
    assert len(_curve(tmp_path / "gym", 3)) == info["episodes"]
    # the rule only stops the run: the curve so far is the one of a run that does not stop
    reinforce.train(1.0, [3], TrainParams(workers=1, max_episodes=info["episodes"], stop="none"), tmp_path / "none")
    assert _curve(tmp_path / "none", 3) == _curve(tmp_path / "gym", 3)
