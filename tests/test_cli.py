"""The CLI: one command per stage, thin wrappers, one-line errors with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cpreplicate import __version__
from cpreplicate.cli import app, parse_seeds
from cpreplicate.config import gamma_dirname
from cpreplicate.errors import BadInput

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, list(args))


def assert_usage_error(result, *needles: str) -> None:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def test_help_lists_one_command_per_stage_and_version():
    out = run("--help").output
    for cmd in ("baseline", "train", "evaluate", "figures", "report", "gradcheck"):
        assert cmd in out
    r = run("--version")
    assert r.exit_code == 0 and __version__ in r.output


def test_parse_seeds():
    assert parse_seeds("0-9") == list(range(10))
    assert parse_seeds("0,3,7") == [0, 3, 7]
    assert parse_seeds("0-2,5,1") == [0, 1, 2, 5]
    for bad in ("", "a", "1-", "-1", "3-1", "1,,2", "1.5"):
        with pytest.raises(BadInput, match="--seeds"):
            parse_seeds(bad)


def test_gamma_dir_names_follow_params_spelling():
    assert [gamma_dirname(g) for g in (1, 1.0, 0.99, 0.25, 0.1)] == [
        "gamma-1.0", "gamma-1.0", "gamma-0.99", "gamma-0.25", "gamma-0.1",
    ]  # fmt: skip


@pytest.mark.parametrize(
    "args, needles",
    [
        (["baseline", "--trials", "0"], ["--trials 0", ">= 1"]),
        (["baseline", "--seed", "-1"], ["--seed -1", ">= 0"]),
        (["baseline", "--controller", "pid"], ["'pid'", "paper, pole-and-cart, lqr"]),
        (["train", "--gamma", "1.5"], ["1.5", "[0, 1]"]),
        (["train", "--gamma", "-0.1"], ["-0.1", "[0, 1]"]),
        (["train", "--gamma", "1", "--lr", "0"], ["train.lr", "greater than 0"]),
        (["train", "--gamma", "1", "--seeds", "0-x"], ["--seeds '0-x'", "'0-9'"]),
        (["train", "--gamma", "1", "--max-episodes", "0"], ["train.max_episodes", "greater than or equal to 1"]),
        (["train", "--gamma", "1", "--stop", "never"], ["train.stop", "'gym', 'ema' or 'none'"]),
        (["evaluate", "--gamma", "0.33"], ["0.33", "train.gammas"]),
        (["evaluate", "--gamma", "1.0", "--trials", "0"], ["--trials 0", ">= 1"]),
        (["evaluate", "--policy", "nowhere/policy.pt"], ["nowhere/policy.pt", "does not exist"]),
        (["gradcheck", "--episodes", "0"], ["episodes", ">= 1"]),
    ],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(args, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert_usage_error(run(*args), *needles)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "yaml_text, needles",
    [
        ("train:\n  lr: fast\n", ["train.lr", "'fast'"]),
        ("train:\n  learning_rate: 0.1\n", ["unknown key", "train.learning_rate"]),
        ("evaluate:\n  trials: [1, 2]\n", ["evaluate.trials"]),
        ("train:\n  gammas: [1.0, 2.0]\n", ["train.gammas", "2.0"]),
        ("train: [\n", ["not valid YAML"]),
    ],
)
def test_bad_params_yaml_is_a_usage_error(yaml_text, needles, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("params.yaml").write_text(yaml_text)
    assert_usage_error(run("train", "--gamma", "1.0", "--max-episodes", "1"), "params.yaml", *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_baseline_command_prints_summary_and_writes_files(tmp_path):
    r = run("baseline", "--controller", "lqr", "--trials", "3", "--out", str(tmp_path / "b"))
    assert r.exit_code == 0
    assert r.stdout.startswith("lqr: 200.0 ± 0.0 over 3 trials")
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["trials"] == 3


def test_train_then_evaluate_commands(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = run("train", "--gamma", "0.99", "--seeds", "0,2", "--max-episodes", "5", "--stop", "none")
    assert r.exit_code == 0, r.output
    out = tmp_path / "data/train/gamma-0.99"
    assert sorted(p.name for p in out.iterdir()) == ["curves.csv", "seed-0", "seed-2", "summary.json", "timing.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"]["max_episodes"] == 5 and summary["params"]["stop"] == "none"
    r = run("evaluate", "--gamma", "0.99", "--trials", "2", "--mode", "greedy")
    assert r.exit_code == 0, r.output
    ev = json.loads((tmp_path / "data/eval/gamma-0.99.json").read_text())
    assert list(ev["modes"]) == ["greedy"] and sorted(ev["modes"]["greedy"]["per_seed"]) == ["0", "2"]
    r = run("evaluate", "--policy", str(out / "seed-2/policy.pt"), "--trials", "2")
    assert r.exit_code == 0 and "[sample]" in r.stdout and "[greedy]" in r.stdout


def test_malformed_policy_file_names_the_path(tmp_path):
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a torch file")
    assert_usage_error(run("evaluate", "--policy", str(bad)), str(bad), "not a readable")
