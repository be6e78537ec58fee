"""Issue 22: figures and report never replace results with less. A missing input is one
line, exit 2 and nothing written; --allow-partial draws what is there, and a partial report
marks every claim without data "not tested" and says so at the top."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import assert_usage_error, leader_curve, write_leader_config
from cpreplicate.cli import app
from cpreplicate.dataio.config import Params, load_params
from cpreplicate.errors import BadInput
from cpreplicate.stages.figures import needed_inputs, render_figures
from cpreplicate.stages.report import render_report, report_inputs
from cpreplicate.dataio.rundata import RunData, missing_inputs

runner = CliRunner()


def tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _params(tmp_path: Path, gammas=(1.0, 0.5, 0.1), leader: bool = False) -> Path:
    p = tmp_path / "params.yaml"
    lead = "leader:\n  configs: [leaderboard]\n  reference_seeds: 0\n" if leader else ""
    p.write_text(f"train:\n  gammas: [{', '.join(map(repr, gammas))}]\n{lead}")
    return p


# --- what counts as missing ------------------------------------------------------------------
def test_missing_inputs_names_each_absent_part(synthetic_data):
    missing = missing_inputs(synthetic_data, [1.0, 0.25, 0.1], controllers=["paper", "pid"],
                             leader_configs=["zoo"], evaluations=True, baseline_metrics=True, sensitivity=True)
    assert [m.what for m in missing] == [
        "no training data for gamma 0.25", "no evaluation for gamma 0.25", "no evaluation for gamma 0.1",
        "no baseline for controller pid", "no leader data for zoo", "no sensitivity scores"]
    assert missing[0].path == synthetic_data / "train" / "gamma-0.25" / "summary.json"


def test_complete_inputs_are_not_missing(synthetic_data, tmp_path):
    """With every input the params call for (presence is what is checked), nothing is missing."""
    write_leader_config(synthetic_data, "leaderboard", {0: leader_curve(None, 20)}, {0: 1.0}, budget=200)
    (synthetic_data / "sensitivity").mkdir()
    (synthetic_data / "sensitivity" / "scores.json").write_text("{}")
    params = load_params(_params(tmp_path, gammas=(1.0, 0.5), leader=True))
    assert needed_inputs(synthetic_data, [1.0, 0.5], params) == []
    # the performance profile draws each gamma's evaluation: 0.1 has none
    assert [m.what for m in needed_inputs(synthetic_data, [1.0, 0.5, 0.1], params)] == ["no evaluation for gamma 0.1"]
    paper = tmp_path / "paper"
    (paper / "figures").mkdir(parents=True)
    (paper / "figures" / "manifest.json").write_text("{}")
    timing = tmp_path / "timing.json"
    timing.write_text("{}")
    assert report_inputs(synthetic_data, paper, params, [1.0, 0.5], timing) == []  # 0.1 has no evaluation
    assert [str(m.path) for m in report_inputs(synthetic_data, paper, params, [0.1], tmp_path / "t.json")] == [
        str(synthetic_data / "eval" / "gamma-0.1.json"), str(tmp_path / "t.json")]


def test_run_data_restricted_to_gammas(synthetic_data):
    run = RunData(synthetic_data, [1.0, 0.1])
    assert run.gammas() == [1.0, 0.1]
    assert run.summary(0.5) is None and run.curves(0.5) is None and run.evaluation(0.5) is None
    assert run.summary(1.0) is not None and RunData(synthetic_data).summary(0.5) is not None


# --- figures ------------------------------------------------------------------------------------
def test_figures_refuse_a_missing_input_in_one_line(synthetic_data, tmp_path):
    before = tree(synthetic_data)
    out = tmp_path / "figs"
    r = runner.invoke(app, ["figures", "--data-dir", str(synthetic_data), "--out", str(out),
                            "--params", str(_params(tmp_path, gammas=(1.0, 0.25)))])
    assert_usage_error(r, "figures:", "no training data for gamma 0.25", "no leader data for leaderboard",
                       "--allow-partial")
    assert not out.exists() and tree(synthetic_data) == before  # nothing written, no directory left


def test_figures_refusal_leaves_earlier_figures_alone(synthetic_data, tmp_path):
    out = tmp_path / "figures"
    out.mkdir()
    (out / "figure4.png").write_bytes(b"the committed figure")
    with pytest.raises(BadInput, match=r"figures: \d+ inputs missing: no training data for gamma 0\.99 .*--allow-partial"):
        render_figures(synthetic_data, out, params=Params())
    assert tree(out) == {"figure4.png": b"the committed figure"}


# --- report -------------------------------------------------------------------------------------
def test_report_refuses_a_missing_input_in_one_line(synthetic_data, paper_dir, tmp_path):
    (paper_dir / "report.md").write_text("committed")
    r = runner.invoke(app, ["report", "--data-dir", str(synthetic_data), "--paper-dir", str(paper_dir),
                            "--params", str(_params(tmp_path))])
    assert_usage_error(r, "report:", "no evaluation for gamma 0.1", "--allow-partial", "not tested")
    assert (paper_dir / "report.md").read_text() == "committed" and not (paper_dir / "report.tex").exists()


def test_a_report_on_fewer_gammas_says_which_claims_it_leaves_untested(synthetic_data, paper_dir, monkeypatch):
    """Every input the params (or --gammas) call for present (as if): the report is written,
    without --allow-partial, and says at the top which claims have no data."""
    from cpreplicate.stages import report

    monkeypatch.setattr(report, "report_inputs", lambda *a, **k: [])
    md, *_ = render_report(synthetic_data, paper_dir, None, gammas=[1.0, 0.5])
    banner = next(ln for ln in md.read_text().split("\n## ", 1)[0].splitlines() if ln.startswith("**Partial report.**"))
    assert "gamma01-never-balances" in banner and "--allow-partial" not in banner  # nothing missing, fewer gammas
    assert _verdicts(md.read_text())["gamma01-never-balances"][1] == "not tested"


def _verdicts(md: str) -> dict[str, tuple[str, str]]:
    """The results table (every claim, published and ours): id -> (ours, verdict)."""
    lines = md.split("### Published and reproduced", 1)[1].split("\n#", 1)[0].splitlines()
    rows = [[c.strip() for c in re.split(r"(?<!\\)\|", ln)[1:-1]] for ln in lines if ln.startswith("|")]
    head = rows[0]
    return {re.match(r"`([^`]+)`", r[head.index("Claim")]).group(1): (r[head.index("Ours")],
                                                                      r[head.index("Verdict")]) for r in rows[2:]}


def test_a_partial_report_marks_claims_without_data_and_says_so(synthetic_data, paper_dir, tmp_path):
    """The fixture: gammas 1.0, 0.5 and 0.1 (0.1 without evaluation), no leader runs, no
    sensitivity scores, no figures."""
    r = runner.invoke(app, ["report", "--data-dir", str(synthetic_data), "--paper-dir", str(paper_dir),
                            "--params", str(_params(tmp_path, gammas=(1.0, 0.5, 0.25, 0.1))), "--allow-partial"])
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[:2] == [f"wrote {paper_dir / 'report.md'}", f"wrote {paper_dir / 'report.tex'}"]
    assert r.stdout.splitlines()[-1] == f"wrote {paper_dir / 'metrics' / 'tally.json'}"
    md = (paper_dir / "report.md").read_text()
    top = md.split("\n## ", 1)[0]
    banner = next(ln for ln in top.splitlines() if ln.startswith("**Partial report.** Written with --allow-partial"))
    for needle in ("no training data for gamma 0.25", "no evaluation for gamma 0.1", "no leader data for leaderboard",
                   "no sensitivity scores", "no figures", "gamma025-never-perfect", "leaderboard-episodes"):
        assert needle in banner, needle
    verdicts = _verdicts(md)
    untested = {cid for cid, (rep, v) in verdicts.items() if rep == "not run"}
    assert untested and {cid for cid, (_, v) in verdicts.items() if v == "not tested" and cid in untested} == untested
    assert all(v == "not tested" for cid, (_, v) in verdicts.items() if cid in untested)
    assert verdicts["gamma-ordering-episodes"][1] != "not tested"  # the data present still decide it
    assert f"{len(untested)} claims have no data" in banner
    summary = md.split("\n## Summary", 1)[1].split("\n## ", 1)[0]  # the summary gives each its word too
    assert all(re.search(rf"\(`{re.escape(cid)}`\)\. \| not tested \|", summary) for cid in untested)
    tex = (paper_dir / "report.tex").read_text()
    head = tex.split(r"\section{", 1)[0]
    assert r"\textbf{Partial report.}" in head and "gamma025-never-perfect" in head
    assert r"-{}-allow-partial" in head  # two hyphens in print, not an en dash


def test_report_gammas_picks_the_sweep(synthetic_data, paper_dir, tmp_path):
    md, *_ = render_report(synthetic_data, paper_dir, None, gammas=[1.0, 0.5], allow_partial=True)
    training = md.read_text().split("### Training", 1)[1].split("\n#", 1)[0]
    gammas = [ln.split("|")[1].strip() for ln in training.splitlines() if re.match(r"\| [0-9.]+ \|", ln)]
    assert gammas == ["1.0", "0.5"]
    assert _verdicts(md.read_text())["gamma01-never-balances"][1] == "not tested"
