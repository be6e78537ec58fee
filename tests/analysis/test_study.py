"""The sensitivity study's analysis: shares, joint outcome, paired bootstrap, twins, noise
floor, winner and fresh seeds, holds / hinges by effect size, schema, paragraph."""

from __future__ import annotations

import json

import pytest
from scipy import stats as st

from conftest import REPO
from cpreplicate.dataio import formats
from cpreplicate.analysis import study
from cpreplicate.analysis.loading import load_published
from cpreplicate.analysis.verdict import LABELS
from cpreplicate.dataio.config import STOP_RULES
from cpreplicate.dataio.formats import Label
from study_synth import DEFAULT, cell, cell_run
from study_synth import study as make_study

PUBLISHED = load_published(REPO / "paper" / "published.yaml")
NEAR = int(PUBLISHED.claim("reinforce-train-episodes").value)
TIMING = {"seconds_per_step": 1e-4}
N1 = 80  # gamma-1 seeds per cell of the module's study
B = 200  # fewer resamples than the default keeps the tests fast; the logic is the same


def _rule(scores: dict, name: str, rule: str = "gym") -> dict:
    c = next(c for c in scores["cells"] if c["name"] == name)
    return next(r for r in c["rules"] if r["rule"] == rule)


def _cell(scores: dict, name: str) -> dict:
    return next(c for c in scores["cells"] if c["name"] == name)


def _verdict(scores: dict, name: str, claim: str, rule: str = "gym") -> str:
    return next(v["verdict"] for v in _rule(scores, name, rule)["verdicts"] if v["claim"] == claim)


