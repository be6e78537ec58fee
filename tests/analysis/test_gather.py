"""The report's evidence (analysis.gather.RunEvidence) decided through claims.decide, on
synthetic data trees: the Section 4.2 claims against the leader stage's runs."""

from __future__ import annotations

import pytest

from conftest import REPO
from cpreplicate.dataio import rundata
from cpreplicate.analysis import claims
from cpreplicate.analysis.gather import RunEvidence
from cpreplicate.analysis.loading import load_published
from cpreplicate.analysis.verdict import Verdict
from cpreplicate.dataio.formats import Label

PUBLISHED = load_published(REPO / "paper" / "published.yaml")


def _leader_tree(make_data, name: str, leader_at: list[int | None], reference_at: list[int | None]):
    """A synthetic tree (REINFORCE gamma = 1 learns after about 40-175 episodes, 10 seeds) with
    the leader stage's leaderboard and zoo configurations (solved at `leader_at`, None:
    censored after 400 10-step episodes) and the reference loop (censored after 300)."""
    from conftest import leader_curve, write_leader_config

    root = make_data(name, seeds=tuple(range(10)))
    for cfg in ("leaderboard", "zoo"):
        curves = {s: leader_curve(a, 400) for s, a in enumerate(leader_at)}
        write_leader_config(root, cfg, curves, {s: 30.0 + s for s in curves}, budget=50_000)
    ref = {s: leader_curve(a, 300) for s, a in enumerate(reference_at)}
    write_leader_config(root, "reference", ref, {s: 10.0 + 5 * s for s in ref}, budget=300)
    return rundata.RunData(root)


def _decide(run, cid: str) -> Verdict:
    return claims.decide(PUBLISHED.claim(cid), RunEvidence(run, PUBLISHED, 0.95))


@pytest.mark.slow
def test_section_42_claims_follow_the_leader_data(make_data):
    # the leader solves around 300 episodes before solve: 306 is a plausible single run;
    # 300 episodes is far above 5% of REINFORCE's 40-175
    near = _leader_tree(make_data, "near", [290 + 3 * s for s in range(10)], [50, 60, 70])
    v = _decide(near, "leaderboard-episodes")
    # 10 runs that learn: a two-sided rank p cannot fall below 2/11, so the check could not have said contradicted
    assert v.verdict == Label.UNDETERMINED and "10 of 10 leaderboard DQN runs meet Gym's rule" in v.evidence
    assert "percentile" in v.reproduced and "39 runs that learn would let it" in v.detect
    assert ("zoo config", Label.UNDETERMINED) in v.sensitivity
    assert _decide(near, "episode-share-leader").verdict == Label.CONTRADICTED
    # reference loop 10-20 s against DQN 30-39 s, both to Gym's rule on this machine
    # the 74% divides times from two machines: untestable as stated, its parts measured here
    share = _decide(near, "time-share-vs-leader")
    assert share.verdict == Label.UNTESTABLE and share.evidence.startswith("Untestable as stated: the 74% divides")
    assert ("the same comparison on this machine", Label.CONFIRMED) in share.sensitivity
    assert ("zoo DQN as the leader", Label.CONFIRMED) in share.sensitivity and share.p is None
    assert _decide(near, "leaderboard-minutes").verdict in (Label.CONSISTENT, Label.CONTRADICTED)

    # the leader never meets Gym's rule: said plainly; 10 runs cannot reject one run beyond all of them
    never = _leader_tree(make_data, "never", [None] * 10, [50, 60, None])
    v = _decide(never, "leaderboard-episodes")
    assert v.verdict == Label.UNDETERMINED and v.detect.startswith("nothing: no run learned")
    assert v.evidence.startswith("0 of 10 leaderboard DQN runs meet Gym's rule within 50,000 steps")
    assert "k = " in _decide(never, "leaderboard-minutes").reproduced
    assert _decide(never, "episode-share-leader").verdict == Label.CONTRADICTED  # censored at 301 > 5% of 40-175

    # a fast leader: 0 or 1 episodes before solve are under 5% of REINFORCE's 43-181 (two censored)
    fast = _leader_tree(make_data, "fast", [2, 3] * 5, [50, 60, 70])
    assert _decide(fast, "episode-share-leader").verdict == Label.CONFIRMED
    v = _decide(fast, "leaderboard-episodes")  # 306 beyond all 10 runs: p = 2/11, too few runs to reject
    assert v.verdict == Label.UNDETERMINED and "39 runs that learn would let it" in v.detect


def test_section_42_claims_without_the_leader_stage_say_not_run(make_data):
    run = rundata.RunData(make_data("bare"))
    for cid in ("leaderboard-episodes", "leaderboard-minutes", "time-share-vs-leader", "episode-share-leader"):
        v = _decide(run, cid)
        assert v.reproduced == "not run" and "cpreplicate leader" in v.evidence, cid


@pytest.mark.parametrize("lqr, word", [(199.0, Label.CONFIRMED), (170.0, Label.CONTRADICTED)])
def test_cart_velocity_claim_is_also_read_with_lqr(make_data, lqr, word):
    """The cart-velocity recommendation: the verdict is the literal one-step rule's, and LQR,
    the controller that damps both velocities, is judged beside it, each from its own data."""
    run = rundata.RunData(make_data(f"lqr-{lqr:g}", baseline_means={"paper": 190.0, "pole-and-cart": 180.0, "lqr": lqr}))
    v = _decide(run, "cart-velocity-benchmark")
    assert v.verdict == Label.CONTRADICTED  # 180 against 190: the one-step rule is worse
    assert ("LQR (damps both velocities)", word.value) in v.sensitivity
    assert f"Read as LQR (damps both velocities): {word.value}" in v.evidence
