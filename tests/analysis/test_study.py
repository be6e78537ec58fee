"""The sensitivity study's analysis: scores, verdicts, bootstrap, best cell, schema, paragraph."""

from __future__ import annotations

import json
import math

import pytest

from conftest import REPO
from cpreplicate.dataio import formats
from cpreplicate.analysis import study
from cpreplicate.analysis.loading import load_published
from cpreplicate.analysis.verdict import LABELS
from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.dataio.formats import Label
from study_synth import DEFAULT, cell
from study_synth import study as make_study

PUBLISHED = load_published(REPO / "paper" / "published.yaml")
TIMING = {"seconds_per_step": 1e-4}
N1 = 80  # gamma-1 seeds per cell of the module's study
B = 200  # fewer resamples than the default keeps the tests fast; the logic is the same


def _rule(scores: dict, name: str, rule: str = "gym") -> dict:
    c = next(c for c in scores["cells"] if c["name"] == name)
    return next(r for r in c["rules"] if r["rule"] == rule)


def _verdict(scores: dict, name: str, claim: str, rule: str = "gym") -> str:
    return next(v["verdict"] for v in _rule(scores, name, rule)["verdicts"] if v["claim"] == claim)


@pytest.fixture(scope="module")
def scores() -> dict:
    near = int(PUBLISHED.claim("reinforce-train-episodes").value)
    # 80 seeds at gamma = 1: with fewer than 72 an outcome share, and with fewer than 39 a rank p,
    # could not have said contradicted, so every single-run verdict would be undetermined
    st = make_study(default=cell("default", DEFAULT, near - 100, swept=True, seeds=N1, swept_seeds=N1),
               raw=cell("raw", {**DEFAULT, "normalize_returns": False}, near // 10, seeds=N1),
               slow=cell("slow", {**DEFAULT, "lr": 1e-3}, None, perfect=False, seeds=N1))
    return study.score_study(st, PUBLISHED, TIMING, resamples=B)


def test_stopping_near_the_paper_scores_above_stopping_early(scores):
    near, early, never = (_rule(scores, n)["gamma1_score"] for n in ("default", "raw", "slow"))
    assert near > early > never
    assert 0.0 < _rule(scores, "default")["km_cdf"] < 1.0 == _rule(scores, "raw")["km_cdf"]  # raw stops before it
    assert scores["best"] == "default"
    assert _verdict(scores, "default", "reinforce-train-episodes") == "consistent"
    assert _verdict(scores, "raw", "reinforce-train-episodes") == "contradicted"  # 6,579 beyond all 80 that learned
    assert _verdict(scores, "default", "reinforce-eval-gamma1") == "consistent"  # stops near it, then perfect
    assert _verdict(scores, "raw", "reinforce-eval-gamma1") == "contradicted"  # perfect, but far from 6,579: 0 of 80
    row = next(v for v in _rule(scores, "raw")["verdicts"] if v["claim"] == "reinforce-eval-gamma1")
    assert "at most 0 of 80 seeds" in row["detect"]


def test_smoothing_keeps_unseen_outcomes_finite(scores):
    t = _rule(scores, "slow")["terms"]  # never fires, never perfect: k = 0 for both terms
    assert t["stop_near_published"] == t["perfect_eval"] == pytest.approx(math.log(0.5 / (N1 + 1)))
    assert all(math.isfinite(_rule(scores, c["name"], r)["gamma1_score"]) for c in scores["cells"] for r in STOP_RULES)
    assert study.smoothed(0, 20) > 0 and study.smoothed(20, 20) < 1


def test_swept_cell_gets_the_gamma_claims_and_unswept_cells_say_not_run(scores):
    assert _verdict(scores, "default", "gamma1-fastest") == "confirmed"
    assert _verdict(scores, "default", "gamma-ordering-episodes") == "confirmed"
    assert _verdict(scores, "default", "gamma025-never-perfect") == "consistent"  # 80 of 80: 80 seeds could say rare
    assert _verdict(scores, "default", "low-gamma-fails") == "confirmed"
    # one draw per gamma: gamma-1 seeds spread over 790 episodes, the gammas step by 300, so gamma 1
    # (first in every seed) is fastest with one draw each more often than not, but not always
    assert 0.5 < _rule(scores, "default")["win_probability"] < 1.0
    assert _rule(scores, "default")["full_score"] is not None
    for claim in ("gamma1-fastest", "gamma-ordering-episodes", "gamma01-never-balances"):
        assert _verdict(scores, "raw", claim) == "not tested"
    assert _rule(scores, "raw")["full_score"] is None and _rule(scores, "raw")["full_ci"] is None
    assert {(e["cell"], e["rule"]) for e in scores["ordering"]["confirmed"]} == {("default", r) for r in STOP_RULES}


def test_gamma1_not_fastest_is_contradicted():
    # stops shrink below gamma = 1 (negative step): lower gammas are faster
    st = make_study(default=cell("default", DEFAULT, 3000, swept=True, step=-300))
    sc = study.score_study(st, PUBLISHED, None, resamples=50)
    assert _verdict(sc, "default", "gamma1-fastest") == "contradicted"
    assert _rule(sc, "default")["win_probability"] == 0.0
    assert _verdict(sc, "default", "reinforce-train-minutes") == "not tested"  # no reference timing


def test_holds_and_hinges(scores):
    holds = {h["claim"]: h for h in scores["holds"]}
    assert holds["gamma1-fastest"]["everywhere"] and holds["gamma1-fastest"]["cells_run"] == 1
    assert not holds["reinforce-eval-gamma1"]["everywhere"]  # the slow cell never evaluates perfectly
    hinge = {(h["claim"], h["cell"], h["choice"]) for h in scores["hinges"]}
    assert ("reinforce-train-episodes", "raw", "normalize_returns") in hinge
    assert ("reinforce-eval-gamma1", "slow", "lr") in hinge
    assert study.differing({"a": 1, "b": 2}, {"a": 1, "b": 3, "c": 0}) == ["b", "c"]


def test_bootstrap_is_deterministic_and_intervals_cover_the_estimate():
    near = make_study(a=cell("a", DEFAULT, 6000, seeds=20), b=cell("b", {**DEFAULT, "lr": 1e-3}, 8100, seeds=20))
    first = study.score_study(near, PUBLISHED, TIMING, resamples=100)
    assert first == study.score_study(near, PUBLISHED, TIMING, resamples=100)
    for c in first["cells"]:
        for r in c["rules"]:
            lo, hi = r["gamma1_ci"]
            assert lo <= hi
    # a cell whose seeds straddle the band edge: its interval has width
    lo, hi = _rule(first, "b")["gamma1_ci"]
    assert lo < hi
    shares = [r["top_share"] for c in first["cells"] for r in c["rules"]]
    assert sum(shares) == pytest.approx(1.0)


def test_best_cell_on_gamma1_only_studies_and_on_scores(scores):
    st = make_study(early=cell("early", DEFAULT, 600), near=cell("near", DEFAULT, 6400), also=cell("also", DEFAULT, 6400))
    assert study.best_cell(st, PUBLISHED) == "near"  # ties go to the earlier cell
    with pytest.raises(ValueError, match="needs the published claims"):
        study.best_cell(st)
    assert study.best_cell(scores) == scores["best"] == "default"


def test_scores_file_round_trip(scores, tmp_path):
    path = study.write_scores(tmp_path / "sensitivity" / formats.SCORES_NAME, scores)
    back = formats.load(formats.SensitivityScores, path)
    assert back.model_dump(mode="json") == scores
    assert json.loads(path.read_text())["claims"] == list(study.CLAIMS)
    bad = json.loads(path.read_text())
    bad["cells"][0]["rules"][0]["verdicts"][0]["verdict"] = "maybe"
    with pytest.raises(Exception, match="verdict"):
        formats.validate(formats.SensitivityScores, bad, "x")
    bad = json.loads(path.read_text())
    bad["best"] = "no-such-cell"
    with pytest.raises(Exception, match="not a cell"):
        formats.validate(formats.SensitivityScores, bad, "x")
    assert set(formats.SCORE_VERDICTS) == set(LABELS) and Label.NOT_RUN not in formats.SCORE_VERDICTS


def test_paragraph_numbers_come_from_the_scores(scores):
    text = study.explain_paragraph(scores)
    assert "|" not in text and "\n" not in text
    best = _rule(scores, "default")
    assert f"{best['gamma1_score']:.2f}" in text and "default" in text
    changed = json.loads(json.dumps(scores))
    for r in next(c for c in changed["cells"] if c["name"] == "default")["rules"]:
        r["gamma1_score"], r["gamma1_ci"] = -1.23, [-4.56, -0.78]
    other = study.explain_paragraph(changed)
    assert "-1.23" in other and "-4.56 to -0.78" in other and "-1.23" not in text
    assert f"{len(scores['cells'])} training cells" in text
    # the swept cell's full score, and the counts of the ordering, are there too
    assert f"{best['full_score']:.2f}" in text
    assert f"{len(scores['ordering']['confirmed'])} confirmed" in text
    # an older scores.json, written with other words, still reads: the paragraph names its keys
    old = json.loads(json.dumps(scores))
    old["ordering"] = {"reproduced": [], "not_reproduced": [], "inconclusive": old["ordering"]["confirmed"]}
    assert f"{len(scores['ordering']['confirmed'])} inconclusive" in study.explain_paragraph(old)
