"""Verdict stability (issue 21, item 7): each population verdict across training seeds decided
again on a fresh seed set and on seed-bootstrap resamples; one that flips on fresh seeds is
undetermined. Synthetic trees on which a verdict holds on fresh seeds, and on which it flips."""

from __future__ import annotations

import pytest

from conftest import REPO
from cpreplicate.dataio import formats, rundata, rundirs
from cpreplicate.analysis import claims, stability
from cpreplicate.analysis.gather import RunEvidence
from cpreplicate.analysis.loading import load_published
from cpreplicate.analysis.verdict import STABLE_CHECKS
from cpreplicate.dataio.config import Params, ReportParams, TrainParams
from cpreplicate.errors import BadInput
from cpreplicate.dataio.formats import Label

PUB = load_published(REPO / "paper" / "published.yaml")
SEEDS = tuple(range(10))


def _evidence(tree) -> RunEvidence:
    return RunEvidence(tree, PUB, 0.95)


def _tree(make_data, name: str, level: float, seeds=SEEDS, **kw):
    return rundata.RunData(make_data(name, seeds=seeds, eval_means={1.0: level, 0.5: level}, **kw))


@pytest.mark.parametrize("first, fresh, final", [
    (Label.CONFIRMED, Label.CONFIRMED, Label.CONFIRMED),
    (Label.CONFIRMED, Label.UNDETERMINED, Label.UNDETERMINED),  # not repeated: hangs on the draw
    (Label.CONFIRMED, Label.CONTRADICTED, Label.UNDETERMINED),  # reversed
    (Label.CONTRADICTED, Label.CONTRADICTED, Label.CONTRADICTED),
    (Label.CONSISTENT, Label.UNDETERMINED, Label.UNDETERMINED),
    (Label.UNDETERMINED, Label.CONFIRMED, Label.UNDETERMINED),  # the fresh set cannot decide a claim alone
    (Label.CONFIRMED, None, Label.CONFIRMED),  # no fresh data: the first set's word
])
def test_a_verdict_that_flips_on_fresh_seeds_is_undetermined(first, fresh, final):
    assert stability.final_word(first, fresh) == final


def test_every_stable_claim_of_published_yaml_is_pre_registered():
    stable = [c for c in PUB.claims if c.check in STABLE_CHECKS]
    assert len(stable) >= 5
    for c in stable:
        assert c.decided_by is not None and c.decided_by.seeds >= 1 and c.decided_by.fresh >= 1, c.id
        assert c.decided_by.why.strip()
    assert all(c.decided_by is None for c in PUB.claims if c.check not in STABLE_CHECKS)


def _claim(**over) -> dict:
    base = PUB.claim("gamma1-perfect-reward").model_dump(exclude_none=True)
    base.update(over)
    return base


def test_the_schema_wants_a_pre_registration_for_a_claim_across_seeds_and_only_there():
    from pydantic import ValidationError

    no_reg = _claim()
    no_reg.pop("decided_by")
    with pytest.raises(ValidationError, match="needs 'decided_by'"):
        claims.ClaimSpec.model_validate(no_reg)
    other = PUB.claim("baseline-mean").model_dump(exclude_none=True)
    other["decided_by"] = {"seeds": 20, "fresh": 20, "why": "x"}
    with pytest.raises(ValidationError, match="has no fresh seed set"):
        claims.ClaimSpec.model_validate(other)
    with pytest.raises(ValidationError):
        claims.ClaimSpec.model_validate(_claim(decided_by={"seeds": 0, "fresh": 20, "why": "x"}))
    with pytest.raises(ValidationError):
        claims.ClaimSpec.model_validate(_claim(decided_by={"seeds": 20, "fresh": 20}))


def test_fresh_seeds_are_disjoint_from_the_first_set_at_every_gamma():
    train, report = TrainParams(), ReportParams()
    for g in train.gammas:
        fresh = report.fresh_seeds_for(train, g)
        assert not set(fresh) & set(train.seeds_for(g))
        assert len(fresh) == len(train.seeds_for(g))  # the same power as the first set
    assert report.fresh_seeds_for(train, 1.0) == list(range(40, 80))
    assert report.fresh_seeds_for(train, 0.5) == list(range(40, 60))
    with pytest.raises(BadInput, match="disjoint"):
        ReportParams(fresh_seeds=list(range(15, 35))).fresh_seeds_for(train, 0.5)
    with pytest.raises(BadInput, match="gamma 1.0"):  # 20-39 are gamma = 1's first-set seeds
        ReportParams(fresh_seeds=list(range(20, 40))).fresh_seeds_for(train, 1.0)
    assert "40-59 at every gamma, 40-79 at gamma = 1" in stability.fresh_set_text(report, train)


