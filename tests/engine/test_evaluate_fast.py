"""The compiled evaluation (`evaluate_batch`) against the gymnasium reference (`evaluate_policy`).

tests/data/policies/ holds six real trained policies, copied from data/train/gamma-G/seed-S/
(the DVC outputs of the committed run): short episodes (gamma 0.1), perfect ones and
episodes that fail part-way, and gamma-0.9 seed-1, whose sample-mode evaluation has the
closest decision of all the committed policies (|u - P(a=1)| = 1.25e-9, trial 33).
"""

from __future__ import annotations

import functools
import shutil
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cpreplicate.engine.trials as E
from cpreplicate.stages import evaluate as stage
from cpreplicate.engine import policy
from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.task.cartpole import MAX_STEPS

POLICIES = Path(__file__).parents[1] / "data" / "policies"
NAMES = ("gamma-0.1-seed-13", "gamma-0.5-seed-3", "gamma-0.9-seed-1", "gamma-0.9-seed-7",
         "gamma-1.0-seed-12", "gamma-1.0-seed-35")
TRIALS = 10


def _params(name: str) -> dict[str, np.ndarray]:
    return policy.load_policy(POLICIES / f"{name}.pt")


def _seed(name: str) -> int:
    return int(name.rsplit("-", 1)[1])  # evaluated with its own learner seed, as in the real run


def _stack(names) -> dict[str, np.ndarray]:
    return {k: np.concatenate([_params(n)[k] for n in names]) for k in PARAM_SHAPES}


@functools.cache
def _reference(name: str, mode: str, eval_seed: int, trials: int = TRIALS) -> tuple[int, ...]:
    return tuple(E.evaluate_policy(_params(name), trials, mode, eval_seed, _seed(name)))


def test_reset_state_is_gymnasiums():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("CartPole-v0")
    for env_seed in [E.eval_env_seed(0, s, i) for s in (0, 13) for i in range(5)] + [0, 1, 2**32 + 1]:
        obs, _ = env.reset(seed=env_seed)
        state = E.reset_state(env_seed)
        assert state.dtype == np.float64
        assert np.array_equal(state, env.unwrapped.state), env_seed
        assert np.array_equal(state.astype(np.float32), obs)
    env.close()


def test_predrawn_uniforms_are_the_stream_drawn_step_by_step():
    """The kernel consumes Generator.random(n); the reference calls random() once per step."""
    for eval_seed, learner_seed in [(0, 0), (0, 35), (7, 3)]:
        one_by_one = E.sampler(eval_seed, learner_seed)
        expected = np.array([one_by_one.random() for _ in range(3 * MAX_STEPS)])
        assert np.array_equal(E.sampler(eval_seed, learner_seed).random(3 * MAX_STEPS), expected)


@pytest.mark.parametrize("eval_seed", [0, 5])
@pytest.mark.parametrize("mode", E.MODES)
def test_kernel_plays_the_references_episodes(mode, eval_seed):
    """The kernel alone (no replay of close calls), all six policies in one batch."""
    expected = np.array([_reference(n, mode, eval_seed) for n in NAMES])
    # the episodes cover what could go wrong: short ones, perfect ones, falls part-way
    assert expected.min() < 15 and (expected == MAX_STEPS).any() and ((expected > 15) & (expected < MAX_STEPS)).any()
    got, closest = E.compiled_returns(_stack(NAMES), [_seed(n) for n in NAMES], TRIALS, mode, eval_seed)
    assert got.dtype == np.int64 and got.shape == (len(NAMES), TRIALS)
    for name, row, ref in zip(NAMES, got, expected):
        assert row.tolist() == ref.tolist(), name
    assert closest.min() >= E.MARGIN  # so `evaluate_batch` replays none of them either
    assert np.array_equal(E.evaluate_batch(_stack(NAMES), [_seed(n) for n in NAMES], TRIALS, mode, eval_seed), expected)


def test_kernel_gaps_are_logit_gaps(monkeypatch):
    """Decisions rarely show a small error in the gap (a missing float32 cast of the
    observation, say): the kernel's closest greedy call must be the reference's min |gap|."""
    gaps: list[float] = []
    real_logit_gap = policy.logit_gap

    def recording(params, obs):
        gap = real_logit_gap(params, obs)
        gaps.append(float(gap[0]))
        return gap

    monkeypatch.setattr(policy, "logit_gap", recording)
    for name in ("gamma-0.5-seed-3", "gamma-1.0-seed-35"):
        gaps.clear()
        E.evaluate_policy(_params(name), TRIALS, "greedy", 0, _seed(name))
        _, closest = E.compiled_returns(_params(name), [_seed(name)], TRIALS, "greedy", 0)
        assert closest[0] == pytest.approx(min(map(abs, gaps)), rel=1e-9, abs=0), name


