"""Learners with different choices in one batch, and every stop rule recorded from one run.

A learner's run is a function of its seed and its own choices alone: trained beside others
that differ in gamma, optimizer, step size, return treatment or the gamma^t factor (one
`train_many` job), its files are byte for byte those `train` writes for it alone. The stop
rules fire at the episodes their definitions say, and the policy snapshot a rule leaves in
a `stop: none` run is exactly the policy a run stopped by that rule saves.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from cpreplicate.engine import batch, reinforce, shards, streams
from cpreplicate.engine import stops as stops_module
from cpreplicate.task import cartpole
from cpreplicate.dataio.config import STOP_RULES, TrainParams
from cpreplicate.errors import BadInput

BASE = TrainParams(workers=1, max_episodes=270, stop="none", checkpoint_every=50)
# three groups of learners (adam 1e-2, adam 1e-3, sgd 1e-4) over three gammas, both return
# treatments and both settings of the gamma^t factor; seed 4 meets the ema and gym rules
# within 270 episodes at gamma 1 (compiled backend, the same on every CPU), so its
# snapshots are among the compared files
RUNS = [
    (1.0, [3, 4], {}),
    (0.9, [3, 5], {"optimizer": "sgd", "lr": 1e-4, "normalize_returns": False, "discount_weights": True}),
    (0.99, [11], {"lr": 1e-3, "normalize_returns": False}),
]


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "timing.json"}


def _runs(root: Path) -> list[reinforce.Run]:
    return [reinforce.Run(g, seeds, BASE.model_copy(update=u), root / f"run-{i}") for i, (g, seeds, u) in enumerate(RUNS)]


@pytest.fixture(scope="module")
def alone(tmp_path_factory) -> list[dict[str, bytes]]:
    root = tmp_path_factory.mktemp("alone")
    out = []
    for run in _runs(root):
        reinforce.train(run.gamma, run.seeds, run.params, run.out)
        out.append(_files(run.out))
    return out


def test_runs_trained_together_write_the_files_each_writes_alone(tmp_path, alone):
    runs = _runs(tmp_path)
    reinforce.train_many(runs, tmp_path / ".study.ckpt")
    together = [_files(r.out) for r in runs]
    assert "seed-4/policy-ema.pt" in together[0] and "seed-4/policy-gym.pt" in together[0]
    for mine, theirs in zip(together, alone):
        assert mine.keys() == theirs.keys()
        for name in mine:
            assert mine[name] == theirs[name], name
    assert not (tmp_path / ".study.ckpt").exists()


def test_an_interrupted_joint_run_resumes_to_the_same_files(tmp_path, alone, every_episode):
    runs = _runs(tmp_path)

    def stop(prog: shards.Progress) -> None:
        if prog.episode == 120:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(shards.Interrupted):
        reinforce.train_many(runs, tmp_path / ".study.ckpt", progress=stop)
    assert (tmp_path / ".study.ckpt").exists() and not any(r.out.exists() for r in runs)
    reinforce.train_many(runs, tmp_path / ".study.ckpt")
    assert [_files(r.out) for r in runs] == alone


def test_runs_that_disagree_on_a_batch_setting_are_refused(tmp_path):
    runs = _runs(tmp_path)
    runs[1] = reinforce.Run(runs[1].gamma, runs[1].seeds, runs[1].params.model_copy(update={"dtype": "float64"}), runs[1].out)
    with pytest.raises(BadInput, match="must agree"):
        reinforce.train_many(runs, tmp_path / ".study.ckpt")
    assert not any(r.out.exists() for r in runs)


@pytest.mark.parametrize("rule", ["gym", "ema"])
def test_a_rules_snapshot_is_the_policy_of_a_run_stopped_by_it(tmp_path, rule):
    none = reinforce.train(1.0, [4], BASE, tmp_path / "none")
    at = none["seeds"]["4"]["stops"][rule]
    assert at is not None and at < BASE.max_episodes
    stopped = reinforce.train(1.0, [4], BASE.model_copy(update={"stop": rule}), tmp_path / rule)
    assert stopped["seeds"]["4"]["episodes"] == at and stopped["seeds"]["4"]["stopped"] == rule
    assert (tmp_path / rule / "seed-4/policy.pt").read_bytes() == (tmp_path / f"none/seed-4/policy-{rule}.pt").read_bytes()


def test_stop_all_ends_a_learner_when_its_last_rule_fires(tmp_path):
    # seed 23 meets all four rules within 600 episodes at gamma = 1 (compiled backend)
    p = BASE.model_copy(update={"stop": "all", "max_episodes": 700})
    seed = reinforce.train(1.0, [23], p, tmp_path / "all")["seeds"]["23"]
    assert seed["stopped"] == "all" and seed["episodes"] == max(seed["stops"].values()) < 700
    assert sorted(x.name for x in (tmp_path / "all/seed-23").iterdir()) == sorted(
        ["policy.pt", *(f"policy-{r}.pt" for r in STOP_RULES)])
    # the last rule's snapshot is the final policy
    last = max(seed["stops"], key=seed["stops"].get)
    assert (tmp_path / "all/seed-23/policy.pt").read_bytes() == (tmp_path / f"all/seed-23/policy-{last}.pt").read_bytes()


# ------------------------------------------------------------------ each rule on crafted curves
PERFECT = cartpole.MAX_STEPS


@pytest.mark.parametrize(
    "rule, steps, fires_at",
    [
        # Gym: the first episode closing a 100-episode window of mean >= 195
        ("gym", [195] * 100, 100),
        ("gym", [10] * 50 + [PERFECT] * 150, 148),
        ("gym", [PERFECT] * 99, None),
        # ema: 200 - 190 * 0.95^n > 195 first at n = 71
        ("ema", [PERFECT] * 80, 71),
        ("ema", [PERFECT] * 70, None),
        # ema-2017 counts t = steps - 1 (at most 199): 199 - 189 * 0.99^n > 195 first at n = 384;
        # with t = steps it would be 200 - 190 * 0.99^n > 195, at n = 362
        ("ema-2017", [PERFECT] * 400, 384),
        ("ema-2017", [PERFECT] * 383, None),
        # 100 consecutive 200-step episodes; one 199 restarts the count
        ("perfect-100", [PERFECT] * 100, 100),
        ("perfect-100", [PERFECT] * 99 + [199] + [PERFECT] * 100, 200),
        ("perfect-100", [PERFECT] * 99 + [199] + [PERFECT] * 99, None),
    ],
)
def test_each_stop_rule_fires_where_its_definition_says(rule, steps, fires_at):
    assert stops_module.stop_episodes(steps)[rule] == fires_at
    learner = batch.Learner(0, streams.Streams.for_seed(0), batch.Choices.of(1.0, BASE))
    for i, length in enumerate(steps, start=1):
        learner.record(length, rule)
        if learner.stopped:
            break
    assert (i if learner.stopped == rule else None) == fires_at


def test_stop_episodes_agree_with_the_summary_fields():
    import numpy as np

    rng = np.random.default_rng(0)
    for _ in range(50):
        steps = np.clip(rng.integers(120, 260, size=600), 1, PERFECT).tolist()
        stops = stops_module.stop_episodes(steps)
        gym = stops_module.gym_solved_at(steps)
        assert stops["gym"] == (None if gym is None else gym + cartpole.GYM_WINDOW)
        assert stops["ema"] == stops_module.ema_solved_at(steps)