def _near(name: str, choices: dict, n_near: int, seeds: int = 20, first: int = 0, **kw):
    """A gamma-1 cell whose first `n_near` seeds stop near the paper's count, the rest at a
    sixth of it; every seed then evaluates perfectly, so `n_near` seeds show the paper's run."""
    return cell(name, choices, None, stops={s: NEAR if s < first + n_near else NEAR // 6 for s in range(first, first + seeds)},
                **kw)


@pytest.fixture(scope="module")
def scores() -> dict:
    # 80 seeds at gamma = 1: with fewer than 72 an outcome share, and with fewer than 39 a rank p,
    # could not have said contradicted, so every single-run verdict would be undetermined
    st_ = make_study(default=cell("default", DEFAULT, NEAR - 100, swept=True, seeds=N1, swept_seeds=N1),
                     raw=cell("raw", {**DEFAULT, "normalize_returns": False}, NEAR // 10, seeds=N1),
                     slow=cell("slow", {**DEFAULT, "lr": 1e-3}, None, perfect=False, seeds=N1))
    return study.score_study(st_, PUBLISHED, TIMING, resamples=B)


def test_stopping_near_the_paper_scores_above_stopping_early(scores):
    near, early, never = (_rule(scores, n)["gamma1_score"] for n in ("default", "raw", "slow"))
    assert near == 1.0 and early == never == 0.0
    assert 0.0 < _rule(scores, "default")["km_cdf"] < 1.0 == _rule(scores, "raw")["km_cdf"]  # raw stops before it
    assert scores["best"] == scores["winner"]["cell"] == "default"
    assert _verdict(scores, "default", "reinforce-train-episodes") == "consistent"
    assert _verdict(scores, "raw", "reinforce-train-episodes") == "contradicted"  # 6,579 beyond all 80 that learned
    assert _verdict(scores, "default", "reinforce-eval-gamma1") == "consistent"  # stops near it, then perfect
    assert _verdict(scores, "raw", "reinforce-eval-gamma1") == "contradicted"  # perfect, but far from 6,579: 0 of 80
    row = next(v for v in _rule(scores, "raw")["verdicts"] if v["claim"] == "reinforce-eval-gamma1")
    assert "at most 0 of 80 seeds" in row["detect"]


def test_every_share_has_its_exact_interval(scores):
    seen = 0
    for c in scores["cells"]:
        for r in c["rules"]:
            for t in r["terms"].values():
                if t is None:
                    continue
                ci = st.binomtest(t["k"], t["n"]).proportion_ci(confidence_level=0.95, method="exact")
                assert t["ci"] == pytest.approx([ci.low, ci.high]) and t["share"] == t["k"] / t["n"]
                seen += 1
            assert r["gamma1_ci"] == r["terms"]["published_run"]["ci"]
    assert seen > 3 * 4 * 3  # every gamma-1 term of every (cell, rule), and the swept ones
    t = _rule(scores, "slow")["terms"]["published_run"]  # k = 0 gives a finite, exact upper bound
    assert t["k"] == 0 and t["ci"][0] == 0.0 and 0.0 < t["ci"][1] < 0.05


def test_the_papers_run_is_one_joint_outcome_per_seed():
    # even seeds stop near 6,579 but evaluate imperfectly; odd seeds evaluate perfectly but stop at a tenth
    # of it. Each half alone is 50% and their product 25%, but no seed's run is the paper's.
    stops = {s: NEAR if s % 2 == 0 else NEAR // 10 for s in range(40)}
    sc = study.score_study(make_study(split=cell("split", DEFAULT, None, stops=stops, perfect=set(range(1, 40, 2)))),
                           PUBLISHED, None, resamples=20)
    t = _rule(sc, "split")["terms"]
    assert t["stop_near_published"]["share"] == t["perfect_eval"]["share"] == 0.5
    assert t["published_run"]["k"] == 0 and _rule(sc, "split")["gamma1_score"] == 0.0


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_cells_identical_at_gamma1_are_one_cell_there():
    # twin trains like default at gamma = 1 (as discount-weights does) but differs at the other gammas
    base = cell("default", DEFAULT, 6000, swept=True)
    twin = cell("twin", {**DEFAULT, "discount_weights": True}, 6000, swept=True, step=200)
    other = _near("other", {**DEFAULT, "lr": 1e-3}, 12)
    sc = study.score_study(make_study(default=base, twin=twin, other=other), PUBLISHED, None, resamples=B)
    assert _cell(sc, "twin")["same_as"] == "default" and _cell(sc, "other")["same_as"] is None
    assert [c["name"] for c, _ in study.ranked(sc)] == ["default", "other"]
    assert sc["winner"]["same_as"] == ["twin"]
    for rule in STOP_RULES:  # the twin does not split default's share of the top
        assert _rule(sc, "twin", rule)["top_share"] == _rule(sc, "default", rule)["top_share"]
    distinct = [r["top_share"] for c in sc["cells"] if c["same_as"] is None for r in c["rules"]]
    assert sum(distinct) == pytest.approx(1.0)
    assert _rule(sc, "default", "gym")["top_share"] == pytest.approx(0.25)  # four tied rules of one cell
    assert _rule(sc, "twin")["full_score"] is not None  # swept apart: the other gammas still count
    assert study.best_cell(sc) == "default"


def test_the_bootstrap_is_paired_across_cells():
    # a and b have the same outcome on every seed (their curves differ, so they are no twins): resampled
    # on the same seeds they tie in every resample; resampled independently they would not
    stops = {s: NEAR if s % 3 else NEAR // 6 for s in range(20)}
    a = cell("a", DEFAULT, None, stops=stops)
    b = cell("b", {**DEFAULT, "lr": 1e-3}, None, stops=stops, base_steps=30)
    sc = study.score_study(make_study(a=a, b=b), PUBLISHED, None, resamples=B)
    assert _cell(sc, "b")["same_as"] is None
    shares = [r["top_share"] for c in sc["cells"] for r in c["rules"]]
    assert shares == [pytest.approx(1 / 8)] * 8


def _floor_study(n_default: int, n_control: int, n_better: int) -> dict:
    control = {**DEFAULT, "dtype": "float64"}
    st_ = make_study(control="float64", default=_near("default", DEFAULT, n_default),
                     float64=_near("float64", control, n_control), better=_near("better", {**DEFAULT, "lr": 1e-3}, n_better))
    return study.score_study(st_, PUBLISHED, None, resamples=B)


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_the_float64_cell_is_the_noise_floor_of_the_winners_lead():
    within, beyond = _floor_study(8, 4, 11), _floor_study(8, 4, 13)
    for sc in (within, beyond):
        nf = sc["noise_floor"]
        assert (nf["control"], nf["value"], nf["rule"], nf["largest"]) == ("float64", 0.2, "gym", 0.2)
        assert nf["terms"] == {"published_run": 0.2, "stop_near_published": 0.2, "perfect_eval": 0.0}
        assert sc["winner"]["cell"] == "better" and sc["winner"]["baseline"]["cell"] == "default"
    assert within["winner"]["lead"] == pytest.approx(0.15) and not within["winner"]["beyond_floor"]
    assert beyond["winner"]["lead"] == pytest.approx(0.25) and beyond["winner"]["beyond_floor"]
    lo, hi = beyond["winner"]["lead_ci"]
    assert lo <= 0.25 <= hi
    assert "within the noise floor of 0.20" in study.explain_paragraph(within)
    assert "beyond the noise floor of 0.20" in study.explain_paragraph(beyond)


def test_a_lead_of_as_many_seeds_as_the_floor_is_within_it():
    # 16/20 - 12/20 is 0.20000000000000007 and 12/20 - 8/20 is 0.19999999999999996 in floats: both are
    # 4 seeds of 20, and a lead of 4 seeds does not beat a floor of 4 seeds
    sc = _floor_study(12, 8, 16)
    assert sc["noise_floor"]["value"] == 0.2 and sc["winner"]["cell"] == "better"
    assert not sc["winner"]["beyond_floor"]


def _fresh_near(n_near: int) -> object:
    return cell_run(1.0, {s: NEAR if s < 20 + n_near else NEAR // 6 for s in range(20, 40)})


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
@pytest.mark.parametrize("fresh_better, confirmed", [(15, True), (9, False)])
def test_fresh_seeds_confirm_the_winner_or_not(fresh_better, confirmed):
    control = {**DEFAULT, "dtype": "float64"}
    fresh = {"better": _fresh_near(fresh_better), "default": _fresh_near(8)}
    st_ = make_study(control="float64", fresh=fresh, default=_near("default", DEFAULT, 8),
                     float64=_near("float64", control, 4), better=_near("better", {**DEFAULT, "lr": 1e-3}, 14))
    sc = study.score_study(st_, PUBLISHED, None, resamples=B)
    fr = sc["fresh"]
    assert fr["seeds"] == list(range(20, 40)) and (fr["cell"], fr["rule"]) == ("better", "gym")
    assert fr["run"]["k"] == fresh_better and fr["baseline"]["k"] == 8 and fr["baseline"]["cell"] == "default"
    assert fr["lead"] == pytest.approx((fresh_better - 8) / 20) and fr["confirmed"] is confirmed
    text = study.explain_paragraph(sc)
    assert "fresh seeds 20-39" in text
    assert ("confirm it as the explanation" in text) is confirmed and ("do not confirm it" in text) is not confirmed
    # a lead within the floor on the study's seeds is no explanation, whatever the fresh seeds say
    within = study.score_study(make_study(control="float64", fresh=fresh, default=_near("default", DEFAULT, 8),
                                          float64=_near("float64", control, 4),
                                          better=_near("better", {**DEFAULT, "lr": 1e-3}, 11)), PUBLISHED, None, resamples=20)
    assert not within["winner"]["beyond_floor"] and within["fresh"]["confirmed"] is False
    assert "within the noise floor on the study's seeds, no (cell, rule) is the explanation" in study.explain_paragraph(within)
    # without fresh runs the study says it has not checked, and calls nothing the explanation
    bare = study.score_study(make_study(default=_near("default", DEFAULT, 8),
                                        better=_near("better", {**DEFAULT, "lr": 1e-3}, 14)), PUBLISHED, None, resamples=20)
    assert bare["fresh"] is None and "not been retrained on fresh seeds" in study.explain_paragraph(bare)


def test_swept_cell_gets_the_gamma_claims_and_unswept_cells_say_not_run(scores):
    assert _verdict(scores, "default", "gamma1-fastest") == "confirmed"
    assert _verdict(scores, "default", "gamma-ordering-episodes") == "confirmed"
    assert _verdict(scores, "default", "gamma025-never-perfect") == "consistent"  # 80 of 80: 80 seeds could say rare
    assert _verdict(scores, "default", "low-gamma-fails") == "confirmed"
    # one draw per gamma: gamma-1 seeds spread over 790 episodes, the gammas step by 300, so gamma 1
    # (first in every seed) is fastest with one draw each more often than not, but not always
    assert 0.5 < _rule(scores, "default")["win_probability"] < 1.0
    assert _rule(scores, "default")["terms"]["gamma1_fastest"]["share"] == 1.0  # but first on every seed
    assert _rule(scores, "default")["full_score"] == 1.0
    for claim in ("gamma1-fastest", "gamma-ordering-episodes", "gamma01-never-balances"):
        assert _verdict(scores, "raw", claim) == "not tested"
    assert _rule(scores, "raw")["full_score"] is None and _rule(scores, "raw")["full_ci"] is None
    assert {(e["cell"], e["rule"]) for e in scores["ordering"]["confirmed"]} == {("default", r) for r in STOP_RULES}


def test_gamma1_not_fastest_is_contradicted():
    # stops shrink below gamma = 1 (negative step): lower gammas are faster
    st_ = make_study(default=cell("default", DEFAULT, 3000, swept=True, step=-300))
    sc = study.score_study(st_, PUBLISHED, None, resamples=50)
    assert _verdict(sc, "default", "gamma1-fastest") == "contradicted"
    assert _rule(sc, "default")["win_probability"] == 0.0
    assert _rule(sc, "default")["terms"]["gamma1_fastest"]["k"] == 0
    assert _verdict(sc, "default", "reinforce-train-minutes") == "not tested"  # no reference timing


def test_holds_and_hinges_by_effect_size(scores):
    holds = {h["claim"]: h for h in scores["holds"]}
    assert holds["gamma1-fastest"]["everywhere"] and holds["gamma1-fastest"]["cells_run"] == 1
    assert not holds["reinforce-eval-gamma1"]["everywhere"]  # raw and slow never show the paper's run
    assert holds["reinforce-eval-gamma1"]["lowest"]["share"] == 0.0
    assert holds["reinforce-train-minutes"]["term"] is None and not holds["reinforce-train-minutes"]["everywhere"]
    hinge = {(h["claim"], h["cell"], h["choice"]): h for h in scores["hinges"]}
    assert hinge[("reinforce-train-episodes", "raw", "normalize_returns")]["difference"] == -1.0
    assert ("reinforce-eval-gamma1", "slow", "lr") in hinge
    assert study.differing({"a": 1, "b": 2}, {"a": 1, "b": 3, "c": 0}) == ["b", "c"]


def test_a_change_of_power_is_no_hinge():
    # neither cell shows the paper's run (both stop early), but 80 seeds can call that contradicted and 20
    # cannot: the labels differ, the effect is nil, and it is no hinge
    st_ = make_study(default=cell("default", DEFAULT, 600, seeds=N1), few=cell("few", {**DEFAULT, "lr": 1e-3}, 700))
    sc = study.score_study(st_, PUBLISHED, None, resamples=50)
    assert _verdict(sc, "default", "reinforce-eval-gamma1") == "contradicted"
    assert _verdict(sc, "few", "reinforce-eval-gamma1") == "undetermined"
    assert sc["hinges"] == []
    assert "No claim's outcome share moves that far" in study.explain_paragraph(sc)


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_a_small_effect_is_no_hinge_and_a_large_one_is():
    def hinged(n_cell: int) -> list:
        st_ = make_study(default=_near("default", DEFAULT, 4), cell=_near("cell", {**DEFAULT, "lr": 1e-3}, n_cell))
        return [h for h in study.score_study(st_, PUBLISHED, None, resamples=50)["hinges"]
                if h["claim"] == "reinforce-eval-gamma1" and h["rule"] == "gym"]

    assert hinged(8) == []  # 0.20 more of the seeds: below min_effect
    (h,) = hinged(10)  # 0.30 more
    assert h["difference"] == pytest.approx(0.3) and h["difference_ci"][0] <= 0.3 <= h["difference_ci"][1]


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_bootstrap_is_deterministic_and_seeded():
    near = make_study(a=_near("a", DEFAULT, 9), b=_near("b", {**DEFAULT, "lr": 1e-3}, 10))
    first = study.score_study(near, PUBLISHED, TIMING, resamples=100)
    assert first == study.score_study(near, PUBLISHED, TIMING, resamples=100)
    other = study.score_study(near, PUBLISHED, TIMING, resamples=100, seed=1)
    assert other["bootstrap_seed"] == 1 and first["bootstrap_seed"] == study.BOOTSTRAP_SEED
    assert _rule(other, "b")["top_share"] != _rule(first, "b")["top_share"]
    assert 0.0 < _rule(first, "b")["top_share"] < 1.0


@pytest.mark.slow  # seconds each: the full suite's, to keep the fast tier within 90 s
def test_best_cell_on_gamma1_only_studies_and_on_scores(scores):
    st_ = make_study(early=cell("early", DEFAULT, 600), near=cell("near", DEFAULT, 6400), also=cell("also", DEFAULT, 6400))
    assert study.best_cell(st_, PUBLISHED) == "near"  # ties go to the earlier cell
    with pytest.raises(ValueError, match="needs the published claims"):
        study.best_cell(st_)
    assert study.best_cell(scores) == scores["best"] == "default"
    assert study.score_study(st_, PUBLISHED, None, resamples=20)["winner"]["cell"] == "near"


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
    assert "80 of 80 seeds" in text and "default" in text
    changed = json.loads(json.dumps(scores))
    changed["winner"]["run"] = {"k": 7, "n": 80, "share": 7 / 80, "ci": [0.0123, 0.4567]}
    other = study.explain_paragraph(changed)
    assert "7 of 80 seeds (9%, 95% CI 1% to 46%)" in other and "7 of 80" not in text
    assert f"{len(scores['cells'])} training cells" in text
    assert f"{_rule(scores, 'default')['full_score']:.3f}" in text
    assert "gamma01-never-balances" in text  # it holds in the one cell where it was run