def test_seed_draws_are_seeded_stratified_and_keep_the_pairing(make_data):
    # seeds 0-3 at every gamma, 4-5 at gamma 1 only (as train.gamma1_seeds adds)
    root = make_data(seeds=range(6))
    run = rundata.RunData(root)
    for g in (0.5, 0.1):
        d = root / "train" / f"gamma-{g}"
        s = rundirs.read_summary(d)
        formats.write(d / formats.SUMMARY_NAME, s.model_copy(update={"seeds": {k: v for k, v in s.seeds.items() if int(k) < 4}}))
    run = rundata.RunData(root, gammas=[1.0])  # gamma 1 alone: one stratum of 6
    assert len(stability.seed_draws(run, 1, 0)[0][1.0]) == 6

    view = _Gammas(root)
    strata = stability.seed_gammas(view)
    assert strata[5] == frozenset({1.0}) and strata[0] == frozenset({1.0, 0.5, 0.1})
    a, b = stability.seed_draws(view, 30, 7), stability.seed_draws(view, 30, 7)
    assert a == b and a != stability.seed_draws(view, 30, 8)
    for draw in a:
        at1 = dict(draw[1.0])
        assert len(draw[1.0]) == 6 and len(draw[0.5]) == 4 and len(draw[0.1]) == 4
        for g in (0.5, 0.1):
            for new, old in draw[g]:
                assert at1[new] == old < 4  # one id, one seed, at every gamma
        assert all(old >= 4 for new, old in draw[1.0] if new >= 4)  # extra seeds drawn among themselves
        assert len({new for new, _ in draw[1.0]}) == 6  # draws of one seed stay distinct
    assert any(len({old for _, old in d[1.0]}) < 6 for d in a)  # with replacement


class _Gammas:
    """The curves-free part of a tree with different seeds per gamma (summary only)."""

    def __init__(self, root):
        self.root = root

    def gammas(self):
        return [1.0, 0.5, 0.1]

    def summary(self, g):
        return rundirs.read_summary(self.root / "train" / f"gamma-{g}")

    def evaluation(self, g):
        return None


def test_a_seed_view_relabels_every_file_the_checks_read(make_data):
    run = _tree(make_data, "data", 200.0, seeds=(0, 1, 2))
    draw = {1.0: [(0, 2), (1, 2), (2, 0)], 0.5: [(0, 2), (1, 2), (2, 0)], 0.1: [(0, 2), (1, 2), (2, 0)]}
    view = stability.SeedView(run, run, draw)
    s = view.summary(1.0)
    assert list(s.seeds) == ["0", "1", "2"] and s.seeds["0"] == s.seeds["1"] == run.summary(1.0).seeds["2"]
    assert (view.curves(0.1)[1] == run.curves(0.1)[2]).all()
    ev = view.evaluation(1.0)
    assert ev.modes["sample"].per_seed["2"] == run.evaluation(1.0).modes["sample"].per_seed["0"]
    assert view.baseline("paper") is run.baseline("paper")  # the rest is the first tree's
    assert view.timing(1.0) is None


@pytest.mark.parametrize("cid", ["gamma1-perfect-reward", "reinforce-beats-physics"])
@pytest.mark.parametrize("level", [200.0, 150.0])
def test_the_quick_word_is_the_checks_word(make_data, cid, level):
    run = _tree(make_data, f"d{level:g}", level)
    c = PUB.claim(cid)
    full = claims.decide(c, _evidence(run)).verdict
    assert stability.quick_word(c, _evidence(run)) == full
    # and on a resample, where seeds repeat
    view = stability.SeedView(run, run, stability.seed_draws(run, 1, 3)[0])
    assert stability.quick_word(c, _evidence(view)) == claims.decide(c, _evidence(view)).verdict
    assert full == (Label.CONFIRMED if level == 200.0 else Label.CONTRADICTED)


def _assess(first_run, fresh_run, cid="gamma1-perfect-reward", resamples=25):
    c = PUB.claim(cid)
    first = {c.id: claims.decide(c, _evidence(first_run))}
    return stability.assess([c], first, first_run, fresh_run, _evidence, resamples=resamples, seed=0)[c.id]


def test_a_verdict_that_holds_on_fresh_seeds_keeps_its_word(make_data):
    first = _tree(make_data, "data", 200.0)
    fresh = _tree(make_data, "fresh", 200.0, seeds=range(40, 50))
    st = _assess(first, fresh)
    assert st.first == st.final == Label.CONFIRMED and not st.flips
    assert st.on_fresh == "yes" and st.share == 1.0  # every resample of 10 perfect seeds confirms
    assert st.text() == "holds on fresh seeds: yes; confirmed in 100% of 25 seed-bootstrap resamples"
    assert st.fresh_seeds == "40-49" and (st.first_n, st.fresh_n) == (10, 10)
    assert "flips" not in st.sentence()