def test_the_closest_real_call_goes_the_references_way():
    name, trials = "gamma-0.9-seed-1", 33  # its closest call is in trial 33 (eval seed 0)
    got, closest = E.compiled_returns(_params(name), [_seed(name)], trials, "sample", 0)
    assert closest[0] < 1e-8
    assert got[0].tolist() == list(_reference(name, "sample", 0, trials))


def test_close_calls_are_replayed_by_the_reference(monkeypatch):
    """An all-zero policy has gap == 0 exactly at every step (greedy's boundary): its row,
    and only its, comes from the reference. One policy per kernel call checks the rows."""
    params = _stack(["gamma-0.1-seed-13", "gamma-0.1-seed-13", "gamma-0.5-seed-3"])
    for k in PARAM_SHAPES:
        params[k][1] = 0.0
    seeds = [13, 99, 3]
    calls: list[int] = []

    def fake_reference(one, trials, mode, eval_seed, learner_seed):
        assert not any(v.any() for v in one.values())  # the zero policy
        calls.append(learner_seed)
        return [-1] * trials

    zero = {k: v[1:2] for k, v in params.items()}
    kernel_alone, closest = E.compiled_returns(zero, [99], TRIALS, "greedy", 0)
    assert closest[0] == 0.0 and kernel_alone[0].tolist() == E.evaluate_policy(zero, TRIALS, "greedy", 0, 99)  # a tie pushes right
    # the real reference's returns, before it is replaced (alone, no earlier test has cached them)
    want = [list(_reference(name, "greedy", 0)) for name in ("gamma-0.1-seed-13", "gamma-0.5-seed-3")]
    monkeypatch.setattr(E, "evaluate_policy", fake_reference)
    monkeypatch.setattr(E, "MAX_UNIFORMS", TRIALS * MAX_STEPS)
    got = E.evaluate_batch(params, seeds, TRIALS, "greedy", 0)
    assert calls == [99]
    assert got[1].tolist() == [-1] * TRIALS
    assert [got[0].tolist(), got[2].tolist()] == want


def test_sample_mode_in_groups_gives_the_same_returns(monkeypatch):
    names = NAMES[:4]
    whole = E.evaluate_batch(_stack(names), [_seed(n) for n in names], TRIALS, "sample", 0)
    monkeypatch.setattr(E, "MAX_UNIFORMS", 3 * TRIALS * MAX_STEPS)  # groups of 3 and 1
    assert np.array_equal(E.evaluate_batch(_stack(names), [_seed(n) for n in names], TRIALS, "sample", 0), whole)


def test_bad_batches_are_refused():
    params = _stack(NAMES[:2])
    with pytest.raises(ValueError, match=r"params\['0.weight'\] is float64 \(2, 128, 4\); expected float64 \(3, 128, 4\)"):
        E.evaluate_batch(params, [0, 1, 2], TRIALS, "greedy", 0)
    with pytest.raises(ValueError, match="is float32"):
        E.evaluate_batch({k: v.astype(np.float32) for k, v in params.items()}, [0, 1], TRIALS, "greedy", 0)
    with pytest.raises(ValueError, match="mode 'best' is not allowed"):
        E.evaluate_batch(params, [0, 1], TRIALS, "best", 0)
    with pytest.raises(ValueError, match="trials 0 is not allowed"):
        E.evaluate_batch(params, [0, 1], 0, "greedy", 0)


def _no_reference(*args, **kwargs):
    raise AssertionError("the compiled path should not need the reference here")


def test_evaluate_run_and_single_use_the_compiled_path(make_data, tmp_path, monkeypatch):
    names = ["gamma-1.0-seed-35", "gamma-0.5-seed-3"]  # as learner seeds 0 and 1 of the run
    run = make_data(seeds=(0, 1), learn_at={1.0: 40}) / "train" / "gamma-1.0"
    for s, name in enumerate(names):
        (run / f"seed-{s}").mkdir(exist_ok=True)
        shutil.copy(POLICIES / f"{name}.pt", run / f"seed-{s}" / "policy.pt")
    expected = {m: [E.evaluate_policy(_params(n), TRIALS, m, 0, s) for s, n in enumerate(names)] for m in E.MODES}
    single = E.evaluate_policy(_params(names[1]), TRIALS, "sample", 0, 0)  # evaluate_single: learner seed 0
    monkeypatch.setattr(E, "evaluate_policy", _no_reference)
    result = stage.evaluate_run(run, 1.0, trials=TRIALS, mode="both")
    for m in E.MODES:
        assert [result["modes"][m]["per_seed"][str(s)]["returns"] for s in (0, 1)] == expected[m]
    one = stage.evaluate_single(POLICIES / f"{names[1]}.pt", trials=TRIALS, mode="sample")
    assert one["modes"]["sample"]["returns"] == single
