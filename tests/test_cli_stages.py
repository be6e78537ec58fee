"""Issue 22: stages that take the runs that exist, write only where told, and say what
they did (figures on a subset of gammas, evaluate --train-dir, train's progress lines)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from typer.testing import CliRunner

from cpreplicate.engine.backprop import PARAM_SHAPES
from cpreplicate.cli import _Reporter, _solved_median, _start_line, app

from conftest import assert_usage_error

runner = CliRunner()
CLI = str(Path(sys.executable).parent / "cpreplicate")


def run(*args: str, cwd: Path | None = None):
    if cwd is None:
        return runner.invoke(app, list(args))
    old = os.getcwd()
    os.chdir(cwd)
    try:
        return runner.invoke(app, list(args))
    finally:
        os.chdir(old)


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# --- figures -----------------------------------------------------------------------------
@pytest.mark.slow
def test_figures_draw_a_subset_of_gammas_and_name_the_absent(synthetic_data, tmp_path):
    """The fixture has gammas 1.0, 0.5, 0.1 of params.yaml's eight: before, figures refused
    (train/gamma-0.99/curves.csv not found)."""
    before = tree(synthetic_data)
    out = tmp_path / "figs"
    r = run("figures", "--data-dir", str(synthetic_data), "--out-dir", str(out), "--params", str(_params(tmp_path)),
            "--allow-partial")
    assert r.exit_code == 0, r.output
    assert "--allow-partial: drawing without" in r.stderr and "gamma 0.99" in r.stderr and "gamma 0.25" in r.stderr
    assert tree(synthetic_data) == before  # nothing written into the input directory (no plots/)
    images = [p for p in out.iterdir() if p.suffix in (".png", ".pdf")]
    assert f"wrote {len(images)} figure files ({len(images) // 2} figures, PNG and PDF)" in r.stdout
    csvs = sorted(p.name for p in (out / "plots").iterdir())
    assert csvs == ["gamma-0.1.csv", "gamma-0.5.csv", "gamma-1.0.csv", "solved.csv"]
    assert f"wrote 4 CSV files for dvc plots (learning curves, solved shares) to {out / 'plots'}" in r.stdout


def _params(tmp_path: Path) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text("train:\n  gammas: [1.0, 0.99, 0.5, 0.25, 0.1]\n")
    return p


@pytest.mark.slow
def test_figures_plots_dir_and_gammas(synthetic_data, tmp_path):
    r = run("figures", "--data-dir", str(synthetic_data), "--out-dir", str(tmp_path / "f"),
            "--plots-dir", str(tmp_path / "p"), "--gammas", "1.0,0.5", "--allow-partial")  # no leader data
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["gamma-0.5.csv", "gamma-1.0.csv", "solved.csv"]
    assert not (tmp_path / "f" / "plots").exists() and "gamma" not in r.stderr  # only the gammas asked for


@pytest.mark.parametrize("spec, needles", [
    ("1.0,0.99", ["--gammas '1.0,0.99'", "0.99", "present: 1.0, 0.5, 0.1"]),
    ("1.0,x", ["'x' is not a number", "in [0, 1]"]),
    ("1.5", ["1.5 is outside [0, 1]"]),
    ("1.0,1", ["1.0 appears twice"]),
])
def test_figures_bad_gammas_are_one_line(synthetic_data, tmp_path, spec, needles):
    r = run("figures", "--data-dir", str(synthetic_data), "--out-dir", str(tmp_path / "f"), "--gammas", spec)
    assert_usage_error(r, *needles)
    assert not (tmp_path / "f").exists()


# --- evaluate --train-dir ------------------------------------------------------------------
def _run_dir(make_data, gamma: float = 0.5, seeds=(0, 1), balancing: bool = False) -> Path:
    """A training run (synthetic summary and curves) with small real policies: random ones
    (episodes of ~10-60 steps), or ones that balance the pole for all 200 steps."""
    d = make_data(seeds=seeds, learn_at={gamma: 40}) / "train" / f"gamma-{gamma!r}"
    g = torch.Generator().manual_seed(0)
    for s in seeds:
        sd = {k: 0.1 * torch.randn(shape, generator=g) for k, shape in PARAM_SHAPES.items()}
        if balancing:  # push towards the side the pole falls to
            sd = {k: torch.zeros(shape) for k, shape in PARAM_SHAPES.items()}
            k = torch.tensor([0.1, 0.5, 10.0, 2.0])
            sd["0.weight"][0], sd["0.weight"][1] = k, -k
            sd["2.weight"][1, 0], sd["2.weight"][1, 1] = 20.0, -20.0
        (d / f"seed-{s}").mkdir(parents=True, exist_ok=True)
        torch.save(sd, d / f"seed-{s}" / "policy.pt")
    return d


def test_evaluate_train_dir_reads_gamma_from_summary(make_data, tmp_path):
    d = _run_dir(make_data)
    r = run("evaluate", "--train-dir", str(d), "--trials", "2", cwd=tmp_path)
    assert r.exit_code == 0, r.output
    out = tmp_path / "data" / "eval" / "gamma-0.5.json"
    assert json.loads(out.read_text())["gamma"] == 0.5
    assert "gamma=0.5 [sample]" in r.stdout and f"wrote {Path('data/eval/gamma-0.5.json')}" in r.stdout


def test_evaluate_train_dir_refuses_a_contradicting_gamma(make_data, tmp_path):
    d = _run_dir(make_data)
    r = run("evaluate", "--train-dir", str(d), "--gamma", "0.9", "--out", str(tmp_path / "e.json"))
    assert_usage_error(r, "--gamma 0.9", "summary.json", "0.5")
    assert not (tmp_path / "e.json").exists()
    r = run("evaluate", "--train-dir", str(d), "--gamma", "0.5", "--trials", "2", "--out", str(tmp_path / "e.json"))
    assert r.exit_code == 0 and f"wrote {tmp_path / 'e.json'}" in r.stdout


def test_evaluate_without_a_run_names_the_choices():
    assert_usage_error(run("evaluate"), "--gamma", "--policy", "--train-dir")


# --- train's progress ----------------------------------------------------------------------
def _p(episode, active=4, chunk=0, chunks=1, solved=0, resumed=None):
    return SimpleNamespace(episode=episode, max_episodes=100, active=active, solved=solved, total=4,
                           recent_mean=50.0, chunk=chunk, chunks=chunks, resumed=resumed)


def test_plain_progress_never_prints_a_line_twice(capsys):
    """Worker processes report the earliest shard's episode, so one episode is reported
    again and again: before, each report on a 5% mark (and each at the end) was a line."""
    rep = _Reporter("gamma=1.0 x4 seeds", 100)
    assert rep.bar is None  # pytest's stderr is no terminal
    for e in (5, 5, 5, 6, 10, 10, 11, 100):
        rep(_p(e, active=0 if e == 100 else 4))
    rep(_p(100, active=0))
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == len(set(lines)) == 3, lines  # episodes 5, 10 and 100
    assert "mean EMA length  50.0" in lines[0] and "4 learning" in lines[0]


def test_resume_says_from_which_episode(capsys):
    """The episode comes from the checkpoint (Progress.resumed), not from the first report:
    the compiled backend reports once a block, so that is no longer the episode after."""
    rep = _Reporter("gamma=1.0 x4 seeds", 100, resuming=True)
    rep(_p(64, resumed=40))
    rep(_p(100, resumed=40))
    err = capsys.readouterr().err
    assert err.count("resuming from episode 40") == 1


def test_the_clis_median_says_it_is_over_the_solved_seeds():
    assert _solved_median([]) == ""
    assert _solved_median([100, 340, 500]) == " (median of the 3 that solved: 340 episodes before solve)"


@pytest.mark.slow
def test_a_wait_before_the_first_episode_is_explained_once(capsys):
    """The bar sat at 0 for seconds (kernels compiling, workers starting) with no word."""
    with _Reporter("gamma=1.0 x4 seeds", 100, start_line="compiling kernels, starting 2 workers",
                   start_seconds=0.05) as rep:
        time.sleep(0.3)
        rep(_p(1))
    assert capsys.readouterr().err.splitlines()[0] == "compiling kernels, starting 2 workers"
    with _Reporter("gamma=1.0 x4 seeds", 100, start_line="compiling", start_seconds=0.2) as rep:
        rep(_p(1))  # a run that starts at once needs no explanation
        time.sleep(0.4)
    assert "compiling" not in capsys.readouterr().err
    with pytest.raises(RuntimeError), _Reporter("x", 100, start_line="compiling", start_seconds=0.2):
        raise RuntimeError("a refused checkpoint: its one-line error alone")
    time.sleep(0.4)
    assert capsys.readouterr().err == ""


def test_the_start_line_names_the_workers_and_a_resume():
    from cpreplicate.dataio.config import TrainParams

    line = _start_line("gamma=1.0 x40 seeds", 40, TrainParams(workers=2), Path("data/train/.gamma-1.0.ckpt"))
    assert "resuming the interrupted run in data/train/.gamma-1.0.ckpt" in line
    assert "compiling kernels, starting up to 2 worker processes" in line
    assert "in this process" in _start_line("x", 1, TrainParams())


@pytest.mark.slow
def test_train_says_what_it_kept_and_where_it_resumes(tmp_path):
    out = tmp_path / "run"
    cmd = [CLI, "train", "--gamma", "0.9", "--seeds", "0-1", "--max-episodes", "4000", "--stop", "none",
           "--checkpoint-every", "20", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:  # the first progress line: training is under way
        if "episode" in line:
            break
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    [stop] = [ln for ln in err.splitlines() if "interrupted" in ln]
    assert stop.startswith("train: interrupted at episode") and "checkpoint saved to" in stop
    episode = int(stop.split("episode ")[1].split(";")[0])
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resuming from episode {episode}" in r.stderr
    assert "median" not in r.stdout or "that solved" in r.stdout


@pytest.mark.slow
def test_evaluate_interrupted_says_nothing_was_written(make_data, tmp_path):
    d = _run_dir(make_data, seeds=(0, 1, 2, 3), balancing=True)  # 80,000 episodes of 200 steps: ~15 s
    out = tmp_path / "e.json"
    proc = subprocess.Popen([CLI, "evaluate", "--train-dir", str(d), "--trials", "10000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)  # past the imports (~4 s), inside the evaluation
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == ("evaluate interrupted by SIGINT; nothing was written (the output is "
                                            "written only when every policy is evaluated)")
    assert not out.exists()


def test_the_bar_is_on_stderr_with_an_eta(monkeypatch):
    """On a terminal: rich's bar went to stdout (rich's default console), among the results."""
    from rich.progress import TimeRemainingColumn

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    rep = _Reporter("gamma=1.0 x4 seeds", 100)
    assert rep.bar is not None and rep.bar.console.stderr
    assert any(isinstance(c, TimeRemainingColumn) for c in rep.bar.columns)
