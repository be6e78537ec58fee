"""The baseline stage: env seeds, the episode loop, output files and input validation."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cpreplicate.stages import baseline
from cpreplicate.stages.baseline import derive_env_seed, run_baseline, run_episodes, summary_line
from cpreplicate.errors import BadInput

METRIC_KEYS = {
    "controller", "trials", "seed", "mean", "std", "min", "max", "perfect_fraction", "gym_error", "solved",
}


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("paper")
    return run_baseline("paper", trials=100, seed=0, out=out), out


def read_returns(out: Path) -> list[dict]:
    with open(out / "returns.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_derive_env_seed_formula_and_determinism() -> None:
    assert derive_env_seed(0, 0) == int(np.random.SeedSequence([0, 0]).generate_state(1)[0])
    assert derive_env_seed(3, 7) == derive_env_seed(3, 7)
    assert type(derive_env_seed(1, 2)) is int
    assert 0 <= derive_env_seed(123, 456) < 2**32


def test_env_seeds_distinct_across_seeds_and_trials() -> None:
    seeds = [derive_env_seed(s, i) for s in range(20) for i in range(500)]
    assert len(set(seeds)) == len(seeds)
    assert derive_env_seed(0, 1) != derive_env_seed(1, 0)


def test_run_episodes_basics() -> None:
    assert run_episodes(lambda obs: 0, []) == []
    always_left = run_episodes(lambda obs: 0, [1, 2, 3])
    assert len(always_left) == 3 and all(1 <= r < 30 for r in always_left)
    seen = []

    def spy(obs):
        seen.append(obs)
        return 1

    run_episodes(spy, [5])
    assert seen[0].shape == (4,)
    # Same env seed -> same initial observation and the same return.
    assert run_episodes(lambda obs: 1, [9, 9]) == run_episodes(lambda obs: 1, [9, 9])[::-1]


def test_paper_baseline_lands_near_published_number(paper_run) -> None:
    m, _ = paper_run
    # Published: 193.17 +- 12.90. Measured here (gymnasium 1.x, these seeds): ~193 +- 13.
    assert 150 <= m["mean"] < 200
    assert 0 < m["perfect_fraction"] < 1  # not all 200: the rule lets the cart drift off
    assert 5 <= m["std"] <= 25
    assert m["max"] == 200 and m["min"] < 200


def test_same_seed_gives_identical_returns(paper_run, tmp_path) -> None:
    _, out = paper_run
    again = run_baseline("paper", trials=100, seed=0, out=tmp_path)
    assert (tmp_path / "returns.csv").read_bytes() == (out / "returns.csv").read_bytes()
    assert (tmp_path / "metrics.json").read_bytes() == (out / "metrics.json").read_bytes()
    assert again == paper_run[0]


def test_returns_csv_format(paper_run) -> None:
    _, out = paper_run
    text = (out / "returns.csv").read_text()
    assert text.splitlines()[0] == "trial,env_seed,return"
    rows = read_returns(out)
    assert [int(r["trial"]) for r in rows] == list(range(100))
    assert [int(r["env_seed"]) for r in rows] == [derive_env_seed(0, i) for i in range(100)]
    assert all(1 <= int(r["return"]) <= 200 for r in rows)
    assert all(r["return"] == str(int(r["return"])) for r in rows)


def test_metrics_json_values(paper_run) -> None:
    m, out = paper_run
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk == m
    assert set(m) == METRIC_KEYS
    returns = np.array([int(r["return"]) for r in read_returns(out)])
    assert (m["controller"], m["trials"], m["seed"]) == ("paper", 100, 0)
    assert m["mean"] == pytest.approx(returns.mean(), abs=1e-12)
    assert m["std"] == pytest.approx(returns.std(ddof=0), abs=1e-12)
    assert m["std"] != pytest.approx(returns.std(ddof=1), abs=1e-9)
    assert m["gym_error"] == pytest.approx(m["std"] / 9, abs=1e-12)
    assert (m["min"], m["max"]) == (returns.min(), returns.max())
    assert m["perfect_fraction"] == pytest.approx(np.mean(returns == 200), abs=1e-12)
    assert m["solved"] is bool(m["mean"] >= 195)


def test_lqr_and_pole_and_cart_through_run_baseline(tmp_path) -> None:
    m = run_baseline("lqr", trials=10, seed=3, out=tmp_path / "lqr")
    assert m["mean"] == 200 and m["std"] == 0 and m["perfect_fraction"] == 1 and m["solved"] is True
    assert m["gym_error"] == 0
    m = run_baseline("pole-and-cart", trials=50, seed=1, out=tmp_path / "pc")
    assert 150 <= m["mean"] < 200 and m["controller"] == "pole-and-cart"
    assert len(read_returns(tmp_path / "pc")) == 50


def test_default_out_dir(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    run_baseline("lqr", trials=2)
    assert sorted(p.name for p in (tmp_path / "data" / "baseline" / "lqr").iterdir()) == ["metrics.json", "returns.csv"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"trials": 0}, "--trials 0 is not allowed; trials must be an integer >= 1"),
        ({"trials": -5}, "--trials -5 is not allowed; trials must be an integer >= 1"),
        ({"trials": 2.5}, "--trials 2.5 is not allowed; trials must be an integer >= 1"),
        ({"seed": -1}, "--seed -1 is not allowed; seed must be an integer >= 0"),
        ({"controller": "pid"}, "unknown controller 'pid'; allowed: paper, pole-and-cart, lqr"),
    ],
)
def test_bad_input_raises_and_writes_nothing(tmp_path, kwargs, message) -> None:
    out = tmp_path / "out"
    args = {"controller": "paper", "trials": 3, "seed": 0, "out": out} | kwargs
    with pytest.raises(BadInput) as exc:
        run_baseline(**args)
    assert str(exc.value) == message
    assert "\n" not in str(exc.value)
    assert not out.exists()


def test_nothing_written_if_an_episode_fails(tmp_path, monkeypatch) -> None:
    def boom(act, env_seeds):
        raise RuntimeError("episode crashed")

    monkeypatch.setattr(baseline, "run_episodes", boom)
    with pytest.raises(RuntimeError):
        run_baseline("paper", trials=3, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_summary_line() -> None:
    m = baseline.metrics_from_returns("paper", 4, 0, [200, 200, 180, 150])
    assert summary_line(m) == "paper: 182.5 ± 20.5 over 4 trials (perfect 50%, solved: no)"
    m = baseline.metrics_from_returns("lqr", 2, 0, [200, 200])
    assert summary_line(m) == "lqr: 200.0 ± 0.0 over 2 trials (perfect 100%, solved: yes)"