def test_a_verdict_that_flips_on_fresh_seeds_becomes_undetermined(make_data):
    first = _tree(make_data, "data", 200.0)
    fresh = _tree(make_data, "fresh", 150.0, seeds=range(40, 50))  # no fresh seed evaluates perfectly
    st = _assess(first, fresh)
    assert st.first == Label.CONFIRMED and st.fresh.verdict == Label.CONTRADICTED
    assert st.final == Label.UNDETERMINED and st.flips
    assert st.on_fresh == "no (contradicted)"
    assert "flips on fresh seeds" in st.sentence() and "however small its p" in st.sentence()
    # the pre-registration (40 + 40) is not what these data have (10 + 10): the appendix says so
    row = stability.registration_rows([PUB.claim("gamma1-perfect-reward")], {"gamma1-perfect-reward": st})[0]
    assert row["registered"] == "40 + 40" and "differs from the pre-registration" in row["ran"]


def test_the_bootstrap_share_is_seeded_and_can_be_partial(make_data):
    first = _tree(make_data, "data", 200.0)
    # 7 of 10 perfect: the share's interval straddles 0.5 (undetermined); resamples with more
    # perfect seeds confirm, so the first set's word recurs on some resamples only
    path = first.eval_path(1.0)
    ev = first.evaluation(1.0)
    from cpreplicate.analysis.stats import describe

    half = [200] * (len(ev.modes["sample"].per_seed["0"].returns) // 2)
    half += [180] * (len(ev.modes["sample"].per_seed["0"].returns) - len(half))
    imperfect = formats.SeedEval(**describe(half), perfect_fraction=0.5, returns=half, stopped="gym")

    def worse_seed(k, v):
        return imperfect.model_copy(update={"stopped": v.stopped}) if int(k) >= 7 else v

    from cpreplicate.analysis.stats import across_seeds

    worse = {}
    for m, r in ev.modes.items():
        per = {k: worse_seed(k, v) for k, v in r.per_seed.items()}
        worse[m] = formats.ModeEval(per_seed=per, across_seeds=formats.AcrossSeeds(**across_seeds(
            [per[k].mean for k in sorted(per, key=int)])))
    formats.write(path, ev.model_copy(update={"modes": worse}))
    first = rundata.RunData(first.root)
    a, b = _assess(first, None, resamples=60), _assess(first, None, resamples=60)
    assert a.first == Label.UNDETERMINED and a.resample_words == b.resample_words
    assert 0.0 < a.share < 1.0
    assert a.final == Label.UNDETERMINED and a.on_fresh == "not run" and "not run" in a.sentence()


def test_the_report_shows_stability_and_counts_the_flipped_word(make_data, paper_dir):
    from cpreplicate.stages.report import build_context

    root = make_data("data", seeds=SEEDS)
    make_data("data/fresh", seeds=range(40, 50), eval_means={1.0: 150.0, 0.5: 150.0})
    params = Params(report=ReportParams(stability_resamples=5))
    ctx = build_context(root, params, paper_dir / "published.yaml", paper_dir / "figures", paper_dir=paper_dir)
    row = next(c for c in ctx["claims"] if c["id"] == "gamma1-perfect-reward")
    assert row["first_verdict"] == Label.CONFIRMED and row["verdict"] == Label.UNDETERMINED
    assert row["stability"].startswith("holds on fresh seeds: no (contradicted)")
    st = {r["id"]: r for r in ctx["stability"]}
    assert st["gamma1-perfect-reward"]["verdict"] == Label.UNDETERMINED
    assert "gamma1-perfect-reward" in ctx["stability_note"]
    assert ctx["counts"][Label.UNDETERMINED.value] == sum(c["verdict"] == Label.UNDETERMINED for c in ctx["claims"])
    assert {r["id"] for r in ctx["registration"]} == {c.id for c in PUB.claims if c.decided_by is not None}
    other = next(c for c in ctx["claims"] if c["id"] == "baseline-mean")
    assert other["stability"].startswith("n/a") and other["verdict"] == other["first_verdict"]


def test_a_claim_without_first_set_data_is_not_tested_whatever_the_fresh_seeds_say(make_data):
    first = _tree(make_data, "data", 200.0, eval_gammas=[0.5])  # no gamma = 1 evaluation
    fresh = _tree(make_data, "fresh", 200.0, seeds=range(40, 50))
    st = _assess(first, fresh)
    assert st.first == st.final == Label.NOT_TESTED and st.resample_words == ()
    assert st.on_fresh == "n/a (not tested on the first set; fresh: confirmed)"
