"""The sensitivity study end to end on a tiny grid: its files, its pilot, resuming, bad input."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cpreplicate.dataio import formats
from cpreplicate.engine import reinforce
from cpreplicate.stages import sensitivity
from cpreplicate.cli import app
from cpreplicate.dataio.config import CellParams, Params, PilotParams, SensitivityParams, TrainParams, load_params
from cpreplicate.dataio.files import work_dir
from cpreplicate.task.cartpole import MAX_STEPS
from cpreplicate.analysis.loading import load_published

from conftest import assert_usage_error

REPO = Path(__file__).resolve().parents[2]
PUBLISHED = load_published(REPO / "paper" / "published.yaml")

TINY = Params(
    train=TrainParams(gammas=[1.0, 0.5], workers=1, checkpoint_every=10),
    sensitivity=SensitivityParams(
        cells={"default": CellParams(describe="defaults"),
               "sgd": CellParams(describe="sgd", optimizer="sgd", lr="pilot", normalize_returns=False),
               "float64": CellParams(describe="control", dtype="float64")},
        seeds=2, sweep=["default"], sweep_seeds=2, max_episodes=30, fresh_seeds=2, resamples=50, control="float64", workers=1,
        pilot=PilotParams(lrs=[10.0, 1e-4], seeds=[100, 101], episodes=60),
    ),
)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name != "timing.json"}


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("study") / "sensitivity"
    sensitivity.run_study(TINY, out, PUBLISHED, None, 0.95)
    return out


def test_the_study_writes_its_files_and_leaves_no_work_behind(study):
    assert sorted(p.name for p in study.iterdir()) == ["evals.json", "pilot.json", "runs", "scores.json"]
    assert not work_dir(study).exists()
    pilot = formats.load(formats.Pilot, study / "pilot.json")
    # a step of 10 collapses the policy within 60 episodes; 1e-4 does not
    assert [c.lr for c in pilot.candidates] == [10.0, 1e-4] and pilot.chosen == 1e-4
    assert pilot.candidates[0].collapsed or pilot.candidates[0].diverged
    scores = formats.load(formats.SensitivityScores, study / "scores.json")
    assert [c.name for c in scores.cells] == ["default", "sgd", "float64"]
    runs = sorted(str(p.relative_to(study / "runs")) for p in (study / "runs").glob("*/gamma-*"))
    best = scores.best
    expected = {"default/gamma-1.0", "default/gamma-0.5", "sgd/gamma-1.0", "float64/gamma-1.0", f"{best}/gamma-0.5"}
    assert runs == sorted(expected)
    sgd = formats.load(formats.TrainSummary, study / "runs/sgd/gamma-1.0/summary.json")
    assert sgd.params["optimizer"] == "sgd" and sgd.params["lr"] == 1e-4 and sgd.params["stop"] == "all"
    evals = formats.load(formats.SnapshotEvals, study / "evals.json")
    assert set(evals.cells) == {"default", "sgd", "float64"} and evals.mode == "sample"
    # round 3: the winner, chosen on seeds 0-1, and its baseline retrained on the fresh seeds 2-3
    fresh = sorted(str(p.relative_to(study / "runs")) for p in (study / "runs").glob(f"*/{sensitivity.FRESH_DIR}"))
    winner = scores.winner
    assert fresh == sorted({f"{winner.cell}/{sensitivity.FRESH_DIR}", f"default/{sensitivity.FRESH_DIR}"})
    assert scores.fresh is not None and scores.fresh.seeds == [2, 3] and scores.fresh.cell == winner.cell
    summary = formats.load(formats.TrainSummary, study / "runs" / fresh[0] / "summary.json")
    assert summary.seed_ids() == [2, 3] and summary.gamma == 1.0
    assert all(sensitivity.FRESH_DIR in evals.cells[c.split("/")[0]] for c in fresh)
    assert scores.control == "float64" and scores.noise_floor.control == "float64"


def _on(executor: str, workers: int) -> Params:
    return TINY.model_copy(update={"sensitivity": TINY.sensitivity.model_copy(update={"executor": executor,
                                                                                     "workers": workers})})


def _sharded_runs(monkeypatch) -> list[tuple[str, int]]:
    """(executor, shards) of every round the executors split, as they are asked."""
    from cpreplicate.engine import executors

    seen: list[tuple[str, int]] = []
    run = executors._Sharded.run

    def spy(self, job, *args):
        seen.append((self.name, len(job.plan)))
        return run(self, job, *args)

    monkeypatch.setattr(executors._Sharded, "run", spy)
    return seen


@pytest.mark.slow
def test_two_local_workers_write_the_files_of_one_process(tmp_path, study, monkeypatch):
    seen = _sharded_runs(monkeypatch)
    sensitivity.run_study(_on("local", 2), tmp_path / "sensitivity", PUBLISHED, None, 0.95)
    assert _files(tmp_path / "sensitivity") == _files(study)
    assert len(seen) >= 4 and all(name == "local" and shards >= 2 for name, shards in seen), seen


@pytest.mark.slow
def test_two_ray_nodes_write_the_files_of_one_process(tmp_path, study, on_ray_cluster, monkeypatch):
    import ray

    seen = _sharded_runs(monkeypatch)
    sensitivity.run_study(_on("ray", 2), tmp_path / "sensitivity", PUBLISHED, None, 0.95)
    assert _files(tmp_path / "sensitivity") == _files(study)
    assert len(seen) >= 4 and all(name == "ray" and shards >= 2 for name, shards in seen), seen
    assert not ray.is_initialized()  # the study connected once, and disconnected


@pytest.mark.slow
def test_an_interrupted_study_resumes_to_the_same_files(tmp_path, study, monkeypatch, every_episode):
    out = tmp_path / "sensitivity"
    calls = []

    def interrupting(progress):
        def report(prog: reinforce.Progress) -> None:
            calls.append(prog.episode)
            if len(calls) == 15:
                signal.raise_signal(signal.SIGINT)

        return report

    monkeypatch.setattr(sensitivity, "_echo", interrupting)
    with pytest.raises(reinforce.Interrupted):
        sensitivity.run_study(TINY, out, PUBLISHED, None, 0.95)
    assert work_dir(out).exists() and not out.exists()
    monkeypatch.undo()
    sensitivity.run_study(TINY, out, PUBLISHED, None, 0.95)
    assert _files(out) == _files(study)


def test_scale_matched_steps_follow_the_largest_return():
    p = load_params(None)
    cell = CellParams(describe="x", optimizer="sgd", lr="pilot", normalize_returns=False, scale_lr=True)
    assert sensitivity.cell_params(p, cell, 1.0, 1e-4).lr == 1e-4
    for g in (0.99, 0.5, 0.1):
        g_max = sum(g**t for t in range(MAX_STEPS))
        assert sensitivity.g_max(g) == pytest.approx(g_max)
        assert sensitivity.cell_params(p, cell, g, 1e-4).lr == pytest.approx(1e-4 * MAX_STEPS / g_max)
    plain = CellParams(describe="y", optimizer="sgd", lr="pilot", normalize_returns=False)
    assert sensitivity.cell_params(p, plain, 0.5, 1e-4).lr == 1e-4


def test_snapshots_are_evaluated_rule_by_rule(tmp_path):
    # seed 4 meets the ema and gym rules within 270 episodes at gamma 1, seed 5 neither
    # (compiled backend; test_reinforce_mixed)
    reinforce.train(1.0, [4, 5], TrainParams(workers=1, max_episodes=270, stop="none"), tmp_path / "run")
    got = sensitivity.evaluate_snapshots(tmp_path / "run", 20, 0)
    assert set(got["ema"]) == {"4"} and set(got["gym"]) == {"4"} and got["perfect-100"] == {}
    from cpreplicate.engine.policy import load_policy
    from cpreplicate.engine.trials import evaluate_policy

    ref = evaluate_policy(load_policy(tmp_path / "run/seed-4/policy-ema.pt"), 20, "sample", 0, 4)
    assert got["ema"]["4"] == [int(x) for x in np.asarray(ref)]


@pytest.mark.parametrize(
    "args, needles",
    [
        (["sensitivity", "--seeds", "1"], ["--seeds", "greater than or equal to 2"]),
        (["sensitivity", "--max-episodes", "0"], ["--max-episodes", "greater than or equal to 1"]),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_usage_error(CliRunner().invoke(app, args), *needles)
    assert not (tmp_path / "data").exists()


def test_a_sweep_of_an_unknown_cell_is_refused():
    with pytest.raises(ValueError, match="'nope' is not in cells"):
        SensitivityParams(sweep=["nope"])
    with pytest.raises(ValueError, match="'nope' is not in cells"):
        SensitivityParams(control="nope")
    assert SensitivityParams(control=None).control is None


@pytest.mark.slow
def test_identical_runs_train_once_and_are_copied(tmp_path, monkeypatch):
    """At gamma = 1 a scale-matched cell is its unscaled twin: it trains once."""
    twin = CellParams(describe="scaled", optimizer="sgd", lr="pilot", normalize_returns=False, scale_lr=True)
    p = TINY.model_copy(update={"sensitivity": TINY.sensitivity.model_copy(
        update={"cells": {**TINY.sensitivity.cells, "sgd-scaled": twin}, "sweep": ["default", "sgd-scaled"]})})
    trained = []
    real = reinforce.train_many

    def counting(runs, *args, **kwargs):
        trained.extend(f"{r.out.parent.name}/{r.out.name}" for r in runs)
        return real(runs, *args, **kwargs)

    monkeypatch.setattr(reinforce, "train_many", counting)
    sensitivity.run_study(p, tmp_path / "s", PUBLISHED, None, 0.95)
    assert "sgd-scaled/gamma-1.0" not in trained and "sgd/gamma-1.0" in trained
    assert "sgd-scaled/gamma-0.5" in trained  # the scale differs there
    runs = tmp_path / "s" / "runs"
    assert _files(runs / "sgd-scaled/gamma-1.0") == _files(runs / "sgd/gamma-1.0")


@pytest.mark.parametrize("phase", ["evaluate_snapshots", "score_study"])
def test_a_signal_during_evaluation_or_scoring_ends_the_study_at_once(phase, tmp_path, monkeypatch):
    """Issue 19: those phases poll no flag; a signal there used to be recorded and ignored,
    and the study exited 0."""
    import time

    from cpreplicate.signals import StageInterrupted

    def slow(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)
        time.sleep(20)
        raise AssertionError("the signal was ignored")

    monkeypatch.setattr(sensitivity, phase, slow)
    started = time.monotonic()
    with pytest.raises(StageInterrupted, match="interrupted while (evaluating round 1|scoring)") as info:
        sensitivity.run_study(TINY, tmp_path / "s", PUBLISHED, None, 0.95)
    assert info.value.exit_code == 130 and time.monotonic() - started < 60
    assert work_dir(tmp_path / "s").is_dir() and not (tmp_path / "s").exists()


def test_progress_never_prints_a_line_twice():
    """A block of episodes, or a second group, can report the same state again: the
    plain progress (no terminal) says each line once."""
    from cpreplicate.engine.reinforce import Progress

    lines: list[str] = []
    report = sensitivity._echo(lines.append)
    for episode, active in ((999, 5), (1000, 5), (1000, 5), (1000, 4), (2000, 0), (2000, 0)):
        report(Progress(episode=episode, max_episodes=10000, active=active, solved=0, total=5, recent_mean=0.0))
    assert lines == ["episode 1000/10000, still learning 5 of 5", "episode 1000/10000, still learning 4 of 5",
                     "episode 2000/10000, still learning 0 of 5"]
